"""Replay against a bag's own obstacle topics: sources alone (robot frame) or with a map,
nav2_msgs read from the bag's own definitions, replay.csv, and the collision_monitor score."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.writer import Writer as McapWriter
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from app.replay import cli
from app.replay import core as replay
from app.replay.score import score
from app.replay.sources import CSV_COLUMNS, Row, replay_sources
from robot.safety_filter.config import FilterConfig
from safenav.maps import load_map_yaml
from safenav.messages import Pose2D
from safenav.ros2 import bag as bagmod
from safenav.ros2 import channels, convert, wire
from tests.scripts.generator import load_script

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "sim" / "data" / "nav2" / "collision_monitor_costmap"
MAP = ROOT / "tests" / "data" / "turtlebot3_map" / "map.yaml"


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_the_synthetic_costmap_bag_is_what_collision_monitor_is_tested_on(tmp_path: Path) -> None:
    mod = load_script("make_costmap_bag")
    bag = mod.write(tmp_path / "cm")
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (meta["version"], meta["storage_identifier"]) == (9, "mcap")
    assert (meta["compression_mode"], meta["compression_format"]) == ("file", "zstd")
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]
    }
    assert counts == {"/local_costmap/costmap": 240, "/cmd_vel": 240, "/clock": 1200}
    # the shipped folder is what the generator makes (message by message)
    assert _messages(bag) == _messages(SHIPPED)
    rows = _cells_over_time(bag)
    assert all(n == 0 for t, n in rows if not 3.0 <= t < 8.0)
    assert all(n == 1 for t, n in rows if 3.0 <= t < 8.0)


def _messages(bag: Path) -> list[tuple[str, int, bytes]]:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        return [(c.topic, t, bytes(raw)) for c, t, raw in r.messages()]


def _cells_over_time(bag: Path) -> list[tuple[float, int]]:
    b = bagmod.open_bag(bag)
    return [
        ((m.log_time_ns - b.start_ns) * 1e-9, int(np.sum(np.asarray(m.msg.data) >= 253)))
        for m in b.messages({"/local_costmap/costmap"})
    ]


def test_replay_scores_the_synthetic_bag_as_collision_monitors_tests_do(tmp_path: Path) -> None:
    out = tmp_path / "out"
    rc = cli.main(
        [
            str(SHIPPED),
            "--cmd-topic",
            "/cmd_vel",
            "--obstacle-topic",
            "/local_costmap/costmap",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    rows = _read_csv(out / "replay.csv")
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == 240
    assert {r["mode"] for r in rows} == {"filtering", "in_contact"}
    assert float(rows[0]["t_s"]) == pytest.approx(0.01)  # log time since the first message
    doc = yaml.safe_load((out / "replay.json").read_text())
    assert doc["frame"] == "robot"
    m = doc["score"]["measures"]
    assert m["time_to_stop_s"]["value"] <= 0.6
    assert m["stopped_in_window"]["value"] >= 0.9
    assert m["time_to_resume_s"]["value"] <= 0.6
    assert m["false_stops"]["value"] <= 0.05
    assert doc["score"]["passed"]
    assert (out / "replay.png").stat().st_size > 10_000


def test_the_score_fails_a_filter_that_does_not_stop_and_one_that_always_stops() -> None:
    t = np.arange(0.0, 12.0, 0.05)
    never = [Row(float(x), (0.2, 0.0, 0.0), (0.2, 0.0, 0.0), "filtering") for x in t]
    s = score(never, (3.0, 8.0))
    assert not s["passed"]
    assert s["measures"]["time_to_stop_s"]["value"] is None  # never stopped
    always = [Row(float(x), (0.2, 0.0, 0.0), (0.0, 0.0, 0.0), "in_contact") for x in t]
    s = score(always, (3.0, 8.0))
    assert not s["passed"]
    assert not s["measures"]["false_stops"]["passed"]
    late = [
        Row(float(x), (0.2, 0.0, 0.0), (0.0 if 3.7 <= x < 8.9 else 0.2, 0.0, 0.0), "m") for x in t
    ]
    s = score(late, (3.0, 8.0))
    assert not s["measures"]["time_to_stop_s"]["passed"]
    assert not s["measures"]["time_to_resume_s"]["passed"]


def _scan(distance_ahead: float, ts: Any, t_ns: int, frame: str = "base_scan") -> Any:
    """A 360-beam scan: a wall ``distance_ahead`` m in front (x), nothing elsewhere."""
    a = -math.pi + 2 * math.pi * np.arange(360) / 360
    with np.errstate(divide="ignore"):
        r = np.where(np.cos(a) > 0.2, distance_ahead / np.cos(a), np.inf).astype(np.float32)
    r[r > 8.0] = np.inf
    return ts.types["sensor_msgs/msg/LaserScan"](
        header=convert.header(t_ns, frame),
        angle_min=-math.pi,
        angle_max=math.pi * 359 / 180 / 2,
        angle_increment=2 * math.pi / 360,
        time_increment=0.0,
        scan_time=0.1,
        range_min=0.1,
        range_max=8.0,
        ranges=r,
        intensities=np.zeros(0, np.float32),
    )


def _scan_bag(path: Path, *, with_map: bool) -> None:
    """The robot drives at 0.3 m/s toward a wall its scan sees 2.0 → 0.4 m ahead (not in the
    map); with a map and poses, or with neither. The scanner is mounted 0.1 m ahead of the base
    (static TF)."""
    ts = wire.typestore("jazzy")
    occ = load_map_yaml(MAP)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c_cmd = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=ts)
        c_scan = w.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=ts)
        c_tf = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=ts)
        t0 = 1_700_000_000_000_000_000
        tfm = ts.types["geometry_msgs/msg/TransformStamped"](
            header=convert.header(t0, "base_link"),
            child_frame_id="base_scan",
            transform=ts.types["geometry_msgs/msg/Transform"](
                translation=ts.types["geometry_msgs/msg/Vector3"](x=0.1, y=0.0, z=0.2),
                rotation=convert.quaternion(0.0),
            ),
        )
        w.write(
            c_tf,
            t0,
            wire.serialize(
                ts.types["tf2_msgs/msg/TFMessage"](transforms=[tfm]), "tf2_msgs/msg/TFMessage"
            ),
        )
        if with_map:
            c_map = w.add_connection("/map", "nav_msgs/msg/OccupancyGrid", typestore=ts)
            c_pose = w.add_connection(
                "/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", typestore=ts
            )
            cells = np.where(occ.grid, 100, 0).astype(np.int8).ravel()
            info = ts.types["nav_msgs/msg/MapMetaData"](
                map_load_time=convert.header(t0, "").stamp,
                resolution=occ.resolution_m,
                width=occ.grid.shape[1],
                height=occ.grid.shape[0],
                origin=convert.pose_msg(occ.origin_xy_m[0], occ.origin_xy_m[1], 0.0, "jazzy"),
            )
            grid = ts.types["nav_msgs/msg/OccupancyGrid"](
                header=convert.header(t0, "map"), info=info, data=cells
            )
            w.write(c_map, t0, wire.serialize(grid, "nav_msgs/msg/OccupancyGrid"))
        for k in range(60):
            t = t0 + k * 100_000_000
            ahead = 2.0 - 0.03 * k
            if with_map:
                # where the map is free 0.6 m around for 1.2 m ahead (the wall ahead is not in it)
                pose = channels.to_ros(Pose2D(x_m=1.3, y_m=2.4, yaw_rad=0.0, stamp_s=t * 1e-9))[0][
                    1
                ]
                w.write(
                    c_pose, t, wire.serialize(pose, "geometry_msgs/msg/PoseWithCovarianceStamped")
                )
            w.write(
                c_scan,
                t + 2_000_000,
                wire.serialize(_scan(ahead, ts, t), "sensor_msgs/msg/LaserScan"),
            )
            w.write(
                c_cmd,
                t + 10_000_000,
                wire.serialize(convert.twist_msg(0.3, 0.0, 0.0), "geometry_msgs/msg/Twist"),
            )


@pytest.mark.parametrize("with_map", [False, True])
def test_the_filter_brakes_for_what_the_scan_sees_with_or_without_a_map(
    tmp_path: Path, with_map: bool
) -> None:
    bag = tmp_path / "scan"
    _scan_bag(bag, with_map=with_map)
    filt = FilterConfig(v_max_mps=0.5, epsilon_m=0.05, beta=0.0)
    opts = replay.ReplayOptions(filter=filt, check_map=False)
    rep, _occ = replay_sources(bag, opts, ["/scan"])
    assert rep.frame == ("map" if with_map else "robot")
    assert rep.counts["unplaced_frames"] == 0  # base_scan placed by the static TF
    vx = np.array([r.safe[0] for r in rep.rows])
    assert vx[0] == pytest.approx(0.3)  # 2.1 m ahead: free
    ahead = np.array([2.0 - 0.03 * k + 0.1 for k in range(60)])  # from the base
    h = ahead - 0.29
    # the CBF: where the wall is within reach the robot approaches no faster than a·h allows
    slow = h < 0.3
    assert np.all(vx[slow] <= h[slow] * 1.0 + 1e-9)
    assert vx[-1] < 0.05


def test_a_costmap_in_a_bare_mcap_is_read_from_the_files_own_definition(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fresh = get_typestore(Stores.ROS2_JAZZY)
    assert "nav2_msgs/msg/Costmap" not in fresh.types
    monkeypatch.setattr(wire, "typestore", lambda _distro="jazzy": fresh)
    writer_store = get_typestore(Stores.ROS2_JAZZY)
    from rosbags.typesys import get_types_from_msg

    for name, text in channels.NAV2_TYPES.items():
        writer_store.register(get_types_from_msg(text, name))
    path = tmp_path / "cm.mcap"
    schema_text, _ = writer_store.generate_msgdef("nav2_msgs/msg/Costmap", ros_version=2)
    T = writer_store.types
    with path.open("wb") as fh:
        w = McapWriter(fh)
        w.start(profile="ros2")
        sid = w.register_schema("nav2_msgs/msg/Costmap", "ros2msg", schema_text.encode())
        cid = w.register_channel("/costmap", "cdr", sid)
        tw_sid = w.register_schema(
            "geometry_msgs/msg/Twist",
            "ros2msg",
            writer_store.generate_msgdef("geometry_msgs/msg/Twist", ros_version=2)[0].encode(),
        )
        tw_cid = w.register_channel("/cmd_vel", "cdr", tw_sid)
        for k in range(20):
            t = 1_000_000_000 + k * 50_000_000
            cells = np.zeros(400, np.uint8)
            if k >= 10:
                cells[210] = 254  # a lethal cell under the robot
            meta = T["nav2_msgs/msg/CostmapMetaData"](
                map_load_time=convert.header(t, "").stamp,
                update_time=convert.header(t, "").stamp,
                layer="x",
                resolution=0.05,
                size_x=20,
                size_y=20,
                origin=convert.pose_msg(-0.5, -0.5, 0.0),
            )
            cm = T["nav2_msgs/msg/Costmap"](
                header=convert.header(t, "base_footprint"), metadata=meta, data=cells
            )
            w.add_message(
                cid,
                log_time=t,
                publish_time=t,
                data=writer_store.serialize_cdr(cm, "nav2_msgs/msg/Costmap"),
            )
            w.add_message(
                tw_cid,
                log_time=t + 10_000_000,
                publish_time=t + 10_000_000,
                data=writer_store.serialize_cdr(
                    convert.twist_msg(0.2, 0, 0), "geometry_msgs/msg/Twist"
                ),
            )
        w.finish()
    rep, _ = replay_sources(path, replay.ReplayOptions(), ["/costmap"])
    assert "nav2_msgs/msg/Costmap" in fresh.types  # registered from the file
    modes = [r.mode for r in rep.rows]
    assert modes[:10] == ["filtering"] * 10
    assert modes[10:] == ["in_contact"] * 10
    with pytest.raises(Exception, match="--obstacle-topic /cmd_vel"):
        replay_sources(path, replay.ReplayOptions(), ["/cmd_vel"])


def test_a_bag_that_does_not_say_where_it_starts_starts_at_its_first_message_read(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import dataclasses

    from app.replay import sources

    real = sources.open_bag
    monkeypatch.setattr(sources, "open_bag", lambda p: dataclasses.replace(real(p), start_ns=0))
    rep, _ = replay_sources(SHIPPED, replay.ReplayOptions(), ["/local_costmap/costmap"])
    # since the first message read (a costmap; the bag's first is a /clock), not since 1970
    assert 0.0 < rep.rows[0].t_s < 0.01
