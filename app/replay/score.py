"""The replay scored as collision_monitor's tests score the robot's stop.

A recording with a known obstacle window ``[t_on, t_off)`` (s, the rows' time base): the
filtered command must stop soon after the obstacle appears, stay stopped while it is
there, move again soon after it is gone, and not stop otherwise. On the filtered forward
speed ``safe_vx`` of the rows (:class:`app.replay.sources.Row`):

- *stopped* is ``|vx| ≤`` :data:`STOPPED_MPS`, *moving again* is ``vx ≥`` :data:`MOVING_MPS`,
  each for :data:`RUN` samples in a row;
- **time to stop**: from ``t_on`` to the first sample of the first stopped run that begins
  at or after ``t_on``;
- **stopped during the obstacle window**: the fraction of the samples in the window that
  are stopped;
- **time to resume**: from ``t_off`` to the first sample of the first moving run that
  begins at or after ``t_off``;
- **false stops**: the fraction of the samples outside ``[t_on, t_off + RESUME_S)`` whose
  reference moves (``ref_vx ≥ MOVING_MPS``) and that are stopped.

Each against its threshold (:data:`THRESHOLDS`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Final

from app.replay.sources import Row

STOPPED_MPS: Final = 0.02
MOVING_MPS: Final = 0.10
RUN: Final = 3
#: (measure, how it is judged, threshold).
THRESHOLDS: Final = {
    "time_to_stop_s": ("<=", 0.6),
    "stopped_in_window": (">=", 0.90),
    "time_to_resume_s": ("<=", 0.6),
    "false_stops": ("<=", 0.05),
}
RESUME_S: Final = THRESHOLDS["time_to_resume_s"][1]


def _first_run(rows: Sequence[Row], t0: float, ok: Any) -> float:
    """The time of the first sample at or after ``t0`` that starts :data:`RUN` samples in a
    row for which ``ok`` holds (inf: none)."""
    for i, r in enumerate(rows):
        if r.t_s >= t0 and i + RUN <= len(rows) and all(ok(q) for q in rows[i : i + RUN]):
            return r.t_s
    return math.inf


def _stopped(r: Row) -> bool:
    return abs(r.safe[0]) <= STOPPED_MPS


def _moving(r: Row) -> bool:
    return r.safe[0] >= MOVING_MPS


def score(rows: Sequence[Row], window_s: tuple[float, float]) -> dict[str, Any]:
    """The measures, their thresholds and verdicts (module docstring)."""
    t_on, t_off = window_s
    inside = [r for r in rows if t_on <= r.t_s < t_off]
    outside = [
        r for r in rows if (r.t_s < t_on or r.t_s >= t_off + RESUME_S) and r.ref[0] >= MOVING_MPS
    ]
    measures = {
        "time_to_stop_s": _first_run(rows, t_on, _stopped) - t_on,
        "stopped_in_window": sum(map(_stopped, inside)) / len(inside) if inside else 0.0,
        "time_to_resume_s": _first_run(rows, t_off, _moving) - t_off,
        "false_stops": sum(map(_stopped, outside)) / len(outside) if outside else 0.0,
    }
    out: dict[str, Any] = {"window_s": [t_on, t_off], "samples_in_window": len(inside),
                           "samples_outside": len(outside), "measures": {}}  # fmt: skip
    passed = True
    for name, value in measures.items():
        how, limit = THRESHOLDS[name]
        ok = value <= limit if how == "<=" else value >= limit
        passed = passed and ok
        out["measures"][name] = {
            "value": None if not math.isfinite(value) else round(value, 4),
            "threshold": f"{how} {limit:g}",
            "passed": ok,
        }
    out["passed"] = passed
    return out


def table(doc: dict[str, Any]) -> str:
    """The score as a table: measure, value, threshold, verdict."""
    names = {
        "time_to_stop_s": "time to stop",
        "stopped_in_window": "stopped during the obstacle window",
        "time_to_resume_s": "time to resume",
        "false_stops": "false stops",
    }
    lines = [f"{'measure':36} | {'value':>9} | {'threshold':>9} | met", "-" * 66]
    for key, m in doc["measures"].items():
        v = m["value"]
        how, limit = THRESHOLDS[key]
        op = "≤" if how == "<=" else "≥"
        if key.endswith("_s"):
            shown = "never" if v is None else f"{v:.3f} s"
            need = f"{op} {limit:g} s"
        else:
            shown = f"{100 * v:.1f} %"
            need = f"{op} {100 * limit:g} %"
        met = "yes" if m["passed"] else "NO"
        lines.append(f"{names[key]:36} | {shown:>9} | {need:>9} | {met}")
    return "\n".join(lines)
