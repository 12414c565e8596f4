"""The paper's numerical experiment: the same scenario for several β (Fig. 5/6).

Single integrator, filter and simulation at 100 Hz, ε = 0.25 m, γ = 0.29 m,
estimate biased by −ε in x₂, a path that violates safety if followed.

Two sweeps, each with its own table and figures:

- ``paper`` (the default, first): the paper's setting — the follower *without*
  the progress check (``follower.blocked_time_s`` off whatever the scenario
  says), so a β that cannot slide along the wall it is pushed onto stays stuck;
- ``progress_check``: the same runs with the follower's progress check
  (the scenario's ``follower.blocked_time_s``, else
  :data:`PROGRESS_CHECK_S`), which skips the part of the path the filter does
  not let the robot follow.

Writes ``results.json`` (``{"runs": [...paper...], "runs_progress_check":
[...], "sweeps": {name: {"blocked_time_s", "runs"}}}``; each run ``{"beta",
"outcome", "min_true_h_m", "time_s", …}``), ``beta_sweep.png`` /
``beta_sweep_h.png`` (paper: trajectories with the safety margin dashed and a
zoom on the narrow part; true h over time per β) and
``beta_sweep_progress.png`` / ``beta_sweep_progress_h.png`` (progress check).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from pydantic import ValidationError

from safenav.errors import ConfigError
from safenav.io import atomic_write_json
from sim import plots
from sim.run import Prepared, RunResult, prepare, run
from sim.scenario import Scenario, SweepSpec, load_scenario, scenario_path

log = logging.getLogger(__name__)
DEFAULT_SCENARIO = "beta_sweep"
#: The progress check's time when the scenario sets none, s (Nav2-like).
PROGRESS_CHECK_S = 3.0


@dataclass(frozen=True)
class Sweep:
    """One labelled sweep: which follower, and the file names of its figures."""

    name: str
    title: str
    blocked_time_s: float | None
    figure_stem: str


def sweeps(scn: Scenario) -> tuple[Sweep, Sweep]:
    """The paper's sweep (no progress check) first, then the progress-check sweep."""
    blocked = scn.follower.blocked_time_s or PROGRESS_CHECK_S
    return (
        Sweep("paper", "paper's setting: follower without progress check", None, "beta_sweep"),
        Sweep(
            "progress_check",
            f"follower with progress check (blocked_time_s = {blocked:g} s)",
            blocked,
            "beta_sweep_progress",
        ),
    )


def with_follower(scn: Scenario, blocked_time_s: float | None) -> Scenario:
    """``scn`` with the follower's progress check set to ``blocked_time_s`` (None: off)."""
    fol = scn.follower.model_copy(update={"blocked_time_s": blocked_time_s})
    return scn.model_copy(update={"follower": fol})


OUTCOME_MARK = {
    "reached": ("o", "tab:green"),
    "stuck": ("X", "tab:orange"),
    "violated": ("*", "tab:red"),
}


def run_sweep(
    scn: Scenario, betas: list[float] | None = None, *, echo: bool = True
) -> tuple[Prepared, list[RunResult]]:
    prep = prepare(scn)
    results = []
    for beta in betas if betas is not None else scn.sweep.betas:
        t0 = time.perf_counter()
        res = run(
            prep, filter_spec=scn.filter.model_copy(update={"beta": beta}), labels={"beta": beta}
        )
        res.labels["wall_s"] = round(time.perf_counter() - t0, 3)
        results.append(res)
        if echo:
            print(
                f"  β = {beta:4.2f}: {res.outcome:8s} min true h {res.min_true_h_m * 1e3:8.1f} mm"
                f"  t = {res.time_s:6.1f} s",
                flush=True,
            )
    return prep, results


def table(results: list[RunResult]) -> str:
    head = (
        f"{'β':>5} | {'outcome':8} | {'min true h (mm)':>15} | {'min x̂ h (mm)':>13} |"
        f" {'time (s)':>8}"
    )
    rows = [
        f"{r.labels['beta']:5.2f} | {r.outcome:8} | {r.min_true_h_m * 1e3:15.1f} |"
        f" {r.min_estimate_h_m * 1e3:13.1f} | {r.time_s:8.1f}"
        for r in results
    ]
    lines = [head, "-" * len(head), *rows]
    return "\n".join(lines)


def figure(
    prep: Prepared,
    results: list[RunResult],
    out: Path,
    *,
    stem: str = "beta_sweep",
    label: str = "",
) -> list[Path]:
    """``out/<stem>.png`` (trajectories) and ``out/<stem>_h.png`` (true h over time)."""
    scn = prep.scenario
    suffix = f" — {label}" if label else ""
    eps, gamma = scn.filter.epsilon_m, scn.filter.gamma_m
    cmap = plt.get_cmap("viridis")
    n = len(results)
    zoom = scn.sweep.zoom
    fig, axes = plt.subplots(
        1, 2 if zoom else 1, figsize=(15 if zoom else 9, 6), constrained_layout=True, squeeze=False
    )
    for k, ax in enumerate(axes[0]):
        plots.draw_geometry(ax, prep.world.obstacles, facecolor="0.25", edgecolor="0.1", lw=0.5)
        plots.draw_margins(ax, prep.world, [gamma, gamma + eps], ["--", ":"])
        ax.plot(
            prep.path[:, 0], prep.path[:, 1], color="0.5", lw=1.2, label="path (followed with x̂)"
        )
        for i, r in enumerate(results):
            c = cmap(i / max(n - 1, 1))
            ax.plot(
                r.x_m[:, 0],
                r.x_m[:, 1],
                color=c,
                lw=1.3,
                label=f"β = {r.labels['beta']:.2f}: {r.outcome}",
            )
            m, mc = OUTCOME_MARK[r.outcome]
            if r.outcome == "violated" and r.first_violation is not None:
                j = int(np.argmin(r.true_h_m))
                ax.plot(r.x_m[j, 0], r.x_m[j, 1], m, color=mc, ms=12, mec="k", zorder=5)
            else:
                ax.plot(r.end[0], r.end[1], m, color=mc, ms=9, mec="k", zorder=5)
        ax.plot(*scn.start, "ks", ms=6)
        ax.plot(*scn.goal, "k*", ms=12)
        ax.set_aspect("equal")
        if k == 0:
            x0, y0, x1, y1 = prep.world.bounds
            ax.set_xlim(x0, x1)
            ax.set_ylim(y0, y1)
            ax.set_title(
                f"{scn.name}{suffix}\ntrue trajectories x (estimate x̂ = x + e, e = bias)\n"
                f"dashed: d = γ = {gamma} m (safety margin), dotted: d = γ + ε"
            )
            ax.legend(loc="lower left", fontsize=7)
        else:
            assert zoom is not None
            ax.set_xlim(zoom[0], zoom[2])
            ax.set_ylim(zoom[1], zoom[3])
            ax.set_title("zoom on the narrow part (★ violation, ✕ stuck, ● reached)")
        ax.set_xlabel("x₁ (m)")
        ax.set_ylabel("x₂ (m)")
    p1 = out / f"{stem}.png"
    plots.save(fig, p1)

    fig, ax = plt.subplots(figsize=(9, 4), constrained_layout=True)
    for i, r in enumerate(results):
        ax.plot(
            r.t_s,
            r.true_h_m * 1e3,
            color=cmap(i / max(n - 1, 1)),
            label=f"β = {r.labels['beta']:.2f}",
        )
    ax.axhline(0, color="r", lw=0.8)
    ax.set_ylim(-300, 300)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("true h(x) = d(x) − γ (mm)")
    ax.set_title(
        "true safety margin over time (below 0 = violation)" + (f"\n{label}" if label else "")
    )
    ax.legend(fontsize=7, ncol=4)
    p2 = out / f"{stem}_h.png"
    plots.save(fig, p2)
    return [p1, p2]


def checked_betas(betas: list[float] | None) -> list[float] | None:
    """``betas`` (``--betas``) as the scenario's sweep section would take them: each in the
    filter's range [0, 2]; ConfigError naming ``--betas`` and the value otherwise."""
    if betas is None:
        return None
    try:
        return SweepSpec(betas=betas).betas
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        raise ConfigError(
            f"each β must be in [0, 2] (the filter's range): {err['msg'].lower()}",
            field="--betas",
            value=err.get("input"),
        ) from None


def main(scenario: str | None, out: Path, betas: list[float] | None = None) -> dict[str, Any]:
    """Both sweeps (see the module docstring): print the tables, write JSON and figures.
    ``betas`` are checked before anything runs or prints (:func:`checked_betas`)."""
    betas = checked_betas(betas)
    path = scenario_path(scenario, DEFAULT_SCENARIO)
    scn = load_scenario(path)
    print(
        f"β-sweep on {path} ({scn.filter.rate_hz:g} Hz, ε = {scn.filter.epsilon_m} m,"
        f" γ = {scn.filter.gamma_m} m)"
    )
    out.mkdir(parents=True, exist_ok=True)
    doc: dict[str, Any] = {
        "experiment": "beta-sweep",
        "scenario": str(path),
        "filter": scn.filter.model_dump(),
        "localization": scn.localization.model_dump(),
        "sweeps": {},
        "figures": [],
    }
    for sw in sweeps(scn):
        print(f"\n{sw.title}:")
        prep, results = run_sweep(with_follower(scn, sw.blocked_time_s), betas)
        print(table(results))
        runs = [r.summary() for r in results]
        doc["sweeps"][sw.name] = {
            "title": sw.title,
            "blocked_time_s": sw.blocked_time_s,
            "runs": runs,
        }
        figs = figure(prep, results, out, stem=sw.figure_stem, label=sw.title)
        doc["figures"] += [p.name for p in figs]
    doc["runs"] = doc["sweeps"]["paper"]["runs"]
    doc["runs_progress_check"] = doc["sweeps"]["progress_check"]["runs"]
    atomic_write_json(out / "results.json", doc)
    print(f"wrote {out / 'results.json'} and {', '.join(doc['figures'])} in {out}")
    return doc
