"""A restarted EDF server whose versions start lower (another host, a reboot) or higher, and
two live servers at once: which field the safety filter holds (safenav.versions.VersionGate)."""

from __future__ import annotations

from robot.safety_filter.config import SafetyFilterConfig
from robot.safety_filter.node import SafetyFilterNode
from safenav.bus import MemoryNetwork
from safenav.field import DistanceField
from safenav.messages import FieldMsg, decode
from services.edf_server.config import EdfServerConfig
from services.edf_server.node import EdfServerNode
from services.external_sensor.config import ExternalSensorConfig
from services.external_sensor.node import ExternalSensorNode

BOX = [[1.0, 3.0], [1.5, 3.0], [1.5, 3.5], [1.0, 3.5]]
INSIDE = (1.25, 3.25)


def _d_inside(msg: FieldMsg) -> float:
    return DistanceField.from_bytes(msg.data).query(*INSIDE)[0]


def _run(
    room_map: dict[str, object], second_first_version: int, keep_first: bool
) -> tuple[SafetyFilterNode, list[tuple[float, int | None]], EdfServerNode, EdfServerNode]:
    net = MemoryNetwork(latency_s=0.005)
    sensor = ExternalSensorNode(
        net.bus("sensor"),
        ExternalSensorConfig.from_dict({"zones": [{"zone_id": "box", "polygon": BOX}]}),
    )
    edf_config = EdfServerConfig.from_dict({"map": room_map})
    edf1 = EdfServerNode(net.bus("edf1"), edf_config, first_version=1_000_000, origin="first")
    filt = SafetyFilterNode(net.bus("robot"), SafetyFilterConfig.from_dict({}), offload=False)
    for node in (sensor, edf1, filt):
        node.start()
    net.clock.run_until(1.0)
    assert filt.field_version is not None
    assert filt.field_version > 1_000_000
    if not keep_first:
        edf1.close()  # its host went away
    # The second server: another host, or this one rebooted: its versions start far lower.
    edf2 = EdfServerNode(
        net.bus("edf2"), edf_config, first_version=second_first_version, origin="second"
    )
    edf2.start()
    held: list[tuple[float, int | None]] = []
    t = 1.0
    while t < 9.0:
        t += 0.05
        net.clock.run_until(t)
        held.append((t, filt.field_version))
    return filt, held, edf1, edf2


def test_a_server_restarted_with_lower_versions_is_taken_once_the_old_one_is_silent(
    room_map: dict[str, object],
) -> None:
    filt, held, _edf1, _edf2 = _run(room_map, second_first_version=10, keep_first=False)
    assert held[-1][1] == 11  # the restarted server's field with the zone, v11
    t_switch = next(t for t, v in held if v == 11)
    # the old one was last heard at ≤ 1.0 s (it re-sends every second): 3 s of silence
    assert 3.0 <= t_switch <= 4.2, t_switch
    assert filt.counts["origin_changes"] == 1
    assert filt.field_msg is not None
    assert _d_inside(filt.field_msg) < 0.05  # it has the zone


def test_two_live_servers_do_not_make_the_filter_flip_to_lower_versions(
    room_map: dict[str, object],
) -> None:
    filt, held, edf1, _edf2 = _run(room_map, second_first_version=10, keep_first=True)
    assert {v for _t, v in held} == {edf1.version}  # the one it hears, all along
    assert filt.counts["origin_changes"] == 0


def test_a_server_restarted_with_higher_versions_is_taken_at_once(
    room_map: dict[str, object],
) -> None:
    filt, held, _edf1, edf2 = _run(room_map, second_first_version=2_000_000, keep_first=False)
    assert held[-1][1] == edf2.version == 2_000_001
    t_switch = next(t for t, v in held if v == edf2.version)
    assert t_switch < 1.5
    assert filt.counts["origin_changes"] == 0
    published = decode(edf2.payload, FieldMsg)
    assert published.origin == "second"
