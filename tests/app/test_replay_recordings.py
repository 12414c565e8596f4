"""Replaying recordings nobody here made (issue 24): two clocks in one bag, a map that is off,
poses that are not in the map frame.

The bags are the shipped synthetic TurtleBot-4-like recording's generator
(scripts/make_nav2_example.py) with its test variants: ``sim_time`` (header stamps on the
simulator's clock from 924 s, log times on the wall clock from 1.78e9 s, /clock),
``cmd_vel`` (a Twist command topic: no header), ``scan`` (a LaserScan cast in the room).
"""

from __future__ import annotations

import math
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from app.replay import cli
from app.replay import core as replay
from robot.safety_filter.config import FilterConfig
from safenav.errors import ConfigError, TrajectoryError
from safenav.maps import OccupancyMap, load_map_yaml, save_map_yaml
from safenav.ros2 import convert, wire
from tests.scripts.generator import load_script

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "sim" / "data" / "nav2"
V03 = FilterConfig(v_max_mps=0.3)


@pytest.fixture(scope="module")
def gen() -> ModuleType:
    return load_script("make_nav2_example")


@pytest.fixture(scope="module")
def sim_bag(gen: ModuleType, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Recorded in simulation: sim-time stamps, wall-clock log times, /clock, Twist commands."""
    out = tmp_path_factory.mktemp("sim")
    gen.write_bag(out / "run.mcap", 13, cmd_vel=True, sim_time=True)
    return out / "run.mcap"


@pytest.fixture(scope="module")
def scan_bag(gen: ModuleType, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("scan")
    gen.write_bag(out / "run.mcap", 13, scan=True)
    return out / "run.mcap"


def _shifted_map(tmp_path: Path, dx: float, dy: float) -> Path:
    occ = load_map_yaml(SHIPPED / "map.yaml")
    x0, y0 = occ.origin_xy_m
    save_map_yaml(
        tmp_path / "off.yaml", OccupancyMap(occ.grid, occ.resolution_m, (x0 + dx, y0 + dy))
    )
    return tmp_path / "off.yaml"


# --- 1. two clocks in one bag ------------------------------------------------------------------


def test_sim_time_stamps_and_wall_clock_log_times_replay_on_the_log_times(
    sim_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The issue's case: /amcl_pose stamped on sim time, Twist commands (no header), no /tf.
    Before, every command's pose was 1.78e9 s old (stale); now both are on the log times."""
    argv = [str(sim_bag), "--no-tf", "--map", str(SHIPPED / "map.yaml"), "--v-max", "0.3"]
    assert cli.main([*argv, "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "time base: log times" in out
    assert "/cmd_vel (geometry_msgs/msg/Twist) has no header" in out
    assert "1.78e+09 s behind the log times" in out
    assert "on /clock's time (simulation time)" in out
    rep, _ = replay.replay(
        sim_bag, replay.ReplayOptions(use_tf=False, map_yaml=SHIPPED / "map.yaml", filter=V03)
    )
    assert rep.counts["commands"] == 2639
    assert rep.counts["stale_pose"] == 0
    assert rep.counts["no_pose"] < 10  # the commands before AMCL's first pose (0.3 s)
    assert rep.time_base["kind"] == "log"
    assert rep.map_check["in_map_fraction"] == 1.0  # checked, on the poses used


def test_header_stamps_cannot_be_forced_on_a_twist(
    sim_bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [str(sim_bag), "--no-tf", "--map", str(SHIPPED / "map.yaml"), "--time", "header"]
    assert cli.main(argv) == 2
    assert "--time: header stamps cannot be the time base" in capsys.readouterr().out


def test_stamped_topics_on_clock_replay_on_their_stamps(sim_bag: Path) -> None:
    """Odometry, AMCL and TF all stamped on sim time, agreeing with /clock: the stamps are
    the base (the simulation runs at 0.9 × real time: log times would stretch it)."""
    opts = replay.ReplayOptions(cmd_topic="/odom", map_yaml=SHIPPED / "map.yaml", filter=V03)
    rep, _ = replay.replay(sim_bag, opts)
    assert rep.time_base["kind"] == "header"
    assert rep.time_base["stamps_on_clock"] == {"/odom": True, "/amcl_pose": True, "/tf": True}
    shipped, _ = replay.replay(SHIPPED / "turtlebot4_nav2_synthetic.mcap", opts)
    assert rep.counts == shipped.counts  # the same run, on another clock
    # the same commands to the rounding of times near 1.7e9 s (float64: 2.4e-7 s)
    assert np.abs(np.subtract(rep.u_safe, shipped.u_safe)).max() < 1e-5
    assert rep.t_s[0] == pytest.approx(924.0, abs=0.1)


def _two_clock_bag(path: Path) -> None:
    """TwistStamped commands stamped on the wall clock, poses on sim time, no /clock."""
    ts = wire.typestore("jazzy")
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c_pose = w.add_connection(
            "/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", typestore=ts
        )
        c_cmd = w.add_connection("/cmd_vel", "geometry_msgs/msg/TwistStamped", typestore=ts)
        wall0, sim0 = 1_780_000_000_000_000_000, 924_000_000_000
        for k in range(40):
            dt = k * 100_000_000
            pose = ts.types["geometry_msgs/msg/PoseWithCovarianceStamped"](
                header=convert.header(sim0 + dt, "map"),
                pose=ts.types["geometry_msgs/msg/PoseWithCovariance"](
                    pose=convert.pose_msg(10.0 + 0.02 * k, 0.0, 0.0), covariance=np.zeros(36)
                ),
            )
            w.write(c_pose, wall0 + dt, wire.serialize(pose, pose.__msgtype__))
            cmd = convert.twist_msg(0.2, 0.0, 0.0, stamped=True, ts_ns=wall0 + dt + 5_000_000)
            w.write(c_cmd, wall0 + dt + 5_000_000, wire.serialize(cmd, cmd.__msgtype__))


def test_stamps_on_two_clocks_without_clock_replay_on_log_times_and_forcing_them_explains(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / "bag"
    _two_clock_bag(bag)
    opts = replay.ReplayOptions(map_yaml=SHIPPED / "map.yaml", filter=V03)
    rep, _ = replay.replay(bag, opts)
    assert rep.time_base["kind"] == "log"
    assert "different clocks" in rep.time_base["reason"]
    assert rep.counts["stale_pose"] == 0
    # forced onto the stamps, every pose is 1.78e9 s old: nothing replayed, an error that says
    # why (no map is accepted unchecked)
    with pytest.raises(TrajectoryError, match=r"nothing to replay: none of the 40 commands"):
        replay.replay(bag, replay.ReplayOptions(**{**opts.__dict__, "time_base": "header"}))
    assert cli.main([str(bag), "--map", str(SHIPPED / "map.yaml"), "--time", "header"]) == 2
    out = capsys.readouterr().out
    assert "40 had one older than --pose-timeout 2 s (median age 1.78e+09 s)" in out
    assert "time base: header stamps (--time)" in out


# --- 3. a map that is off ------------------------------------------------------------------------


def test_a_map_a_metre_off_is_refused_by_the_scan_fit(scan_bag: Path, tmp_path: Path) -> None:
    """It passed the extent and obstacle checks (0.23 % of the poses in obstacles); its scan
    endpoints do not fit."""
    right = replay.ReplayOptions(cmd_topic="/odom", map_yaml=SHIPPED / "map.yaml", filter=V03)
    rep, _ = replay.replay(scan_bag, right)
    scan = rep.map_check["scan"]
    assert scan["fit"] > 0.95
    assert scan["topic"] == "/scan"
    assert scan["scans"] > 200
    assert scan["mount_in_base"] == [-0.04, 0.0, 0.0]  # base_link→rplidar_link, /tf_static
    assert rep.map_check["checked_with"] == "extent, obstacles, scan"
    for dx, dy in ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)):
        off = replay.ReplayOptions(**{**right.__dict__, "map_yaml": _shifted_map(tmp_path, dx, dy)})
        with pytest.raises(ConfigError, match=r"% of the \d+ endpoints of \d+ scans \(/scan\)"):
            replay.replay(scan_bag, off)
        loose = replay.ReplayOptions(**{**off.__dict__, "check_map": False})
        rep_off, _ = replay.replay(scan_bag, loose)
        assert rep_off.map_check["scan"]["fit"] < 0.6, (dx, dy)
        assert rep_off.map_check["in_obstacles_fraction"] < 0.25  # what let it through before


def test_without_a_scan_the_output_says_what_was_checked(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = SHIPPED / "turtlebot4_nav2_synthetic.mcap"
    off = _shifted_map(tmp_path, 1.0, 0.0)
    argv = [str(bag), "--cmd-topic", "/odom", "--map", str(off), "--v-max", "0.3"]
    assert cli.main([*argv, "--out", str(tmp_path / "o")]) == 0  # nothing in it can tell
    out = capsys.readouterr().out
    assert "the map was checked only for extent and obstacles" in out
    assert "min h(x̂) -0.317 m" in out
    assert "or the map is off (a LaserScan topic would tell)" in out
    assert "map: " + str(off) + ", checked (extent, obstacles): 100.0 %" in out


def test_odom_frame_poses_used_as_map_frame_poses_are_said(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    bag = SHIPPED / "turtlebot4_nav2_synthetic.mcap"
    argv = [str(bag), "--cmd-topic", "/odom", "--no-tf", "--pose-topic", "/odom"]
    argv += ["--map", str(SHIPPED / "map.yaml"), "--v-max", "0.3", "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "2639 poses of /odom are in the odom frame, not map: used as map-frame poses" in out
    assert "--no-tf" in out


def test_the_laser_mount_is_composed_through_static_frames() -> None:
    from safenav.ros2.tf import PlanarTf, compose

    tf = PlanarTf()
    tf.add("base_link", "shell_link", 0.0, (0.1, 0.0, math.pi / 2), static=True)
    tf.add("shell_link", "rplidar_link", 0.0, (0.2, 0.0, 0.0), static=True)
    tf.add("odom", "base_link", 0.0, (5.0, 5.0, 0.0))  # not static: not a mount
    got = tf.static_between("base_link", "rplidar_link")
    assert got == pytest.approx(compose((0.1, 0.0, math.pi / 2), (0.2, 0.0, 0.0)))
    back = tf.static_between("rplidar_link", "base_link")
    assert back is not None
    assert compose(got, back) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert tf.static_between("base_link", "odom") is None
