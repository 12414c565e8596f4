"""The MCAP recorder: what it writes reads back with ROS 2 schemas; its node records the bus."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from safenav.bus.memory import MemoryNetwork
from safenav.field import DistanceField
from safenav.messages import FieldMsg, FilterMode, FilterStatus, Pose2D, VelocityCommand, encode
from safenav.ros2 import channels, convert, wire
from safenav.topics import Topics
from services.recorder.__main__ import main
from services.recorder.core import McapRecorder
from services.recorder.node import RecorderNode


def test_recorded_run_reads_back_with_ros2_schemas(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    rec = McapRecorder(out)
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
    with out.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    for c in summary.channels.values():
        assert c.metadata["offered_qos_profiles"] == channels.qos_profile(
            c.topic == f"/{t.filter_status}/config"
        )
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
    node = RecorderNode(bus, McapRecorder(tmp_path / "r.mcap"), robot="r1")
    node.start()
    bus.publish(Topics("r1").cmd_ref, encode(VelocityCommand(vx_mps=0.1, vy_mps=0.0)))
    bus.clock.advance(0.1)
    node.close()
    assert node.recorder.counts["written"] == 1


def test_a_distance_field_is_written_as_its_grids_and_a_bad_one_counted(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path / "f.mcap")
    t = Topics("r1")
    g = np.zeros((40, 60), dtype=bool)
    g[:2, :] = True
    field = DistanceField.from_occupancy(g, resolution=0.05, origin=(0.0, 0.0))
    assert rec.write(t.field, encode(FieldMsg.from_data(1, field.to_bytes()))) == 3
    assert rec.write(t.field, encode(FieldMsg.from_data(2, b"\x00" * 8))) == 0
    rec.close()
    assert rec.counts["written"] == 3  # the field in use and the map as grids, its data
    assert rec.scene.failed == {"FieldMsg": 1}
    with (tmp_path / "f.mcap").open("rb") as fh:
        reader = make_reader(fh)
        topics = {c.topic for _s, c, _m in reader.iter_messages()}
        summary = reader.get_summary()
    assert topics == {f"/{t.field}/grid", channels.MAP_TOPIC, f"/{t.field}"}
    assert summary is not None
    qos = {c.topic: c.metadata["offered_qos_profiles"] for c in summary.channels.values()}
    assert qos[channels.MAP_TOPIC] == channels.QOS_LATCHED  # /map: transient local, depth 1
    assert "durability: transient_local" in qos[channels.MAP_TOPIC]


def test_an_unknown_distro_is_refused_before_the_bus_opens(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--out", str(tmp_path / "x.mcap"), "--distro", "rolling"]) == 2
    assert "distro" in capsys.readouterr().err
    assert not (tmp_path / "x.mcap").exists()
