r"""Filter options beyond the paper: a robust constraint that is not blind, latency and inertia.

The argument (assumptions, lemmas, proofs, units) is in ``docs/robust_constraint.md``;
the docstrings here state the formulas. Notation: x̂ the estimate (map frame, m),
B = {x : ‖x − x̂‖ ≤ ε'} the ball of true positions, h = d − m_f − γ (m),
α(h) = a·h (a in 1/s), V the speed bound (m/s).

Constraints (``FilterOptions.constraint``)
------------------------------------------
* ``"beta"`` — the paper's ``∇h(x̂)·u − β‖u‖ ≥ −a(h(x̂) − ε')`` (:func:`rcbf.solve`).
* ``"ball"`` — *features* from n + 1 field samples: x̂ and n points on the circle of
  radius ρ = ε'/cos(π/n). Sample k gives ``d_k, g_k`` and the obstacle point
  ``p_k = x_k − d_k g_k``. Every sample yields the **edge half-plane**

      g_k·u ≥ −a(g_k·(x̂ − p_k) − ε' − γ_f) + μ,     γ_f = γ + m_f + E,

  the exact worst case over B of the CBF condition of the straight wall through
  p_k with normal g_k (the barrier is affine in x there). A point ``p_k`` that is
  not confirmed as an edge point (no other sample saw a different point of the
  same line with the same normal), or that two samples saw with different
  gradients, is also a **vertex**: its condition ``n·u ≥ −a(‖x − p‖ − γ_f) + μ``,
  ``n = (x − p)/‖x − p‖``, over all x ∈ B is the cone of directions of half-angle
  θ = asin(ε'/D) (D = ‖x̂ − p‖), cut into M sub-arcs of width Δ = 2θ/M; on a
  sub-arc the distance is at least ``r(ψ*) = D cos ψ* − √(ε'² − D² sin² ψ*)``
  (ψ* the angle of the sub-arc nearest to 0), and the sub-arc holds if both end
  directions hold with ``c̃ = c·cos(Δ/2)`` (c ≥ 0) or ``c̃ = c`` (c < 0),
  ``c = a(r(ψ*) − γ_f) − μ``. Certified under the resolution assumption R of the
  document (every edge or vertex nearest to a point of B is found by a sample).
  Solved exactly by :func:`rcbf.solve_halfplanes`.
* ``"local_beta"`` — the paper's constraint with
  ``β(x̂) = max_{g ∈ G} ‖g − g_0‖`` (capped at 2), G = the sample gradients and
  the cone end directions of the vertices found (the resolution term); β = 2 if
  a vertex cone contains −g_0.

Latency and sampled data
------------------------
``ε' = ε + V·age`` (``latency_aware``) ``+ V·dt`` (``sampled_data``: every
position of the held-u path over one period). With a lag τ and an acceleration
limit, the true displacement over ``[0, t]`` differs from the ideal ``u·t`` by at
most ``E(t) = ∫₀ᵗ w`` where ``ẇ = −min(w/τ, a_max)``, ``w(0) = W ≥ ‖v_now − u‖``
(:func:`inertia_drift_m`). The filter uses ``γ_f = γ + m_f + E(dt)`` and the
extra margin ``μ = a·E(dt)/(1 − e^{−a·dt})`` (m/s) on the right-hand side, so
that ``h(x_{k+1}) − E ≥ e^{−a·dt}(h(x_k) − E)`` and ``h ≥ 0`` between updates.
``W`` comes from a first solve u₁ and a trust region ``‖u − v_now‖ ≤ W``
(inscribed octagon) imposed in the second solve.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np
import numpy.typing as npt

from robot.safety_filter import braking
from robot.safety_filter.braking import inertia_drift_m
from robot.safety_filter.rcbf import (
    FilterResult,
    FilterStatus,
    RcbfParams,
    solve,
    solve_halfplanes,
)
from safenav.errors import ConfigError

if TYPE_CHECKING:
    from safenav.field import DistanceField

__all__ = [
    "BallConstraints",
    "FilterOptions",
    "ball_constraints",
    "inertia_drift_m",
    "local_beta",
]

_log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

_CONSTRAINTS = ("beta", "ball", "local_beta")
#: Same-normal / same-point tolerances for feature classification (dimensionless / m).
_TOL_G = 1e-6
_TOL_P_M = 1e-6
#: Sub-arcs per vertex cone (M), fewer when many vertices are found.
_ARCS = 4
_ARCS_MANY = 2
#: Sides of the polygonal bound of ‖u‖ in the inertia pass of "beta"/"local_beta".
_NORM_SIDES = 16
_TRUST_SIDES = 8
#: Allowance on E for a plant simulated with a step h ≤ dt/10 (trapezoid, per-step clip):
#: the discretisation error is ≤ h²/(12τ²)·E + a_max·h²/8 (docs/robust_constraint.md).
_DRIFT_REL = 0.05
_DRIFT_ABS_M = 1e-5


def _num(name: str, value: object, *, low: float, strict: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError("must be a number", source="FilterOptions", field=name, value=value)
    v = float(value)
    if not math.isfinite(v) or v < low or (strict and v == low):
        rel = ">" if strict else ">="
        raise ConfigError(
            f"must be finite and {rel} {low:g}", source="FilterOptions", field=name, value=value
        )
    return v


@dataclass(frozen=True)
class FilterOptions:
    """Options of the onboard filter beyond the paper (validated; see the module docstring).

    constraint: "beta" (the paper), "ball" (certified half-plane set) or
    "local_beta". ball_samples: n ≥ 4 points on the inflated ε-circle.
    latency_aware: ε' = ε + V·pose_age_s. v_max_mps: the bound V on the
    robot's speed (m/s; default params.v_max_mps). sampled_data: margins for
    holding u over one period dt_s (s, > 0). lag_tau_s: first-order velocity
    lag τ of the plant (s, ≥ 0). accel_max_mps2: the plant's acceleration
    limit (m/s², > 0) or None.
    """

    constraint: Literal["beta", "ball", "local_beta"] = "beta"
    ball_samples: int = 16
    latency_aware: bool = False
    v_max_mps: float | None = None
    sampled_data: bool = False
    dt_s: float = 0.0
    lag_tau_s: float = 0.0
    accel_max_mps2: float | None = None
    braking: bool = False

    def __post_init__(self) -> None:
        if self.constraint not in _CONSTRAINTS:
            raise ConfigError(
                f"must be one of {_CONSTRAINTS}",
                source="FilterOptions",
                field="constraint",
                value=self.constraint,
            )
        n = self.ball_samples
        if isinstance(n, bool) or not isinstance(n, int) or not 4 <= n <= 256:
            raise ConfigError(
                "must be an integer in [4, 256]",
                source="FilterOptions",
                field="ball_samples",
                value=n,
            )
        for name in ("latency_aware", "sampled_data", "braking"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(
                    "must be true or false",
                    source="FilterOptions",
                    field=name,
                    value=getattr(self, name),
                )
        if self.v_max_mps is not None:
            _num("v_max_mps", self.v_max_mps, low=0.0, strict=True)
        _num("dt_s", self.dt_s, low=0.0, strict=False)
        _num("lag_tau_s", self.lag_tau_s, low=0.0, strict=False)
        if self.accel_max_mps2 is not None:
            _num("accel_max_mps2", self.accel_max_mps2, low=0.0, strict=True)
        if (self.sampled_data or self.braking) and self.dt_s <= 0.0:
            raise ConfigError(
                "must be > 0 when sampled_data or braking is on",
                source="FilterOptions",
                field="dt_s",
                value=self.dt_s,
            )

    @property
    def is_paper(self) -> bool:
        """True for the defaults: the paper's filter, bit for bit."""
        return self == FilterOptions()


class StepState(Protocol):
    """What a step reads and writes of the filter it runs in (:class:`SafetyFilterCore`)."""

    params: RcbfParams
    field: DistanceField | None
    options: FilterOptions | None
    brake_certified: bool


def _speed_bound(params: RcbfParams, options: FilterOptions) -> float | None:
    return options.v_max_mps if options.v_max_mps is not None else params.v_max_mps


# ---------------------------------------------------------------------------
# Inertia


# ---------------------------------------------------------------------------
# Ball features


@functools.lru_cache(maxsize=32)
def _ring(n: int) -> tuple[FloatArray, FloatArray]:
    t = 2.0 * math.pi * np.arange(n) / n
    return np.cos(t), np.sin(t)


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
        self.p = np.stack((xs - d * gx, ys - d * gy), axis=1)
        self.ok = np.isfinite(d) & (d > 0.0)
        p = self.p[self.ok]
        g = self.g[self.ok]
        m = len(p)
        self.corner = np.zeros(m, dtype=bool)
        if m == 0:
            self.vertices = np.zeros((0, 2))
            return
        dp = p[:, None, :] - p[None, :, :]
        same_p = np.hypot(dp[..., 0], dp[..., 1]) <= _TOL_P_M * (1.0 + abs(x) + abs(y))
        dg = g[:, None, :] - g[None, :, :]
        same_g = np.hypot(dg[..., 0], dg[..., 1]) <= _TOL_G
        on_line = np.abs(np.einsum("ijk,ik->ij", dp, g)) <= _TOL_P_M * (1.0 + abs(x) + abs(y))
        confirmed = np.any(same_g & on_line & ~same_p, axis=1)
        corner = np.any(same_p & ~same_g, axis=1)
        self.corner = corner
        vert = p[corner | ~confirmed]
        # one representative per distinct point
        keep: list[FloatArray] = []
        for q in vert:
            if not any(abs(q[0] - r[0]) + abs(q[1] - r[1]) <= 2 * _TOL_P_M for r in keep):
                keep.append(q)
        self.vertices = np.array(keep).reshape(-1, 2)


@dataclass(frozen=True)
class BallConstraints:
    """Half-planes ``A u ≥ b`` (k × 2, m/s) of the "ball" constraint and what built them."""

    A: FloatArray
    b: FloatArray
    n_edges: int
    n_vertices: int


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
) -> tuple[list[tuple[float, float]], list[float], int, int]:
    a = params.alpha
    gam = params.gamma + params.field_margin_m + gamma_extra_m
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
    arcs = _ARCS if len(verts) <= 4 else _ARCS_MANY
    for q in verts:
        r2, b2, _ = _cone_rows(q, x, y, eps_m, a=a, gam=gam, mu=margin_mps, arcs=arcs)
        rows += r2
        bs += b2
    return rows, bs, n_edges, len(verts)


def _prune(
    rows: list[tuple[float, float]], bs: list[float], v_max: float | None
) -> tuple[FloatArray, FloatArray]:
    """Drop duplicate normals (keep the largest b) and rows implied by ‖u‖ ≤ v_max."""
    best: dict[tuple[float, float], float] = {}
    for (r1, r2), bv in zip(rows, bs, strict=True):
        nrm = math.hypot(r1, r2)
        if v_max is not None and bv <= -v_max * nrm:
            continue  # g·u ≥ −‖g‖V holds for every ‖u‖ ≤ V
        key = (round(r1, 12), round(r2, 12))
        if bv > best.get(key, -math.inf):
            best[key] = bv
    if not best:
        return np.zeros((0, 2)), np.zeros(0)
    A = np.array(list(best.keys()), dtype=np.float64)
    b = np.array(list(best.values()), dtype=np.float64)
    return A, b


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
    """The "ball" half-planes at x̂ = (x_m, y_m) for the ball radius ``eps_m`` (module docstring).

    ``gamma_extra_m`` (m) is added to γ and ``margin_mps`` (m/s) to every
    right-hand side (the inertia margins E and μ).
    """
    feats = _Features(field, x_m, y_m, eps_m, n)
    rows, bs, ne, nv = _features_rows(
        feats, x_m, y_m, eps_m, params, gamma_extra_m=gamma_extra_m, margin_mps=margin_mps
    )
    A, b = _prune(rows, bs, params.v_max_mps)
    return BallConstraints(A, b, ne, nv)


def local_beta(field: DistanceField, x_m: float, y_m: float, eps_m: float, n: int = 16) -> float:
    """β(x̂) (dimensionless, in [0, 2]): the largest ‖∇d(x) − ∇d(x̂)‖ over the ball, from samples.

    Max over the sample gradients and the cone end directions of the vertices
    found (module docstring); 2 if the centre sample is not in free space.
    """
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


def _stop(status: FilterStatus, h: float = math.nan) -> FilterResult:
    return FilterResult(np.zeros(2), 0.0, status, h, 0.0, math.nan)


def _finite2(v: object) -> tuple[float, float] | None:
    try:
        a = float(v[0])  # type: ignore[index]
        b = float(v[1])  # type: ignore[index]
    except (TypeError, ValueError, IndexError, OverflowError, KeyError):
        return None
    return (a, b) if math.isfinite(a) and math.isfinite(b) else None


def _beta_rows(
    g0: tuple[float, float], beta: float, c: float
) -> tuple[list[tuple[float, float]], list[float]]:
    """Polygonal form of ``g·u − β‖u‖ ≥ c``: ``(g − β/cos(π/m)·e_i)·u ≥ c`` for m directions e_i.

    Conservative since ``max_i e_i·u ≥ ‖u‖ cos(π/m)``.
    """
    m = _NORM_SIDES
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
    m = _TRUST_SIDES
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
) -> FilterResult:
    """One step of a filter with options (called by :meth:`SafetyFilterCore.step`)."""
    opts = core.options
    params = core.params
    field = core.field
    assert opts is not None
    assert field is not None
    r = _finite2(u_ref)
    if r is None or not math.isfinite(pose_age_s):
        return _stop(FilterStatus.INVALID_INPUT)
    vb = _speed_bound(params, opts)
    if opts.braking and vb is not None:
        # the inner filter keeps the estimate where the braking check can pass
        extra = braking.inner_gamma_extra_m(vb, _lag_model(opts))
        params = dataclasses.replace(params, gamma=params.gamma + extra)
    eps = params.epsilon
    if opts.latency_aware and vb is not None:
        eps += vb * max(0.0, pose_age_s)
    if opts.sampled_data and vb is not None:
        eps += vb * opts.dt_s
    inertia = opts.sampled_data and (opts.lag_tau_s > 0.0 or opts.accel_max_mps2 is not None)
    vn = _finite2(v_now) if v_now is not None else None

    feats: _Features | None = None
    if opts.constraint != "beta":
        feats = _Features(field, x_m, y_m, eps, opts.ball_samples)
    d0, grad0 = field.query(x_m, y_m)
    if not math.isfinite(d0):
        return _stop(FilterStatus.INVALID_INPUT)
    h0 = d0 - params.field_margin_m - core.params.gamma
    beta = params.beta
    if opts.constraint == "local_beta":
        assert feats is not None
        beta = _local_beta_eps(feats, eps)

    def first_pass() -> FilterResult:
        if opts.constraint == "ball":
            assert feats is not None
            rows, bs, _, _ = _features_rows(
                feats, x_m, y_m, eps, params, gamma_extra_m=0.0, margin_mps=0.0
            )
            A, b = _prune(rows, bs, params.v_max_mps)
            return solve_halfplanes(r, A, b, params)._replace(h=h0)
        p1 = dataclasses.replace(params, epsilon=eps, beta=beta)
        return solve(r, d0, grad0, p1)

    res1 = first_pass()
    if not inertia or res1.status in (FilterStatus.INVALID_INPUT, FilterStatus.SOLVER_ERROR):
        return _braked(core, (x_m, y_m), res1, pose_age_s=pose_age_s, v_now=vn)
    # Second pass: the inertia margins for a trust region around the plant velocity.
    u1 = (float(res1.u[0]), float(res1.u[1]))
    vmax_b = vb if vb is not None else 0.0
    if vn is None:
        w = 2.0 * vmax_b
        trust = False
    else:
        cap = math.hypot(*vn) + vmax_b
        w = math.hypot(u1[0] - vn[0], u1[1] - vn[1]) + 0.05 * vmax_b + 1e-3
        w /= math.cos(math.pi / _TRUST_SIDES)
        trust = w < cap
        w = min(w, cap)
    e_m = inertia_drift_m(w, opts.dt_s, opts.lag_tau_s, opts.accel_max_mps2)
    e_m = e_m * (1.0 + _DRIFT_REL) + _DRIFT_ABS_M
    a = params.alpha
    mu = a * e_m / (-math.expm1(-a * opts.dt_s))
    if opts.constraint == "ball":
        assert feats is not None
        rows, bs, _, _ = _features_rows(
            feats, x_m, y_m, eps, params, gamma_extra_m=e_m, margin_mps=mu
        )
    else:
        c = a * (eps - (h0 - e_m)) + mu
        rows, bs = _beta_rows((float(grad0[0]), float(grad0[1])), beta, c)
    if trust and vn is not None:
        tr, tb = _trust_rows(vn, w)
        rows += tr
        bs += tb
    A, b = _prune(rows, bs, params.v_max_mps)
    res2 = solve_halfplanes(r, A, b, params)._replace(h=h0)
    return _braked(core, (x_m, y_m), res2, pose_age_s=pose_age_s, v_now=vn)


def _lag_model(opts: FilterOptions) -> braking.LagModel:
    return braking.LagModel(opts.dt_s, opts.lag_tau_s, opts.accel_max_mps2)


def _braked(
    core: StepState,
    xy_m: tuple[float, float],
    res: FilterResult,
    *,
    pose_age_s: float,
    v_now: tuple[float, float] | None,
) -> FilterResult:
    """``res`` through the braking check (:mod:`robot.safety_filter.braking`) if it is on.

    The check's radius is ε + V·age whatever ``latency_aware`` says (the check
    is about the true position now). Without ``v_now`` it cannot run: ``res``.
    """
    opts = core.options
    assert opts is not None
    if not opts.braking or v_now is None or core.field is None:
        return res
    if res.status in (FilterStatus.INVALID_INPUT, FilterStatus.SOLVER_ERROR):
        return res
    vb = _speed_bound(core.params, opts) or 0.0
    eps = core.params.epsilon + vb * max(0.0, pose_age_s)
    u = (float(res.u[0]), float(res.u[1]))
    g = braking.gate(
        core.field,
        xy_m,
        u,
        eps_m=eps,
        gamma_m=core.params.gamma,
        v_now=v_now,
        model=_lag_model(opts),
        certified_before=core.brake_certified,
    )
    core.brake_certified = g.certified
    if g.scale == 1.0:
        return res._replace(certified=g.certified)
    return res._replace(u=np.array(g.u), status=FilterStatus.ACTIVE, certified=g.certified)
