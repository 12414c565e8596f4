"""EDF server core: versioned map ∪ zone fields, without any bus."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from safenav.field import DistanceField
from safenav.messages import FieldMsg, Zone, decode, encode
from services.edf_server.core import EdfCore, next_zone_change_s

BOUNDS = (0.0, 0.0, 4.0, 3.0)
OBSTACLE = box(0.5, 0.5, 1.0, 1.0)
ZONE = Zone(zone_id="z1", polygon=[(2.5, 1.5), (3.0, 1.5), (3.0, 2.0), (2.5, 2.0)])


@pytest.fixture
def core() -> EdfCore:
    field = DistanceField.from_polygons([OBSTACLE], bounds=BOUNDS, resolution=0.05)
    return EdfCore(field, first_version=1)


def _exact(points: np.ndarray, obstacles: list[Polygon]) -> np.ndarray:
    outside = shapely.box(*BOUNDS).exterior
    geom = shapely.union_all([*(o.boundary for o in obstacles), outside])
    return np.asarray(shapely.distance(geom, shapely.points(points)))


def test_union_with_a_zone_is_the_distance_to_map_or_zone(core: EdfCore) -> None:
    update = core.set_zones([ZONE], t_s=0.0)
    assert update is not None
    rng = np.random.default_rng(0)
    pts = rng.uniform((0.1, 0.1), (3.9, 2.9), size=(200, 2))
    free = ~shapely.contains_xy(shapely.union_all([OBSTACLE, Polygon(ZONE.polygon)]), pts)
    pts = pts[free]
    d, _, _ = update.field.query_many(pts[:, 0], pts[:, 1])
    exact = _exact(pts, [OBSTACLE, Polygon(ZONE.polygon)])
    np.testing.assert_allclose(d, exact, atol=1e-6)
    d_zone, grad = update.field.query(2.75, 2.2)  # 0.2 m above the zone
    assert d_zone == pytest.approx(0.2, abs=1e-6)
    assert grad == pytest.approx((0.0, 1.0), abs=1e-6)


def test_version_increments_only_when_the_active_set_changes(core: EdfCore) -> None:
    assert core.version == 1
    first = core.set_zones([ZONE], t_s=0.0)
    assert first is not None
    assert first.version == 2
    assert first.msg.version == 2
    moved = Zone(zone_id="z2", polygon=[(1.5, 2.0), (2.0, 2.0), (2.0, 2.5)])
    assert core.set_zones([ZONE], t_s=1.0) is None  # same set
    second = core.set_zones([moved, ZONE], t_s=2.0)
    assert second is not None
    assert second.version == 3
    assert core.set_zones([ZONE, moved], t_s=3.0) is None  # order does not matter
    cleared = core.set_zones([], t_s=4.0)
    assert cleared is not None
    assert cleared.version == 4
    assert cleared.field.query(2.75, 2.2)[0] == pytest.approx(0.8, abs=1e-6)  # the wall at y=3


def test_zones_outside_their_time_window_are_not_in_the_field(core: EdfCore) -> None:
    timed = ZONE.model_copy(update={"appear_s": 5.0, "expire_s": 8.0})
    assert core.set_zones([timed], t_s=1.0) is None  # not active yet: map only
    assert next_zone_change_s([timed], 1.0) == 5.0
    on = core.set_zones([timed], t_s=5.0)
    assert on is not None
    assert on.zone_ids == ("z1",)
    off = core.set_zones([timed], t_s=8.0)
    assert off is not None
    assert off.zone_ids == ()
    assert next_zone_change_s([timed], 8.0) is None


def test_the_published_message_decodes_to_the_same_field(core: EdfCore) -> None:
    update = core.set_zones([ZONE], t_s=0.0)
    assert update is not None
    msg = decode(encode(update.msg), FieldMsg)
    assert msg.version == 2
    field = DistanceField.from_bytes(msg.data)
    for x, y in [(2.75, 2.5), (0.2, 0.2), (3.5, 1.0)]:
        d, g = field.query(x, y)
        d0, g0 = update.field.query(x, y)
        assert d == pytest.approx(d0, abs=1e-12)
        assert g == pytest.approx(g0, abs=1e-12)
    assert not math.isnan(field.query(1.7, 1.7)[0])


def test_zone_parts_built_for_a_reach_say_so_and_are_exact_within_it() -> None:
    field = DistanceField.from_polygons([OBSTACLE], bounds=BOUNDS, resolution=0.05)
    bounded = EdfCore(field, first_version=1, zone_reach_m=0.4).set_zones([ZONE], t_s=0.0)
    whole = EdfCore(field, first_version=1).set_zones([ZONE], t_s=0.0)
    assert bounded is not None
    assert whole is not None
    assert (bounded.field.reach_m, whole.field.reach_m) == (0.4, math.inf)
    assert bounded.delta is not None
    applied = field.with_zone_delta(bounded.delta.data)
    assert applied.reach_m == 0.4
    rng = np.random.default_rng(4)
    pts = rng.uniform((0.0, 0.0), (4.0, 3.0), size=(20_000, 2))
    d_whole = whole.field.query_many(pts[:, 0], pts[:, 1])[0]
    d_near = applied.query_many(pts[:, 0], pts[:, 1])[0]
    inside = d_whole <= 0.4
    assert np.array_equal(d_near[inside], d_whole[inside])
    assert np.all(d_near[~inside] > 0.4)
