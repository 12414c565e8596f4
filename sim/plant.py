r"""Plant models for the simulator (map frame, SI units).

``SingleIntegrator`` is the paper's model, ``ẋ = u``: the commanded velocity is
the velocity. ``FirstOrderLag`` adds inertia, as on the real base: the
velocity ``v`` tracks the held command ``u`` with a first-order lag of time
constant τ and an acceleration limit,

.. math::

    \dot v = \operatorname{sat}_{a_{max}}\!\big((u - v)/\tau\big), \qquad \dot x = v,

with :math:`\operatorname{sat}_a(w) = w\,\min(1, a/\|w\|)` (a limit on the
*norm* of the acceleration). Per simulation step of Δt it is discretised as

.. math::

    \Delta v = \operatorname{sat}_{a_{max}\Delta t}\big((u - v_k)(1 - e^{-\Delta t/\tau})\big),
    \quad v_{k+1} = v_k + \Delta v,\quad x_{k+1} = x_k + \tfrac12 (v_k + v_{k+1})\Delta t,

which is exact for the unsaturated lag in the limit of small Δt, never
overshoots ``u`` (``‖v_{k+1} − u‖ ≤ ‖v_k − u‖``) and never exceeds the
acceleration limit (``‖Δv‖ ≤ a_max·Δt``). τ = 0 means "no lag" (``v`` jumps
to ``u`` up to the acceleration limit). Every plant keeps the true position
and velocity; nothing onboard reads the position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from safenav.errors import ConfigError
from safenav.plantspec import FirstOrderLagSpec, SingleIntegratorSpec

FloatArray = NDArray[np.float64]


class Plant(Protocol):
    """A robot body: true position (m) and velocity (m/s), stepped with a held command."""

    position_m: FloatArray
    velocity_mps: FloatArray

    def reset(self, position_m: tuple[float, float]) -> None:
        """At rest at ``position_m``."""

    def step(self, u_mps: FloatArray, dt_s: float) -> None:
        """Hold the command ``u_mps`` for ``dt_s`` seconds."""


@dataclass
class SingleIntegrator:
    """``x_{k+1} = x_k + u_k·dt``: exact discretisation of ``ẋ = u`` with u held (ZOH)."""

    position_m: FloatArray = field(default_factory=lambda: np.zeros(2))
    velocity_mps: FloatArray = field(default_factory=lambda: np.zeros(2))

    def reset(self, position_m: tuple[float, float]) -> None:
        self.position_m = np.array(position_m, dtype=float)
        self.velocity_mps = np.zeros(2)

    def step(self, u_mps: FloatArray, dt_s: float) -> None:
        """Hold the command ``u_mps`` for ``dt_s`` seconds."""
        self.velocity_mps = np.asarray(u_mps, dtype=float).copy()
        self.position_m = self.position_m + self.velocity_mps * dt_s


@dataclass
class FirstOrderLag:
    """Velocity tracking with lag ``tau_s`` (s, ≥ 0) and ``‖v̇‖ ≤ accel_max_mps2`` (module doc).

    ``accel_max_mps2 = None`` means no acceleration limit.
    """

    tau_s: float
    accel_max_mps2: float | None = None
    position_m: FloatArray = field(default_factory=lambda: np.zeros(2))
    velocity_mps: FloatArray = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tau_s) and self.tau_s >= 0):
            raise ConfigError("must be finite and >= 0", field="plant.tau_s", value=self.tau_s)
        a = self.accel_max_mps2
        if a is not None and not (math.isfinite(a) and a > 0):
            raise ConfigError("must be > 0 or null", field="plant.accel_max_mps2", value=a)

    def reset(self, position_m: tuple[float, float]) -> None:
        self.position_m = np.array(position_m, dtype=float)
        self.velocity_mps = np.zeros(2)

    def step(self, u_mps: FloatArray, dt_s: float) -> None:
        """Hold the command ``u_mps`` for ``dt_s`` seconds (one discretised step)."""
        u = np.asarray(u_mps, dtype=float)
        v0 = self.velocity_mps
        gain = 1.0 if self.tau_s == 0.0 else -math.expm1(-dt_s / self.tau_s)
        dv = (u - v0) * gain
        if self.accel_max_mps2 is not None:
            lim = self.accel_max_mps2 * dt_s
            n = math.hypot(float(dv[0]), float(dv[1]))
            if n > lim:
                dv = dv * (lim / n)
        v1 = v0 + dv
        self.position_m = self.position_m + 0.5 * (v0 + v1) * dt_s
        self.velocity_mps = v1


def make_plant(spec: SingleIntegratorSpec | FirstOrderLagSpec) -> Plant:
    """The plant a scenario's ``plant`` section names (the simulator loop and the world node)."""
    if isinstance(spec, FirstOrderLagSpec):
        return FirstOrderLag(spec.tau_s, spec.accel_max_mps2)
    return SingleIntegrator()


def advance(plant: Plant, u_mps: FloatArray, dt_s: float, max_step_s: float) -> None:
    """Hold ``u_mps`` for ``dt_s`` seconds in equal steps of at most ``max_step_s``.

    The world node integrates between events of arbitrary spacing (ticks,
    command arrivals); equal sub-steps no longer than the simulator's step keep
    its plant the same discretisation as :mod:`sim.run`'s.
    """
    if dt_s <= 0.0:
        return
    n = max(1, math.ceil(dt_s / max_step_s - 1e-9))
    h = dt_s / n
    for _ in range(n):
        plant.step(u_mps, h)
