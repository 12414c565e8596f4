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

from robot.safety_filter import braking, fast
from robot.safety_filter.braking import inertia_drift_m
from robot.safety_filter.rcbf import (
    STATUS_BY_CODE,
    FilterResult,
    RcbfParams,
    SolveStatus,
    solve,
    stop_result,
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
#: Half-plane normals this close (each component) are one normal (the largest b kept):
#: the optima of two nearly parallel rows differ by less than the rounding of the
#: objective (ρ·ulp(ρ) ≈ 2e-8 at ρ = 1e4), so keeping both leaves the choice between
#: them to rounding. Dropping the second moves its constraint by ≤ 1e-10·|u| m/s.
_SAME_NORMAL = 1e-10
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
    #: The compiled step's buffers for these params and options (built on first use).
    kernel_plan: object | None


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


@dataclass(frozen=True)
class BallConstraints:
    """Half-planes ``A u ≥ b`` (k × 2, m/s) of the "ball" constraint and what built them."""

    A: FloatArray
    b: FloatArray
    n_edges: int
    n_vertices: int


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
    plan = _shared_plan(params, FilterOptions(constraint="ball", ball_samples=n))
    t = field.kernel_tables()
    k, ne, nv = fast.ball_rows(
        t.arrays,
        float(x_m),
        float(y_m),
        float(eps_m),
        plan.cfg,
        plan.ring,
        float(gamma_extra_m),
        float(margin_mps),
        plan.wf,
        plan.wi,
    )
    A, b = plan.pruned(k)
    return BallConstraints(A, b, ne, nv)


def local_beta(field: DistanceField, x_m: float, y_m: float, eps_m: float, n: int = 16) -> float:
    """β(x̂) (dimensionless, in [0, 2]): the largest ‖∇d(x) − ∇d(x̂)‖ over the ball, from samples.

    Max over the sample gradients and the cone end directions of the vertices
    found (module docstring); 2 if the centre sample is not in free space.
    """
    plan = _shared_plan(_LB_PARAMS, FilterOptions(constraint="local_beta", ball_samples=n))
    t = field.kernel_tables()
    beta: float = fast.local_beta(
        t.arrays, float(x_m), float(y_m), float(eps_m), plan.cfg, plan.ring, plan.wf, plan.wi
    )
    return beta


#: Parameters for :func:`local_beta` (which reads none of them).
_LB_PARAMS = RcbfParams(epsilon=0.0, beta=0.0, gamma=0.0, alpha=1.0)


# ---------------------------------------------------------------------------
# The step


def _finite2(v: object) -> tuple[float, float] | None:
    try:
        a = float(v[0])  # type: ignore[index]
        b = float(v[1])  # type: ignore[index]
    except (TypeError, ValueError, IndexError, OverflowError, KeyError):
        return None
    return (a, b) if math.isfinite(a) and math.isfinite(b) else None


class _KernelPlan:
    """What the compiled step needs for one (params, options): constants and buffers.

    Built once per filter core (and again if its params or options are replaced);
    the buffers make the step allocation-free, and the core not thread-safe.
    """

    __slots__ = ("cfg", "inp", "options", "out", "params", "ring", "wf", "wi")

    def __init__(self, params: RcbfParams, options: FilterOptions) -> None:
        self.params = params
        self.options = options
        vb = _speed_bound(params, options)
        gamma_in = params.gamma
        if options.braking and vb is not None:
            gamma_in = params.gamma + braking.inner_gamma_extra_m(vb, _lag_model(options))
        amax = options.accel_max_mps2
        cfg = np.zeros(fast.CFG_LEN)
        cfg[fast.C_CONSTRAINT] = ("beta", "ball", "local_beta").index(options.constraint)
        cfg[fast.C_N] = options.ball_samples
        cfg[fast.C_ALPHA] = params.alpha
        cfg[fast.C_GAMMA_IN] = gamma_in
        cfg[fast.C_GAMMA0] = params.gamma
        cfg[fast.C_FM] = params.field_margin_m
        cfg[fast.C_EPS0] = params.epsilon
        cfg[fast.C_BETA] = params.beta
        cfg[fast.C_RHO] = params.slack_weight
        cfg[fast.C_VMAX] = math.nan if params.v_max_mps is None else params.v_max_mps
        cfg[fast.C_VB] = math.nan if vb is None else vb
        cfg[fast.C_LATENCY] = options.latency_aware
        cfg[fast.C_SAMPLED] = options.sampled_data
        cfg[fast.C_DT] = options.dt_s
        cfg[fast.C_TAU] = options.lag_tau_s
        cfg[fast.C_AMAX] = math.nan if amax is None else amax
        cfg[fast.C_BRAKING] = options.braking
        cfg[fast.C_INERTIA] = options.sampled_data and (options.lag_tau_s > 0.0 or amax is not None)
        cfg[fast.C_SPACING] = braking.SPACING_M
        cfg[fast.C_ALLOW_REL] = braking.ALLOW_REL
        cfg[fast.C_ALLOW_ABS] = braking.ALLOW_ABS_M
        cfg[fast.C_DRIFT_REL] = _DRIFT_REL
        cfg[fast.C_DRIFT_ABS] = _DRIFT_ABS_M
        cfg[fast.C_TOL_G] = _TOL_G
        cfg[fast.C_TOL_P] = _TOL_P_M
        cfg[fast.C_SAME_NORMAL] = _SAME_NORMAL
        cfg[fast.C_ARCS] = _ARCS
        cfg[fast.C_ARCS_MANY] = _ARCS_MANY
        cfg[fast.C_NORM_SIDES] = _NORM_SIDES
        cfg[fast.C_TRUST_SIDES] = _TRUST_SIDES
        cfg[fast.C_NSCALES] = len(braking.SCALES)
        cfg[fast.C_SCALES : fast.C_SCALES + len(braking.SCALES)] = braking.SCALES
        self.cfg = cfg
        self.ring = np.ascontiguousarray(np.stack(_ring(options.ball_samples)))
        self.wf, self.wi = fast.workspace(options.ball_samples)
        self.inp = np.zeros(fast.INP_LEN)
        self.out = np.zeros(fast.OUT_LEN)

    def pruned(self, k: int) -> tuple[FloatArray, FloatArray]:
        """Copies of the first k pruned half-planes ``(A, b)`` of the last kernel call."""
        A, b = fast.pruned_rows(self.wf, self.wi, self.options.ball_samples, k)
        return A, b


@functools.lru_cache(maxsize=16)
def _shared_plan(params: RcbfParams, options: FilterOptions) -> _KernelPlan:
    """A plan for the functions without a core (:func:`ball_constraints`, :func:`local_beta`)."""
    return _KernelPlan(params, options)


def _kernel_plan(core: StepState) -> _KernelPlan:
    plan = core.kernel_plan
    if (
        not isinstance(plan, _KernelPlan)
        or plan.params is not core.params
        or plan.options is not core.options
    ):
        assert core.options is not None
        plan = _KernelPlan(core.params, core.options)
        core.kernel_plan = plan
    return plan


def filter_step(
    core: StepState,
    x_m: float,
    y_m: float,
    u_ref: tuple[float, float],
    *,
    pose_age_s: float,
    v_now: tuple[float, float] | None,
) -> FilterResult:
    """One step of a filter with options (called by :meth:`SafetyFilterCore.step`).

    Compiled (:func:`robot.safety_filter.fast.step`); the Python step it replaced
    is :func:`oracle.safety_filter.filter_step` (the test oracle), whose decisions it
    reproduces (tests/robot/safety_filter/test_fast.py).
    """
    opts = core.options
    field = core.field
    assert opts is not None
    assert field is not None
    r = _finite2(u_ref)
    if r is None or not math.isfinite(pose_age_s):
        return stop_result(SolveStatus.INVALID_INPUT)
    vn = _finite2(v_now) if v_now is not None else None
    plan = _kernel_plan(core)
    tables = field.kernel_tables()
    inp = plan.inp
    inp[: fast.I_GIVEN + 1] = (
        x_m,
        y_m,
        r[0],
        r[1],
        pose_age_s,
        vn[0] if vn is not None else 0.0,
        vn[1] if vn is not None else 0.0,
        vn is not None,
        core.brake_certified,
        field.margin,
        tables.lipschitz_defect_m,
        0.0,
    )
    if core.params.backend != "exact" and opts.constraint != "ball":
        first = _first_pass_python(core, plan, (x_m, y_m), r, pose_age_s=pose_age_s)
        if first is not None:
            return first
    fast.step(tables.arrays, plan.cfg, inp, plan.ring, plan.wf, plan.wi, plan.out)
    st, u0, u1, slack, h, mult, res, cert, brake = plan.out.tolist()
    if brake >= 0.0:
        core.brake_certified = brake == 1.0
    return FilterResult(
        np.array((u0, u1)),
        slack,
        STATUS_BY_CODE[int(st)],
        h,
        mult,
        res,
        None if cert < 0.0 else cert == 1.0,
    )


def _first_pass_python(
    core: StepState,
    plan: _KernelPlan,
    xy_m: tuple[float, float],
    r: tuple[float, float],
    *,
    pose_age_s: float,
) -> FilterResult | None:
    """The paper's constraint through a non-exact backend (``rcbf.solve``), given to the
    kernel as its first pass (``plan.inp``); a result if the step ends here."""
    opts = plan.options
    params = plan.params
    field = core.field
    assert field is not None
    vb = _speed_bound(params, opts)
    eps = params.epsilon
    if opts.latency_aware and vb is not None:
        eps += vb * max(0.0, pose_age_s)
    if opts.sampled_data and vb is not None:
        eps += vb * opts.dt_s
    d0, grad0 = field.query(xy_m[0], xy_m[1])
    if not math.isfinite(d0):
        return stop_result(SolveStatus.INVALID_INPUT)
    beta = params.beta
    if opts.constraint == "local_beta":
        beta = local_beta(field, xy_m[0], xy_m[1], eps, opts.ball_samples)
    p1 = dataclasses.replace(params, gamma=float(plan.cfg[fast.C_GAMMA_IN]), epsilon=eps, beta=beta)
    res1 = solve(r, d0, grad0, p1)
    plan.inp[fast.I_GIVEN :] = (
        1.0,
        STATUS_BY_CODE.index(res1.status),
        float(res1.u[0]),
        float(res1.u[1]),
        res1.slack,
        res1.h,
        res1.multiplier,
        res1.residual,
    )
    return None


def _lag_model(opts: FilterOptions) -> braking.LagModel:
    return braking.LagModel(opts.dt_s, opts.lag_tau_s, opts.accel_max_mps2)
