"""The ROS 2 adapter node: an rmw_zenoh graph on one side, the safenav bus on the other.

:class:`Ros2AdapterNode` is the adapter on a given graph (its rules, on plain values, are
:class:`services.ros2_adapter.core.AdapterCore`); :class:`AdapterProcessNode` opens the
ROS-side Zenoh session (a client of rmw_zenohd by default) for the process, hands its
callbacks to the bus clock so all node logic runs on one thread, and closes the session
with the node.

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
each ``sources[i]``    LaserScan, PointCloud2, nav2_msgs/Costmap,  ``Topics.scan``, ``cloud``,
``.ros_topic``         OccupancyGrid (its kind's), placed on the   ``costmap``,
                       base by ``/tf_static``                      ``occupancy_grid``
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
body frame) within each command's window: one that arrives after its
``start_by_s`` is dropped, and at its ``deadline_s`` (unless a newer one came)
a zero twist goes out — the adapter is the executor the filter's horizon
relies on (set the base's own cmd_vel timeout no longer than the horizon:
docs/nav2.md); ``Topics.filter_status`` → ``/diagnostics`` (DiagnosticArray).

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
``Topics.field_query`` queryable, with this run's origin and versions from
the host's monotonic ms (:mod:`safenav.versions`). Turn it off when an
``edf_server`` serves the same map. Liveliness: ``Topics.alive("ros2_adapter")`` once subscribed.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable
from typing import Any

from safenav import versions
from safenav.bus import Bus
from safenav.clock import wall_time_ns
from safenav.errors import MessageError
from safenav.messages import FilterStatus, VelocityCommand, decode, encode
from safenav.ros2 import channels, convert, wire
from safenav.ros2.graph import RosGraph, open_session
from safenav.runtime.node import NodeBase
from safenav.sources import KINDS, SourceSpec
from safenav.topics import DEFAULT_ROBOT, Topics
from services.ros2_adapter.config import AdapterConfig
from services.ros2_adapter.core import SOURCE, AdapterCore

log = logging.getLogger(__name__)

SERVICE = SOURCE


class Ros2AdapterNode(NodeBase):
    """The adapter between ``graph`` (ROS 2) and ``bus`` (safenav); see the module docstring."""

    SERVICE = SERVICE

    def __init__(
        self, bus: Bus, graph: RosGraph, config: AdapterConfig, *, robot: str = DEFAULT_ROBOT
    ) -> None:
        super().__init__(bus, robot=robot)
        self.graph = graph
        self.config = config
        self.core = AdapterCore(config)
        self.field_payload: bytes | None = None
        #: This run's name on the fields it makes from /map, and their next version.
        self.field_origin = versions.new_origin()
        self._field_version = versions.first_version(self.clock.now())
        self._cmd_pub: Any = None
        self._diag_pub: Any = None

    @property
    def counts(self) -> Counter[str]:
        """What was dropped or made, by reason (the core's counts)."""
        return self.core.counts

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
        if c.sources:
            channels.typestore(c.distro)  # nav2_msgs (a Costmap) is in no distribution's store
            if c.tf_static_topic:
                g.subscribe(c.tf_static_topic, "tf2_msgs/msg/TFMessage", self.on_ros_tf_static,
                            wire.QOS_MAP)  # fmt: skip
        for spec in c.sources:
            assert spec.ros_topic is not None  # the config requires it
            g.subscribe(spec.ros_topic, KINDS[spec.kind].ROS_TYPES[0], self._on_source(spec))
        self.subscribe(t.cmd_safe, self.on_cmd_safe)
        self.subscribe(t.filter_status, self.on_status)
        if c.field_from_map:
            self.queryable(t.field_query, self._answer_field)
        self.declare_alive()
        log.info("ros2_adapter up: node %s, domain %d, %s", c.node_name, c.domain_id, c.distro)

    # --- ROS → safenav ------------------------------------------------------------------

    def on_ros_pose(self, msg: Any, _att: wire.Attachment | None) -> None:
        pose = self.core.pose_from_ros(msg, self.clock.now())
        if pose is not None:
            self.bus.publish(self.topics.pose_estimate, encode(pose))

    def on_ros_tf(self, msg: Any, _att: wire.Attachment | None) -> None:
        for pose in self.core.poses_from_tf(msg, self.clock.now()):
            self.bus.publish(self.topics.pose_estimate, encode(pose))

    def on_ros_tf_static(self, msg: Any, _att: wire.Attachment | None) -> None:
        self.core.mounts_from_tf_static(msg)

    def _on_source(self, spec: SourceSpec) -> Callable[[Any, wire.Attachment | None], None]:
        """The callback of one source's ROS topic: its safenav message on its kind's topic."""
        key = getattr(self.topics, Topics.carrying(KINDS[spec.kind].MESSAGE).name)

        def on_reading(msg: Any, _att: wire.Attachment | None) -> None:
            out = self.core.source_from_ros(spec, msg, self.clock.now())
            if out is not None:
                self.bus.publish(key, encode(out))
                self.counts[f"source:{spec.name}"] += 1

        return on_reading

    def on_ros_odom(self, msg: Any, _att: wire.Attachment | None) -> None:
        mv = self.core.velocity_from_odom(msg, self.clock.now())
        if mv is not None:
            self.bus.publish(self.topics.velocity, encode(mv))

    def on_ros_cmd(self, msg: Any, _att: wire.Attachment | None) -> None:
        cmd = self.core.reference_from_ros(msg, self.clock.now())
        if cmd is not None:
            self.bus.publish(self.topics.cmd_ref, encode(cmd))

    def on_ros_map(self, msg: Any, _att: wire.Attachment | None) -> None:
        m = self.core.map_from_ros(msg)
        if m is None:
            return
        self.bus.publish_latched(self.topics.map, encode(m))
        if not self.config.field_from_map:
            return
        # monotonic-ms first version and this run's origin (safenav.versions)
        self._field_version += 1
        fmsg = self.core.field_of(
            m, version=self._field_version, origin=self.field_origin, now=self.clock.now()
        )
        if fmsg is None:
            return
        payload = encode(fmsg)
        self.field_payload = payload
        self.bus.publish_latched(self.topics.field, payload)
        log.info(
            "field v%d from /map %dx%d @ %g m", fmsg.version, m.width, m.height, m.resolution_m
        )

    def _answer_field(self, _key: str, _payload: bytes) -> bytes | None:
        return self.field_payload

    def on_ros_plan(self, msg: Any, _att: wire.Attachment | None) -> None:
        self.bus.publish_latched(self.topics.path, encode(self.core.path_from_ros(msg)))

    def on_ros_zone(self, msg: Any, _att: wire.Attachment | None) -> None:
        zl = self.core.zones_from_ros(msg)
        if zl is None:
            return
        self.bus.publish_latched(self.topics.zones, encode(zl))

    # --- safenav → ROS ------------------------------------------------------------------

    def on_cmd_safe(self, _key: str, payload: bytes) -> None:
        """Forward u_safe to the base within its window (the executor's rule (D),
        docs/robust_constraint.md § 5c): a command that arrives after its ``start_by_s`` is
        dropped (the previous one runs out); at its deadline, unless a newer one came,
        a zero command goes out, whatever the base's own cmd_vel timeout is."""
        try:
            cmd = decode(payload, VelocityCommand)
        except MessageError:
            self.counts["rejected"] += 1
            return
        now = self.clock.now()
        start_by, deadline = cmd.window(now)
        if now > start_by:
            self.counts["late"] += 1
            return
        self._publish_twist(*self.core.command_out(cmd, now))
        if math.isfinite(deadline):
            self.later("deadline", max(0.0, deadline - now), self._at_deadline)
        else:
            self.cancel("deadline")

    def _at_deadline(self) -> None:
        """The last u_safe's deadline passed with no newer one: the base brakes."""
        if self._closed:
            return
        self.counts["deadline"] += 1
        self._publish_twist(0.0, 0.0, 0.0)

    def _publish_twist(self, vx: float, vy: float, wz: float) -> None:
        c = self.config
        self._cmd_pub.publish(
            convert.twist_msg(
                vx,
                vy,
                wz,
                stamped=c.cmd_out_stamped,
                ts_ns=wall_time_ns(),
                frame=c.cmd_out_frame,
                distro=c.distro,
            )
        )

    def on_status(self, _key: str, payload: bytes) -> None:
        try:
            st = decode(payload, FilterStatus)
        except MessageError:
            self.counts["rejected"] += 1
            return
        self.core.filter_mode = st.mode
        if self._diag_pub is None:
            return
        name = f"safenav/{self.topics.robot}/safety_filter"
        self._diag_pub.publish(
            convert.diagnostics(st, ts_ns=wall_time_ns(), name=name, distro=self.config.distro)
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
