"""The adapter's ROS → safenav mapping, on the memory bus with a recording stand-in graph.

Wire-level behaviour (keys, tokens, attachments) is tested with a stand-in ROS node
in test_standin.py.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from safenav.bus.memory import MemoryNetwork
from safenav.messages import MeasuredVelocity, Pose2D, VelocityCommand, decode, encode
from safenav.ros2 import channels, convert, wire
from safenav.topics import Topics
from services.ros2_adapter.node import AdapterConfig, Ros2AdapterNode


class _Pub:
    def publish(self, msg: Any) -> None:
        del msg


class StandinGraph:
    """Records the adapter's subscriptions (callback, QoS) instead of opening a session."""

    def __init__(self) -> None:
        self.subs: dict[str, tuple[str, Callable[[Any, Any], None], wire.Qos]] = {}

    def publisher(self, topic: str, ros_type: str, qos: wire.Qos = wire.QOS_DEFAULT_10) -> _Pub:
        del topic, ros_type, qos
        return _Pub()

    def subscribe(
        self,
        topic: str,
        ros_type: str,
        callback: Callable[[Any, Any], None],
        qos: wire.Qos = wire.QOS_DEFAULT_10,
    ) -> str:
        self.subs[topic] = (ros_type, callback, qos)
        return topic

    def deliver(self, topic: str, msg: Any) -> None:
        self.subs[topic][1](msg, None)


def _tf(parent: str, child: str, x: float, y: float, yaw: float) -> Any:
    ts = wire.typestore("jazzy").types
    tr = ts["geometry_msgs/msg/TransformStamped"](
        header=convert.header(0, parent),
        child_frame_id=child,
        transform=ts["geometry_msgs/msg/Transform"](
            translation=ts["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0),
            rotation=convert.quaternion(yaw, "jazzy"),
        ),
    )
    return ts["tf2_msgs/msg/TFMessage"](transforms=[tr])


def _odom(vx: float, wz: float) -> Any:
    ts = wire.typestore("jazzy").types
    v3 = ts["geometry_msgs/msg/Vector3"]
    return ts["nav_msgs/msg/Odometry"](
        header=convert.header(0, "odom"),
        child_frame_id="base_link",
        pose=ts["geometry_msgs/msg/PoseWithCovariance"](
            pose=convert.pose_msg(0.0, 0.0, 0.0, "jazzy"), covariance=np.zeros(36)
        ),
        twist=ts["geometry_msgs/msg/TwistWithCovariance"](
            twist=ts["geometry_msgs/msg/Twist"](
                linear=v3(x=vx, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=wz)
            ),
            covariance=np.zeros(36),
        ),
    )


@pytest.fixture
def setup() -> tuple[Ros2AdapterNode, StandinGraph, list[Pose2D], list[MeasuredVelocity], Any]:
    net = MemoryNetwork()
    bus = net.bus("adapter")
    graph = StandinGraph()
    node = Ros2AdapterNode(bus, graph, AdapterConfig(), robot="r1")  # type: ignore[arg-type]
    node.start()
    t = Topics("r1")
    poses: list[Pose2D] = []
    vels: list[MeasuredVelocity] = []
    obs = net.bus("observer")
    obs.subscribe(t.pose_estimate, lambda _k, p: poses.append(decode(p, Pose2D)))
    obs.subscribe(t.velocity, lambda _k, p: vels.append(decode(p, MeasuredVelocity)))
    return node, graph, poses, vels, net.clock


def test_amcl_pose_is_subscribed_with_amcls_qos(setup: Any) -> None:
    _node, graph, *_ = setup
    ros_type, _cb, qos = graph.subs["/amcl_pose"]
    assert ros_type == "geometry_msgs/msg/PoseWithCovarianceStamped"
    assert qos.transient_local
    assert qos.depth == 1
    assert qos.to_keyexpr() == ":1:,1:,:,:,,"  # what AMCL's publisher token carries
    assert graph.subs["/tf"][0] == "tf2_msgs/msg/TFMessage"
    assert graph.subs["/odom"][0] == "nav_msgs/msg/Odometry"


def test_tf_gives_the_pose_between_amcl_updates_and_odom_the_map_frame_velocity(
    setup: Any,
) -> None:
    _node, graph, poses, vels, clock = setup
    graph.deliver("/odom", _odom(0.2, 0.0))
    clock.advance(0.01)
    assert vels == []  # no pose yet: no frame to rotate into
    amcl = channels.to_ros(Pose2D(x_m=5.0, y_m=1.0, yaw_rad=math.pi / 2))[0][1]
    graph.deliver("/amcl_pose", amcl)
    # AMCL's correction: odom is shifted by (4, 1) and turned by 90°
    graph.deliver("/tf", _tf("map", "odom", 4.0, 1.0, math.pi / 2))
    graph.deliver("/tf", _tf("odom", "base_link", 0.5, -0.3, 0.2))  # odometry moved on
    clock.advance(0.01)
    assert len(poses) == 2
    last = poses[-1]
    # map→odom ∘ odom→base_link: (4, 1) + R(90°)(0.5, −0.3) = (4.3, 1.5), yaw 90° + 0.2
    assert (last.x_m, last.y_m) == pytest.approx((4.3, 1.5))
    assert last.yaw_rad == pytest.approx(math.pi / 2 + 0.2)
    assert last.covariance == poses[0].covariance  # AMCL's uncertainty carried along
    graph.deliver("/odom", _odom(0.2, 0.1))  # body frame: 0.2 m/s forward
    clock.advance(0.01)
    v = vels[-1]
    yaw = math.pi / 2 + 0.2
    assert (v.vx_mps, v.vy_mps) == pytest.approx((0.2 * math.cos(yaw), 0.2 * math.sin(yaw)))
    assert v.frame == "map"
    assert v.source == "ros2_adapter"


def test_an_old_correction_is_not_composed(setup: Any) -> None:
    node, graph, poses, _vels, clock = setup
    graph.deliver("/tf", _tf("map", "odom", 4.0, 1.0, 0.0))
    clock.advance(2.5)  # > localization_timeout_s
    graph.deliver("/tf", _tf("odom", "base_link", 0.5, 0.0, 0.0))
    clock.advance(0.01)
    assert poses == []
    assert node.counts["tf_stale_localization"] == 1


class _Recording(_Pub):
    def __init__(self) -> None:
        self.sent: list[Any] = []

    def publish(self, msg: Any) -> None:
        self.sent.append(msg)


def test_the_adapter_brakes_the_base_at_a_commands_deadline_and_drops_a_late_one() -> None:
    net = MemoryNetwork()
    graph = StandinGraph()
    out = _Recording()
    graph.publisher = lambda *_a, **_k: out  # type: ignore[method-assign]
    node = Ros2AdapterNode(net.bus("adapter"), graph, AdapterConfig(), robot="r1")  # type: ignore[arg-type]
    node.start()
    filt = net.bus("filter")
    t, clock = Topics("r1"), net.clock

    def send(vx: float, *, stamp: float, seq: int) -> None:
        cmd = VelocityCommand(
            vx_mps=vx, vy_mps=0.0, seq=seq, stamp_s=stamp, start_by_s=stamp + 0.02,
            deadline_s=stamp + 0.15,
        )  # fmt: skip
        filt.publish(t.cmd_safe, encode(cmd))
        clock.advance(0.0)

    send(0.4, stamp=clock.now(), seq=1)
    assert [m.linear.x for m in out.sent] == [pytest.approx(0.4)]
    clock.advance(0.1)
    send(0.3, stamp=clock.now(), seq=2)  # a newer one before the deadline: no brake yet
    clock.advance(0.1)
    assert [round(m.linear.x, 6) for m in out.sent] == [0.4, 0.3]
    clock.advance(0.1)  # 0.15 s after the second: the base is told to brake
    assert [round(m.linear.x, 6) for m in out.sent] == [0.4, 0.3, 0.0]
    assert node.counts["deadline"] == 1
    send(0.5, stamp=clock.now() - 0.1, seq=3)  # stamped 0.1 s ago: later than its start_by
    clock.advance(0.5)
    assert [round(m.linear.x, 6) for m in out.sent] == [0.4, 0.3, 0.0]
    assert node.counts["late"] == 1
    node.close()
