"""Recording to MCAP and replaying a ROS 2 bag through the filter."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from rosbags.rosbag2 import StoragePlugin, Writer

from robot.safety_filter.config import FilterConfig
from safenav.bus.memory import MemoryNetwork
from safenav.maps import load_map_yaml
from safenav.messages import FilterMode, FilterStatus, Pose2D, VelocityCommand, encode
from safenav.ros2 import channels, convert, record, wire
from safenav.topics import Topics
from sim import replay

MAP = Path(__file__).parents[2] / "data" / "turtlebot3_map" / "map.yaml"


def test_recorded_run_reads_back_with_ros2_schemas(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    rec = record.McapRecorder(out)
    t = Topics("r1")
    for i in range(5):
        rec.write(
            t.pose_estimate,
            encode(Pose2D(x_m=1.0 + i, y_m=2.0, yaw_rad=0.5, seq=i + 1, stamp_s=10.0 + i)),
        )
    for i in range(3):
        rec.write(
            t.cmd_safe,
            encode(VelocityCommand(vx_mps=0.2, vy_mps=-0.1, seq=i + 1, stamp_s=10.0 + i)),
        )
    rec.write(t.filter_status, encode(FilterStatus(mode=FilterMode.FILTERING, h_m=0.4)))
    rec.write(t.pose_estimate, b"not msgpack")
    rec.close()
    counts: dict[str, int] = {}
    schemas: dict[str, str] = {}
    first_pose: bytes | None = None
    with out.open("rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            schemas[channel.topic] = schema.name
            assert schema.encoding == "ros2msg"
            assert channel.message_encoding == "cdr"
            if channel.topic == "/" + t.pose_estimate and first_pose is None:
                first_pose = message.data
    # each message's ROS form, and the views it feeds: u_safe's arrow from the last estimate,
    # the status as numbers (no ε or γ reported: no disc, no footprint)
    assert counts == {
        "/" + t.pose_estimate: 5,
        "/" + t.cmd_safe: 3,
        f"/{t.cmd_safe}/arrow": 3,
        "/" + t.filter_status: 1,
        f"/{t.filter_status}/state": 1,
    }
    assert schemas["/" + t.pose_estimate] == "geometry_msgs/msg/PoseWithCovarianceStamped"
    assert schemas[f"/{t.filter_status}/state"] == "safenav_msgs/msg/FilterState"
    assert rec.counts["undecodable"] == 1
    assert first_pose is not None
    msg = wire.deserialize(first_pose, "geometry_msgs/msg/PoseWithCovarianceStamped")
    assert msg is not None
    assert (msg.pose.pose.position.x, msg.pose.pose.position.y) == (1.0, 2.0)
    assert convert.pose_from_ros(msg, seq=0) is not None
    assert msg.header.stamp.sec == 10


def test_recorder_node_records_bus_traffic(tmp_path: Path) -> None:
    bus = MemoryNetwork().bus("recorder")
    node = record.RecorderNode(bus, record.McapRecorder(tmp_path / "r.mcap"), robot="r1")
    node.start()
    bus.publish(Topics("r1").cmd_ref, encode(VelocityCommand(vx_mps=0.1, vy_mps=0.0)))
    bus.clock.advance(0.1)
    node.close()
    assert node.recorder.counts["written"] == 1


def write_bag(path: Path, storage: StoragePlugin) -> None:
    """A Nav2-like recording on the TurtleBot3 map: the robot drives at 0.3 m/s at an obstacle."""
    ts = wire.typestore("jazzy")
    occ = load_map_yaml(MAP)
    with Writer(path, version=9, storage_plugin=storage) as w:
        c_map = w.add_connection("/map", "nav_msgs/msg/OccupancyGrid", typestore=ts)
        c_pose = w.add_connection(
            "/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", typestore=ts
        )
        c_cmd = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=ts)
        t0 = 1_700_000_000_000_000_000
        cells = np.where(occ.grid, 100, 0).astype(np.int8).ravel()
        info = ts.types["nav_msgs/msg/MapMetaData"](
            map_load_time=convert.header(t0, "").stamp, resolution=occ.resolution_m,
            width=occ.grid.shape[1], height=occ.grid.shape[0],
            origin=channels._pose(occ.origin_xy_m[0], occ.origin_xy_m[1], 0.0, "jazzy"),
        )  # fmt: skip
        grid = ts.types["nav_msgs/msg/OccupancyGrid"](
            header=convert.header(t0, "map"), info=info, data=cells
        )
        w.write(c_map, t0, wire.serialize(grid, "nav_msgs/msg/OccupancyGrid"))
        x, y, yaw = 0.6, 0.0, math.pi  # heading -x, towards the pillar near (-0.5, 0)
        for k in range(60):
            t = t0 + k * 100_000_000
            pose = channels.to_ros(Pose2D(x_m=x, y_m=y, yaw_rad=yaw, stamp_s=t * 1e-9))[0][1]
            w.write(c_pose, t, wire.serialize(pose, "geometry_msgs/msg/PoseWithCovarianceStamped"))
            w.write(
                c_cmd,
                t + 10_000_000,
                wire.serialize(convert.twist_msg(0.3, 0.0, 0.0), "geometry_msgs/msg/Twist"),
            )
            x -= (
                0.3 * 0.1 * 0.5
            )  # the recorded robot slows (half speed), as a real one behind a filter would not


def test_replay_reports_where_and_how_much_the_filter_changed_commands(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    write_bag(bag, StoragePlugin.MCAP)
    doc = replay.run(
        bag, tmp_path / "out", replay.ReplayOptions(filter=FilterConfig(v_max_mps=0.5))
    )
    assert doc["counts"]["commands"] == 60
    assert doc["counts"]["filtered"] == 60
    assert doc["map"].startswith("/map")
    assert doc["changed"], "driving at an obstacle must make the filter intervene"
    assert 0.0 < doc["max_change_mps"] <= 0.3 + 0.5 + 1e-9  # ‖u_ref‖ + v_max bounds any change
    near = [c for c in doc["changed"] if c["x_m"] < 0.3]
    assert near, "interventions happen close to the obstacle"
    assert (tmp_path / "out" / "replay.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "out" / "replay.json").read_text())["counts"] == doc["counts"]


def test_replay_reads_sqlite3_bags_and_a_given_map(tmp_path: Path) -> None:
    bag = tmp_path / "bag3"
    write_bag(bag, StoragePlugin.SQLITE3)
    rep, _occ = replay.replay(bag, replay.ReplayOptions(map_yaml=MAP))
    assert len(rep.t_s) == 60
    assert rep.map_source == str(MAP)
