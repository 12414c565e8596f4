"""The one mapping from bus samples to recorded / served channels (safenav.ros2.channels):
the topic, the schema, the CDR, the stamp of a sample's ROS form, and the views."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from shapely.geometry import Polygon

from safenav.field import DistanceField
from safenav.messages import (
    REGISTRY,
    FieldDeltaMsg,
    FieldMsg,
    FilterMode,
    FilterStatus,
    FilterStep,
    Path,
    Pose2D,
    TruePose,
    VelocityCommand,
    Zone,
    ZoneList,
)
from safenav.ros2 import channels, wire
from safenav.ros2.channels import Out, Scene
from safenav.topics import Topics

T = Topics("r1")
RES = 0.05
SPILL = [(4.0, 2.0), (5.0, 2.0), (5.0, 3.0), (4.0, 3.0)]


def _room() -> DistanceField:
    """A 10 m × 6 m room with 10 cm walls."""
    g = np.zeros((120, 200), dtype=bool)
    g[:2, :] = g[-2:, :] = True
    g[:, :2] = g[:, -2:] = True
    return DistanceField.from_occupancy(g, resolution=RES, origin=(0.0, 0.0))


def _status(**kw: Any) -> FilterStatus:
    cfg = {"epsilon_m": 0.25, "gamma_m": 0.29, "beta": 0.95}
    return FilterStatus(mode=FilterMode.FILTERING, config=cfg, **kw)


def _read(o: Out) -> Any:
    """Serialize one output and read it back from its schema text alone (as a viewer does)."""
    data = channels.serialize(o.obj, o.ros_type)
    return channels.schema_reader(o.ros_type, channels.schema(o.ros_type).decode())(data)


def _by_topic(outs: list[Out]) -> dict[str, Any]:
    return {o.topic: _read(o) for o in outs}


def _cell(grid: Any, x: float, y: float) -> int:
    info = grid.info
    i = int((y - info.origin.position.y) / info.resolution)
    j = int((x - info.origin.position.x) / info.resolution)
    return int(np.asarray(grid.data).reshape(info.height, info.width)[i, j])


def test_every_view_names_a_registered_message_and_a_declared_topic() -> None:
    names = {t.name for t in Topics.declared()}
    for v in channels.VIEWS:
        assert v.source in REGISTRY.values()
        assert v.on is None or v.on in names
        assert v.at is None or v.at in names
        # its own channel: under its source's key, or a name of its own, or the key of a
        # topic whose message has no ROS form of its own there
        own = v.at is not None and channels.TO_ROS[getattr(Topics, v.at).message] is None
        assert v.suffix.startswith("/") or v.name is not None or own
        channels.schema(v.ros_type)  # its schema exists (safenav's own type included)
    made = [v.topic(getattr(T, v.on or v.at or "pose_estimate"), "r1") for v in channels.VIEWS]
    recording = Scene(recording=True)
    assert recording.recording
    assert not Scene().recording
    assert len({(t, v.on, v.source) for t, v in zip(made, channels.VIEWS, strict=True)}) == len(
        made
    )


def test_a_robot_gets_its_disc_footprints_arrows_and_status_numbers() -> None:
    sc = Scene()
    assert sc.convert(T.pose_estimate, Pose2D(x_m=1.0, y_m=2.0)) != []
    # before the filter reported ε and γ: the estimate's own channel only
    assert {o.topic for o in sc.convert(T.pose_estimate, Pose2D(x_m=1.0, y_m=2.0))} == {
        "/" + T.pose_estimate
    }
    st = _by_topic(sc.convert(T.filter_status, _status(h_m=0.4, slack=0.01, field_version=3)))
    state = st[f"/{T.filter_status}/state"]
    assert (state.mode, state.mode_code) == (
        "filtering",
        list(FilterMode).index(FilterMode.FILTERING),
    )
    assert (state.h_m, state.slack, state.field_version) == (0.4, 0.01, 3)
    assert (state.epsilon_m, state.gamma_m) == (0.25, 0.29)
    assert math.isnan(state.pose_age_s)  # none reported: NaN, which a plot leaves out
    est = _by_topic(sc.convert(T.pose_estimate, Pose2D(x_m=1.0, y_m=2.0, stamp_s=7.5)))
    disc = est[f"/{T.pose_estimate}/epsilon"]
    assert (disc.pose.position.x, disc.pose.position.y) == (1.0, 2.0)
    assert disc.scale.x == pytest.approx(0.5)  # diameter 2ε
    assert disc.header.frame_id == "map"
    assert (disc.header.stamp.sec, disc.header.stamp.nanosec) == (7, 500_000_000)
    ring = est[f"/{T.pose_estimate}/footprint"]
    radii = [math.hypot(p.x - 1.0, p.y - 2.0) for p in ring.points]
    assert radii == pytest.approx([0.29] * len(radii))
    true = _by_topic(sc.convert(T.pose_true, TruePose(x_m=1.2, y_m=2.1)))
    assert true[f"/{T.pose_true}/footprint"].scale.x == pytest.approx(0.58)
    for key, vx in ((T.cmd_ref, 0.5), (T.cmd_safe, 0.2)):
        cmd = _by_topic(sc.convert(key, VelocityCommand(vx_mps=vx, vy_mps=-0.1)))
        arrow = cmd[f"/{key}/arrow"]
        tail, tip = arrow.points
        assert (tail.x, tail.y) == (1.0, 2.0)  # from x̂
        assert (tip.x, tip.y) == pytest.approx((1.0 + vx, 2.0 - 0.1))  # 1 m per m/s
    other = Topics("r2")  # another robot: its own state (no estimate yet: no arrow)
    assert {
        o.topic for o in sc.convert(other.cmd_safe, VelocityCommand(vx_mps=0.1, vy_mps=0.0))
    } == {"/" + other.cmd_safe}


def test_the_field_grid_follows_base_and_deltas_and_skips_resends() -> None:
    base = _room()
    with_zone = base.with_zone_parts([base.zone_part("spill", Polygon(SPILL))])
    whole = FieldMsg.from_data(1, base.to_bytes())
    delta = FieldDeltaMsg.from_data(2, 1, base.checksum, with_zone.zone_delta_bytes())
    sc = Scene()
    # the delta first (a late viewer's history can deliver it before the base): held
    assert sc.convert(T.field_delta, delta) == []
    outs = sc.convert(T.field, whole)
    got = _by_topic(outs)
    assert set(got) == {f"/{T.field}/grid", channels.MAP_TOPIC}
    assert all(o.latched for o in outs)
    grid, mp = got[f"/{T.field}/grid"], got[channels.MAP_TOPIC]
    assert (grid.info.width, grid.info.height) == (200, 120)
    assert grid.info.resolution == pytest.approx(RES)  # float32 on the wire
    assert _cell(grid, 4.5, 2.5) == 100  # the held delta was applied: the spill is in
    assert _cell(grid, 0.02, 3.0) == 100  # a wall
    assert _cell(grid, 7.5, 3.0) == 0  # ≥ 2 m from everything
    assert 0 < _cell(grid, 2.0, 1.0) < 100  # 0.9 m from the bottom wall: 100·(1 − d/2)
    assert _cell(mp, 4.5, 2.5) == 0  # the map has no zones
    assert _cell(mp, 0.02, 3.0) == 100
    assert sc.convert(T.field, whole) == []  # the EDF server's re-send: nothing new
    assert sc.convert(T.field_delta, delta) == []
    gone = FieldDeltaMsg.from_data(3, 1, base.checksum, base.zone_delta_bytes())
    after = _by_topic(sc.convert(T.field_delta, gone))
    assert set(after) == {f"/{T.field}/grid"}  # a delta changes the grid, not the map
    assert _cell(after[f"/{T.field}/grid"], 4.5, 2.5) < 100


def test_a_large_field_is_sampled_on_a_coarser_grid() -> None:
    g = np.zeros((2500, 2500), dtype=bool)
    g[:4, :] = True
    f = DistanceField.from_occupancy(g, resolution=RES, origin=(-5.0, 3.0))
    cells, r = channels.field_cells(f)
    assert max(cells.shape) <= channels.FIELD_GRID_MAX_CELLS
    assert r == pytest.approx(3 * RES)
    assert cells.shape == (833, 833)  # inside the field's box
    assert cells[0, 0] == 100  # the wall along the bottom
    assert cells[400, 400] == 0


def test_zones_are_outlines_after_a_deleteall() -> None:
    sc = Scene()
    zl = ZoneList(zones=[Zone(zone_id="spill", polygon=SPILL)])
    got = _by_topic(sc.convert(T.zones, zl))
    arr = got[f"/{T.zones}/markers"]
    first, outline = arr.markers
    assert first.action == 3  # DELETEALL: a zone removed from the list disappears
    assert outline.ns == "spill"
    pts = [(p.x, p.y) for p in outline.points]
    assert pts == [*SPILL, SPILL[0]]  # closed
    assert (
        len(_by_topic(sc.convert(T.zones, ZoneList(zones=[])))[f"/{T.zones}/markers"].markers) == 1
    )


def test_a_bad_sample_is_counted_not_raised() -> None:
    sc = Scene()
    bad = FieldMsg.from_data(1, b"not a field")
    assert sc.convert(T.field, bad) == []
    assert sc.failed == {"FieldMsg": 1}
    assert sc.convert(T.path, Path(poses=[(0.0, 0.0), (1.0, 1.0)]))[0].latched


def test_only_wanted_channels_are_built_but_every_sample_updates_the_state() -> None:
    sc = Scene()
    nothing: set[str] = set()
    # only the filter's config: latched (written once, when it changes)
    assert [o.topic for o in sc.convert(T.filter_status, _status(), nothing.__contains__)] == [
        f"/{T.filter_status}/config"
    ]
    assert sc.convert(T.filter_status, _status(), nothing.__contains__) == []
    assert sc.convert(T.pose_estimate, Pose2D(x_m=3.0, y_m=1.0), nothing.__contains__) == []
    arrow = f"/{T.cmd_safe}/arrow"
    outs = sc.convert(T.cmd_safe, VelocityCommand(vx_mps=0.5, vy_mps=0.0), {arrow}.__contains__)
    assert [o.topic for o in outs] == [arrow]
    tail = _read(outs[0]).points[0]
    assert (tail.x, tail.y) == (3.0, 1.0)  # the estimate nobody watched still placed it
    disc = f"/{T.pose_estimate}/epsilon"
    outs = sc.convert(T.pose_estimate, Pose2D(x_m=3.0, y_m=1.0), {disc}.__contains__)
    assert _read(outs[0]).scale.x == pytest.approx(0.5)  # ε from the unwatched status
    # a latched topic's channels are always built: a later viewer needs their last message
    path = sc.convert(T.path, Path(poses=[(0.0, 0.0), (1.0, 0.0)]), nothing.__contains__)
    assert [o.topic for o in path] == [f"/{T.path}"]


def test_a_pose_becomes_one_stamped_sample_on_its_keys_channel() -> None:
    msg = Pose2D(x_m=1.5, y_m=-2.0, yaw_rad=0.3, seq=4, stamp_s=12.25)
    (s,) = channels.samples(T.pose_estimate, msg)  # alone: no ε, γ yet, so no disc
    assert s.topic == "/safenav/r1/pose/estimate" == channels.channel_topic(T.pose_estimate)
    assert s.ros_type == "geometry_msgs/msg/PoseWithCovarianceStamped"
    assert s.publish_time_ns == 12_250_000_000
    back = wire.deserialize(s.data, s.ros_type)
    assert (back.pose.pose.position.x, back.pose.pose.position.y) == (1.5, -2.0)
    assert back.header.frame_id == "map"
    text = channels.schema(s.ros_type).decode()
    assert "geometry_msgs/Pose pose" in text  # the .msg text with its dependencies
    assert "MSG: geometry_msgs/Point" in text


def test_a_zone_list_gives_one_polygon_per_zone_and_its_outlines() -> None:
    sq = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]
    zl = ZoneList(zones=[Zone(zone_id="a", polygon=sq), Zone(zone_id="b", polygon=sq)])
    out = channels.samples(T.zones, zl)
    assert [(s.topic, s.ros_type) for s in out] == [
        ("/safenav/site/zones", "geometry_msgs/msg/PolygonStamped"),
        ("/safenav/site/zones", "geometry_msgs/msg/PolygonStamped"),
        ("/safenav/site/zones/markers", channels.MARKER_ARRAY),
    ]
    assert channels.recorded(FieldMsg)  # a field has no ROS form of its own, but views
    assert channels.samples(T.field, FieldMsg.from_data(1, b"\x00" * 8)) == []  # not a field


def test_the_filter_config_is_a_latched_json_channel_written_when_it_changes() -> None:
    sc = Scene()
    chan = f"/{T.filter_status}/config"
    first = [o for o in sc.convert(T.filter_status, _status()) if o.topic == chan]
    assert len(first) == 1
    assert first[0].latched
    assert json.loads(_read(first[0]).data) == {"beta": 0.95, "epsilon_m": 0.25, "gamma_m": 0.29}
    assert [o for o in sc.convert(T.filter_status, _status()) if o.topic == chan] == []
    changed = FilterStatus(mode=FilterMode.FILTERING, config={"epsilon_m": 0.3})
    assert [o.topic for o in sc.convert(T.filter_status, changed) if o.topic == chan] == [chan]


def test_a_recording_also_gets_the_fields_data_and_a_live_view_does_not() -> None:
    base = _room()
    whole = FieldMsg.from_data(1, base.to_bytes(), origin="o1")
    with_zone = base.with_zone_parts([base.zone_part("spill", Polygon(SPILL))])
    delta = FieldDeltaMsg.from_data(2, 1, base.checksum, with_zone.zone_delta_bytes())
    live, rec = Scene(), Scene(recording=True)
    assert {o.topic for o in live.convert(T.field, whole)} == {f"/{T.field}/grid", "/map"}
    got = _by_topic(rec.convert(T.field, whole))
    assert set(got) == {f"/{T.field}/grid", "/map", f"/{T.field}"}
    data = got[f"/{T.field}"]
    assert (data.version, data.origin, data.checksum) == (1, "o1", whole.checksum)
    assert DistanceField.from_bytes(bytes(data.data)).checksum == base.checksum
    assert rec.convert(T.field, whole) == []  # a re-send: written once
    d = _by_topic(rec.convert(T.field_delta, delta))[f"/{T.field_delta}"]
    assert base.with_zone_delta(bytes(d.data)).checksum == with_zone.checksum
    assert d.base_checksum == base.checksum
    assert f"/{T.field_delta}" not in {o.topic for o in live.convert(T.field_delta, delta)}


def test_a_filter_step_has_its_ros_form_with_nan_where_no_step_ran() -> None:
    ran = FilterStep(
        mode=FilterMode.FILTERING, command_seq=7, x_m=1.25, y_m=-0.5, pose_seq=3,
        pose_age_s=0.0125, ref=(0.3, -0.1), v_now=(0.1, 0.0), v_now_age_s=0.02, field_version=4,
        field_swaps=2,
        stamp_s=12.5,
    )  # fmt: skip
    (o,) = channels.to_ros(ran)
    m = channels.schema_reader(o[0], channels.schema(o[0]).decode())(channels.serialize(o[1], o[0]))
    assert (m.mode, m.command_seq, m.stepped, m.x_m, m.y_m) == ("filtering", 7, True, 1.25, -0.5)
    assert (m.pose_age_s, m.ref_vx_mps, m.ref_vy_mps, m.has_v_now) == (0.0125, 0.3, -0.1, True)
    assert (m.v_now_vx_mps, m.v_now_age_s) == (0.1, 0.02)
    assert (m.field_version, m.field_swaps, m.pose_seq) == (4, 2, 3)
    (o,) = channels.to_ros(FilterStep(mode=FilterMode.NO_FIELD, command_seq=1))
    assert math.isnan(o[1].x_m)
    assert not o[1].stepped
    assert o[1].field_version == -1
