"""Trajectory files are read as written, and every bad input names the file and line/topic."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from safenav.errors import TrajectoryError
from safenav.localization.readers import read_bag, read_csv, read_trajectory, read_tum

TUM_OK = "# a comment\n1.0 0.1 0.2 0.3 0 0 0 1\n\n2.0 1.1 1.2 1.3 0 0 0 1\n3.0 2 2 2 0 0 0 1\n"


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_tum_reads_times_and_positions(tmp_path: Path) -> None:
    tr = read_tum(_write(tmp_path, "a.tum", TUM_OK))
    assert tr.t_s.tolist() == [1.0, 2.0, 3.0]
    assert tr.xyz_m[1].tolist() == [1.1, 1.2, 1.3]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("1 0 0 0 0 0 0 1\n2 nan 0 0 0 0 0 1\n", r"line 2: NaN"),
        (
            "1 0 0 0 0 0 0 1\n# c\n3 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 1\n",
            r"line 4: timestamps go backwards",
        ),
        ("1 0 0 0 0 0 0 1\n2 0 0 0\n", r"line 2: a TUM line has 8 fields"),
        ("1 0 0 0 0 0 0 1\n2 0 zero 0 0 0 0 1\n", r"line 2: a field is not a number: 'zero'"),
        ("# only comments\n", r"no poses"),
    ],
)
def test_tum_bad_input_names_file_and_line(tmp_path: Path, text: str, match: str) -> None:
    p = _write(tmp_path, "bad.tum", text)
    with pytest.raises(TrajectoryError, match=match) as exc:
        read_tum(p)
    assert str(p) in str(exc.value)


def test_tum_repeated_timestamp_is_kept_and_named(tmp_path: Path) -> None:
    # as in TUM RGB-D freiburg2_desk: two consecutive poses at one time, different poses
    text = "1.0 0 0 0 0 0 0 1\n# c\n2.5760 1 0 0 0 0 0 1\n2.5760 1.1 0 0 0 0 0 1\n3 2 0 0 0 0 0 1\n"
    tr = read_tum(_write(tmp_path, "gt.txt", text))
    assert tr.t_s.tolist() == [1.0, 2.576, 2.576, 3.0]
    assert tr.xyz_m[:, 0].tolist() == [0.0, 1.0, 1.1, 2.0]
    assert tr.duplicates.tolist() == [2]
    assert tr.where(2) == "line 4"


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(TrajectoryError, match=r"nope\.tum: file not found"):
        read_trajectory(tmp_path / "nope.tum")


def test_csv_header_names_columns_in_any_order(tmp_path: Path) -> None:
    p = _write(tmp_path, "a.csv", "frame,y_m,Time,x_m\n0,2.0,10.0,1.0\n1,2.5,10.1,1.5\n")
    tr = read_trajectory(p)
    assert tr.t_s.tolist() == [10.0, 10.1]
    assert tr.xyz_m.tolist() == [[1.0, 2.0, 0.0], [1.5, 2.5, 0.0]]


def test_csv_without_header_or_columns_is_explained(tmp_path: Path) -> None:
    with pytest.raises(TrajectoryError, match=r"line 1: the first row must be a header"):
        read_csv(_write(tmp_path, "n.csv", "1.0,2.0,3.0\n"))
    with pytest.raises(TrajectoryError, match=r"line 1: header has no column for y"):
        read_csv(_write(tmp_path, "h.csv", "t,x,q\n1,2,3\n"))
    with pytest.raises(TrajectoryError, match=r"u\.csv: line 3: timestamps go backwards"):
        read_csv(_write(tmp_path, "u.csv", "t,x,y\n2,0,0\n1,0,0\n"))
    with pytest.raises(TrajectoryError, match=r"line 2: NaN"):
        read_csv(_write(tmp_path, "nan.csv", "t,x,y\n1,nan,0\n"))


def _make_bag(path: Path, storage: str) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Point = ts.types["geometry_msgs/msg/Point"]
    Quat = ts.types["geometry_msgs/msg/Quaternion"]
    Pose = ts.types["geometry_msgs/msg/Pose"]
    PoseCov = ts.types["geometry_msgs/msg/PoseWithCovariance"]
    Twist = ts.types["geometry_msgs/msg/Twist"]
    TwistCov = ts.types["geometry_msgs/msg/TwistWithCovariance"]
    Vec = ts.types["geometry_msgs/msg/Vector3"]

    def pose(k: int) -> Any:
        return Pose(
            position=Point(x=0.1 * k, y=0.2 * k, z=0.0), orientation=Quat(x=0, y=0, z=0, w=1)
        )

    def header(k: int) -> Any:
        return Header(stamp=Time(sec=100 + k // 10, nanosec=(k % 10) * 100_000_000), frame_id="map")

    cov = np.zeros(36)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        specs = {
            "/pose": "geometry_msgs/msg/PoseStamped",
            "/amcl_pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
            "/odom": "nav_msgs/msg/Odometry",
            "/chatter": "std_msgs/msg/String",
        }
        conns = {t: w.add_connection(t, m, typestore=ts) for t, m in specs.items()}
        for k in range(5):
            h = header(k)
            msgs = {
                "/pose": ts.types["geometry_msgs/msg/PoseStamped"](header=h, pose=pose(k)),
                "/amcl_pose": ts.types["geometry_msgs/msg/PoseWithCovarianceStamped"](
                    header=h, pose=PoseCov(pose=pose(k), covariance=cov)
                ),
                "/odom": ts.types["nav_msgs/msg/Odometry"](
                    header=h,
                    child_frame_id="base",
                    pose=PoseCov(pose=pose(k), covariance=cov),
                    twist=TwistCov(
                        twist=Twist(linear=Vec(x=0, y=0, z=0), angular=Vec(x=0, y=0, z=0)),
                        covariance=cov,
                    ),
                ),
                "/chatter": ts.types["std_msgs/msg/String"](data="hi"),
            }
            for topic, msg in msgs.items():
                w.write(conns[topic], 1_000 + k, ts.serialize_cdr(msg, specs[topic]))


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
@pytest.mark.parametrize("topic", ["/pose", "/amcl_pose", "/odom"])
def test_bag_reads_each_pose_type(tmp_path: Path, storage: str, topic: str) -> None:
    bag = tmp_path / f"bag_{storage}"
    _make_bag(bag, storage)
    tr = read_trajectory(bag, topic=topic)
    assert tr.t_s == pytest.approx([100.0, 100.1, 100.2, 100.3, 100.4])
    assert tr.xyz_m[:, :2] == pytest.approx(
        np.column_stack([0.1 * np.arange(5), 0.2 * np.arange(5)])
    )
    assert topic in tr.source


def test_bag_unknown_or_wrong_topic_lists_the_pose_topics(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    _make_bag(bag, "sqlite3")
    with pytest.raises(TrajectoryError, match=r"unknown topic '/tf'.*/amcl_pose.*/odom.*/pose"):
        read_bag(bag, "/tf")
    with pytest.raises(TrajectoryError, match=r"'/chatter' carries std_msgs/msg/String"):
        read_bag(bag, "/chatter")
    with pytest.raises(TrajectoryError, match=r"name the topic with --topic"):
        read_bag(bag, None)
