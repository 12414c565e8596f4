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

from typing import TYPE_CHECKING

from robot.safety_filter.config import (
    SINGLE_INTEGRATOR,
    FilterConfig,
    FirstOrderLagSpec,
    SingleIntegratorSpec,
)
from robot.safety_filter.core import SafetyFilterCore
from robot.safety_filter.variants import FilterOptions
from safenav.errors import ConfigError

if TYPE_CHECKING:
    from safenav.field import DistanceField

__all__ = ["build_filter", "filter_options"]


def filter_options(
    config: FilterConfig, plant: SingleIntegratorSpec | FirstOrderLagSpec = SINGLE_INTEGRATOR
) -> FilterOptions | None:
    """The resolved options of the step (None: the paper's filter)."""
    if config.is_paper:
        return None
    lag = plant if isinstance(plant, FirstOrderLagSpec) else None
    return FilterOptions(
        constraint=config.constraint,
        ball_samples=config.ball_samples,
        latency_aware=config.latency_aware,
        v_max_mps=config.v_max_mps,
        sampled_data=config.sampled_data,
        braking=config.braking,
        dt_s=config.horizon_s,  # the hold the command's deadline allows
        lag_tau_s=lag.tau_s if lag is not None else 0.0,
        accel_max_mps2=lag.accel_max_mps2 if lag is not None else None,
    )


def build_filter(
    config: FilterConfig,
    plant: SingleIntegratorSpec | FirstOrderLagSpec = SINGLE_INTEGRATOR,
    field: DistanceField | None = None,
) -> SafetyFilterCore:
    """The running filter for ``config`` on a base with dynamics ``plant``.

    ``field`` may come later (:meth:`SafetyFilterCore.set_field`). Raises
    ConfigError (naming ``filter.<field>``) when an option cannot take effect
    with this plant.
    """
    problem = config.plant_problem(plant)
    if problem is not None:
        name, text = problem
        raise ConfigError(text, field=f"filter.{name}", value=getattr(config, name))
    params = config.rcbf_params(0.0 if field is None else field.margin)
    return SafetyFilterCore(params, field, options=filter_options(config, plant))
