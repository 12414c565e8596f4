"""External sensor node on the in-memory bus and a simulated clock."""

from __future__ import annotations

import pytest

from safenav.bus import MemoryNetwork
from safenav.messages import ZoneList, decode
from safenav.topics import Topics
from services.external_sensor.config import ExternalSensorConfig
from services.external_sensor.node import ExternalSensorNode

T = Topics("r1")
SQUARE = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
CONFIG = ExternalSensorConfig.from_dict(
    {
        "zones": [
            {"zone_id": "a", "polygon": SQUARE, "appear_s": 1.5, "expire_s": 4.5},
            {"zone_id": "b", "polygon": SQUARE, "appear_s": 2.25},
        ],
        "republish_period_s": 1.0,
    }
)


@pytest.fixture
def net() -> MemoryNetwork:
    return MemoryNetwork()


def _record(net: MemoryNetwork) -> list[tuple[float, list[str]]]:
    got: list[tuple[float, list[str]]] = []

    def on(_key: str, payload: bytes) -> None:
        got.append((net.clock.now(), [z.zone_id for z in decode(payload, ZoneList).zones]))

    net.bus("edf").subscribe(T.zones, on, history=True)
    return got


def test_publishes_on_every_change_and_every_period(net: MemoryNetwork) -> None:
    got = _record(net)
    node = ExternalSensorNode(net.bus("sensor"), CONFIG, robot="r1")
    node.start()
    net.clock.run_until(5.0)
    changes = [(t, ids) for i, (t, ids) in enumerate(got) if i == 0 or ids != got[i - 1][1]]
    assert [ids for _, ids in changes] == [[], ["a"], ["a", "b"], ["b"]]
    assert [t for t, _ in changes] == pytest.approx([0.0, 1.5, 2.25, 4.5], abs=1e-5)
    periodic = [t for t, _ in got if abs(t - round(t)) < 1e-9 and t > 0]
    assert periodic == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert net.bus("x").liveliness_get(T.site_alive_any) == [T.site_alive("external_sensor")]
    node.close()
    net.clock.run_until(8.0)
    assert got[-1][0] == pytest.approx(5.0)
    assert net.bus("x").liveliness_get(T.site_alive_any) == []


def test_a_shared_t0_shifts_the_timeline(net: MemoryNetwork) -> None:
    net.clock.run_until(10.0)
    got = _record(net)
    ExternalSensorNode(net.bus("sensor"), CONFIG, t0_s=8.0).start()  # t = 2 s already
    net.clock.advance(0.0)
    assert got[0][1] == ["a"]
    net.clock.advance(0.3)
    assert got[-1][1] == ["a", "b"]
