"""Path follower node on the in-memory bus and a simulated clock (deterministic, no sleeps)."""

from __future__ import annotations

import math

import pytest

from robot.path_follower.__main__ import main
from robot.path_follower.config import PathFollowerConfig
from robot.path_follower.node import PathFollowerNode
from safenav.bus import MemoryBus, MemoryNetwork
from safenav.errors import ConfigError
from safenav.messages import Path, Pose2D, VelocityCommand, decode, encode
from safenav.topics import Topics
from sim.scenario import builtin_scenario, load_scenario

T = Topics("r1")
CONFIG = PathFollowerConfig(rate_hz=10.0, speed_mps=0.5, lookahead_m=0.5, pose_timeout_s=0.3)


class Rig:
    def __init__(self) -> None:
        self.net = MemoryNetwork()
        self.clock = self.net.clock
        self.probe: MemoryBus = self.net.bus("probe")
        self.cmds: list[VelocityCommand] = []
        self.probe.subscribe(T.cmd_ref, lambda _k, p: self.cmds.append(decode(p, VelocityCommand)))
        self.node = PathFollowerNode(self.net.bus("follower"), CONFIG, robot="r1")
        self.node.start()
        self._seq = 0

    def pose(self, x: float, y: float) -> None:
        self._seq += 1
        self.probe.publish(T.pose_estimate, encode(Pose2D(x_m=x, y_m=y, seq=self._seq)))

    def path(self, poses: list[tuple[float, float]], plan_id: int = 1) -> None:
        msg = Path(poses=poses, plan_id=plan_id, seq=plan_id, stamp_s=self.clock.now())
        self.probe.publish_latched(T.path, encode(msg))


def test_publishes_u_ref_toward_the_path() -> None:
    rig = Rig()
    rig.path([(0.0, 0.0), (5.0, 0.0)])
    for _ in range(5):
        rig.pose(1.0, 0.0)
        rig.clock.advance(0.1)
    assert len(rig.cmds) >= 4
    c = rig.cmds[-1]
    assert c.vx_mps == pytest.approx(0.5)
    assert c.vy_mps == pytest.approx(0.0, abs=1e-9)
    assert c.source == "path_follower"
    assert [m.seq for m in rig.cmds] == sorted({m.seq for m in rig.cmds})


def test_steers_back_to_the_path_when_off_it() -> None:
    rig = Rig()
    rig.path([(0.0, 0.0), (5.0, 0.0)])
    rig.pose(1.0, 0.5)  # 0.5 m above the path
    rig.clock.advance(0.1)
    c = rig.cmds[-1]
    assert c.vx_mps > 0
    assert c.vy_mps < 0
    assert math.hypot(c.vx_mps, c.vy_mps) == pytest.approx(0.5)


def test_without_path_or_with_stale_pose_it_publishes_nothing() -> None:
    rig = Rig()
    rig.pose(1.0, 0.0)
    rig.clock.advance(0.5)
    assert rig.cmds == []  # no path
    rig.path([(0.0, 0.0), (5.0, 0.0)])
    rig.pose(1.0, 0.0)
    rig.clock.advance(0.1)
    n = len(rig.cmds)
    assert n >= 1
    rig.clock.advance(1.0)  # no more poses: stale after 0.3 s
    assert len(rig.cmds) <= n + 3
    assert rig.cmds[-1].stamp_s <= 0.6 + CONFIG.pose_timeout_s + 1e-9
    assert rig.node.counts["idle"] > 0


def test_a_new_path_replaces_the_old_one() -> None:
    rig = Rig()
    rig.path([(0.0, 0.0), (5.0, 0.0)], plan_id=1)
    rig.pose(1.0, 0.0)
    rig.clock.advance(0.1)
    assert rig.cmds[-1].vx_mps > 0.4
    rig.path([(1.0, 0.0), (1.0, 5.0)], plan_id=2)
    rig.pose(1.0, 0.0)
    rig.clock.advance(0.1)
    c = rig.cmds[-1]
    assert c.vy_mps == pytest.approx(0.5)
    assert c.vx_mps == pytest.approx(0.0, abs=1e-9)
    assert rig.node.counts["paths"] == 2


def test_a_late_follower_gets_the_latched_path_and_ignores_old_and_bad_ones() -> None:
    net = MemoryNetwork()
    probe = net.bus("probe")
    probe.publish_latched(T.path, encode(Path(poses=[(0.0, 0.0), (0.0, 3.0)], plan_id=5)))
    net.clock.advance(0.0)
    node = PathFollowerNode(net.bus("follower"), CONFIG, robot="r1")
    node.start()
    net.clock.advance(0.0)
    assert node.path_msg is not None
    assert node.path_msg.plan_id == 5
    probe.publish(T.path, encode(Path(poses=[(9.0, 9.0), (8.0, 8.0)], plan_id=3)))  # older
    probe.publish(T.path, encode(Path(poses=[(0.0, 0.0), (1.0, 1.0)], frame="odom", plan_id=9)))
    probe.publish(T.path, b"junk")
    net.clock.advance(0.0)
    assert node.path_msg.plan_id == 5
    assert node.counts["old"] == 1
    assert node.counts["rejected"] == 2


def test_stops_commanding_motion_at_the_goal() -> None:
    rig = Rig()
    rig.path([(0.0, 0.0), (2.0, 0.0)])
    rig.pose(1.95, 0.0)  # within the 0.1 m tolerance
    rig.clock.advance(0.1)
    assert (rig.cmds[-1].vx_mps, rig.cmds[-1].vy_mps) == (0.0, 0.0)


def test_config_from_scenario_and_cli_errors(capsys: pytest.CaptureFixture[str]) -> None:
    scn = load_scenario(builtin_scenario("beta_sweep"))
    cfg = PathFollowerConfig.from_scenario(scn)
    assert (cfg.lookahead_m, cfg.rate_hz) == (0.75, 100.0)
    with pytest.raises(ConfigError, match="speed_mps"):
        PathFollowerConfig.from_dict({"speed_mps": 0})
    assert main(["--scenario", str(builtin_scenario("beta_sweep")), "--rate", "-3"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "rate_hz" in err
