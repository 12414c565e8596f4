"""EDF server node on the in-memory bus and a simulated clock (deterministic, no sleeps)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from safenav.bus import MemoryNetwork
from safenav.field import DistanceField
from safenav.maps import OccupancyMap, save_map_yaml
from safenav.messages import FieldDeltaMsg, FieldMsg, Zone, ZoneList, decode, encode
from safenav.topics import Topics
from services.edf_server.config import EdfServerConfig, load_config
from services.edf_server.node import EdfServerNode

T = Topics("r1")
ZONE = Zone(zone_id="box", polygon=[(1.0, 3.0), (1.5, 3.0), (1.5, 3.5), (1.0, 3.5)])


@pytest.fixture
def net() -> MemoryNetwork:
    return MemoryNetwork()


@pytest.fixture
def node(net: MemoryNetwork, room_map: dict[str, object]) -> EdfServerNode:
    config = EdfServerConfig.from_dict({"map": room_map, "zone_wait_s": 0.0})
    n = EdfServerNode(net.bus("edf"), config, robot="r1", first_version=10)
    n.start()
    net.clock.advance(0.0)
    return n


def _fields(received: list[bytes]) -> list[FieldMsg]:
    return [decode(p, FieldMsg) for p in received]


def test_publishes_a_latched_field_and_declares_liveliness(
    net: MemoryNetwork, node: EdfServerNode
) -> None:
    client = net.bus("filter")
    got: list[bytes] = []
    client.subscribe(T.field, lambda _k, p: got.append(p), history=True)  # late joiner
    net.clock.advance(0.0)
    assert [m.version for m in _fields(got)] == [10]
    assert client.liveliness_get(T.site_alive_any) == [T.site_alive("edf_server")]
    field = DistanceField.from_bytes(_fields(got)[0].data)
    assert field.query(3.0, 2.9)[0] == pytest.approx(0.3, abs=1e-6)  # 0.3 m above the wall


def test_a_zone_change_publishes_a_delta_and_the_query_answers_the_whole_field(
    net: MemoryNetwork, node: EdfServerNode
) -> None:
    sensor, client = net.bus("sensor"), net.bus("filter")
    whole: list[bytes] = []
    deltas: list[bytes] = []
    client.subscribe(T.field, lambda _k, p: whole.append(p), history=True)
    client.subscribe(T.field_delta, lambda _k, p: deltas.append(p))
    net.clock.advance(0.0)
    sensor.publish_latched(T.zones, encode(ZoneList(zones=[ZONE])))
    net.clock.advance(0.0)
    assert [m.version for m in _fields(whole)] == [10]  # only the delta goes out
    (delta,) = [decode(p, FieldDeltaMsg) for p in deltas]
    assert (delta.version, delta.base_version) == (11, 10)
    base = DistanceField.from_bytes(_fields(whole)[0].data)
    assert delta.base_checksum == base.checksum
    sensor.publish_latched(T.zones, encode(ZoneList(zones=[ZONE], seq=2)))  # same set again
    net.clock.advance(0.0)
    assert len(deltas) == 1
    replies = client.query(T.field_query)
    assert len(replies) == 1
    msg = decode(replies[0], FieldMsg)
    assert msg.version == 11
    queried = DistanceField.from_bytes(msg.data)
    applied = base.with_zone_delta(delta.data)
    assert applied.checksum == queried.checksum  # base + delta == the whole field
    d, _ = applied.query(1.25, 2.8)
    assert d == pytest.approx(0.2, abs=1e-6)  # 0.2 m below the zone
    assert len(delta.data) < len(msg.data) / 2


def test_an_undecodable_zone_list_is_rejected_and_the_field_kept(
    net: MemoryNetwork, node: EdfServerNode
) -> None:
    net.bus("bad").publish(T.zones, b"\x00garbage")
    net.clock.advance(0.0)
    assert node.rejected == 1
    assert node.version == 10


def test_a_timed_zone_leaves_the_field_when_it_expires(
    net: MemoryNetwork, node: EdfServerNode
) -> None:
    timed = ZONE.model_copy(update={"appear_s": 1.0, "expire_s": 3.0})
    net.bus("other").publish(T.zones, encode(ZoneList(zones=[timed])))
    net.clock.advance(0.5)
    assert node.version == 10  # not yet active
    net.clock.advance(1.0)
    assert node.version == 11
    net.clock.advance(2.0)
    assert node.version == 12
    field = DistanceField.from_bytes(decode(node.payload, FieldMsg).data)
    assert field.query(1.25, 2.8)[0] > 0.2  # the zone is gone


def test_close_withdraws_the_liveliness_token(net: MemoryNetwork, node: EdfServerNode) -> None:
    node.close()
    node.close()
    assert net.bus("x").liveliness_get(T.site_alive_any) == []


def test_a_ros_map_file_and_zones_share_one_grid(net: MemoryNetwork, tmp_path: Path) -> None:
    grid = np.zeros((80, 120), dtype=bool)  # 6 m x 4 m
    grid[:, :2] = True  # a 0.1 m wall on the left (0.05 m cells)
    save_map_yaml(tmp_path / "lab.yaml", OccupancyMap(grid, 0.05, (0.0, 0.0)))
    config = load_config(map_yaml=str(tmp_path / "lab.yaml"), overrides={"zone_wait_s": 0.0})
    node = EdfServerNode(net.bus("edf"), config)
    node.start()
    net.bus("sensor").publish(T.zones, encode(ZoneList(zones=[ZONE])))
    net.clock.advance(0.0)
    field = DistanceField.from_bytes(decode(node.payload, FieldMsg).data)
    assert field.shape == (80, 120)
    assert field.query(1.25, 2.8)[0] == pytest.approx(0.2, abs=1e-6)  # below the zone
    assert field.query(0.5, 1.0)[0] == pytest.approx(0.4, abs=0.08)  # right of the wall
