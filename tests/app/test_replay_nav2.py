"""Replay and analysis of the shipped synthetic TurtleBot-4-like Nav2 recording (bare MCAP).

The recording (scripts/make_nav2_example.py) has the structure of a real
TurtleBot 4 run under Nav2: one bare .mcap file, /amcl_pose ≈ 1.4 Hz, /odom
≈ 27 Hz, /tf (map→odom, odom→base_link, wheels), /tf_static, no /cmd_vel, no /map.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from app.replay import cli
from app.replay import core as replay
from robot.safety_filter.config import FilterConfig
from safenav.errors import ConfigError
from safenav.localization.cli import localization_main
from safenav.maps import OccupancyMap, load_map_yaml, save_map_yaml
from safenav.plantspec import FirstOrderLagSpec
from tests.safenav.ros2.bags import rosbag2_folder
from tests.scripts.generator import load_script

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "sim" / "data" / "nav2"
BAG = DATA / "turtlebot4_nav2_synthetic.mcap"
MAP = DATA / "map.yaml"
TB3_MAP = ROOT / "tests" / "data" / "turtlebot3_map" / "map.yaml"
#: The paper's filter with a 0.3 m/s speed bound (the TurtleBot 4's top speed).
V03 = FilterConfig(v_max_mps=0.3)
ODOM = replay.ReplayOptions(cmd_topic="/odom", map_yaml=MAP, filter=V03)


def test_the_shipped_recording_has_the_structure_of_the_real_one() -> None:
    from safenav.ros2.bag import open_bag

    bag = open_bag(BAG)
    assert bag.bare_mcap
    assert not (BAG.parent / "metadata.yaml").exists()
    assert bag.counts == {"/amcl_pose": 135, "/odom": 2639, "/tf": 5422, "/tf_static": 1}
    assert bag.topics["/odom"] == "nav_msgs/msg/Odometry"
    with BAG.open("rb") as fh:
        chans = {c.topic: c for c in make_reader(fh).get_summary().channels.values()}  # type: ignore[union-attr]
    assert "durability: transient_local" in chans["/amcl_pose"].metadata["offered_qos_profiles"]
    assert "depth: 1" in chans["/amcl_pose"].metadata["offered_qos_profiles"]


def test_localization_analyze_reads_a_bare_mcap_file(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["analyze", "--format", "bag", "--estimate", str(BAG), "--reference", str(BAG)]
    argv += ["--topic", "/amcl_pose", "--reference-topic", "/odom", "--max-diff", "0.02"]
    assert localization_main(argv) == 0
    assert "associated pairs: 135" in capsys.readouterr().out
    assert localization_main([*argv[:-4], "--topic", "/tf"]) == 2
    err = capsys.readouterr().err
    assert "carries tf2_msgs/msg/TFMessage" in err
    assert err.count("\n") == 1


def test_without_commands_the_error_lists_the_topics() -> None:
    assert cli.main([str(BAG), "--map", str(MAP)]) == 2
    with pytest.raises(Exception, match=r"topics in the bag: /amcl_pose \(geometry_msgs/msg/Pose"):
        replay.replay(BAG, replay.ReplayOptions(map_yaml=MAP))
    with pytest.raises(Exception, match=r"--cmd-topic /odom"):
        replay.replay(BAG, replay.ReplayOptions(map_yaml=MAP))


def test_odometry_twist_replays_with_poses_from_tf(tmp_path: Path) -> None:
    doc = cli.run(BAG, tmp_path, ODOM)
    assert doc["cmd_source"].startswith("measured velocity")
    assert doc["pose_source"].startswith("tf map→odom→base_link")
    c = doc["counts"]
    assert c["commands"] == 2639
    assert c["stale_pose"] == 0
    assert c["no_pose"] <= 2  # the first odometry samples come before the first map→odom
    assert c["pose_from_tf"] == c["filtered"]
    assert doc["map_check"]["in_map_fraction"] == 1.0
    # the robot passes the shelf (x ≥ 12.3 m) at 0.4 m, inside γ + ε: the filter intervenes there
    near = [ch for ch in doc["changed"] if 11.7 < ch["x_m"] < 12.1 and -0.6 < ch["y_m"] < 2.6]
    assert len(near) > 100
    assert doc["max_change_mps"] <= 0.2 * 1.05 + 0.3 + 1e-9
    assert json.loads((tmp_path / "replay.json").read_text())["counts"] == c


def test_tf_composes_the_true_pose_from_drifting_odometry() -> None:
    """map→odom ∘ odom→base_link is the robot's pose to AMCL's accuracy; odometry alone drifts."""
    gen = load_script("make_nav2_example")
    rec = replay._read(BAG, ODOM)
    composed, odom_only = [], []
    for t, _msg in rec.cmds[::10]:
        p = rec.tf.pose(t, localization_hold_s=2.0, odom_gap_s=0.25)
        o = rec.tf.lookup("odom", "base_link", t, max_gap_s=0.25, hold_s=0.25)
        if p is None or o is None:
            continue
        true = gen.route_pose(t - gen.T0_NS * 1e-9)[0]
        composed.append(math.hypot(p[0] - true[0], p[1] - true[1]))
        odom_only.append(math.hypot(o[0] - true[0], o[1] - true[1]))
    assert len(composed) > 250
    assert float(np.median(composed)) < 0.05  # AMCL's noise is 3 cm
    assert max(composed) < 0.15
    assert max(odom_only) > 0.5  # the drift map→odom corrects


def test_amcl_rate_poses_need_the_longer_timeout() -> None:
    amcl = replay.ReplayOptions(cmd_topic="/odom", map_yaml=MAP, use_tf=False, filter=V03)
    short, _ = replay.replay(BAG, replay.ReplayOptions(**{**amcl.__dict__, "pose_timeout_s": 0.5}))
    default, _ = replay.replay(BAG, amcl)
    assert 0.25 < short.counts["stale_pose"] / 2639 < 0.4  # a third skipped with 0.5 s
    assert default.counts["stale_pose"] == 0
    assert default.pose_source == "/amcl_pose"
    with pytest.raises(ConfigError, match="pose_timeout_s"):
        replay.ReplayOptions(pose_timeout_s=0.0)


def test_a_map_of_another_world_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(ConfigError, match=r"only 0\.0 % of the 2637 poses lie within its extent"):
        replay.replay(BAG, replay.ReplayOptions(**{**ODOM.__dict__, "map_yaml": TB3_MAP}))
    argv = [str(BAG), "--cmd-topic", "/odom", "--map", str(TB3_MAP), "--out", str(tmp_path)]
    assert cli.main(argv) == 2
    out = capsys.readouterr().out
    assert "is not the map of this recording" in out
    assert "--no-map-check" in out
    assert cli.main([*argv, "--no-map-check"]) == 0


def test_a_map_with_the_robot_inside_obstacles_is_refused(tmp_path: Path) -> None:
    occ = load_map_yaml(MAP)
    full = OccupancyMap(np.ones_like(occ.grid), occ.resolution_m, occ.origin_xy_m)
    save_map_yaml(tmp_path / "full.yaml", full)
    opts = replay.ReplayOptions(**{**ODOM.__dict__, "map_yaml": tmp_path / "full.yaml"})
    with pytest.raises(ConfigError, match=r"the robot sits inside obstacles at 100\.0 %"):
        replay.replay(BAG, opts)
    loose = replay.ReplayOptions(**{**opts.__dict__, "max_in_obstacles": 1.0})
    rep, _ = replay.replay(BAG, loose)
    assert rep.map_check["in_obstacles_fraction"] == 1.0


def test_a_rosbag2_folder_replays_like_the_bare_file(tmp_path: Path) -> None:
    folder = rosbag2_folder(BAG, tmp_path / "bag")
    a, _ = replay.replay(BAG, ODOM)
    b, _ = replay.replay(folder, ODOM)
    assert b.counts == a.counts
    assert b.u_safe == a.u_safe


def test_replay_runs_the_filter_the_node_would_run_with_its_options(tmp_path: Path) -> None:
    """The certified filter on the recording: the braking check reads /odom's velocity."""
    lag = FirstOrderLagSpec(model="first_order_lag", tau_s=0.3, accel_max_mps2=0.5)
    cert = V03.replace(constraint="ball", beta=0.0, braking=True, latency_aware=True, rate_hz=10)
    opts = replay.ReplayOptions(**{**ODOM.__dict__, "filter": cert, "plant": lag})
    rep, _ = replay.replay(BAG, opts)
    plain, _ = replay.replay(BAG, ODOM)
    assert rep.counts["stale_velocity"] == 0  # /odom at 27 Hz, 0.25 s odometry timeout
    assert len(rep.u_safe) == len(plain.u_safe) > 2000
    assert rep.delta().max() > 0.0
    assert not np.allclose(rep.delta(), plain.delta())  # another filter ran
    # the same configuration from a node config file, as `safenav replay --config`
    cfg = tmp_path / "filter.yaml"
    cfg.write_text(
        "constraint: ball\nbeta: 0.0\nbraking: true\nlatency_aware: true\nrate_hz: 10\n"
        "v_max_mps: 0.3\nplant: {model: first_order_lag, tau_s: 0.3, accel_max_mps2: 0.5}\n"
    )
    out = tmp_path / "out"
    code = cli.main(
        [
            str(BAG),
            "--cmd-topic",
            "/odom",
            "--map",
            str(MAP),
            "--config",
            str(cfg),
            "--out",
            str(out),
        ]
    )
    assert code == 0
    doc = json.loads((out / "replay.json").read_text())
    assert doc["changed"] == rep.to_json()["changed"]


def test_an_option_without_the_data_it_needs_fails_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("braking: true\n")  # no speed bound
    assert cli.main([str(BAG), "--cmd-topic", "/odom", "--config", str(bad)]) == 2
    assert "v_max_mps: must be set" in capsys.readouterr().out
    cert = V03.replace(braking=True)
    opts = replay.ReplayOptions(**{**ODOM.__dict__, "filter": cert, "odom_topic": "/amcl_pose"})
    with pytest.raises(ConfigError, match="measured velocity"):
        replay.replay(BAG, opts)
