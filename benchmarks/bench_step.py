"""One full filter step (field query at x̂ + constraint + solve + check), the onboard hot path.

Paper's filter: ``SafetyFilterCore.step`` on the shipped β-sweep room (exact
polygon field, closed-form solver) against scipy ``RegularGridInterpolator`` on
the distance grid and its finite-difference gradient, then Clarabel on the same
SOCP.

Options "ball" and "ball+braking" (sim/experiments/robot.py CONFIGS, the
scenario's filter and plant): ours is the product path (``SafetyFilterCore.step``
→ the compiled kernels of ``robot.safety_filter.fast``), today's implementation is
``oracle.safety_filter`` (the test oracle) on the same inputs, and Clarabel solves the
same half-plane QP as the step (its final ``A u ≥ b`` set with the shared slack
and the speed disc; Clarabel's time is that QP alone, without field queries or the
braking check). States: every filter step of a simulated run of the
configuration on robot_fig7 and beta_sweep (the field swapped when the zone
appears, as in the run), and random states near obstacles (field distance of x̂
in [0, 1] m) on the scenario's map ∪ zones field, stepped in sequence so that the
braking certificate carries over. Ours is timed over several passes, apart
from the reference (no interleaving); compile time is excluded (``warm_up``
first) and reported. Prints p50/p99 (µs), ratios and the goals — judged on the p99
over states of each state's median over the passes, beside the p99 of every
sample — and writes JSON.
Usage: ``python -m benchmarks.bench_step --out F.json [--quick] [--cold]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import RegularGridInterpolator

import sim.run
from benchmarks.bench_filter import _clarabel, _clarabel_settings
from oracle import safety_filter as reference
from robot.safety_filter import fast, variants, warmup
from robot.safety_filter.build import build_filter
from robot.safety_filter.core import SafetyFilterCore
from robot.safety_filter.rcbf import FilterResult, RcbfParams
from safenav.field import DistanceField
from safenav.io import atomic_write_json
from sim.experiments.robot import SPEED_BOUND_FACTOR, filter_for
from sim.run import Prepared, make_filter_core, prepare
from sim.scenario import builtin_scenario, load_scenario

#: p99 goals (µs) of the onboard step per configuration (issue 11, item 6).
GOALS_P99_US = {"ball": 50.0, "ball+braking": 100.0}
SCENARIOS = ("robot_fig7", "beta_sweep")

#: One filter input: the field, x̂ (m), u_ref (m/s), pose age (s), v_now (m/s).
State = tuple[DistanceField, float, float, tuple[float, float], float, tuple[float, float]]


def _pct(xs: list[float] | np.ndarray) -> dict[str, float]:
    a = np.asarray(xs) * 1e6
    return {"p50_us": float(np.percentile(a, 50)), "p99_us": float(np.percentile(a, 99))}


# ------------------------------------------------------------------ the paper


def _paper(n: int, reference_n: int) -> dict[str, Any]:
    prep = prepare(load_scenario(builtin_scenario("beta_sweep")))
    field = prep.field
    core = build_filter(prep.scenario.filter, prep.scenario.plant, field)
    params = core.params
    rng = np.random.default_rng(0)
    x0, y0, x1, y1 = field.bounds
    pts = rng.uniform((x0, y0), (x1, y1), size=(n, 2))
    refs = rng.normal(size=(n, 2)) * 0.5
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
    for (x, y), r in cases[:reference_n]:
        t0 = time.perf_counter()
        d, ddx, ddy = (float(f((y, x))) for f in interp)
        nrm = float(np.hypot(ddx, ddy)) or 1.0
        _clarabel(r, d, (ddx / nrm, ddy / nrm), params)
        ref.append(time.perf_counter() - t0)
    o, c = _pct(ours), _pct(ref)
    return {
        "cases": n,
        "reference_cases": reference_n,
        "ours": o,
        "reference_scipy_rgi_plus_clarabel": c,
        "ratio_p50": o["p50_us"] / c["p50_us"],
        "ratio_p99": o["p99_us"] / c["p99_us"],
        "target_p99_us": 50.0,
        "achievable_rate_hz_at_p99": 1e6 / o["p99_us"],
    }


# ---------------------------------------------------------------- the options


def _trajectory(prep: Prepared, config: str) -> list[State]:
    """The filter's inputs at every step of a simulated run of ``config``."""
    rec: list[State] = []
    real = sim.run.make_filter_core

    def recording(scn: Any, fspec: Any, field_: DistanceField) -> tuple[Any, Any]:
        core, step = real(scn, fspec, field_)

        def rstep(
            x: float, y: float, u: tuple[float, float], age: float, v: tuple[float, float]
        ) -> FilterResult:
            assert core.field is not None
            rec.append((core.field, x, y, u, age, v))
            res: FilterResult = step(x, y, u, age, v)
            return res

        return core, rstep

    with mock.patch.object(sim.run, "make_filter_core", recording):
        sim.run.run(prep, filter_spec=filter_for(prep.scenario, config), labels={"filter": config})
    return rec


def _random_states(field: DistanceField, n: int, v_max: float, seed: int) -> list[State]:
    """States with the field distance of x̂ in [0, 1] m, |u_ref| and |v_now| ≤ v_max."""
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = field.bounds
    out: list[State] = []
    while len(out) < n:
        p = rng.uniform((x0, y0), (x1, y1))
        d, _ = field.query(float(p[0]), float(p[1]))
        if not 0.0 <= d <= 1.0:
            continue
        u, v = (rng.normal(size=2) for _ in range(2))
        u *= rng.uniform(0.0, v_max) / np.linalg.norm(u)
        v *= rng.uniform(0.0, v_max) / np.linalg.norm(v)
        age = float(rng.uniform(0.0, 0.2))
        out.append((field, float(p[0]), float(p[1]), (float(u[0]), float(u[1])), age,
                    (float(v[0]), float(v[1]))))  # fmt: skip
    return out


def _replay(
    core: SafetyFilterCore,
    states: list[State],
    step: Callable[..., FilterResult],
    passes: int,
) -> tuple[np.ndarray, list[FilterResult]]:
    """Time ``step`` on the states in order, ``passes`` times (the field swapped as
    recorded, the certificate reset at the start of each pass): (passes × states) seconds,
    and the results of the first pass."""
    times = np.zeros((passes, len(states)))
    results: list[FilterResult] = []
    pc = time.perf_counter
    for k in range(passes):
        core.set_field(states[0][0])
        for i, (field, x, y, u, age, v) in enumerate(states):
            if field is not core.field:
                core.set_field(field)
            t0 = pc()
            res = step(core, x, y, u, pose_age_s=age, v_now=v)
            times[k, i] = pc() - t0
            if k == 0:
                results.append(res)
    return times, results


def _qp(
    core: SafetyFilterCore, state: State
) -> tuple[tuple[float, float], np.ndarray, np.ndarray, RcbfParams]:
    """The half-plane QP the step solves for ``state`` (the ball constraint's first pass)."""
    field, x, y, u, age, _ = state
    config = core.config
    plan = variants._KernelPlan(config, core.plant, core.params)
    params = dataclasses.replace(core.params, gamma=float(plan.cfg[fast.C.gamma_in]))
    vb = core.params.v_max_mps
    eps = params.epsilon + (vb * max(0.0, age) if config.latency_aware and vb is not None else 0.0)
    bc = variants.ball_constraints(field, x, y, eps, params, n=config.ball_samples)
    return u, bc.A, bc.b, params


def _clarabel_halfplanes(
    r: tuple[float, float], A: np.ndarray, b: np.ndarray, p: RcbfParams
) -> np.ndarray:
    """``min ½‖u − r‖² + ρδ`` s.t. ``A u + δ ≥ b``, ``δ ≥ 0``, ``‖u‖ ≤ V`` with Clarabel."""
    import clarabel

    k = A.shape[0]
    P = sp.csc_matrix(np.diag([1.0, 1.0, 0.0]))
    q = np.array([-r[0], -r[1], p.slack_weight])
    rows = np.vstack([[0.0, 0.0, -1.0], -np.hstack([A, np.ones((k, 1))])])
    rhs = np.concatenate([[0.0], -b])
    cones = [clarabel.NonnegativeConeT(k + 1)]
    if p.v_max_mps is not None:
        rows = np.vstack([rows, [[0, 0, 0], [-1, 0, 0], [0, -1, 0]]])
        rhs = np.concatenate([rhs, [p.v_max_mps, 0.0, 0.0]])
        cones.append(clarabel.SecondOrderConeT(3))
    sol = clarabel.DefaultSolver(
        P, q, sp.csc_matrix(rows), rhs, cones, _clarabel_settings()
    ).solve()
    return np.array(sol.x)[:2]


def _options(
    prep: Prepared, config: str, states: list[State], *, passes: int, qp_n: int
) -> dict[str, Any]:
    scn = prep.scenario
    fspec = filter_for(scn, config)
    ours_core, _ = make_filter_core(scn, fspec, states[0][0])
    ref_core, _ = make_filter_core(scn, fspec, states[0][0])
    for s in states:
        s[0].kernel_tables()  # built once per field, on the first step after a swap
    t_ref, r_ref = _replay(ref_core, states, reference.step, 1)
    t_ours, r_ours = _replay(ours_core, states, SafetyFilterCore.step, passes)
    same = sum(
        float(np.max(np.abs(a.u - b.u))) <= 1e-9 and a.status is b.status
        and a.certified == b.certified
        for a, b in zip(r_ours, r_ref, strict=True)
    )  # fmt: skip
    qp_ours: list[float] = []
    qp_ref: list[float] = []
    qp_clar: list[float] = []
    qp_err = 0.0
    rng = np.random.default_rng(1)
    pick = rng.choice(len(states), size=min(qp_n, len(states)), replace=False)
    pc = time.perf_counter
    for i in pick:
        r, A, b, p = _qp(ours_core, states[i])
        k = A.shape[0]
        wi, nn, best = np.zeros((2, max(k, 1)), dtype=np.int64), np.zeros((5, k + 1)), np.zeros(5)
        vmax = math.nan if p.v_max_mps is None else p.v_max_mps
        t0 = pc()
        _, u0, u1, _, _ = fast.hp_solve(
            r[0], r[1], A, b, k, p.slack_weight, vmax, p.v_max_mps is not None, True, wi, nn, best
        )
        t1 = pc()
        u_o = np.array((u0, u1))
        reference.solve_halfplanes(r, A, b, p)
        t2 = pc()
        u_c = _clarabel_halfplanes(r, A, b, p)
        t3 = pc()
        qp_ours.append(t1 - t0)
        qp_ref.append(t2 - t1)
        qp_clar.append(t3 - t2)
        qp_err = max(qp_err, float(np.max(np.abs(u_o - u_c))))
    o, e = _pct(t_ours.ravel()), _pct(t_ref.ravel())
    om = _pct(np.median(t_ours, axis=0))  # per state, the median of the passes
    goal = GOALS_P99_US[config]
    return {
        "states": len(states),
        "passes": passes,
        "same_decisions": same,
        "ours": o,
        "ours_median_of_passes": om,
        "reference": e,
        "ratio_p50": o["p50_us"] / e["p50_us"],
        "ratio_p99": o["p99_us"] / e["p99_us"],
        "goal_p99_us": goal,
        "goal_met": o["p99_us"] <= goal,
        "goal_met_median_of_passes": om["p99_us"] <= goal,
        "qp": {
            "cases": len(pick),
            "ours": _pct(qp_ours),
            "reference": _pct(qp_ref),
            "clarabel": _pct(qp_clar),
            "ours_vs_clarabel_max_du": qp_err,
        },
    }


def _cache_stats() -> tuple[int, int]:
    """(entry points loaded from the cache, entry points compiled) in this process."""
    hits = misses = 0
    for obj in vars(fast).values():
        stats = getattr(obj, "stats", None)
        if stats is not None and hasattr(stats, "cache_hits"):
            hits += sum(stats.cache_hits.values())
            misses += sum(stats.cache_misses.values())
    return hits, misses


def _cold_compile_s() -> float:
    """``warm_up`` in a fresh process with an empty cache directory (s)."""
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": tmp}
        code = "from robot.safety_filter import fast; print(warmup.warm_up())"
        out = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
        return float(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("-n", type=int, default=20_000, help="paper filter: random states")
    ap.add_argument("--reference-n", type=int, default=2_000)
    ap.add_argument("--random-n", type=int, default=3_000, help="options: random states")
    ap.add_argument("--passes", type=int, default=5, help="options: timed passes of ours")
    ap.add_argument("--qp-n", type=int, default=500, help="options: QPs timed with Clarabel")
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    ap.add_argument("--cold", action="store_true", help="also time a compile from no cache")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.reference_n, args.random_n, args.passes, args.qp_n = 2000, 200, 300, 2, 50
    load_start = os.getloadavg()
    t0 = time.perf_counter()
    warm_s = warmup.warm_up()
    hits, misses = _cache_stats()
    out: dict[str, Any] = {
        "benchmark": "filter step (query + constraint + solve + check)",
        "machine": {"cpus": os.cpu_count(), "loadavg_start": load_start},
        "compile": {
            "warm_up_s": warm_s,
            "kernels_loaded_from_cache": hits,
            "kernels_compiled": misses,
            "cold_compile_s": _cold_compile_s() if args.cold else None,
        },
        "paper": _paper(args.n, args.reference_n),
        "options": {},
    }
    for name in SCENARIOS:
        prep = prepare(load_scenario(builtin_scenario(name)))
        field = prep.zone_fields[max(prep.zone_fields, key=len)]
        v_max = (
            prep.scenario.filter.v_max_mps or SPEED_BOUND_FACTOR * prep.scenario.follower.speed_mps
        )
        for config in GOALS_P99_US:
            sets = {
                "trajectory": _trajectory(prep, config),
                "random": _random_states(field, args.random_n, v_max, seed=len(config)),
            }
            for kind, states in sets.items():
                key = f"{name}/{kind}/{config}"
                out["options"][key] = _options(
                    prep, config, states, passes=args.passes, qp_n=args.qp_n
                )
                print(f"  {key}: done", flush=True)
    out["machine"]["loadavg_end"] = os.getloadavg()
    out["wall_s"] = time.perf_counter() - t0
    _print(out)
    if args.out is not None:
        atomic_write_json(args.out, out)
    return 0


def _print(out: dict[str, Any]) -> None:
    c = out["compile"]
    cold = c["cold_compile_s"]
    print(
        f"compile: warm_up {c['warm_up_s']:.2f} s ({c['kernels_loaded_from_cache']} entry points "
        f"loaded from the cache, {c['kernels_compiled']} compiled)"
        + (f"; cold (no cache) {cold:.1f} s" if cold is not None else "")
    )
    p = out["paper"]
    print(f"\n{'paper filter':<34} {'p50 µs':>9} {'p99 µs':>9}")
    o = p["ours"]
    print(f"{'ours: field.query + rcbf.solve':<34} {o['p50_us']:9.1f} {o['p99_us']:9.1f}")
    ref = p["reference_scipy_rgi_plus_clarabel"]
    print(f"{'scipy RGI + Clarabel (reference)':<34} {ref['p50_us']:9.1f} {ref['p99_us']:9.1f}")
    print(
        f"ratio ours/reference: p50 {p['ratio_p50']:.3f}, p99 {p['ratio_p99']:.3f};"
        f" target p99 ≤ 50 µs; {p['achievable_rate_hz_at_p99']:.0f} Hz at p99"
    )
    head = (
        f"\n{'options step (µs, p50 / p99)':<36} {'states':>6} {'ours':>14} {'ours, median':>14}"
        f" {'today':>17} {'today/ours':>10} {'goal':>5} {'met':>4} | {'QP only: ours':>15}"
        f" {'today':>15} {'Clarabel':>15}"
    )
    print(head)
    print(f"{'':<36} {'':>6} {'':>14} {'of passes':>14}{'':>17} {'p99':>11}")
    print("-" * len(head))
    for key, r in out["options"].items():
        q = r["qp"]

        def pp(d: dict[str, float]) -> str:
            return f"{d['p50_us']:.1f} / {d['p99_us']:.1f}"

        met = "yes" if r["goal_met_median_of_passes"] else "NO"
        print(
            f"{key:<36} {r['states']:>6} {pp(r['ours']):>14} {pp(r['ours_median_of_passes']):>14}"
            f" {pp(r['reference']):>17} {1.0 / r['ratio_p99']:>10.0f} {r['goal_p99_us']:>5.0f}"
            f" {met:>4} | {pp(q['ours']):>15} {pp(q['reference']):>15} {pp(q['clarabel']):>15}"
        )
    print(
        "goal: p99 of the step ≤ 50 µs (ball), ≤ 100 µs (ball+braking); 'met' judges the p99"
        " over states of each state's median over the passes (a step preempted by another"
        " process is not the step's cost); 'ours' is every sample"
    )
    same = all(r["same_decisions"] == r["states"] for r in out["options"].values())
    m = out["machine"]
    print(
        f"same decisions as today's implementation on every state: {'yes' if same else 'NO'}; "
        f"load average {m['loadavg_start'][0]:.2f} → {m['loadavg_end'][0]:.2f} "
        f"on {m['cpus']} CPUs; {out['wall_s']:.0f} s"
    )


if __name__ == "__main__":
    raise SystemExit(main())
