"""The planner node: binds :class:`PlannerCore` to a Bus and a Clock.

One planner serves every robot of the site: it subscribes to every robot's
``Topics.goal`` (Goal) and ``Topics.pose_estimate`` (Pose2D, the start) —
``safenav/*/goal``, ``safenav/*/pose/estimate`` — to the site's
``Topics.zones`` (ZoneList) and, when the config has no map, ``Topics.map``
(MapMsg). It publishes each robot's plans as ``Path`` (latched) on that
robot's ``Topics.path`` with ``plan_id`` 1, 2, … per robot; it replans a robot
when its goal changes (and once when its first start arrives), and every robot
when the zone set or the map changes. When no path is
found it logs the status and publishes nothing (the last path stays).
Every ``republish_period_s`` (default 1 s; None: never) it re-sends the
current path, byte for byte (same ``plan_id``, ``seq`` and ``stamp_s``), so
a lost sample is repaired; the path follower ignores an identical re-send.
Declares the site's ``alive/planner`` token once subscribed.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from safenav.bus import Bus
from safenav.errors import MessageError
from safenav.field import DistanceField
from safenav.maps import OccupancyMap
from safenav.messages import Goal, MapMsg, Path, Pose2D, ZoneList, decode, encode
from safenav.roster import Roster
from safenav.runtime.node import NodeBase
from safenav.topics import DEFAULT_ROBOT, Topics
from services.planner.config import PlannerConfig
from services.planner.core import XY, PlannerCore, PlanResult
from services.static_map import StaticMap, load_static_map

log = logging.getLogger(__name__)

SERVICE = Roster.planner.name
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


@dataclass
class _Robot:
    """What the planner knows of one robot and what it last planned for it."""

    topics: Topics
    goal: XY | None = None
    start: XY | None = None
    pose: XY | None = None
    plan_id: int = 0
    payload: bytes | None = None
    last_result: PlanResult | None = None


class PlannerNode(NodeBase):
    """Planner on ``bus`` for every robot of the site; ``static_map`` overrides loading
    ``config.map``. ``robot`` is the robot the config's fixed ``start``/``goal`` are for;
    ``config.goals`` gives the fleet's goals by robot; any other robot that publishes a
    goal (``safenav/<r>/goal``) is planned for as well."""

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
        self.robots: dict[str, _Robot] = {}
        if config.goal is not None or config.start is not None or not config.goals:
            self._robot(robot).goal, self._robot(robot).start = config.goal, config.start
        for name, goal in config.goals.items():
            self._robot(name).goal = goal
        self.failures = 0
        self.rejected = 0
        self.republished = 0

    def _robot(self, name: str) -> _Robot:
        r = self.robots.get(name)
        if r is None:
            r = self.robots[name] = _Robot(self.topics.of_robot(name))
        return r

    # the default robot's state (the single-robot stack)
    @property
    def goal(self) -> XY | None:
        return self._robot(self.topics.robot).goal

    @property
    def plan_id(self) -> int:
        return self._robot(self.topics.robot).plan_id

    @property
    def last_result(self) -> PlanResult | None:
        return self._robot(self.topics.robot).last_result

    def start_point(self, name: str | None = None) -> XY | None:
        """The start of a robot's next plan: its pose estimate, else its fixed start."""
        r = self._robot(name or self.topics.robot)
        if self.config.use_pose and r.pose is not None:
            return r.pose
        return r.start

    def on_start(self) -> None:
        """Subscribe (every robot's goal and pose), plan if possible, declare liveliness."""
        t = self.topics
        if self._static_map is not None:
            self.core.set_map(self._static_map.field)
        else:
            self.subscribe(t.map, self._on_map, history=True)
        self.subscribe(t.every_robot(Topics.goal), self._on_goal, history=True)
        self.subscribe(t.zones, self._on_zones, history=True)
        if self.config.use_pose:
            self.subscribe(t.every_robot(Topics.pose_estimate), self._on_pose)
        self.replan_all("start")
        period = self.config.republish_period_s
        if period is not None:
            self.every(period, self._republish)
        self.declare_alive()

    # --- planning -------------------------------------------------------------------

    def replan_all(self, reason: str) -> None:
        """Plan for every known robot (the map or the zones changed)."""
        for name in sorted(self.robots):
            self.replan(reason, name)

    def replan(self, reason: str, name: str | None = None) -> PlanResult | None:
        """Plan now for robot ``name`` (default: the node's robot) if map, start and goal are
        known; publish on success."""
        name = name or self.topics.robot
        r = self._robot(name)
        start, goal = self.start_point(name), r.goal
        if self._closed or not self.core.has_map or start is None or goal is None:
            log.debug("replan of %s (%s) skipped: map/start/goal missing", name, reason)
            return None
        result = self.core.plan(start, goal)
        r.last_result = result
        if not result.ok:
            self.failures += 1
            log.warning(
                "%s: no path (%s) from %s to %s: %s; keeping the last path",
                name,
                reason,
                start,
                goal,
                result.status,
            )
            return result
        r.plan_id += 1
        msg = Path(
            poses=list(result.poses), plan_id=r.plan_id, seq=r.plan_id, stamp_s=self.clock.now()
        )
        r.payload = encode(msg)
        self.bus.publish_latched(r.topics.path, r.payload)
        log.info(
            "%s: path %d (%s): %d poses, cost %.2f%s",
            name,
            r.plan_id,
            reason,
            len(result.poses),
            result.cost,
            ", leaving a blocked start" if result.escaped_start else "",
        )
        return result

    def _republish(self) -> None:
        if self._closed:
            return
        for r in self.robots.values():
            if r.payload is not None:
                self.republished += 1
                self.bus.publish_latched(r.topics.path, r.payload)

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
        self.replan_all("map")

    def _on_goal(self, key: str, payload: bytes) -> None:
        name = self.topics.robot_of(key)
        try:
            msg = decode(payload, Goal)
        except MessageError as exc:
            self._reject("goal", exc)
            return
        if name is None or msg.frame != "map":
            self._reject("goal", MessageError(f"frame {msg.frame!r} is not 'map' ({key})"))
            return
        r = self._robot(name)
        goal = (msg.x_m, msg.y_m)
        if goal == r.goal and r.last_result is not None and r.last_result.ok:
            return
        r.goal = goal
        self.replan("goal", name)

    def _on_zones(self, _key: str, payload: bytes) -> None:
        try:
            msg = decode(payload, ZoneList)
        except MessageError as exc:
            self._reject("zones", exc)
            return
        if self.core.set_zones(msg.zones):
            self.replan_all("zones")

    def _on_pose(self, key: str, payload: bytes) -> None:
        name = self.topics.robot_of(key)
        if name is None:
            return
        try:
            msg = decode(payload, Pose2D)
        except MessageError as exc:
            self._reject("pose", exc)
            return
        r = self._robot(name)
        first = r.pose is None
        r.pose = (msg.x_m, msg.y_m)
        if first and (r.last_result is None or not r.last_result.ok):
            self.replan("first pose", name)
