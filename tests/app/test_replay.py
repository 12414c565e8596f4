"""Replaying a ROS 2 bag through the filter."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

from app.replay import cli
from app.replay import core as replay
from robot.safety_filter.config import FilterConfig
from safenav.maps import load_map_yaml
from safenav.messages import Pose2D
from safenav.ros2 import channels, convert, wire

MAP = Path(__file__).parents[1] / "data" / "turtlebot3_map" / "map.yaml"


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
            origin=convert.pose_msg(occ.origin_xy_m[0], occ.origin_xy_m[1], 0.0, "jazzy"),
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
    doc = cli.run(bag, tmp_path / "out", replay.ReplayOptions(filter=FilterConfig(v_max_mps=0.5)))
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


def test_a_flag_not_given_leaves_the_replay_options_default() -> None:
    args = cli.build_parser().parse_args(["bag", "--pose-timeout", "3"])
    assert args.pose_timeout_s == 3.0
    for _flag, name, _help in cli._OPTION_FLAGS:
        if name != "pose_timeout_s":
            assert getattr(args, name) is None, name  # ReplayOptions holds the one default


def test_the_figure_warns_nothing_and_keeps_its_titles_inside(tmp_path: Path) -> None:
    """No matplotlib "No artists with labels" warning where nothing is labelled; the left
    title (two lines, constrained layout) is not cut off."""
    import warnings

    from app.replay.figure import figure

    occ = load_map_yaml(MAP)
    rep = replay.ReplayReport("bag", "/amcl_pose", "/cmd_vel", "map")  # nothing replayed
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        figure(rep, occ, tmp_path / "empty.png")
        rep.t_s, rep.xy_m, rep.u_ref = [0.0, 0.1], [(0.5, 0.0), (0.4, 0.0)], [(0.2, 0.0)] * 2
        rep.u_safe, rep.h_m, rep.poses_xy_m = [(0.2, 0.0)] * 2, [0.3, 0.2], rep.xy_m
        figure(rep, occ, tmp_path / "same.png")  # the filter changed nothing
    from app.replay.figure import draw

    n = 3000  # a long title: "(1500 of 3000 commands)"
    rep.t_s = [0.1 * k for k in range(n)]
    rep.xy_m = rep.poses_xy_m = [(-1.0 + 3.0 * k / n, 0.5) for k in range(n)]
    rep.u_ref, rep.h_m = [(0.2, 0.0)] * n, [0.3] * n
    rep.u_safe = [(0.2, 0.0) if k % 2 else (0.0, 0.0) for k in range(n)]  # half stopped
    fig = draw(rep, occ)
    assert len(fig.axes) == 4  # map, colour bar, speeds, h
    fig.canvas.draw()
    page = fig.bbox
    for ax in fig.axes:
        box = ax.title.get_window_extent()
        if ax.get_title():
            inside = (page.x0 <= box.x0, box.x1 <= page.x1, page.y0 <= box.y0, box.y1 <= page.y1)
            assert all(inside), ax.get_title()  # not cut off by the page
            for other in fig.axes:  # nor drawn over by the colour bar or the other plot
                assert other is ax or not box.overlaps(other.get_window_extent()), ax.get_title()
