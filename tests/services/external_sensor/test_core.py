"""External sensor core: which timeline zones are active when."""

from __future__ import annotations

import pytest

from safenav.errors import ConfigError
from safenav.messages import Zone
from safenav.zones import active_zones, next_zone_change_s
from services.external_sensor.config import ExternalSensorConfig
from services.external_sensor.core import SensorCore, zone_list

SQUARE = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
A = Zone(zone_id="a", polygon=SQUARE, appear_s=1.0, expire_s=3.0)
B = Zone(zone_id="b", polygon=SQUARE, appear_s=2.0)


def _ids(zones: tuple[Zone, ...] | list[Zone]) -> list[str]:
    return [z.zone_id for z in zones]


@pytest.mark.parametrize(
    ("t_s", "ids"),
    [(0.0, []), (1.0, ["a"]), (2.5, ["a", "b"]), (3.0, ["b"]), (100.0, ["b"])],
)
def test_zones_are_active_from_appear_until_expire(t_s: float, ids: list[str]) -> None:
    assert _ids(active_zones([A, B], t_s)) == ids


def test_next_change_is_the_next_appear_or_expire_time() -> None:
    assert next_zone_change_s([A, B], 0.0) == 1.0
    assert next_zone_change_s([A, B], 1.0) == 2.0
    assert next_zone_change_s([A, B], 2.0) == 3.0
    assert next_zone_change_s([A, B], 3.0) is None


def test_update_reports_only_changes() -> None:
    core = SensorCore([A, B])
    assert core.update(0.0) is True  # the first evaluation always counts
    assert core.update(0.5) is False
    assert core.update(1.0) is True
    assert _ids(core.active) == ["a"]
    assert core.update(2.9) is True
    assert core.update(3.5) is True
    assert _ids(core.active) == ["b"]


def test_the_message_lists_active_zones_without_times() -> None:
    msg = zone_list([A, B], seq=4, stamp_s=7.0)
    assert [z.zone_id for z in msg.zones] == ["a", "b"]
    assert all(z.appear_s is None and z.expire_s is None for z in msg.zones)
    assert msg.zones[0].polygon == list(SQUARE)
    assert msg.seq == 4


def test_the_config_refuses_duplicate_ids_and_backwards_times() -> None:
    good = {"zone_id": "a", "polygon": [list(p) for p in SQUARE]}
    with pytest.raises(ConfigError, match="appears twice"):
        ExternalSensorConfig.from_dict({"zones": [good, good]})
    with pytest.raises(ConfigError, match=r"zones\[0\]"):
        ExternalSensorConfig.from_dict({"zones": [{**good, "appear_s": 5, "expire_s": 2}]})
