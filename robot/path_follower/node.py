"""The path follower node: binds :class:`PathFollower` to a Bus and a Clock.

Subscribes to ``Topics.path`` (Path, with history: latched plans) and
``Topics.pose_estimate`` (Pose2D x̂). On its own timer (``rate_hz``) it
publishes ``u_ref = PathFollower.command(x̂)`` as a VelocityCommand on
``Topics.cmd_ref``. Without a path, or with no pose / a pose older than
``pose_timeout_s`` (bus clock), it publishes nothing: the safety filter's
staleness rule then stops the robot.

A path is taken when it differs from the current one (poses or plan_id) and
is not older (a lower ``plan_id`` with a stamp that is not newer is a
reordered old plan); a new path restarts the progress. Messages that fail
decode, use another frame than ``map`` or have no poses are counted in
``rejected``; poses with a ``seq`` not above the last one in ``old``.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Sequence

import numpy as np

from robot.path_follower.config import PathFollowerConfig
from robot.path_follower.core import PathFollower
from safenav.bus import Bus
from safenav.errors import ConfigError, MessageError
from safenav.messages import Path, Pose2D, VelocityCommand, decode, encode
from safenav.roster import Roster
from safenav.runtime.intake import Inbox, Intake
from safenav.runtime.node import NodeBase
from safenav.topics import DEFAULT_ROBOT

log = logging.getLogger(__name__)

SERVICE = Roster.path_follower.name


class PathFollowerNode(NodeBase):
    """Path follower for ``robot`` on ``bus``.

    ``path``: an initial path ``[(x_m, y_m), …]`` used until a Path message
    arrives (e.g. the scenario's path when no planner runs).
    """

    SERVICE = SERVICE

    def __init__(
        self,
        bus: Bus,
        config: PathFollowerConfig,
        *,
        robot: str = DEFAULT_ROBOT,
        path: Sequence[tuple[float, float]] | None = None,
    ) -> None:
        super().__init__(bus, robot=robot)
        self.config = config
        self.pose: Inbox[Pose2D] = Inbox(config.pose_timeout_s)
        self.follower: PathFollower | None = None
        self.path_msg: Path | None = None
        if path is not None:
            self.follower = PathFollower(np.asarray(path, dtype=float), config.params)
        self.counts: Counter[str] = Counter(
            {"commands": 0, "rejected": 0, "old": 0, "paths": 0, "idle": 0}
        )
        self.intake = Intake(self.counts, log)
        self.last_command: VelocityCommand | None = None
        self._seq = 0

    def on_start(self) -> None:
        """Subscribe, start the timer, declare liveliness."""
        t = self.topics
        self.subscribe(t.path, self._on_path, history=True)
        self.subscribe(t.pose_estimate, self._on_pose)
        self.every(1.0 / self.config.rate_hz, self.tick)
        self.declare_alive()
        log.info("path_follower up: %g Hz", self.config.rate_hz)

    def tick(self) -> None:
        """One period: publish u_ref if there is a path and a fresh pose."""
        if self._closed:
            return
        now = self.clock.now()
        pose = self.pose.msg
        if self.follower is None or pose is None or not self.pose.fresh(now):
            self.counts["idle"] += 1
            return
        vx, vy = self.follower.command(pose.x_m, pose.y_m, now)
        self._seq += 1
        cmd = VelocityCommand(vx_mps=vx, vy_mps=vy, source=SERVICE, seq=self._seq, stamp_s=now)
        self.last_command = cmd
        self.counts["commands"] += 1
        self.bus.publish(self.topics.cmd_ref, encode(cmd))

    def _reject(self, what: str, exc: Exception | str) -> None:
        self.intake.reject(what, exc)

    def _on_pose(self, _key: str, payload: bytes) -> None:
        self.intake.pose(payload, self.pose, self.clock.now())

    def _on_path(self, _key: str, payload: bytes) -> None:
        try:
            msg = decode(payload, Path)
        except MessageError as exc:
            self._reject("path", exc)
            return
        if msg.frame != "map" or not msg.poses:
            self._reject("path", f"frame {msg.frame!r}, {len(msg.poses)} poses")
            return
        cur = self.path_msg
        if cur is not None:
            if cur.plan_id == msg.plan_id and cur.poses == msg.poses:
                return  # a re-send of the current plan
            if msg.plan_id < cur.plan_id and msg.stamp_s <= cur.stamp_s:
                self.counts["old"] += 1
                return
        try:
            pts = np.asarray(msg.poses, dtype=float)
            if self.follower is None:
                self.follower = PathFollower(pts, self.config.params)
            else:
                self.follower.set_path(pts)
        except ConfigError as exc:
            self._reject("path", exc)
            return
        self.path_msg = msg
        self.counts["paths"] += 1
        log.info("path %d: %d poses", msg.plan_id, len(msg.poses))
