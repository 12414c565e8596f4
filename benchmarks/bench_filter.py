"""Benchmark: RCBF solve time, exact closed form vs OSQP backend vs Clarabel.

All three solve the same random cases (β ∈ {0, 0.95, 1, 2, U(0, 2)}, ε ∈
{0, 0.25}, with and without a speed limit, h from −0.3 to 0.6 m). Prints
p50/p99 in µs with ratios against Clarabel, plus the accuracy of the exact
and OSQP backends against Clarabel, and writes JSON (temp file +
os.replace). Usage: ``python -m benchmarks.bench_filter --out FILE.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from robot.safety_filter.rcbf import RcbfParams, SolveStatus, solve
from safenav.io import atomic_write_json


def _cases(
    n: int, seed: int
) -> list[tuple[tuple[float, float], float, tuple[float, float], RcbfParams]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        beta = float(rng.choice([0.0, 0.95, 1.0, 2.0, rng.uniform(0.0, 2.0)]))
        eps = float(rng.choice([0.0, 0.25]))
        vmax = None if rng.random() < 0.5 else float(rng.uniform(0.2, 1.5))
        p = RcbfParams(
            epsilon=eps, beta=beta, gamma=0.29, alpha=float(rng.uniform(0.5, 5.0)), v_max_mps=vmax
        )
        r = rng.normal(size=2) * rng.uniform(0.0, 1.5)
        th = rng.uniform(0.0, 2.0 * math.pi)
        out.append(
            (
                (float(r[0]), float(r[1])),
                0.29 + float(rng.uniform(-0.3, 0.6)),
                (math.cos(th), math.sin(th)),
                p,
            )
        )
    return out


def _clarabel_settings() -> Any:
    """Clarabel's settings for the references: quiet, tolerances 1e-10."""
    import clarabel

    s = clarabel.DefaultSettings()
    s.verbose = False
    s.tol_gap_abs = s.tol_gap_rel = s.tol_feas = 1e-10
    return s


def _clarabel(
    r: tuple[float, float], d: float, g: tuple[float, float], p: RcbfParams
) -> tuple[np.ndarray, float, float]:
    import clarabel

    t0 = time.perf_counter()
    c = p.alpha * (p.epsilon - (d - p.field_margin_m - p.gamma))
    P = sp.csc_matrix(np.diag([1.0, 1.0, 0.0]))
    q = np.array([-r[0], -r[1], p.slack_weight])
    rows = [[0, 0, -1.0], [-g[0], -g[1], -1.0], [-p.beta, 0, 0], [0, -p.beta, 0]]
    b = [0.0, -c, 0.0, 0.0]
    cones = [clarabel.NonnegativeConeT(1), clarabel.SecondOrderConeT(3)]
    if p.v_max_mps is not None:
        rows += [[0, 0, 0], [-1, 0, 0], [0, -1, 0]]
        b += [p.v_max_mps, 0.0, 0.0]
        cones.append(clarabel.SecondOrderConeT(3))
    s = _clarabel_settings()
    sol = clarabel.DefaultSolver(P, q, sp.csc_matrix(np.array(rows)), np.array(b), cones, s).solve()
    dt = time.perf_counter() - t0
    x = np.array(sol.x)
    return x[:2], float(x[2]), dt


def _pct(xs: list[float]) -> dict[str, float]:
    a = np.array(xs) * 1e6
    return {"p50_us": float(np.percentile(a, 50)), "p99_us": float(np.percentile(a, 99))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--out", type=Path, default=None, help="write results JSON here")
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    cases = _cases(args.cases, args.seed)
    for r, d, g, p in cases[:200]:  # warm-up (imports, OSQP setup)
        solve(r, d, g, p)
        solve(r, d, g, dataclasses.replace(p, backend="osqp"))
    t_exact: list[float] = []
    t_osqp: list[float] = []
    t_clar: list[float] = []
    err_exact: list[float] = []
    err_osqp: list[float] = []
    err_osqp_rel: list[float] = []  # ‖Δu‖ / max(‖u*‖, v_max) for β < 0.9
    osqp_errors = 0
    pc = time.perf_counter
    for r, d, g, p in cases:
        t0 = pc()
        ex = solve(r, d, g, p)
        t_exact.append(pc() - t0)
        po = dataclasses.replace(p, backend="osqp")
        t0 = pc()
        qo = solve(r, d, g, po)
        t_osqp.append(pc() - t0)
        u_c, _, dt = _clarabel(r, d, g, p)
        t_clar.append(dt)
        err_exact.append(float(np.linalg.norm(ex.u - u_c)))
        if qo.status is SolveStatus.SOLVER_ERROR:
            osqp_errors += 1
        elif ex.status is not SolveStatus.RELAXED and qo.status is not SolveStatus.RELAXED:
            err_osqp.append(float(np.linalg.norm(qo.u - ex.u)))
            if p.beta < 0.9:
                scale = max(float(np.linalg.norm(ex.u)), p.v_max_mps or 0.0, 1e-12)
                err_osqp_rel.append(err_osqp[-1] / scale)
    res: dict[str, Any] = {
        "cases": args.cases,
        "exact": _pct(t_exact),
        "osqp": _pct(t_osqp),
        "clarabel": _pct(t_clar),
        "exact_vs_clarabel_u_err": {
            "max": max(err_exact),
            "p99": float(np.percentile(err_exact, 99)),
            "frac_le_1e-6": float(np.mean(np.array(err_exact) <= 1e-6)),
        },
        "osqp_vs_exact_u_err_unrelaxed": {
            "max": max(err_osqp) if err_osqp else math.nan,
            "p50": float(np.percentile(err_osqp, 50)) if err_osqp else math.nan,
            "p99": float(np.percentile(err_osqp, 99)) if err_osqp else math.nan,
        },
        "osqp_vs_exact_rel_err_beta_lt_0.9": {
            "max": max(err_osqp_rel) if err_osqp_rel else math.nan,
            "p99": float(np.percentile(err_osqp_rel, 99)) if err_osqp_rel else math.nan,
        },
        "osqp_solver_error_frac": osqp_errors / args.cases,
    }
    ref = res["clarabel"]
    print(
        f"{'solver':<10} {'p50 µs':>10} {'p99 µs':>10} {'p50 ×clarabel':>14} {'p99 ×clarabel':>14}"
    )
    for name in ("exact", "osqp", "clarabel"):
        row = res[name]
        r50 = row["p50_us"] / ref["p50_us"]
        r99 = row["p99_us"] / ref["p99_us"]
        row["ratio_p50_vs_clarabel"] = r50
        row["ratio_p99_vs_clarabel"] = r99
        print(f"{name:<10} {row['p50_us']:>10.1f} {row['p99_us']:>10.1f} {r50:>14.3f} {r99:>14.3f}")
    e = res["exact_vs_clarabel_u_err"]
    frac = e["frac_le_1e-6"]
    print(f"exact vs clarabel ‖Δu‖: max {e['max']:.2e}, p99 {e['p99']:.2e}, ≤1e-6: {frac:.1%}")
    o = res["osqp_vs_exact_u_err_unrelaxed"]
    print(
        f"osqp vs exact ‖Δu‖ (no slack): p50 {o['p50']:.2e}, p99 {o['p99']:.2e},"
        f" max {o['max']:.2e};"
        f" SOLVER_ERROR {res['osqp_solver_error_frac']:.2%}"
    )
    o = res["osqp_vs_exact_rel_err_beta_lt_0.9"]
    print(f"osqp vs exact ‖Δu‖/scale (β < 0.9): p99 {o['p99']:.3f}, max {o['max']:.3f}")
    if args.out is not None:
        atomic_write_json(args.out, res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
