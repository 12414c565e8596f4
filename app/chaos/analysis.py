"""What a chaos run's faults did: per event and per run, from the world's record and the
filter statuses the launcher heard.

Times are seconds since the stack's t0 (the run's t = 0). The world's record
(``trajectory.json``) gives the truth: true h per tick and the arrival of every
``u_safe`` it took (``cmd_rx_t_s``); the filter statuses (10 Hz, as they
arrived at the launcher) give its modes, its counters and the field version it
held.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise
from typing import Any

import numpy as np

from safenav.messages import FilterMode, FilterStatus

#: After an event ends, how long its effects are attributed to it (s): the plant's braking.
SETTLE_S = 2.0
#: The filter modes in which it commands a stop because an input is missing or stale.
STALE_MODES = (FilterMode.STALE_POSE, FilterMode.STALE_REF, FilterMode.STALE_VELOCITY)

Statuses = Sequence[tuple[float, FilterStatus]]


def max_gap_in(rx_s: Sequence[float], t0_s: float, t1_s: float) -> float:
    """The longest silence between two consecutive command arrivals ``rx_s`` that overlaps
    ``[t0_s, t1_s]`` (s); 0 when none does."""
    return max((b - a for a, b in pairwise(rx_s) if b >= t0_s and a <= t1_s), default=0.0)


def mode_entries(statuses: Statuses) -> dict[str, int]:
    """How often the filter entered each mode other than filtering (transitions)."""
    out: dict[str, int] = {}
    prev: FilterMode | None = None
    for _t, s in statuses:
        if s.mode is not prev and s.mode is not FilterMode.FILTERING:
            out[s.mode.value] = out.get(s.mode.value, 0) + 1
        prev = s.mode
    return out


def counter_delta(statuses: Statuses, name: str, t0_s: float, t1_s: float) -> int:
    """How much the filter's counter ``name`` grew between ``t0_s`` and ``t1_s``."""
    before = [s.counts.get(name, 0) for t, s in statuses if t <= t0_s]
    within = [s.counts.get(name, 0) for t, s in statuses if t <= t1_s]
    if not within:
        return 0
    start = before[-1] if before else 0
    return max(0, max(within) - start)


def zone_delivery_s(statuses: Statuses, appear_s: Sequence[float]) -> list[float | None]:
    """For each zone report, when the filter first held a field newer than the one it held
    at the report (s since t0; None if never): the zone reached it then. Resolution: one
    status period (0.1 s)."""
    out: list[float | None] = []
    for a in appear_s:
        held = [s.field_version for t, s in statuses if t <= a]
        v_at = held[-1] if held else None
        newer = [t for t, s in statuses if t > a and s.field_version not in (None, v_at)]
        out.append(round(newer[0], 3) if newer else None)
    return out


def event_effects(
    outcome: dict[str, Any],
    world: dict[str, Any],
    statuses: Statuses,
    *,
    settle_s: float = SETTLE_S,
) -> dict[str, Any]:
    """What happened around one event (``outcome`` from the driver): whether it fired
    before the run ended, the longest command gap the world saw, the smallest true h, the
    filter's stop commands and the modes it entered, from its start to ``settle_s`` after
    its end."""
    run_end = float(world.get("time_s") or 0.0)
    t0 = float(outcome.get("fired_t_s", outcome["planned_t_s"]))
    end = float(outcome.get("ended_t_s", outcome["planned_end_s"]))
    fired = bool(outcome.get("fired", t0 < run_end)) and t0 < run_end
    out: dict[str, Any] = {"fired": fired}
    if not fired:
        return out
    w1 = end + settle_s
    t = np.asarray(world.get("t_s") or [], dtype=float)
    h = np.asarray(world.get("true_h_m") or [], dtype=float)
    sel = (t >= t0) & (t <= w1)
    window = [(ts, s) for ts, s in statuses if t0 <= ts <= w1]
    out["window_s"] = [round(t0, 3), round(w1, 3)]
    out["max_cmd_gap_s"] = round(max_gap_in(world.get("cmd_rx_t_s") or [], t0, w1), 4)
    out["min_true_h_m"] = round(float(h[sel].min()), 6) if sel.any() else None
    out["stops"] = counter_delta(statuses, "stops", t0, w1)
    out["uncertified"] = counter_delta(statuses, "uncertified", t0, w1)
    out["modes"] = sorted({s.mode.value for _t, s in window} - {FilterMode.FILTERING.value})
    return out


def run_effects(world: dict[str, Any], statuses: Statuses, watchdog_s: float) -> dict[str, Any]:
    """Run-level figures: command gaps (the longest, and how many exceeded the world's
    drive watchdog ``watchdog_s``), the base's stops by the watchdog and at a command's
    deadline, commands it dropped as too late, filter mode entries."""
    entries = mode_entries(statuses)
    rx = world.get("cmd_rx_t_s") or []
    gap = float(world.get("max_cmd_gap_s") or 0.0)
    counts = world.get("counts") or {}
    return {
        "max_cmd_gap_s": round(gap, 4),
        "cmd_gaps_over_watchdog": sum(1 for a, b in pairwise(rx) if b - a > watchdog_s),
        "watchdog_stops": int(counts.get("watchdog", 0)),
        # the base braked at a command's deadline / dropped one that came too late to start
        "deadline_brakes": int(counts.get("deadline", 0)),
        "late_commands": int(counts.get("late", 0)),
        "filter_mode_entries": entries,
        "stale_entries": sum(entries.get(m.value, 0) for m in STALE_MODES),
    }


def inside_before_delivery(
    t_s: np.ndarray[Any, np.dtype[np.float64]],
    x_m: np.ndarray[Any, np.dtype[np.float64]],
    *,
    zones: Sequence[Any],
    appear_s: Sequence[float],
    delivered_s: Sequence[float | None],
    gamma_m: float,
) -> bool:
    """Whether the true robot came within γ of a zone after it appeared and before the
    zone reached the filter (a fault delayed the report: no filter avoids what it is not
    told): assumption (Z) broken at the delivery, whatever the margin is by then (the robot
    may have crossed the zone and left it). ``zones`` have a shapely ``polygon``."""
    from shapely import distance, points  # noqa: PLC0415 (numpy-only elsewhere)

    for zone, a, d in zip(zones, appear_s, delivered_s, strict=True):
        end = np.inf if d is None else d
        k = (t_s >= a) & (t_s < end)
        if not k.any():
            continue
        gaps = distance(zone.polygon, points(x_m[k, 0], x_m[k, 1]))
        if float(np.min(gaps)) < gamma_m:
            return True
    return False
