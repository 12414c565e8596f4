r"""The filter options' step as it was before it was compiled: the test oracle (outside the wheel).

The onboard step runs compiled kernels (:mod:`robot.safety_filter.fast`); this
module is the pure-Python/numpy code they replaced, unchanged in behaviour, used
only by the equivalence test (tests/robot/safety_filter/test_fast.py) and the
benchmark (benchmarks/bench_step.py): the ball features and half-planes
(``_Features``, ``_features_rows``, ``_cone_rows``, ``_prune``), the step
(:func:`filter_step`, the inertia pass, ``_braked``), the half-plane solver by full
enumeration (:func:`solve_halfplanes`) and the braking gate (:func:`gate`). It
shares with the product code only what did not change: the options and
parameters, the paper's closed-form ``rcbf.solve``, and the braking module's
closed forms (``motion_path``, ``clearance_m``, ``inertia_drift_m``, …).

:func:`step` is ``SafetyFilterCore.step`` with this module's ``filter_step``.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import logging
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import scipy.optimize

from robot.safety_filter import braking
from robot.safety_filter.braking import SCALES, Gate, LagModel, clearance_m, inertia_drift_m
from robot.safety_filter.config import FilterConfig
from robot.safety_filter.neighbours import NEIGHBOUR_COLUMNS
from robot.safety_filter.options import CONSTANTS as K
from robot.safety_filter.options import PackContext
from robot.safety_filter.rcbf import (
    SLACK_TOL_MPS,
    FilterResult,
    RcbfParams,
    SolveStatus,
    halfplane_inputs,
    solve,
    stop_result,
)
from robot.safety_filter.variants import BallConstraints, StepState, _finite2, _ring
from safenav.plantspec import SINGLE_INTEGRATOR

if TYPE_CHECKING:
    from safenav.field import DistanceField

__all__ = ["ball_constraints", "filter_step", "gate", "local_beta", "solve_halfplanes", "step"]

_log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]


def step(
    core: StepState,
    x_m: float,
    y_m: float,
    u_ref: tuple[float, float],
    *,
    pose_age_s: float = 0.0,
    v_now: tuple[float, float] | None = None,
    v_now_age_s: float = 0.0,
    neighbours: FloatArray | None = None,
    yaw_rad: float = 0.0,
    source_ages_s: tuple[float, ...] = (),
) -> FilterResult:
    """``core.step`` (a core with options) through this module's :func:`filter_step`."""
    no_field = core.field is None and not core.config.sources
    if no_field or not (math.isfinite(x_m) and math.isfinite(y_m)):
        return stop_result(SolveStatus.INVALID_INPUT)
    try:
        return filter_step(
            core,
            x_m,
            y_m,
            u_ref,
            pose_age_s=pose_age_s,
            v_now=v_now,
            v_now_age_s=v_now_age_s,
            neighbours=neighbours,
            yaw_rad=yaw_rad,
            source_ages_s=source_ages_s,
        )
    except Exception:  # never raise on the hot path
        _log.exception("filter variant step failed")
        return stop_result(SolveStatus.SOLVER_ERROR)


# ---------------------------------------------------------------------------
# Ball features


class _Features:
    """Samples of the field around x̂: points, gradients, found obstacle points, vertices."""

    __slots__ = ("corner", "d", "g", "ok", "p", "vertices")

    def __init__(self, field: DistanceField, x: float, y: float, eps_m: float, n: int) -> None:
        rho = eps_m / math.cos(math.pi / n)
        c, s = _ring(n)
        xs = np.concatenate(((x,), x + rho * c))
        ys = np.concatenate(((y,), y + rho * s))
        d, gx, gy = field.query_many(xs, ys)
        self.d = d
        self.g = np.stack((gx, gy), axis=1)
        self.ok = np.isfinite(d) & (d > 0.0)
        dk = np.where(self.ok, d, 0.0)  # no obstacle point where the field found none
        self.p = np.stack((xs - dk * gx, ys - dk * gy), axis=1)
        p = self.p[self.ok]
        g = self.g[self.ok]
        m = len(p)
        self.corner = np.zeros(m, dtype=bool)
        if m == 0:
            self.vertices = np.zeros((0, 2))
            return
        dp = p[:, None, :] - p[None, :, :]
        same_p = np.hypot(dp[..., 0], dp[..., 1]) <= K.tol_p_m * (1.0 + abs(x) + abs(y))
        dg = g[:, None, :] - g[None, :, :]
        same_g = np.hypot(dg[..., 0], dg[..., 1]) <= K.tol_g
        on_line = np.abs(np.einsum("ijk,ik->ij", dp, g)) <= K.tol_p_m * (1.0 + abs(x) + abs(y))
        confirmed = np.any(same_g & on_line & ~same_p, axis=1)
        corner = np.any(same_p & ~same_g, axis=1)
        self.corner = corner
        vert = p[corner | ~confirmed]
        # one representative per distinct point
        keep: list[FloatArray] = []
        for q in vert:
            if not any(abs(q[0] - r[0]) + abs(q[1] - r[1]) <= 2 * K.tol_p_m for r in keep):
                keep.append(q)
        self.vertices = np.array(keep).reshape(-1, 2)


def _cone_rows(
    p: FloatArray,
    x: float,
    y: float,
    eps_m: float,
    *,
    a: float,
    gam: float,
    mu: float,
    arcs: int,
) -> tuple[list[tuple[float, float]], list[float], tuple[float, float, float] | None]:
    """Half-planes of one vertex p over the ball; also (e0x, e0y, θ) of its cone."""
    vx, vy = x - float(p[0]), y - float(p[1])
    dist = math.hypot(vx, vy)
    rows: list[tuple[float, float]] = []
    bs: list[float] = []
    if dist <= eps_m * (1.0 + 1e-12) or dist == 0.0:
        # p inside the ball: every direction, distance ≥ 0.
        c = -a * gam - mu
        for j in range(8):
            t = 2.0 * math.pi * j / 8
            rows.append((math.cos(t), math.sin(t)))
            bs.append(-c if c < 0.0 else -c * math.cos(math.pi / 8))
        return rows, bs, None
    e0x, e0y = vx / dist, vy / dist
    th = math.asin(min(1.0, eps_m / dist))
    half = th / arcs
    psis = [-th + 2.0 * th * j / arcs for j in range(arcs + 1)]
    ct: list[float] = []
    for i in range(arcs):
        lo, hi = psis[i], psis[i + 1]
        ps = 0.0 if lo <= 0.0 <= hi else (lo if abs(lo) < abs(hi) else hi)
        sn = math.sin(ps)
        r = dist * math.cos(ps) - math.sqrt(max(0.0, eps_m * eps_m - dist * dist * sn * sn))
        c = a * (r - gam) - mu
        ct.append(c * math.cos(half) if c >= 0.0 else c)
    for j, ps in enumerate(psis):
        c = min(ct[i] for i in (j - 1, j) if 0 <= i < arcs)
        cs, sn = math.cos(ps), math.sin(ps)
        rows.append((e0x * cs - e0y * sn, e0x * sn + e0y * cs))
        bs.append(-c)
    return rows, bs, (e0x, e0y, th)


def _features_rows(
    feats: _Features,
    x: float,
    y: float,
    eps_m: float,
    params: RcbfParams,
    *,
    gamma_extra_m: float,
    margin_mps: float,
    footprint_gamma_m: float = 0.0,
) -> tuple[list[tuple[float, float]], list[float], int, int]:
    a = params.alpha
    gam = params.gamma + params.field_margin_m + footprint_gamma_m + gamma_extra_m
    # A point two samples saw with different gradients is a vertex (an edge-interior
    # point has one normal): its cone covers it and its samples' lines are no edges.
    edge = ~feats.corner
    g = feats.g[feats.ok][edge]
    p = feats.p[feats.ok][edge]
    off = (x - p[:, 0]) * g[:, 0] + (y - p[:, 1]) * g[:, 1]  # g·(x̂ − p), m
    rows = [(float(r[0]), float(r[1])) for r in g]
    bs = [float(v) for v in (-a * (off - eps_m - gam) + margin_mps)]
    n_edges = len(rows)
    verts = feats.vertices
    arcs = K.arcs if len(verts) <= 4 else K.arcs_many
    for q in verts:
        r2, b2, _ = _cone_rows(q, x, y, eps_m, a=a, gam=gam, mu=margin_mps, arcs=arcs)
        rows += r2
        bs += b2
    return rows, bs, n_edges, len(verts)


def _prune(
    rows: list[tuple[float, float]], bs: list[float], v_max: float | None
) -> tuple[FloatArray, FloatArray]:
    """Drop duplicate normals (keep the largest b) and rows implied by ‖u‖ ≤ v_max.

    Normals within ``same_normal`` (:class:`~robot.safety_filter.options.KernelConstants`)
    of a kept one (each component) are duplicates of it: the first one stays, with the largest b.
    (This was a dict keyed by the normals rounded to 12 decimals, which kept as two
    rows normals 1e-12 apart on either side of a rounding boundary; their candidate
    points were then ranked by the rounding of the objective — a floating-point tie
    the solver broke arbitrarily.)
    """
    keep_a: list[tuple[float, float]] = []
    keep_b: list[float] = []
    for (r1, r2), bv in zip(rows, bs, strict=True):
        nrm = math.hypot(r1, r2)
        if v_max is not None and bv <= -v_max * nrm:
            continue  # g·u ≥ −‖g‖V holds for every ‖u‖ ≤ V
        for j, (k1, k2) in enumerate(keep_a):
            if abs(r1 - k1) <= K.same_normal and abs(r2 - k2) <= K.same_normal:
                keep_b[j] = max(keep_b[j], bv)
                break
        else:
            if bv > -math.inf:
                keep_a.append((r1, r2))
                keep_b.append(bv)
    if not keep_a:
        return np.zeros((0, 2)), np.zeros(0)
    return np.array(keep_a, dtype=np.float64), np.array(keep_b, dtype=np.float64)


def ball_constraints(
    field: DistanceField,
    x_m: float,
    y_m: float,
    eps_m: float,
    params: RcbfParams,
    *,
    n: int = 16,
    gamma_extra_m: float = 0.0,
    margin_mps: float = 0.0,
) -> BallConstraints:
    """Today's :func:`robot.safety_filter.variants.ball_constraints` (documented there)."""
    feats = _Features(field, x_m, y_m, eps_m, n)
    rows, bs, ne, nv = _features_rows(
        feats, x_m, y_m, eps_m, params, gamma_extra_m=gamma_extra_m, margin_mps=margin_mps
    )
    A, b = _prune(rows, bs, params.v_max_mps)
    return BallConstraints(A, b, ne, nv)


def local_beta(field: DistanceField, x_m: float, y_m: float, eps_m: float, n: int = 16) -> float:
    """Today's :func:`robot.safety_filter.variants.local_beta` (documented there)."""
    feats = _Features(field, x_m, y_m, eps_m, n)
    return _local_beta_eps(feats, eps_m)


def _local_beta_eps(feats: _Features, eps_m: float) -> float:
    g0 = feats.g[0]
    if not feats.ok[0]:
        return 2.0
    g = feats.g[feats.ok]
    beta = float(np.max(np.hypot(g[:, 0] - g0[0], g[:, 1] - g0[1])))
    x0 = feats.p[0] + feats.d[0] * g0  # x̂
    for q in feats.vertices:
        vx, vy = float(x0[0] - q[0]), float(x0[1] - q[1])
        dist = math.hypot(vx, vy)
        if dist <= eps_m:
            return 2.0
        th = math.asin(eps_m / dist)
        ang0 = math.atan2(vy, vx)
        for ps in (-th, th):
            beta = max(beta, math.hypot(math.cos(ang0 + ps) - g0[0], math.sin(ang0 + ps) - g0[1]))
        if -(g0[0] * vx + g0[1] * vy) / dist >= math.cos(th):
            return 2.0  # −g0 inside the cone
    return min(2.0, beta)


# ---------------------------------------------------------------------------
# The step


def _beta_rows(
    g0: tuple[float, float], beta: float, c: float
) -> tuple[list[tuple[float, float]], list[float]]:
    """Polygonal form of ``g·u − β‖u‖ ≥ c``: ``(g − β/cos(π/m)·e_i)·u ≥ c`` for m directions e_i.

    Conservative since ``max_i e_i·u ≥ ‖u‖ cos(π/m)``.
    """
    m = K.norm_sides
    k = beta / math.cos(math.pi / m)
    rows: list[tuple[float, float]] = []
    for i in range(m):
        t = 2.0 * math.pi * i / m
        rows.append((g0[0] - k * math.cos(t), g0[1] - k * math.sin(t)))
    return rows, [c] * m


def _trust_rows(
    v_now: tuple[float, float], w_mps: float
) -> tuple[list[tuple[float, float]], list[float]]:
    """Inscribed octagon of ``‖u − v_now‖ ≤ w``: ``−e_i·u ≥ −e_i·v_now − w cos(π/8)``."""
    m = K.trust_sides
    ap = w_mps * math.cos(math.pi / m)
    rows: list[tuple[float, float]] = []
    bs: list[float] = []
    for i in range(m):
        t = 2.0 * math.pi * i / m
        ex, ey = math.cos(t), math.sin(t)
        rows.append((-ex, -ey))
        bs.append(-(ex * v_now[0] + ey * v_now[1]) - ap)
    return rows, bs


def filter_step(
    core: StepState,
    x_m: float,
    y_m: float,
    u_ref: tuple[float, float],
    *,
    pose_age_s: float,
    v_now: tuple[float, float] | None,
    v_now_age_s: float = 0.0,
    neighbours: FloatArray | None = None,
    yaw_rad: float = 0.0,
    source_ages_s: tuple[float, ...] = (),
) -> FilterResult:
    """One step of a filter with options (called by :meth:`SafetyFilterCore.step`)."""
    config = core.config
    params = core.params
    field: Any = core.field if core.field is not None else _NoMap()
    r = _finite2(u_ref)
    bad = not (math.isfinite(pose_age_s) and math.isfinite(yaw_rad) and math.isfinite(v_now_age_s))
    if r is None or bad:
        return stop_result(SolveStatus.INVALID_INPUT)
    obstacles = _obstacles(core, source_ages_s)
    if obstacles is None:
        return stop_result(SolveStatus.INVALID_INPUT)
    slots = _slots(config)
    nb = np.zeros((0, len(NB)))
    if config.neighbours and neighbours is not None:
        nb = np.asarray(neighbours, dtype=float)[: config.max_neighbours]
        if len(nb):
            r = _side_preference(r, (x_m, y_m), nb, config, pose_age_s)
    vb = params.v_max_mps
    lag = _lag_model(core)
    holds = (config.sampled_data or config.braking) and vb is not None
    latency = config.command_latency_s
    switch = braking.switch_margin_m(vb, lag, latency, v_now_age_s) if holds and vb else 0.0
    if config.braking and vb is not None:
        # the inner filter keeps the estimate where the braking check can pass
        extra = braking.inner_gamma_extra_m(vb, lag) + braking.switch_margin_m(
            vb, lag, latency, 0.0
        )
        params = dataclasses.replace(params, gamma=params.gamma + extra)
    eps = params.epsilon
    if config.latency_aware and vb is not None:
        eps += vb * max(0.0, pose_age_s)
    if config.sampled_data and vb is not None:
        eps += vb * lag.dt_s + switch
    inertia = config.sampled_data and core.plant.has_inertia
    vn = _finite2(v_now) if v_now is not None else None
    samples = config.footprint_shape.samples
    multi = len(samples) > 1 and config.constraint == "beta"
    fpg = slots["footprint_map_gamma_m"]
    arm_max = slots["footprint_arm_m"]
    chord = 2.0 * math.sin(0.5 * _fp_turn(config, pose_age_s))

    feats: _Features | None = None
    if config.constraint != "beta" and not multi:
        feats = _Features(field, x_m, y_m, eps, config.ball_samples)
    d0, grad0 = _fp_query(field, samples, x_m, y_m, yaw_rad)
    if math.isnan(d0) or d0 == -math.inf:
        return stop_result(SolveStatus.INVALID_INPUT)
    h0 = d0 - params.field_margin_m - core.params.gamma - fpg
    beta = params.beta
    if config.constraint == "local_beta":
        assert feats is not None
        beta = _local_beta_eps(feats, eps)
    eps_b, spin_b = eps, 0.0
    if multi:
        eps_b = eps + arm_max * chord
        spin_b = config.yaw_rate_max_rps * arm_max
    obs = _Obstacles(config, obstacles, yaw_rad, pose_age_s)
    nb_gam = params.gamma - core.params.gamma  # the braking check's inner allowance
    nb_rows, nb_bs, nb_active, nb_nc = _neighbour_rows(
        nb, (x_m, y_m), pose_age_s, core, gamma_extra_m=nb_gam, margin_mps=0.0
    )

    def map_ball_rows(extra: float, mu: float) -> tuple[list[tuple[float, float]], list[float]]:
        assert feats is not None
        rows, bs, _, _ = _features_rows(
            feats, x_m, y_m, eps, params, gamma_extra_m=extra, margin_mps=mu,
            footprint_gamma_m=fpg,
        )  # fmt: skip
        return rows, bs

    def first_pass() -> FilterResult:
        if config.constraint == "ball":
            rows, bs = map_ball_rows(0.0, 0.0)
            orows, obs_b = obs.rows(params.gamma, 0.0)
            A, b = _prune(rows + orows + nb_rows, bs + obs_b + nb_bs, params.v_max_mps)
            return solve_halfplanes(r, A, b, params)._replace(h=h0)
        gam = params.gamma + fpg
        h = d0 - params.field_margin_m - gam
        orows, obs_b = obs.rows(params.gamma, 0.0)
        if nb_active or (orows and not _implied(orows, obs_b, params.v_max_mps)):
            # the paper's constraint in its polygonal form, with the neighbours' (when one
            # constrains the step) and the sources' rows
            rows, bs = [], []
            if d0 != math.inf:
                c = params.alpha * (eps_b - h) + spin_b
                rows, bs = _beta_rows((float(grad0[0]), float(grad0[1])), beta, c)
            if nb_active:
                rows, bs = nb_rows + rows, nb_bs + bs
            A, b = _prune(rows + orows, bs + obs_b, params.v_max_mps)
            return solve_halfplanes(r, A, b, params)._replace(h=h, multiplier=0.0)
        if d0 == math.inf:
            n0 = math.hypot(*r)
            k = vb / n0 if (vb is not None and n0 > vb) else 1.0
            return FilterResult(np.array((r[0] * k, r[1] * k)), 0.0, SolveStatus.OK, h, 0.0,
                                math.inf)  # fmt: skip
        p1 = dataclasses.replace(
            params, gamma=gam, epsilon=eps_b + spin_b / params.alpha, beta=beta
        )
        return solve(r, d0, grad0, p1)

    res1 = first_pass()
    if not inertia or res1.status in (SolveStatus.INVALID_INPUT, SolveStatus.SOLVER_ERROR):
        res = _braked(
            core,
            (x_m, y_m),
            res1,
            pose_age_s=pose_age_s,
            v_now=vn,
            switch_m=switch,
            neighbours=(nb, nb_nc),
            obs=obs,
        )
        return obs.finish(res)
    # Second pass: the inertia margins for a trust region around the plant velocity.
    u1 = (float(res1.u[0]), float(res1.u[1]))
    vmax_b = vb if vb is not None else 0.0
    if vn is None:
        w = 2.0 * vmax_b
        trust = False
    else:
        cap = math.hypot(*vn) + vmax_b
        w = math.hypot(u1[0] - vn[0], u1[1] - vn[1]) + 0.05 * vmax_b + 1e-3
        w /= math.cos(math.pi / K.trust_sides)
        trust = w < cap
        w = min(w, cap)
    e_m = inertia_drift_m(w, lag.dt_s, lag.tau_s, lag.accel_max_mps2)
    e_m = e_m * (1.0 + K.drift_rel) + K.drift_abs_m
    a = params.alpha
    mu = a * e_m / (-math.expm1(-a * lag.dt_s))
    if config.constraint == "ball":
        rows, bs = map_ball_rows(e_m, mu)
    else:
        c = a * (eps_b - (h0 - e_m)) + mu + spin_b
        rows, bs = _beta_rows((float(grad0[0]), float(grad0[1])), beta, c)
    orows, obs_b = obs.rows(params.gamma + e_m, mu)
    rows += orows
    bs += obs_b
    r2, b2, _, nc2 = _neighbour_rows(
        nb, (x_m, y_m), pose_age_s, core, gamma_extra_m=nb_gam + e_m, margin_mps=mu
    )
    rows += r2
    bs += b2
    if trust and vn is not None:
        tr, tb = _trust_rows(vn, w)
        rows += tr
        bs += tb
    A, b = _prune(rows, bs, params.v_max_mps)
    res2 = solve_halfplanes(r, A, b, params)._replace(h=h0)
    res = _braked(
        core,
        (x_m, y_m),
        res2,
        pose_age_s=pose_age_s,
        v_now=vn,
        switch_m=switch,
        neighbours=(nb, nb_nc or nc2),
        obs=obs,
    )
    return obs.finish(res)


# ---------------------------------------------------------------------------
# The footprint and the obstacle sources (docs/robust_constraint.md § 11)


class _NoMap:
    """A field with no obstacle at all: +inf everywhere (the sources alone)."""

    margin = 0.0

    def query(self, x: float, y: float) -> tuple[float, tuple[float, float]]:
        if not (math.isfinite(x) and math.isfinite(y)):
            return math.nan, (0.0, 0.0)
        return math.inf, (1.0, 0.0)

    def query_many(self, xs: Any, ys: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        xs = np.asarray(xs, dtype=float)
        d = np.where(np.isfinite(xs) & np.isfinite(np.asarray(ys, dtype=float)), np.inf, np.nan)
        return d, np.ones_like(d), np.zeros_like(d)


def _fp_turn(config: Any, age_s: float) -> float:
    """How far the footprint may be turned from the estimate's yaw (rad)."""
    t = 0.0
    if config.latency_aware:
        t += max(0.0, age_s)
    if config.sampled_data:
        t += 1.0 / config.rate_hz + config.command_jitter_s
    return min(math.pi, config.yaw_epsilon_rad + config.yaw_rate_max_rps * t)


def _fp_samples(
    samples: FloatArray, x: float, y: float, yaw: float
) -> list[tuple[float, float, float]]:
    """The footprint's samples at the estimate (map frame) and their distance from the origin."""
    c, s = math.cos(yaw), math.sin(yaw)
    out = []
    for b in samples:
        bx, by = float(b[0]), float(b[1])
        out.append((x + c * bx - s * by, y + s * bx + c * by, math.sqrt(bx * bx + by * by)))
    return out


def _fp_query(
    field: Any, samples: FloatArray, x: float, y: float, yaw: float
) -> tuple[float, tuple[float, float]]:
    """The field at the footprint: the smallest distance over its samples (the first of
    equals) and its gradient; x̂ itself for one sample."""
    if len(samples) <= 1:
        d, g = field.query(x, y)
        return float(d), (float(g[0]), float(g[1]))
    best: tuple[float, tuple[float, float]] | None = None
    for cx, cy, _ in _fp_samples(samples, x, y, yaw):
        d, g = field.query(cx, cy)
        if best is None or d < best[0] or math.isnan(d):
            best = (float(d), (float(g[0]), float(g[1])))
            if math.isnan(d):
                break
    assert best is not None
    return best


def _obstacles(core: StepState, ages: tuple[float, ...]) -> list[list[float]] | None:
    """Every source's rows with their age (one list per row), or None when one is missing."""
    fields = core.local_fields
    if len(ages) != len(fields):
        return [] if not fields and not ages else None
    out: list[list[float]] = []
    for lf, age in zip(fields, ages, strict=True):
        if lf is None or not math.isfinite(age):
            return None
        out.extend([float(v) for v in row[:4]] + [float(age)] for row in lf.rows)
    return out


def _implied(rows: list[tuple[float, float]], bs: list[float], v_max: float | None) -> bool:
    """Every row implied by ‖u‖ ≤ V (what ``_prune`` drops)."""
    assert v_max is not None
    return all(b <= -v_max * math.hypot(r1, r2) for (r1, r2), b in zip(rows, bs, strict=True))


class _Obstacles:
    """The sources' rows of one step (§ 11): the constraint's, the braking check's, contact."""

    def __init__(self, config: Any, rows: list[list[float]], yaw: float, age_s: float) -> None:
        self.config = config
        self.raw = rows
        self.yaw = yaw
        self.turn = _fp_turn(config, age_s)
        self.arm = _slots(config)["footprint_arm_m"]
        self.contact = False
        self.h = math.inf

    def _terms(self, row: list[float], hold: float) -> tuple[float, float, float, float, float]:
        cfg = self.config
        dist, cx, cy, noise, age = row
        t = max(0.0, age) + hold
        spin = cfg.yaw_rate_max_rps
        delta = noise + cfg.v_max_mps * t + self.arm * spin * t
        ddir = delta + (max(dist, 0.0) + self.arm) * spin * t
        if 0.0 < ddir < dist:
            psi = math.asin(ddir / dist)
        else:
            psi = 0.0 if ddir <= 0.0 < dist else math.pi
        th = min(math.pi, psi + self.turn + math.pi / cfg.obstacle_sectors)
        return dist, cx, cy, delta, th

    def _away(self, cx: float, cy: float) -> tuple[float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (-(c * cx - s * cy), -(s * cx + c * cy))

    def rows(self, gam: float, mu: float) -> tuple[list[tuple[float, float]], list[float]]:
        """The constraint's rows with γ_f = ``gam`` and the margin ``mu``; notes contact."""
        cfg = self.config
        hold = 1.0 / cfg.rate_hz + cfg.command_jitter_s if cfg.sampled_data else 0.0
        a, vb = cfg.alpha_per_s, cfg.v_max_mps
        spin = cfg.yaw_rate_max_rps * self.arm
        out_a: list[tuple[float, float]] = []
        out_b: list[float] = []
        for row in self.raw:
            dist, cx, cy, delta, th = self._terms(row, hold)
            clear = dist - delta
            if th >= math.pi:
                self.contact = True
            self.h = min(self.h, clear - cfg.gamma_m)
            out_a.append(self._away(cx, cy))
            out_b.append(-a * (clear - gam) + 2.0 * math.sin(0.5 * th) * vb + spin + mu)
        return out_a, out_b

    def gate_rows(self, offset: float) -> list[tuple[float, float, float, float]]:
        """The braking check's rows (g, b, s): clearance ≥ b − s·ℓ + g·p − offset."""
        out = []
        for row in self.raw:
            dist, cx, cy, delta, th = self._terms(row, 0.0)
            gx, gy = self._away(cx, cy)
            out.append((gx, gy, dist - delta + offset, 2.0 * math.sin(0.5 * th)))
        return out

    def finish(self, res: FilterResult) -> FilterResult:
        """Contact stops; h is the smaller of the map's and the sources'."""
        if not self.raw:
            return res
        if self.contact and res.status not in (SolveStatus.INVALID_INPUT, SolveStatus.SOLVER_ERROR):
            res = res._replace(u=np.zeros(2), status=SolveStatus.ACTIVE, contact=True)
        return res._replace(h=min(res.h, self.h))


def _lag_model(core: StepState) -> LagModel:
    return PackContext(core.config, core.plant, core.params.field_margin_m).lag_model()


def _braked(
    core: StepState,
    xy_m: tuple[float, float],
    res: FilterResult,
    *,
    pose_age_s: float,
    v_now: tuple[float, float] | None,
    switch_m: float,
    neighbours: tuple[FloatArray, bool],
    obs: _Obstacles | None = None,
) -> FilterResult:
    """``res`` through the braking check (:mod:`robot.safety_filter.braking`) if it is on.

    The check's radius is ε + V·age whatever ``latency_aware`` says (the check
    is about the true position now), plus ``switch_m`` (a command begun late, from an
    aged velocity: § 5c). Without ``v_now`` it cannot run: ``res``. ``neighbours``: the
    rows and whether a non-cooperative one constrained the step.
    """
    if not core.config.braking or v_now is None:
        return res
    if res.status in (SolveStatus.INVALID_INPUT, SolveStatus.SOLVER_ERROR):
        return res
    vb = core.params.v_max_mps or 0.0
    eps = core.params.epsilon + vb * max(0.0, pose_age_s) + switch_m
    u = (float(res.u[0]), float(res.u[1]))
    field: Any = core.field if core.field is not None else _NoMap()
    extra = _slots(core.config)["footprint_gate_gamma_m"]
    rows = obs.gate_rows(eps + field.margin + extra) if obs is not None and obs.raw else []
    g = gate(
        field,
        xy_m,
        u,
        eps_m=eps,
        gamma_m=core.params.gamma + extra,
        v_now=v_now,
        model=_lag_model(core),
        certified_before=core.brake_certified,
        rows=rows,
        neighbours=neighbours[0],
        radius_m=core.config.radius,
        non_cooperative_near=neighbours[1],
    )
    core.brake_certified = g.certified
    if g.scale == 1.0:
        return res._replace(certified=g.certified)
    return res._replace(u=np.array(g.u), status=SolveStatus.ACTIVE, certified=g.certified)


# ---------------------------------------------------------------------------
# Half-plane sets: exact active-set enumeration.


@functools.lru_cache(maxsize=64)
def _combos(k: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    pairs = np.array(list(itertools.combinations(range(k), 2)), dtype=np.intp).reshape(-1, 2)
    triples = np.array(list(itertools.combinations(range(k), 3)), dtype=np.intp).reshape(-1, 3)
    return pairs, triples


def _line_circle(e: FloatArray, f: FloatArray, radius: float) -> FloatArray:
    """Both intersections of lines ``e·u = f`` (rows) with ‖u‖ = radius (NaN if none)."""
    ee = np.einsum("ij,ij->i", e, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        foot = (f / ee)[:, None] * e
        half = np.sqrt(radius * radius - f * f / ee)
        perp = np.stack((-e[:, 1], e[:, 0]), axis=1) / np.sqrt(ee)[:, None]
    return np.concatenate((foot + half[:, None] * perp, foot - half[:, None] * perp))


def solve_halfplanes(
    u_ref: Sequence[float] | FloatArray,
    A: Sequence[Sequence[float]] | FloatArray,
    b: Sequence[float] | FloatArray,
    params: RcbfParams,
    slack: bool = True,
) -> FilterResult:
    """Today's :func:`robot.safety_filter.rcbf.solve_halfplanes` (the same problem and
    results, documented there): every candidate point of every active set enumerated
    with numpy over all k rows (O(k⁴) with the slack), the hard problem first with its
    exact-penalty check by scipy's NNLS."""
    args = halfplane_inputs(u_ref, A, b)
    if args is None:
        return stop_result(SolveStatus.INVALID_INPUT)
    r, Am, bv = args
    try:
        with np.errstate(all="ignore"):
            return _halfplanes_impl(np.array(r), Am, bv, params, slack)
    except Exception:
        _log.exception("half-plane solve failed")
        return stop_result(SolveStatus.SOLVER_ERROR)


def _halfplanes_impl(
    r: FloatArray, A: FloatArray, b: FloatArray, p: RcbfParams, use_slack: bool
) -> FilterResult:
    if use_slack and A.shape[0] > 2:
        hard = _halfplanes_enumerate(r, A, b, p, use_slack=False)
        if hard.status != SolveStatus.INFEASIBLE and _penalty_exact(r, hard.u, A, b, p):
            return hard
    return _halfplanes_enumerate(r, A, b, p, use_slack=use_slack)


def _penalty_exact(
    r: FloatArray, u: FloatArray, A: FloatArray, b: FloatArray, p: RcbfParams
) -> bool:
    """True if the hard optimum ``u`` is also the optimum with the shared slack.

    KKT of the slack problem at δ = 0: ``u − r = Σλᵢaᵢ − νu`` over the active
    rows (and the disc), λ, ν ≥ 0, and ``Σλᵢ ≤ ρ`` (the slack's multiplier is
    ρ − Σλᵢ ≥ 0). The multipliers come from a non-negative least-squares fit;
    a poor fit or ``Σλᵢ > ρ`` sends the caller to the full enumeration.
    """
    scale = 1.0 + float(np.max(np.abs(b)))
    act = np.flatnonzero(A @ u - b <= 1e-9 * scale)
    cols = [A[act].T]
    vmax = p.v_max_mps
    disc = vmax is not None and math.hypot(u[0], u[1]) >= vmax * (1.0 - 1e-9)
    if disc:
        cols.append(-u.reshape(2, 1))
    M = np.concatenate(cols, axis=1)
    g = u - r
    if M.shape[1] == 0:
        return bool(math.hypot(g[0], g[1]) <= 1e-9)
    lam, resid = scipy.optimize.nnls(M, g)
    lam_rows = float(np.sum(lam[: len(act)]))
    return bool(resid <= 1e-7 * (1.0 + math.hypot(g[0], g[1]))) and lam_rows <= p.slack_weight


def _halfplanes_enumerate(
    r: FloatArray, A: FloatArray, b: FloatArray, p: RcbfParams, use_slack: bool
) -> FilterResult:
    k = A.shape[0]
    rho = p.slack_weight
    vmax = p.v_max_mps
    cands: list[FloatArray] = [r[None, :]]
    if k:
        pairs, triples = _combos(k)
        aa = np.einsum("ij,ij->i", A, A)
        cands.append(r + ((b - A @ r) / aa)[:, None] * A)
        i, j = pairs[:, 0], pairs[:, 1]
        det = A[i, 0] * A[j, 1] - A[i, 1] * A[j, 0]
        v1 = (b[i] * A[j, 1] - b[j] * A[i, 1]) / det
        v2 = (A[i, 0] * b[j] - A[j, 0] * b[i]) / det
        cands.append(np.stack((v1, v2), axis=1))
        if vmax is not None:
            cands.append(_line_circle(A, b, vmax))
        if use_slack:
            w = r + rho * A
            cands.append(w)
            e = A[i] - A[j]
            f = b[i] - b[j]
            ee = np.einsum("ij,ij->i", e, e)
            wi = w[i]
            cands.append(wi + ((f - np.einsum("ij,ij->i", e, wi)) / ee)[:, None] * e)
            if len(triples):
                M = np.ones((len(triples), 3, 3))
                M[:, :, :2] = A[triples]
                detm = np.linalg.det(M)
                good = np.abs(detm) > 1e-12
                if np.any(good):
                    sol = np.linalg.solve(M[good], b[triples[good]][:, :, None])[:, :, 0]
                    cands.append(sol[:, :2])
            if vmax is not None:
                nw = np.hypot(w[:, 0], w[:, 1])
                cands.append(w * (vmax / nw)[:, None])
                cands.append(_line_circle(e, f, vmax))
    if vmax is not None:
        nr = math.hypot(r[0], r[1])
        if nr > 0.0:
            cands.append((r * (vmax / nr))[None, :])
    U = np.concatenate(cands)
    U = U[np.all(np.isfinite(U), axis=1)]
    if vmax is not None:
        nrm = np.hypot(U[:, 0], U[:, 1])
        over = nrm > vmax
        U[over] *= (vmax / nrm[over])[:, None]  # rounding only; keeps ‖u‖ ≤ V
        U = U[nrm <= vmax * (1.0 + 1e-12)]
    viol = np.max(b[None, :] - U @ A.T, axis=1) if k else np.full(len(U), -np.inf)
    delta = np.maximum(viol, 0.0)
    obj = 0.5 * np.sum((U - r) ** 2, axis=1)
    if use_slack:
        obj = obj + rho * delta
    else:
        scale = 1.0 + (float(np.max(np.abs(b))) if k else 0.0)
        ok = viol <= 1e-9 * scale
        U, delta, obj = U[ok], delta[ok], obj[ok]
        if len(U) == 0:
            return stop_result(SolveStatus.INFEASIBLE)
    best = int(np.argmin(obj))
    u = np.array(U[best], dtype=np.float64)
    dl = float(delta[best])
    res = float(-viol[best]) if k else math.inf
    if not use_slack:
        dl = 0.0
    if dl > SLACK_TOL_MPS:
        status = SolveStatus.RELAXED
    elif u[0] == r[0] and u[1] == r[1]:
        status = SolveStatus.OK
    else:
        status = SolveStatus.ACTIVE
    return FilterResult(u, dl, status, math.nan, 0.0, res)


# ---------------------------------------------------------------------------
# The braking gate


def gate(
    field: DistanceField,
    xy_m: tuple[float, float],
    u: tuple[float, float],
    *,
    eps_m: float,
    gamma_m: float,
    v_now: tuple[float, float],
    model: LagModel,
    certified_before: bool,
    rows: list[tuple[float, float, float, float]] | None = None,
    neighbours: FloatArray | None = None,
    radius_m: float = 0.0,
    non_cooperative_near: bool = False,
) -> Gate:
    """The compiled :func:`robot.safety_filter.variants.gate` (the same decisions, documented
    there): every path sample of every candidate queried with ``field.query_many``; the
    sources' ``rows`` (g, b, s) bound the field at a displacement p by ``b − s·ℓ + g·p``; a
    candidate whose path does not clear the ``neighbours`` (:func:`_neighbours_clear`) is
    skipped; nothing is certified with a non-cooperative neighbour near."""
    nb = np.zeros((0, len(NB))) if neighbours is None else neighbours
    best: tuple[float, tuple[float, float], float] | None = None
    for s in (*SCALES, 0.0):
        cand = (s * float(u[0]), s * float(u[1]))
        if 0.0 < s < 1.0 and math.hypot(*cand) < 1e-6:
            continue
        if len(nb) and not _neighbours_clear(
            nb, xy_m, cand, v_now, eps_m=eps_m, radius_m=radius_m, model=model
        ):
            continue
        c, d_min = _clearance(
            field, xy_m, cand, eps_m=eps_m, gamma_m=gamma_m, v_now=v_now, model=model,
            rows=rows or [],
        )  # fmt: skip
        if c >= 0.0:
            return Gate(cand, s, not non_cooperative_near)
        if best is None or d_min > best[0] + 1e-9:
            best = (d_min, cand, s)
    if certified_before:
        return Gate((0.0, 0.0), 0.0, not non_cooperative_near)
    if best is None:  # no candidate clears the neighbours: brake
        return Gate((0.0, 0.0), 0.0, False)
    return Gate(best[1], best[2], False)


def _clearance(
    field: Any,
    xy_m: tuple[float, float],
    u: tuple[float, float],
    *,
    eps_m: float,
    gamma_m: float,
    v_now: tuple[float, float],
    model: LagModel,
    rows: list[tuple[float, float, float, float]],
) -> tuple[float, float]:
    """:func:`robot.safety_filter.braking.clearance_m` with the sources' rows: the field at a
    path sample is the smaller of the map's and every row's bound; +inf (no obstacle at all)
    is clear."""
    if not rows and core_field_is_map(field):
        return clearance_m(field, xy_m, u, eps_m=eps_m, gamma_m=gamma_m, v_now=v_now, model=model)
    path, length, sigma = braking.motion_path(v_now, u, model)
    d, _, _ = field.query_many(xy_m[0] + path[:, 0], xy_m[1] + path[:, 1])
    d = np.asarray(d, dtype=np.float64)
    for gx, gy, b, s in rows:
        d = np.minimum(d, (b - s * length) + gx * path[:, 0] + gy * path[:, 1])
    if np.any(np.isnan(d) | (d == -math.inf)):
        return -math.inf, -math.inf
    d_min = float(np.min(d))
    need = braking.required_m(eps_m, gamma_m, field.margin, sigma, length)
    return d_min - need, d_min


def core_field_is_map(field: Any) -> bool:
    """Whether ``field`` is a map's field (not the empty one)."""
    return not isinstance(field, _NoMap)


def _slots(config: Any) -> dict[str, float]:
    """The footprint's kernel slots of ``config`` (they do not depend on the plant)."""
    values = dict(config.kernel_values(SINGLE_INTEGRATOR, 0.0))
    return {k: float(v) for k, v in values.items() if k.startswith("footprint_")}


# ---------------------------------------------------------------------------
# Neighbours (docs/robust_constraint.md §10)

#: A neighbour row's columns by name (robot.safety_filter.neighbours.NEIGHBOUR_COLUMNS).
NB = {c: i for i, c in enumerate(NEIGHBOUR_COLUMNS)}


def _neighbour_rows(
    nb: FloatArray,
    xy_m: tuple[float, float],
    age_s: float,
    core: StepState,
    *,
    gamma_extra_m: float,
    margin_mps: float,
) -> tuple[list[tuple[float, float]], list[float], int, bool]:
    """Each neighbour's pair constraint over the ball of relative positions as a vertex cone
    (:func:`_cone_rows`): (rows, b, neighbours with a row not implied by ‖u‖ ≤ V, whether a
    non-cooperative one is among them)."""
    config = core.config
    v = float(config.v_max_mps or 0.0)
    hold = config.horizon_s
    rows: list[tuple[float, float]] = []
    bs: list[float] = []
    active = 0
    nc = False
    for row in nb:
        rho = (
            config.epsilon_m
            + v * (max(0.0, age_s) + hold)
            + row[NB["epsilon_m"]]
            + row[NB["v_max_mps"]] * (max(0.0, row[NB["age_s"]]) + hold)
        )
        gam = config.radius + row[NB["radius_m"]] + gamma_extra_m
        coop = row[NB["cooperative"]] != 0.0
        a = K.neighbour_share * config.alpha_per_s if coop else config.alpha_per_s
        mu = K.neighbour_share * margin_mps if coop else margin_mps + row[NB["v_max_mps"]]
        p = np.array((row[NB["x_m"]], row[NB["y_m"]]))
        r2, b2, _ = _cone_rows(p, xy_m[0], xy_m[1], float(rho), a=a, gam=gam, mu=mu, arcs=K.arcs)
        if any(bv > -v * math.hypot(*rw) for rw, bv in zip(r2, b2, strict=True)):
            active += 1
            nc = nc or not coop
        rows += r2
        bs += b2
    return rows, bs, active, nc


def _side_preference(
    r: tuple[float, float],
    xy_m: tuple[float, float],
    nb: FloatArray,
    config: FilterConfig,
    age_s: float,
) -> tuple[float, float]:
    """u_ref turned clockwise onto the right tangent of every near neighbour's danger disc
    it heads into (the compiled ``side_preference``, documented there)."""
    theta, reach = config.side_preference_rad, config.side_distance_m
    speed = math.hypot(*r)
    if theta <= 0.0 or speed <= 0.0:
        return r
    v = float(config.v_max_mps or 0.0)
    hold = config.horizon_s
    heading = math.atan2(r[1], r[0])
    turn = 0.0
    for row in nb:
        dx, dy = row[NB["x_m"]] - xy_m[0], row[NB["y_m"]] - xy_m[1]
        dist = math.hypot(dx, dy)
        rho = (
            config.epsilon_m
            + v * (max(0.0, age_s) + hold)
            + row[NB["epsilon_m"]]
            + row[NB["v_max_mps"]] * (max(0.0, row[NB["age_s"]]) + hold)
        )
        disc = config.radius + row[NB["radius_m"]] + rho + K.side_pad_m
        if dist <= 0.0 or dist - disc >= reach:
            continue
        phi = math.asin(min(1.0, disc / dist))
        rel = heading - math.atan2(dy, dx)
        psi = math.atan2(math.sin(rel), math.cos(rel))
        if abs(psi) < phi:
            turn = max(turn, psi + phi)
    turn = min(turn, theta)
    if turn <= 0.0:
        return r
    cs, sn = math.cos(turn), math.sin(turn)
    return (r[0] * cs + r[1] * sn, -r[0] * sn + r[1] * cs)


def _neighbours_clear(
    nb: FloatArray,
    xy_m: tuple[float, float],
    u: tuple[float, float],
    v_now: tuple[float, float],
    *,
    eps_m: float,
    radius_m: float,
    model: LagModel,
) -> bool:
    """Whether the path of u (:func:`robot.safety_filter.braking.motion_path`: held samples,
    then the braking segment, taken whole) keeps every point ``r_i + r_j + ε' + R_j + σ/2 +
    A`` from each neighbour's x̂_j (R_j: a cooperative one's certified path from where it may
    be, ε_j + V_j·age + path_j; a non-cooperative one's reach over the hold,
    ε_j + V_j·(age + dt))."""
    path, length, sigma = braking.motion_path(v_now, u, model)
    vmax = max(math.hypot(*v_now), math.hypot(*u))
    n1 = max(1, math.ceil(vmax * model.dt_s / braking.SPACING_M))
    held = path[: n1 + 1]
    gx, gy = v_now[0] - u[0], v_now[1] - u[1]
    w0 = math.hypot(gx, gy)
    ex, ey = (gx / w0, gy / w0) if w0 > 0.0 else (0.0, 0.0)
    w1 = braking._gap(w0, model.dt_s, model.tau_s, model.accel_max_mps2)
    v1 = (u[0] + ex * w1, u[1] + ey * w1)
    s1 = math.hypot(*v1)
    brake = braking.stopping_m(s1, model.tau_s, model.accel_max_mps2)
    allow = 0.5 * sigma + K.allow_rel * length + K.allow_abs_m
    for row in nb:
        cx, cy = row[NB["x_m"]] - xy_m[0], row[NB["y_m"]] - xy_m[1]
        age = max(0.0, row[NB["age_s"]])
        if row[NB["cooperative"]] != 0.0:
            hold = row[NB["v_max_mps"]] * age + row[NB["path_m"]]
        else:
            hold = row[NB["v_max_mps"]] * (age + model.dt_s)
        need = radius_m + row[NB["radius_m"]] + eps_m + row[NB["epsilon_m"]] + hold + allow
        if math.hypot(cx, cy) - length > need:
            continue
        if any(math.hypot(px - cx, py - cy) < need for px, py in held):
            return False
        if not (brake <= 0.0 or s1 == 0.0):
            hx, hy = held[-1]
            dx, dy = v1[0] / s1, v1[1] / s1
            sp = min(brake, max(0.0, (cx - hx) * dx + (cy - hy) * dy))
            if math.hypot(hx + dx * sp - cx, hy + dy * sp - cy) < need:
                return False
    return True
