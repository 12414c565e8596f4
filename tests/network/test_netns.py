"""The onboard filter across a real (namespaced) network with OS-level faults.

Edge namespace: the Zenoh router and the EDF server (Fig. 1 room map).
Robot namespace: the safety filter (peer: connected to the edge router over
the veth, listening on the robot's own loopback) and a probe standing in for
the world and the follower (peer on the robot's loopback): it publishes a
fixed x̂ 0.6 m above the bottom wall and u_ref straight at that wall, and
records every FilterStatus and u_safe. Faults are applied by the OS on the
edge end of the link (iptables statistic drops and tbf here, netem where the
kernel has it). Skips without root or ``ip netns``, and the tests that drop packets skip
without netem and iptables (the reason says what to install).
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.network.netns import NetnsLab, read_probe, unavailable_reason

log = logging.getLogger(__name__)
pytestmark = [pytest.mark.network, pytest.mark.slow, pytest.mark.timeout(180)]

PROBE = str(Path(__file__).with_name("netns.py"))
SCENARIO = str(Path(__file__).resolve().parents[2] / "sim" / "scenarios" / "fig1_room.yaml")
ROUTER_PORT = 7447
ROBOT_PORT = 7448
POSE = (1.0, 0.6)  # m: h = d − γ ≈ 0.6 − 0.29 at the bottom wall of fig1_room
REF = (0.0, -0.4)  # m/s: straight at the wall; unfiltered, it would hit it
#: s; the scenario's 0.5 s tripped on scheduling stalls of this loaded 2-core machine
POSE_TIMEOUT_S = 1.0
Record = dict[str, object]


#: The certified filter on a base with inertia, as a filter node config (--config).
CERTIFIED = (
    "constraint: ball\nbeta: 0.0\nlatency_aware: true\nbraking: true\nv_max_mps: 0.6\n"
    "plant: {model: first_order_lag, tau_s: 0.3, accel_max_mps2: 0.5}\n"
)


@pytest.fixture(params=("paper", "certified"))
def lab(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[NetnsLab]:
    """The lab; its filter runs the paper's filter, or the certified one."""
    if reason := unavailable_reason():
        pytest.skip(reason)
    config = None
    if request.param == "certified":
        config = tmp_path / "certified.yaml"
        config.write_text(CERTIFIED)
    with NetnsLab(tmp_path / "logs", filter_config=config) as lab:
        yield lab


def _start(lab: NetnsLab, out: Path) -> None:
    router = f"tcp/{lab.ip('edge')}:{ROUTER_PORT}"
    local = f"tcp/127.0.0.1:{ROBOT_PORT}"
    lab.start_module("edge", "router", "safenav.router", ["--listen", router])
    lab.start_module(
        "edge",
        "edf_server",
        "services.edf_server",
        ["--mode", "client", "--connect", router, "--scenario", SCENARIO],
    )
    lab.start_module(
        "robot",
        "safety_filter",
        "robot.safety_filter",
        [
            *("--mode", "peer", "--connect", router, "--listen", local),
            *("--scenario", SCENARIO, "--pose-timeout", str(POSE_TIMEOUT_S)),
            *(("--config", str(lab.filter_config)) if lab.filter_config is not None else ()),
        ],
    )
    args = ["--connect", local, "--out", str(out)]
    args += ["--x", str(POSE[0]), "--y", str(POSE[1]), "--vx", str(REF[0]), "--vy", str(REF[1])]
    lab.start("robot", "probe", [sys.executable, PROBE, "probe", *args])


def _wait(
    out: Path, pred: Callable[[list[Record]], bool], timeout_s: float, lab: NetnsLab
) -> list[Record]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        recs = read_probe(out)
        if pred(recs):
            return recs
        if dead := lab.group.dead():
            pytest.fail(f"{dead[0].name} exited {dead[0].proc.returncode}: see {dead[0].log_path}")
        time.sleep(0.1)
    statuses = [r for r in read_probe(out) if r["kind"] == "status"]
    pytest.fail(f"timed out after {timeout_s:g} s; last status: {statuses[-1:]}")


def _statuses(recs: list[Record], since_s: float = 0.0) -> list[Record]:
    return [r for r in recs if r["kind"] == "status" and float(str(r["t_s"])) >= since_s]


def _safe(recs: list[Record], since_s: float = 0.0) -> list[Record]:
    return [r for r in recs if r["kind"] == "safe" and float(str(r["t_s"])) >= since_s]


def _has_field(recs: list[Record]) -> bool:
    return any(r["mode"] == "filtering" and r["field_version"] is not None for r in _statuses(recs))


def _last(recs: list[Record]) -> float:
    """Probe time of the newest record, s."""
    return float(str(recs[-1]["t_s"])) if recs else 0.0


def _now(out: Path) -> float:
    return _last(read_probe(out))


def _assert_filtering(recs: list[Record], since_s: float) -> None:
    """Every status since ``since_s`` is filtering with a field, and u_safe is filtered."""
    st = _statuses(recs, since_s)
    assert len(st) >= 5, f"only {len(st)} statuses since t = {since_s:.1f} s"
    assert {r["mode"] for r in st} == {"filtering"}
    assert all(r["field_version"] is not None for r in st)
    cmds = _safe(recs, since_s)
    assert len(cmds) >= 10
    # the filter holds the robot off the wall: never the unfiltered 0.4 m/s at it
    assert all(float(str(c["vy_mps"])) > REF[1] + 0.2 for c in cmds), cmds[-3:]


def test_filter_gets_the_field_across_namespaces(lab: NetnsLab, tmp_path: Path) -> None:
    out = tmp_path / "probe.jsonl"
    t = time.monotonic()
    _start(lab, out)
    recs = _wait(out, _has_field, 60.0, lab)
    log.info("field across the veth after %.2f s (from launch)", time.monotonic() - t)
    t_field = _now(out)
    recs = _wait(out, lambda r: _last(r) > t_field + 2.0, 10.0, lab)
    _assert_filtering(recs, t_field + 0.5)


def test_lossy_rate_limited_edge_link_still_delivers_the_field(
    lab: NetnsLab, tmp_path: Path
) -> None:
    if reason := lab.drops_unavailable():
        pytest.skip(reason)
    applied = lab.shape(loss=0.2, rate_kbit=2000)
    log.info("edge link: %s", applied)
    out = tmp_path / "probe.jsonl"
    t = time.monotonic()
    _start(lab, out)
    _wait(out, _has_field, 90.0, lab)
    log.info("field over the lossy link after %.2f s (from launch)", time.monotonic() - t)
    t_field = _now(out)
    recs = _wait(out, lambda r: _last(r) > t_field + 3.0, 10.0, lab)
    _assert_filtering(recs, t_field + 0.5)


def test_partition_keeps_last_field_and_stale_pose_still_stops(
    lab: NetnsLab, tmp_path: Path
) -> None:
    if reason := lab.drops_unavailable():
        pytest.skip(reason)
    out = tmp_path / "probe.jsonl"
    _start(lab, out)
    _wait(out, _has_field, 60.0, lab)
    log.info("partition: %s", lab.partition())
    t_cut = _now(out)
    # the edge is gone: the pose source is onboard, so the filter keeps filtering
    recs = _wait(out, lambda r: _last(r) > t_cut + 4.0, 15.0, lab)
    _assert_filtering(recs, t_cut + 0.2)
    st = _statuses(recs, t_cut + 0.2)
    # the field it held once the cut settled (the spill's delta may have come just before
    # the cut: the version is taken then, not when the filter first had a field)
    before = [r for r in _statuses(recs) if float(str(r["t_s"])) < t_cut + 0.2]
    assert {r["field_version"] for r in st} == {before[-1]["field_version"]}
    ages = [float(str(r["field_age_s"])) for r in st if r["field_age_s"] is not None]
    log.info("field age during the partition: %.2f → %.2f s", ages[0], ages[-1])
    # the robot's own pose going stale still stops it, partition or not
    out.with_name(out.name + ".stop_pose").touch()
    t_stop = _now(out)
    recs = _wait(
        out,
        lambda r: any(s["mode"] == "stale_pose" for s in _statuses(r, t_stop)),
        5.0,
        lab,
    )
    t_stale = next(
        float(str(s["t_s"])) for s in _statuses(recs, t_stop) if s["mode"] == "stale_pose"
    )
    log.info("stale_pose %.2f s after the pose stopped", t_stale - t_stop)
    recs = _wait(out, lambda r: _last(r) > t_stale + 1.0, 5.0, lab)
    after = _safe(recs, t_stale + 0.1)
    assert after, "no u_safe after the pose went stale"
    assert all(c["vx_mps"] == 0.0 and c["vy_mps"] == 0.0 for c in after)
    assert t_stale - t_stop < POSE_TIMEOUT_S + 1.5  # + a status period + scheduling slack


def test_without_netem_and_iptables_the_drop_tests_skip_saying_what_to_install(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """On a machine without iptables (and a kernel without netem) the tests that drop packets
    skip with the reason, instead of failing with ``exec of "iptables" failed``."""
    import shutil

    lab = NetnsLab(tmp_path / "logs")  # not set up: no namespace is made
    real = shutil.which
    monkeypatch.setattr(shutil, "which", lambda c: None if c == "iptables" else real(c))
    reason = lab.drops_unavailable()
    assert reason is not None
    assert "apt-get install iptables" in reason
    lab.netem = True  # netem drops packets itself: iptables is not needed
    assert lab.drops_unavailable() is None
    monkeypatch.setattr(shutil, "which", lambda c: "/usr/sbin/" + c)
    lab.netem = False
    assert lab.drops_unavailable() is None
