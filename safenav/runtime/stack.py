"""The ``stack:`` section of a scenario: settings of the networked stack's nodes.

Each node reads the keys it uses (the filter its pose, reference and velocity
timeouts, the follower its pose timeout, the world its drive watchdog, the
planner its inflation); the defaults are here once, but the planner's
inflation, which is the planner's own (``services.planner.core.PlannerParams``)
where a scenario does not set it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from safenav.runtime.config import model_from_dict

PosFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class StackSpec(BaseModel):
    """Timeouts of the onboard nodes (s) and the planner's obstacle inflation (m)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    pose_timeout_s: PosFloat = 0.5
    ref_timeout_s: PosFloat = 0.5
    watchdog_s: PosFloat = 0.5
    #: The filter stops when the measured velocity it needs is older than this (s).
    velocity_timeout_s: PosFloat = 0.5
    #: The filter stops when another robot's announcement is older than this (s; with
    #: mutual awareness on: robot.safety_filter.neighbours).
    neighbour_timeout_s: PosFloat = 1.0
    #: The planner's clearance from obstacles (m); None: the planner's own default.
    planner_inflation_m: PosFloat | None = None

    @classmethod
    def of(cls, scenario: Mapping[str, Any], source: str | None = None) -> StackSpec:
        """The ``stack`` section of a scenario mapping (its defaults where absent)."""
        section = scenario.get("stack") or {}
        return model_from_dict(cls, section, source=source, prefix="stack")
