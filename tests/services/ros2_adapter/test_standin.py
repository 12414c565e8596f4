"""A stand-in ROS 2 node (plain Zenoh client speaking rmw_zenoh's format) drives the real stack.

Processes: a Zenoh router (standing in for rmw_zenohd), the safety filter and the
ROS 2 adapter (field built from /map), on free loopback ports; all stopped at the end.
As AMCL does, the stand-in publishes ``/amcl_pose`` once (transient local, depth 1)
*before* the adapter starts, then only ``/tf`` (``map→odom``, ``odom→base_link``)
and ``/odom``: the adapter must get the late pose, compose the pose from TF and
publish the odometry twist in the map frame as MeasuredVelocity.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from safenav.bus.zenoh_bus import ZenohBus, ZenohBusConfig
from safenav.messages import MeasuredVelocity, Pose2D, decode
from safenav.procs import ProcessGroup, free_port, wait_port
from safenav.ros2 import channels, convert, wire
from safenav.ros2.graph import RosGraph, open_session
from safenav.topics import Topics

pytestmark = pytest.mark.timeout(90)


def _grid(ts: Any) -> Any:
    """A 4 m × 4 m room (0.05 m cells) with a wall at x ≥ 2.0 m."""
    n = 80
    cells = np.zeros((n, n), dtype=np.int8)
    cells[:, 40:] = 100
    cells[0, :] = cells[-1, :] = cells[:, 0] = 100
    info = ts.types["nav_msgs/msg/MapMetaData"](
        map_load_time=convert.header(0, "").stamp, resolution=0.05, width=n, height=n,
        origin=convert.pose_msg(0.0, 0.0, 0.0, "jazzy"),
    )  # fmt: skip
    return ts.types["nav_msgs/msg/OccupancyGrid"](
        header=convert.header(0, "map"), info=info, data=cells.ravel()
    )


def _tf(ts: Any, parent: str, child: str, p: tuple[float, float, float]) -> Any:
    tr = ts.types["geometry_msgs/msg/TransformStamped"](
        header=convert.header(time.time_ns(), parent),
        child_frame_id=child,
        transform=ts.types["geometry_msgs/msg/Transform"](
            translation=ts.types["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=0.0),
            rotation=convert.quaternion(p[2], "jazzy"),
        ),
    )
    return ts.types["tf2_msgs/msg/TFMessage"](transforms=[tr])


def _odom(ts: Any, vx: float) -> Any:
    v3 = ts.types["geometry_msgs/msg/Vector3"]
    return ts.types["nav_msgs/msg/Odometry"](
        header=convert.header(time.time_ns(), "odom"),
        child_frame_id="base_link",
        pose=ts.types["geometry_msgs/msg/PoseWithCovariance"](
            pose=convert.pose_msg(0.0, -0.6, -math.pi / 2, "jazzy"), covariance=np.zeros(36)
        ),
        twist=ts.types["geometry_msgs/msg/TwistWithCovariance"](
            twist=ts.types["geometry_msgs/msg/Twist"](
                linear=v3(x=vx, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=0.0)
            ),
            covariance=np.zeros(36),
        ),
    )


def test_standin_ros_node_drives_the_stack_through_the_adapter(tmp_path: Path) -> None:
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    bus = ["--mode", "client", "--connect", ep, "--log-level", "WARNING"]
    with ProcessGroup(tmp_path / "logs") as group:
        group.start("router", "safenav.router", ["--listen", ep, "--log-level", "WARNING"])
        wait_port(port, 30.0)  # not a fixed sleep: a loaded machine starts it later
        group.start(
            "safety_filter", "robot.safety_filter", [*bus, "--rate", "20", "--pose-timeout", "1.0"]
        )
        ros = RosGraph(open_session((ep,)), "nav2_standin")
        ts = wire.typestore("jazzy")
        # AMCL: one pose, latched, before the adapter exists (x̂ = (1.6, 2.0), facing +x)
        amcl_pub = ros.publisher(
            "/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", wire.QOS_AMCL_POSE
        )
        cov = (0.0123, 0.0, 0.0, 0.0, 0.0123, 0.0, 0.0, 0.0, 0.01)
        amcl_pub.publish(
            channels.to_ros(Pose2D(x_m=1.6, y_m=2.0, yaw_rad=0.0, covariance=cov))[0][1]
        )
        map_pub = ros.publisher("/map", "nav_msgs/msg/OccupancyGrid", wire.QOS_MAP)
        map_pub.publish(_grid(ts))  # before the adapter may be up: transient local must deliver it
        group.start("ros2_adapter", "services.ros2_adapter", [*bus, "--ros-connect", ep])
        safenav_bus = ZenohBus.open(ZenohBusConfig(mode="client", connect=(ep,)))
        topics = Topics("r1")
        bus_poses: list[Pose2D] = []
        bus_vels: list[MeasuredVelocity] = []
        safenav_bus.subscribe(
            topics.pose_estimate, lambda _k, p: bus_poses.append(decode(p, Pose2D))
        )
        safenav_bus.subscribe(
            topics.velocity, lambda _k, p: bus_vels.append(decode(p, MeasuredVelocity))
        )
        got: list[tuple[Any, wire.Attachment | None]] = []
        diags: list[Any] = []
        ros.subscribe("/cmd_vel_safe", "geometry_msgs/msg/Twist", lambda m, a: got.append((m, a)))
        ros.subscribe(
            "/diagnostics",
            "diagnostic_msgs/msg/DiagnosticArray",
            lambda m, a: diags.append(m),  # noqa: ARG005
        )
        tf_pub = ros.publisher("/tf", "tf2_msgs/msg/TFMessage")
        odom_pub = ros.publisher("/odom", "nav_msgs/msg/Odometry")
        cmd_pub = ros.publisher("/cmd_vel", "geometry_msgs/msg/Twist")
        try:
            deadline = time.monotonic() + 45.0
            tokens: list[str] = []
            while time.monotonic() < deadline:
                # map→odom = (1.0, 2.0, 90°), odom→base_link = (0, −0.6, −90°):
                # the robot at (1.6, 2.0) facing +x, 0.4 m from the wall; drive at it at 0.5 m/s.
                tf_pub.publish(_tf(ts, "map", "odom", (1.0, 2.0, math.pi / 2)))
                tf_pub.publish(_tf(ts, "odom", "base_link", (0.0, -0.6, -math.pi / 2)))
                odom_pub.publish(_odom(ts, 0.2))
                cmd_pub.publish(convert.twist_msg(0.5, 0.0, 0.3))
                time.sleep(0.05)
                if (
                    len(got) > 20
                    and diags
                    and diags[-1].status[0].message == "filtering"
                    and bus_vels
                ):
                    break
                assert not group.dead(), [c.log_path.read_text()[-2000:] for c in group.dead()]
            replies = ros.session.liveliness().get("@ros2_lv/0/**", timeout=2.0)
            tokens = [str(r.ok.key_expr) for r in replies if r.ok is not None]
        finally:
            ros.close()
            safenav_bus.close()
        logs = {c.name: c.log_path for c in group.children}
    # the latched AMCL pose reached the adapter although it started later
    assert any(p.covariance is not None and p.covariance[0] == 0.0123 for p in bus_poses)
    # the TF-composed pose: (1.0, 2.0) + R(90°)(0, −0.6) = (1.6, 2.0), yaw 0
    assert bus_poses[-1].x_m == pytest.approx(1.6)
    assert bus_poses[-1].y_m == pytest.approx(2.0)
    assert bus_poses[-1].yaw_rad == pytest.approx(0.0, abs=1e-9)
    # /odom's 0.2 m/s forward, rotated with yaw 0 into the map frame
    assert bus_vels, f"no MeasuredVelocity; adapter log: {logs['ros2_adapter'].read_text()[-2000:]}"
    assert (bus_vels[-1].vx_mps, bus_vels[-1].vy_mps) == pytest.approx((0.2, 0.0), abs=1e-9)
    assert bus_vels[-1].frame == "map"
    assert diags, f"no /diagnostics; adapter log: {logs['ros2_adapter'].read_text()[-2000:]}"
    assert diags[-1].status[0].message == "filtering"
    msg, att = got[-1]
    assert att is not None and att.sequence_number > 0  # rmw_zenoh would drop it otherwise  # noqa: PT018
    # h = 0.4 - 0.29 = 0.11 m < ε = 0.25 m: the robust filter must slow (or stop) the approach.
    assert msg.linear.x < 0.5 - 1e-3
    assert math.isfinite(msg.angular.z)
    parsed = [wire.parse_token(k) for k in tokens]
    adapter = [p for p in parsed if p is not None and p.node == "safenav_adapter"]
    kinds = {(p.kind, p.topic) for p in adapter}
    assert ("NN", None) in kinds
    assert ("MS", "/cmd_vel") in kinds
    assert ("MP", "/cmd_vel_safe") in kinds
    assert ("MS", "/map") in kinds
    assert ("MS", "/tf") in kinds
    assert ("MS", "/odom") in kinds
    ms_amcl = next(p for p in adapter if p.topic == "/amcl_pose")
    assert ms_amcl.qos == ":1:,1:,:,:,,"  # transient local, depth 1: AMCL's QoS
    ms_map = next(p for p in adapter if p.topic == "/map")
    assert ms_map.qos == ":1:,1:,:,:,,"
    assert ms_map.type_hash == wire.type_hash("nav_msgs/msg/OccupancyGrid")
