"""The results of a run of the stack: ``results.json`` and the figure ``run.png``."""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import Polygon

from app.monitor import Monitor, filter_config_reported
from safenav.errors import SafenavError
from sim import plots
from sim.fleet_outcomes import Collision, DeadlockRule, DeadlockWatch, separations
from sim.run import fleet_outcome
from sim.scenario import RobotSpec, Scenario
from sim.world import World, build_world, true_distance_at, zones_of

log = logging.getLogger(__name__)


#: The outcome of a run whose world had not finished when the stack stopped: on Ctrl-C
#: (``interrupted``) or at the launcher's own time limit.
UNFINISHED = ("interrupted", "stuck")


def finite_min(values: Any) -> float | None:
    """The least finite value, or None when there is none (a run stopped before its
    world recorded a sample: results.json holds no NaN)."""
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.min()) if a.size else None


def least_known(values: Sequence[float | None]) -> float | None:
    """The least of the values that are known (None: none is)."""
    known = [v for v in values if v is not None]
    return min(known) if known else None


def metres(v: float | None) -> str:
    """A distance for the console: ``0.123 m``, or ``n/a`` when none was recorded."""
    return "n/a" if v is None else f"{v:.3f} m"


def results(
    scn: Scenario,
    path: Path,
    out: Path,
    mon: Monitor,
    codes: dict[str, int],
    *,
    unfinished: str = "stuck",
) -> dict[str, Any]:
    """The run's results from the world's record (truth: map ∪ zones active at t);
    ``unfinished`` is the outcome if the world had not finished."""
    doc, rec, world = robot_results(scn, out / "trajectory.json", mon, out, unfinished=unfinished)
    doc = {"scenario": str(path), **doc, "exit_codes": codes}
    plans = [np.asarray(m.poses, dtype=float) for _t, m in mon.path_history]
    unique = [p for i, p in enumerate(plans) if i == 0 or not np.array_equal(p, plans[i - 1])]
    t, x, xh, h = _arrays(rec)
    _figure(scn, world, (t, x, xh, h), out / "run.png", plans=unique)
    doc["figure"] = "run.png"
    return doc


def _arrays(
    rec: dict[str, Any],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t = np.asarray(rec["t_s"], dtype=float)
    x = np.asarray(rec["x_m"], dtype=float).reshape(-1, 2)
    xh = np.asarray(rec["xhat_m"], dtype=float).reshape(-1, 2)
    h = np.asarray(rec["true_h_m"], dtype=float) if len(t) else np.array([math.nan])
    return t, x, xh, h


def robot_results(
    scn: Scenario,
    rec_path: Path,
    mon: Monitor,
    out: Path,
    world: World | None = None,
    *,
    unfinished: str = "stuck",
) -> tuple[dict[str, Any], dict[str, Any], World]:
    """One robot's results from its world's record: ``(summary, record, world)``. A world
    that had not finished gives ``unfinished`` (``violated`` wins: a true h < 0 was seen)."""
    if unfinished not in UNFINISHED:
        raise ValueError(f"unfinished must be one of {UNFINISHED} (got {unfinished!r})")
    if not rec_path.is_file():
        raise SafenavError(f"the world wrote no trajectory ({rec_path}); see {out / 'logs'}")
    rec = json.loads(rec_path.read_text())
    t, _x, xh, h = _arrays(rec)
    world = world if world is not None else build_world(scn.map, scn)
    zones = zones_of(scn)
    he = (
        true_distance_at(world, zones, t, xh[:, 0], xh[:, 1]) - scn.filter.gamma_m
        if len(t)
        else np.array([math.nan])
    )
    min_h = finite_min(h)
    violated = min_h is not None and min_h < 0
    outcome = rec.get("outcome") or ("violated" if violated else unfinished)
    f = mon.filter
    doc: dict[str, Any] = {
        "outcome": outcome,
        "world_outcome": mon.world.outcome if mon.world else None,
        "min_true_h_m": min_h,
        # against the scenario's unmapped obstacles alone (None: it has none)
        "min_obstacle_h_m": rec.get("min_obstacle_h_m"),
        "min_estimate_h_m": finite_min(he),
        "true_violation": violated,
        "time_s": float(t[-1]) if len(t) else 0.0,
        "samples": len(t),
        "filter_status": f.model_dump(mode="json") if f else None,
        # what the filter node reported it runs, and the plant the world ran
        "filter_config": filter_config_reported(f),
        "plant": rec.get("plant"),
    }
    return doc, rec, world


def fleet_results(
    scn: Scenario,
    out: Path,
    tasks: Sequence[RobotSpec],
    monitors: Mapping[str, Monitor],
    codes: dict[str, int],
    *,
    unfinished: str = "stuck",
    aware: bool = True,
    deadlock: Sequence[str] | None = None,
) -> dict[str, Any]:
    """A fleet's results: one record per robot (``robots``, with ``min_separation_m``: its
    true distance to the nearest robot minus both radii), the fleet's totals, its
    ``collisions`` (pairs closer than their radii, with when; a collision is a violation),
    a ``deadlock`` (:mod:`sim.fleet_outcomes`, judged on the records; ``deadlock`` is the
    group the launcher saw stall, if it stopped the run for it) and whether the robots
    saw each other (``awareness``); one figure of every robot."""
    world = build_world(scn.map, scn)
    robots: list[dict[str, Any]] = []
    trajs: dict[str, dict[str, Any]] = {}
    radii: dict[str, float] = {}
    for task in tasks:
        rec_path = out / "robots" / task.name / "trajectory.json"
        doc, rec, _ = robot_results(
            scn, rec_path, monitors[task.name], out, world, unfinished=unfinished
        )
        trajs[task.name] = rec
        radii[task.name] = radius_of(doc["filter_config"], scn)
        robots.append(
            {
                "robot": task.name,
                "start_xy_m": list(task.start),
                "goal_xy_m": list(task.goal),
                "cooperative": task.cooperative,
                "outcome": doc["outcome"],
                "min_true_h_m": doc["min_true_h_m"],
                "min_estimate_h_m": doc["min_estimate_h_m"],
                "true_violation": doc["true_violation"],
                "time_s": doc["time_s"],
                "samples": doc["samples"],
                "filter_config": doc["filter_config"],
                "plant": doc["plant"],
                "filter_counts": (doc["filter_status"] or {}).get("counts"),
                "radius_m": radii[task.name],
            }
        )
    grid, pos = common_grid(trajs)
    least, hits = separations(grid, pos, radii) if pos else ({}, [])
    reached_at = {
        r["robot"]: (float(r["time_s"]) if r["outcome"] == "reached" else None) for r in robots
    }
    group = stalled_group(grid, pos, radii, reached_at, scn) if len(pos) > 1 else None
    if group is None and deadlock:
        group = sorted(deadlock)
    collided = {n for c in hits for n in (c.a, c.b)}
    for r in robots:
        sep = least.get(r["robot"])
        r["min_separation_m"] = None if sep is None or not math.isfinite(sep) else round(sep, 4)
        r["collided"] = r["robot"] in collided
        if r["collided"]:
            r["outcome"] = "violated"  # it drove into another robot
        elif group is not None and r["robot"] in group and r["outcome"] in UNFINISHED:
            r["outcome"] = "deadlock"
    approach = closest_approach(trajs)
    outcomes = [r["outcome"] for r in robots]
    violated = any(r["true_violation"] for r in robots) or bool(hits)
    outcome = fleet_outcome(violated, hits, group is not None, outcomes)
    if outcome == "stuck" and "interrupted" in outcomes:
        outcome = "interrupted"
    doc = {
        "scenario": scn.name,
        "awareness": aware,
        "robots": robots,
        "fleet": {
            "robots": len(robots),
            "reached": outcomes.count("reached"),
            "stuck": outcomes.count("stuck"),
            "violated": outcomes.count("violated"),
            "deadlocked": outcomes.count("deadlock"),
            "true_violation": violated,
            "min_true_h_m": least_known([r["min_true_h_m"] for r in robots]),
            "min_separation_m": least_known([r["min_separation_m"] for r in robots]),
            "time_s": max(r["time_s"] for r in robots),
            "closest_approach": approach,
            "collisions": [c.record() for c in hits],
            "deadlock": None if group is None else {"robots": group},
        },
        # the fleet's outcome: violated if a robot was or two collided, deadlock if a group
        # stalled, reached if all were, interrupted if the run was, else stuck
        "outcome": outcome,
        "min_true_h_m": least_known([r["min_true_h_m"] for r in robots]),
        "true_violation": violated,
        "exit_codes": codes,
        "figure": "run.png",
    }
    _fleet_figure(scn, world, trajs, approach, out / "run.png", collisions=hits, aware=aware)
    return doc


def radius_of(filter_config: Mapping[str, Any] | None, scn: Scenario) -> float:
    """A robot's footprint radius (m): what its filter reported it runs, else the scenario's
    (``radius_m``, else γ)."""
    if filter_config:
        r = filter_config.get("radius_m")
        if isinstance(r, int | float):
            return float(r)
        g = filter_config.get("gamma_m")
        if isinstance(g, int | float):
            return float(g)
    return scn.filter.radius


def common_grid(
    trajs: Mapping[str, Mapping[str, Any]], rate_hz: float = 20.0
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Every robot's true positions resampled on one time base (``rate_hz``) from the latest
    start to the latest end; a robot that is done stands where it ended."""
    names = [n for n, r in trajs.items() if len(r["t_s"]) > 1]
    if not names:
        return np.zeros(0), {}
    t0 = max(float(trajs[n]["t_s"][0]) for n in names)
    t1 = max(float(trajs[n]["t_s"][-1]) for n in names)
    grid = np.arange(t0, t1 + 0.5 / rate_hz, 1.0 / rate_hz)
    pos = {}
    for n in names:
        t = np.asarray(trajs[n]["t_s"], dtype=float)
        x = np.asarray(trajs[n]["x_m"], dtype=float).reshape(-1, 2)
        pos[n] = np.stack((np.interp(grid, t, x[:, 0]), np.interp(grid, t, x[:, 1])), axis=1)
    return grid, pos


def stalled_group(
    grid: np.ndarray,
    pos: Mapping[str, np.ndarray],
    radii: Mapping[str, float],
    reached_at: Mapping[str, float | None],
    scn: Scenario,
) -> list[str] | None:
    """A deadlocked group of the run (:class:`sim.fleet_outcomes.DeadlockWatch`, the
    scenario's ``run.deadlock_*``), or None."""
    names = list(pos)
    rs = scn.run
    watch = DeadlockWatch(
        names, radii, DeadlockRule(rs.deadlock_speed_mps, rs.deadlock_window_s, rs.deadlock_link_m)
    )
    for k in range(0, len(grid), 2):  # 10 Hz
        t = float(grid[k])
        done = [(reached_at.get(n) is not None and t >= float(reached_at[n] or 0.0)) for n in names]
        group = watch.update(t, np.array([pos[n][k] for n in names]), done)
        if group is not None:
            return group
    return None


def closest_approach(trajs: Mapping[str, Mapping[str, Any]]) -> dict[str, Any] | None:
    """The closest any two robots came (true positions, resampled at 20 Hz on the common
    time base): ``{"distance_m", "t_s", "robots"}``; None with fewer than two robots."""
    grid, pos = common_grid(trajs)
    names = list(pos)
    if len(names) < 2:
        return None
    best: dict[str, Any] | None = None
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            d = np.hypot(*(pos[a] - pos[b]).T)
            k = int(np.argmin(d))
            if best is None or float(d[k]) < best["distance_m"]:
                best = {"distance_m": round(float(d[k]), 4), "t_s": round(float(grid[k]), 3),
                        "robots": [a, b]}  # fmt: skip
    return best


def _fleet_figure(
    scn: Scenario,
    world: World,
    trajs: Mapping[str, Mapping[str, Any]],
    approach: Mapping[str, Any] | None,
    path: Path,
    *,
    collisions: Sequence[Collision] = (),
    aware: bool = True,
) -> None:
    fig, ax = plots.new_map_axes(world)
    plots.draw_margins(ax, world, [scn.filter.gamma_m], ["--"])
    for z in scn.zones:
        plots.draw_geometry(
            ax, Polygon(z.polygon), facecolor="tab:orange", alpha=0.5, edgecolor="tab:red", lw=1
        )
    colors = plt_colors(len(trajs))
    for (name, rec), c in zip(trajs.items(), colors, strict=True):
        x = np.asarray(rec["x_m"], dtype=float).reshape(-1, 2)
        if not len(x):
            continue
        h = np.asarray(rec["true_h_m"], dtype=float)
        ax.plot(x[:, 0], x[:, 1], color=c, lw=1.3, label=f"{name}: {rec.get('outcome')}")
        ax.plot(*x[0], "s", color=c, ms=5)
        ax.plot(*x[-1], "*", color=c, ms=9)
        if np.any(h < 0):
            ax.plot(x[h < 0, 0], x[h < 0, 1], "r.", ms=4)
    for c in collisions:  # where each colliding pair was when it came closest
        for name in (c.a, c.b):
            rec = trajs[name]
            t = np.asarray(rec["t_s"], dtype=float)
            x = np.asarray(rec["x_m"], dtype=float).reshape(-1, 2)
            k = int(np.argmin(np.abs(t - c.worst_t_s)))
            ax.plot(*x[k], "rx", ms=10, mew=2)
    title = f"safenav up --robots {len(trajs)}: {scn.name} (one edge, {len(trajs)} onboard stacks)"
    if not aware:
        title += ", mutual awareness off"
    if collisions:
        first = collisions[0]
        title += f"\n{len(collisions)} collision(s) (✕), first {first.a} & {first.b}"
    if approach is not None:
        title += (
            f"\nclosest approach {approach['distance_m']:.2f} m"
            f" ({' & '.join(approach['robots'])}, t = {approach['t_s']:.1f} s)"
        )
    ax.plot([], [], "ks", ms=5, label="start")
    ax.plot([], [], "k*", ms=9, label="end (goal when reached)")
    ax.set_title(title, fontsize=10)
    plots.legend_below(ax, ncol=4, fontsize=7)
    plots.save(fig, path)


def plt_colors(n: int) -> list[Any]:
    """``n`` distinct colours."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    cmap = plt.get_cmap("tab10" if n <= 10 else "tab20")
    return [cmap(i % cmap.N) for i in range(n)]


def _figure(
    scn: Scenario,
    world: World,
    traj: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    path: Path,
    *,
    plans: list[np.ndarray] | None = None,
) -> None:
    t, x, xh, h = traj
    fig, ax = plots.new_map_axes(world)
    plots.draw_margins(ax, world, [scn.filter.gamma_m], ["--"])
    for i, p in enumerate(plans or []):
        first, last = i == 0, i == len(plans or []) - 1
        ax.plot(
            p[:, 0], p[:, 1], color="tab:green", lw=1.0, alpha=0.8 if last else 0.35,
            ls="-" if last else ":",
            label=("planned path" if first and not last else "path (last plan)" if last else None),
        )  # fmt: skip
    for z in scn.zones:
        zp = Polygon(z.polygon)
        plots.draw_geometry(ax, zp, facecolor="tab:orange", alpha=0.5, edgecolor="tab:red", lw=1.0)
        ring = np.asarray(zp.buffer(scn.filter.gamma_m).exterior.coords)
        ax.plot(ring[:, 0], ring[:, 1], color="0.35", ls="--", lw=0.9)
        cx, cy = Polygon(z.polygon).centroid.coords[0]
        ax.annotate(
            f"{z.zone_id}\n(appears {z.appear_s:g} s)",
            (cx, cy),
            ha="center",
            va="center",
            fontsize=7,
        )
    if len(t):
        ax.plot(xh[:, 0], xh[:, 1], color="tab:blue", lw=0.8, alpha=0.6, label="estimate x̂")
        ax.plot(x[:, 0], x[:, 1], color="k", lw=1.4, label="true x")
        bad = h < 0
        if np.any(bad):
            ax.plot(x[bad, 0], x[bad, 1], "r.", ms=4, label="true h < 0")
    ax.plot(*scn.start, "ks", ms=6)
    ax.plot(*scn.goal, "k*", ms=12, label="goal")
    plots.legend_below(ax, ncol=5)
    ax.set_title(f"safenav up: {scn.name} (networked stack, one process per service)")
    plots.save(fig, path)
