"""The planner node: binds :class:`PlannerCore` to a Bus and a Clock.

Subscribes to ``Topics.goal`` (Goal), ``Topics.zones`` (ZoneList),
``Topics.pose_estimate`` (Pose2D, the start) and, when the config has no map,
``Topics.map`` (MapMsg). Publishes each new plan as ``Path`` (latched) on
``Topics.path`` with ``plan_id`` 1, 2, …; replans when the goal, the zone set
or the map changes (and once when the first start arrives). When no path is
found it logs the status and publishes nothing (the last path stays).
Every ``republish_period_s`` (default 1 s; None: never) it re-sends the
current path, byte for byte (same ``plan_id``, ``seq`` and ``stamp_s``), so
a lost sample is repaired; the path follower ignores an identical re-send.
Declares ``Topics.alive("planner")`` once subscribed.
"""

from __future__ import annotations

import logging

import numpy as np

from safenav.bus import Bus
from safenav.errors import MessageError
from safenav.field import DistanceField
from safenav.maps import OccupancyMap
from safenav.messages import Goal, MapMsg, Path, Pose2D, ZoneList, decode, encode
from safenav.runtime.node import NodeBase
from safenav.topics import DEFAULT_ROBOT
from services.mapspec import StaticMap, load_static_map
from services.planner.config import PlannerConfig
from services.planner.core import XY, PlannerCore, PlanResult

log = logging.getLogger(__name__)

SERVICE = "planner"
#: MapMsg cells at or above this occupancy (%) are obstacles (ROS occupied_thresh 0.65).
OCCUPIED_PERCENT = 65


def occupancy_from_msg(msg: MapMsg) -> OccupancyMap:
    """A boolean map from a MapMsg: occupied ≥ 65 % or unknown (−1). Yaw must be 0."""
    if msg.origin[2] != 0.0:
        raise MessageError(f"MapMsg origin yaw {msg.origin[2]} is not supported (must be 0)")
    cells = np.frombuffer(msg.data, dtype=np.int8).reshape(msg.height, msg.width)
    unknown = cells < 0
    grid = (cells >= OCCUPIED_PERCENT) | unknown
    return OccupancyMap(grid, msg.resolution_m, (msg.origin[0], msg.origin[1]), unknown)


class PlannerNode(NodeBase):
    """Planner on ``bus`` for ``robot``; ``static_map`` overrides loading ``config.map``."""

    SERVICE = SERVICE

    def __init__(
        self,
        bus: Bus,
        config: PlannerConfig,
        *,
        robot: str = DEFAULT_ROBOT,
        static_map: StaticMap | None = None,
    ) -> None:
        super().__init__(bus, robot=robot)
        self.config = config
        self.core = PlannerCore(config.params)
        if static_map is None and config.map is not None:
            static_map = load_static_map(config.map)
        self._static_map = static_map
        self.goal: XY | None = config.goal
        self.pose: XY | None = None
        self.plan_id = 0
        self.last_result: PlanResult | None = None
        self.failures = 0
        self.rejected = 0
        self.republished = 0
        self._payload: bytes | None = None

    def start_point(self) -> XY | None:
        """The start used for the next plan: the pose estimate, else the fixed start."""
        if self.config.use_pose and self.pose is not None:
            return self.pose
        return self.config.start

    def on_start(self) -> None:
        """Subscribe, plan if possible, declare liveliness."""
        if self._static_map is not None:
            self.core.set_map(self._static_map.field)
        else:
            self.subscribe(self.topics.map, self._on_map, history=True)
        self.subscribe(self.topics.goal, self._on_goal, history=True)
        self.subscribe(self.topics.zones, self._on_zones, history=True)
        if self.config.use_pose:
            self.subscribe(self.topics.pose_estimate, self._on_pose)
        self.replan("start")
        period = self.config.republish_period_s
        if period is not None:
            self.every(period, self._republish)
        self.declare_alive()

    # --- planning -------------------------------------------------------------------

    def replan(self, reason: str) -> PlanResult | None:
        """Plan now if map, start and goal are known; publish on success."""
        start, goal = self.start_point(), self.goal
        if self._closed or not self.core.has_map or start is None or goal is None:
            log.debug("replan (%s) skipped: map/start/goal missing", reason)
            return None
        result = self.core.plan(start, goal)
        self.last_result = result
        if not result.ok:
            self.failures += 1
            log.warning(
                "no path (%s) from %s to %s: %s; keeping the last path",
                reason,
                start,
                goal,
                result.status,
            )
            return result
        self.plan_id += 1
        msg = Path(
            poses=list(result.poses),
            plan_id=self.plan_id,
            seq=self.plan_id,
            stamp_s=self.clock.now(),
        )
        self._payload = encode(msg)
        self.bus.publish_latched(self.topics.path, self._payload)
        log.info(
            "path %d (%s): %d poses, cost %.2f%s",
            self.plan_id,
            reason,
            len(result.poses),
            result.cost,
            ", leaving a blocked start" if result.escaped_start else "",
        )
        return result

    def _republish(self) -> None:
        if self._closed or self._payload is None:
            return
        self.republished += 1
        self.bus.publish_latched(self.topics.path, self._payload)

    # --- callbacks ------------------------------------------------------------------

    def _reject(self, what: str, exc: Exception) -> None:
        self.rejected += 1
        log.warning("rejected %s: %s", what, exc)

    def _on_map(self, _key: str, payload: bytes) -> None:
        try:
            occ = occupancy_from_msg(decode(payload, MapMsg))
        except MessageError as exc:
            self._reject("map", exc)
            return
        self.core.set_map(DistanceField.from_map(occ))
        self.replan("map")

    def _on_goal(self, _key: str, payload: bytes) -> None:
        try:
            msg = decode(payload, Goal)
        except MessageError as exc:
            self._reject("goal", exc)
            return
        if msg.frame != "map":
            self._reject("goal", MessageError(f"frame {msg.frame!r} is not 'map'"))
            return
        goal = (msg.x_m, msg.y_m)
        if goal == self.goal and self.last_result is not None and self.last_result.ok:
            return
        self.goal = goal
        self.replan("goal")

    def _on_zones(self, _key: str, payload: bytes) -> None:
        try:
            msg = decode(payload, ZoneList)
        except MessageError as exc:
            self._reject("zones", exc)
            return
        if self.core.set_zones(msg.zones):
            self.replan("zones")

    def _on_pose(self, _key: str, payload: bytes) -> None:
        try:
            msg = decode(payload, Pose2D)
        except MessageError as exc:
            self._reject("pose", exc)
            return
        first = self.pose is None
        self.pose = (msg.x_m, msg.y_m)
        if first and (self.last_result is None or not self.last_result.ok):
            self.replan("first pose")
