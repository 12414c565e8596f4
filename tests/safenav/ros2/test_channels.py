"""What a bus sample becomes on a recorded channel: the topic, the schema, the CDR, the stamp."""

from __future__ import annotations

from safenav.messages import FieldMsg, Pose2D, Zone, ZoneList
from safenav.ros2 import channels, wire
from safenav.topics import Topics

T = Topics("r1")


def test_a_pose_becomes_one_stamped_sample_on_its_keys_channel() -> None:
    msg = Pose2D(x_m=1.5, y_m=-2.0, yaw_rad=0.3, seq=4, stamp_s=12.25)
    (s,) = channels.samples(T.pose_estimate, msg)
    assert s.topic == "/safenav/r1/pose/estimate" == channels.channel_topic(T.pose_estimate)
    assert s.ros_type == "geometry_msgs/msg/PoseWithCovarianceStamped"
    assert s.publish_time_ns == 12_250_000_000
    back = wire.deserialize(s.data, s.ros_type)
    assert (back.pose.pose.position.x, back.pose.pose.position.y) == (1.5, -2.0)
    assert back.header.frame_id == "map"
    text = channels.schema(s.ros_type).decode()
    assert "geometry_msgs/Pose pose" in text  # the .msg text with its dependencies
    assert "MSG: geometry_msgs/Point" in text


def test_a_zone_list_gives_one_polygon_per_zone_and_a_field_none() -> None:
    sq = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]
    zl = ZoneList(zones=[Zone(zone_id="a", polygon=sq), Zone(zone_id="b", polygon=sq)])
    out = channels.samples(T.zones, zl)
    assert [s.ros_type for s in out] == ["geometry_msgs/msg/PolygonStamped"] * 2
    assert {s.topic for s in out} == {"/safenav/site/zones"}
    assert not channels.recorded(FieldMsg)
    assert channels.samples(T.field, FieldMsg.from_data(1, b"\x00" * 8)) == []
