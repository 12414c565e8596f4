"""The ROS 2 adapter node: an rmw_zenoh graph on one side, the safenav bus on the other.

:class:`Ros2AdapterNode` is the adapter on a given graph; :class:`AdapterProcessNode`
opens the ROS-side Zenoh session (a client of rmw_zenohd by default) for the process,
hands its callbacks to the bus clock so all node logic runs on one thread, and
closes the session with the node.

ROS → safenav (every message converted by :mod:`safenav.ros2.convert`):

=====================  ==========================================  =========================
ROS topic (default)    type                                        safenav key
=====================  ==========================================  =========================
``/amcl_pose``         PoseWithCovarianceStamped (cov. kept),      ``Topics.pose_estimate``
                       transient local, depth 1 (AMCL's QoS)
``/tf``                TFMessage: ``map→odom`` ∘ ``odom→base_link``  ``Topics.pose_estimate``
                       between AMCL updates
``/odom``              Odometry: twist rotated into the map frame  ``Topics.velocity``
                                                                   (MeasuredVelocity)
``/cmd_vel``           Twist (TwistStamped if ``cmd_in_stamped``)  ``Topics.cmd_ref`` (map frame)
``/map``               OccupancyGrid, transient local              ``Topics.map`` (+ field)
``/plan``              nav_msgs/Path                               ``Topics.path``
``/keepout_zone``      PolygonStamped (one zone; < 3 points clear) ``Topics.zones``
=====================  ==========================================  =========================

Pose between AMCL updates (≈ 1–2 Hz): as Nav2 composes it, the latest
``map→odom`` (AMCL's correction, not older than ``localization_timeout_s``)
∘ the latest ``odom→base_link`` (odometry, ≈ 20–50 Hz); every new
``odom→base_link`` publishes that pose (with AMCL's last covariance). A
subscription with AMCL's QoS (transient local, depth 1) receives AMCL's last
pose even when the adapter starts after AMCL. ``/odom``'s twist (body frame)
is rotated into the map frame with the current map-frame yaw and published as
:class:`~safenav.messages.MeasuredVelocity`; until a pose is known it is not
forwarded.

safenav → ROS: ``Topics.cmd_safe`` → ``cmd_out`` (default ``/cmd_vel_safe``,
body frame), ``Topics.filter_status`` → ``/diagnostics`` (DiagnosticArray).

Frames: ``cmd_vel`` is rotated into the map frame with the yaw of the latest
pose, and ``cmd_safe`` back with the latest yaw (:func:`convert.body_to_map`).
Until a pose has arrived no reference is forwarded (the filter then stops on
its own). ``angular.z`` is passed through from the latest reference while it
is younger than ``ref_timeout_s`` and the filter's last status is
``filtering``, else 0; the filter only bounds the
translation. With ``holonomic: false`` the lateral component of the safe
command is dropped (a differential base cannot execute it) — the filter's
guarantee then holds only approximately.

Field: with ``field_from_map`` (default) the adapter builds the distance field
of each ``/map`` itself (:meth:`DistanceField.from_occupancy`, unknown =
occupied) and publishes it latched on ``Topics.field`` and on the
``Topics.field_query`` queryable, versions = epoch ms (a restarted adapter's
exceed its predecessor's). Turn it off when an ``edf_server`` serves the same
map. Liveliness: ``Topics.alive("ros2_adapter")`` once subscribed.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from collections.abc import Callable
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from safenav.bus import Bus
from safenav.errors import MessageError
from safenav.field import DistanceField
from safenav.messages import (
    FieldMsg,
    FilterMode,
    FilterStatus,
    MeasuredVelocity,
    Pose2D,
    VelocityCommand,
    decode,
    encode,
)
from safenav.ros2 import convert, wire
from safenav.ros2.graph import RosGraph, open_session
from safenav.ros2.tf import Planar, compose, planar_transforms
from safenav.runtime.node import NodeBase
from safenav.topics import DEFAULT_ROBOT

log = logging.getLogger(__name__)

SERVICE = "ros2_adapter"
TopicName = Annotated[str, Field(pattern=r"^/?[A-Za-z_][A-Za-z0-9_/]*$", max_length=200)]
#: A TF frame id as tf2 writes it (no leading ``/``).
FrameName = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_/]*$", max_length=200)]


class AdapterConfig(BaseModel):
    """Validated adapter settings; ``None`` for a topic disables it."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    domain_id: Annotated[int, Field(ge=0, le=232)] = 0
    distro: Literal["humble", "iron", "jazzy", "kilted"] = "jazzy"
    node_name: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")] = "safenav_adapter"
    namespace: Annotated[str, Field(pattern=r"^/([A-Za-z_][A-Za-z0-9_/]*)?$")] = "/"
    ros_connect: tuple[str, ...] = ("tcp/localhost:7447",)
    ros_mode: Literal["client", "peer"] = "client"
    cmd_in: TopicName = "/cmd_vel"
    cmd_in_stamped: bool = False
    cmd_out: TopicName = "/cmd_vel_safe"
    cmd_out_stamped: bool = False
    cmd_out_frame: str = "base_link"
    pose_topic: TopicName | None = "/amcl_pose"
    tf_topic: TopicName | None = "/tf"
    odom_topic: TopicName | None = "/odom"
    map_frame: FrameName = "map"
    odom_frame: FrameName = "odom"
    base_frame: FrameName = "base_link"
    localization_timeout_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 2.0
    map_topic: TopicName | None = "/map"
    plan_topic: TopicName | None = "/plan"
    zones_topic: TopicName | None = "/keepout_zone"
    diagnostics_topic: TopicName | None = "/diagnostics"
    holonomic: bool = True
    field_from_map: bool = True
    ref_timeout_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 0.5

    @property
    def cmd_in_type(self) -> str:
        return (
            "geometry_msgs/msg/TwistStamped" if self.cmd_in_stamped else "geometry_msgs/msg/Twist"
        )

    @property
    def cmd_out_type(self) -> str:
        return (
            "geometry_msgs/msg/TwistStamped" if self.cmd_out_stamped else "geometry_msgs/msg/Twist"
        )


class Ros2AdapterNode(NodeBase):
    """The adapter between ``graph`` (ROS 2) and ``bus`` (safenav); see the module docstring."""

    SERVICE = SERVICE

    def __init__(
        self, bus: Bus, graph: RosGraph, config: AdapterConfig, *, robot: str = DEFAULT_ROBOT
    ) -> None:
        super().__init__(bus, robot=robot)
        self.graph = graph
        self.config = config
        self.counts: Counter[str] = Counter()
        self.pose: Pose2D | None = None
        self.amcl: Pose2D | None = None  # the last pose from the pose topic
        self.map_odom: tuple[float, Planar] | None = None  # (receive time s, transform)
        self.ref_wz = 0.0
        self.ref_rx_s = -math.inf
        self.field_payload: bytes | None = None
        self.filter_mode: FilterMode | None = None
        self._seq: Counter[str] = Counter()
        self._cmd_pub: Any = None
        self._diag_pub: Any = None

    def _next(self, what: str) -> int:
        self._seq[what] += 1
        return self._seq[what]

    def on_start(self) -> None:
        """Declare the ROS entities and bus subscriptions, then the liveliness token."""
        c, g, t = self.config, self.graph, self.topics
        self._cmd_pub = g.publisher(c.cmd_out, c.cmd_out_type)
        if c.diagnostics_topic:
            self._diag_pub = g.publisher(c.diagnostics_topic, "diagnostic_msgs/msg/DiagnosticArray")
        g.subscribe(c.cmd_in, c.cmd_in_type, self.on_ros_cmd)
        if c.pose_topic:
            g.subscribe(
                c.pose_topic,
                "geometry_msgs/msg/PoseWithCovarianceStamped",
                self.on_ros_pose,
                wire.QOS_AMCL_POSE,
            )
        if c.tf_topic:
            g.subscribe(c.tf_topic, "tf2_msgs/msg/TFMessage", self.on_ros_tf)
        if c.odom_topic:
            g.subscribe(c.odom_topic, "nav_msgs/msg/Odometry", self.on_ros_odom)
        if c.map_topic:
            g.subscribe(c.map_topic, "nav_msgs/msg/OccupancyGrid", self.on_ros_map, wire.QOS_MAP)
        if c.plan_topic:
            g.subscribe(c.plan_topic, "nav_msgs/msg/Path", self.on_ros_plan)
        if c.zones_topic:
            g.subscribe(c.zones_topic, "geometry_msgs/msg/PolygonStamped", self.on_ros_zone)
        self.subscribe(t.cmd_safe, self.on_cmd_safe)
        self.subscribe(t.filter_status, self.on_status)
        if c.field_from_map:
            self.queryable(t.field_query, self._answer_field)
        self.declare_alive()
        log.info("ros2_adapter up: node %s, domain %d, %s", c.node_name, c.domain_id, c.distro)

    # --- ROS → safenav ------------------------------------------------------------------

    def on_ros_pose(self, msg: Any, _att: wire.Attachment | None) -> None:
        pose = convert.pose_from_ros(msg, seq=self._next("pose"), stamp=self.clock.now())
        if pose is None:
            self.counts["rejected"] += 1
            return
        self.pose = pose
        self.amcl = pose
        self.bus.publish(self.topics.pose_estimate, encode(pose))

    def on_ros_tf(self, msg: Any, _att: wire.Attachment | None) -> None:
        c = self.config
        for parent, child, _t, value in planar_transforms(msg):
            if (parent, child) == (c.map_frame, c.odom_frame):
                self.map_odom = (self.clock.now(), value)
            elif (parent, child) == (c.odom_frame, c.base_frame):
                self._pose_from_tf(value)

    def _pose_from_tf(self, odom_base: Planar) -> None:
        """Publish ``map→odom`` ∘ ``odom→base`` while the correction is fresh."""
        if self.map_odom is None:
            return
        rx_s, map_odom = self.map_odom
        now = self.clock.now()
        if now - rx_s > self.config.localization_timeout_s:
            self.counts["tf_stale_localization"] += 1
            return
        x, y, yaw = compose(map_odom, odom_base)
        cov = self.amcl.covariance if self.amcl is not None else None
        try:
            pose = Pose2D(
                x_m=x, y_m=y, yaw_rad=yaw, frame=self.config.map_frame, covariance=cov,
                seq=self._next("pose"), stamp_s=now,
            )  # fmt: skip
        except ValueError:  # pydantic's ValidationError: out of bounds
            self.counts["rejected"] += 1
            return
        self.pose = pose
        self.counts["pose_from_tf"] += 1
        self.bus.publish(self.topics.pose_estimate, encode(pose))

    def on_ros_odom(self, msg: Any, _att: wire.Attachment | None) -> None:
        parts = convert.twist_parts(msg.twist)
        if parts is None:
            self.counts["rejected"] += 1
            return
        if self.pose is None:
            self.counts["odom_without_pose"] += 1
            return
        vx, vy = convert.body_to_map(parts[0], parts[1], self.pose.yaw_rad)
        try:
            mv = MeasuredVelocity(
                vx_mps=vx, vy_mps=vy, frame=self.config.map_frame, source=SERVICE,
                seq=self._next("velocity"), stamp_s=self.clock.now(),
            )  # fmt: skip
        except ValueError:  # beyond MAX_SPEED_MPS
            self.counts["rejected"] += 1
            return
        self.bus.publish(self.topics.velocity, encode(mv))

    def on_ros_cmd(self, msg: Any, _att: wire.Attachment | None) -> None:
        parts = convert.twist_parts(msg)
        if parts is None:
            self.counts["rejected"] += 1
            return
        if self.pose is None:
            self.counts["cmd_without_pose"] += 1
            return
        vx, vy, wz = parts
        ux, uy = convert.body_to_map(vx, vy, self.pose.yaw_rad)
        self.ref_wz, self.ref_rx_s = wz, self.clock.now()
        cmd = VelocityCommand(
            vx_mps=ux, vy_mps=uy, source=SERVICE, seq=self._next("cmd"), stamp_s=self.clock.now()
        )
        self.bus.publish(self.topics.cmd_ref, encode(cmd))

    def on_ros_map(self, msg: Any, _att: wire.Attachment | None) -> None:
        try:
            m = convert.map_from_ros(msg, seq=self._next("map"))
        except (MessageError, ValueError) as exc:
            self.counts["rejected"] += 1
            log.warning("rejected /map: %s", exc)
            return
        self.bus.publish_latched(self.topics.map, encode(m))
        if not self.config.field_from_map:
            return
        if m.origin[2] != 0.0:
            self.counts["rejected"] += 1
            log.warning("rejected /map: origin yaw %g is not supported (must be 0)", m.origin[2])
            return
        field = DistanceField.from_occupancy(
            convert.occupancy_grid(m), resolution=m.resolution_m, origin=(m.origin[0], m.origin[1])
        )
        fmsg = FieldMsg.from_data(
            time.time_ns() // 1_000_000, field.to_bytes(), stamp_s=self.clock.now()
        )
        payload = encode(fmsg)
        self.field_payload = payload
        self.bus.publish_latched(self.topics.field, payload)
        self.counts["fields"] += 1
        log.info(
            "field v%d from /map %dx%d @ %g m", fmsg.version, m.width, m.height, m.resolution_m
        )

    def _answer_field(self, _key: str, _payload: bytes) -> bytes | None:
        return self.field_payload

    def on_ros_plan(self, msg: Any, _att: wire.Attachment | None) -> None:
        n = self._next("plan")
        self.bus.publish_latched(
            self.topics.path, encode(convert.path_from_ros(msg, seq=n, plan_id=n))
        )

    def on_ros_zone(self, msg: Any, _att: wire.Attachment | None) -> None:
        try:
            zl = convert.zones_from_polygon(msg, zone_id="ros_zone", seq=self._next("zones"))
        except (MessageError, ValueError) as exc:
            self.counts["rejected"] += 1
            log.warning("rejected zone: %s", exc)
            return
        self.bus.publish_latched(self.topics.zones, encode(zl))

    # --- safenav → ROS ------------------------------------------------------------------

    def on_cmd_safe(self, _key: str, payload: bytes) -> None:
        try:
            cmd = decode(payload, VelocityCommand)
        except MessageError:
            self.counts["rejected"] += 1
            return
        yaw = self.pose.yaw_rad if self.pose is not None else 0.0
        vx, vy = convert.map_to_body(cmd.vx_mps, cmd.vy_mps, yaw)
        if not self.config.holonomic:
            vy = 0.0
        fresh = self.clock.now() - self.ref_rx_s <= self.config.ref_timeout_s
        wz = self.ref_wz if fresh and self.filter_mode is FilterMode.FILTERING else 0.0
        c = self.config
        self._cmd_pub.publish(
            convert.twist_msg(
                vx,
                vy,
                wz,
                stamped=c.cmd_out_stamped,
                ts_ns=time.time_ns(),
                frame=c.cmd_out_frame,
                distro=c.distro,
            )
        )
        self.counts["cmd_out"] += 1

    def on_status(self, _key: str, payload: bytes) -> None:
        try:
            st = decode(payload, FilterStatus)
        except MessageError:
            self.counts["rejected"] += 1
            return
        self.filter_mode = st.mode
        if self._diag_pub is None:
            return
        name = f"safenav/{self.topics.robot}/safety_filter"
        self._diag_pub.publish(
            convert.diagnostics(st, ts_ns=time.time_ns(), name=name, distro=self.config.distro)
        )


class AdapterProcessNode:
    """The adapter plus the ROS-side session it owns."""

    def __init__(self, bus: Bus, config: AdapterConfig, *, robot: str) -> None:
        clock = bus.clock

        def dispatch(fn: Callable[[], None]) -> None:
            clock.call_later(0.0, fn)

        session = open_session(config.ros_connect, mode=config.ros_mode)
        self.graph = RosGraph(
            session, config.node_name, namespace=config.namespace, domain_id=config.domain_id,
            distro=config.distro, dispatch=dispatch,
        )  # fmt: skip
        self.node = Ros2AdapterNode(bus, self.graph, config, robot=robot)

    def start(self) -> None:
        self.node.start()

    def close(self) -> None:
        self.node.close()
        self.graph.close()
