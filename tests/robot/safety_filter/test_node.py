"""Safety filter node on the in-memory bus and a simulated clock (deterministic, no sleeps)."""

from __future__ import annotations

import math
from pathlib import Path

import msgpack
import numpy as np
import pytest
import yaml
from shapely.geometry import box

from robot.safety_filter.__main__ import build_parser, load_config, main
from robot.safety_filter.config import FilterConfig, SafetyFilterConfig
from robot.safety_filter.node import SafetyFilterNode
from safenav.bus import MemoryBus, MemoryNetwork
from safenav.errors import ConfigError
from safenav.field import DistanceField, zone_part_key
from safenav.messages import (
    FieldDeltaMsg,
    FieldMsg,
    FilterMode,
    FilterStatus,
    MeasuredVelocity,
    Pose2D,
    VelocityCommand,
    decode,
    encode,
)
from safenav.topics import Topics
from sim.scenario import builtin_scenario, load_scenario

T = Topics("r1")
BOUNDS = (-5.0, -5.0, 5.0, 5.0)
CONFIG = SafetyFilterConfig(
    rate_hz=100.0, status_rate_hz=10.0, pose_timeout_s=0.1, ref_timeout_s=0.2
)


def wall_field(x0: float = 2.0) -> DistanceField:
    return DistanceField.from_polygons(
        [box(x0, -5.0, x0 + 1.0, 5.0)], bounds=BOUNDS, resolution=0.1
    )


@pytest.fixture(scope="module")
def field_payload() -> bytes:
    return encode(FieldMsg.from_data(1, wall_field().to_bytes(), seq=1))


class Rig:
    """The filter under test plus a probe bus that plays the other nodes."""

    def __init__(self, config: SafetyFilterConfig = CONFIG) -> None:
        self.net = MemoryNetwork()
        self.clock = self.net.clock
        self.probe: MemoryBus = self.net.bus("probe")
        self.cmds: list[VelocityCommand] = []
        self.statuses: list[FilterStatus] = []
        self.probe.subscribe(T.cmd_safe, lambda _k, p: self.cmds.append(decode(p, VelocityCommand)))
        self.probe.subscribe(
            T.filter_status, lambda _k, p: self.statuses.append(decode(p, FilterStatus))
        )
        self.node = SafetyFilterNode(self.net.bus("filter"), config, robot="r1")
        self._pose_seq = 0
        self._ref_seq = 0

    def start(self) -> None:
        self.node.start()
        self.clock.advance(0.0)

    def pose(self, x: float, y: float, *, seq: int | None = None) -> None:
        self._pose_seq = self._pose_seq + 1 if seq is None else seq
        msg = Pose2D(x_m=x, y_m=y, seq=self._pose_seq, stamp_s=self.clock.now())
        self.probe.publish(T.pose_estimate, encode(msg))

    def ref(self, vx: float, vy: float) -> None:
        self._ref_seq += 1
        msg = VelocityCommand(vx_mps=vx, vy_mps=vy, seq=self._ref_seq, stamp_s=self.clock.now())
        self.probe.publish(T.cmd_ref, encode(msg))

    def field(self, payload: bytes) -> None:
        self.probe.publish_latched(T.field, payload)

    def run(self, duration_s: float, *, x: float, y: float, u_ref: tuple[float, float]) -> None:
        """Feed pose and reference every 10 ms for ``duration_s``."""
        for _ in range(round(duration_s / 0.01)):
            self.pose(x, y)
            self.ref(*u_ref)
            self.clock.advance(0.01)

    @property
    def last(self) -> tuple[float, float]:
        c = self.cmds[-1]
        return c.vx_mps, c.vy_mps


def test_without_a_field_it_stops_and_says_no_field() -> None:
    rig = Rig()
    rig.start()
    rig.run(0.1, x=0.0, y=0.0, u_ref=(0.5, 0.0))
    assert len(rig.cmds) >= 9
    assert all((c.vx_mps, c.vy_mps) == (0.0, 0.0) for c in rig.cmds)
    assert rig.node.mode is FilterMode.NO_FIELD
    rig.clock.advance(0.1)
    assert rig.statuses[-1].mode is FilterMode.NO_FIELD
    assert rig.statuses[-1].field_version is None


def test_field_is_fetched_by_query_at_start(field_payload: bytes) -> None:
    rig = Rig()
    edf = rig.net.bus("edf")
    edf.declare_queryable(T.field_query, lambda _k, _p: field_payload)
    rig.start()  # no latched sample exists: only the query can deliver the field
    assert rig.node.field_version == 1
    assert rig.node.counts["field_queries"] == 1
    rig.run(0.05, x=0.0, y=0.0, u_ref=(0.3, 0.0))
    assert rig.node.mode is FilterMode.FILTERING
    assert rig.last == pytest.approx((0.3, 0.0))  # far from the wall: unchanged


def test_a_late_queryable_is_asked_again_until_a_field_arrives(field_payload: bytes) -> None:
    rig = Rig()
    rig.start()
    rig.clock.advance(1.0)
    assert rig.node.field_version is None
    rig.net.bus("edf").declare_queryable(T.field_query, lambda _k, _p: field_payload)
    rig.clock.advance(CONFIG.field_query_period_s)
    assert rig.node.field_version == 1
    queries = rig.node.counts["field_queries"]
    rig.clock.advance(2.0)
    assert rig.node.counts["field_queries"] == queries  # no more queries once it has one


def test_latched_field_is_received_by_a_late_filter(field_payload: bytes) -> None:
    rig = Rig()
    rig.field(field_payload)
    rig.clock.advance(0.0)
    rig.start()
    assert rig.node.field_version == 1


def test_commands_are_filtered_never_forwarded(field_payload: bytes) -> None:
    rig = Rig()
    rig.start()
    rig.field(field_payload)
    # 0.8 m from the wall: h = 0.8 − 0.29 = 0.51, ε = 0.25: allowed ∇h·u − β‖u‖ ≥ ε − h.
    rig.run(0.05, x=1.2, y=0.0, u_ref=(1.0, 0.0))
    u = np.array(rig.last)
    assert rig.node.mode is FilterMode.FILTERING
    assert not np.allclose(u, (1.0, 0.0))
    expected = rig.node.core.step(1.2, 0.0, (1.0, 0.0)).u
    assert u == pytest.approx(expected)
    grad = np.array([-1.0, 0.0])  # ∇d points away from the wall
    h = 0.8 - CONFIG.gamma_m
    lhs = grad @ u - CONFIG.beta * np.linalg.norm(u)
    assert lhs >= -CONFIG.alpha_per_s * (h - CONFIG.epsilon_m) - 1e-6


def test_every_command_carries_the_window_it_was_certified_for(field_payload: bytes) -> None:
    config = CONFIG.replace(command_jitter_s=0.03, command_latency_s=0.015)
    rig = Rig(config)
    rig.start()
    rig.field(field_payload)
    rig.run(0.5, x=1.2, y=0.0, u_ref=(0.3, 0.0))
    assert config.horizon_s == pytest.approx(1.0 / 100.0 + 0.03)
    assert rig.cmds
    for c in rig.cmds:  # stops and filtered commands alike
        assert c.start_by_s == pytest.approx(c.stamp_s + 0.015)
        assert c.deadline_s == pytest.approx(c.stamp_s + config.horizon_s)
    assert rig.node.running_config["command_jitter_s"] == 0.03
    assert rig.node.running_config["command_latency_s"] == 0.015
    with pytest.raises(ConfigError, match="command_jitter_s"):
        CONFIG.replace(command_jitter_s=-0.01)
    with pytest.raises(ConfigError, match="command_latency_s: must be at most the horizon"):
        CONFIG.replace(command_latency_s=0.5)


def test_stale_pose_stops_within_the_timeout(field_payload: bytes) -> None:
    rig = Rig()
    rig.start()
    rig.field(field_payload)
    rig.run(0.05, x=0.0, y=0.0, u_ref=(0.3, 0.0))
    assert rig.last == pytest.approx((0.3, 0.0))
    t_last_pose = rig.clock.now() - 0.01
    for _ in range(30):  # the reference keeps coming, the pose does not
        rig.ref(0.3, 0.0)
        rig.clock.advance(0.01)
    moving = [c for c in rig.cmds if c.stamp_s > t_last_pose and c.vx_mps != 0.0]
    assert moving, "commands continue until the pose is stale"
    assert max(c.stamp_s for c in moving) <= t_last_pose + CONFIG.pose_timeout_s + 1e-9
    assert rig.last == (0.0, 0.0)
    assert rig.node.mode is FilterMode.STALE_POSE
    rig.clock.advance(0.1)
    assert rig.statuses[-1].mode is FilterMode.STALE_POSE
    assert rig.statuses[-1].pose_age_s is not None
    assert rig.statuses[-1].pose_age_s > CONFIG.pose_timeout_s


def test_stale_reference_gives_a_filtered_stop(field_payload: bytes) -> None:
    rig = Rig()
    rig.start()
    rig.field(field_payload)
    rig.run(0.05, x=0.0, y=0.0, u_ref=(0.3, 0.0))
    for _ in range(30):  # pose keeps coming, reference does not
        rig.pose(0.0, 0.0)
        rig.clock.advance(0.01)
    assert rig.node.mode is FilterMode.STALE_REF
    assert rig.last == (0.0, 0.0)  # far from the wall a filtered zero is zero


def test_filtered_stop_inside_the_margin_backs_out(field_payload: bytes) -> None:
    rig = Rig()
    rig.start()
    rig.field(field_payload)
    # 0.4 m from the wall: h = 0.11 < ε = 0.25, so u = 0 violates the robust condition.
    for _ in range(5):
        rig.pose(1.6, 0.0)
        rig.clock.advance(0.01)
    assert rig.node.mode is FilterMode.STALE_REF
    vx, vy = rig.last
    assert vx < -1e-3  # away from the wall
    assert vy == pytest.approx(0.0, abs=1e-9)


def test_new_field_is_swapped_in(field_payload: bytes) -> None:
    rig = Rig()
    rig.start()
    rig.field(field_payload)
    rig.clock.advance(0.0)
    rig.field(encode(FieldMsg.from_data(2, wall_field(1.0).to_bytes(), seq=2)))
    rig.clock.advance(0.0)
    assert rig.node.field_version == 2
    assert rig.node.counts["field_swaps"] == 2
    assert rig.node.field is not None
    assert rig.node.field.query(0.0, 0.0)[0] == pytest.approx(1.0, abs=1e-6)


def test_bad_fields_are_rejected_and_the_old_one_kept(field_payload: bytes) -> None:
    rig = Rig()
    rig.start()
    rig.field(field_payload)
    rig.clock.advance(0.0)
    old = rig.node.field
    good = FieldMsg.from_data(5, wall_field(1.0).to_bytes())
    body = decode(encode(good), FieldMsg).model_dump()
    # 1) checksum does not match the data (bytes corrupted in transit)
    corrupt = bytearray(good.data)
    corrupt[-5] ^= 0xFF
    bad_sum = msgpack.packb(["field", {**body, "data": bytes(corrupt)}], use_bin_type=True)
    # 2) checksum right but the bytes are no distance field
    not_a_field = encode(FieldMsg.from_data(6, b"not a distance field"))
    # 3) truncated encoding
    truncated = encode(good)[:-100]
    for payload in (bad_sum, not_a_field, truncated):
        rig.field(payload)
        rig.clock.advance(0.0)
    assert rig.node.counts["rejected"] == 3
    assert rig.node.field is old
    assert rig.node.field_version == 1
    rig.run(0.03, x=0.0, y=0.0, u_ref=(0.3, 0.0))
    assert rig.node.mode is FilterMode.FILTERING


def test_an_older_field_version_is_ignored(field_payload: bytes) -> None:
    rig = Rig()
    rig.start()
    rig.field(encode(FieldMsg.from_data(7, wall_field(1.0).to_bytes())))
    rig.clock.advance(0.0)
    rig.field(field_payload)  # version 1 < 7
    rig.clock.advance(0.0)
    assert rig.node.field_version == 7
    assert rig.node.counts["old"] == 1


def test_undecodable_messages_are_counted_and_ignored(field_payload: bytes) -> None:
    rig = Rig()
    rig.start()
    rig.field(field_payload)
    rig.run(0.03, x=0.0, y=0.0, u_ref=(0.3, 0.0))
    before = rig.node.counts["rejected"]
    rig.probe.publish(T.cmd_ref, b"\x93garbage")
    rig.probe.publish(T.pose_estimate, encode(VelocityCommand(vx_mps=9.0, vy_mps=9.0)))
    rig.probe.publish(T.cmd_ref, b'{"vx_mps": 1e9}')
    rig.clock.advance(0.0)
    assert rig.node.counts["rejected"] == before + 3
    rig.run(0.02, x=0.0, y=0.0, u_ref=(0.3, 0.0))
    assert rig.last == pytest.approx((0.3, 0.0))


def test_an_older_sequence_number_is_ignored(field_payload: bytes) -> None:
    rig = Rig()
    rig.start()
    rig.field(field_payload)
    rig.pose(0.0, 0.0, seq=10)
    rig.ref(0.3, 0.0)
    rig.clock.advance(0.0)
    rig.pose(1.6, 0.0, seq=9)  # reordered: older than the accepted one
    rig.pose(1.6, 0.0, seq=10)  # duplicate
    rig.clock.advance(0.0)
    assert rig.node.pose.msg is not None
    assert (rig.node.pose.msg.x_m, rig.node.pose.msg.seq) == (0.0, 10)
    assert rig.node.counts["old"] == 2


def test_a_restarted_sender_is_accepted_once_the_old_stream_is_stale(
    field_payload: bytes,
) -> None:
    rig = Rig()
    rig.start()
    rig.field(field_payload)
    rig.pose(0.0, 0.0, seq=100)
    rig.clock.advance(CONFIG.pose_timeout_s + 0.05)
    rig.pose(0.5, 0.0, seq=1)  # a restarted localization counts from 1 again
    rig.clock.advance(0.0)
    assert rig.node.pose.msg is not None
    assert rig.node.pose.msg.seq == 1


def test_status_reports_mode_ages_and_counts(field_payload: bytes) -> None:
    rig = Rig()
    rig.start()
    rig.field(field_payload)
    rig.run(0.2, x=1.6, y=0.0, u_ref=(0.0, 0.0))
    st = rig.statuses[-1]
    assert st.field_version == 1
    assert st.h_m == pytest.approx(0.4 - CONFIG.gamma_m, abs=1e-6)
    assert st.pose_age_s is not None
    assert st.pose_age_s <= 0.01
    assert st.field_age_s is not None
    assert st.field_age_s > 0.1
    for key in ("commands", "stops", "rejected", "old", "field_swaps"):
        assert key in st.counts
    assert st.counts["commands"] >= 15
    assert len(rig.statuses) == pytest.approx(2, abs=1)  # 10 Hz, not 100 Hz


def test_liveliness_and_clean_close(field_payload: bytes) -> None:
    rig = Rig()
    rig.start()
    assert rig.probe.liveliness_get(T.alive_any) == [T.alive("safety_filter")]
    rig.node.close()
    rig.clock.advance(0.0)
    assert rig.probe.liveliness_get(T.alive_any) == []
    n = len(rig.cmds)
    rig.clock.advance(0.5)
    assert len(rig.cmds) == n


def test_config_from_scenario_and_bad_values() -> None:
    scn = load_scenario(builtin_scenario("beta_sweep"))
    cfg = SafetyFilterConfig.from_scenario(scn, {"ref_timeout_s": 0.3})
    assert (cfg.beta, cfg.gamma_m, cfg.rate_hz, cfg.ref_timeout_s) == (0.95, 0.29, 100.0, 0.3)
    assert cfg.pose_timeout_s == scn.stack.pose_timeout_s  # the stack section sets timeouts
    with pytest.raises(ConfigError, match="beta"):
        SafetyFilterConfig.from_dict({"beta": 3.0})
    with pytest.raises(ConfigError, match="pose_timeout_s"):
        SafetyFilterConfig.from_dict({"pose_timeout_s": -1})


def test_cli_bad_value_exits_2_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--scenario", str(builtin_scenario("beta_sweep")), "--beta", "7"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "beta" in err
    assert main(["--scenario", "no_such_scenario"]) == 2


# --- filtering on arrival, the heartbeat, the options onboard ---------------------------

SLOW = CONFIG.model_copy(update={"rate_hz": 10.0})


def test_a_new_reference_is_filtered_and_published_at_once(field_payload: bytes) -> None:
    rig = Rig(SafetyFilterConfig.from_dict({**SLOW.model_dump(), "refilter_max_hz": 10.0}))
    rig.start()
    rig.field(field_payload)
    rig.pose(0.0, 0.0)
    rig.clock.advance(0.05)
    n = len(rig.cmds)
    rig.pose(0.0, 0.0)
    rig.ref(0.4, 0.0)
    rig.clock.advance(0.0)  # no time passes: the command goes out on arrival, not at a tick
    assert len(rig.cmds) == n + 1
    assert rig.last == pytest.approx((0.4, 0.0))
    assert rig.cmds[-1].stamp_s == rig.clock.now()


def test_a_newer_pose_refilters_the_held_reference_at_most_at_the_set_rate(
    field_payload: bytes,
) -> None:
    cfg = SafetyFilterConfig.from_dict(
        {**SLOW.model_dump(), "refilter_max_hz": 50.0, "ref_timeout_s": 1.0}
    )
    rig = Rig(cfg)
    rig.start()
    rig.field(field_payload)
    rig.pose(0.0, 0.0)
    rig.ref(0.4, 0.0)
    rig.clock.advance(0.0)
    t0, n0 = rig.clock.now(), len(rig.cmds)
    # poses at 200 Hz for 0.5 s, no new reference: re-filtered at 50 Hz (+ nothing from the
    # heartbeat, which only speaks after one quiet period)
    for _ in range(100):
        rig.clock.advance(0.005)
        rig.pose(1.0, 0.0)  # nearer the wall: the held 0.4 m/s is filtered at the new pose
    rig.clock.advance(0.0)
    sent = [c for c in rig.cmds[n0:] if c.stamp_s > t0]
    assert 24 <= len(sent) <= 26
    gaps = np.diff([c.stamp_s for c in sent])
    assert np.all(gaps >= 0.02 - 1e-9)
    assert rig.node.pose.msg is not None
    assert rig.node.pose.msg.x_m == 1.0  # every command was filtered at the newest pose


def test_the_heartbeat_publishes_one_period_after_the_last_command(field_payload: bytes) -> None:
    rig = Rig(SLOW)
    rig.start()
    rig.field(field_payload)
    rig.pose(0.0, 0.0)
    rig.ref(0.3, 0.0)
    rig.clock.advance(0.0)
    t_ref = rig.cmds[-1].stamp_s
    rig.clock.advance(0.35)  # inputs stop
    stamps = [c.stamp_s - t_ref for c in rig.cmds if c.stamp_s > t_ref]
    assert stamps == pytest.approx([0.1, 0.2, 0.3])  # never longer than one period held
    # the heartbeat applies the stale-input rules: pose older than 0.1 s → stop
    assert rig.last == (0.0, 0.0)
    assert rig.node.mode is FilterMode.STALE_POSE


def _braking_config(**changes: object) -> SafetyFilterConfig:
    data = {
        **SLOW.model_dump(),
        "constraint": "ball",
        "braking": True,
        "latency_aware": True,
        "v_max_mps": 0.6,
        "plant": {"model": "first_order_lag", "tau_s": 0.6, "accel_max_mps2": 0.3},
        "velocity_timeout_s": 0.2,
        **changes,
    }
    return SafetyFilterConfig.from_dict(data)


def test_options_need_the_measured_velocity_and_stop_without_it(field_payload: bytes) -> None:
    rig = Rig(_braking_config())
    assert rig.node.core.needs_velocity
    core = rig.node.core
    assert (core.config.constraint, core.config.braking, core.config.latency_aware) == (
        "ball",
        True,
        True,
    )
    kernel = dict(core.config.kernel_values(core.plant, 0.0))  # what the kernel is given
    # the hold certified is the command's horizon: the 10 Hz period plus the 50 ms jitter
    horizon = kernel["period_s"] + kernel["command_jitter_s"]
    assert horizon == pytest.approx(0.15) == rig.node.config.horizon_s
    assert (kernel["lag_tau_s"], kernel["accel_max_mps2"]) == (0.6, 0.3)
    rig.start()
    rig.field(field_payload)
    rig.pose(0.0, 0.0)
    rig.ref(0.3, 0.0)
    rig.clock.advance(0.0)
    assert rig.node.mode is FilterMode.STALE_VELOCITY
    assert rig.last == (0.0, 0.0)
    seq = 0

    def drive(duration_s: float, v: tuple[float, float] | None) -> None:
        nonlocal seq
        for _ in range(round(duration_s / 0.02)):
            if v is not None:
                seq += 1
                rig.probe.publish(
                    T.velocity,
                    encode(MeasuredVelocity(vx_mps=v[0], vy_mps=v[1], seq=seq, source="sim")),
                )
            rig.pose(0.0, 0.0)
            rig.ref(0.3, 0.0)
            rig.clock.advance(0.02)

    drive(0.2, (0.1, 0.0))
    assert rig.node.mode is FilterMode.FILTERING
    assert rig.last[0] > 0.0
    drive(0.5, None)  # the velocity stream stops: stop within velocity_timeout_s
    assert rig.node.mode is FilterMode.STALE_VELOCITY
    assert rig.last == (0.0, 0.0)
    st = rig.node.status()
    assert st.counts["stale_velocity"] >= 10
    assert st.velocity_age_s is not None
    assert st.velocity_age_s > 0.2


def test_the_status_says_which_filter_and_plant_run() -> None:
    rig = Rig(_braking_config())
    rig.start()
    rig.clock.advance(0.11)
    st = rig.statuses[-1]
    assert st.config["constraint"] == "ball"
    assert st.config["braking"] is True
    assert st.config["latency_aware"] is True
    assert st.config["sampled_data"] is False
    assert st.config["epsilon_m"] == CONFIG.epsilon_m
    assert st.config["plant_model"] == "first_order_lag"
    assert st.config["plant_tau_s"] == 0.6
    assert set(FilterConfig.model_fields) <= set(st.config)


def test_every_option_of_the_scenarios_filter_section_reaches_the_node(tmp_path: Path) -> None:
    data = yaml.safe_load(builtin_scenario("robot_fig7").read_text())
    data["filter"].update(constraint="ball", ball_samples=12, braking=True, latency_aware=True)
    data["localization"] = {"model": "none"}
    path = tmp_path / "certified.yaml"
    path.write_text(yaml.safe_dump(data))
    scn = load_scenario(path)
    cfg = SafetyFilterConfig.from_scenario(scn)
    assert cfg.filter == scn.filter
    assert cfg.plant == scn.plant
    node = SafetyFilterNode(MemoryNetwork().bus("f"), cfg)
    core = node.core
    assert (core.config.constraint, core.config.ball_samples, core.config.braking) == (
        "ball",
        12,
        True,
    )
    kernel = dict(core.config.kernel_values(core.plant, 0.0))  # what the kernel is given
    assert (kernel["ball_samples"], kernel["lag_tau_s"], kernel["accel_max_mps2"]) == (12, 0.6, 0.3)
    assert node.running_config["ball_samples"] == 12


def test_an_option_that_cannot_run_fails_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = yaml.safe_load(builtin_scenario("robot_fig7").read_text())
    data["filter"].update(sampled_data=True, backend="osqp")  # osqp: no inertia margins
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"bad.yaml: filter\.backend: osqp cannot"):
        load_scenario(path)
    assert main(["--scenario", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "filter.backend" in err
    assert len(err.splitlines()) == 1
    data["filter"].update(sampled_data=False, backend="exact", braking=True, v_max_mps=None)
    path.write_text(yaml.safe_dump(data))
    assert main(["--scenario", str(path)]) == 2
    assert "filter.v_max_mps: must be set" in capsys.readouterr().err


def test_the_node_reads_its_sections_of_a_scenario_file(tmp_path: Path) -> None:
    """Only the sections it uses, with the defaults where the file has none."""
    args = build_parser().parse_args(["--scenario", str(builtin_scenario("fig1_room"))])
    cfg = load_config(args)  # fig1_room has no plant: section
    assert cfg.plant.model == "single_integrator"
    assert (cfg.rate_hz, cfg.beta, cfg.pose_timeout_s) == (20.0, 0.95, 0.5)
    minimal = tmp_path / "minimal.yaml"
    minimal.write_text("filter: {beta: 0.5}\nunrelated: [1, 2]\n")  # not a whole scenario
    cfg = load_config(build_parser().parse_args(["--scenario", str(minimal)]))
    assert cfg.beta == 0.5
    assert cfg.pose_timeout_s == 0.5  # the stack section's default
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant: {model: first_order_lag, tau_s: -1}\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: plant\.tau_s"):
        load_config(build_parser().parse_args(["--scenario", str(bad)]))


def _zone_delta(
    version: int, base: DistanceField, *zones: tuple[str, object], reach_m: float = math.inf
) -> bytes:
    parts = [base.zone_part(zone_part_key(k, []), z, reach_m=reach_m) for k, z in zones]
    f = base.with_zone_parts([p for p in parts if p is not None])
    return encode(FieldDeltaMsg.from_data(version, 1, base.checksum, f.zone_delta_bytes()))


def test_a_zone_delta_on_the_held_base_is_applied_and_a_new_one_replaces_it(
    field_payload: bytes,
) -> None:
    rig = Rig()
    rig.start()
    rig.field(field_payload)
    rig.clock.advance(0.0)
    base = wall_field()
    rig.probe.publish_latched(
        T.field_delta, _zone_delta(2, base, ("crate", box(0.5, -0.5, 1.0, 0.5)))
    )
    rig.clock.advance(0.0)
    assert (rig.node.field_version, rig.node.counts["delta_swaps"]) == (2, 1)
    assert rig.node.field is not None
    assert rig.node.field.query(0.0, 0.0)[0] == pytest.approx(0.5, abs=1e-9)  # the crate
    # Cumulative: the next delta (the crate gone, another zone) replaces it whole.
    rig.probe.publish_latched(
        T.field_delta, _zone_delta(3, base, ("cone", box(-1.0, 0.8, 1.0, 1.0)))
    )
    rig.clock.advance(0.0)
    assert rig.node.field_version == 3
    assert rig.node.field.query(0.0, 0.0)[0] == pytest.approx(0.8, abs=1e-9)
    rig.probe.publish_latched(
        T.field_delta, _zone_delta(2, base, ("crate", box(0.5, -0.5, 1.0, 0.5)))
    )
    rig.clock.advance(0.0)
    assert (rig.node.field_version, rig.node.counts["old"]) == (3, 1)
    rig.run(0.03, x=0.0, y=0.0, u_ref=(0.3, 0.0))
    assert rig.node.mode is FilterMode.FILTERING


def test_a_delta_on_a_missing_base_keeps_the_field_and_waits_for_the_base() -> None:
    rig = Rig()
    rig.start()
    old = wall_field(1.0)  # the field in use: another base
    rig.field(encode(FieldMsg.from_data(1, old.to_bytes(), seq=1)))
    rig.clock.advance(0.0)
    queries = rig.node.counts["field_queries"]
    base = wall_field()
    rig.probe.publish_latched(
        T.field_delta, _zone_delta(5, base, ("crate", box(0.5, -0.5, 1.0, 0.5)))
    )
    rig.clock.advance(0.0)
    assert rig.node.counts["delta_no_base"] == 1
    assert rig.node.counts["field_queries"] == queries + 1  # asks for the whole field
    assert rig.node.field is not None
    assert rig.node.field_version == 1
    assert rig.node.field.query(0.0, 0.0)[0] == pytest.approx(1.0, abs=1e-9)  # kept
    rig.field(encode(FieldMsg.from_data(4, base.to_bytes(), seq=4)))  # the base arrives
    rig.clock.advance(0.0)
    assert rig.node.field_version == 5  # the held delta applied on it
    assert rig.node.field.query(0.0, 0.0)[0] == pytest.approx(0.5, abs=1e-9)
    # A delta whose checksum does not cover its base + data is rejected.
    good = decode(_zone_delta(6, base), FieldDeltaMsg).model_dump()
    bad = msgpack.packb(["field_delta", {**good, "base_checksum": "0" * 64}], use_bin_type=True)
    rejected = rig.node.counts["rejected"]
    rig.probe.publish_latched(T.field_delta, bad)
    rig.clock.advance(0.0)
    assert rig.node.counts["rejected"] == rejected + 1
    assert rig.node.field_version == 5


def test_a_delta_built_for_a_smaller_reach_than_the_filters_is_refused() -> None:
    cfg = CONFIG.replace(v_max_mps=0.5)  # the paper's filter with a speed bound: finite reach
    rig = Rig(cfg)
    rig.start()
    base = wall_field()
    rig.field(encode(FieldMsg.from_data(1, base.to_bytes(), seq=1)))
    rig.clock.advance(0.0)
    own = rig.node.core.reach_m(base)
    assert 1.0 < own < 2.0  # ε + m_f + γ + (1 + β)V/a + L
    crate = ("crate", box(-1.5, -0.5, -1.0, 0.5))
    rejected = rig.node.counts["rejected"]
    rig.probe.publish_latched(T.field_delta, _zone_delta(2, base, crate, reach_m=0.5 * own))
    rig.clock.advance(0.0)
    assert rig.node.counts["rejected"] == rejected + 1
    assert rig.node.field_version == 1
    assert rig.node.field is not None
    assert rig.node.field.checksum == base.checksum  # the field in use is kept, but
    # it may lack what the refused one has (the crate): the filter stops until it can use one
    rig.run(0.05, x=1.2, y=0.0, u_ref=(-0.3, 0.0))
    assert rig.node.mode is FilterMode.FIELD_REFUSED
    assert rig.last == (0.0, 0.0)
    rig.probe.publish_latched(T.field_delta, _zone_delta(3, base, crate, reach_m=own))
    rig.clock.advance(0.0)
    rig.run(0.05, x=1.2, y=0.0, u_ref=(-0.3, 0.0))
    assert rig.node.mode is FilterMode.FILTERING
    assert rig.node.field_version == 3
    assert rig.node.field is not None
    assert rig.node.field.reach_m == own
    assert rig.node.field.query(-0.5, 0.0)[0] == pytest.approx(0.5, abs=1e-9)  # the crate
