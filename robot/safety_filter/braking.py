r"""The braking check: a command is applied only if the robot can still stop safely after it.

A filter step on a plant with inertia (docs/robust_constraint.md §5–§6): the
plant tracks the held command u with a first-order lag τ and an acceleration
limit a_max, ``v̇ = (u − v)/τ`` with ``‖v̇‖ ≤ a_max``. Its velocity moves on the
segment from ``v_now`` to u and the gap ``w = ‖v − u‖`` obeys
``ẇ = −min(w/τ, a_max)``, so the whole motion from the update on is known in
closed form once u is chosen. The check follows the robot over one period
with u held and then, with u = 0, until it stands still, and asks the distance
field that every point of that path is at least ``γ + ε' + m_f + σ/2 + A``
from the obstacles (σ the spacing of the samples, A the integration
allowance): d is 1-Lipschitz, so the true path — the same displacements from
a true start within ε' of x̂ — keeps ``h ≥ 0``.

The gate (:func:`robot.safety_filter.variants.gate`, compiled) tries the filter's
command, then shorter ones along it and u = 0, and falls back to u = 0 (braking),
which the previous accepted check already covered: by induction the robot never
leaves ``{h ≥ 0}`` (Theorem 3 of the document) while the field keeps its obstacles.
Nothing here needs assumption (R): only the field's distance bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from safenav.field import DistanceField

__all__ = [
    "SCALES",
    "Gate",
    "LagModel",
    "clearance_m",
    "inertia_drift_m",
    "inner_gamma_extra_m",
    "motion_path",
    "required_m",
    "stopping_m",
]

FloatArray = npt.NDArray[np.float64]

#: Fractions of the filter's command tried in order; u = 0 (braking) after the last.
SCALES = (1.0, 0.75, 0.5, 0.3, 0.15)
#: Largest arc (m) between consecutive path samples (σ).
SPACING_M = 0.002
#: Integration allowance A (m): relative to the path length, plus a constant. The
#: simulator's plant (exact exponential step, clip, trapezoid at 100 Hz) meets
#: the closed form to < 0.3 mm over a 1 m braking path (tests/robot/safety_filter).
ALLOW_REL = 0.01
ALLOW_ABS_M = 2e-4
#: How far inside the check's bound the inner filter keeps the estimate (m).
BUFFER_M = 5e-4


def inertia_drift_m(
    w0_mps: float, dt_s: float, tau_s: float, accel_max_mps2: float | None
) -> float:
    r"""``∫₀^dt w`` (m) for ``ẇ = −min(w/τ, a_max)``, ``w(0) = w0`` (Lemma 4).

    With ``w0 = ‖v_now − u‖`` it bounds ``‖x(dt) − x(0) − u·dt‖``; with
    ``w0 = ‖v‖`` and u = 0 it is the braking distance travelled by ``dt``.

    * no limit: ``W τ (1 − e^{−dt/τ})``;
    * with a limit, ``W > a_max τ``: linear until ``t₁ = (W − a_max τ)/a_max``,
      ``W t − a_max t²/2`` for ``t ≤ t₁``, then ``+ a_max τ²(1 − e^{−(dt − t₁)/τ})``;
    * τ = 0: ``W t' − a_max t'²/2``, ``t' = min(dt, W/a_max)`` (0 without a limit).
    """
    w = max(0.0, float(w0_mps))
    if w == 0.0 or dt_s <= 0.0:
        return 0.0
    if tau_s <= 0.0:
        if accel_max_mps2 is None:
            return 0.0
        t = min(dt_s, w / accel_max_mps2)
        return w * t - 0.5 * accel_max_mps2 * t * t
    if accel_max_mps2 is None or w <= accel_max_mps2 * tau_s:
        return -w * tau_s * math.expm1(-dt_s / tau_s)
    t1 = (w - accel_max_mps2 * tau_s) / accel_max_mps2
    if dt_s <= t1:
        return w * dt_s - 0.5 * accel_max_mps2 * dt_s * dt_s
    lin = w * t1 - 0.5 * accel_max_mps2 * t1 * t1
    return lin - accel_max_mps2 * tau_s * tau_s * math.expm1(-(dt_s - t1) / tau_s)


def _gap(w0: float, t: float, tau: float, a_max: float | None) -> float:
    """``w(t)`` for ``ẇ = −min(w/τ, a_max)``, ``w(0) = w0`` (m/s)."""
    if w0 <= 0.0:
        return 0.0
    if tau <= 0.0:
        return 0.0 if a_max is None else max(0.0, w0 - a_max * t)
    if a_max is None or w0 <= a_max * tau:
        return w0 * math.exp(-t / tau)
    t1 = (w0 - a_max * tau) / a_max
    if t <= t1:
        return w0 - a_max * t
    return a_max * tau * math.exp(-(t - t1) / tau)


def stopping_m(speed_mps: float, tau_s: float, accel_max_mps2: float | None) -> float:
    """Distance (m) the plant travels after u = 0 from ``speed_mps`` (``∫₀^∞ w``)."""
    return inertia_drift_m(speed_mps, math.inf, tau_s, accel_max_mps2)


@dataclass(frozen=True)
class LagModel:
    """The plant as the check sees it: filter period ``dt_s`` (s, > 0), lag ``tau_s``
    (s, ≥ 0) and acceleration limit ``accel_max_mps2`` (m/s², or None)."""

    dt_s: float
    tau_s: float = 0.0
    accel_max_mps2: float | None = None


def motion_path(
    v_now: tuple[float, float],
    u: tuple[float, float],
    model: LagModel,
    *,
    spacing_m: float = SPACING_M,
) -> tuple[FloatArray, float, float]:
    r"""Displacements (k × 2, m) from the position at the update, the path length (m)
    and σ (m), the longest arc between consecutive samples.

    u held for ``dt_s``: ``Δ(t) = u t + (v_now − u)·∫₀ᵗw / W`` (v on the segment
    from v_now to u, ``W = ‖v_now − u‖``); then u = 0: a straight line along
    ``v(dt)`` of length :func:`stopping_m`. Consecutive samples are at most
    ``spacing_m`` apart (the speed on the held part is at most
    ``max(‖v_now‖, ‖u‖)``, the norm being convex on the segment).
    """
    dt_s, tau_s, accel_max_mps2 = model.dt_s, model.tau_s, model.accel_max_mps2
    vx, vy = float(v_now[0]), float(v_now[1])
    ux, uy = float(u[0]), float(u[1])
    gx, gy = vx - ux, vy - uy
    w0 = math.hypot(gx, gy)
    vmax = max(math.hypot(vx, vy), math.hypot(ux, uy))
    n1 = max(1, math.ceil(vmax * dt_s / spacing_m))
    t = np.linspace(0.0, dt_s, n1 + 1)
    drift = np.array([inertia_drift_m(w0, float(s), tau_s, accel_max_mps2) for s in t])
    ex, ey = (gx / w0, gy / w0) if w0 > 0.0 else (0.0, 0.0)
    held = np.stack((ux * t + ex * drift, uy * t + ey * drift), axis=1)
    w1 = _gap(w0, dt_s, tau_s, accel_max_mps2)
    v1x, v1y = ux + ex * w1, uy + ey * w1
    s1 = math.hypot(v1x, v1y)
    brake = stopping_m(s1, tau_s, accel_max_mps2)
    sigma = vmax * dt_s / n1
    length = vmax * dt_s + brake
    if brake <= 0.0 or s1 == 0.0:
        return held, length, sigma
    n2 = max(1, math.ceil(brake / spacing_m))
    s = np.linspace(0.0, brake, n2 + 1)[1:]
    tail = held[-1] + np.stack((v1x / s1 * s, v1y / s1 * s), axis=1)
    return np.concatenate((held, tail)), length, max(sigma, brake / n2)


def clearance_m(
    field: DistanceField,
    xy_m: tuple[float, float],
    u: tuple[float, float],
    *,
    eps_m: float,
    gamma_m: float,
    v_now: tuple[float, float],
    model: LagModel,
) -> tuple[float, float]:
    """The check for u at the estimate ``xy_m``: its margin (m; ≥ 0 means accepted)
    and the smallest field distance along the path (m)."""
    path, length, sigma = motion_path(v_now, u, model)
    d, _, _ = field.query_many(xy_m[0] + path[:, 0], xy_m[1] + path[:, 1])
    if not np.all(np.isfinite(d)):
        return -math.inf, -math.inf
    d_min = float(np.min(d))
    return d_min - required_m(eps_m, gamma_m, field.margin, sigma, length), d_min


def required_m(
    eps_m: float, gamma_m: float, margin_m: float, sigma_m: float, length_m: float
) -> float:
    """Distance (m) every path sample must keep: ``γ + ε' + m_f + σ/2 + A``."""
    return gamma_m + eps_m + margin_m + _sampling_allowance_m(sigma_m, length_m)


def _sampling_allowance_m(sigma_m: float, length_m: float) -> float:
    """``σ/2 + A`` (m): between samples, and the plant's integration allowance."""
    return 0.5 * sigma_m + ALLOW_REL * length_m + ALLOW_ABS_M


def switch_margin_m(
    v_max_mps: float,
    model: LagModel,
    latency_s: float,
    velocity_age_s: float,
) -> float:
    """How far (m) the true path can be from the one modelled at the filter's instant t_k
    (docs/robust_constraint.md § 5c, Lemma 6): the base begins the command up to
    ``latency_s`` after t_k (until then it applies the previous one), and the velocity the
    path starts from was measured ``velocity_age_s`` before t_k.

    Without inertia (v = u at once) the two paths differ only by what the previous command
    did in the delay: ``2V·δ``. With inertia the plant's velocity map is non-expansive (its
    vector field is minus the gradient of a convex function of v − u), so a velocity
    difference e never grows once the inputs agree, and the position difference is at most
    ``e·T`` with ``T = H + V/a_max + τ`` (the held rest of the horizon, the braking at the
    limit, the lag's exponential tail): ``e = min(2V, a_v·age)`` from the measurement's age
    and ``min(2V, 2a_v·δ)`` from the delay, plus ``min(2V·δ, a_v·δ²)`` during it, with
    ``a_v = min(a_max, 2V/τ)`` the plant's largest acceleration.
    """
    v = max(0.0, v_max_mps)
    delay = max(0.0, latency_s)
    age = max(0.0, velocity_age_s)
    tau, amax = max(0.0, model.tau_s), model.accel_max_mps2
    if tau == 0.0 and amax is None:
        return 2.0 * v * delay
    a_v = min(amax if amax is not None else math.inf, 2.0 * v / tau if tau > 0.0 else math.inf)
    span = model.dt_s + (v / amax if amax is not None else 0.0) + tau
    e_age = min(2.0 * v, a_v * age)
    e_delay = min(2.0 * v, 2.0 * a_v * delay)
    return (e_age + e_delay) * span + min(2.0 * v * delay, a_v * delay * delay)


def inner_gamma_extra_m(v_max_mps: float, model: LagModel) -> float:
    """What the check asks beyond ``γ + ε' + m_f`` at most (m), plus :data:`BUFFER_M`.

    Added to the inner filter's γ so that it keeps the estimate where the
    check can pass instead of steering it into the band the check refuses.
    """
    brake = stopping_m(v_max_mps, model.tau_s, model.accel_max_mps2)
    length = v_max_mps * model.dt_s + brake
    sigma = SPACING_M if brake > 0.0 else min(SPACING_M, v_max_mps * model.dt_s)
    return _sampling_allowance_m(sigma, length) + BUFFER_M


class Gate(NamedTuple):
    """What the gate (:func:`robot.safety_filter.variants.gate`) chose: the command (m/s),
    its scale of the filter's command (0: braking), and whether the braking theorem covers
    it."""

    u: tuple[float, float]
    scale: float
    certified: bool
