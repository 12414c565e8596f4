"""Tests of the RCBF solver against Clarabel and of its fail-safe behaviour."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from robot.safety_filter.rcbf import (
    RcbfParams,
    SolveStatus,
    solve,
    solve_halfplanes,
    solve_multi,
)
from safenav.errors import ConfigError

GAMMA = 0.29


def _clarabel_settings() -> Any:
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.tol_gap_abs = 1e-12
    s.tol_gap_rel = 1e-12
    s.tol_feas = 1e-12
    return s


def clarabel_rcbf(
    r: np.ndarray, d: float, g: np.ndarray, p: RcbfParams
) -> tuple[np.ndarray, float]:
    """The same problem as an SOCP: x = (u1, u2, δ), min ½‖u − r‖² + ρδ."""
    c = p.alpha * (p.epsilon - (d - p.field_margin_m - p.gamma))
    P = sp.csc_matrix(np.diag([1.0, 1.0, 0.0]))
    q = np.array([-r[0], -r[1], p.slack_weight])
    rows = [[0, 0, -1.0], [-g[0], -g[1], -1.0], [-p.beta, 0, 0], [0, -p.beta, 0]]
    b = [0.0, -c, 0.0, 0.0]  # δ ≥ 0; (g·u + δ − c, βu) ∈ SOC
    cones = [clarabel.NonnegativeConeT(1), clarabel.SecondOrderConeT(3)]
    if p.v_max_mps is not None:  # (V, u) ∈ SOC
        rows += [[0, 0, 0], [-1, 0, 0], [0, -1, 0]]
        b += [p.v_max_mps, 0.0, 0.0]
        cones.append(clarabel.SecondOrderConeT(3))
    A = sp.csc_matrix(np.array(rows, dtype=float))
    sol = clarabel.DefaultSolver(P, q, A, np.array(b), cones, _clarabel_settings()).solve()
    x = np.array(sol.x)
    return x[:2], float(x[2])


def clarabel_halfplanes(
    r: np.ndarray, A: np.ndarray, b: np.ndarray, p: RcbfParams
) -> tuple[np.ndarray, float]:
    k = A.shape[0]
    P = sp.csc_matrix(np.diag([1.0, 1.0, 0.0]))
    q = np.array([-r[0], -r[1], p.slack_weight])
    rows = np.vstack([[0, 0, -1.0], -np.hstack([A, np.ones((k, 1))])])
    bb = np.concatenate([[0.0], -b])
    cones = [clarabel.NonnegativeConeT(k + 1)]
    if p.v_max_mps is not None:
        rows = np.vstack([rows, [[0, 0, 0], [-1, 0, 0], [0, -1, 0]]])
        bb = np.concatenate([bb, [p.v_max_mps, 0.0, 0.0]])
        cones.append(clarabel.SecondOrderConeT(3))
    sol = clarabel.DefaultSolver(P, q, sp.csc_matrix(rows), bb, cones, _clarabel_settings()).solve()
    x = np.array(sol.x)
    return x[:2], float(x[2])


def objective(u: np.ndarray, slack: float, r: np.ndarray, p: RcbfParams) -> float:
    return 0.5 * float(np.sum((u - r) ** 2)) + p.slack_weight * slack


def random_case(rng: np.random.Generator) -> tuple[np.ndarray, float, np.ndarray, RcbfParams]:
    beta = float(rng.choice([0.0, 0.95, 1.0, 2.0, rng.uniform(0.0, 2.0)]))
    eps = float(rng.choice([0.0, 0.25]))
    vmax = None if rng.random() < 0.5 else float(rng.uniform(0.2, 1.5))
    p = RcbfParams(
        epsilon=eps, beta=beta, gamma=GAMMA, alpha=float(rng.uniform(0.5, 5.0)), v_max_mps=vmax
    )
    r = rng.normal(size=2) * rng.uniform(0.0, 1.5)
    th = rng.uniform(0.0, 2.0 * math.pi)
    g = np.array([math.cos(th), math.sin(th)])
    d = GAMMA + float(rng.uniform(-0.3, 0.6))  # h from −0.3 to 0.6 m: h < 0, h < ε, inactive
    return r, d, g, p


N_CASES = 1000


@pytest.fixture(scope="module")
def exact_vs_clarabel() -> list[tuple[float, float, float, float, float, bool]]:
    """Per case: ‖Δu‖, |Δδ|, f_exact − f_clarabel, residual + slack, ‖u‖ − V, relaxed."""
    rng = np.random.default_rng(12345)
    out = []
    for _ in range(N_CASES):
        r, d, g, p = random_case(rng)
        res = solve(r, d, g, p)
        u_c, dl_c = clarabel_rcbf(r, d, g, p)
        vgap = -math.inf if p.v_max_mps is None else float(np.linalg.norm(res.u)) - p.v_max_mps
        out.append(
            (
                float(np.linalg.norm(res.u - u_c)),
                abs(res.slack - dl_c),
                objective(res.u, res.slack, r, p) - objective(u_c, dl_c, r, p),
                res.residual + res.slack,
                vgap,
                res.status is SolveStatus.RELAXED,
            )
        )
    return out


def test_exact_is_feasible_and_never_worse_than_clarabel(
    exact_vs_clarabel: list[tuple[float, float, float, float, float, bool]],
) -> None:
    arr = np.array(exact_vs_clarabel)
    assert np.all(arr[:, 3] >= -1e-12)  # robust constraint holds with the reported slack
    assert np.all(arr[:, 4] <= 1e-12)  # speed limit
    # objective ≤ Clarabel's, up to Clarabel's feasibility tolerance × ρ (1e-12 × 1e4)
    assert np.all(arr[:, 2] <= 1e-8)


def test_exact_matches_clarabel(
    exact_vs_clarabel: list[tuple[float, float, float, float, float, bool]],
) -> None:
    """u and δ agree with Clarabel's optimum.

    Clarabel (an interior-point method) locates u on a curved cone boundary
    only to about √gap: even a plain disc projection is off by ~3e-7 at
    tol 1e-12. Measured on these 1,000 cases: slack within 1e-6 everywhere;
    u within 1e-6 in 95.8 % of the cases (asserted ≥ 95 %) and within 5e-4 in all; in every
    mismatch our objective is the lower one (test above).
    """
    arr = np.array(exact_vs_clarabel)
    assert np.all(arr[:, 1] <= 1e-6)
    assert np.mean(arr[:, 0] <= 1e-6) >= 0.95
    assert np.all(arr[:, 0] <= 5e-4)


def test_random_cases_cover_all_branches(
    exact_vs_clarabel: list[tuple[float, float, float, float, float, bool]],
) -> None:
    relaxed = sum(1 for row in exact_vs_clarabel if row[5])
    assert 50 < relaxed < N_CASES - 50


def test_nominal_equals_classic_projection() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        p = RcbfParams(epsilon=0.0, beta=0.0, gamma=GAMMA, alpha=float(rng.uniform(0.5, 5)))
        r = rng.normal(size=2)
        th = rng.uniform(0, 2 * math.pi)
        g = np.array([math.cos(th), math.sin(th)])
        d = GAMMA + float(rng.uniform(-0.3, 0.3))
        h = d - GAMMA
        expected = r + max(0.0, -p.alpha * h - g @ r) * g
        res = solve(r, d, g, p)
        assert np.allclose(res.u, expected, atol=1e-12)
        assert res.slack == 0.0


def test_inactive_returns_u_ref_exactly() -> None:
    p = RcbfParams(epsilon=0.25, beta=0.95, gamma=GAMMA, alpha=1.0)
    r = [0.3, -0.2]
    res = solve(r, 2.0, [1.0, 0.0], p)
    assert res.status is SolveStatus.OK
    assert res.u.tolist() == r
    assert res.slack == 0.0
    assert res.u.shape == (2,)


@pytest.mark.parametrize("beta", [1.05, 1.5, 2.0])
@pytest.mark.parametrize("h", [-0.1, 0.0, 0.1, 0.25])
def test_beta_ge_one_below_epsilon_is_stuck(beta: float, h: float) -> None:
    p = RcbfParams(epsilon=0.25, beta=beta, gamma=GAMMA, alpha=2.0)
    for r in ([0.5, 0.0], [0.0, 0.5], [-0.4, 0.3], [0.3, 0.3]):
        res = solve(r, GAMMA + h, [1.0, 0.0], p)
        assert np.linalg.norm(res.u) <= 1e-12
        assert res.slack == pytest.approx(p.alpha * (p.epsilon - h), abs=1e-12)
        expected = SolveStatus.RELAXED if h < p.epsilon else SolveStatus.ACTIVE
        assert res.status is expected


def test_beta_one_stops_when_reference_points_at_obstacle() -> None:
    p = RcbfParams(epsilon=0.25, beta=1.0, gamma=GAMMA, alpha=2.0)
    res = solve([-0.5, 0.1], GAMMA + 0.1, [1.0, 0.0], p)
    assert np.linalg.norm(res.u) <= 1e-12
    assert res.slack == pytest.approx(0.3, abs=1e-9)
    tangential = solve([0.0, 0.5], GAMMA + 0.1, [1.0, 0.0], p)
    assert np.linalg.norm(tangential.u) <= 1e-3  # crawls: O(‖r‖²/ρ)


def test_non_unit_gradient_is_handled() -> None:
    rng = np.random.default_rng(3)
    for _ in range(100):
        r, d, g, p = random_case(rng)
        g = g * float(rng.uniform(0.5, 1.5))
        res = solve(r, d, g, p)
        u_c, dl_c = clarabel_rcbf(r, d, g, p)
        assert res.residual + res.slack >= -1e-12
        assert objective(res.u, res.slack, r, p) <= objective(u_c, dl_c, r, p) + 1e-8
        assert np.linalg.norm(res.u - u_c) <= 5e-4


def test_speed_limit_holds() -> None:
    p = RcbfParams(epsilon=0.25, beta=0.5, gamma=GAMMA, alpha=1.0, v_max_mps=0.5)
    res = solve([3.0, 4.0], 5.0, [1.0, 0.0], p)
    assert np.allclose(res.u, [0.3, 0.4])


BAD = [math.nan, math.inf, -math.inf]


@pytest.mark.parametrize("bad", BAD)
def test_non_finite_inputs_give_invalid_input(bad: float) -> None:
    p = RcbfParams(epsilon=0.25, beta=0.95, gamma=GAMMA, alpha=1.0)
    for args in (
        ([bad, 0.0], 1.0, [1.0, 0.0]),
        ([0.0, 0.1], bad, [1.0, 0.0]),
        ([0.0, 0.1], 1.0, [0.0, bad]),
    ):
        for backend in ("exact", "osqp"):
            res = solve(*args, dataclasses.replace(p, backend=backend))
            assert res.status is SolveStatus.INVALID_INPUT
            assert res.u.tolist() == [0.0, 0.0]
    res = solve_multi([0.1, 0.0], [1.0, bad], [[1.0, 0.0], [0.0, 1.0]], p)
    assert res.status is SolveStatus.INVALID_INPUT
    res = solve_halfplanes([0.1, 0.0], [[1.0, bad]], [0.0], p)
    assert res.status is SolveStatus.INVALID_INPUT


def test_malformed_inputs_give_invalid_input() -> None:
    p = RcbfParams(epsilon=0.25, beta=0.95, gamma=GAMMA, alpha=1.0)
    for u_ref, grad in (([1.0], [1.0, 0.0]), ([1.0, 2.0, 3.0], [1.0, 0.0]), ("ab", [1.0, 0.0])):
        res = solve(u_ref, 1.0, grad, p)  # type: ignore[arg-type]
        assert res.status is SolveStatus.INVALID_INPUT


floats = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=300, deadline=None)
@given(
    r1=floats,
    r2=floats,
    d=floats,
    g1=floats,
    g2=floats,
    beta=st.floats(0.0, 2.0),
    vmax=st.one_of(st.none(), st.floats(1e-3, 10.0)),
)
def test_never_raises_and_stays_bounded(
    *, r1: float, r2: float, d: float, g1: float, g2: float, beta: float, vmax: float | None
) -> None:
    p = RcbfParams(epsilon=0.25, beta=beta, gamma=GAMMA, alpha=1.0, v_max_mps=vmax)
    res = solve([r1, r2], d, [g1, g2], p)
    assert res.u.shape == (2,)
    assert np.all(np.isfinite(res.u))
    assert res.slack >= 0.0
    if vmax is not None:
        assert np.linalg.norm(res.u) <= vmax * (1.0 + 1e-12)
    if not all(math.isfinite(x) for x in (r1, r2, d, g1, g2)):
        assert res.status is SolveStatus.INVALID_INPUT
        assert res.u.tolist() == [0.0, 0.0]


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("epsilon", -0.1),
        ("epsilon", math.nan),
        ("beta", -1.0),
        ("gamma", -0.2),
        ("alpha", 0.0),
        ("alpha", "fast"),
        ("field_margin_m", -1.0),
        ("slack_weight", 0.0),
        ("v_max_mps", -1.0),
        ("backend", "gurobi"),
        ("polygon_sides", 3),
        ("polygon_sides", 8.0),
    ],
)
def test_bad_params_raise_config_error_naming_field(field: str, value: object) -> None:
    kwargs: dict[str, Any] = {"epsilon": 0.25, "beta": 0.95, "gamma": GAMMA, "alpha": 1.0}
    kwargs[field] = value
    with pytest.raises(ConfigError, match=field):
        RcbfParams(**kwargs)


def test_params_l_alpha_and_field_margin() -> None:
    p = RcbfParams(epsilon=0.25, beta=0.0, gamma=GAMMA, alpha=3.0, field_margin_m=0.05)
    assert p.l_alpha == 3.0
    res = solve([0.0, 0.0], 1.0, [1.0, 0.0], p)
    assert res.h == pytest.approx(1.0 - 0.05 - GAMMA)


# --- OSQP backend -------------------------------------------------------------

OSQP_CASES = 1000


def test_osqp_backend_is_never_less_cautious_and_never_fails() -> None:
    """OSQP's u satisfies the true-norm robust constraint with its slack, on every case.

    Failure rate: the two-phase solve (least slack exactly, then the QP with
    the slack fixed) returns SOLVER_ERROR on 0 of these 1,000 cases (the
    single-phase ρ = 1e4 QP failed on ~24 %, nearly all that need slack).

    Distance to the exact optimum, measured where both need no slack: the
    polygon (n = 16) inflates ‖u‖ by ≤ 1/cos(π/16) = 1.0196 and the
    inscribed speed polygon snaps far references towards its vertices, so
    ‖u_osqp − u*‖ ≤ 0.3·max(‖u*‖, v_max) (the n-gon's angular sector
    sin(π/16) ≈ 0.195 plus the radial 2 %), and ≤ 1e-6 when β = 0 without
    a speed limit (then the problem is the same QP); measured max 0.22 on
    10,000 benchmark cases. Not for β ≥ 0.9: there the polygon's 2 %
    inflation of ‖u‖ is comparable to 1 − β itself, so the polygonal
    feasible set is much smaller (measured: up to 3.1·‖u*‖ apart without a
    speed limit, 0.86·v_max with one; the polygonal answer is the cautious one).
    """
    rng = np.random.default_rng(99)
    n_relaxed = 0
    for _ in range(OSQP_CASES):
        r, d, g, p = random_case(rng)
        ex = solve(r, d, g, p)
        q = solve(r, d, g, dataclasses.replace(p, backend="osqp"))
        assert q.status is not SolveStatus.SOLVER_ERROR
        nu = float(np.linalg.norm(q.u))
        c = p.alpha * (p.epsilon - (d - p.gamma))
        assert g @ q.u - p.beta * nu + q.slack >= c - 1e-9
        assert q.residual + q.slack >= -1e-12
        if p.v_max_mps is not None:
            assert nu <= p.v_max_mps * (1 + 1e-12)
        if q.status is SolveStatus.RELAXED:
            n_relaxed += 1
        elif ex.status is not SolveStatus.RELAXED and p.beta < 0.9:
            scale = max(float(np.linalg.norm(ex.u)), p.v_max_mps or 0.0)
            assert np.linalg.norm(q.u - ex.u) <= 0.3 * scale + 1e-6
            if p.beta == 0.0 and p.v_max_mps is None:
                assert np.linalg.norm(q.u - ex.u) <= 1e-6
    assert n_relaxed >= OSQP_CASES // 5  # the hard cases are really exercised


def test_osqp_backend_exact_penalty_gives_zero_slack_when_feasible() -> None:
    """δ = 0 exactly where the hard problem is feasible, also far inside the penalty."""
    p = RcbfParams(epsilon=0.25, beta=0.5, gamma=GAMMA, alpha=2.0, backend="osqp")
    res = solve([-0.5, 0.2], GAMMA + 0.1, [1.0, 0.0], p)  # c = 0.3 > 0: must move away
    assert res.status is SolveStatus.ACTIVE
    assert res.slack == 0.0
    assert res.u[0] > 0.3


def test_osqp_backend_stuck_case_reports_least_slack() -> None:
    """β = 2 below ε: no u satisfies the hard constraint; u = 0 with δ = c, not SOLVER_ERROR."""
    p = RcbfParams(epsilon=0.25, beta=2.0, gamma=GAMMA, alpha=2.0, backend="osqp")
    res = solve([0.5, 0.3], GAMMA + 0.1, [1.0, 0.0], p)
    assert res.status is SolveStatus.RELAXED
    assert np.linalg.norm(res.u) <= 1e-9
    assert res.slack == pytest.approx(0.3, abs=1e-9)


def test_solve_multi_least_slack_between_two_walls() -> None:
    """Two walls both violated (each needs 0.1 m/s outwards): the slack is shared, not a stop."""
    p = RcbfParams(epsilon=0.25, beta=0.0, gamma=GAMMA, alpha=1.0, v_max_mps=1.0)
    res = solve_multi([0.5, 0.3], [0.44, 0.44], [[0.0, 1.0], [0.0, -1.0]], p)
    assert res.status is SolveStatus.RELAXED
    # ±u_y ≥ 0.1 − δ_± : least total slack 0.2, so the reported (largest) slack is ≤ 0.2
    assert 0.1 - 1e-9 <= res.slack <= 0.2 + 1e-9
    assert res.residual + res.slack >= -1e-12


def test_solve_multi_two_walls_corridor() -> None:
    """Two facing walls 1.1 m apart: the robust filter stops lateral motion."""
    p = RcbfParams(epsilon=0.25, beta=0.0, gamma=GAMMA, alpha=1.0, v_max_mps=1.0)
    res = solve_multi([0.5, 0.3], [0.55, 0.55], [[0.0, 1.0], [0.0, -1.0]], p)
    assert res.status is SolveStatus.ACTIVE
    # each wall: ±u_y ≥ a(ε − h) = 0.25 − 0.26 = −0.01 ⇒ |u_y| ≤ 0.01
    assert abs(res.u[1]) <= 0.01 + 1e-6
    assert res.u[0] == pytest.approx(0.5, abs=1e-5)


# --- half-plane sets ---------------------------------------------------------


def test_halfplanes_match_clarabel() -> None:
    rng = np.random.default_rng(2024)
    errs = []
    for _ in range(500):
        k = int(rng.integers(1, 12))
        ang = rng.uniform(0, 2 * math.pi, size=k)
        A = np.stack([np.cos(ang), np.sin(ang)], axis=1) * rng.uniform(0.5, 1.5, size=(k, 1))
        b = rng.uniform(-0.6, 0.4, size=k)
        vmax = None if rng.random() < 0.5 else float(rng.uniform(0.2, 1.5))
        p = RcbfParams(epsilon=0.25, beta=0.0, gamma=GAMMA, alpha=1.0, v_max_mps=vmax)
        r = rng.normal(size=2)
        res = solve_halfplanes(r, A, b, p)
        u_c, dl_c = clarabel_halfplanes(r, A, b, p)
        assert np.all(A @ res.u + res.slack >= b - 1e-12)
        assert objective(res.u, res.slack, r, p) <= objective(u_c, dl_c, r, p) + 1e-8
        assert abs(res.slack - dl_c) <= 1e-6
        errs.append(float(np.linalg.norm(res.u - u_c)))
    errs_arr = np.array(errs)
    assert np.mean(errs_arr <= 1e-6) >= 0.97
    assert np.all(errs_arr <= 5e-4)


def test_halfplanes_hard_first_pass_equals_the_full_enumeration() -> None:
    """The hard-first shortcut (exact-penalty check by KKT multipliers) changes nothing."""
    from oracle.safety_filter import _halfplanes_enumerate

    rng = np.random.default_rng(7)
    shortcut = 0
    for _ in range(300):
        k = int(rng.integers(3, 40))
        ang = rng.uniform(0, 2 * math.pi, size=k)
        A = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        b = rng.uniform(-0.6, 0.1, size=k)
        vmax = None if rng.random() < 0.3 else float(rng.uniform(0.2, 1.5))
        p = RcbfParams(epsilon=0.25, beta=0.0, gamma=GAMMA, alpha=1.0, v_max_mps=vmax)
        r = rng.normal(size=2)
        fast = solve_halfplanes(r, A, b, p)
        full = _halfplanes_enumerate(r, A, b, p, use_slack=True)
        shortcut += fast.slack == 0.0
        assert objective(fast.u, fast.slack, r, p) <= objective(full.u, full.slack, r, p) + 1e-9
        assert fast.slack == pytest.approx(full.slack, abs=1e-9)
        assert np.allclose(fast.u, full.u, atol=1e-7)
    assert 30 <= shortcut < 300  # both paths are exercised


def test_halfplanes_hard_infeasible_stops() -> None:
    p = RcbfParams(epsilon=0.25, beta=0.0, gamma=GAMMA, alpha=1.0)
    A = [[1.0, 0.0], [-1.0, 0.0]]
    b = [0.5, 0.5]  # u_x ≥ 0.5 and u_x ≤ −0.5
    hard = solve_halfplanes([0.2, 0.1], A, b, p, slack=False)
    assert hard.status is SolveStatus.INFEASIBLE
    assert hard.u.tolist() == [0.0, 0.0]
    soft = solve_halfplanes([0.2, 0.1], A, b, p)
    assert soft.status is SolveStatus.RELAXED
    assert soft.slack == pytest.approx(0.5, abs=1e-9)
