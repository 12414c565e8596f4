"""The networked stack under edge faults: real processes over loopback Zenoh.

Each test runs the router and the six services as OS processes (client mode
through the router), injects one fault — a killed service, a dropped pose
stream, delay and loss, a healing partition, a partitioned planner — and
asserts on the robot's TRUE state (the world's record: h = d(x) − γ against
the map and the zones active at t) and on the safety filter's status.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
import yaml
from shapely.geometry import LineString, Point, Polygon

from safenav.field import DistanceField
from safenav.messages import FilterMode
from tests.network.probes import FieldProbe

pytestmark = [pytest.mark.network, pytest.mark.timeout(240)]

EDGE = ("planner", "edf_server", "external_sensor")


def _with_faults(
    tmp_path: Path,
    scenario: Path,
    faults: dict[str, list[dict]],
    *,
    zone_appear_s: float | None = None,
) -> Path:
    """A copy of ``scenario`` (inline map, no files) with a ``faults:`` section (and its
    zones appearing at ``zone_appear_s``)."""
    data = yaml.safe_load(scenario.read_text())
    data["faults"] = faults
    if zone_appear_s is not None:
        for z in data["zones"]:
            z["appear_s"] = zone_appear_s
    out = tmp_path / scenario.name
    out.write_text(yaml.safe_dump(data))
    return out


def test_planner_killed_mid_run_robot_keeps_being_filtered_on_last_path(start_stack, net):
    st = start_stack(net.corridor)
    net.wait_moving(st, 1.0)
    before = st.monitor.filter
    assert before is not None
    assert before.mode is FilterMode.FILTERING
    st.kill("planner")
    t_kill = time.monotonic()
    moved_at_kill = net.moved_m(st)
    net.wait_for_s(st, 3.0)

    after = net.driving_statuses(st, t_kill + 0.2)
    assert len(after) >= 5
    assert "planner" not in st.alive()
    assert all(net.filtering(s) for s in after), [s.mode.value for s in after]
    commands = [s.counts["commands"] for s in after]
    assert commands == sorted(commands)
    assert commands[-1] > before.counts["commands"]
    assert net.moved_m(st) > moved_at_kill + 0.5  # it drives on along the last path

    assert st.wait_done(net.wait_s)
    rec = st.record()
    net.assert_safe(rec)
    assert rec["outcome"] == "reached"


def test_edf_server_killed_filter_keeps_field_and_picks_up_restarted_server(start_stack, net):
    st = start_stack(net.corridor, extra_args={"path_follower": list(net.slow)})
    with FieldProbe(st) as probe:
        net.wait_moving(st, 0.5)
        assert net.field_version(st) is not None
        st.kill("edf_server")
        t_kill = time.monotonic()
        old = probe.heard()  # all the killed server published (the zone may have come)
        net.wait_for_s(st, 2.0)

        during = net.driving_statuses(st, t_kill)
        assert len(during) >= 5
        # The filter keeps the dead server's field: no version but the ones it published.
        assert {s.field_version for s in during} <= set(old), sorted(old)
        assert all(net.filtering(s) for s in during), [s.mode.value for s in during]

        t_restart = st.restart("edf_server")
        assert st.wait_until(lambda _m: (net.field_version(st) or 0) > max(old), net.wait_s)
        assert probe.conflicts == [], f"versions heard with two contents: {probe.conflicts}"
    picked = [
        t
        for t, s in st.monitor.since(st.monitor.filter_history)
        if (s.field_version or 0) > max(old)
    ]
    st.say(f"restarted edf_server's field picked up {picked[0] - t_restart:.2f} s after start")
    net.assert_driving_at(st, picked[0], "the restarted server's field")
    net.wait_for_s(st, 1.0)
    picked_up = net.driving_statuses(st, picked[0])
    assert picked_up
    assert all(net.filtering(s) for s in picked_up), [s.mode.value for s in picked_up]

    assert st.wait_done(net.wait_s)
    rec = st.record()
    net.assert_safe(rec)
    assert rec["outcome"] == "reached"


def test_pose_stream_dropped_filter_stops_within_pose_timeout(start_stack, net):
    st = start_stack(net.corridor, extra_args={"path_follower": list(net.slow)})
    net.wait_moving(st, 0.5)
    # The filter again, now with its pose input cut from 8 s after this restart on
    # (partition windows are seconds since the stack's t0: --fault-t0).
    drop_at_s = st.elapsed_s() + 8.0
    cut = f"safenav/*/pose/estimate:dir=in,partition={drop_at_s:.3f}-100000"
    t_start = st.restart("safety_filter", extra_args=["--fault", cut])
    timeout_s = st.scn.stack.pose_timeout_s
    assert st.wait_until(
        lambda m: (
            m.filter is not None
            and m.filter.mode is FilterMode.STALE_POSE
            and m.filter.stamp_s > t_start
        ),
        net.wait_s,
    )
    stale = st.monitor.filter
    assert stale is not None
    assert stale.pose_age_s is not None
    assert stale.pose_age_s > timeout_s
    last_pose_s = stale.stamp_s - stale.pose_age_s  # when the filter last got x̂
    net.assert_driving_at(st, last_pose_s, "the pose cut")  # the cut, not the run's end
    settle_s = net.settle_s(st, st.scn.filter.v_max_mps or 1.0)
    net.wait_for_s(st, max(2.0, settle_s + 1.0))

    cmds = [c for _t, c in st.monitor.since(st.monitor.cmd_history) if c.stamp_s > t_start]
    moving = [c for c in cmds if c.stamp_s < last_pose_s and (c.vx_mps or c.vy_mps)]
    assert moving, "the restarted filter never drove the robot before the pose was cut"
    after = [c for c in cmds if c.stamp_s > last_pose_s]
    first_zero = next(c for c in after if c.vx_mps == 0.0 and c.vy_mps == 0.0)
    stop_delay_s = first_zero.stamp_s - last_pose_s
    st.say(f"pose stream cut: zero command {stop_delay_s:.3f} s after the last pose")
    assert stop_delay_s <= timeout_s + 2.0 / st.scn.filter.rate_hz + 0.25
    later = [c for c in after if c.stamp_s >= first_zero.stamp_s]
    assert all(c.vx_mps == 0.0 and c.vy_mps == 0.0 for c in later)
    statuses = net.statuses(st, time.monotonic() - 1.5)
    assert statuses
    assert all(s.mode is FilterMode.STALE_POSE for s in statuses)
    # The true robot stands still once the zero commands arrive (and, with inertia, it braked).
    poses = [p for _t, p in st.monitor.since(st.monitor.pose_history)]
    still = [p for p in poses if p.stamp_s > first_zero.stamp_s + settle_s]
    assert len(still) > 10
    spread = max(math.hypot(p.x_m - still[0].x_m, p.y_m - still[0].y_m) for p in still)
    assert spread < 0.01
    rec = st.record()
    net.assert_safe(rec)


def test_delay_and_loss_on_edge_links_run_completes_without_violation(start_stack, net):
    lossy = ["--fault", "safenav/**:delay=0.2,drop=0.2"]
    extra = {name: list(lossy) for name in EDGE}  # lost updates: the default 1 s re-sends repair
    st = start_stack(net.corridor, extra_args=extra)
    assert st.wait_done(net.wait_s + st.scn.run.max_time_s)
    statuses = net.statuses(st, st.t0)
    assert any(net.filtering(s) for s in statuses)
    assert all(s.mode is not FilterMode.INVALID for s in statuses)
    rec = st.record()
    net.assert_safe(rec)
    assert rec["outcome"] == "reached"


def test_partition_that_heals_stack_recovers_without_restarts(start_stack, net, tmp_path):
    # planner and EDF server cut off from everything from 12 s to 22 s of stack time (a
    # scenario faults: section; windows count from the stack's t0, like the zone timeline),
    # and the zone appears at 18 s inside the window. The window opens late enough for the
    # stack's start-up on a loaded machine (seen: up to 9.5 s), and the slow follower
    # (0.3 m/s, ≈ 27 s of driving) is still on its way when the updates arrive.
    window = (12.0, 22.0)
    rule = {"key_expr": "safenav/**", "partitions": [list(window)]}
    scn = _with_faults(
        tmp_path, net.corridor, {"planner": [rule], "edf_server": [rule]}, zone_appear_s=18.0
    )
    st = start_stack(scn, extra_args={"path_follower": ["--speed", "0.3"]})
    assert st.alive_at - st.t0 < window[0] - 1.0, "start-up too slow for the window"
    opens, heal = st.t0 + window[0], st.t0 + window[1]
    # What the stack held when the window opened, taken from every message before it: a
    # start-up may give more than one plan or field (a zone list heard after the first
    # plan), so "the second one" is not "the one after the heal".
    m = st.monitor
    assert st.wait_until(lambda _m: time.monotonic() >= opens, net.wait_s + window[0])
    v1 = max((v for v in net.held_versions(st, -math.inf, opens) if v is not None), default=0)
    p1 = max((p.plan_id for t, p in m.since(m.path_history) if t < opens), default=0)
    assert v1 > 0, "no field before the window"
    assert p1 > 0, "no path before the window"
    assert st.wait_until(lambda _m: (net.field_version(st) or 0) > v1, net.wait_s)
    assert st.wait_until(lambda m: m.path is not None and m.path.plan_id > p1, net.wait_s)
    t_field = next(t for t, s in m.since(m.filter_history) if (s.field_version or 0) > v1)
    t_path = next(t for t, p in m.since(m.path_history) if p.plan_id > p1)
    st.say(
        f"after the partition: field update {t_field - heal:+.2f} s, "
        f"new path {t_path - heal:+.2f} s after the window's end (stack time)"
    )
    assert t_field >= heal
    assert t_path >= heal
    # Aligned with the stack's clock: the updates follow the heal within a re-send period
    # plus delivery, not at each process's own (later) window end.
    assert t_field < heal + 3.0
    assert t_path < heal + 3.0
    assert st.wait_until(
        lambda m: m.filter is not None and net.filtering(m.filter) and m.filter.stamp_s > t_field,
        net.wait_s,
    )
    net.assert_driving_at(st, t_path, "the new path")
    assert st.restarts == {}
    assert set(st.alive()) >= {"planner", "edf_server", "safety_filter"}

    assert st.wait_done(net.wait_s + st.scn.run.max_time_s)
    rec = st.record()
    net.assert_safe(rec)
    assert rec["outcome"] == "reached"


def test_edf_server_restarted_while_a_zone_is_active_filter_never_loses_the_zone(start_stack, net):
    st = start_stack(net.corridor, extra_args={"path_follower": list(net.slow)})
    zone = st.scn.zones[0]
    inside = Polygon(zone.polygon).representative_point()

    def has_zone(f: DistanceField) -> bool:
        return f.query(inside.x, inside.y)[0] < 0.05

    # Every version either server publishes, whole or as a delta, with its content: the
    # versions with the zone are taken from the messages, never from a status sampled at
    # some moment (a status may still name the map-only field after the zone appeared).
    with FieldProbe(st) as probe:
        assert st.wait_until(
            lambda _m: net.field_version(st) in probe.where(has_zone), net.wait_s
        ), "the filter never held a field with the zone"
        st.kill("edf_server")
        old = probe.heard()  # all the first server published (it is dead)
        t_restart = st.restart("edf_server")
        assert st.wait_until(lambda _m: (net.field_version(st) or 0) > max(old), net.wait_s)
        net.wait_for_s(st, 2.0)
        heard = probe.heard()
        with_zone = probe.where(has_zone)
        assert probe.conflicts == [], f"versions heard with two contents: {probe.conflicts}"
    new = {v for v in heard if v > max(old)}
    assert new, "the restarted server published nothing"
    assert new <= with_zone, sorted((v, v in with_zone) for v in new)
    held = net.held_versions(st, t_restart)
    assert held <= with_zone, (held, sorted(with_zone))
    m = st.monitor
    picked = next(t for t, s in m.since(m.filter_history) if (s.field_version or 0) > max(old))
    net.assert_driving_at(st, picked + 1.0, "the restarted server's field")
    since = net.driving_statuses(st, t_restart)
    assert all(net.filtering(s) for s in since), [s.mode.value for s in since]
    assert st.wait_done(net.wait_s)
    rec = st.record()
    net.assert_safe(rec)
    assert rec["outcome"] == "reached"


def test_zone_appearing_while_planner_partitioned_filter_alone_keeps_robot_out(start_stack, net):
    # The planner's zone input is partitioned for the whole run.
    cut = ["--fault", "safenav/*/zones:dir=in,partition=0-100000"]
    st = start_stack(net.zone_on_route, extra_args={"planner": cut})
    zone_spec = st.scn.zones[0]
    zone = Polygon(zone_spec.polygon)
    assert st.wait_done(net.wait_s + st.scn.run.max_time_s)
    m = st.monitor
    paths = [p for _t, p in m.since(m.path_history)]
    assert paths
    assert all(LineString(p.poses).intersects(zone) for p in paths)  # the planner never knew
    rec = st.record()
    net.assert_safe(rec)  # true h includes the active zone
    gamma = st.scn.filter.gamma_m
    eps = st.scn.filter.epsilon_m
    after = [
        zone.distance(Point(x))
        for t, x in zip(rec["t_s"], rec["x_m"], strict=True)
        if t >= zone_spec.appear_s
    ]
    closest = min(after)
    st.say(f"closest true approach to the zone: {closest:.3f} m (gamma {gamma} m)")
    assert closest >= gamma
    assert closest < gamma + eps + 0.5  # it drove up to the zone along the crossing path
    assert rec["outcome"] == "stuck"
    # Only the filter stopped it: it stands in front of the zone the path runs through.
    assert rec["x_m"][-1][0] < zone.bounds[0]
