"""Zone parts and zone deltas: the map field with each zone's part (built only where the
zone can matter) answers exactly what the map field with each zone's whole-grid field
answers, on random maps and random zones; the delta round-trips bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from safenav.errors import FieldFormatError
from safenav.field import DistanceField, zone_part_key


def _random_zone(rng: np.random.Generator, w: float, h: float) -> Polygon:
    """A star-shaped (often non-convex) polygon, sometimes across the map's edge."""
    cx, cy = rng.uniform(-0.5, w + 0.5), rng.uniform(-0.5, h + 0.5)
    n = int(rng.integers(3, 10))
    ang = np.sort(rng.uniform(0.0, 2 * np.pi, n))
    rad = rng.uniform(0.1, 1.5, n)
    return Polygon(np.c_[cx + rad * np.cos(ang), cy + rad * np.sin(ang)])


def _map(kind: str, rng: np.random.Generator, w: float, h: float, r: float) -> DistanceField:
    if kind == "occupancy":
        grid = rng.random((round(h / r), round(w / r))) < rng.uniform(0.002, 0.05)
        return DistanceField.from_occupancy(grid, resolution=r, origin=(0.3, -0.2))
    polys = [
        box(x, y, x + rng.uniform(0.1, 1.0), y + rng.uniform(0.1, 1.0))
        for x, y in rng.uniform(0.0, max(w, h), (6, 2))
    ]
    return DistanceField.from_polygons(polys, bounds=(0.0, 0.0, w, h), resolution=r)


def _zone_alone(base: DistanceField, zone: Polygon) -> DistanceField:
    """The zone's exact field on the base's lattice, on a box so much larger than the
    base's that its walls are never the nearest obstacle inside the base's box (farther
    than any map distance there): the zone's signed distance, built the old way
    (:meth:`DistanceField.from_polygons`, every cell)."""
    xmin, ymin, xmax, ymax = base.bounds
    r = base.resolution
    k = int(np.ceil((np.hypot(xmax - xmin, ymax - ymin) + 1.0) / r))
    ny, nx = base.shape
    big = (xmin - k * r, ymin - k * r, xmin + (nx + k) * r, ymin + (ny + k) * r)
    return DistanceField.from_polygons([zone], bounds=big, resolution=r)


def _reference(
    base: DistanceField, zones: list[DistanceField], xs: np.ndarray, ys: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """min(map, zone fields) with the union's tie rule (the earlier child wins)."""
    d, gx, gy = base.query_many(xs, ys)
    for z in zones:
        d2, gx2, gy2 = z.query_many(xs, ys)
        upd = d2 < d
        d, gx, gy = np.where(upd, d2, d), np.where(upd, gx2, gx), np.where(upd, gy2, gy)
    return d, gx, gy


def _points(rng: np.random.Generator, f: DistanceField, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Random points in the box and the cell centres and corners (where ties are likeliest)."""
    xmin, ymin, _, _ = f.bounds
    ny, nx = f.shape
    r = f.resolution
    gx, gy = np.meshgrid(np.arange(0, nx, 0.5), np.arange(0, ny, 0.5))
    xs = np.r_[rng.uniform(0.0, nx, n), gx.ravel()] * r + xmin
    ys = np.r_[rng.uniform(0.0, ny, n), gy.ravel()] * r + ymin
    return xs, ys


@pytest.mark.parametrize("kind", ["occupancy", "polygons"])
@pytest.mark.parametrize("seed", range(4))
def test_base_plus_delta_equals_the_whole_rebuild(kind: str, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    w, h, r = rng.uniform(4.0, 12.0), rng.uniform(3.0, 9.0), float(rng.choice([0.05, 0.1]))
    base = _map(kind, rng, w, h, r)
    zones = {f"z{i}": _random_zone(rng, w, h) for i in range(int(rng.integers(1, 7)))}
    keys = {z: zone_part_key(z, list(p.exterior.coords)) for z, p in zones.items()}
    parts = [base.zone_part(keys[z], p) for z, p in zones.items()]
    # The whole rebuild: every zone's part on every cell of the grid.
    whole = base.with_zone_parts(
        [p for z, poly in zones.items() if (p := base.zone_part(keys[z], poly, everywhere=True))]
    )
    server = base.with_zone_parts([p for p in parts if p is not None])
    applied = DistanceField.from_bytes(base.to_bytes()).with_zone_delta(server.zone_delta_bytes())
    assert applied.checksum == server.checksum
    xs, ys = _points(rng, base, 40_000)
    want = whole.query_many(xs, ys)
    for f in (server, applied):
        got = f.query_many(xs, ys)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)
    for i in rng.choice(len(xs), 500, replace=False):
        d, g = server.query(xs[i], ys[i])
        assert (d, *g) == (want[0][i], want[1][i], want[2][i])
    # The old way (each zone's from_polygons field, every cell): equal to rounding (the
    # two pick different, equally near segments at a shared vertex).
    old = [_zone_alone(base, zones[z]) for z in sorted(zones, key=keys.__getitem__)]
    for a, b in zip(_reference(base, old, xs, ys), want, strict=True):
        np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-12)
    # Outside the box: the same answer from the server's field and the applied delta.
    ox, oy = rng.uniform(-5.0, 20.0, (2, 5000))
    for a, b in zip(server.query_many(ox, oy), applied.query_many(ox, oy), strict=True):
        np.testing.assert_array_equal(a, b)
    # Where the zone matters, it is the zone's exact distance (shapely).
    pts = shapely.points(xs, ys)
    d_zone = np.min([shapely.distance(z.boundary, pts) for z in zones.values()], axis=0)
    outside = ~np.any([shapely.contains_xy(z, xs, ys) for z in zones.values()], axis=0)
    nearer = outside & (d_zone < base.query_many(xs, ys)[0] - 1e-9)
    np.testing.assert_allclose(server.query_many(xs, ys)[0][nearer], d_zone[nearer], atol=1e-9)


def test_parts_are_local_and_order_free() -> None:
    rng = np.random.default_rng(7)
    base = _map("occupancy", rng, 20.0, 20.0, 0.05)  # 400 x 400 cells
    a = box(3.0, 3.0, 3.5, 3.6)
    b = box(12.0, 8.0, 12.4, 8.3)
    pa = base.zone_part(zone_part_key("a", list(a.exterior.coords)), a)
    pb = base.zone_part(zone_part_key("b", list(b.exterior.coords)), b)
    assert pa is not None
    assert pb is not None
    assert pa.shape[0] * pa.shape[1] < base.shape[0] * base.shape[1] / 20
    ab = base.with_zone_parts([pa, pb])
    assert ab.checksum == base.with_zone_parts([pb, pa]).checksum
    assert set(ab.zone_parts) == {pa.key, pb.key}  # type: ignore[attr-defined]
    assert ab.base_field is base
    assert base.with_zone_parts([]) is base
    with pytest.raises(ValueError, match="given twice"):
        base.with_zone_parts([pa, pa])
    with pytest.raises(ValueError, match="base field"):
        ab.zone_part("c", a)
    far = box(-50.0, -50.0, -49.0, -49.0)  # nowhere nearer than the map
    assert base.zone_part("far", far) is None


def test_a_bad_delta_is_a_field_format_error() -> None:
    rng = np.random.default_rng(3)
    base = _map("polygons", rng, 6.0, 6.0, 0.1)
    z = box(1.0, 1.0, 2.0, 2.0)
    part = base.zone_part(zone_part_key("z", list(z.exterior.coords)), z)
    assert part is not None
    other = _map("polygons", rng, 8.0, 6.0, 0.07)  # another lattice
    delta = base.with_zone_parts([part]).zone_delta_bytes()
    with pytest.raises(FieldFormatError, match="lattice"):
        other.with_zone_delta(delta)
    for bad in (b"\xc1", b"\x90", b"\x81\xa1x\x90", b"\x81\xaazone_parts\x91\x80"):
        with pytest.raises(FieldFormatError):
            base.with_zone_delta(bad)
    whole = base.to_bytes()
    with pytest.raises(FieldFormatError):  # a whole field is not a delta
        base.with_zone_delta(whole)


@pytest.mark.parametrize("kind", ["occupancy", "polygons"])
def test_outside_the_box_the_vectorised_answer_is_the_scalar_one(kind: str) -> None:
    """One outside-box rule for the field and its zone parts: query_many agrees with query
    at points outside the box too (a zone across the map's edge, points all around)."""
    rng = np.random.default_rng(23)
    base = _map(kind, rng, 4.0, 3.0, 0.1)
    xmin, ymin, xmax, ymax = base.bounds
    zone = box(xmax - 0.4, ymin + 1.0, xmax + 0.6, ymin + 1.8)  # across the right edge
    part = base.zone_part(zone_part_key("z", list(zone.exterior.coords)), zone)
    assert part is not None
    field = base.with_zone_parts([part])
    xs = rng.uniform(xmin - 1.5, xmax + 1.5, 400)
    ys = rng.uniform(ymin - 1.5, ymax + 1.5, 400)
    assert np.count_nonzero((xs < xmin) | (xs > xmax) | (ys < ymin) | (ys > ymax)) > 100
    d, gx, gy = field.query_many(xs, ys)
    for k in range(xs.size):
        dk, (gxk, gyk) = field.query(float(xs[k]), float(ys[k]))
        assert (d[k], gx[k], gy[k]) == pytest.approx((dk, gxk, gyk), abs=1e-9), (xs[k], ys[k])
