"""The one builder of the running filter: :class:`FilterConfig` (+ the plant) → the filter.

Every user of the filter — the simulator loop (:mod:`sim.run`), the filter
node, replay and the benchmarks — calls :func:`build_filter`, so a setting
either reaches the running filter or fails here (ConfigError naming the
field). The stages the step composes (docs/robust_constraint.md):

1. the ball radius ε' — ε, plus V·age (``latency_aware``), plus V·dt
   (``sampled_data``, dt the horizon H below);
2. the constraint — the paper's β (``beta``), β(x̂) from samples
   (``local_beta``) or the certified half-plane set (``ball``);
3. the inertia margins of a lagging plant (``sampled_data`` with
   ``plant.tau_s`` / ``plant.accel_max_mps2``), with the measured velocity;
4. the braking gate (``braking``): the command is applied only if the base,
   holding it for the horizon H = 1 / ``rate_hz`` + ``command_jitter_s`` (until the
   deadline the command carries) and then braking with the plant's lag and
   acceleration limit, keeps its distance.

Without options the step is the paper's filter exactly (one field query and
:func:`robot.safety_filter.rcbf.solve`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from robot.safety_filter.config import FilterConfig
from robot.safety_filter.core import SafetyFilterCore
from safenav.errors import ConfigError
from safenav.plantspec import SINGLE_INTEGRATOR, FirstOrderLagSpec, SingleIntegratorSpec

if TYPE_CHECKING:
    from safenav.field import DistanceField

__all__ = ["build_filter"]


def build_filter(
    config: FilterConfig,
    plant: SingleIntegratorSpec | FirstOrderLagSpec = SINGLE_INTEGRATOR,
    field: DistanceField | None = None,
    *,
    max_pose_age_s: float = math.inf,
    max_velocity_age_s: float | None = None,
) -> SafetyFilterCore:
    """The running filter for ``config`` on a base with dynamics ``plant``.

    ``field`` may come later (:meth:`SafetyFilterCore.set_field`); ``max_pose_age_s`` and
    ``max_velocity_age_s`` (default: as the pose) are the oldest pose and measured
    velocity its steps are given (the node's timeouts), which its reach depends on (a
    field built for a smaller reach is refused). Raises ConfigError
    (naming ``filter.<field>``) when an option cannot take effect with this plant.
    """
    problem = config.plant_problem(plant)
    if problem is not None:
        name, text = problem
        raise ConfigError(text, field=f"filter.{name}", value=getattr(config, name))
    return SafetyFilterCore(
        config,
        plant,
        field,
        max_pose_age_s=max_pose_age_s,
        max_velocity_age_s=max_velocity_age_s,
    )
