r"""Robust control-barrier-function (RCBF) safety filter: the solver.

Model and constraint (docs/design.md §1)
-----------------------------------
Single integrator ``ẋ = u``, ``u ∈ R²`` (m/s). At the estimate x̂ the field
gives the distance ``d`` (m) and its gradient ``g = ∇d`` (unit length almost
everywhere; any length is handled). The barrier is

    h = d − m_f − γ            (m; m_f = ``field_margin_m``, the field's overestimate bound)

with linear class-K ``α(h) = a·h`` (a in 1/s, ``L_α = a``). The robust
constraint with slack ``δ ≥ 0`` (m/s) is

    g·u − β‖u‖ + δ ≥ c,        c = a·(ε − h)   (m/s)

(ε = β = 0 is the nominal CBF ``g·u ≥ −a·h``), optionally with ``‖u‖ ≤ V``
(V = ``v_max_mps``). The filter solves

    min_{u, δ}  ½‖u − r‖² + ρ·δ      (r = u_ref, ρ = ``slack_weight`` in m/s)

Penalty choice: **linear** (ρδ), an *exact* penalty. Whenever the hard
problem (δ = 0) is feasible with a multiplier λ* ≤ ρ the filter returns the
hard solution with δ = 0 *exactly*; a quadratic penalty ½ρδ² would leave a
slack λ/ρ > 0 (a small violation) on every active step. The Clarabel
reference in the tests and the OSQP backend use the same objective.

Closed form (exact backend)
---------------------------
Lagrangian with multiplier λ ≥ 0 for the robust constraint, ν ≥ 0 for δ ≥ 0
and μ ≥ 0 for ‖u‖ ≤ V:

    L = ½‖u − r‖² + ρδ − λ(g·u − β‖u‖ + δ − c) − νδ + μ(‖u‖ − V).

* ∂/∂δ: ``ρ − λ − ν = 0`` ⇒ ``λ ∈ [0, ρ]`` and δ > 0 only if λ = ρ.
* ∂/∂u: ``u − w + (λβ + μ)·s = 0`` with ``w = r + λg`` and ``s ∈ ∂‖u‖``
  (``s = u/‖u‖`` for u ≠ 0, any ``‖s‖ ≤ 1`` at u = 0). This is the proximal
  map of ``(λβ + μ)‖·‖`` at w, a *shrinkage*:
  ``u = w·max(0, 1 − (λβ + μ)/‖w‖)``. The speed multiplier is
  ``μ = max(0, ‖w‖ − λβ − V)``, so for a given λ

      u(λ) = ŵ · clip(‖w‖ − λβ, 0, V),      ŵ = w/‖w‖   (u = 0 if w = 0).

  Without a speed limit V = ∞ and this is the shrinkage of docs/design.md §1.
* Put ``n = ‖w‖``, ``p = g·w = g·r + λ‖g‖²`` and ``σ = clip(n − λβ, 0, V)``.
  Then ``‖u‖ = σ``, ``g·u = σp/n`` and the constraint value is

      φ(λ) = g·u(λ) − β‖u(λ)‖ − c = σ·(p/n − β) − c.

  φ is the negative derivative of the concave dual function, hence
  **non-decreasing** in λ. Explicitly, with ``q = ‖g‖²n² − p² ≥ 0``
  (Cauchy–Schwarz):

      φ'(λ) = (p/n − β)² + σ·q/n³        if 0 < n − λβ < V,
      φ'(λ) = V·q/n³                      if n − λβ ≥ V (speed limit active),
      φ'(λ) = 0                           if n ≤ λβ (u = 0).

Solution: (i) if φ(0) ≥ 0 the constraint is inactive, ``u = u(0)`` (u_ref,
clipped to V); (ii) else if φ(ρ) < 0 there is no multiplier within the
penalty: ``λ = ρ``, ``δ = −φ(ρ) > 0`` (RELAXED); (iii) else the unique
scalar root ``φ(λ*) = 0`` in (0, ρ] is found by Newton's method on the
bracket [0, ρ], falling back to bisection when a step leaves the bracket
(φ is monotone but only piecewise smooth). For β = 0 and no speed limit φ is
affine and the first Newton step gives the classic projection
``u = r + max(0, c − g·r)/‖g‖² · g``. The root is accepted at
``|φ| ≤ 1e-13·(1 + |c|)`` m/s (the reported ``residual``).

Special cases
-------------
* **‖g‖ ≠ 1**: nothing above assumes a unit gradient. Since
  ``g·u − β‖u‖ ≤ (‖g‖ − β)‖u‖``, the hard problem with ``c > 0`` is feasible
  only if ``β < ‖g‖`` and (with a speed limit) ``c ≤ V(‖g‖ − β)``. With
  ``g = 0`` the constraint does not depend on the direction of u: for
  ``c > 0`` it cannot hold and only the slack satisfies it (RELAXED).
* **β ≥ ‖g‖ (= 1) at the boundary, h ≥ ε is lost**: ``c ≥ 0`` and no u ≠ 0
  satisfies the hard constraint when c > 0 (for β = ‖g‖ only the ray u ∥ g
  reaches the value 0). For β > ‖g‖ and a large ρ, ``‖w(ρ)‖ ≈ ρ‖g‖ + g·r <
  ρβ`` so ``u(ρ) = 0``: the robot is **stuck** (u = 0) and the result reports
  ``δ = c`` (RELAXED, or ACTIVE with δ = 0 when h = ε exactly). For β = 1
  exactly the robot may still move away along g (``g·u − ‖u‖ = 0`` on that
  ray), and tangential motion is shrunk to ``O(‖r‖²/ρ)``.
* **Speed limit**: enters only through the clip of σ at V above, so the
  exact backend enforces ``‖u‖ ≤ V`` (up to rounding) in every branch.

Backends
--------
``backend="exact"`` (default) is the closed form above, compiled once
(:func:`robot.safety_filter.fast.solve_exact`: the paper's filter and the options'
step run the same code; at most 100 Newton/bisection steps, bisection halves
[0, ρ] at worst ~60 times). ``backend="osqp"`` routes ``solve``
through :func:`solve_multi`, a QP with a conservative polygonal bound on ‖u‖
(see :mod:`robot.safety_filter.osqp_backend`). It solves the ρ → ∞ limit of
the penalty in two phases (least total slack exactly, then the QP with the
slack bounded by it, no penalty term), because the ρ = 1e4 linear cost made
OSQP fail on most cases that need slack; it differs from the ρ problem only
where λ* > ρ, and then uses *less* slack (more cautious). :func:`solve_halfplanes`
solves the half-plane-set filter exactly by active-set enumeration (compiled,
:mod:`robot.safety_filter.fast`).

No function here raises on numeric input: NaN/inf in the inputs gives
``INVALID_INPUT`` and ``u = 0``; an unexpected failure gives
``SOLVER_ERROR`` and ``u = 0`` (the safe fallback is stop).
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Literal

import numpy as np
import numpy.typing as npt

from robot.safety_filter.osqp_backend import PolygonQp
from robot.safety_filter.result import STATUS_BY_CODE, FilterResult, SolveStatus, stop_result
from safenav.errors import ConfigError

__all__ = [
    "STATUS_BY_CODE",
    "FilterResult",
    "RcbfParams",
    "SolveStatus",
    "solve",
    "solve_halfplanes",
    "solve_multi",
    "stop_result",
]

_log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

_INF = math.inf
_ISFINITE = math.isfinite
_HYPOT = math.hypot
#: Slack below this (m/s) is reported as zero by the OSQP and half-plane paths.
SLACK_TOL_MPS = 1e-9


_BACKENDS = ("exact", "osqp")


def _check_number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError("must be a number", source="RcbfParams", field=name, value=value)
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError("must be finite", source="RcbfParams", field=name, value=value)
    return v


@dataclass(frozen=True, slots=True)
class RcbfParams:
    """Validated parameters of the RCBF filter.

    epsilon: localization error bound ε (m, ≥ 0). beta: robustness gain β
    (dimensionless, ≥ 0; the paper's range is [0, 2]). gamma: safety
    distance γ = robot radius + margin (m, ≥ 0). alpha: linear class-K gain a
    (1/s, > 0). field_margin_m: bound on how much the field overestimates the
    distance (m, ≥ 0, subtracted from d). slack_weight: linear slack penalty
    ρ (m/s, > 0). v_max_mps: speed limit ‖u‖ ≤ v_max (m/s, > 0) or None.
    backend: "exact" (closed form) or "osqp". polygon_sides: number of sides
    n ≥ 4 of OSQP's polygonal bounds of ‖u‖ (outer bound within a factor
    1/cos(π/n), 1.96 % for n = 16).
    """

    epsilon: float
    beta: float
    gamma: float
    alpha: float
    field_margin_m: float = 0.0
    slack_weight: float = 1e4
    v_max_mps: float | None = None
    backend: Literal["exact", "osqp"] = "exact"
    polygon_sides: int = 16

    def __post_init__(self) -> None:
        for name in ("epsilon", "beta", "gamma", "field_margin_m"):
            value = getattr(self, name)
            if _check_number(name, value) < 0.0:
                raise ConfigError("must be >= 0", source="RcbfParams", field=name, value=value)
        for name in ("alpha", "slack_weight"):
            value = getattr(self, name)
            if _check_number(name, value) <= 0.0:
                raise ConfigError("must be > 0", source="RcbfParams", field=name, value=value)
        if self.v_max_mps is not None and _check_number("v_max_mps", self.v_max_mps) <= 0.0:
            raise ConfigError(
                "must be > 0 or None", source="RcbfParams", field="v_max_mps", value=self.v_max_mps
            )
        if self.backend not in _BACKENDS:
            raise ConfigError(
                f"must be one of {_BACKENDS}",
                source="RcbfParams",
                field="backend",
                value=self.backend,
            )
        n = self.polygon_sides
        if isinstance(n, bool) or not isinstance(n, int) or not 4 <= n <= 4096:
            raise ConfigError(
                "must be an integer in [4, 4096]",
                source="RcbfParams",
                field="polygon_sides",
                value=n,
            )

    @property
    def l_alpha(self) -> float:
        """Lipschitz constant L_α of the linear class-K function (1/s): equals alpha."""
        return self.alpha


def _invalid() -> FilterResult:
    return stop_result(SolveStatus.INVALID_INPUT)


def _read2(v: object) -> tuple[float, float] | None:
    """Two finite floats from a 2-sequence, or None."""
    try:
        if len(v) != 2:  # type: ignore[arg-type]
            return None
        a = float(v[0])  # type: ignore[index]
        b = float(v[1])  # type: ignore[index]
    except (TypeError, ValueError, IndexError, OverflowError, KeyError):
        return None
    if _ISFINITE(a) and _ISFINITE(b):
        return a, b
    return None


def solve(
    u_ref: Sequence[float] | FloatArray,
    d: float,
    grad_d: Sequence[float] | FloatArray,
    params: RcbfParams,
) -> FilterResult:
    """Filter one reference velocity through one robust barrier.

    ``u_ref`` (m/s) and ``grad_d`` are 2-sequences, ``d`` the field distance
    at x̂ (m). Returns the minimiser of ``½‖u − u_ref‖² + ρδ`` subject to the
    robust constraint (module docstring). Never raises on numeric input.
    """
    r = _read2(u_ref)
    g = _read2(grad_d)
    try:
        dd = float(d)
    except (TypeError, ValueError, OverflowError):
        return _invalid()
    if r is None or g is None or not _ISFINITE(dd):
        return _invalid()
    if params.backend == "osqp":
        return _solve_multi_checked(r, [dd], [g], params)
    try:
        return _solve_exact(r, dd, g, params)
    except Exception:  # never raise on the hot path
        _log.exception("exact RCBF solve failed")
        return stop_result(SolveStatus.SOLVER_ERROR)


def _solve_exact(
    r: tuple[float, float], d: float, g: tuple[float, float], p: RcbfParams
) -> FilterResult:
    """The closed form (module docstring), compiled: :func:`robot.safety_filter.fast.solve_exact`,
    the one implementation, which the options' step calls too."""
    st, u1, u2, slack, h, lam, f = _kernels().solve_exact(
        r[0],
        r[1],
        d,
        g[0],
        g[1],
        float(p.alpha),
        float(p.field_margin_m),
        float(p.gamma),
        float(p.epsilon),
        float(p.beta),
        _INF if p.v_max_mps is None else float(p.v_max_mps),
        float(p.slack_weight),
    )
    status = STATUS_BY_CODE[st]
    if status is SolveStatus.SOLVER_ERROR:
        return stop_result(status, h)
    return FilterResult(np.array((u1, u2)), slack, status, h, lam, f)


@functools.cache
def _kernels() -> ModuleType:
    """:mod:`robot.safety_filter.fast` (numba: imported on first use)."""
    from robot.safety_filter import fast  # noqa: PLC0415

    return fast


# ---------------------------------------------------------------------------
# Several barriers: OSQP with polygonal bounds of ‖u‖.

_QP_CACHE: dict[tuple[int, int], PolygonQp] = {}


def _qp(m: int, n: int) -> PolygonQp:
    key = (m, n)
    qp = _QP_CACHE.get(key)
    if qp is None:
        qp = PolygonQp(m, n)
        _QP_CACHE[key] = qp
    return qp


def solve_multi(
    u_ref: Sequence[float] | FloatArray,
    ds: Sequence[float] | FloatArray,
    grads: Sequence[Sequence[float]] | FloatArray,
    params: RcbfParams,
) -> FilterResult:
    """Filter ``u_ref`` through several robust barriers and the speed limit (OSQP).

    Barrier i: ``∇d_i·u − β‖u‖ + δ_i ≥ a(ε − h_i)``, ``h_i = d_i − m_f − γ``,
    penalty ``ρΣδ_i``; ‖u‖ is replaced by a polygonal *upper* bound t and the
    speed limit by an *inscribed* polygon, both with ``params.polygon_sides``
    sides (conservative; see :mod:`robot.safety_filter.osqp_backend`).
    Solved in two well-conditioned phases: the least total slack S* exactly
    (vertex enumeration), then the QP ``min ½‖u − u_ref‖²`` s.t. ``Σδ_i ≤
    S*`` — the ρ → ∞ limit of the penalty: δ = 0 whenever the hard problem
    is feasible, and never more slack than needed. The returned ``u``
    satisfies the exact (true-norm) robust constraints with the reported
    slack ``max_i max(0, c_i − ∇d_i·u + β‖u‖)``, and u is scaled onto
    ‖u‖ ≤ v_max if it exceeds it by rounding. If OSQP is not "solved" the
    least-slack vertex nearest to u_ref is returned instead (not a stop);
    SOLVER_ERROR (u = 0) only on a non-finite phase 1 or an exception.
    ``multiplier`` is ρ when RELAXED, else the largest OSQP barrier dual.
    The OSQP problem object is set up once per (number of barriers, sides)
    and reused (module cache; not thread-safe).
    """
    r = _read2(u_ref)
    if r is None:
        return _invalid()
    try:
        dl = [float(x) for x in ds]
        gl = [_read2(gi) for gi in grads]
    except (TypeError, ValueError, OverflowError):
        return _invalid()
    if len(dl) != len(gl) or not all(_ISFINITE(x) for x in dl):
        return _invalid()
    gs: list[tuple[float, float]] = []
    for gi in gl:
        if gi is None:
            return _invalid()
        gs.append(gi)
    return _solve_multi_checked(r, dl, gs, params)


def _solve_multi_checked(
    r: tuple[float, float],
    ds: list[float],
    grads: list[tuple[float, float]],
    p: RcbfParams,
) -> FilterResult:
    try:
        return _solve_multi_impl(r, ds, grads, p)
    except Exception:  # never raise on the hot path
        _log.exception("OSQP RCBF solve failed")
        return stop_result(SolveStatus.SOLVER_ERROR)


def _solve_multi_impl(
    r: tuple[float, float],
    ds: list[float],
    grads: list[tuple[float, float]],
    p: RcbfParams,
) -> FilterResult:
    m = len(ds)
    a = p.alpha
    hs = [d - p.field_margin_m - p.gamma for d in ds]
    cs = [a * (p.epsilon - h) for h in hs]
    h_min = min(hs) if hs else math.nan
    vmax = p.v_max_mps
    if m == 0:
        n0 = _HYPOT(r[0], r[1])
        k = vmax / n0 if vmax is not None and n0 > vmax else 1.0
        return FilterResult(
            np.array((r[0] * k, r[1] * k)), 0.0, SolveStatus.OK, h_min, 0.0, math.inf
        )
    qp = _qp(m, p.polygon_sides)
    g_arr = np.array(grads, dtype=np.float64).reshape(m, 2)
    c_arr = np.array(cs, dtype=np.float64)
    if not (np.all(np.isfinite(g_arr)) and np.all(np.isfinite(c_arr))):
        return _invalid()
    sol = qp.solve(r, g_arr, c_arr, p.beta, v_max=vmax)
    if not sol.ok:
        slack0 = max(0.0, *cs)
        return stop_result(SolveStatus.SOLVER_ERROR, h_min, slack0)
    u1, u2 = sol.u1, sol.u2
    if not sol.from_qp:
        u1, u2 = _refine_vertex(qp, r, (u1, u2), g_arr=g_arr, c_arr=c_arr, p=p)
    nu = _HYPOT(u1, u2)
    if vmax is not None and nu > vmax:
        k = vmax / nu
        u1, u2, nu = u1 * k, u2 * k, vmax
    res_min = math.inf
    for i in range(m):
        g1, g2 = grads[i]
        res_min = min(res_min, g1 * u1 + g2 * u2 - p.beta * nu - cs[i])
    # The slack actually needed by u with the true norm (≤ the polygonal one).
    slack_out = max(0.0, -res_min)
    if slack_out > SLACK_TOL_MPS:
        status = SolveStatus.RELAXED
        lam = p.slack_weight  # δ > 0 ⇒ λ = ρ (KKT of the penalised problem)
    else:
        status = SolveStatus.ACTIVE if res_min <= 1e-7 else SolveStatus.OK
        lam = float(np.max(np.abs(sol.duals)))
    if status is SolveStatus.OK and _HYPOT(u1 - r[0], u2 - r[1]) > 1e-7:
        status = SolveStatus.ACTIVE
    if not (_ISFINITE(u1) and _ISFINITE(u2)):
        return stop_result(SolveStatus.SOLVER_ERROR, h_min)
    return FilterResult(np.array((u1, u2)), slack_out, status, h_min, lam, res_min)


def _refine_vertex(
    qp: PolygonQp,
    r: tuple[float, float],
    v: tuple[float, float],
    *,
    g_arr: FloatArray,
    c_arr: FloatArray,
    p: RcbfParams,
) -> tuple[float, float]:
    """Phase 2 without OSQP: project r onto the polygonal set with the slacks of vertex v.

    δ_i = max(0, c_i − ∇d_i·v + βτ(v)) (v from phase 1, total ≤ S* + tol);
    the set ``{∇d_i·u − βτ(u) ≥ c_i − δ_i, u ∈ P}`` is a half-plane set
    containing v, projected exactly by the compiled half-plane solver (hard, no
    slack). Every point of it needs at most the slacks δ_i; it is the set of
    least total slack when m = 1. Returns v if the projection finds nothing.
    """
    va = np.array(v)
    need = np.maximum(0.0, c_arr - g_arr @ va + p.beta * qp.poly_norm(va))
    A, b = qp.halfplanes(g_arr, c_arr - need - 1e-12 * (1.0 + np.abs(c_arr)), p.beta, p.v_max_mps)
    with np.errstate(all="ignore"):
        st, u1, u2, _, _ = _halfplanes_fast(r, A, b, rho=1.0, v_max=None, slack=False)
    if STATUS_BY_CODE[st] is not SolveStatus.ACTIVE and STATUS_BY_CODE[st] is not SolveStatus.OK:
        return v
    return u1, u2


# ---------------------------------------------------------------------------
# Half-plane sets: exact active-set enumeration (compiled, robot.safety_filter.fast).


def halfplane_inputs(
    u_ref: Sequence[float] | FloatArray,
    A: Sequence[Sequence[float]] | FloatArray,
    b: Sequence[float] | FloatArray,
) -> tuple[tuple[float, float], FloatArray, FloatArray] | None:
    """``(r, A, b)`` checked for :func:`solve_halfplanes` (A k × 2, all finite), or None."""
    r = _read2(u_ref)
    if r is None:
        return None
    try:
        with np.errstate(all="ignore"):
            Am = np.asarray(A, dtype=np.float64)
            bv = np.asarray(b, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        return None
    if Am.ndim != 2 or Am.shape[1] != 2 or Am.shape[0] != bv.shape[0]:
        return None
    if not (np.all(np.isfinite(Am)) and np.all(np.isfinite(bv))):
        return None
    return r, Am, bv


def solve_halfplanes(
    u_ref: Sequence[float] | FloatArray,
    A: Sequence[Sequence[float]] | FloatArray,
    b: Sequence[float] | FloatArray,
    params: RcbfParams,
    slack: bool = True,
) -> FilterResult:
    r"""Project ``u_ref`` onto a set of half-planes ``A u ≥ b − δ`` (k × 2), exactly.

    Solves ``min ½‖u − r‖² + ρδ`` s.t. ``A u + δ ≥ b``, ``δ ≥ 0`` (one shared
    slack; ``δ ≡ 0`` if ``slack`` is False) and ``‖u‖ ≤ v_max`` if set. Only
    ``params.slack_weight`` (ρ) and ``params.v_max_mps`` are used; the caller
    builds the half-planes (e.g. ``∇h(x)·u ≥ −α(h(x))`` sampled over the
    ε-ball).

    Method: for any u the best slack is ``δ(u) = max(0, maxᵢ(bᵢ − aᵢ·u))``,
    so the problem is ``min_{‖u‖≤V} F(u) = ½‖u − r‖² + ρδ(u)``. At the
    optimum some set S of constraints is active; the optimum is the minimiser
    of the objective over the affine set of S (intersected with the disc).
    Enumerating every S with at most 3 independent constraints in (u, δ)
    space — δ = 0: none (u = r), one half-plane (projection on its line), two
    (their vertex); δ > 0: one (u = r + ρaᵢ), two (projection of r + ρaᵢ on
    the line (aᵢ − aⱼ)·u = bᵢ − bⱼ), three (the 3 × 3 system aᵢ·u + δ = bᵢ);
    with the circle: V·r̂, V·(r + ρaᵢ)/‖·‖, and the circle's intersections
    with the lines above — gives a finite candidate list containing the
    optimum, so the feasible candidate of least F is exact. The enumeration
    runs on a working set of rows grown by the most violated row until its
    optimum violates no other row (then it is the optimum of all rows: the
    working set's problem is a relaxation), so it costs a few small
    enumerations instead of O(k⁴). The hard problem (δ = 0) is solved first;
    if it is feasible and its KKT multipliers (non-negative least squares over
    the active rows and the disc) sum to at most ρ, it is the slack problem's
    optimum too (the penalty is exact). Compiled (robot.safety_filter.fast); the numpy
    enumeration it replaced is ``oracle.safety_filter`` (a test oracle, outside the wheel).
    Status: OK (u = u_ref), ACTIVE, RELAXED
    (δ > 1e-9 m/s), INFEASIBLE (slack=False and no feasible u: u = 0),
    INVALID_INPUT. ``h`` is NaN; ``residual = minᵢ(aᵢ·u − bᵢ)``.
    """
    args = halfplane_inputs(u_ref, A, b)
    if args is None:
        return _invalid()
    r, Am, bv = args
    try:
        st, u1, u2, dl, res = _halfplanes_fast(
            r, Am, bv, rho=params.slack_weight, v_max=params.v_max_mps, slack=slack
        )
    except Exception:
        _log.exception("half-plane solve failed")
        return stop_result(SolveStatus.SOLVER_ERROR)
    status = STATUS_BY_CODE[st]
    if status in (SolveStatus.INFEASIBLE, SolveStatus.SOLVER_ERROR):
        return stop_result(status)
    return FilterResult(np.array((u1, u2)), dl, status, math.nan, 0.0, res)


def _halfplanes_fast(
    r: tuple[float, float],
    A: FloatArray,
    b: FloatArray,
    *,
    rho: float,
    v_max: float | None,
    slack: bool,
) -> tuple[int, float, float, float, float]:
    fast = _kernels()
    k = A.shape[0]
    wi = np.zeros((2, max(k, 1)), dtype=np.int64)
    nn = np.zeros((5, k + 1))
    best = np.zeros(5)
    A = np.ascontiguousarray(A, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    vmax = math.nan if v_max is None else float(v_max)
    out: tuple[int, float, float, float, float] = fast.hp_solve(
        float(r[0]),
        float(r[1]),
        A,
        b,
        k,
        float(rho),
        vmax,
        v_max is not None,
        bool(slack),
        wi,
        nn,
        best,
    )
    return out
