"""One full filter step (field query at x̂ + RCBF solve), the onboard hot path.

Ours: ``SafetyFilterCore.step`` on the shipped β-sweep room (exact polygon
field, exact closed-form solver). Reference, on the same inputs in the same
process: scipy ``RegularGridInterpolator`` on the distance grid and on its
finite-difference gradient, then Clarabel on the same SOCP. Prints p50/p99
and ratios, writes JSON. Usage: ``python -m benchmarks.bench_step --out F.json``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import RegularGridInterpolator

from benchmarks.bench_filter import _clarabel
from robot.safety_filter.build import build_filter
from safenav.io import atomic_write_json
from sim.run import prepare
from sim.scenario import builtin_scenario, load_scenario


def _pct(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs) * 1e6
    return {"p50_us": float(np.percentile(a, 50)), "p99_us": float(np.percentile(a, 99))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("-n", type=int, default=20_000)
    ap.add_argument("--reference-n", type=int, default=2_000)
    args = ap.parse_args(argv)

    prep = prepare(load_scenario(builtin_scenario("beta_sweep")))
    field = prep.field
    core = build_filter(prep.scenario.filter, prep.scenario.plant, field)
    params = core.params
    rng = np.random.default_rng(0)
    x0, y0, x1, y1 = field.bounds
    pts = rng.uniform((x0, y0), (x1, y1), size=(args.n, 2))
    refs = rng.normal(size=(args.n, 2)) * 0.5
    cases = [
        ((float(p[0]), float(p[1])), (float(r[0]), float(r[1])))
        for p, r in zip(pts, refs, strict=True)
    ]

    ours: list[float] = []
    for (x, y), r in cases:
        t0 = time.perf_counter()
        core.step(x, y, r)
        ours.append(time.perf_counter() - t0)

    grid = field.distance_grid
    res = field.resolution
    ox, oy = field.origin
    ys = oy + (np.arange(grid.shape[0]) + 0.5) * res
    xs = ox + (np.arange(grid.shape[1]) + 0.5) * res
    gy, gx = np.gradient(grid, res)
    interp = [
        RegularGridInterpolator((ys, xs), a, bounds_error=False, fill_value=None)
        for a in (grid, gx, gy)
    ]
    ref: list[float] = []
    for (x, y), r in cases[: args.reference_n]:
        t0 = time.perf_counter()
        d, ddx, ddy = (float(f((y, x))) for f in interp)
        n = float(np.hypot(ddx, ddy)) or 1.0
        _clarabel(r, d, (ddx / n, ddy / n), params)
        ref.append(time.perf_counter() - t0)

    o, c = _pct(ours), _pct(ref)
    out: dict[str, Any] = {
        "benchmark": "filter step (query + solve)",
        "cases": args.n,
        "reference_cases": args.reference_n,
        "ours": o,
        "reference_scipy_rgi_plus_clarabel": c,
        "ratio_p50": o["p50_us"] / c["p50_us"],
        "ratio_p99": o["p99_us"] / c["p99_us"],
        "target_p99_us": 50.0,
        "achievable_rate_hz_at_p99": 1e6 / o["p99_us"],
    }
    print(f"{'step':<34} {'p50 µs':>9} {'p99 µs':>9}")
    print(f"{'ours: field.query + rcbf.solve':<34} {o['p50_us']:9.1f} {o['p99_us']:9.1f}")
    print(f"{'scipy RGI + Clarabel (reference)':<34} {c['p50_us']:9.1f} {c['p99_us']:9.1f}")
    print(
        f"ratio ours/reference: p50 {out['ratio_p50']:.3f}, p99 {out['ratio_p99']:.3f};"
        f" target p99 ≤ 50 µs; {out['achievable_rate_hz_at_p99']:.0f} Hz at p99"
    )
    if args.out is not None:
        atomic_write_json(args.out, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
