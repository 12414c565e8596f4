"""What the map does not show: nominal, robust and certified filters, each with and without
the robot's scan, against unmapped obstacles (``safenav experiment unmapped``).

The Monte Carlo campaign (:mod:`sim.experiments.monte_carlo`: seeded runs, resumable,
records appended as they finish, the summary written atomically) on the scenarios with
``obstacles:`` and a ``lidar:`` — by default ``fig1_person`` (a person steps into the
route) and ``aisle_pallet`` (a pallet missing from the map) — over the configurations
:data:`sim.experiments.robot.UNMAPPED_CONFIGS`. Writes ``runs.jsonl``, ``summary.json``,
``monte_carlo.png`` and ``unmapped.png`` (per configuration: the runs that violated
against the unmapped obstacles, against anything, and that reached the goal; the smallest
true h against the obstacles) in ``--out``, and prints the table.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sim.experiments import monte_carlo
from sim.experiments.robot import UNMAPPED_CONFIGS
from sim.scenario import scenario_path

DEFAULT_SCENARIOS = ("fig1_person", "aisle_pallet")


def table(rows: list[dict[str, Any]]) -> str:
    head = (
        f"{'scenario':13} | {'config':15} | {'runs':>4} | {'viol. obstacle':>14} |"
        f" {'viol. any':>9} | {'min h obst. mm':>14} | {'p5 mm':>7} | {'reached':>7} |"
        f" {'stuck':>5} | {'stale src':>9}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        h = r.get("min_obstacle_h_m") or {}
        n = r["runs"]
        viol = round(r["violation_rate_true"] * n)
        vo = r.get("obstacle_violation_runs", 0)
        lines.append(
            f"{r['scenario']:13} | {r['config']:15} | {n:4d} | {vo:6d} ({100 * vo / n:4.0f}%) |"
            f" {viol:9d} | {monte_carlo._f(h.get('min'), 1e3, '14.1f')} |"
            f" {monte_carlo._f(h.get('p5'), 1e3, '7.1f')} | {r['success_rate'] * 100:6.1f}% |"
            f" {r['stuck_rate'] * 100:4.0f}% | {r.get('source_stop_runs', 0):9d}"
        )
    return "\n".join(lines)


def figure(rows: list[dict[str, Any]], records: list[dict[str, Any]], out: Path) -> Path:
    """``out/unmapped.png`` (module docstring)."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    scns = list(dict.fromkeys(r["scenario"] for r in rows))
    fig, axes = plt.subplots(
        len(scns), 2, figsize=(13, 4.0 * len(scns)), constrained_layout=True, squeeze=False
    )
    for (ax1, ax2), sname in zip(axes, scns, strict=True):
        rs = [r for r in rows if r["scenario"] == sname]
        names = [r["config"] for r in rs]
        xs = np.arange(len(rs))
        w = 0.27
        series = [
            ("violated vs unmapped obstacles",
             [r.get("obstacle_violation_runs", 0) / r["runs"] for r in rs], "tab:red"),
            ("violated (anything)", [r["violation_rate_true"] for r in rs], "darkred"),
            ("reached the goal", [r["success_rate"] for r in rs], "tab:green"),
        ]  # fmt: skip
        for i, (lab, vals, col) in enumerate(series):
            ax1.bar(xs + (i - 1) * w, np.array(vals) * 100, w, label=lab, color=col)
        ax1.set_xticks(xs, names, rotation=20, ha="right", fontsize=8)
        ax1.set_ylabel("% of runs")
        ax1.set_ylim(0, 119)
        ax1.set_title(f"{sname}: {rs[0]['runs']} seeded runs per configuration", fontsize=10)
        ax1.legend(fontsize=7, loc="upper center", ncol=3)
        data = [
            [
                1e3 * x["min_obstacle_h_m"]
                for x in records
                if (x["scenario"], x["config"]) == (sname, c)
                and x.get("min_obstacle_h_m") is not None
            ]
            for c in names
        ]
        ax2.boxplot(data, whis=(0, 100))
        ax2.set_xticks(xs + 1, names, rotation=20, ha="right", fontsize=8)
        ax2.axhline(0, color="r", lw=0.8)
        ax2.set_ylabel("min over the run of h against the obstacles (mm)")
        ax2.set_title(f"{sname}: true margin to what the map does not show", fontsize=10)
    path = out / "unmapped.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(
    scenario: str | None,
    out: Path,
    *,
    runs: int = 50,
    workers: int = 2,
    configs: list[str] | None = None,
) -> dict[str, Any]:
    paths = (
        [scenario_path(scenario)]
        if scenario
        else [scenario_path(None, s) for s in DEFAULT_SCENARIOS]
    )
    names = list(configs or UNMAPPED_CONFIGS)
    doc = monte_carlo.campaign(paths, out, runs=runs, workers=workers, configs=names, echo=False)
    rows = doc["summary"]
    wanted = {(r["scenario"], r["config"]) for r in rows}
    records = [
        x
        for x in monte_carlo.read_runs(out / "runs.jsonl")
        if (x["scenario"], x["config"]) in wanted
    ]
    figure(rows, records, out)
    print(table(rows))
    print(f"wrote {out / 'summary.json'}, {out / 'unmapped.png'} ({doc['runs_total']} runs)")
    return doc
