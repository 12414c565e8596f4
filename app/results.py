"""The results of a run of the stack: ``results.json`` and the figure ``run.png``."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import Polygon

from app.monitor import Monitor, filter_config_reported
from safenav.errors import SafenavError
from sim import plots
from sim.scenario import Scenario
from sim.world import World, build_world, true_distance_at, zones_of

log = logging.getLogger(__name__)


def results(
    scn: Scenario, path: Path, out: Path, mon: Monitor, codes: dict[str, int]
) -> dict[str, Any]:
    """The run's results from the world's record (truth: map ∪ zones active at t)."""
    rec_path = out / "trajectory.json"
    if not rec_path.is_file():
        raise SafenavError(f"the world wrote no trajectory ({rec_path}); see {out / 'logs'}")
    rec = json.loads(rec_path.read_text())
    t = np.asarray(rec["t_s"], dtype=float)
    x = np.asarray(rec["x_m"], dtype=float).reshape(-1, 2)
    xh = np.asarray(rec["xhat_m"], dtype=float).reshape(-1, 2)
    world = build_world(scn.map, scn)
    zones = zones_of(scn)
    h = np.asarray(rec["true_h_m"], dtype=float) if len(t) else np.array([math.nan])
    he = (
        true_distance_at(world, zones, t, xh[:, 0], xh[:, 1]) - scn.filter.gamma_m
        if len(t)
        else np.array([math.nan])
    )
    violated = bool(np.nanmin(h) < 0)
    outcome = rec.get("outcome") or ("violated" if violated else "stuck")
    f = mon.filter
    doc: dict[str, Any] = {
        "scenario": str(path),
        "outcome": outcome,
        "world_outcome": mon.world.outcome if mon.world else None,
        "min_true_h_m": float(np.nanmin(h)),
        "min_estimate_h_m": float(np.nanmin(he)),
        "true_violation": violated,
        "time_s": float(t[-1]) if len(t) else 0.0,
        "samples": len(t),
        "filter_status": f.model_dump(mode="json") if f else None,
        # what the filter node reported it runs, and the plant the world ran
        "filter_config": filter_config_reported(f),
        "plant": rec.get("plant"),
        "exit_codes": codes,
    }
    plans = [np.asarray(m.poses, dtype=float) for _t, m in mon.path_history]
    unique = [p for i, p in enumerate(plans) if i == 0 or not np.array_equal(p, plans[i - 1])]
    _figure(scn, world, (t, x, xh, h), out / "run.png", plans=unique)
    doc["figure"] = "run.png"
    return doc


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
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(f"safenav up: {scn.name} (networked stack, one process per service)")
    plots.save(fig, path)
