"""The adapter's rules on plain values: ROS messages in, safenav messages out (no bus, no Zenoh).

:class:`AdapterCore` keeps what the rules need — the latest pose and AMCL
pose, the latest ``map→odom`` with its receive time, the latest reference's
turn rate and receive time, the filter's last mode — and turns each ROS
message into the safenav message the node publishes (None, counted in
:attr:`AdapterCore.counts`, when it has to be dropped). Times are the bus
clock's seconds. The rules themselves are described in :mod:`services.ros2_adapter.node`.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from typing import Any

from safenav.errors import MessageError
from safenav.field import DistanceField
from safenav.messages import (
    FieldMsg,
    FilterMode,
    MapMsg,
    MeasuredVelocity,
    Message,
    Path,
    Pose2D,
    VelocityCommand,
    ZoneList,
)
from safenav.ros2 import convert
from safenav.ros2.tf import Planar, compose, planar_transforms
from safenav.roster import Roster
from safenav.sources import Mount, SourceSpec, source_of
from services.ros2_adapter.config import AdapterConfig

log = logging.getLogger(__name__)

#: The ``source`` of what the adapter publishes: its service name.
SOURCE = Roster.ros2_adapter.name


class AdapterCore:
    """The adapter's state and rules (see the module docstring)."""

    def __init__(self, config: AdapterConfig) -> None:
        self.config = config
        self.counts: Counter[str] = Counter()
        self.pose: Pose2D | None = None
        self.amcl: Pose2D | None = None  # the last pose from the pose topic
        self.map_odom: tuple[float, Planar] | None = None  # (receive time s, transform)
        self.ref_wz = 0.0
        self.ref_rx_s = -math.inf
        self.filter_mode: FilterMode | None = None
        self._seq: Counter[str] = Counter()
        #: The sensors' frames in the base frame, from the static TF (frame → planar pose).
        self.mounts: dict[str, Planar] = {}

    def _next(self, what: str) -> int:
        self._seq[what] += 1
        return self._seq[what]

    # --- ROS → safenav ------------------------------------------------------------------

    def pose_from_ros(self, msg: Any, now: float) -> Pose2D | None:
        """The pose topic's pose (it becomes the latest pose and AMCL's)."""
        pose = convert.pose_from_ros(msg, seq=self._next("pose"), stamp=now)
        if pose is None:
            self.counts["rejected"] += 1
            return None
        self.pose = self.amcl = pose
        return pose

    def poses_from_tf(self, msg: Any, now: float) -> list[Pose2D]:
        """Keep ``map→odom``; each ``odom→base`` gives ``map→odom`` ∘ ``odom→base`` while the
        correction is younger than ``localization_timeout_s`` (AMCL's covariance carried)."""
        c = self.config
        out = []
        for parent, child, _t, value in planar_transforms(msg):
            if (parent, child) == (c.map_frame, c.odom_frame):
                self.map_odom = (now, value)
            elif (parent, child) == (c.odom_frame, c.base_frame):
                pose = self._pose_from_odom(value, now)
                if pose is not None:
                    out.append(pose)
        return out

    def mounts_from_tf_static(self, msg: Any) -> None:
        """Keep every static ``base_frame → sensor`` transform (a sensor's mount)."""
        for parent, child, _t, value in planar_transforms(msg):
            if parent == self.config.base_frame:
                self.mounts[child] = value

    def _mount(self, frame: str) -> Mount | None:
        f = frame.lstrip("/")
        if f in (self.config.base_frame, "base_link", "base_footprint"):
            return Mount()
        p = self.mounts.get(f)
        return None if p is None else Mount(p[0], p[1], p[2])

    def source_from_ros(self, spec: SourceSpec, msg: Any, now: float) -> Message | None:
        """A reading of the robot's own topic ``spec.ros_topic`` as the source's safenav message
        (:meth:`safenav.sources.ObstacleSource.from_ros`), stamped ``now`` (the filter ages it
        by arrival); None, counted, when its frame is not placed on the base by the static TF
        (a reading in an unknown frame is not guessed) or it does not convert."""
        header = getattr(msg, "header", None)
        mount = self._mount(header.frame_id if header is not None else "")
        if mount is None:
            self.counts[f"unplaced_frame:{spec.name}"] += 1
            return None
        try:
            return source_of(spec).from_ros(
                msg, spec, stamp_s=now, mount=mount, seq=self._next(f"source:{spec.name}")
            )
        except (ValueError, TypeError, MessageError):  # bounds, a malformed message
            self.counts["rejected"] += 1
            return None

    def _pose_from_odom(self, odom_base: Planar, now: float) -> Pose2D | None:
        if self.map_odom is None:
            return None
        rx_s, map_odom = self.map_odom
        if now - rx_s > self.config.localization_timeout_s:
            self.counts["tf_stale_localization"] += 1
            return None
        x, y, yaw = compose(map_odom, odom_base)
        cov = self.amcl.covariance if self.amcl is not None else None
        try:
            pose = Pose2D(
                x_m=x, y_m=y, yaw_rad=yaw, frame=self.config.map_frame, covariance=cov,
                seq=self._next("pose"), stamp_s=now,
            )  # fmt: skip
        except ValueError:  # pydantic's ValidationError: out of bounds
            self.counts["rejected"] += 1
            return None
        self.pose = pose
        self.counts["pose_from_tf"] += 1
        return pose

    def velocity_from_odom(self, msg: Any, now: float) -> MeasuredVelocity | None:
        """Odometry's body-frame twist rotated into the map frame with the latest yaw."""
        twist = self._in_map_frame(msg.twist, "odom_without_pose")
        if twist is None:
            return None
        vx, vy, _wz = twist
        try:
            return MeasuredVelocity(
                vx_mps=vx, vy_mps=vy, frame=self.config.map_frame, source=SOURCE,
                seq=self._next("velocity"), stamp_s=now,
            )  # fmt: skip
        except ValueError:  # beyond MAX_SPEED_MPS
            self.counts["rejected"] += 1
            return None

    def _in_map_frame(self, twist: Any, without_pose: str) -> tuple[float, float, float] | None:
        """``(ux, uy, wz)``: a Twist's linear part rotated into the map frame with the latest
        yaw; None, counted, if it is not finite or no pose is known yet."""
        parts = convert.twist_parts(twist)
        if parts is None:
            self.counts["rejected"] += 1
            return None
        if self.pose is None:
            self.counts[without_pose] += 1
            return None
        ux, uy = convert.body_to_map(parts[0], parts[1], self.pose.yaw_rad)
        return ux, uy, parts[2]

    def reference_from_ros(self, msg: Any, now: float) -> VelocityCommand | None:
        """Nav2's body-frame command as the map-frame reference (its turn rate kept)."""
        twist = self._in_map_frame(msg, "cmd_without_pose")
        if twist is None:
            return None
        ux, uy, wz = twist
        self.ref_wz, self.ref_rx_s = wz, now
        return VelocityCommand(
            vx_mps=ux, vy_mps=uy, source=SOURCE, seq=self._next("cmd"), stamp_s=now
        )

    def map_from_ros(self, msg: Any) -> MapMsg | None:
        """The OccupancyGrid as a MapMsg (None if invalid)."""
        try:
            return convert.map_from_ros(msg, seq=self._next("map"))
        except (MessageError, ValueError) as exc:
            self.counts["rejected"] += 1
            log.warning("rejected /map: %s", exc)
            return None

    def field_of(self, m: MapMsg, *, version: int, now: float, origin: str = "") -> FieldMsg | None:
        """The distance field of a map (unknown = occupied); None for a rotated origin."""
        if m.origin[2] != 0.0:
            self.counts["rejected"] += 1
            log.warning("rejected /map: origin yaw %g is not supported (must be 0)", m.origin[2])
            return None
        field = DistanceField.from_occupancy(
            convert.occupancy_grid(m), resolution=m.resolution_m, origin=(m.origin[0], m.origin[1])
        )
        self.counts["fields"] += 1
        return FieldMsg.from_data(version, field.to_bytes(), origin=origin, stamp_s=now)

    def path_from_ros(self, msg: Any) -> Path:
        """Nav2's plan (positions only); each gets the next plan id."""
        n = self._next("plan")
        return convert.path_from_ros(msg, seq=n, plan_id=n)

    def zones_from_ros(self, msg: Any) -> ZoneList | None:
        """The keep-out polygon as the one zone (None if invalid)."""
        try:
            return convert.zones_from_polygon(msg, zone_id="ros_zone", seq=self._next("zones"))
        except (MessageError, ValueError) as exc:
            self.counts["rejected"] += 1
            log.warning("rejected zone: %s", exc)
            return None

    # --- safenav → ROS ------------------------------------------------------------------

    def command_out(self, cmd: VelocityCommand, now: float) -> tuple[float, float, float]:
        """``(vx, vy, wz)`` in the body frame for ``u_safe``: rotated with the latest yaw,
        ``vy = 0`` on a non-holonomic base, the reference's turn rate while it is younger
        than ``ref_timeout_s`` and the filter is filtering, else 0."""
        yaw = self.pose.yaw_rad if self.pose is not None else 0.0
        vx, vy = convert.map_to_body(cmd.vx_mps, cmd.vy_mps, yaw)
        if not self.config.holonomic:
            vy = 0.0
        fresh = now - self.ref_rx_s <= self.config.ref_timeout_s
        wz = self.ref_wz if fresh and self.filter_mode is FilterMode.FILTERING else 0.0
        self.counts["cmd_out"] += 1
        return vx, vy, wz
