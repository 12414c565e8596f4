"""The paper's robot experiment (Fig. 7): nominal against robust filter, in simulation.

The scenario (``sim/scenarios/robot_fig7.yaml``): path following and filter at
10 Hz on a base with inertia, ε = 0.25 m, β = 0.95, γ = 0.5 m, an error model
fitted to the shipped localization series, and an oil spill reported across
the planned path part-way through the run. Every configuration runs on the
same scenario and the same error realization (same seed). Writes
``results.json`` (``{"runs": [{"filter", "outcome", "min_true_h_m",
"min_estimate_h_m", "true_violation", "estimate_violation", …}]}``),
``robot_fig7.png`` (true and estimated trajectories, zone, safety margin
dashed, the points where x and where x̂ first left the safe set) and
``robot_fig7_h.png`` (h of x and of x̂ over time).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from robot.safety_filter.config import V_MAX_OPTIONS, FilterConfig
from safenav.errors import ConfigError
from safenav.io import atomic_write_json
from sim import plots
from sim.run import Prepared, RunResult, prepare, run
from sim.scenario import Scenario, load_scenario, scenario_path

log = logging.getLogger(__name__)
DEFAULT_SCENARIO = "robot_fig7"
PAPER_EPSILON_M = 0.25
PAPER_BETA = 0.95

#: Filter configurations by name: updates of the scenario's FilterConfig.
CONFIGS: dict[str, dict[str, Any]] = {
    "nominal": {"epsilon_m": 0.0, "beta": 0.0},
    "robust": {"epsilon_m": PAPER_EPSILON_M, "beta": PAPER_BETA},
    "beta_2.0": {"epsilon_m": PAPER_EPSILON_M, "beta": 2.0},
    "ball": {"epsilon_m": PAPER_EPSILON_M, "beta": 0.0, "constraint": "ball"},
    "local_beta": {"epsilon_m": PAPER_EPSILON_M, "beta": PAPER_BETA, "constraint": "local_beta"},
    "latency_aware": {"epsilon_m": PAPER_EPSILON_M, "beta": PAPER_BETA, "latency_aware": True},
    "sampled_data": {"epsilon_m": PAPER_EPSILON_M, "beta": PAPER_BETA, "sampled_data": True},
    "ball+latency+sampled": {
        "epsilon_m": PAPER_EPSILON_M,
        "beta": 0.0,
        "constraint": "ball",
        "latency_aware": True,
        "sampled_data": True,
    },
    # the braking check: every command is one the robot can still stop safely after
    "braking": {
        "epsilon_m": PAPER_EPSILON_M,
        "beta": PAPER_BETA,
        "latency_aware": True,
        "braking": True,
    },
    "ball+braking": {
        "epsilon_m": PAPER_EPSILON_M,
        "beta": 0.0,
        "constraint": "ball",
        "latency_aware": True,
        "braking": True,
    },
    # the unmapped-obstacles campaign: the paper's nominal and robust filters and the
    # certified one (latency + braking), each on the map alone and with the lidar's scan
    # (``sources: lidar``: the scenario's lidar as the filter's laser_scan source)
    "certified": {
        "epsilon_m": PAPER_EPSILON_M,
        "beta": PAPER_BETA,
        "latency_aware": True,
        "braking": True,
    },
    "nominal+scan": {"epsilon_m": 0.0, "beta": 0.0, "sources": "lidar"},
    "robust+scan": {"epsilon_m": PAPER_EPSILON_M, "beta": PAPER_BETA, "sources": "lidar"},
    "certified+scan": {
        "epsilon_m": PAPER_EPSILON_M,
        "beta": PAPER_BETA,
        "latency_aware": True,
        "braking": True,
        "sources": "lidar",
    },
}
#: The configurations of ``safenav experiment unmapped`` (sim/experiments/unmapped.py).
UNMAPPED_CONFIGS = (
    "nominal", "nominal+scan", "robust", "robust+scan", "certified", "certified+scan"
)  # fmt: skip
ROBOT_CONFIGS = ("nominal", "robust")


#: A configuration with a timed option on a scenario without ``filter.v_max_mps`` bounds the
#: speed at this multiple of the follower's speed (the solver then enforces it).
SPEED_BOUND_FACTOR = 1.2


def filter_for(scn: Scenario, name: str) -> FilterConfig:
    """The scenario's filter with configuration ``name`` (see :data:`CONFIGS`), validated.

    The timed options need a speed bound V; where the scenario sets none,
    V = :data:`SPEED_BOUND_FACTOR` × the follower's speed.
    """
    if name not in CONFIGS:
        raise ConfigError(f"unknown configuration; known: {', '.join(CONFIGS)}", value=name)
    changes = dict(CONFIGS[name])
    # a configuration reads the robot's scan only when it says so (``sources: lidar``)
    changes["sources"] = lidar_sources(scn) if changes.get("sources") == "lidar" else []
    timed = any(changes.get(k) for k in V_MAX_OPTIONS)
    if timed and scn.filter.v_max_mps is None:
        changes["v_max_mps"] = SPEED_BOUND_FACTOR * scn.follower.speed_mps
    return scn.filter.replace(**changes)


def lidar_sources(scn: Scenario) -> list[dict[str, Any]]:
    """The filter's source for the scenario's lidar: the scenario filter's own ``laser_scan``
    source of that name if it has one, else one whose noise bound is twice the lidar's and
    whose timeout is three scan periods."""
    lidar = scn.lidar
    if lidar is None:
        raise ConfigError(f"{scn.name}: a '+scan' configuration needs a lidar section")
    own = [s.model_dump() for s in scn.filter.sources if s.name == lidar.source]
    return own or [
        {
            "name": lidar.source,
            "kind": "laser_scan",
            "noise_m": max(2.0 * lidar.noise_m, 0.005),
            "timeout_s": 3.0 / lidar.rate_hz,
        }
    ]


def run_configs(
    prep: Prepared, names: tuple[str, ...] | list[str], *, seed: int | None = None
) -> list[RunResult]:
    """Every configuration on the same scenario and error realization (``seed``)."""
    scn = prep.scenario
    return [
        run(prep, filter_spec=filter_for(scn, n), seed=seed, labels={"filter": n}) for n in names
    ]


def table(results: list[RunResult]) -> str:
    head = (
        f"{'filter':22} | {'outcome':8} | {'min h(x) mm':>11} | {'min h(x̂) mm':>11} |"
        f" {'x left C':8} | {'x̂ left C':8} | {'time s':>6}"
    )
    rows = [
        f"{r.labels['filter']:22} | {r.outcome:8} | {r.min_true_h_m * 1e3:11.1f} |"
        f" {r.min_estimate_h_m * 1e3:11.1f} | {'yes' if r.violated else 'no':8} |"
        f" {'yes' if r.min_estimate_h_m < 0 else 'no':8} | {r.time_s:6.1f}"
        for r in results
    ]
    return "\n".join([head, "-" * len(head), *rows])


def figure(prep: Prepared, results: list[RunResult], out: Path) -> list[Path]:
    """Fig. 7-style map panels (one per configuration) and the h(t) plot."""
    scn = prep.scenario
    gamma = scn.filter.gamma_m
    world_z = prep.world.with_zones([z.polygon for z in prep.zones])
    x0, y0, x1, y1 = prep.world.bounds
    n = len(results)
    w = 7.0 * (x1 - x0) / max(y1 - y0, 1e-9)
    fig, axes = plt.subplots(
        n,
        1,
        figsize=(min(w, 12.0), 0.5 + 6.2 * n * min(1.0, 12.0 / w) / 1.15),
        constrained_layout=True,
        squeeze=False,
    )
    for ax, r in zip(axes[:, 0], results, strict=True):
        plots.draw_geometry(ax, prep.world.obstacles, facecolor="0.3", edgecolor="0.1", lw=0.5)
        for tz in r.zones:
            plots.draw_geometry(
                ax,
                tz.polygon,
                facecolor="#f4a259",
                edgecolor="#b5651d",
                lw=1.0,
                alpha=0.8,
                hatch="///",
            )
            c = tz.polygon.centroid
            ax.text(
                c.x,
                c.y,
                f"oil spill\nreported\nt = {tz.appear_s:g} s",
                ha="center",
                va="center",
                fontsize=7.5,
                color="0.1",
            )
        plots.draw_margins(ax, world_z, [gamma], ["--"])
        for i, (t_plan, p) in enumerate(r.plans):
            ax.plot(
                p[:, 0],
                p[:, 1],
                color="0.55",
                lw=1.0,
                ls="-" if i == 0 else "-.",
                label="planned path" if i == 0 else f"replanned (t = {t_plan:.1f} s)",
            )
        ax.plot(
            r.xhat_m[:, 0], r.xhat_m[:, 1], color="tab:blue", lw=0.7, alpha=0.6, label="estimate x̂"
        )
        ax.plot(
            r.x_m[:, 0],
            r.x_m[:, 1],
            color="tab:red" if r.violated else "tab:green",
            lw=1.8,
            label="true position x",
        )
        if r.zones:
            k = int(np.searchsorted(r.t_s, r.zones[0].appear_s))
            if k < len(r.t_s):
                ax.plot(
                    *r.x_m[k], "o", color="k", ms=5, zorder=6, label="x when the zone is reported"
                )
        if r.first_violation is not None:
            _, vx, vy = r.first_violation
            ax.plot(vx, vy, "*", color="red", mec="k", ms=15, zorder=7, label="x leaves C")
        if r.first_estimate_violation is not None:
            _, vx, vy = r.first_estimate_violation
            ax.plot(vx, vy, "D", color="gold", mec="k", ms=8, zorder=7, label="x̂ leaves C")
        ax.plot(*scn.start, "ks", ms=6)
        ax.plot(*scn.goal, "k*", ms=12)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xlabel("x₁ (m)")
        ax.set_ylabel("x₂ (m)")
        fs = filter_for(scn, r.labels["filter"]) if r.labels["filter"] in CONFIGS else scn.filter
        ax.set_title(
            f"{r.labels['filter']} filter (ε = {fs.epsilon_m:g} m, β = {fs.beta:g}): "
            f"{r.outcome}, min h(x) = {r.min_true_h_m * 1e3:.0f} mm, "
            f"min h(x̂) = {r.min_estimate_h_m * 1e3:.0f} mm",
            fontsize=10,
        )
        ax.legend(loc="lower right", fontsize=7, ncol=2, framealpha=0.9)
    fig.suptitle(
        f"{scn.name}: filter and path following at {scn.filter.rate_hz:g} Hz, base with inertia; "
        f"dashed: d = γ = {gamma} m (boundary of the safe set C)",
        fontsize=10,
    )
    p1 = out / "robot_fig7.png"
    plots.save(fig, p1)

    fig, ax = plt.subplots(figsize=(10, 4), constrained_layout=True)
    colors = plt.get_cmap("tab10")
    for i, r in enumerate(results):
        ax.plot(
            r.t_s, r.true_h_m * 1e3, color=colors(i), lw=1.5, label=f"{r.labels['filter']}: h(x)"
        )
        ax.plot(
            r.t_s,
            r.estimate_h_m * 1e3,
            color=colors(i),
            lw=0.9,
            ls=":",
            label=f"{r.labels['filter']}: h(x̂)",
        )
    for tz in prep.zones:
        ax.axvline(tz.appear_s, color="#b5651d", lw=0.8, ls="--")
    ax.axhline(0, color="r", lw=0.8)
    ax.set_ylim(-400, 1400)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("h = d − γ (mm)")
    ax.set_title(
        "safety margin of the true position and of the estimate (below 0: outside C);"
        " brown: zone reported"
    )
    ax.legend(fontsize=8, ncol=2)
    p2 = out / "robot_fig7_h.png"
    plots.save(fig, p2)
    return [p1, p2]


def main(
    scenario: str | None, out: Path, configs: list[str] | None = None, seed: int | None = None
) -> dict[str, Any]:
    path = scenario_path(scenario, DEFAULT_SCENARIO)
    scn = load_scenario(path)
    names = list(configs or ROBOT_CONFIGS)
    for n in names:
        filter_for(scn, n)
    print(
        f"robot experiment on {path} (filter {scn.filter.rate_hz:g} Hz, sim {scn.run.rate_hz:g} Hz,"
        f" γ = {scn.filter.gamma_m} m, plant {scn.plant.model}, seed"
        f" {scn.run.seed if seed is None else seed})"
    )
    prep = prepare(scn)
    results = run_configs(prep, names, seed=seed)
    print(table(results))
    out.mkdir(parents=True, exist_ok=True)
    figs = figure(prep, results, out)
    doc = {
        "experiment": "robot",
        "scenario": str(path),
        "seed": scn.run.seed if seed is None else seed,
        "plant": scn.plant.model_dump(),
        "localization": scn.localization.model_dump(),
        "runs": [
            {**r.summary(), "filter_spec": filter_for(scn, r.labels["filter"]).model_dump()}
            for r in results
        ],
        "figures": [p.name for p in figs],
    }
    atomic_write_json(out / "results.json", doc)
    print(f"wrote {out / 'results.json'} and {', '.join(str(p) for p in figs)}")
    return doc
