"""Path follower node configuration (frozen, validated at start).

YAML (``--config FILE``), every key optional::

    rate_hz: 100               # u_ref timer, Hz
    lookahead_m: 0.5           # carrot distance, m
    speed_mps: 0.5             # cruise speed, m/s
    goal_tolerance_m: 0.1      # arrival radius, m
    slowdown_gain_per_s: 1.0   # k in min(v, k·dist_to_goal), 1/s
    search_window_m: 2.0       # how far ahead the projection may jump, m
    blocked_time_s: null       # progress check: skip ahead after this long within
    blocked_distance_m: 0.05   #   this distance of one point (null: off), s / m
    pose_timeout_s: 0.25       # no u_ref from a pose older than this, s

:meth:`PathFollowerConfig.from_scenario` takes the scenario's ``follower``
section and ``stack.pose_timeout_s``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from robot.path_follower.core import FollowerParams
from services.common import model_from_dict
from sim.scenario import Scenario

PosFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class PathFollowerConfig(BaseModel):
    """Validated path follower settings (see the module docstring for units)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    rate_hz: PosFloat = 100.0
    lookahead_m: PosFloat = 0.5
    speed_mps: PosFloat = 0.5
    goal_tolerance_m: PosFloat = 0.1
    slowdown_gain_per_s: PosFloat = 1.0
    search_window_m: PosFloat = 2.0
    blocked_time_s: PosFloat | None = None
    blocked_distance_m: PosFloat = 0.05
    pose_timeout_s: PosFloat = 0.25

    @classmethod
    def from_dict(cls, data: Any, *, source: str | Path | None = None) -> PathFollowerConfig:
        """Validate a mapping; ConfigError names the source and the field."""
        return model_from_dict(cls, data, source=source)

    @staticmethod
    def scenario_values(scn: Scenario) -> dict[str, Any]:
        """The config keys a scenario's ``follower`` section sets."""
        f = scn.follower
        return {
            "rate_hz": f.rate_hz,
            "lookahead_m": f.lookahead_m,
            "speed_mps": f.speed_mps,
            "goal_tolerance_m": f.goal_tolerance_m,
            "slowdown_gain_per_s": f.slowdown_gain_per_s,
            "blocked_time_s": f.blocked_time_s,
            "blocked_distance_m": f.blocked_distance_m,
            "pose_timeout_s": scn.stack.pose_timeout_s,
        }

    @classmethod
    def from_scenario(
        cls, scn: Scenario, overrides: Mapping[str, Any] | None = None
    ) -> PathFollowerConfig:
        """The scenario's follower settings, then ``overrides``."""
        return cls.from_dict(
            {**cls.scenario_values(scn), **(overrides or {})}, source=scn.source or scn.name
        )

    @property
    def params(self) -> FollowerParams:
        """The pure follower's parameters."""
        return FollowerParams(
            lookahead_m=self.lookahead_m,
            speed_mps=self.speed_mps,
            goal_tolerance_m=self.goal_tolerance_m,
            slowdown_gain_per_s=self.slowdown_gain_per_s,
            search_window_m=self.search_window_m,
            blocked_time_s=self.blocked_time_s,
            blocked_distance_m=self.blocked_distance_m,
        )
