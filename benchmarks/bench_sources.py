"""Obstacle sources onboard: a reading to the filter's local field, and the step with a scan.

1. **scan**: a 360-beam ``LaserScanMsg`` cast by the simulated lidar from random poses in
   fig1_person (the room, the person and the map's clutter) → the filter's local field:
   ``SourceInputs.offer`` (the ranges to points in the base frame, then per sector the
   nearest footprint distance: what the filter node does when a scan arrives), timed
   with and without the message's decode (msgpack + validation).
2. **cloud**: a 24,000-point ``PointCloudMsg`` (walls, boxes and floor returns, heights
   0–2 m; the default height band, 0.05–0.5 m, keeps about 15 %) → the local field, the
   same way.
3. **step**: ``SafetyFilterCore.step`` of the certified configurations (``ball+braking``,
   bench_step's certified step; ``certified``: beta + latency + braking) with and without
   the scan source, on random states near obstacles (each with its own scan set before the
   step, not timed), against the certified step's goal (bench_step: 100 µs p99).

References, in this process on the same points (the reading's points, base frame):
scipy ``cKDTree`` (build, then the nearest reading of each footprint boundary sample: the
footprint's clearance, what a k-d tree local field would store) and
``scipy.ndimage.distance_transform_edt`` of the readings rasterized on a 5 m × 5 m grid at
5 cm (a local grid EDT). collision_monitor's published figures (4–5 ms per scan, 4–21 ms
per point cloud: its sources' ``getData`` and the polygons' point-in-polygon checks per
cycle) are printed beside, not measured here.

Prints p50/p99 (ms or µs), the ratios to the references and the goals (scan ≤ 1 ms p99,
cloud ≤ 5 ms p99, the step with a scan ≤ the certified step's 100 µs p99) and writes JSON
atomically. Usage: ``python -m benchmarks.bench_sources --out F.json [--quick]``.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from robot.safety_filter import warmup
from robot.safety_filter.local_field import LocalField
from robot.safety_filter.sources import SourceInputs
from safenav.footprint import footprint_of, parse_footprint
from safenav.io import atomic_write_json
from safenav.messages import LaserScanMsg, Message, PointCloudMsg, decode, encode
from safenav.sources import Reading, source_of
from sim.experiments.robot import filter_for
from sim.lidar import Lidar
from sim.run import Prepared, make_filter_core, prepare
from sim.scenario import builtin_scenario, load_scenario

#: p99 goals (issue 22, item 5).
GOAL_SCAN_MS = 1.0
GOAL_CLOUD_MS = 5.0
#: The certified step's p99 goal (µs; benchmarks/bench_step.py GOALS_P99_US["ball+braking"]).
GOAL_STEP_US = 100.0
#: collision_monitor's published per-cycle figures (ms), for the comparison.
COLLISION_MONITOR_MS = {"scan": (4.0, 5.0), "cloud": (4.0, 21.0)}
SCENARIO = "fig1_person"
TB4 = [[0.165, 0.15], [0.165, -0.15], [-0.165, -0.15], [-0.165, 0.15]]
CLOUD_POINTS = 24_000
GRID_M, GRID_RES_M = 5.0, 0.05


def _pct(xs: Any, scale: float) -> dict[str, float]:
    a = np.asarray(xs, dtype=float) * scale
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99))}


def _timed(fn: Any, *args: Any) -> float:
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


# ---------------------------------------------------------------- the references


def _kdtree(points: np.ndarray, samples: np.ndarray) -> float:
    """The footprint's clearance by a k-d tree: the nearest reading of each sample."""
    if len(points) == 0:
        return math.inf
    d, _ = cKDTree(points).query(samples)
    return float(np.min(d))


def _edt(points: np.ndarray) -> np.ndarray:
    """The readings rasterized on a robot-centred grid, then its Euclidean distance transform."""
    n = round(GRID_M / GRID_RES_M)
    occ = np.ones((n, n), dtype=bool)
    ij = np.floor((points + 0.5 * GRID_M) / GRID_RES_M).astype(np.int64)
    ok = np.all((ij >= 0) & (ij < n), axis=1)
    occ[ij[ok, 1], ij[ok, 0]] = False
    dist: np.ndarray = np.asarray(ndimage.distance_transform_edt(occ), dtype=np.float64)
    dist *= GRID_RES_M
    return dist


# ---------------------------------------------------------------- the inputs


def _poses(prep: Prepared, n: int, seed: int) -> list[tuple[float, float, float]]:
    """Poses in the free space of the scenario's map (field distance 0.3–1.5 m), any yaw."""
    field = prep.zone_fields[max(prep.zone_fields, key=len)]
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = field.bounds
    out: list[tuple[float, float, float]] = []
    while len(out) < n:
        p = rng.uniform((x0, y0), (x1, y1))
        d, _ = field.query(float(p[0]), float(p[1]))
        if 0.3 <= d <= 1.5:
            out.append((float(p[0]), float(p[1]), float(rng.uniform(-math.pi, math.pi))))
    return out


def _scans(prep: Prepared, n: int) -> list[LaserScanMsg]:
    spec = prep.scenario.lidar
    assert spec is not None
    assert spec.beams == 360, "fig1_person's lidar has 360 beams"
    lidar = Lidar(spec, prep.world.obstacles, prep.obstacles, seed=1)
    t = [float(i) * 0.37 for i in range(n)]  # the person at different places
    return [lidar.scan(ti, x, y, yaw, stamp_s=ti) for ti, (x, y, yaw) in
            zip(t, _poses(prep, n, seed=2), strict=True)]  # fmt: skip


def _cloud(rng: np.random.Generator, seq: int) -> PointCloudMsg:
    """A depth camera's cloud in the base frame: two walls, boxes, floor returns."""
    k = CLOUD_POINTS
    kind = rng.integers(0, 3, k)
    x = np.where(kind == 0, rng.uniform(0.3, 4.0, k), rng.uniform(-2.0, 2.0, k))
    y = np.where(kind == 0, rng.choice([-1.5, 1.5], k), rng.uniform(-2.0, 2.0, k))
    boxes = kind == 1
    x[boxes] = rng.choice([0.8, 1.6, 2.4], boxes.sum()) + rng.uniform(-0.2, 0.2, boxes.sum())
    y[boxes] = rng.uniform(-0.6, 0.6, boxes.sum())
    z = np.where(kind == 2, rng.normal(0.0, 0.01, k), rng.uniform(0.0, 2.0, k))
    xyz = np.stack((x, y, z), axis=1).astype("<f4")
    return PointCloudMsg(source="depth", points=xyz.tobytes(), seq=seq, stamp_s=float(seq))


# ---------------------------------------------------------------- 1 + 2: readings


def _readings(
    msgs: list[Message], inputs: SourceInputs, samples: np.ndarray, goal_ms: float, kind: str
) -> dict[str, Any]:
    """Ours (decode + local field; local field alone) against the references, per message."""
    spec = inputs.specs[0]
    src = source_of(spec)
    payloads = [encode(m) for m in msgs]
    t_full, t_field, t_kd, t_edt = [], [], [], []
    n_points, rows = [], []
    for i, (m, pl) in enumerate(zip(msgs, payloads, strict=True)):
        t0 = time.perf_counter()
        got = decode(pl, type(m))
        lf = inputs.offer(got, float(i))
        t1 = time.perf_counter()
        t_full.append(t1 - t0)
        assert lf is not None
        rows.append(len(lf.rows))
        t0 = time.perf_counter()
        inputs.local_field(m)
        t_field.append(time.perf_counter() - t0)
        pts = src.reading(m, spec).points
        n_points.append(len(pts))
        t_kd.append(_timed(_kdtree, pts, samples))
        t_edt.append(_timed(_edt, pts))
    full, fld = _pct(t_full, 1e3), _pct(t_field, 1e3)
    kd, edt = _pct(t_kd, 1e3), _pct(t_edt, 1e3)
    lo, hi = COLLISION_MONITOR_MS[kind]
    return {
        "messages": len(msgs),
        "points_kept_median": float(np.median(n_points)),
        "sector_rows_median": float(np.median(rows)),
        "ours_decode_and_field_ms": full,
        "ours_field_ms": fld,
        "kdtree_ms": kd,
        "edt_ms": edt,
        "ratio_p99_vs_kdtree": full["p99"] / kd["p99"],
        "ratio_p99_vs_edt": full["p99"] / edt["p99"],
        "goal_p99_ms": goal_ms,
        "goal_met": full["p99"] <= goal_ms,
        "collision_monitor_published_ms": [lo, hi],
        "ratio_p99_vs_collision_monitor_low": full["p99"] / lo,
    }


# ---------------------------------------------------------------- 3: the step


def _steps(prep: Prepared, n: int, passes: int) -> dict[str, Any]:
    scn = prep.scenario
    field = prep.zone_fields[max(prep.zone_fields, key=len)]
    assert scn.lidar is not None
    lidar = Lidar(scn.lidar, prep.world.obstacles, prep.obstacles, seed=3)
    rng = np.random.default_rng(4)
    poses = _poses(prep, n, seed=5)
    out: dict[str, Any] = {}
    for base in ("ball+braking", "certified"):
        for with_scan in (False, True):
            fspec = filter_for(scn, base).replace(
                sources=filter_for(scn, "certified+scan").sources if with_scan else []
            )
            core, _ = make_filter_core(scn, fspec, field)
            inputs = SourceInputs(core.config, core.plant)
            v = float(core.config.v_max_mps or 0.5)
            times = np.zeros((passes, n))
            modes: dict[str, int] = {}
            for i, (x, y, yaw) in enumerate(poses):
                u = rng.normal(size=2)
                u *= rng.uniform(0.0, v) / np.linalg.norm(u)
                vn = rng.normal(size=2)
                vn *= rng.uniform(0.0, v) / np.linalg.norm(vn)
                ages: tuple[float, ...] = ()
                if with_scan:
                    lf = inputs.local_field(lidar.scan(0.0, x, y, yaw, stamp_s=0.0))
                    core.set_local_field(lf)
                    ages = (float(rng.uniform(0.0, 0.1)),)
                args = (x, y, (float(u[0]), float(u[1])))
                kw = {"pose_age_s": float(rng.uniform(0.0, 0.1)), "yaw_rad": yaw,
                      "v_now": (float(vn[0]), float(vn[1])), "source_ages_s": ages}  # fmt: skip
                for p in range(passes):
                    cert = core.brake_certified
                    t0 = time.perf_counter()
                    res = core.step(*args, **kw)  # type: ignore[arg-type]
                    times[p, i] = time.perf_counter() - t0
                    if p < passes - 1:
                        core.brake_certified = cert  # each pass from the same certificate
                key = "contact" if res.contact else res.status.name
                modes[key] = modes.get(key, 0) + 1
            name = f"{base}{'+scan' if with_scan else ''}"
            med = _pct(np.median(times, axis=0), 1e6)
            out[name] = {
                "states": n,
                "passes": passes,
                "all_us": _pct(times.ravel(), 1e6),
                "median_of_passes_us": med,
                "outcomes": modes,
                "goal_p99_us": GOAL_STEP_US,
                "goal_met": med["p99"] <= GOAL_STEP_US,
            }
    for base in ("ball+braking", "certified"):
        out[f"{base}+scan"]["ratio_p99_vs_without"] = (
            out[f"{base}+scan"]["median_of_passes_us"]["p99"]
            / out[base]["median_of_passes_us"]["p99"]
        )
    return out


# ---------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--scans", type=int, default=2_000)
    ap.add_argument("--clouds", type=int, default=300)
    ap.add_argument("--states", type=int, default=2_000, help="step: random states")
    ap.add_argument("--passes", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    args = ap.parse_args(argv)
    if args.quick:
        args.scans, args.clouds, args.states, args.passes = 100, 20, 100, 2
    load_start = os.getloadavg()
    t0 = time.perf_counter()
    warm_s = warmup.warm_up()
    prep = prepare(load_scenario(builtin_scenario(SCENARIO)))
    fp = footprint_of(parse_footprint(TB4))
    scan_cfg = filter_for(prep.scenario, "certified+scan").replace(footprint=TB4)
    cloud_cfg = scan_cfg.replace(sources=[{"name": "depth", "kind": "point_cloud"}])
    scans = _scans(prep, args.scans)
    rng = np.random.default_rng(6)
    clouds: list[Message] = [_cloud(rng, i + 1) for i in range(args.clouds)]
    # the local field's kernel compiled before timing
    LocalField.build("x", Reading(np.zeros((1, 2)), 0.0, 0.0), fp, sectors=64, reach_m=3.0)
    out: dict[str, Any] = {
        "benchmark": "obstacle sources: a reading to the local field; the step with a scan",
        "machine": {"cpus": os.cpu_count(), "loadavg_start": load_start},
        "warm_up_s": warm_s,
        "footprint": TB4,
        "scan": _readings(list(scans), SourceInputs(scan_cfg), fp.samples, GOAL_SCAN_MS, "scan"),
        "cloud": _readings(clouds, SourceInputs(cloud_cfg), fp.samples, GOAL_CLOUD_MS, "cloud"),
        "step": _steps(prep, args.states, args.passes),
    }
    out["machine"]["loadavg_end"] = os.getloadavg()
    out["wall_s"] = time.perf_counter() - t0
    _print(out)
    if args.out is not None:
        atomic_write_json(args.out, out)
    return 0


def _print(out: dict[str, Any]) -> None:
    print(f"machine: {out['machine']}; footprint TB4 33 × 30 cm; warm-up {out['warm_up_s']:.1f} s")
    head = (
        f"{'reading':6} | {'points':>6} | {'ours p50':>8} | {'ours p99':>8} | {'field p99':>9} |"
        f" {'kdtree p99':>10} | {'EDT p99':>8} | {'/kdtree':>7} | {'/EDT':>6} | {'goal':>6} |"
        f" {'collision_monitor':>17}"
    )
    print(head)
    print("-" * len(head))
    for kind in ("scan", "cloud"):
        r = out[kind]
        cm = r["collision_monitor_published_ms"]
        ours = r["ours_decode_and_field_ms"]
        print(
            f"{kind:6} | {r['points_kept_median']:6.0f} | {ours['p50']:8.3f}"
            f" | {ours['p99']:8.3f} | {r['ours_field_ms']['p99']:9.3f} |"
            f" {r['kdtree_ms']['p99']:10.3f} | {r['edt_ms']['p99']:8.3f} |"
            f" {r['ratio_p99_vs_kdtree']:7.2f} | {r['ratio_p99_vs_edt']:6.2f} |"
            f" {'met' if r['goal_met'] else 'MISSED':>6} | {cm[0]:g}–{cm[1]:g} ms"
        )
    print("(ms; ours: decode + local field, field: the local field alone; goals ≤ 1 / 5 ms p99)")
    head = (
        f"{'step':22} | {'p50 µs':>7} | {'p99 µs':>7} | {'p99 all':>7} | {'vs no scan':>10} | goal"
    )
    print(head)
    print("-" * len(head))
    for name, r in out["step"].items():
        m = r["median_of_passes_us"]
        ratio = r.get("ratio_p99_vs_without")
        shown = "" if ratio is None else f"{ratio:.2f}"
        print(
            f"{name:22} | {m['p50']:7.1f} | {m['p99']:7.1f} | {r['all_us']['p99']:7.1f} |"
            f" {shown:>10} | {'met' if r['goal_met'] else 'MISSED'} (≤ {r['goal_p99_us']:g})"
        )
    print("(p50/p99 over states of each state's median over the passes; p99 all: every sample)")


if __name__ == "__main__":
    raise SystemExit(main())
