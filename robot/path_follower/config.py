"""Path follower configuration (frozen, validated at start).

:class:`FollowerConfig` is the follower — a scenario's ``follower:`` section;
:class:`PathFollowerConfig` is the node's config: the follower plus the pose
timeout (a scenario's ``stack.pose_timeout_s``).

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
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Annotated, Any

from pydantic import Field

from robot.path_follower.core import FollowerParams
from safenav.errors import ConfigError
from safenav.runtime.config import NodeConfig
from safenav.runtime.stack import StackSpec

PosFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class FollowerConfig(NodeConfig):
    """The look-ahead follower (see the module docstring for units): a ``follower:`` section."""

    rate_hz: PosFloat = 100.0
    # the follower's parameters: their defaults are the core's (FollowerParams)
    lookahead_m: PosFloat = FollowerParams.lookahead_m
    speed_mps: PosFloat = FollowerParams.speed_mps
    goal_tolerance_m: PosFloat = FollowerParams.goal_tolerance_m
    slowdown_gain_per_s: PosFloat = FollowerParams.slowdown_gain_per_s
    search_window_m: PosFloat = FollowerParams.search_window_m
    blocked_time_s: PosFloat | None = FollowerParams.blocked_time_s
    blocked_distance_m: PosFloat = FollowerParams.blocked_distance_m

    @staticmethod
    def scenario_values(data: Mapping[str, Any], source: str | None = None) -> dict[str, Any]:
        """A scenario's ``follower`` section."""
        section = data.get("follower") or {}
        FollowerConfig.from_dict(section, source=source, prefix="follower")
        return dict(section)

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


class PathFollowerConfig(FollowerConfig):
    """The follower node's settings: :class:`FollowerConfig` plus the pose timeout."""

    pose_timeout_s: PosFloat = 0.25

    @staticmethod
    def scenario_values(data: Mapping[str, Any], source: str | None = None) -> dict[str, Any]:
        """A scenario's ``follower`` section and ``stack.pose_timeout_s``."""
        return {
            **FollowerConfig.scenario_values(data, source),
            "pose_timeout_s": StackSpec.of(data, source).pose_timeout_s,
        }

    @staticmethod
    def scenario_path(data: Mapping[str, Any], source: str) -> list[tuple[float, float]]:
        """A scenario's fixed ``path`` (at least 2 finite points); ConfigError otherwise."""
        raw = data.get("path")
        try:
            pts = [(float(x), float(y)) for x, y in raw]  # type: ignore[union-attr]
        except (TypeError, ValueError):
            raise ConfigError(
                "must be a list of [x, y] points", source=source, field="path"
            ) from None
        if len(pts) < 2 or not all(math.isfinite(v) for p in pts for v in p):
            raise ConfigError("needs at least 2 finite points", source=source, field="path")
        return pts
