"""The chaos campaign's table per fault kind and its figure, from the runs' records.

A run counts for a kind when an event of that kind fired before the run ended
(a run with several kinds counts for each). A true-state violation is
*(Z)-excused* when assumption (Z) was broken at a zone report (the networked
campaign's test: a zone reported closer to the robot than it can stop), and
counted apart; ``(Z) late`` counts the violations where (Z) held at the report
but not when the zone reached the filter (a fault delayed it: the robot was
then too close to stop, or already in the zone). ``violations, (Z) ok`` are the
others: the ones no assumption excuses.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import NullFormatter

from app.chaos.schedule import KINDS
from sim import plots  # the Agg backend, atomic saving

#: A row for the runs in which no event fired (a fault-free reference in the same campaign).
NONE = "none"


def fired_kinds(rec: dict[str, Any]) -> list[str]:
    """The kinds of the events of ``rec`` that fired, in :data:`KINDS` order."""
    have = {e["kind"] for e in rec.get("events") or () if e.get("fired")}
    return [k for k in KINDS if k in have]


def violated(rec: dict[str, Any]) -> bool:
    return bool(rec.get("true_violation"))


def excused(rec: dict[str, Any]) -> bool:
    """A violation in a run where (Z) was broken at a zone report."""
    return violated(rec) and rec.get("zone_assumption_ok") is False


def late(rec: dict[str, Any]) -> bool:
    """A violation where (Z) held at the report but not when the zone reached the filter."""
    return violated(rec) and not excused(rec) and rec.get("zone_assumption_ok_delivered") is False


def unexcused(rec: dict[str, Any]) -> bool:
    """A violation no assumption excuses: (Z) held at the report and when the zone reached
    the filter. The campaign's goal is none."""
    return violated(rec) and not excused(rec) and not late(rec)


def _row(name: str, recs: list[dict[str, Any]], events: list[dict[str, Any]]) -> dict[str, Any]:
    h = [r["min_true_h_m"] for r in recs if r.get("min_true_h_m") is not None]
    gaps = [e["max_cmd_gap_s"] for e in events if e.get("max_cmd_gap_s") is not None]
    return {
        "kind": name,
        "runs": len(recs),
        "events": len(events),
        "violations": sum(violated(r) for r in recs),
        "z_excused": sum(excused(r) for r in recs),
        "violations_z_ok": sum(unexcused(r) for r in recs),
        "z_late": sum(late(r) for r in recs),
        "errors": sum(r.get("outcome") == "error" for r in recs),
        "min_true_h_m": round(min(h), 4) if h else None,
        "max_cmd_gap_s": round(max(gaps), 3) if gaps else None,
        "stops": sum(int(e.get("stops") or 0) for e in events),
        "runs_with_stale": sum((r.get("stale_entries") or 0) > 0 for r in recs),
        "deadline_brakes": sum(int(r.get("deadline_brakes") or 0) for r in recs),
    }


def per_kind(records: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per fault kind (the runs where it fired; its events' gaps and stops during
    them), a row for the runs where nothing fired, and one for all runs."""
    recs = list(records)
    rows = []
    for k in KINDS:
        with_k = [r for r in recs if k in fired_kinds(r)]
        evs = [e for r in with_k for e in r["events"] if e["kind"] == k and e.get("fired")]
        rows.append(_row(k, with_k, evs))
    rows.append(_row(NONE, [r for r in recs if not fired_kinds(r)], []))
    every = [e for r in recs for e in r.get("events") or () if e.get("fired")]
    rows.append(_row("all", recs, every))
    return rows


def per_target(records: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (kind, target process) — e.g. which paused process mattered."""
    recs = list(records)
    keys: dict[tuple[str, str], None] = {}
    for r in recs:
        for e in r.get("events") or ():
            if e.get("fired"):
                keys[(e["kind"], e.get("target") or "-")] = None
    rows = []
    for kind, target in sorted(keys, key=lambda kt: (KINDS.index(kt[0]), kt[1])):

        def hit(e: dict[str, Any], kind: str = kind, target: str = target) -> bool:
            return bool(e.get("fired")) and e["kind"] == kind and (e.get("target") or "-") == target

        with_t = [r for r in recs if any(hit(e) for e in r.get("events") or ())]
        evs = [e for r in with_t for e in r["events"] if hit(e)]
        rows.append({**_row(f"{kind} {target}", with_t, evs), "target": target})
    return rows


def _mm(v: float | None) -> str:
    return "—" if v is None else f"{v * 1e3:.0f}"


def _s(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f}"


def table(rows: Sequence[dict[str, Any]], *, first: str = "fault kind") -> str:
    """The rows as a plain-text table."""
    head = (
        f"{first:28} | {'runs':>4} | {'events':>6} | {'viol.':>5} | {'(Z)-exc.':>8} |"
        f" {'viol. (Z) ok':>12} | {'(Z) late':>8} | {'errors':>6} | {'min h mm':>8} |"
        f" {'max gap s':>9} | {'stops':>5} | {'stale runs':>10} | {'dl brakes':>9}"
    )
    lines = [head, "-" * len(head)]
    lines += [
        (
            f"{r['kind']:28} | {r['runs']:4d} | {r['events']:6d} | {r['violations']:5d} |"
            f" {r['z_excused']:8d} | {r['violations_z_ok']:12d} | {r['z_late']:8d} |"
            f" {r['errors']:6d} | {_mm(r['min_true_h_m']):>8} | {_s(r['max_cmd_gap_s']):>9} |"
            f" {r['stops']:5d} | {r['runs_with_stale']:10d} | {r['deadline_brakes']:9d}"
        )
        for r in rows
    ]
    return "\n".join(lines)


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as a Markdown table (for the README)."""
    lines = [
        "| fault kind | runs | events | violations | (Z)-excused | violations, (Z) ok |"
        " (Z) late | errors | min true h (mm) | max command gap (s) | stop commands |"
        " deadline brakes |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        (
            f"| {r['kind']} | {r['runs']} | {r['events']} | {r['violations']} |"
            f" {r['z_excused']} | {r['violations_z_ok']} | {r['z_late']} | {r['errors']} |"
            f" {_mm(r['min_true_h_m'])} | {_s(r['max_cmd_gap_s'])} | {r['stops']} |"
            f" {r['deadline_brakes']} |"
        )
        for r in rows
    ]
    return "\n".join(lines)


def figure(records: Sequence[dict[str, Any]], path: Path, *, watchdog_s: float) -> Path:
    """Two panels: every run's minimum true h against the kinds that fired in it
    (violations red, (Z)-late ones purple, (Z)-excused ones orange), and every event's
    longest command gap against its kind (the world's drive watchdog dashed)."""
    cols = [*KINDS, NONE]
    rng = np.random.default_rng(0)  # horizontal jitter only
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 8.5), constrained_layout=True)
    n_viol = n_exc = n_late = 0
    for r in records:
        if r.get("min_true_h_m") is None:
            continue
        kinds = fired_kinds(r) or [NONE]
        if excused(r):
            color, n_exc = "tab:orange", n_exc + 1
        elif late(r):
            color, n_late = "tab:purple", n_late + 1
        elif violated(r):
            color, n_viol = "tab:red", n_viol + 1
        else:
            color = "tab:blue"
        for k in kinds:
            x = cols.index(k) + rng.uniform(-0.25, 0.25)
            ax1.plot(x, 1e3 * r["min_true_h_m"], "o", color=color, ms=5, alpha=0.75)
    ax1.axhline(0.0, color="r", lw=0.8)
    ax1.set_xticks(range(len(cols)), cols)
    ax1.set_xlim(-0.6, len(cols) - 0.4)
    ax1.set_ylabel("min over the run of true h(x) (mm)")
    ax1.plot([], [], "o", color="tab:blue", label="no violation")
    ax1.plot([], [], "o", color="tab:red", label=f"violation, (Z) held (runs: {n_viol})")
    late_label = f"violation, (Z) held at the report, not at delivery (runs: {n_late})"
    ax1.plot([], [], "o", color="tab:purple", label=late_label)
    ax1.plot([], [], "o", color="tab:orange", label=f"violation, (Z) broken (runs: {n_exc})")
    ax1.legend(fontsize=8, loc="best")
    ax1.set_title(
        f"chaos campaign: {len(records)} runs; a run appears under every kind that fired in it",
        fontsize=10,
    )
    for r in records:
        for e in r.get("events") or ():
            if not e.get("fired") or not e.get("max_cmd_gap_s"):
                continue  # no two commands overlap its window (e.g. the run had ended)
            x = cols.index(e["kind"]) + rng.uniform(-0.25, 0.25)
            color = "tab:red" if unexcused(r) else ("tab:purple" if late(r) else "0.35")
            ax2.plot(x, e["max_cmd_gap_s"], "o", ms=4, alpha=0.7, color=color)
    ax2.axhline(watchdog_s, color="k", ls="--", lw=0.9, label=f"drive watchdog {watchdog_s:g} s")
    ax2.set_xticks(range(len(cols)), cols)
    ax2.set_xlim(-0.6, len(cols) - 0.4)
    ax2.set_yscale("log")
    ticks = [0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0]
    ax2.set_yticks(ticks, [f"{v:g}" for v in ticks])
    ax2.yaxis.set_minor_formatter(NullFormatter())
    ax2.set_ylabel("longest command gap the world saw (s, log)")
    ax2.set_title(
        "per event, from its start to 2 s after its end (overlapping events share a gap;"
        " red / purple: in a run with a violation, (Z) held / late)",
        fontsize=10,
    )
    ax2.legend(fontsize=8, loc="upper right")
    plots.save(fig, path)
    return path
