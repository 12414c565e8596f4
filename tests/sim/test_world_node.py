"""The world node, and the whole onboard loop, on the in-memory bus and a simulated clock."""

from __future__ import annotations

import json
import math
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import pytest

from robot.path_follower.config import PathFollowerConfig
from robot.path_follower.node import PathFollowerNode
from robot.safety_filter.config import SafetyFilterConfig
from robot.safety_filter.node import SafetyFilterNode
from safenav.bus import MemoryBus, MemoryNetwork
from safenav.messages import (
    FieldMsg,
    MeasuredVelocity,
    Path,
    Pose2D,
    RunStart,
    TruePose,
    VelocityCommand,
    WorldStatus,
    decode,
    encode,
)
from safenav.topics import Topics
from sim.__main__ import main
from sim.plant import FirstOrderLag, advance, make_plant
from sim.run import prepare
from sim.scenario import Scenario, builtin_scenario, load_scenario, scenario_from_dict
from sim.world_config import WorldConfig
from sim.world_node import WorldNode

T = Topics("r1")
BIAS = (0.1, -0.05)


def room(**over: Any) -> Scenario:
    """A 6 m × 4 m room with walls; start (1, 2), goal (5, 2), a constant bias."""
    data: dict[str, Any] = {
        "name": "room",
        "map": {"bounds": [0.0, 0.0, 6.0, 4.0], "resolution_m": 0.05, "circles": [[3, 3.5, 0.2]]},
        "start": [1.0, 2.0],
        "goal": [5.0, 2.0],
        "localization": {"model": "constant_bias", "bias_m": list(BIAS)},
        "run": {"rate_hz": 100, "max_time_s": 20},
        **over,
    }
    return scenario_from_dict(data, source="room.yaml")


class Rig:
    def __init__(self, scn: Scenario, record_path: FsPath | None = None, **config: Any) -> None:
        self.net = MemoryNetwork()
        self.clock = self.net.clock
        self.probe: MemoryBus = self.net.bus("probe")
        self.est: list[Pose2D] = []
        self.true: list[TruePose] = []
        self.status: list[WorldStatus] = []
        self.probe.subscribe(T.pose_estimate, lambda _k, p: self.est.append(decode(p, Pose2D)))
        self.probe.subscribe(T.pose_true, lambda _k, p: self.true.append(decode(p, TruePose)))
        self.probe.subscribe(
            T.world_status, lambda _k, p: self.status.append(decode(p, WorldStatus))
        )
        self.done_calls = 0
        cfg = WorldConfig.from_scenario(scn, config)
        self.node = WorldNode.from_scenario(
            self.net.bus("sim"), scn, cfg, robot="r1", on_done=self._done, record_path=record_path
        )
        self._seq = 0

    def _done(self) -> None:
        self.done_calls += 1

    def start(self) -> None:
        self.node.start()
        self.clock.advance(0.0)

    def cmd(self, vx: float, vy: float, key: str = T.cmd_safe) -> None:
        self._seq += 1
        self.probe.publish(key, encode(VelocityCommand(vx_mps=vx, vy_mps=vy, seq=self._seq)))

    def drive(self, duration_s: float, vx: float, vy: float) -> None:
        for _ in range(round(duration_s / 0.05)):
            self.cmd(vx, vy)
            self.clock.advance(0.05)


def test_estimate_is_truth_plus_the_scenario_error() -> None:
    rig = Rig(room())
    rig.start()
    rig.clock.advance(0.5)
    assert len(rig.est) == len(rig.true) >= 50
    for e, t in zip(rig.est, rig.true, strict=True):
        assert (e.x_m - t.x_m, e.y_m - t.y_m) == pytest.approx(BIAS)
        assert e.seq == t.seq
    assert (rig.true[-1].x_m, rig.true[-1].y_m) == (1.0, 2.0)  # no command: no motion


def test_applies_u_safe_and_only_u_safe() -> None:
    rig = Rig(room())
    rig.start()
    for _ in range(20):
        rig.cmd(0.5, 0.0, key=T.cmd_ref)  # the reference must not move the plant
        rig.clock.advance(0.05)
    assert rig.node.position_m == (1.0, 2.0)
    rig.drive(1.0, 0.5, 0.0)
    x, y = rig.node.position_m
    assert x == pytest.approx(1.5, abs=0.005 + 1e-9)  # 1 s at 0.5 m/s, up to the last tick
    assert y == pytest.approx(2.0)


def test_watchdog_stops_the_plant_when_u_safe_goes_stale() -> None:
    rig = Rig(room(), watchdog_s=0.2)
    rig.start()
    rig.cmd(0.5, 0.0)
    rig.clock.advance(2.0)
    x, _ = rig.node.position_m
    # moved for at most the watchdog time plus one tick, then stopped
    assert 0.5 * 0.2 - 1e-9 <= x - 1.0 <= 0.5 * (0.2 + 0.01) + 1e-9
    assert rig.node.counts["watchdog"] == 1
    rig.drive(0.2, 0.5, 0.0)  # fresh commands move it again
    assert rig.node.position_m[0] > x + 0.05


def test_the_record_keeps_when_each_command_arrived_and_the_longest_silence() -> None:
    rig = Rig(room(), watchdog_s=0.2)
    rig.start()
    rig.drive(0.5, 0.2, 0.0)  # a command every 50 ms
    rig.clock.advance(0.7)  # then silence
    rig.drive(0.5, 0.2, 0.0)
    rec = rig.node.record()
    rx = rec["cmd_rx_t_s"]
    assert len(rx) == 20
    assert rx == sorted(rx)
    assert rec["max_cmd_gap_s"] == pytest.approx(0.75)  # the silence plus one period


def _certified(
    rig: Rig, vx: float, *, stamp_s: float, start_by_s: float, deadline_s: float
) -> None:
    rig._seq += 1
    msg = VelocityCommand(
        vx_mps=vx,
        vy_mps=0.0,
        seq=rig._seq,
        stamp_s=stamp_s,
        start_by_s=start_by_s,
        deadline_s=deadline_s,
    )
    rig.probe.publish(T.cmd_safe, encode(msg))


def test_the_base_brakes_at_the_commands_deadline_whatever_the_watchdog_says() -> None:
    rig = Rig(room(), watchdog_s=0.5)
    rig.start()
    now = rig.clock.now()
    _certified(rig, 0.5, stamp_s=now, start_by_s=now + 0.05, deadline_s=now + 0.15)
    rig.clock.advance(2.0)
    # held 0.15 s (the deadline), not 0.5 s (the watchdog): to within one 10 ms tick
    assert rig.node.position_m[0] - 1.0 == pytest.approx(0.5 * 0.15, abs=1e-9)
    assert rig.node.counts["deadline"] == 1
    assert rig.node.counts["watchdog"] == 0


def test_a_paused_world_catches_up_with_u_until_the_deadline_and_zero_after_it() -> None:
    scn = room(plant={"model": "first_order_lag", "tau_s": 0.3, "accel_max_mps2": 0.5})
    paused, steady = Rig(scn), Rig(scn)
    for rig in (paused, steady):
        rig.start()
        now = rig.clock.now()
        _certified(rig, 0.5, stamp_s=now, start_by_s=now + 0.05, deadline_s=now + 0.15)
        rig.clock.advance(0.0)  # delivered
    # The paused world's process does not run for 2 s (SIGSTOP: no tick), then one tick
    # integrates the plant to now at once.
    for timer in paused.node._timers:
        timer.cancel()
    paused.clock.advance(2.0)
    paused.node.tick()
    steady.clock.advance(2.0)
    # the same motion as the world that ticked all along: u for 0.15 s, then braking
    assert paused.node.position_m[0] == pytest.approx(steady.node.position_m[0], abs=1e-3)
    assert paused.node.position_m[0] - 1.0 < 0.5 * 0.5  # not the 0.5 s of the watchdog
    v_paused, v_steady = paused.node.plant.velocity_mps[0], steady.node.plant.velocity_mps[0]
    assert v_paused == pytest.approx(v_steady, abs=1e-4)
    assert abs(v_paused) < 1e-3  # braked (the lag's tail decays towards 0)
    assert paused.node.counts["deadline"] == 1


def test_a_command_that_arrives_after_its_start_by_is_dropped() -> None:
    rig = Rig(room())
    rig.start()
    now = rig.clock.now()
    _certified(rig, 0.5, stamp_s=now, start_by_s=now + 0.05, deadline_s=now + 0.15)
    rig.clock.advance(0.01)
    # delivered 0.2 s after its stamp (a starved filter published it late): too late
    late = rig.clock.now() - 0.2
    _certified(rig, -0.5, stamp_s=late, start_by_s=late + 0.05, deadline_s=late + 0.15)
    rig.clock.advance(1.0)
    assert rig.node.counts["late"] == 1
    assert rig.node.position_m[0] - 1.0 == pytest.approx(0.5 * 0.15, abs=1e-9)  # the first ran out


def test_a_senders_clock_ahead_cannot_stretch_the_window() -> None:
    rig = Rig(room())
    rig.start()
    ahead = rig.clock.now() + 100.0  # the sender's clock is 100 s ahead of the base's
    _certified(rig, 0.5, stamp_s=ahead, start_by_s=ahead + 0.05, deadline_s=ahead + 0.15)
    rig.clock.advance(2.0)
    assert rig.node.position_m[0] - 1.0 == pytest.approx(0.5 * 0.15, abs=1e-9)


def test_the_robot_waits_at_its_start_until_the_run_starts() -> None:
    scn = room()
    net = MemoryNetwork()
    node = WorldNode.from_scenario(net.bus("sim"), scn, robot="r1", t0_s=math.inf)
    probe = net.bus("launcher")
    node.start()
    cmd = VelocityCommand(vx_mps=0.5, vy_mps=0.0, seq=1)
    for _ in range(40):  # 2 s of commands before the run starts: the robot is held
        probe.publish(T.cmd_safe, encode(cmd.model_copy(update={"seq": cmd.seq + _})))
        net.clock.advance(0.05)
    assert node.position_m == (1.0, 2.0)
    assert node.t_s == -math.inf
    assert node.status().t_s == 0.0
    t0 = net.clock.now() + 0.5
    probe.publish_latched(T.run_start, encode(RunStart(t0_s=t0)))
    for k in range(40):
        probe.publish(T.cmd_safe, encode(cmd.model_copy(update={"seq": 100 + k})))
        net.clock.advance(0.05)
    assert node.t0_s == t0
    assert node.t_s == pytest.approx(net.clock.now() - t0)
    assert node.position_m[0] == pytest.approx(1.0 + 0.5 * (net.clock.now() - t0), abs=0.03)


def test_reaching_the_goal_is_done_with_a_record(tmp_path: FsPath) -> None:
    out = tmp_path / "rec" / "world.json"
    rig = Rig(room(), record_path=out)
    rig.start()
    # x̂ = x + (0.1, −0.05): reached when ‖x̂ − (5, 2)‖ ≤ 0.1
    for _ in range(200):
        ex, ey = rig.node.xhat_m
        gx, gy = 5.0 - ex, 2.0 - ey
        n = math.hypot(gx, gy)
        rig.cmd(0.5 * gx / max(n, 1e-9), 0.5 * gy / max(n, 1e-9))
        rig.clock.advance(0.05)
        if rig.node.done:
            break
    assert rig.node.done
    assert rig.node.outcome == "reached"
    assert rig.done_calls == 1
    rig.clock.advance(0.2)
    last = rig.status[-1]
    assert (last.done, last.outcome) == (True, "reached")
    assert last.min_distance_m is not None
    assert last.min_distance_m == pytest.approx(0.9, abs=0.02)  # wall at x = 5.9
    frozen = rig.node.position_m
    rig.drive(0.5, 0.5, 0.0)
    assert rig.node.position_m == frozen  # done: the plant no longer moves
    rig.node.close()
    rec = json.loads(out.read_text())
    assert rec["outcome"] == "reached"
    assert rec["violated"] is False
    n = len(rec["t_s"])
    assert n > 100
    assert len(rec["x_m"]) == len(rec["xhat_m"]) == len(rec["u_safe_mps"]) == n
    assert rec["xhat_m"][5][0] - rec["x_m"][5][0] == pytest.approx(BIAS[0], abs=1e-6)


def test_time_out_is_done_as_stuck() -> None:
    rig = Rig(room(), max_time_s=1.0)
    rig.start()
    rig.clock.advance(1.5)
    assert rig.node.done
    assert rig.node.outcome == "stuck"
    assert rig.status[-1].done


def test_true_violation_is_detected() -> None:
    rig = Rig(room())
    rig.start()
    rig.drive(3.0, 0.0, 0.7)  # towards the wall at y = 3.9 (γ = 0.29 by default)
    assert rig.node.violated
    assert rig.node.outcome == "violated"
    assert rig.node.min_distance_m < 0.29


def test_cli_errors_exit_2_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--scenario", "beta_sweep", "--watchdog", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "watchdog_s" in err
    assert main(["--scenario", "/no/such/file.yaml"]) == 2


@pytest.mark.parametrize(("beta", "outcome"), [(0.95, "reached"), (0.0, "violated")])
def test_closed_loop_on_the_memory_bus(beta: float, outcome: str) -> None:
    """World + follower + filter + a fake EDF server and planner on beta_sweep.

    The paper's numerical result through the networked code: β = 0.95 reaches
    the goal with the true state safe; the nominal-like β = 0 violates.
    """
    scn = load_scenario(builtin_scenario("beta_sweep"))
    prep = prepare(scn)
    assert scn.path is not None
    net = MemoryNetwork()
    clock = net.clock
    edf = net.bus("edf")
    field_payload = encode(FieldMsg.from_data(1, prep.field.to_bytes(), seq=1))
    edf.declare_queryable(T.field_query, lambda _k, _p: field_payload)
    net.bus("planner").publish_latched(T.path, encode(Path(poses=list(scn.path), plan_id=1)))
    world = WorldNode.from_scenario(net.bus("sim"), scn, robot="r1")
    follower = PathFollowerNode(
        net.bus("follower"), PathFollowerConfig.from_scenario(scn), robot="r1"
    )
    filt = SafetyFilterNode(
        net.bus("filter"), SafetyFilterConfig.from_scenario(scn, {"beta": beta}), robot="r1"
    )
    # Phases within one 10 ms period: world (x̂) → follower (u_ref) → filter (u_safe).
    world.start()
    clock.advance(1e-4)
    follower.start()
    clock.advance(1e-4)
    filt.start()
    while not world.done and clock.now() < scn.run.max_time_s + 1.0:
        clock.advance(1.0)
    assert world.done
    assert world.outcome == outcome
    if outcome == "reached":
        assert not world.violated
        assert world.min_distance_m >= scn.filter.gamma_m
    else:
        assert world.min_distance_m < scn.filter.gamma_m - 0.05
    assert filt.counts["rejected"] == 0
    assert filt.counts["stops"] == 0  # inputs never went stale on the lossless bus
    assert filt.field_version == 1


def test_the_world_runs_the_scenarios_plant_as_the_simulator_does(tmp_path: FsPath) -> None:
    lag = {"model": "first_order_lag", "tau_s": 0.4, "accel_max_mps2": 0.5}
    scn = room(plant=lag, run={"rate_hz": 100, "max_time_s": 20})
    rig = Rig(scn, record_path=tmp_path / "rec.json")
    vel: list[MeasuredVelocity] = []
    rig.probe.subscribe(T.velocity, lambda _k, p: vel.append(decode(p, MeasuredVelocity)))
    rig.start()
    rig.cmd(0.5, 0.2)
    arrivals = []
    for _ in range(100):  # commands arrive mid-period, as over a network
        rig.clock.advance(0.0137)
        rig.cmd(0.5, 0.2)
        arrivals.append(rig.clock.now())
    rig.node.close()
    # the same plant class and step as sim.run, stepped at most at the simulator's step
    # between the world's events (ticks and command arrivals)
    ref = make_plant(scn.plant)
    ref.reset(scn.start)
    t_prev = 0.0
    ticks = {p.stamp_s: p for p in rig.true}
    for t in sorted({*ticks, *arrivals}):
        advance(ref, np.array([0.5, 0.2]), t - t_prev, 0.01)
        t_prev = t
        if (p := ticks.get(t)) is not None:
            assert (p.x_m, p.y_m) == pytest.approx(tuple(ref.position_m), abs=1e-12)
    assert isinstance(rig.node.plant, FirstOrderLag)
    # inertia: the base speeds up at most a_max, never jumps to the command
    speeds = [math.hypot(v.vx_mps, v.vy_mps) for v in vel]
    assert speeds[1] < 0.05
    assert max(np.diff(speeds)) <= 0.5 * 0.01 + 1e-9
    assert speeds[-1] == pytest.approx(math.hypot(0.5, 0.2), abs=0.05)
    assert all(v.frame == "map" and v.source == "sim" for v in vel)
    rec = json.loads((tmp_path / "rec.json").read_text())
    assert rec["plant"] == {"model": "first_order_lag", "tau_s": 0.4, "accel_max_mps2": 0.5}


def test_the_longest_silence_is_the_longest_gap_between_the_recorded_arrivals() -> None:
    # arrivals at 0.00004 s and 0.63618 s: 0.63614 s apart, 0.6362 s as recorded (0.0, 0.6362)
    rig = Rig(room())
    rig.start()
    rig.clock.advance(0.00004)
    rig.cmd(0.0, 0.0)
    rig.clock.advance(0.63614)
    rig.cmd(0.0, 0.0)
    rig.clock.advance(0.0)  # delivered
    rec = rig.node.record()
    rx = rec["cmd_rx_t_s"]
    assert rx == [0.0, 0.6362]
    assert rec["max_cmd_gap_s"] == round(rx[1] - rx[0], 4)  # what an analysis of rx finds
