"""Tests of safenav.field.DistanceField: accuracy, gradients, union, serialization."""

from __future__ import annotations

import hashlib
import logging
import math
import struct
import sys
import zlib

import msgpack
import numpy as np
import pytest
import shapely
from scipy import ndimage

from safenav import field as field_mod
from safenav.errors import FieldFormatError
from safenav.field import FORMAT_VERSION, MAGIC, DistanceField
from safenav.field import occupancy as field_occupancy
from safenav.field import polygons as field_polygons

LOG = logging.getLogger(__name__)
R = 0.05


def _true_signed(free: shapely.Geometry, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Exact signed distance: + in free space, − in obstacles (box outside = obstacle)."""
    bd = shapely.distance(shapely.points(xs, ys), free.boundary)
    inside_free = shapely.intersects_xy(free, xs, ys)
    out: np.ndarray = np.where(inside_free, bd, -bd)
    return out


def _random_polygons(rng: np.random.Generator, n: int, size: float) -> list[shapely.Geometry]:
    polys = []
    for _ in range(n):
        cx, cy = rng.uniform(0.2, size - 0.2, 2)
        k = int(rng.integers(3, 9))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        rad = rng.uniform(0.05, 0.5, k)
        polys.append(
            shapely.Polygon(np.column_stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)]))
        )
    return [p.buffer(0) for p in polys]


def _occupancy_free(grid: np.ndarray, r: float, origin: tuple[float, float]) -> shapely.Geometry:
    ii, jj = np.nonzero(grid)
    x0, y0 = origin
    boxes = shapely.box(x0 + jj * r, y0 + ii * r, x0 + (jj + 1) * r, y0 + (ii + 1) * r)
    ny, nx = grid.shape
    box = shapely.box(x0, y0, x0 + nx * r, y0 + ny * r)
    return box.difference(shapely.union_all(boxes)) if len(boxes) else box


@pytest.fixture(scope="module")
def poly_case() -> tuple[DistanceField, shapely.Geometry]:
    rng = np.random.default_rng(7)
    polys = _random_polygons(rng, 12, 3.0)
    bounds = (0.0, 0.0, 3.0, 3.0)
    f = DistanceField.from_polygons(polys, bounds=bounds, resolution=R)
    free = shapely.box(*bounds).difference(shapely.union_all(polys))
    return f, free


@pytest.fixture(scope="module")
def occ_case() -> tuple[DistanceField, shapely.Geometry]:
    rng = np.random.default_rng(3)
    grid = rng.random((50, 60)) < 0.06
    grid[20:30, 10:40] = True
    origin = (-1.0, 2.0)
    f = DistanceField.from_occupancy(grid, resolution=R, origin=origin)
    return f, _occupancy_free(grid, R, origin)


def _sample(f: DistanceField, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = f.bounds
    return rng.uniform(xmin, xmax, n), rng.uniform(ymin, ymax, n)


# ------------------------------------------------------------------ accuracy
def test_polygon_field_is_exact_against_shapely(
    poly_case: tuple[DistanceField, shapely.Geometry],
) -> None:
    f, free = poly_case
    xs, ys = _sample(f, 6000, 1)
    d, _, _ = f.query_many(xs, ys)
    err = d - _true_signed(free, xs, ys)
    LOG.info("polygons: worst over %.3g m, worst under %.3g m", err.max(), -err.min())
    assert err.max() <= f.margin
    assert -err.min() <= 1e-9


def _random_grid(rng: np.random.Generator, kind: str) -> np.ndarray:
    ny, nx = int(rng.integers(20, 45)), int(rng.integers(20, 45))
    if kind == "noise":
        return rng.random((ny, nx)) < rng.uniform(0.02, 0.4)
    grid = np.zeros((ny, nx), dtype=bool)
    for _ in range(int(rng.integers(2, 12))):  # boxes and thin walls
        i, j = int(rng.integers(0, ny)), int(rng.integers(0, nx))
        h, w = (int(v) for v in rng.integers(1, 10, 2))
        grid[i : i + h, j : j + w] = True
    grid |= rng.random((ny, nx)) < 0.01  # isolated cells: diagonal-corner geometry
    return grid


def _adversarial_points(
    f: DistanceField, rng: np.random.Generator, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Uniform points plus points on cell sides and near corners (where errors peak)."""
    xmin, ymin, xmax, ymax = f.bounds
    xs, ys = rng.uniform(xmin, xmax, n), rng.uniform(ymin, ymax, n)
    ny, nx = f.shape
    ci, cj = rng.integers(0, ny, n), rng.integers(0, nx, n)
    fx = rng.choice([0.0, 0.5, 1.0, 1e-3, 1 - 1e-3], n)
    fy = rng.uniform(0.0, 1.0, n)
    swap = rng.random(n) < 0.5
    fx, fy = np.where(swap, fy, fx), np.where(swap, fx, fy)
    x0, y0 = f.origin
    ex = x0 + (cj + fx) * f.resolution
    ey = y0 + (ci + fy) * f.resolution
    return np.concatenate([xs, ex]), np.concatenate([ys, ey])


def test_occupancy_overestimate_is_bounded_by_margin(
    occ_case: tuple[DistanceField, shapely.Geometry],
) -> None:
    """d − d_true ≤ margin on many random maps; never optimistic inside obstacles."""
    f0, free0 = occ_case
    cases: list[tuple[DistanceField, shapely.Geometry]] = [(f0, free0)]
    rng = np.random.default_rng(2024)
    for k in range(16):
        grid = _random_grid(rng, "noise" if k % 2 else "boxes")
        origin = (float(rng.uniform(-3, 3)), float(rng.uniform(-3, 3)))
        cases.append(
            (
                DistanceField.from_occupancy(grid, resolution=R, origin=origin),
                _occupancy_free(grid, R, origin),
            )
        )
    worst = -math.inf
    for f, free in cases:
        xs, ys = _adversarial_points(f, rng, 3000)
        d, _, _ = f.query_many(xs, ys)
        dt = _true_signed(free, xs, ys)
        err = d - dt
        worst = max(worst, float(err.max()))
        assert err.max() <= f.margin
        # Outside obstacles the estimate is the distance to real obstacle points: never below.
        assert np.all(d[dt > 0] >= dt[dt > 0] - 1e-9)
        # Inside obstacles it is never optimistic (d ≤ d_true).
        assert np.all(d[dt < 0] <= dt[dt < 0] + 1e-9)
    LOG.info(
        "occupancy: worst over %.4f m (%.3f r) on %d maps, margin %.4f m (%.2f r)",
        worst,
        worst / R,
        len(cases),
        f0.margin,
        f0.margin / R,
    )
    assert f0.margin <= 0.55 * R  # the tight bound, not the old √2·r


def test_occupancy_margin_proof_relaxation_stays_below_margin() -> None:
    """Step 5 of the margin proof, re-evaluated on a small window of lattice edges.

    E(p, e) = min_v (|p − v| + min(|v − a|, |v − b|, |v − q*|)) − dist(p, e) over
    p in the unit cell and edges e at distance ≥ 1 from it (r = 1).
    """
    n = 161
    g = np.linspace(0.0, 1.0, n)
    px, py = (a.ravel() for a in np.meshgrid(g, g))
    corners = ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0))
    dpv = [np.hypot(px - vx, py - vy) for vx, vy in corners]
    worst = -math.inf
    for ax in range(-5, 7):
        for ay in range(-5, 7):
            for bx, by in ((ax + 1, ay), (ax, ay + 1)):
                gap_x = max(0.0, min(ax, bx) - 1.0, -max(ax, bx))
                gap_y = max(0.0, min(ay, by) - 1.0, -max(ay, by))
                if math.hypot(gap_x, gap_y) < 1.0:
                    continue  # step 2: such edges end at a corner of the cell (exact)
                t = np.clip((px - ax) * (bx - ax) + (py - ay) * (by - ay), 0.0, 1.0)
                qx, qy = ax + t * (bx - ax), ay + t * (by - ay)
                e = np.full(px.shape, np.inf)
                for (vx, vy), dv in zip(corners, dpv, strict=True):
                    dvert = min(math.hypot(vx - ax, vy - ay), math.hypot(vx - bx, vy - by))
                    e = np.minimum(e, dv + np.minimum(dvert, np.hypot(vx - qx, vy - qy)))
                worst = max(worst, float((e - np.hypot(px - qx, py - qy)).max()))
    slack = 3.0 * (1.0 / (n - 1)) / math.sqrt(2.0)
    f = DistanceField.from_occupancy(np.zeros((3, 3)), resolution=R, origin=(0.0, 0.0))
    LOG.info("margin relaxation: worst %.4f r (+ %.4f r grid slack)", worst, slack)
    assert worst > 0.52  # the relaxation's worst case is reproduced ...
    assert worst + slack <= f.margin / R  # ... and the margin covers it


def test_occupancy_degenerate_grids() -> None:
    """All free: d is the distance to the box edge; all occupied: d < 0 everywhere."""
    free = DistanceField.from_occupancy(np.zeros((10, 20)), resolution=R, origin=(0.0, 0.0))
    d, g = free.query(0.3, 0.2)
    assert d == pytest.approx(0.2)
    assert g == pytest.approx((0.0, 1.0))  # away from the nearest (bottom) edge
    full = DistanceField.from_occupancy(np.ones((10, 20)), resolution=R, origin=(0.0, 0.0))
    d, g = full.query(0.3, 0.2)
    assert d < 0.0
    assert math.hypot(*g) == pytest.approx(1.0)
    dm, _, _ = full.query_many([0.3, 0.01], [0.2, 0.49])
    assert np.all(dm < 0.0)


def test_occupancy_wall_distance_is_exact_in_front_of_a_flat_wall() -> None:
    grid = np.zeros((40, 40), dtype=bool)
    grid[:, :5] = True  # wall: x <= 0.25 m
    f = DistanceField.from_occupancy(grid, resolution=R, origin=(0.0, 0.0))
    for x, y in [(0.6, 1.0), (0.333, 0.777), (1.0, 0.5)]:
        d, g = f.query(x, y)
        assert d == pytest.approx(min(x - 0.25, y, 2.0 - y, 2.0 - x), abs=1e-12)
        assert g == pytest.approx((1.0, 0.0)) or d < x - 0.25


def test_feature_transform_matches_the_scipy_reference_bit_for_bit() -> None:
    """The numba transform picks scipy's nearest vertex everywhere, ties included."""
    from safenav.field import _vertex_ft

    rng = np.random.default_rng(15)
    grids = [np.zeros((1, 1), bool), np.ones((1, 1), bool), np.ones((4, 3), bool)]
    grids += [np.zeros((7, 1), bool), np.zeros((1, 9), bool), np.eye(6, dtype=bool)]
    for k in range(120):
        grids.append(_random_grid(rng, "noise" if k % 2 else "boxes"))
        ny, nx = (int(v) for v in rng.integers(1, 70, 2))
        grids.append(rng.random((ny, nx)) < rng.uniform(0.0, 0.9))
    big = rng.random((530, 610)) < 0.03  # two threads
    big[100:400, 200:205] = True
    grids += [big, ~big]
    for g in grids:
        ref = field_occupancy._vertex_codes_scipy(g, g.shape[1] + 1)
        assert np.array_equal(_vertex_ft.vertex_codes(g), ref), g.shape


def test_occupancy_build_falls_back_to_scipy_with_the_same_field(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import safenav.field

    grid = np.random.default_rng(4).random((40, 50)) < 0.1
    fast = DistanceField.from_occupancy(grid, resolution=R, origin=(1.0, -2.0))
    monkeypatch.delattr(safenav.field, "_vertex_ft")
    monkeypatch.setitem(sys.modules, "safenav.field._vertex_ft", None)
    assert field_occupancy._fast_vertex_codes.__wrapped__() is None  # numba cannot be loaded
    monkeypatch.setattr(field_occupancy, "_fast_vertex_codes", lambda: None)
    slow = DistanceField.from_occupancy(grid, resolution=R, origin=(1.0, -2.0))
    assert slow.checksum == fast.checksum


# ------------------------------------------------------------------ gradients
@pytest.mark.parametrize("case", ["poly_case", "occ_case"])
def test_gradient_has_unit_length_wherever_d_is_not_zero(
    case: str, request: pytest.FixtureRequest
) -> None:
    f, _ = request.getfixturevalue(case)
    xs, ys = _sample(f, 4000, 5)
    for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
        d, (gx, gy) = f.query(x, y)
        if d != 0.0:
            assert abs(math.hypot(gx, gy) - 1.0) < 1e-9


def test_gradient_switches_on_the_ridge_between_two_walls() -> None:
    walls = [shapely.box(0.0, 0.0, 1.0, 0.5), shapely.box(0.0, 1.6, 1.0, 2.0)]  # 1.1 m gap
    f = DistanceField.from_polygons(walls, bounds=(-1.0, 0.0, 2.0, 2.0), resolution=R)
    d_lo, g_lo = f.query(0.5, 1.04)
    d_hi, g_hi = f.query(0.5, 1.06)
    assert d_lo == pytest.approx(0.54)
    assert d_hi == pytest.approx(0.54)
    assert g_lo == pytest.approx((0.0, 1.0))
    assert g_hi == pytest.approx((0.0, -1.0))
    # Near a corner the gradient points away from the corner, still unit length.
    d, (gx, gy) = f.query(1.3, 0.9)
    assert d == pytest.approx(0.5)
    assert (gx, gy) == pytest.approx((0.6, 0.8))


def test_inside_obstacles_distance_is_negative_and_gradient_points_out() -> None:
    box = shapely.box(1.0, 1.0, 2.0, 1.6)
    f = DistanceField.from_polygons([box], bounds=(0.0, 0.0, 3.0, 3.0), resolution=R)
    d, g = f.query(1.5, 1.5)
    assert d == pytest.approx(-0.1)
    assert g == pytest.approx((0.0, 1.0))
    grid = np.zeros((60, 60), dtype=bool)
    grid[20:32, 20:40] = True  # x in [1, 2], y in [1, 1.6]
    fo = DistanceField.from_occupancy(grid, resolution=R, origin=(0.0, 0.0))
    d, g = fo.query(1.5, 1.5)
    assert d == pytest.approx(-0.1)
    assert g == pytest.approx((0.0, 1.0))


@pytest.mark.parametrize("kind", ["poly", "occ"])
def test_outside_the_grid_is_conservative_and_points_inward(kind: str) -> None:
    if kind == "poly":
        f = DistanceField.from_polygons([], bounds=(0.0, 0.0, 2.0, 1.0), resolution=R)
    else:
        f = DistanceField.from_occupancy(np.zeros((20, 40)), resolution=R, origin=(0.0, 0.0))
    d, g = f.query(2.3, 0.5)
    assert d == pytest.approx(-0.3)
    assert g == pytest.approx((-1.0, 0.0))
    d, g = f.query(-0.3, -0.4)
    assert d == pytest.approx(-0.5)
    assert g == pytest.approx((0.6, 0.8))
    # The box edge is an obstacle boundary: d inside never exceeds the distance to it.
    d, _ = f.query(0.1, 0.5)
    assert d == pytest.approx(0.1)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_returns_nan_and_zero_gradient(
    bad: float,
    poly_case: tuple[DistanceField, shapely.Geometry],
    occ_case: tuple[DistanceField, shapely.Geometry],
) -> None:
    for f, _ in (poly_case, occ_case):
        d, g = f.query(bad, 1.0)
        assert math.isnan(d)
        assert g == (0.0, 0.0)
        d, g = f.query(1.0, bad)
        assert math.isnan(d)
        dm, gx, gy = f.query_many([bad, 1.0], [1.0, 2.5])
        assert math.isnan(dm[0])
        assert gx[0] == 0.0
        assert gy[0] == 0.0


@pytest.mark.parametrize("case", ["poly_case", "occ_case"])
def test_query_many_matches_query(case: str, request: pytest.FixtureRequest) -> None:
    f, _ = request.getfixturevalue(case)
    xs, ys = _sample(f, 1500, 9)
    xmin, ymin, xmax, ymax = f.bounds
    xs = np.concatenate([xs, [xmin - 0.3, xmax, xmax + 1.0, 0.5 * (xmin + xmax)]])
    ys = np.concatenate([ys, [ymin - 0.2, ymax, 0.5 * (ymin + ymax), ymax + 0.01]])
    d, gx, gy = f.query_many(xs, ys)
    for k, (x, y) in enumerate(zip(xs.tolist(), ys.tolist(), strict=True)):
        ds, (gxs, gys) = f.query(x, y)
        assert abs(ds - d[k]) <= 1e-12
        assert abs(gxs - gx[k]) <= 1e-12
        assert abs(gys - gy[k]) <= 1e-12


def test_distance_grid_holds_cell_centre_distances(
    poly_case: tuple[DistanceField, shapely.Geometry],
) -> None:
    f, _ = poly_case
    grid = f.distance_grid
    assert grid.shape == f.shape
    x0, y0 = f.origin
    assert grid[3, 7] == f.query(x0 + 7.5 * R, y0 + 3.5 * R)[0]


# ------------------------------------------------------------------ union
def test_union_is_the_minimum_of_both_fields(
    poly_case: tuple[DistanceField, shapely.Geometry],
) -> None:
    fp, _ = poly_case
    ny, nx = fp.shape
    rng = np.random.default_rng(4)
    grid = rng.random((ny, nx)) < 0.03
    fo = DistanceField.from_occupancy(grid, resolution=R, origin=fp.origin)
    u = fo.union(fp)
    assert u.margin == max(fo.margin, fp.margin)
    xs, ys = _sample(fp, 500, 11)
    for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
        d, g = u.query(x, y)
        a, b = fo.query(x, y), fp.query(x, y)
        assert d == min(a[0], b[0])
        assert g == (a if a[0] <= b[0] else b)[1]
    dm, _, _ = u.query_many(xs, ys)
    assert np.array_equal(dm, np.minimum(fo.query_many(xs, ys)[0], fp.query_many(xs, ys)[0]))


def test_union_of_different_grids_raises_value_error(
    poly_case: tuple[DistanceField, shapely.Geometry],
) -> None:
    fp, _ = poly_case
    other = DistanceField.from_occupancy(np.zeros((10, 10)), resolution=0.1, origin=(0.0, 0.0))
    with pytest.raises(ValueError, match="same grid"):
        fp.union(other)


# ------------------------------------------------------------------ serialization
@pytest.fixture(scope="module")
def all_fields(
    poly_case: tuple[DistanceField, shapely.Geometry],
    occ_case: tuple[DistanceField, shapely.Geometry],
) -> list[DistanceField]:
    fp, _ = poly_case
    fo = DistanceField.from_occupancy(
        np.random.default_rng(0).random(fp.shape) < 0.05, resolution=R, origin=fp.origin
    )
    full = DistanceField.from_occupancy(np.ones((7, 9)), resolution=R, origin=(1.0, -2.0))
    return [fp, occ_case[0], fo.union(fp), full, fo.union(fp).union(fo)]


def _assert_same_field(g: DistanceField, f: DistanceField, n: int = 300) -> None:
    assert (g.shape, g.resolution, g.origin, g.margin) == (
        f.shape,
        f.resolution,
        f.origin,
        f.margin,
    )
    xs, ys = _sample(f, n, 13)
    xs = np.concatenate([xs, xs[:20] + 2.0])  # some points outside the box
    ys = np.concatenate([ys, ys[:20] - 2.0])
    for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
        assert g.query(x, y) == f.query(x, y)
    for a, b in zip(g.query_many(xs, ys), f.query_many(xs, ys), strict=True):
        assert np.array_equal(a, b)


def test_round_trip_gives_identical_queries_and_checksum(all_fields: list[DistanceField]) -> None:
    for f in all_fields:
        b = f.to_bytes()
        assert struct.unpack_from("<H", b, 4)[0] == FORMAT_VERSION == 2
        g = DistanceField.from_bytes(b)
        assert g.checksum == f.checksum
        assert len(f.checksum) == 64
        assert g.to_bytes() == b  # a decoded field re-encodes to the same bytes
        _assert_same_field(g, f)


def test_decoding_runs_no_distance_transform_or_geometry(
    all_fields: list[DistanceField], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The robot only decodes: the EDT and the candidate search are the edge's work."""
    encoded = [f.to_bytes() for f in all_fields]

    def forbidden(*_a: object, **_k: object) -> None:
        raise AssertionError("from_bytes must not compute the field")

    monkeypatch.setattr(ndimage, "distance_transform_edt", forbidden)
    monkeypatch.setattr(field_occupancy._OccupancyField, "_vertex_codes", staticmethod(forbidden))
    monkeypatch.setattr(field_polygons._PolygonField, "_segments", forbidden)
    monkeypatch.setattr(field_polygons._PolygonField, "_candidates", forbidden)
    monkeypatch.setattr(shapely, "STRtree", forbidden)
    for f, b in zip(all_fields, encoded, strict=True):
        _assert_same_field(DistanceField.from_bytes(b), f, 50)


def test_union_with_a_decoded_map_field_encodes_like_the_original(
    all_fields: list[DistanceField],
) -> None:
    """The EDF server's map ∪ zones, made from a decoded map field, is the same field."""
    fo, fp = all_fields[2]._children  # type: ignore[attr-defined]
    fo2 = DistanceField.from_bytes(fo.to_bytes())
    assert fo2.union(fp).to_bytes() == fo.union(fp).to_bytes()


def _rewrap(body: bytes, *, version: int = FORMAT_VERSION, magic: bytes = MAGIC) -> bytes:
    """Header + payload; format 1 zlib-compresses the body, format 2 sends it as is."""
    payload = zlib.compress(body) if version == 1 else body
    header = struct.pack(
        "<4sHH32sQ", magic, version, 0, hashlib.sha256(body).digest(), len(payload)
    )
    return header + payload


def test_format_1_payloads_still_decode_to_the_same_field(all_fields: list[DistanceField]) -> None:
    for f in all_fields:
        g = DistanceField.from_bytes(field_mod.to_bytes_v1(f))
        _assert_same_field(g, f, 100)
        assert g.to_bytes() == f.to_bytes()  # re-encoded as format 2


def test_corrupt_bytes_raise_field_format_error(all_fields: list[DistanceField]) -> None:
    for f in all_fields[:3]:
        b = f.to_bytes()
        cases = {
            "bad magic": b"XXXX" + b[4:],
            "unsupported format version": b[:4] + struct.pack("<H", 99) + b[6:],
            "truncated": b[: len(b) - 10],
            "truncated: 5": b[:5],
        }
        for msg, data in cases.items():
            with pytest.raises(FieldFormatError, match=msg.split(":")[0]):
                DistanceField.from_bytes(data)
        # Wrong digest in the header.
        bad_digest = bytearray(b)
        bad_digest[10] ^= 0xFF
        with pytest.raises(FieldFormatError, match="checksum mismatch"):
            DistanceField.from_bytes(bytes(bad_digest))
        # Flipped body bytes: the checksum catches them.
        for pos in (60, len(b) // 2, len(b) - 1):
            flipped = bytearray(b)
            flipped[pos] ^= 0x55
            with pytest.raises(FieldFormatError, match="checksum mismatch"):
                DistanceField.from_bytes(bytes(flipped))


def _body(f: DistanceField) -> dict[str, object]:
    obj: dict[str, object] = msgpack.unpackb(f.to_bytes()[48:], raw=False)
    return obj


def _table_of(obj: dict[str, object], key: str, dtype: str) -> np.ndarray:
    blob = obj[key]
    assert isinstance(blob, bytes)
    return np.frombuffer(zlib.decompress(blob), dtype=dtype).copy()


def _decode(obj: object) -> DistanceField:
    return DistanceField.from_bytes(_rewrap(msgpack.packb(obj)))


def test_inconsistent_shapes_raise_field_format_error(all_fields: list[DistanceField]) -> None:
    poly, occ = all_fields[0], all_fields[1]
    obj = _body(occ)
    obj["shape"] = [occ.shape[0] + 1, occ.shape[1]]
    with pytest.raises(FieldFormatError, match="shape mismatch"):
        _decode(obj)
    obj = _body(poly)
    idx = _table_of(obj, "idx", "<u2")
    obj["idx"] = zlib.compress(idx[:-1].tobytes())
    with pytest.raises(FieldFormatError, match="shape mismatch"):
        _decode(obj)
    obj["nidx"] = len(idx) - 1  # consistent length, but the counts no longer add up
    with pytest.raises(FieldFormatError, match="shape mismatch"):
        _decode(obj)
    with pytest.raises(FieldFormatError, match="missing field 'kind'"):
        _decode({"shape": [1, 1]})


def test_out_of_range_tables_raise_field_format_error(all_fields: list[DistanceField]) -> None:
    """Bad indices are caught at decode, never as an IndexError in query."""
    poly, occ, uni, full = all_fields[:4]
    obj = _body(poly)
    idx = _table_of(obj, "idx", "<u2")
    idx[len(idx) // 2] = obj["nseg"]
    obj["idx"] = zlib.compress(idx.tobytes())
    with pytest.raises(FieldFormatError, match="segments"):
        _decode(obj)
    obj = _body(poly)
    obj["count_bytes"] = 3
    with pytest.raises(FieldFormatError, match="count_bytes"):
        _decode(obj)
    obj = _body(occ)
    dj = _table_of(obj, "dj", "<u2")
    dj[5] += 2 * occ.shape[1]
    obj["dj"] = zlib.compress(dj.tobytes())
    with pytest.raises(FieldFormatError, match="out of range"):
        _decode(obj)
    obj = _body(occ)
    obj["empty"] = True
    with pytest.raises(FieldFormatError, match="'empty'"):
        _decode(obj)
    obj = _body(full)
    obj["empty"] = 1
    with pytest.raises(FieldFormatError, match="'empty'"):
        _decode(obj)
    # A table that inflates beyond its shape (a zlib bomb) or is not zlib at all.
    obj = _body(occ)
    obj["stars"] = zlib.compress(bytes(10 * (occ.shape[0] + 1) * (occ.shape[1] + 1)))
    with pytest.raises(FieldFormatError, match="corrupt payload in 'stars'"):
        _decode(obj)
    obj["stars"] = b"not zlib"
    with pytest.raises(FieldFormatError, match="corrupt payload in 'stars'"):
        _decode(obj)
    obj = _body(uni)
    child = obj["children"][1]  # type: ignore[index]
    child["origin"] = [child["origin"][0] + 1.0, child["origin"][1]]
    with pytest.raises(FieldFormatError, match="in union"):
        _decode(obj)


def test_random_tables_never_break_query(all_fields: list[DistanceField]) -> None:
    """Any table content that passes decoding gives a field whose query does not raise."""
    rng = np.random.default_rng(5)
    for f in all_fields[:2]:
        base = _body(f)
        keys = [k for k, v in base.items() if isinstance(v, bytes)]
        for _ in range(40):
            obj = dict(base)
            key = keys[int(rng.integers(len(keys)))]
            n = len(zlib.decompress(base[key]))  # type: ignore[arg-type]
            obj[key] = zlib.compress(rng.integers(0, 256, n, dtype=np.uint8).tobytes())
            try:
                g = _decode(obj)
            except FieldFormatError:
                continue
            xs, ys = _sample(g, 100, int(rng.integers(1 << 30)))
            for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
                g.query(x, y)
            g.query_many(xs, ys)
