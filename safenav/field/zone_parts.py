"""Zone parts: one forbidden zone's exact field, kept only on the cells of a base field
where it can be nearer (:meth:`DistanceField.zone_part` has the rule and its proof)."""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from safenav.errors import FieldFormatError
from safenav.field.base import _NAN_RESULT, _TILE, KIND_ZONE, DistanceField
from safenav.field.codec import _SEG_COLS, FloatArray, _get, _polygon_tables
from safenav.field.polygons import _PolygonField

#: Segments above which a zone part's distances come from shapely's tree, not a brute force.
_BRUTE_MAX_SEGS = 256
#: Cell × segment pairs per brute-force chunk.
_PAIR_CHUNK = 1 << 20
_FAR: tuple[float, tuple[float, float]] = (math.inf, (1.0, 0.0))


def zone_part_key(zone_id: str, vertices: Iterable[tuple[float, float]]) -> str:
    """The identity of a zone's part of a field: its id and a digest of its vertices
    (two zones with one id, or a zone whose polygon changed, are different parts)."""
    h = hashlib.sha256(repr(tuple((float(x), float(y)) for x, y in vertices)).encode())
    return f"{zone_id}#{h.hexdigest()[:16]}"


class _ZoneField(_PolygonField, kind="zone"):
    """One forbidden zone's exact signed distance, kept only where it can beat the base's.

    A part of a union (:meth:`DistanceField.with_zone_parts`), never a field on its
    own: on a window of the base's lattice (its own ``origin`` and ``shape``), each
    cell stores the zone's boundary segments that can be nearest in it — or none
    where the zone's distance exceeds the base's everywhere in the cell, and
    outside its window. There (and only there) it answers ``+inf``, so the union's
    minimum is the base's, exactly as with the full zone field (proof in
    :meth:`DistanceField.zone_part`).
    """

    is_zone_part = True
    kernel_kind = KIND_ZONE

    def __init__(
        self,
        key: str,
        resolution: float,
        origin: tuple[float, float],
        shape: tuple[int, int],
        arrays: tuple[FloatArray, npt.NDArray[np.int64], npt.NDArray[np.int32]],
    ) -> None:
        ny, nx = shape
        bounds = (origin[0], origin[1], origin[0] + nx * resolution, origin[1] + ny * resolution)
        super().__init__(None, bounds, resolution, arrays=arrays, shape=shape)
        self.key = key
        self._empty_result = _FAR

    @classmethod
    def _new_zone_part(
        cls, base: DistanceField, key: str, geometry: Any, everywhere: bool
    ) -> DistanceField | None:
        return _build_zone_part(base, key, geometry, everywhere)

    def _part_key(self) -> str | None:
        return self.key

    def query(self, x: float, y: float) -> tuple[float, tuple[float, float]]:
        """On its own: the zone's distance in a kept cell, ``+inf`` elsewhere (in a union
        the union's box rule applies: :meth:`_in_box`)."""
        if x - x != 0.0 or y - y != 0.0:
            return _NAN_RESULT
        xmin, ymin, xmax, ymax = self.bounds
        if not (xmin <= x <= xmax and ymin <= y <= ymax):
            return _FAR
        return _PolygonField.query(self, x, y)

    def _in_box(
        self, x: float, y: float, box: tuple[float, float, float, float]
    ) -> tuple[float, tuple[float, float]]:
        """The answer as a child of a union whose box is ``box``: a point outside the box
        is answered at the nearest point of the box less the distance to it, as every
        child answers it (:meth:`DistanceField._outside`)."""
        if x - x != 0.0 or y - y != 0.0:
            return _NAN_RESULT
        xc = min(max(x, box[0]), box[2])
        yc = min(max(y, box[1]), box[3])
        xmin, ymin, xmax, ymax = self.bounds
        if not (xmin <= xc <= xmax and ymin <= yc <= ymax):
            return _FAR
        d, g = _PolygonField.query(self, xc, yc)
        if xc == x and yc == y:
            return d, g
        ox = xc - x
        oy = yc - y
        dist = math.sqrt(ox * ox + oy * oy)
        return d - dist, (ox / dist, oy / dist)

    def _inside_many(
        self, xc: FloatArray, yc: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        xmin, ymin, xmax, ymax = self.bounds
        win = (xc >= xmin) & (xc <= xmax) & (yc >= ymin) & (yc <= ymax)
        d = np.full(xc.shape, math.inf)
        gx = np.ones(xc.shape)
        gy = np.zeros(xc.shape)
        if win.any():
            d[win], gx[win], gy[win] = _PolygonField._inside_many(self, xc[win], yc[win])
        return d, gx, gy

    def query_many(
        self, xs: npt.ArrayLike, ys: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        x, y = np.broadcast_arrays(
            np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
        )
        xf, yf = x.ravel(), y.ravel()
        finite = np.isfinite(xf) & np.isfinite(yf)
        d, gx, gy = self._inside_many(np.where(finite, xf, np.inf), np.where(finite, yf, np.inf))
        d[~finite] = np.nan
        gx[~finite] = 0.0
        return d.reshape(x.shape), gx.reshape(x.shape), gy.reshape(x.shape)

    def cell_upper_bounds(self) -> FloatArray:
        raise TypeError("a zone part bounds nothing: ask the field it is a part of")

    def _to_obj(self) -> dict[str, Any]:
        return {**super()._to_obj(), "key": self.key}

    @classmethod
    def _from_tables(
        cls, obj: dict[str, Any], shape: tuple[int, int], res: float, origin: tuple[float, float]
    ) -> DistanceField:
        key = _get(obj, "key", str)
        if not 0 < len(key) <= 256:
            raise FieldFormatError(f"distance field: zone part key of {len(key)} characters")
        return _ZoneField(key, res, origin, shape, _polygon_tables(obj, shape, empty_cells=True))

    def _to_obj_v1(self) -> dict[str, Any]:
        raise ValueError("format 1 has no zone parts")


def _zone_segments(geometry: Any) -> FloatArray:
    """Oriented boundary segments of a (valid) zone: outside on the left; or an empty table."""
    g = shapely.orient_polygons(geometry, exterior_cw=True)
    rows: list[FloatArray] = []
    for part in shapely.get_parts(g):
        if part.geom_type != "Polygon" or part.is_empty or part.area <= 0.0:
            continue
        for ring in (part.exterior, *part.interiors):
            rr = _PolygonField._ring_rows(np.asarray(ring.coords, dtype=np.float64))
            if rr is not None:
                rows.append(rr)
    return np.ascontiguousarray(np.concatenate(rows)) if rows else np.zeros((0, _SEG_COLS))


def _near_segments(
    cx: FloatArray, cy: FloatArray, segs: FloatArray, slack: float, tree: Any
) -> tuple[FloatArray, npt.NDArray[np.int64], npt.NDArray[np.int32]]:
    """For each point: the distance to the nearest segment, and every (point, segment)
    pair with ``dist(point, segment) ≤ that distance + slack``, sorted by point then
    segment. Brute force in chunks, or shapely's tree for many segments."""
    if tree is not None:
        pts = shapely.points(cx, cy)
        _, dmin = tree.query_nearest(pts, return_distance=True, all_matches=False)
        dmin = np.asarray(dmin, dtype=np.float64)
        pairs = tree.query(pts, predicate="dwithin", distance=dmin + slack)
        order = np.lexsort((pairs[1], pairs[0]))
        return dmin, pairs[0][order].astype(np.int64), pairs[1][order].astype(np.int32)
    dmins: list[FloatArray] = []
    pts_: list[npt.NDArray[np.int64]] = []
    sgs: list[npt.NDArray[np.int64]] = []
    step = max(1, _PAIR_CHUNK // max(1, len(segs)))
    ax, ay, ex, ey, il2 = (segs[None, :, c] for c in range(5))
    for a in range(0, len(cx), step):
        px, py = cx[a : a + step, None], cy[a : a + step, None]
        t = np.clip(((px - ax) * ex + (py - ay) * ey) * il2, 0.0, 1.0)
        dist = np.hypot(px - ax - t * ex, py - ay - t * ey)
        dmin = dist.min(axis=1)
        pi, si = np.nonzero(dist <= (dmin + slack)[:, None])  # row-major: sorted
        dmins.append(dmin)
        pts_.append(pi + a)
        sgs.append(si)
    return (
        np.concatenate(dmins),
        np.concatenate(pts_).astype(np.int64),
        np.concatenate(sgs).astype(np.int32),
    )


def _rect_gap(
    x0: FloatArray, y0: FloatArray, x1: FloatArray, y1: FloatArray, box: tuple[float, ...]
) -> FloatArray:
    """Distance from each rectangle ``[x0, x1] × [y0, y1]`` to the rectangle ``box``."""
    bx0, by0, bx1, by1 = box
    gx = np.maximum(0.0, np.maximum(bx0 - x1, x0 - bx1))
    gy = np.maximum(0.0, np.maximum(by0 - y1, y0 - by1))
    out: FloatArray = np.hypot(gx, gy)
    return out


def _build_zone_part(
    base: DistanceField, key: str, geometry: Any, everywhere: bool
) -> _ZoneField | None:
    """:meth:`DistanceField.zone_part` (the docstring there has the rule and its proof)."""
    if not geometry.is_valid:
        geometry = shapely.make_valid(geometry)
    segs = _zone_segments(geometry)
    if len(segs) == 0:
        return None
    ny, nx = base.shape
    r = base.resolution
    x0, y0 = base.origin
    rho = r / math.sqrt(2.0)
    tol = 1e-9 * max(1.0, base._diag)
    ub = base.cell_upper_bounds()
    tiles = base._tile_upper_bounds()
    if everywhere:
        ub, tiles = np.full_like(ub, np.inf), np.full_like(tiles, np.inf)
    # 1. The window: tiles where the zone can be nearer than the base somewhere.
    tny, tnx = tiles.shape
    ti, tj = np.meshgrid(np.arange(tny), np.arange(tnx), indexing="ij")
    tx0 = (x0 + tj * _TILE * r).astype(np.float64)
    ty0 = (y0 + ti * _TILE * r).astype(np.float64)
    zbox = tuple(float(v) for v in shapely.bounds(geometry))
    gap = _rect_gap(tx0, ty0, tx0 + _TILE * r, ty0 + _TILE * r, zbox)
    cand = (gap == 0.0) | (gap - rho - tol <= tiles)  # a tile meeting the box may be inside
    if not cand.any():
        return None
    rows_t, cols_t = np.nonzero(cand)
    i0, i1 = int(rows_t.min()) * _TILE, min(ny, (int(rows_t.max()) + 1) * _TILE)
    j0, j1 = int(cols_t.min()) * _TILE, min(nx, (int(cols_t.max()) + 1) * _TILE)
    # 2. Signed distance of the zone at every cell centre of the window.
    ii, jj = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), indexing="ij")
    cx = (x0 + (jj + 0.5) * r).ravel().astype(np.float64)
    cy = (y0 + (ii + 0.5) * r).ravel().astype(np.float64)
    tree = None
    if len(segs) > _BRUTE_MAX_SEGS:
        ends = np.stack([segs[:, 0:2], segs[:, 0:2] + segs[:, 2:4]], axis=1)
        tree = shapely.STRtree(shapely.linestrings(ends))
    dist, pc, sc = _near_segments(cx, cy, segs, 2.0 * rho + tol, tree)
    shapely.prepare(geometry)
    inside = shapely.contains_xy(geometry, cx, cy)
    sd = np.where(inside, -dist, dist)
    # 3. Keep the cells where the zone can beat the base: sd(c) − ρ ≤ U(C).
    keep = (sd - rho - tol <= ub[i0:i1, j0:j1].ravel()).reshape(ii.shape)
    if not keep.any():
        return None
    kr, kc = np.nonzero(keep)
    a0, a1, b0, b1 = int(kr.min()), int(kr.max()) + 1, int(kc.min()), int(kc.max()) + 1
    keep = keep[a0:a1, b0:b1]
    # 4. Candidates of the kept cells: every segment within dist(c) + 2ρ of the centre
    #    (the nearest segment to any point of the cell is), renumbered in the shrunk window.
    h, w = a1 - a0, b1 - b0
    sub = np.full(ii.shape, -1, dtype=np.int64)
    sub[a0:a1, b0:b1] = np.where(keep, np.arange(h * w).reshape(h, w), -1)
    cell = sub.ravel()[pc]
    mine = cell >= 0
    counts = np.bincount(cell[mine], minlength=h * w)
    ptr = np.zeros(h * w + 1, dtype=np.int64)
    np.cumsum(counts, out=ptr[1:])
    origin = (x0 + (j0 + b0) * r, y0 + (i0 + a0) * r)
    return _ZoneField(key, r, origin, (h, w), (segs, ptr, sc[mine]))
