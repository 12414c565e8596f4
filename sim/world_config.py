"""Simulator world node configuration (frozen, validated at start).

YAML (``--config FILE``), every key optional except where no scenario gives it::

    rate_hz: 100            # plant / estimate rate, Hz
    status_rate_hz: 10      # WorldStatus rate, Hz
    start: [0.3, 0.2]       # true start position, m (map frame)
    goal: [3.9, -1.7]       # goal, m
    goal_tolerance_m: 0.1   # reached when ‖x̂ − goal‖ ≤ this, m
    gamma_m: 0.29           # safety distance for the true h = d(x) − γ, m
    max_time_s: 120         # done (outcome "stuck") after this long, s
    watchdog_s: 0.25        # the plant stops when u_safe is older than this, s
    seed: 0                 # localization error seed
    fleet: [r1, r2]         # the fleet: a robot done waits (standing) for the others

:meth:`WorldConfig.from_scenario` takes ``run.rate_hz``, ``start``, ``goal``,
``follower.goal_tolerance_m``, ``filter.gamma_m``, ``run.max_time_s``,
``run.seed`` and ``stack.watchdog_s``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Any

from pydantic import Field

from safenav.runtime.config import NodeConfig
from sim.scenario import scenario_from_dict

PosFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class WorldConfig(NodeConfig):
    """Validated world node settings (see the module docstring for units)."""

    rate_hz: PosFloat = 100.0
    status_rate_hz: PosFloat = 10.0
    start: tuple[Finite, Finite]
    goal: tuple[Finite, Finite]
    goal_tolerance_m: PosFloat = 0.1
    gamma_m: NonNegFloat = 0.29
    max_time_s: PosFloat = 120.0
    watchdog_s: PosFloat = 0.25
    seed: Annotated[int, Field(ge=0)] = 0
    #: The robots of the fleet (the scenario's ``robots:`` names). A world whose robot is
    #: done keeps it (standing, localized, announced) until every other one is done too.
    fleet: tuple[str, ...] = ()

    @staticmethod
    def scenario_values(data: Mapping[str, Any], source: str | None = None) -> dict[str, Any]:
        """The config keys a scenario sets (the whole scenario is validated first)."""
        scn = scenario_from_dict(dict(data), source=source)
        return {
            "rate_hz": scn.run.rate_hz,
            "start": scn.start,
            "goal": scn.goal,
            "goal_tolerance_m": scn.follower.goal_tolerance_m,
            "gamma_m": scn.filter.gamma_m,
            "max_time_s": scn.run.max_time_s,
            "seed": scn.run.seed,
            "watchdog_s": scn.stack.watchdog_s,
            "fleet": tuple(r.name for r in scn.robots),
        }
