r"""Filter options beyond the paper: a robust constraint that is not blind, latency and inertia.

The argument (assumptions, lemmas, proofs, units) is in ``docs/robust_constraint.md``;
the docstrings here state the formulas. Notation: x̂ the estimate (map frame, m),
B = {x : ‖x − x̂‖ ≤ ε'} the ball of true positions, h = d − m_f − γ (m),
α(h) = a·h (a in 1/s), V the speed bound (m/s).

Constraints (``FilterConfig.constraint``)
-----------------------------------------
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
from typing import TYPE_CHECKING, Any, Protocol, cast

import numpy as np
import numpy.typing as npt

from robot.safety_filter import fast
from robot.safety_filter.braking import Gate, LagModel, inertia_drift_m
from robot.safety_filter.config import DECLARED, FilterConfig
from robot.safety_filter.local_field import ROW_WIDTH, LocalField
from robot.safety_filter.neighbours import NEIGHBOUR_WIDTH
from robot.safety_filter.options import CONSTANTS
from robot.safety_filter.rcbf import (
    STATUS_BY_CODE,
    FilterResult,
    RcbfParams,
    SolveStatus,
    solve,
    stop_result,
)
from safenav.field.base import KERNEL_TABLES, KIND_ZONE, META_COLS
from safenav.field.codec import SEG_COLUMNS

if TYPE_CHECKING:
    from typing_extensions import Buffer

    from safenav.field import DistanceField
    from safenav.plantspec import FirstOrderLagSpec, SingleIntegratorSpec

__all__ = [
    "BallConstraints",
    "ball_constraints",
    "gate",
    "inertia_drift_m",
    "local_beta",
    "rcbf_params",
]

_log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

#: The kernels' vectors, by name (robot.safety_filter.fast generates the offsets).
_C = fast.C
_IN = fast.IN
_OUT = fast.OUT


def rcbf_params(config: FilterConfig, field_margin_m: float = 0.0) -> RcbfParams:
    """The solver's parameters of ``config``, for a field whose distances overestimate by at
    most ``field_margin_m`` (m); :func:`_params_config` is the way back."""
    return RcbfParams(
        epsilon=config.epsilon_m,
        beta=config.beta,
        gamma=config.gamma_m,
        alpha=config.alpha_per_s,
        field_margin_m=field_margin_m,
        slack_weight=config.slack_weight,
        v_max_mps=config.v_max_mps,
        backend=config.backend,
    )


def _params_config(params: RcbfParams, **options: object) -> FilterConfig:
    """A config with the solver's parameters ``params`` and ``options`` (for the functions
    that take parameters, not a config: :func:`ball_constraints`, :func:`local_beta`)."""
    return FilterConfig.from_dict(
        {
            "epsilon_m": params.epsilon,
            "beta": params.beta,
            "gamma_m": params.gamma,
            "alpha_per_s": params.alpha,
            "slack_weight": params.slack_weight,
            "v_max_mps": params.v_max_mps,
            **options,
        },
        source="RcbfParams",
    )


class StepState(Protocol):
    """What a step reads and writes of the filter it runs in (:class:`SafetyFilterCore`)."""

    params: RcbfParams
    field: DistanceField | None
    config: FilterConfig
    plant: SingleIntegratorSpec | FirstOrderLagSpec
    brake_certified: bool
    #: The compiled step's buffers for this config, plant and field margin (built on first use).
    kernel_plan: object | None
    #: The last local field of each configured source (None: none yet), in config order.
    local_fields: list[LocalField | None]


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
    plan = _shared_plan(params, "ball", n)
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
    plan = _shared_plan(_LB_PARAMS, "local_beta", n)
    t = field.kernel_tables()
    beta: float = fast.local_beta(
        t.arrays, float(x_m), float(y_m), float(eps_m), plan.cfg, plan.ring, plan.wf, plan.wi
    )
    return beta


#: Parameters for :func:`local_beta` (which reads none of them).
_LB_PARAMS = RcbfParams(epsilon=0.0, beta=0.0, gamma=0.0, alpha=1.0)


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
) -> Gate:
    """Choose the command to apply (Theorem 3 of docs/robust_constraint.md).

    Candidates ``s·u`` for s in :data:`robot.safety_filter.braking.SCALES`, then 0. The
    first that passes :func:`robot.safety_filter.braking.clearance_m` is applied,
    certified. If none passes and the previous command was certified on this field,
    braking (u = 0) is applied: it continues the path the previous check accepted, so
    it is certified too. Otherwise (a new field, e.g. a zone just reported, or no
    certificate yet) nothing is known: the candidate whose path keeps the largest field
    distance (the longest of equals) is applied, not certified — the filter's command
    when it leads away, braking when it heads in.

    Compiled (:func:`robot.safety_filter.fast.gate`: the same samples, the same
    decisions; samples the field's Lipschitz bound proves clear are not queried).
    """
    tables = field.kernel_tables()
    amax = model.accel_max_mps2
    u0, u1, s, cert = fast.gate(
        tables.arrays,
        tables.lipschitz_defect_m,
        float(field.margin),
        float(xy_m[0]),
        float(xy_m[1]),
        float(u[0]),
        float(u[1]),
        float(eps_m),
        float(gamma_m),
        float(v_now[0]),
        float(v_now[1]),
        float(model.dt_s),
        float(model.tau_s),
        math.nan if amax is None else float(amax),
        amax is not None,
        bool(certified_before),
        _SCALES,
        CONSTANTS.spacing_m,
        CONSTANTS.allow_rel,
        CONSTANTS.allow_abs_m,
        field.query(float(xy_m[0]), float(xy_m[1]))[0],
        _NO_GATE_ROWS,
        0,
        _NO_ROWS,
        0,
        0,
        0.0,
        False,
    )
    if s < 0.0:
        raise FloatingPointError("braking check: path too long to sample")
    return Gate((u0, u1), s, bool(cert))


_SCALES = np.array(CONSTANTS.scales, dtype=np.float64)
_NO_GATE_ROWS = np.zeros((0, 7))


@functools.cache
def no_map_tables() -> Any:
    """The kernel tables of a field with no obstacle at all (+inf everywhere): one zone-kind
    child over the whole plane whose one cell has no candidate. The step runs on it when it
    has no map (the sources alone, replay without a map or a pose)."""
    row = {
        "kind": KIND_ZONE, "x0": -1e9, "y0": -1e9, "inv_r": 0.5e-9, "r": 2e9, "nx": 1, "ny": 1,
        "nxv": 2, "xmin": -1e9, "ymin": -1e9, "xmax": 1e9, "ymax": 1e9, "diag": 2e9 * math.sqrt(2),
    }  # fmt: skip
    meta = np.array([[row[c] for c in META_COLS]], dtype=np.float64)
    offs = np.zeros((1, len(KERNEL_TABLES)), dtype=np.int64)
    return (
        meta,
        offs,
        np.zeros(0, dtype=np.uint8),
        np.zeros(0, dtype=np.int64),
        np.zeros((0, len(SEG_COLUMNS))),
        np.zeros(2, dtype=np.int64),
        np.zeros(0, dtype=np.int32),
    )


#: No neighbour rows (the gate on its own).
_NO_ROWS = np.zeros(0)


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
    """What the compiled step needs for one (config, plant, params): its vectors, by name.

    ``cfg`` holds every slot :meth:`FilterConfig.kernel_values` names, each at the
    offset :data:`robot.safety_filter.fast.C` gives it; ``inp`` is filled at every step
    by name (:data:`robot.safety_filter.fast.IN`), its variable-length inputs after the
    fixed part; ``out`` is read by name. Built once per filter core (and again if its
    field margin changes); the buffers make the step allocation-free, and the core not
    thread-safe.
    """

    __slots__ = (
        "cfg",
        "config",
        "inp",
        "inputs",
        "obstacles_at",
        "out",
        "outputs",
        "params",
        "plant",
        "python_first_pass",
        "ring",
        "wf",
        "wi",
    )

    def __init__(
        self,
        config: FilterConfig,
        plant: SingleIntegratorSpec | FirstOrderLagSpec,
        params: RcbfParams,
    ) -> None:
        self.config = config
        self.plant = plant
        self.params = params
        cfg = np.zeros(fast.CFG_LEN)
        for slot, value in config.kernel_values(plant, params.field_margin_m):
            at = getattr(_C, slot)
            if isinstance(value, tuple):
                cfg[at : at + len(value)] = value
            else:
                cfg[at] = value
        self.cfg = cfg
        n = config.ball_samples
        self.ring = np.ascontiguousarray(np.stack(_ring(n)))
        samples = config.footprint_shape.samples
        self.wf, self.wi = fast.workspace(
            n,
            config.obstacle_capacity + CONSTANTS.norm_sides,
            config.max_neighbours if config.neighbours else 0,
        )
        length, rows_at = DECLARED.rows_layout(config, fast.INP_LEN)
        self.inp = np.zeros(length)
        for name, at in rows_at.items():
            self.inp[getattr(_IN, name)] = at
        # the footprint's samples (robot frame), the same at every step
        at = int(self.inp[_IN.footprint_point_at])
        self.inp[at : at + samples.size] = samples.ravel()
        self.inp[_IN.footprint_point_count] = len(samples)
        #: Where the obstacle rows start in ``inp``.
        self.obstacles_at = int(self.inp[_IN.obstacle_at])
        self.out = np.zeros(fast.OUT_LEN)
        #: ``inp`` and ``out`` as flat views of floats (a set or get by index is ~30 ns).
        self.inputs = cast("memoryview[float]", memoryview(cast("Buffer", self.inp)))
        self.outputs = cast("memoryview[float]", memoryview(cast("Buffer", self.out)))
        #: The first pass runs in Python (a backend other than the closed form).
        self.python_first_pass = config.backend != "exact" and config.constraint != "ball"

    def pruned(self, k: int) -> tuple[FloatArray, FloatArray]:
        """Copies of the first k pruned half-planes ``(A, b)`` of the last kernel call."""
        A, b = fast.pruned_rows(self.wf, self.wi, self.config.ball_samples, k)
        return A, b


@functools.lru_cache(maxsize=16)
def _shared_plan(params: RcbfParams, constraint: str, n: int) -> _KernelPlan:
    """A plan for the functions without a core (:func:`ball_constraints`, :func:`local_beta`)."""
    from safenav.plantspec import SINGLE_INTEGRATOR  # noqa: PLC0415

    config = _params_config(params, constraint=constraint, ball_samples=n)
    return _KernelPlan(config, SINGLE_INTEGRATOR, params)


def _kernel_plan(core: StepState) -> _KernelPlan:
    plan = core.kernel_plan
    if (
        not isinstance(plan, _KernelPlan)
        or plan.params is not core.params
        or plan.config is not core.config
        or plan.plant is not core.plant
    ):
        plan = _KernelPlan(core.config, core.plant, core.params)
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
    v_now_age_s: float = 0.0,
    neighbours: FloatArray | None = None,
    yaw_rad: float = 0.0,
    source_ages_s: tuple[float, ...] = (),
) -> FilterResult:
    """One step of a filter with options (called by :meth:`SafetyFilterCore.step`).

    ``neighbours``: the rows of the other robots (k × NEIGHBOUR_WIDTH,
    :mod:`robot.safety_filter.neighbours`; at most ``max_neighbours`` are taken), read
    with the ``neighbours`` option. ``yaw_rad``: the estimate's yaw (a polygon footprint,
    the sources' directions); ``source_ages_s``: the age of each source's local field (s,
    config order; every source must have one: the caller stops before the step otherwise).
    Without a map field the step runs against the sources alone (:func:`no_map_tables`).

    Compiled (:func:`robot.safety_filter.fast.step`); the Python step it replaced
    is :func:`oracle.safety_filter.filter_step` (the test oracle), whose decisions it
    reproduces (tests/robot/safety_filter/test_fast.py).
    """
    field = core.field
    r = _finite2(u_ref)
    bad = not (math.isfinite(pose_age_s) and math.isfinite(yaw_rad) and math.isfinite(v_now_age_s))
    if r is None or bad:
        return stop_result(SolveStatus.INVALID_INPUT)
    vn = _finite2(v_now) if v_now is not None else None
    plan = _kernel_plan(core)
    arrays: Any
    if field is None:
        arrays, lip = no_map_tables(), 0.0
    else:
        tables = field.kernel_tables()
        arrays, lip = tables.arrays, tables.lipschitz_defect_m
    m = plan.inputs
    if not _fill_obstacles(core, plan, source_ages_s):
        return stop_result(SolveStatus.INVALID_INPUT)
    m[_IN.x_m] = x_m
    m[_IN.y_m] = y_m
    m[_IN.yaw_rad] = yaw_rad
    m[_IN.u_ref_x] = r[0]
    m[_IN.u_ref_y] = r[1]
    m[_IN.pose_age_s] = pose_age_s
    m[_IN.v_now_x] = vn[0] if vn is not None else 0.0
    m[_IN.v_now_y] = vn[1] if vn is not None else 0.0
    m[_IN.has_v_now] = vn is not None
    m[_IN.v_now_age_s] = v_now_age_s
    m[_IN.lipschitz_defect_m] = lip
    m[_IN.brake_certified] = core.brake_certified
    m[_IN.first_pass_given] = 0.0
    k = 0
    if neighbours is not None and plan.config.neighbours:
        k = min(len(neighbours), plan.config.max_neighbours)
        at = int(m[_IN.neighbour_at])  # the rows' offset (the plan put it there)
        plan.inp[at : at + k * NEIGHBOUR_WIDTH] = neighbours[:k].ravel()
    m[_IN.neighbour_count] = k
    if plan.python_first_pass:
        first = _first_pass_python(core, plan, (x_m, y_m), r, pose_age_s=pose_age_s)
        if first is not None:
            return first
    fast.step(arrays, plan.cfg, plan.inp, plan.ring, plan.wf, plan.wi, plan.out)
    o = plan.outputs
    brake = o[_OUT.brake_certified]
    if brake >= 0.0:
        core.brake_certified = brake == 1.0
    cert = o[_OUT.certified]
    return FilterResult(
        np.array((o[_OUT.u_x], o[_OUT.u_y])),
        o[_OUT.slack],
        STATUS_BY_CODE[int(o[_OUT.status])],
        o[_OUT.h],
        o[_OUT.multiplier],
        o[_OUT.residual],
        None if cert < 0.0 else cert == 1.0,
        o[_OUT.contact] == 1.0,
    )


def _fill_obstacles(core: StepState, plan: _KernelPlan, ages: tuple[float, ...]) -> bool:
    """Every source's local field into the step's obstacle rows, with its age; False when a
    source has none or its age is missing or not finite (the step must not run)."""
    fields = core.local_fields
    if len(ages) != len(fields):
        return not fields and not ages
    at = plan.obstacles_at
    n = 0
    inp = plan.inp
    for lf, age in zip(fields, ages, strict=True):
        if lf is None or not math.isfinite(age):
            return False
        k = len(lf.rows)
        block = inp[at + ROW_WIDTH * n : at + ROW_WIDTH * (n + k)].reshape(k, ROW_WIDTH)
        block[:] = lf.rows
        block[:, ROW_WIDTH - 1] = age
        n += k
    plan.inputs[_IN.obstacle_count] = n
    return True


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
    config = plan.config
    params = plan.params
    field = core.field
    assert field is not None
    vb = params.v_max_mps
    eps = params.epsilon
    if config.latency_aware and vb is not None:
        eps += vb * max(0.0, pose_age_s)
    if config.sampled_data and vb is not None:
        eps += vb * config.horizon_s
    d0, grad0 = field.query(xy_m[0], xy_m[1])
    if not math.isfinite(d0):
        return stop_result(SolveStatus.INVALID_INPUT)
    beta = params.beta
    if config.constraint == "local_beta":
        beta = local_beta(field, xy_m[0], xy_m[1], eps, config.ball_samples)
    gamma_in = float(plan.cfg[_C.gamma_in])
    p1 = dataclasses.replace(params, gamma=gamma_in, epsilon=float(eps), beta=beta)
    res1 = solve(r, d0, grad0, p1)
    m = plan.inputs
    m[_IN.first_pass_given] = 1.0
    m[_IN.first_pass_status] = STATUS_BY_CODE.index(res1.status)
    m[_IN.first_pass_u_x] = float(res1.u[0])
    m[_IN.first_pass_u_y] = float(res1.u[1])
    m[_IN.first_pass_slack] = res1.slack
    m[_IN.first_pass_h] = res1.h
    m[_IN.first_pass_multiplier] = res1.multiplier
    m[_IN.first_pass_residual] = res1.residual
    return None
