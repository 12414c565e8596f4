"""``safenav up --secure`` and ``--record`` end to end: real processes over loopback Zenoh.

- ``--secure``: the default scenario (fig1_room) runs to the goal with every
  service, the router (mTLS + access control) and the monitor on their own
  certificates, created on the fly; no true-state violation.
- ``--record``: the MCAP written during a run reads back with ROS 2 schemas,
  the stack's topics and plausible counts, and one decoded message.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader

from app import stack, up
from safenav.ros2 import wire
from safenav.topics import Topics
from sim.scenario import SCENARIO_DIR

pytestmark = [pytest.mark.network, pytest.mark.slow, pytest.mark.timeout(300)]

T = Topics("r1")


def _read_mcap(path: Path) -> tuple[dict[str, int], dict[str, str], bytes | None, float]:
    """Counts and schema names by topic, the last cmd_vel/safe payload, and the time (s)
    from the first to the last cmd_vel/safe (the filter's life in the recording)."""
    counts: dict[str, int] = {}
    schemas: dict[str, str] = {}
    last_cmd: bytes | None = None
    cmd_ns: list[int] = []
    with path.open("rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            assert schema is not None
            assert schema.encoding == "ros2msg"
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            schemas[channel.topic] = schema.name
            if channel.topic == "/" + T.cmd_safe:
                last_cmd = message.data
                cmd_ns.append(message.log_time)
    span_s = (max(cmd_ns) - min(cmd_ns)) * 1e-9 if cmd_ns else 0.0
    return counts, schemas, last_cmd, span_s


def test_up_secure_runs_the_default_scenario_to_the_goal_under_mtls_and_acl(
    tmp_path: Path,
) -> None:
    """…and records it: the recorder joins the access-controlled router as ``recorder``."""
    certs = tmp_path / "certs"
    mcap = tmp_path / "secure.mcap"
    doc = up.up(None, tmp_path / "up", secure=certs, record=mcap, ready_timeout_s=60.0, echo=False)
    assert (certs / "ca.pem").is_file()  # created because missing
    assert (certs / "launcher.pem").is_file()
    assert doc["outcome"] == "reached"
    assert doc["true_violation"] is False
    assert doc["min_true_h_m"] >= 0.0
    status = doc["filter_status"]
    assert status is not None  # the monitor (identity launcher) heard the filter
    assert status["field_version"] is not None
    for name in stack.SERVICES:  # each service opened its session with its own certificate
        log_text = (tmp_path / "up" / "logs" / f"{name}.log").read_text()
        assert f"mutual TLS as '{name}'" in log_text, name
    log_text = (tmp_path / "up" / "logs" / "recorder.log").read_text()
    assert "mutual TLS as 'recorder'" in log_text
    counts, _, last_cmd, span_s = _read_mcap(mcap)
    for key in (T.pose_estimate, T.pose_true, T.cmd_safe, T.cmd_ref, T.filter_status, T.path):
        assert "/" + key in counts, sorted(counts)  # the ACL let the recorder see everything
    # most of the filter's commands while it ran (fig1_room: filter at 20 Hz); not per
    # doc["time_s"], which includes the start-up before the filter was up
    assert span_s > 5.0  # the robot drives ≈ 15 s
    assert counts["/" + T.cmd_safe] >= 0.5 * 20.0 * span_s
    assert last_cmd is not None


def test_up_record_writes_an_mcap_that_reads_back(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    doc = up.up(
        str(SCENARIO_DIR / "net_corridor.yaml"),
        tmp_path / "up",
        record=out,
        ready_timeout_s=60.0,
        echo=False,
    )
    assert doc["outcome"] == "reached"
    counts, schemas, last_cmd, span_s = _read_mcap(out)
    for key in (T.pose_estimate, T.pose_true, T.cmd_safe, T.cmd_ref, T.filter_status, T.path):
        assert "/" + key in counts, sorted(counts)
    rate = 20.0  # net_corridor: filter at 20 Hz
    assert span_s > 5.0  # the robot drives ≈ 12 s (the world's time adds the start-up)
    assert counts["/" + T.cmd_safe] >= 0.5 * rate * span_s  # most of the filter's commands
    assert schemas["/" + T.cmd_safe] == "geometry_msgs/msg/TwistStamped"
    assert schemas["/" + T.path] == "nav_msgs/msg/Path"
    assert last_cmd is not None
    msg = wire.deserialize(last_cmd, "geometry_msgs/msg/TwistStamped")
    assert msg is not None
    assert abs(msg.twist.linear.x) <= 0.8 + 1e-9  # v_max of the scenario
