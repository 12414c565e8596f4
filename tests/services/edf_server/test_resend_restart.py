"""EDF server: a lost field update is re-sent by default, and a restarted server waits for
the zones so the filter never holds a field without an active zone."""

from __future__ import annotations

from robot.safety_filter.config import SafetyFilterConfig
from robot.safety_filter.node import SafetyFilterNode
from safenav.bus import FaultSpec, FaultyBus, MemoryNetwork
from safenav.field import DistanceField
from safenav.messages import FieldDeltaMsg, FieldMsg, decode
from safenav.topics import Topics
from services.edf_server.config import EdfServerConfig
from services.edf_server.node import EdfServerNode
from services.external_sensor.config import ExternalSensorConfig
from services.external_sensor.node import ExternalSensorNode

T = Topics("r1")
BOX = [[1.0, 3.0], [1.5, 3.0], [1.5, 3.5], [1.0, 3.5]]
INSIDE = (1.25, 3.25)


def _d_inside(msg: FieldMsg) -> float:
    return DistanceField.from_bytes(msg.data).query(*INSIDE)[0]


def test_a_lost_field_update_is_resent_by_default(room_map: dict[str, object]) -> None:
    net = MemoryNetwork(latency_s=0.01)
    config = EdfServerConfig.from_dict({"map": room_map, "zone_wait_s": 0.0})
    assert config.republish_period_s == 1.0
    lossy = FaultyBus(net.bus("edf"), FaultSpec.from_cli(["safenav/*/field:partition=0-0.5"]), 0)
    edf = EdfServerNode(lossy, config, first_version=7)
    got: list[FieldMsg] = []
    net.bus("probe").subscribe(T.field, lambda _k, p: got.append(decode(p, FieldMsg)))
    edf.start()
    net.clock.run_until(0.9)
    assert got == []
    net.clock.run_until(1.5)
    assert [m.version for m in got] == [7]


def test_the_first_field_waits_for_the_zone_list_and_for_at_most_zone_wait_s(
    room_map: dict[str, object],
) -> None:
    net = MemoryNetwork()
    edf = EdfServerNode(net.bus("edf"), EdfServerConfig.from_dict({"map": room_map}))
    probe = net.bus("probe")
    got: list[FieldMsg] = []
    probe.subscribe(T.field, lambda _k, p: got.append(decode(p, FieldMsg)))
    edf.start()
    net.clock.run_until(4.9)  # no external sensor: nothing yet, no query answered
    assert got == []
    assert probe.query(T.field_query) == []
    assert probe.liveliness_get(T.site_alive_any) == []
    net.clock.run_until(5.1)
    assert edf.ready_reason == "timeout"
    assert {m.version for m in got} == {1}
    assert len(probe.query(T.field_query)) == 1
    assert probe.liveliness_get(T.site_alive_any) == [T.site_alive("edf_server")]


def test_edf_server_restarted_while_a_zone_is_active_filter_never_loses_the_zone(
    room_map: dict[str, object],
) -> None:
    net = MemoryNetwork(latency_s=0.005)
    sensor = ExternalSensorNode(
        net.bus("sensor"),
        ExternalSensorConfig.from_dict({"zones": [{"zone_id": "box", "polygon": BOX}]}),
    )
    edf_config = EdfServerConfig.from_dict({"map": room_map})
    edf1 = EdfServerNode(net.bus("edf1"), edf_config, first_version=100)
    filt = SafetyFilterNode(net.bus("robot"), SafetyFilterConfig.from_dict({}), offload=False)
    published: list[FieldMsg] = []
    net.bus("probe").subscribe(T.field, lambda _k, p: published.append(decode(p, FieldMsg)))
    sensor.start()
    edf1.start()
    filt.start()
    net.clock.run_until(1.0)
    assert filt.field_msg is not None
    assert _d_inside(filt.field_msg) < 0.05  # the zone is in the filter's field
    v_before = filt.field_msg.version
    swaps_before = filt.counts["field_swaps"]

    edf1.close()  # killed
    net.clock.run_until(2.0)
    edf2 = EdfServerNode(net.bus("edf2"), edf_config, first_version=1000)  # higher versions
    edf2.start()
    held: list[FieldMsg] = []
    t = 2.0
    while t < 8.0:
        t += 0.01
        net.clock.run_until(t)
        msg = filt.field_msg
        assert msg is not None
        if not held or held[-1].version != msg.version:
            held.append(msg)
    assert held[-1].version > v_before  # the restarted server was picked up
    # One swap: straight to the restarted server's field with the zone, no map-only one between.
    assert filt.counts["field_swaps"] == swaps_before + 1
    for msg in held:
        assert _d_inside(msg) < 0.05, f"filter held field v{msg.version} without the zone"
    for msg in published:
        assert _d_inside(msg) < 0.05, f"server published field v{msg.version} without the zone"
    assert edf2.ready_reason == "zones"
    sensor.close()
    edf2.close()
    filt.close()


def test_every_field_version_names_one_content_across_whole_fields_deltas_and_a_restart(
    room_map: dict[str, object],
) -> None:
    """What a filter may hold under a version is one field: the whole field and the delta of
    one version (a restarted server sends both), every re-send and a restarted server's
    versions each name one content, and versions rise in the order they are published."""
    net = MemoryNetwork(latency_s=0.005)
    timeline = [
        {"zone_id": "box", "polygon": BOX, "appear_s": 1.0, "expire_s": 6.0},
        {"zone_id": "late", "polygon": [[3.0, 1.0], [3.5, 1.0], [3.5, 1.5]], "appear_s": 2.5},
    ]
    sensor = ExternalSensorNode(
        net.bus("sensor"), ExternalSensorConfig.from_dict({"zones": timeline})
    )
    edf_config = EdfServerConfig.from_dict({"map": room_map})
    heard: list[tuple[str, int, bytes]] = []  # (kind, version, data) in arrival order
    probe = net.bus("probe")
    probe.subscribe(
        T.field, lambda _k, p: heard.append(("whole", (m := decode(p, FieldMsg)).version, m.data))
    )
    probe.subscribe(
        T.field_delta,
        lambda _k, p: heard.append(("delta", (m := decode(p, FieldDeltaMsg)).version, m.data)),
    )
    sensor.start()
    edf1 = EdfServerNode(net.bus("edf1"), edf_config, first_version=100)
    edf1.start()
    net.clock.run_until(3.0)  # map, box, box + late: whole, then deltas, with re-sends
    edf1.close()
    edf2 = EdfServerNode(net.bus("edf2"), edf_config, first_version=1000)
    edf2.start()  # comes up with both zones active: whole + delta of one version
    net.clock.run_until(8.0)  # box expires at 6 s
    sensor.close()
    edf2.close()

    base = DistanceField.from_bytes(next(d for k, _v, d in heard if k == "whole"))
    content: dict[int, set[str]] = {}
    for kind, version, data in heard:
        field = DistanceField.from_bytes(data) if kind == "whole" else base.with_zone_delta(data)
        content.setdefault(version, set()).add(field.checksum)
    assert all(len(c) == 1 for c in content.values()), content
    firsts = list(dict.fromkeys(v for _k, v, _d in heard))  # versions in order of first arrival
    assert firsts == sorted(firsts)
    # map, box, box + late; the restarted server: box + late (whole and delta), late
    assert firsts == [100, 101, 102, 1001, 1002]
    assert {k for k, v, _d in heard if v == 1001} == {"whole", "delta"}
    assert content[1001] == content[102]  # same zones, new server: a new version is allowed
    for server in ([100, 101, 102], [1001, 1002]):  # one server bumps only on a change
        assert len({next(iter(content[v])) for v in server}) == len(server)
