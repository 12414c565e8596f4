"""Signed Euclidean distance fields: build, union, serialize, query ``d`` and ``∇d``.

Frame and units: the map frame, metres. A field lives on a grid of ``shape =
(ny, nx)`` square cells of edge ``r = resolution`` (m); ``origin = (x0, y0)``
is the lower-left corner of cell ``[0, 0]``; row ``i`` is the y index, row 0
at the bottom (as ``nav_msgs/OccupancyGrid``, see :mod:`safenav.maps`).

The obstacle geometry ``O`` is the occupied cell squares (``from_occupancy``)
or the exact polygons (``from_polygons``), **plus everything outside the grid
box** ``B = bounds``: the box edge is an obstacle boundary, so the field is
conservative near and beyond the edge of the map. With ``F = B \\ O`` the free
space, the signed distance is

    d(p) = +dist(p, O)   for p in F,      d(p) = −dist(p, F)   for p in O,

and ``∇d`` has unit length (``‖∇d‖ = 1``) wherever ``d ≠ 0``. The gradient is
computed from the nearest obstacle point ``q``: ``∇d = (p − q)/‖p − q‖``
outside, ``(q − p)/‖p − q‖`` inside — never by finite differences — so it
switches exactly on ridges (the medial axis), as the true field does.

Points outside ``B`` are answered with ``d(p) = d(p') − ‖p − p'‖`` where ``p'``
is the nearest point of ``B`` (``d(p') ≤ 0`` there), gradient ``(p' − p)/‖p' − p‖``
(pointing into the box). Since ``d`` is 1-Lipschitz this never exceeds the
true signed distance.

``margin`` (m) bounds the overestimate ``d(p) − d_true(p)`` for every ``p``:

- ``from_polygons``: distances are exact (each cell stores every boundary
  segment that can be nearest to a point of the cell, see
  :meth:`DistanceField.from_polygons`), so ``margin`` is a floating-point
  tolerance, ``1e-9`` m.
- ``from_occupancy``: ``margin = 0.54·r`` (2.7 cm at 5 cm cells), a rigorous
  worst-case bound (derivation in :meth:`DistanceField.from_occupancy`; it
  was ``√2·r`` before); on random geometry the measured overestimate is
  at most ``0.49·r`` (see the tests). Inside obstacles the occupancy field
  only underestimates.

``query`` is the 100 Hz hot path: pure Python, no numpy temporaries, never
raises; NaN or infinite input returns ``(nan, (0.0, 0.0))``.
"""

from __future__ import annotations

import array
import functools
import hashlib
import logging
import math
import struct
import zlib
from collections.abc import Callable, Iterable
from typing import Any, NamedTuple

import msgpack
import numpy as np
import numpy.typing as npt
import shapely
from scipy import ndimage

from safenav.errors import FieldFormatError
from safenav.maps import OccupancyMap, grid_shape_for_bounds

__all__ = ["FORMAT_VERSION", "MAGIC", "DistanceField", "KernelTables"]

_LOG = logging.getLogger(__name__)

MAGIC = b"SNDF"
FORMAT_VERSION = 2
#: Deepest nesting of unions :meth:`DistanceField.from_bytes` accepts (writers flatten
#: unions, so real fields have one level); deeper input is a FieldFormatError, never a
#: RecursionError.
_MAX_UNION_DEPTH = 8
_HEADER = struct.Struct("<4sHH32sQ")  # magic, version, reserved, sha256(body), len(payload)
# zlib level of every table: 1 keeps a 100 m random map's encode well under a
# second (level 6 took ~2 s for ~30 % less).
_ZLIB_LEVEL = 1
# Format 1 (zlib of the whole body): bound on the inflated body.
_MAX_V1_BODY_BYTES = 1 << 30
# Format 2: largest grid decoded (8192² cells, 410 m square at 5 cm).
_MAX_DECODE_CELLS = 1 << 26
#: Most zone parts one field (or one zone delta) may have.
_MAX_ZONE_PARTS = 4096
# Format 2: largest |coordinate| (m) or normal component in a segment table.
_MAX_SEG_ABS = 1.0e9
_POLY_MARGIN_M = 1e-9
# Occupancy margin in cells (proof in DistanceField.from_occupancy).
_OCC_MARGIN_CELLS = 0.54
_SEG_COLS = 11  # ax, ay, ex, ey, 1/|e|², nx, ny, na_x, na_y, nb_x, nb_y
_CHUNK_CELLS = 250_000
# Star bits of an obstacle lattice vertex: which unit edges leaving it lie in the set.
_R, _L, _U, _D = 1, 2, 4, 8
# Feature code of a lattice vertex: star_bits << 32 | fi << 16 | fj (fi, fj < 2**16).
_MAX_VERTICES_PER_SIDE = 0xFFFF

FloatArray = npt.NDArray[np.float64]
_NAN_RESULT: tuple[float, tuple[float, float]] = (math.nan, (0.0, 0.0))


def _same_float(a: float, b: float, scale: float) -> bool:
    return abs(a - b) <= 1e-9 * max(1.0, abs(scale))


#: Columns of :attr:`KernelTables.meta` (one row per child field).
META_COLS = (
    "kind",
    "x0",
    "y0",
    "inv_r",
    "r",
    "nx",
    "ny",
    "nxv",
    "xmin",
    "ymin",
    "xmax",
    "ymax",
    "diag",
)
KIND_OCCUPANCY = 0.0
KIND_POLYGONS = 1.0
#: A zone part (:meth:`DistanceField.zone_part`): polygon tables on a window of the union's
#: lattice; +inf outside its window and in a cell with no candidate; a point outside the
#: union's box is answered at the nearest point of the union's box (child 0's).
KIND_ZONE = 2.0


class KernelTables(NamedTuple):
    """A field's query tables as flat arrays, for compiled kernels (``robot.safety_filter.fast``).

    One row of ``meta`` and ``offs`` per child: one for a plain field, a union's
    children in order. ``meta`` (float64, nchild × 13, columns :data:`META_COLS`):
    kind (0 occupancy, 1 polygons, 2 zone part), the grid (origin, 1/r, r, nx, ny, nx + 1), the
    box bounds and the box diagonal. ``offs`` (int64, nchild × 5): where the child's
    part starts in ``cells``, ``codes``, ``segs`` (rows), ``ptr`` and ``idx``, the
    children's query tables concatenated: ``cells`` (uint8, 1 = occupied) and
    ``codes`` (int64 vertex codes) of occupancy children, ``segs`` (float64, n × 11),
    ``ptr`` (int64 CSR) and ``idx`` (int32) of polygon children. All C-contiguous
    and writeable, so that one compiled signature serves every field.

    ``lipschitz_defect_m`` (m) is a bound L with ``d(q) ≥ d(p) − ‖p − q‖ − L``
    wherever ``d(p) > L + ‖p − q‖``: polygon fields are exact (L = their margin, a
    rounding tolerance); an occupancy field overestimates the distance by at most
    its margin 0.54 r and never underestimates it in free space, so L = r bounds it
    with room to spare; a union takes the largest of its children's.
    """

    meta: FloatArray
    offs: npt.NDArray[np.int64]
    cells: npt.NDArray[np.uint8]
    codes: npt.NDArray[np.int64]
    segs: FloatArray
    ptr: npt.NDArray[np.int64]
    idx: npt.NDArray[np.int32]
    lipschitz_defect_m: float
    #: The seven arrays above in order, as the kernels take them.
    arrays: tuple[
        FloatArray,
        npt.NDArray[np.int64],
        npt.NDArray[np.uint8],
        npt.NDArray[np.int64],
        FloatArray,
        npt.NDArray[np.int64],
        npt.NDArray[np.int32],
    ]


def _flat(a: npt.ArrayLike, dtype: type) -> npt.NDArray[Any]:
    out: npt.NDArray[Any] = np.ascontiguousarray(a, dtype=dtype)
    return out if out.flags.writeable else out.copy()


class DistanceField:
    """A signed Euclidean distance field on a grid (see the module docstring).

    Build with :meth:`from_occupancy`, :meth:`from_map` or :meth:`from_polygons`;
    combine with :meth:`union`; query with :meth:`query` / :meth:`query_many`.

    Attributes:
        resolution: cell edge r (m).
        origin: ``(x0, y0)``, lower-left corner of cell ``[0, 0]`` (m).
        shape: ``(ny, nx)`` cells.
        bounds: ``(xmin, ymin, xmax, ymax)`` of the grid box (m).
        margin: upper bound (m) of ``d − d_true`` (the filter subtracts it).
    """

    resolution: float
    origin: tuple[float, float]
    shape: tuple[int, int]
    bounds: tuple[float, float, float, float]
    margin: float

    def _init_grid(
        self, resolution: float, origin: tuple[float, float], shape: tuple[int, int]
    ) -> None:
        self.resolution = float(resolution)
        self.origin = (float(origin[0]), float(origin[1]))
        self.shape = (int(shape[0]), int(shape[1]))
        ny, nx = self.shape
        x0, y0 = self.origin
        self.bounds = (x0, y0, x0 + nx * self.resolution, y0 + ny * self.resolution)
        xmin, ymin, xmax, ymax = self.bounds
        self._diag = math.hypot(xmax - xmin, ymax - ymin)
        self._body: bytes | None = None
        self._obj: dict[str, Any] | None = None
        self._dgrid: FloatArray | None = None
        self._ktables: KernelTables | None = None
        self._ubound: FloatArray | None = None
        self._utiles: FloatArray | None = None

    # ------------------------------------------------------------------ build
    @classmethod
    def from_occupancy(
        cls,
        grid: npt.ArrayLike,
        *,
        resolution: float,
        origin: tuple[float, float],
    ) -> DistanceField:
        """Field of the occupied cell squares of ``grid`` (truthy = occupied).

        Method: with ``S`` the union of closed occupied squares (and the
        outside of the box), the point of ``S`` nearest to a lattice vertex
        (cell corner) is itself a lattice vertex of ``S`` (the distance from an
        integer point to a closed unit lattice square is attained at the
        clamp of its coordinates, a corner of the square) — so one exact
        Euclidean feature transform over the ``(ny+1)×(nx+1)`` vertex lattice
        (scipy's ``distance_transform_edt`` algorithm, compiled with numba:
        see ``_vertex_codes``) gives the *exact* distance ``D(v) = dist(v, S)``
        and a nearest obstacle vertex ``w(v)`` at every corner. A query at ``p`` in cell
        ``C`` takes the features ``w(v_k)`` of the 4 corners of ``C`` and
        returns the exact distance from ``p`` to the obstacle edges leaving
        them (their "stars"), or ``‖p − w(v_k)‖`` where the projection falls
        outside an edge. The free set ``F̄`` inside obstacles (``d < 0``) is
        handled the same way; both signs share the one EDT, seeded with the
        vertices on the boundary ``∂S`` (see ``_vertex_codes``). Cost: one
        feature transform (two passes over the lattice) that also computes
        the star bits and writes the per-vertex table.

        Margin (rigorous, r = cell edge). Let ``p`` lie in a free cell ``C``,
        ``q*`` be its nearest point of ``S`` (``d_true = ‖p − q*‖``) and ``e =
        [a, b]`` a unit lattice edge of ``∂S`` containing ``q*``.

        1. Every candidate is a point of ``S``, so ``d ≥ d_true`` outside
           (and ``d ≤ d_true`` inside: never optimistic there).
        2. If ``a`` or ``b`` is a corner ``v`` of ``C``, then ``v ∈ S``,
           ``w(v) = v`` and ``e`` is in its star: ``d = d_true`` exactly.
        3. Otherwise ``dist(C, e) ≥ r``: the only lattice points closer than
           ``r`` to ``C`` are its corners, and every lattice edge meeting that
           open neighbourhood ends at one. So ``L = d_true ≥ r``.
        4. For each corner ``v``: ``D(v) ≤ min(‖v − a‖, ‖v − b‖, ‖v − q*‖)``
           and ``d ≤ ‖p − w(v)‖ ≤ ‖p − v‖ + D(v)``, hence
           ``d − d_true ≤ E(p, e) = min_v (‖p − v‖ + min(‖v−a‖, ‖v−b‖, ‖v−q*‖)) − dist(p, e)``.
        5. Near edges, ``dist(C, e) < 64 r``: a finite set of edges. ``E`` is
           3-Lipschitz in ``p`` (``q*`` is a projection, 1-Lipschitz), so its
           maximum over a 201 × 201 grid of ``p ∈ C`` plus ``3·(r/200)/√2``
           bounds it: ``0.5245 r + 0.0106 r ≤ 0.536 r`` (the maximum, at an
           edge 3–4 cells away, is reproduced by a test on a smaller window).
        6. Far edges, ``L ≥ 64 r``: with ``ρ = ‖p − v‖ ≤ √2 r``, ``u = (q* − p)/L``
           and θ the angle between ``v − p`` and ``u``,
           ``‖v − q*‖ = √((L − ρ cos θ)² + ρ² sin² θ) ≤ L − ρ cos θ + ρ²/(2(L − ρ))``,
           so ``E ≤ min_v (ρ_v − (v − p)·u) + r²/(L − √2 r)``. The first term is
           at most ``r/2`` (attained at the midpoint of a side with ``u`` its
           outward normal; grid certificate over ``p`` and ``u``: ``≤ 0.510 r``),
           the second ``≤ 0.016 r``: ``E ≤ 0.526 r``.

        Hence ``margin = 0.54 r``. The proof uses of ``w(v)`` only that it is
        *a* nearest obstacle vertex, ``‖v − w(v)‖ = D(v)`` (and ``w(v) = v``
        when ``D(v) = 0``, the only vertex at distance 0), so it holds
        whichever nearest vertex a transform picks at ties. Outside the box the answer
        ``d(p') − ‖p − p'‖`` inherits the bound (``d_true`` is 1-Lipschitz).
        The relaxation in step 4 ignores the stars; the measured worst case on
        random maps is ``0.45 r`` at uniform points and ``0.49 r`` at points
        placed on cell sides (see the tests).

        Raises:
            ValueError: grid not 2-D/empty, resolution not finite and > 0, or
                origin not finite.
        """
        g = np.asarray(grid)
        if g.ndim != 2 or g.shape[0] < 1 or g.shape[1] < 1:
            raise ValueError(f"grid must be a non-empty 2-D array (got shape {g.shape})")
        r = float(resolution)
        if not (math.isfinite(r) and r > 0.0):
            raise ValueError(f"resolution must be finite and > 0 (got {resolution!r})")
        ox, oy = float(origin[0]), float(origin[1])
        if not (math.isfinite(ox) and math.isfinite(oy)):
            raise ValueError(f"origin must be finite (got {origin!r})")
        return _OccupancyField(g.astype(bool), r, (ox, oy))

    @classmethod
    def from_map(cls, occ: OccupancyMap) -> DistanceField:
        """Field of an :class:`~safenav.maps.OccupancyMap` (unknown = occupied)."""
        return cls.from_occupancy(occ.grid, resolution=occ.resolution_m, origin=occ.origin_xy_m)

    @classmethod
    def from_polygons(
        cls,
        polygons: Iterable[Any],
        *,
        bounds: tuple[float, float, float, float],
        resolution: float,
    ) -> DistanceField:
        """Exact field of shapely polygons inside the box ``bounds`` (m).

        The grid starts at ``(xmin, ymin)`` and is rounded up to whole cells.
        The free space ``F = box \\ ∪polygons`` is computed with shapely; its
        boundary is split into segments. Each cell ``C`` (centre ``c``,
        half-diagonal ``ρ = r/√2``) stores every segment ``s`` with
        ``dist(c, s) ≤ U_C + ρ``, where ``U_C = max_k dist(v_k, s_c)`` over the
        corners ``v_k`` of ``C`` and ``s_c`` any segment (one near ``c``,
        found by an EDT over the cells the segments cross).
        For ``p ∈ C`` the nearest segment ``s*`` satisfies
        ``dist(p, s*) ≤ dist(p, s_c) ≤ U_C`` (a convex function peaks at a
        corner), hence ``dist(c, s*) ≤ U_C + ρ``: it is stored, and the query's
        minimum over the stored segments is the exact distance. The sign comes
        from the angle-weighted pseudo-normal at the nearest point.
        ``margin = 1e-9`` m (rounding).

        Raises:
            ValueError: bad bounds or resolution.
        """
        return _PolygonField(list(polygons), bounds, float(resolution))

    def union(self, other: DistanceField) -> DistanceField:
        """Field of the union of both obstacle sets: ``d = min(d_self, d_other)``.

        Both fields must be on the same grid (resolution, origin, shape), else
        ``ValueError``. The gradient is the one of the smaller ``d`` (``self``
        on a tie). ``margin = max`` of both.
        """
        if not isinstance(other, DistanceField):
            raise TypeError(f"union needs a DistanceField (got {type(other).__name__})")
        if (
            self.shape != other.shape
            or not _same_float(self.resolution, other.resolution, self.resolution)
            or not _same_float(self.origin[0], other.origin[0], self._diag)
            or not _same_float(self.origin[1], other.origin[1], self._diag)
        ):
            raise ValueError(
                "union needs fields on the same grid: "
                f"shape {self.shape} vs {other.shape}, resolution {self.resolution} vs "
                f"{other.resolution}, origin {self.origin} vs {other.origin}"
            )
        children: list[DistanceField] = []
        for f in (self, other):
            children.extend(f._children if isinstance(f, _UnionField) else [f])
        return _UnionField(children)

    # ------------------------------------------------------------------ query
    def query(self, x: float, y: float) -> tuple[float, tuple[float, float]]:
        """Signed distance ``d`` (m) at ``(x, y)`` (map frame, m) and its unit gradient."""
        raise NotImplementedError

    def query_many(
        self, xs: npt.ArrayLike, ys: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Vectorised :meth:`query`: ``(d, gx, gy)`` arrays of the broadcast shape.

        Agrees with :meth:`query` to rounding (same formulas, same tie-breaking).
        """
        x, y = np.broadcast_arrays(
            np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
        )
        shp = x.shape
        xf = x.ravel()
        yf = y.ravel()
        finite = np.isfinite(xf) & np.isfinite(yf)
        xmin, ymin, xmax, ymax = self.bounds
        xs0 = np.where(finite, xf, xmin)
        ys0 = np.where(finite, yf, ymin)
        xc = np.minimum(np.maximum(xs0, xmin), xmax)
        yc = np.minimum(np.maximum(ys0, ymin), ymax)
        d, gx, gy = self._inside_many(xc, yc)
        ox = xc - xs0
        oy = yc - ys0
        out = (ox != 0.0) | (oy != 0.0)
        if out.any():
            dist = np.sqrt(ox[out] * ox[out] + oy[out] * oy[out])
            d[out] = d[out] - dist
            gx[out] = ox[out] / dist
            gy[out] = oy[out] / dist
        d[~finite] = np.nan
        gx[~finite] = 0.0
        gy[~finite] = 0.0
        return d.reshape(shp), gx.reshape(shp), gy.reshape(shp)

    def _inside_many(
        self, xc: FloatArray, yc: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        raise NotImplementedError

    def _outside(self, x: float, y: float) -> tuple[float, tuple[float, float]]:
        """Answer for a finite point outside the box (see module docstring)."""
        xmin, ymin, xmax, ymax = self.bounds
        xc = min(max(x, xmin), xmax)
        yc = min(max(y, ymin), ymax)
        d_in, _ = self.query(xc, yc)
        ox = xc - x
        oy = yc - y
        dist = math.sqrt(ox * ox + oy * oy)
        return d_in - dist, (ox / dist, oy / dist)

    def kernel_tables(self) -> KernelTables:
        """The query tables as flat arrays for compiled kernels (built once, cached)."""
        if self._ktables is None:
            children = self._children if isinstance(self, _UnionField) else [self]
            self._ktables = _kernel_tables(children)
        return self._ktables

    # ------------------------------------------------------------ zone parts
    def cell_upper_bounds(self) -> FloatArray:
        """``U[i, j] ≥ sup d(p)`` over the points ``p`` of cell ``(i, j)``, shape ``(ny, nx)``
        (what :meth:`query` answers, not the true distance; computed once, cached)."""
        if self._ubound is None:
            self._ubound = self._upper_bounds()
        return self._ubound

    def _upper_bounds(self) -> FloatArray:
        raise NotImplementedError

    def prepare_zone_parts(self) -> None:
        """Compute now what :meth:`zone_part` reads of this field (the cell and tile upper
        bounds, once: a few hundred ms on a 2000 × 2000 grid), so the first zone is fast."""
        self._tile_upper_bounds()

    def _tile_upper_bounds(self) -> FloatArray:
        """The largest :meth:`cell_upper_bounds` of each tile of ``_TILE`` × ``_TILE`` cells."""
        if self._utiles is None:
            ub = self.cell_upper_bounds()
            ny, nx = ub.shape
            ty, tx = -(-ny // _TILE), -(-nx // _TILE)
            pad = np.full((ty * _TILE, tx * _TILE), -np.inf)
            pad[:ny, :nx] = ub
            self._utiles = pad.reshape(ty, _TILE, tx, _TILE).max(axis=(1, 3))
        return self._utiles

    def zone_part(
        self, key: str, geometry: Any, *, everywhere: bool = False
    ) -> DistanceField | None:
        """One forbidden zone (shapely polygon) as a part of this field (the base: the map).

        ``key`` names the part (:func:`zone_part_key`). The part stores, on a
        window of this field's lattice, each cell's boundary segments of the zone
        that can be nearest to a point of the cell — only in the cells where the
        zone can be nearer than this field. Elsewhere it answers ``+inf``. None
        if the zone is nearer nowhere (or has no area).

        Why the union with the part equals the union with the zone's full exact
        field: for a cell ``C`` with centre ``c`` and half-diagonal ``ρ``, the
        zone's signed distance ``s`` is 1-Lipschitz, so ``s(p) ≥ s(c) − ρ`` on
        ``C``, and this field's answer is at most ``U(C)``
        (:meth:`cell_upper_bounds`). Where ``s(c) − ρ > U(C)`` the zone's
        distance exceeds this field's everywhere in ``C``: the minimum — and its
        gradient, the first child's on a tie — is this field's, with or without
        the zone. The search window is the tiles of ``_TILE`` cells whose box
        meets the zone's bounding box or whose gap to it, less ``ρ``, is at most
        the tile's largest ``U``. In a kept cell the nearest segment ``s*`` to
        any ``p ∈ C`` has ``dist(c, s*) ≤ dist(p, s*) + ρ ≤ dist(c) + 2ρ``
        (``dist(c)`` the distance from ``c`` to the boundary), so every segment
        within ``dist(c) + 2ρ`` is stored. The part depends only on the zone and
        on this field: a field with zone parts is the same, bit for bit,
        whatever order the parts were built and added in (:meth:`with_zone_parts`).

        ``everywhere=True`` keeps every cell of the grid instead: the zone's field on
        the whole grid, as a part (the whole rebuild, the reference of the tests and
        of ``bench_zones``).
        """
        if self.zone_parts:
            raise ValueError("zone_part needs the base field (without zone parts)")
        return _build_zone_part(self, key, geometry, everywhere)

    @property
    def zone_parts(self) -> dict[str, DistanceField]:
        """The zone parts of this field, by key (empty for a field without zones)."""
        return {}

    @property
    def base_field(self) -> DistanceField:
        """This field without its zone parts."""
        return self

    def with_zone_parts(self, parts: Iterable[DistanceField]) -> DistanceField:
        """The base of this field with ``parts`` (from :meth:`zone_part` of that base):
        the base's children, then the parts in the order of their keys (so the result
        does not depend on the order they are given in). Raises ValueError for a part
        not on this field's lattice, or two parts with one key."""
        base = self.base_field
        zs = sorted(parts, key=lambda z: z.key if isinstance(z, _ZoneField) else "")
        keys = [z.key for z in zs if isinstance(z, _ZoneField)]
        if len(keys) != len(zs):
            raise ValueError("with_zone_parts takes zone parts (from zone_part)")
        if len(set(keys)) != len(keys):
            raise ValueError(f"with_zone_parts: a key given twice in {keys}")
        for z in zs:
            _check_on_lattice(z, base)
        if not zs:
            return base
        children = base._children if isinstance(base, _UnionField) else [base]
        return _UnionField([*children, *zs])

    def zone_delta_bytes(self) -> bytes:
        """This field's zone parts, as a delta on its :attr:`base_field` that
        :meth:`with_zone_delta` of that base reads back (msgpack: the parts' bodies in
        key order; empty for a field without zones). Cumulative: the delta carries
        every part, so a receiver needs only the base and the latest delta."""
        parts = [self.zone_parts[k]._wire_obj() for k in sorted(self.zone_parts)]
        return msgpack.packb({"zone_parts": parts}, use_bin_type=True)

    def with_zone_delta(self, data: bytes) -> DistanceField:
        """The base of this field with the zone parts of ``data`` (:meth:`zone_delta_bytes`
        of a field on the same base): equal, bit for bit, to the field that wrote it.

        Raises:
            FieldFormatError: undecodable data, a part that is not a zone part, two parts
                with one key or out of order, or a part off this field's lattice.
        """
        try:
            obj = msgpack.unpackb(data, raw=False)
        except Exception as exc:  # msgpack raises several types
            raise FieldFormatError(
                f"zone delta: undecodable ({type(exc).__name__}: {exc})"
            ) from exc
        if not isinstance(obj, dict) or set(obj) != {"zone_parts"}:
            raise FieldFormatError("zone delta: must be a map with the one key 'zone_parts'")
        items = _get(obj, "zone_parts", list)
        if len(items) > _MAX_ZONE_PARTS:
            raise FieldFormatError(
                f"zone delta: {len(items)} zone parts, at most {_MAX_ZONE_PARTS}"
            )
        parts = [_from_obj(item, depth=1) for item in items]
        keys = [p.key if isinstance(p, _ZoneField) else None for p in parts]
        if None in keys:
            raise FieldFormatError("zone delta: an item is not a zone part")
        if keys != sorted(set(keys)):  # type: ignore[type-var]
            raise FieldFormatError(f"zone delta: keys must be distinct and in order ({keys})")
        try:
            return self.with_zone_parts(parts)
        except ValueError as exc:
            raise FieldFormatError(f"zone delta: {exc}") from exc

    @property
    def distance_grid(self) -> FloatArray:
        """Signed distance (m) at every cell centre, shape ``(ny, nx)`` (for plots)."""
        if self._dgrid is None:
            ny, nx = self.shape
            r = self.resolution
            xs = self.origin[0] + (np.arange(nx) + 0.5) * r
            ys = self.origin[1] + (np.arange(ny) + 0.5) * r
            xx, yy = np.meshgrid(xs, ys)
            self._dgrid = self.query_many(xx, yy)[0]
        return self._dgrid

    # ---------------------------------------------------------- serialization
    def _to_obj(self) -> dict[str, Any]:
        raise NotImplementedError

    def _wire_obj(self) -> dict[str, Any]:
        """The version-2 body object, built once (a union reuses its children's)."""
        if self._obj is None:
            self._obj = self._to_obj()
        return self._obj

    def _body_bytes(self) -> bytes:
        if self._body is None:
            self._body = msgpack.packb(self._wire_obj(), use_bin_type=True)
        return self._body

    @property
    def checksum(self) -> str:
        """SHA-256 (hex) of the serialized body: identifies the field's content."""
        return hashlib.sha256(self._body_bytes()).hexdigest()

    def to_bytes(self) -> bytes:
        """Versioned encoding (format 2): header (magic, version, sha256(body)) + body.

        The body is a msgpack map of the grid parameters and every table the
        query reads, each array zlib-compressed on its own (level
        ``_ZLIB_LEVEL``): occupancy fields carry the cell bits and the
        per-vertex nearest feature and star bits, polygon fields the
        segments and the per-cell candidate lists (CSR), unions their
        children. :meth:`from_bytes` therefore runs no distance transform and
        no geometry. The body of a field is built once and cached; a union
        reuses its children's compressed tables, so re-encoding a map ∪ zones
        field only compresses the zone tables.
        """
        body = self._body_bytes()
        digest = hashlib.sha256(body).digest()
        return _HEADER.pack(MAGIC, FORMAT_VERSION, 0, digest, len(body)) + body

    @classmethod
    def from_bytes(cls, b: bytes) -> DistanceField:
        """Decode :meth:`to_bytes` output (format 2, or the older format 1).

        Format 2 costs a SHA-256, the decompression of each table (bounded by
        the size its shape implies), range checks and reshaping. Format 1
        bodies carry only the occupancy bits, so decoding one recomputes the
        distance transform (as before); its field re-encodes as format 2
        (a different :attr:`checksum`).

        Raises:
            FieldFormatError: truncated data, bad magic, unsupported version,
                corrupt payload, checksum mismatch, or inconsistent shapes or
                index ranges.
        """
        data = bytes(b)
        if len(data) < _HEADER.size:
            raise FieldFormatError(
                f"distance field: truncated: {len(data)} bytes, header needs {_HEADER.size}"
            )
        magic, version, _reserved, digest, plen = _HEADER.unpack_from(data, 0)
        if magic != MAGIC:
            raise FieldFormatError(f"distance field: bad magic {magic!r} (expected {MAGIC!r})")
        if version not in (1, FORMAT_VERSION):
            raise FieldFormatError(
                f"distance field: unsupported format version {version} "
                f"(supported: 1, {FORMAT_VERSION})"
            )
        payload = data[_HEADER.size :]
        if len(payload) != plen:
            raise FieldFormatError(
                f"distance field: truncated: payload has {len(payload)} bytes, header says {plen}"
            )
        body = _inflate(payload, _MAX_V1_BODY_BYTES, "payload") if version == 1 else payload
        if hashlib.sha256(body).digest() != digest:
            raise FieldFormatError(
                "distance field: checksum mismatch "
                f"(header {digest.hex()[:16]}…, data {hashlib.sha256(body).hexdigest()[:16]}…)"
            )
        try:
            obj = msgpack.unpackb(body, raw=False)
        except Exception as exc:  # msgpack raises several types
            raise FieldFormatError(
                f"distance field: undecodable body ({type(exc).__name__}: {exc})"
            ) from exc
        if version == 1:
            return _from_obj_v1(obj)
        field = _from_obj(obj)
        field._body = body
        return field

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(shape={self.shape}, resolution={self.resolution}, "
            f"origin={self.origin}, margin={self.margin:.3g})"
        )


def _kernel_tables(children: list[DistanceField]) -> KernelTables:
    meta = np.zeros((len(children), len(META_COLS)))
    offs = np.zeros((len(children), 5), dtype=np.int64)
    cells: list[npt.NDArray[np.uint8]] = []
    codes: list[npt.NDArray[np.int64]] = []
    segs: list[FloatArray] = []
    ptrs: list[npt.NDArray[np.int64]] = []
    idxs: list[npt.NDArray[np.int32]] = []
    sizes = [0, 0, 0, 0, 0]
    lip = 0.0
    for c, f in enumerate(children):
        ny, nx = f.shape
        xmin, ymin, xmax, ymax = f.bounds
        kind = (
            KIND_OCCUPANCY
            if isinstance(f, _OccupancyField)
            else KIND_ZONE
            if isinstance(f, _ZoneField)
            else KIND_POLYGONS
        )
        r = f.resolution
        meta[c] = (
            kind,
            f.origin[0],
            f.origin[1],
            1.0 / r,
            r,
            nx,
            ny,
            nx + 1,
            xmin,
            ymin,
            xmax,
            ymax,
            f._diag,
        )
        offs[c] = sizes
        if isinstance(f, _OccupancyField):
            cells.append(_flat(f._cells, np.uint8))
            codes.append(_flat(f._codes, np.int64))
            sizes[0] += len(cells[-1])
            sizes[1] += len(codes[-1])
            lip = max(lip, r)
        else:
            assert isinstance(f, _PolygonField)
            segs.append(_flat(f._segs, np.float64).reshape(-1, _SEG_COLS))
            ptrs.append(_flat(f._ptr, np.int64))
            idxs.append(_flat(f._idx, np.int32))
            sizes[2] += len(segs[-1])
            sizes[3] += len(ptrs[-1])
            sizes[4] += len(idxs[-1])
            lip = max(lip, f.margin)

    def cat(parts: list[npt.NDArray[Any]], dtype: type, shape: tuple[int, ...]) -> Any:
        if not parts:
            return np.zeros(shape, dtype=dtype)
        return parts[0] if len(parts) == 1 else np.ascontiguousarray(np.concatenate(parts))

    arrays = (
        meta,
        offs,
        cat(cells, np.uint8, (0,)),
        cat(codes, np.int64, (0,)),
        cat(segs, np.float64, (0, _SEG_COLS)),
        cat(ptrs, np.int64, (0,)),
        cat(idxs, np.int32, (0,)),
    )
    return KernelTables(*arrays, lip, arrays)


# ---------------------------------------------------------------- occupancy
class _OccupancyField(DistanceField):
    def __init__(
        self,
        grid: npt.NDArray[np.bool_],
        resolution: float,
        origin: tuple[float, float],
        *,
        codes: npt.NDArray[np.int64] | None = None,
    ) -> None:
        self._init_grid(resolution, origin, grid.shape)
        self._grid = np.ascontiguousarray(grid, dtype=bool)
        self.margin = _OCC_MARGIN_CELLS * self.resolution
        ny, nx = self.shape
        nxv = nx + 1
        if nxv > _MAX_VERTICES_PER_SIDE or ny + 1 > _MAX_VERTICES_PER_SIDE:
            raise ValueError(f"grid too large: shape {self.shape}, at most 65534 cells per side")
        self._cells = self._grid.ravel().view(np.uint8)
        # array.array indexing is ~2x faster than ndarray.item() on the hot path;
        # the ndarray views the same memory (one copy of the table, not two).
        if codes is None:
            # Built in place: the transform writes into the table's own buffer.
            self._a_codes = array.array("q", [0]) * ((ny + 1) * nxv)
            self._vertex_codes(self._grid, nxv, np.frombuffer(self._a_codes, dtype=np.int64))
        else:
            # ``codes`` (decoded from the wire) replaces the transform.
            self._a_codes = array.array("q")
            self._a_codes.frombytes(np.ascontiguousarray(codes, dtype=np.int64).data.cast("B"))
        self._codes: npt.NDArray[np.int64] = np.frombuffer(self._a_codes, dtype=np.int64)
        self._a_cells = array.array("b")
        self._a_cells.frombytes(self._cells.data.cast("B"))
        self._nxv = nxv
        r = self.resolution
        x0, y0 = self.origin
        xmin, ymin, xmax, ymax = self.bounds
        self._p = (x0, y0, 1.0 / r, r, nx, ny, nxv, xmin, ymin, xmax, ymax)

    @staticmethod
    def _vertex_codes(
        grid: npt.NDArray[np.bool_], nxv: int, out: npt.NDArray[np.int64] | None = None
    ) -> npt.NDArray[np.int64]:
        """Per lattice vertex: ``neg(w) << 36 | pos(w) << 32 | w_i << 16 | w_j``.

        ``w`` is the vertex's feature and ``pos(w)`` / ``neg(w)`` its star bits
        in ``S`` (obstacle side, read by free cells) and in ``F̄`` (free side,
        read by occupied cells). Both sides share **one** exact feature
        transform over the boundary vertices ``∂`` (vertices touching an occupied and a free
        padded cell): for a vertex ``v ∉ S`` the nearest point of ``S`` is a
        lattice vertex ``w`` of ``S`` (see :meth:`DistanceField.from_occupancy`)
        with a free cell next to it (else ``w`` is interior to ``S`` and the
        segment ``vw`` meets ``S`` before ``w``), i.e. ``w ∈ ∂``;
        symmetrically for ``v`` interior to ``S`` and the set ``F̄``; a vertex
        of ``∂`` is its own feature on both sides. The corners of a free cell
        are never interior to ``S`` (nor those of an occupied cell interior to
        ``F̄``), so every vertex a query reads carries the exact nearest
        feature of the side it reads. Returns −1 everywhere when ``∂`` is
        empty (every cell occupied).

        The transform is :mod:`safenav._vertex_ft` (numba), bit-identical to
        :func:`_vertex_codes_scipy` (scipy's ``distance_transform_edt``, the
        reference and the fallback where numba cannot be loaded): the same
        feature at every vertex, ties included, hence the same tables and
        checksum whichever runs. ``out`` (int64, one item per vertex), if
        given, receives the codes.
        """
        fast = _fast_vertex_codes()
        if fast is not None:
            return fast(grid, out)
        codes = _vertex_codes_scipy(grid, nxv)
        if out is None:
            return codes
        out[:] = codes
        return out

    def _upper_bounds(self) -> FloatArray:
        """A free cell's query is at most the distance to a corner's feature vertex, so at
        most ``min_k ‖v_k − w_k‖ + √2 r`` over its corners ``v_k``; an occupied cell's is ≤ 0."""
        ny, nx = self.shape
        r = self.resolution
        codes = self._codes.reshape(ny + 1, nx + 1)
        if codes[0, 0] < 0:  # every cell occupied
            return np.zeros(self.shape)
        vi, vj = np.indices(codes.shape)
        dv = r * np.hypot(vi - ((codes >> 16) & 0xFFFF), vj - (codes & 0xFFFF))
        m = np.minimum(np.minimum(dv[:-1, :-1], dv[:-1, 1:]), np.minimum(dv[1:, :-1], dv[1:, 1:]))
        out: FloatArray = m + math.sqrt(2.0) * r
        out[self._grid] = 0.0
        return out

    def query(self, x: float, y: float) -> tuple[float, tuple[float, float]]:
        if x - x != 0.0 or y - y != 0.0:  # NaN or ±inf
            return _NAN_RESULT
        x0, y0, inv_r, r, nx, ny, nxv, xmin, ymin, xmax, ymax = self._p
        if not (xmin <= x <= xmax and ymin <= y <= ymax):
            return self._outside(x, y)
        j = int((x - x0) * inv_r)
        i = int((y - y0) * inv_r)
        if j >= nx:
            j = nx - 1
        if i >= ny:
            i = ny - 1
        inside = self._a_cells[i * nx + j]
        codes = self._a_codes
        sh = 36 if inside else 32
        k = i * nxv + j
        c0 = codes[k]
        if c0 < 0:  # no free space anywhere
            return (-self._diag, (1.0, 0.0))
        c1 = codes[k + 1]
        c2 = codes[k + nxv]
        c3 = codes[k + nxv + 1]
        if c1 == c0 and c2 == c0 and c3 == c0:
            cands: tuple[int, ...] = (c0,)
        else:
            cands = (c0, c1, c2, c3)
        best = math.inf
        bqx = bqy = 0.0
        for c in cands:
            m = c >> sh  # star bits of this side in bits 0-3 (higher bits unused)
            wx = x0 + (c & 0xFFFF) * r
            wy = y0 + ((c >> 16) & 0xFFFF) * r
            dx = x - wx
            dy = y - wy
            d2 = dx * dx + dy * dy
            qx = wx
            qy = wy
            if m & 1 and 0.0 < dx < r:
                e = dy * dy
                if e < d2:
                    d2 = e
                    qx = x
            if m & 2 and -r < dx < 0.0:
                e = dy * dy
                if e < d2:
                    d2 = e
                    qx = x
            if m & 4 and 0.0 < dy < r:
                e = dx * dx
                if e < d2:
                    d2 = e
                    qx = wx
                    qy = y
            if m & 8 and -r < dy < 0.0:
                e = dx * dx
                if e < d2:
                    d2 = e
                    qx = wx
                    qy = y
            if d2 < best:
                best = d2
                bqx = qx
                bqy = qy
        dist = math.sqrt(best)
        if dist > 0.0:
            if inside:
                return (-dist, ((bqx - x) / dist, (bqy - y) / dist))
            return (dist, ((x - bqx) / dist, (y - bqy) / dist))
        # On the boundary: point from the occupied side towards the free side.
        ux = x0 + (j + 0.5) * r - x
        uy = y0 + (i + 0.5) * r - y
        n = math.sqrt(ux * ux + uy * uy)
        if inside:
            return (0.0, (-ux / n, -uy / n))
        return (0.0, (ux / n, uy / n))

    def _inside_many(
        self, xc: FloatArray, yc: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        x0, y0, inv_r, r, nx, ny, nxv, *_ = self._p
        j = np.minimum(((xc - x0) * inv_r).astype(np.int64), nx - 1)
        i = np.minimum(((yc - y0) * inv_r).astype(np.int64), ny - 1)
        inside = self._grid.ravel()[i * nx + j]
        k = i * nxv + j
        shift = np.where(inside, 36, 32)
        best = np.full(xc.shape, np.inf)
        bqx = np.zeros(xc.shape)
        bqy = np.zeros(xc.shape)
        empty = np.zeros(xc.shape, dtype=bool)
        for off in (0, 1, nxv, nxv + 1):
            c = self._codes[k + off]
            empty |= c < 0
            c = np.maximum(c, 0)
            fi = (c >> 16) & 0xFFFF
            fj = c & 0xFFFF
            m = (c >> shift) & 15
            wx = x0 + fj * r
            wy = y0 + fi * r
            dx = xc - wx
            dy = yc - wy
            d2 = dx * dx + dy * dy
            qx = wx.copy()
            qy = wy.copy()
            ey = dy * dy
            ex = dx * dx
            for bit, cond in (
                (_R, (dx > 0.0) & (dx < r)),
                (_L, (dx > -r) & (dx < 0.0)),
            ):
                upd = ((m & bit) != 0) & cond & (ey < d2)
                d2 = np.where(upd, ey, d2)
                qx = np.where(upd, xc, qx)
            for bit, cond in (
                (_U, (dy > 0.0) & (dy < r)),
                (_D, (dy > -r) & (dy < 0.0)),
            ):
                upd = ((m & bit) != 0) & cond & (ex < d2)
                d2 = np.where(upd, ex, d2)
                qx = np.where(upd, wx, qx)
                qy = np.where(upd, yc, qy)
            upd = d2 < best
            best = np.where(upd, d2, best)
            bqx = np.where(upd, qx, bqx)
            bqy = np.where(upd, qy, bqy)
        dist = np.sqrt(best)
        pos = dist > 0.0
        safe = np.where(pos, dist, 1.0)
        sgn = np.where(inside, -1.0, 1.0)
        gx = np.where(inside, (bqx - xc) / safe, (xc - bqx) / safe)
        gy = np.where(inside, (bqy - yc) / safe, (yc - bqy) / safe)
        d = sgn * dist
        if not pos.all():
            ux = x0 + (j + 0.5) * r - xc
            uy = y0 + (i + 0.5) * r - yc
            n = np.sqrt(ux * ux + uy * uy)
            n = np.where(n > 0.0, n, 1.0)
            zx = np.where(inside, -ux / n, ux / n)
            zy = np.where(inside, -uy / n, uy / n)
            gx = np.where(pos, gx, zx)
            gy = np.where(pos, gy, zy)
            d = np.where(pos, d, 0.0)
        if empty.any():
            d = np.where(empty, -self._diag, d)
            gx = np.where(empty, 1.0, gx)
            gy = np.where(empty, 0.0, gy)
        return d, gx, gy

    def _to_obj(self) -> dict[str, Any]:
        """Format-2 body: cell bits, and per vertex its feature and star bits.

        With ``(i, j)`` a vertex and ``(w_i, w_j)`` its feature, the tables
        are ``dj = (w_j − j) mod 2¹⁶`` and ``di = (w_i − i) mod 2¹⁶``
        (uint16: offsets are constant or small where features change, so they
        compress better than ``w``) and ``stars`` (uint8, bits 32–39 of the
        code). ``empty`` (every cell occupied) sends no vertex table.
        """
        obj: dict[str, Any] = {
            "kind": "occupancy",
            "shape": list(self.shape),
            "resolution": self.resolution,
            "origin": list(self.origin),
            "grid": _deflate(np.packbits(self._grid.ravel()).tobytes()),
        }
        c = self._codes
        empty = bool(c.size) and int(c[0]) < 0
        obj["empty"] = empty
        if empty:
            return obj
        ny, nx = self.shape
        shp = (ny + 1, nx + 1)
        u16 = np.uint16
        fj = c.astype(u16).reshape(shp)  # low 16 bits
        fj -= np.arange(nx + 1, dtype=u16)
        fi = (c >> 16).astype(u16).reshape(shp)
        fi -= np.arange(ny + 1, dtype=u16)[:, None]
        obj["dj"] = _deflate(fj.astype("<u2").tobytes())
        obj["di"] = _deflate(fi.astype("<u2").tobytes())
        obj["stars"] = _deflate((c >> 32).astype(np.uint8).tobytes())
        return obj


@functools.cache
def _fast_vertex_codes() -> (
    Callable[[npt.NDArray[np.bool_], npt.NDArray[np.int64] | None], npt.NDArray[np.int64]] | None
):
    """:func:`safenav._vertex_ft.vertex_codes`, or None where numba cannot load it.

    Imported on the first occupancy build only (decoding and queries never
    import numba). Where it fails (numba missing, or no writable cache
    location for its compiled kernels) the build falls back to the scipy
    reference, which gives the same codes, and says so once in the log.
    """
    try:
        from safenav import _vertex_ft  # noqa: PLC0415 (lazy: numba only where fields are built)
    except (ImportError, RuntimeError) as exc:
        _LOG.warning("occupancy fields: numba feature transform unavailable (%s); using scipy", exc)
        return None
    return _vertex_ft.vertex_codes


def _vertex_codes_scipy(grid: npt.NDArray[np.bool_], nxv: int) -> npt.NDArray[np.int64]:
    """``_OccupancyField._vertex_codes`` with scipy's feature transform: the reference.

    :mod:`safenav._vertex_ft` computes the same codes bit for bit (the tests
    compare both); this one runs where numba cannot be loaded.
    """
    ny, nx = grid.shape
    pad = np.ones((ny + 2, nx + 2), dtype=bool)
    pad[1:-1, 1:-1] = grid
    c_ll = pad[:-1, :-1]  # cell (i-1, j-1)
    c_lr = pad[:-1, 1:]  # cell (i-1, j)
    c_ul = pad[1:, :-1]  # cell (i, j-1)
    c_ur = pad[1:, 1:]  # cell (i, j)
    # A unit edge leaving a vertex is in S iff a cell beside it is occupied,
    # in F̄ iff a cell beside it is free (i.e. not both occupied).
    e_r, e_l = c_lr | c_ur, c_ll | c_ul
    e_u, e_d = c_ul | c_ur, c_ll | c_lr
    f_r, f_l = c_lr & c_ur, c_ll & c_ul
    f_u, f_d = c_ul & c_ur, c_ll & c_lr
    boundary = (e_r | e_l) & ~(f_r & f_l)  # touches an occupied and a free cell
    if not boundary.any():
        return np.full(boundary.size, -1, dtype=np.int64)
    u8 = np.uint8
    pos = e_r.view(u8) | (e_l.view(u8) << 1) | (e_u.view(u8) << 2) | (e_d.view(u8) << 3)
    full = (f_r.view(u8) << 4) | (f_l.view(u8) << 5) | (f_u.view(u8) << 6) | (f_d.view(u8) << 7)
    stars = pos | (np.uint8(0xF0) ^ full)
    ind = ndimage.distance_transform_edt(~boundary, return_distances=False, return_indices=True)
    fi = ind[0].ravel()
    fj = ind[1].ravel()
    if boundary.size > np.iinfo(np.int32).max:
        f = fi.astype(np.int64) * nxv + fj
    else:
        f = fi * np.int32(nxv) + fj
    fi_w = fi.astype(np.int64) if ny + 1 >= 1 << 15 else fi  # w_i << 16 fits in int32?
    loc = (fi_w << 16) | fj
    codes: npt.NDArray[np.int64] = stars.ravel()[f].astype(np.int64)
    codes <<= 32
    codes |= loc
    return codes


# ----------------------------------------------------------------- polygons
class _PolygonField(DistanceField):
    def __init__(
        self,
        polygons: list[Any] | None,
        bounds: tuple[float, float, float, float],
        resolution: float,
        *,
        arrays: tuple[FloatArray, npt.NDArray[np.int64], npt.NDArray[np.int32]] | None = None,
        shape: tuple[int, int] | None = None,
    ) -> None:
        if arrays is None:
            assert polygons is not None
            ny, nx = grid_shape_for_bounds(bounds, resolution)
            self._init_grid(resolution, (float(bounds[0]), float(bounds[1])), (ny, nx))
            segs = self._segments(polygons)
            ptr, idx = self._candidates(segs)
        else:
            assert shape is not None
            self._init_grid(resolution, (float(bounds[0]), float(bounds[1])), shape)
            segs, ptr, idx = arrays
        self.margin = _POLY_MARGIN_M
        #: The answer in a cell with no candidate segment (no free space anywhere).
        self._empty_result: tuple[float, tuple[float, float]] = (-self._diag, (1.0, 0.0))
        self._segs = segs
        self._ptr = ptr
        self._idx = idx
        self._seg_rows: list[tuple[float, ...]] = [tuple(row) for row in segs.tolist()]
        self._a_ptr = array.array("q", ptr.astype(np.int64).tobytes())
        self._a_idx = array.array("i", idx.astype(np.int32).tobytes())
        ny, nx = self.shape
        x0, y0 = self.origin
        xmin, ymin, xmax, ymax = self.bounds
        self._p = (x0, y0, 1.0 / self.resolution, nx, ny, xmin, ymin, xmax, ymax)

    def _segments(self, polygons: list[Any]) -> FloatArray:
        """Oriented boundary segments of the free space (free on the left)."""
        box = shapely.box(*self.bounds)
        geoms = [g for g in polygons if g is not None and not g.is_empty]
        for g in geoms:
            if g.geom_type not in ("Polygon", "MultiPolygon"):
                raise ValueError(f"from_polygons needs Polygon/MultiPolygon (got {g.geom_type})")
        obstacles = shapely.union_all([shapely.make_valid(g) for g in geoms]) if geoms else None
        free = box if obstacles is None else shapely.difference(box, obstacles)
        free = shapely.orient_polygons(free, exterior_cw=False)
        rows: list[FloatArray] = []
        for part in shapely.get_parts(free):
            if part.geom_type != "Polygon" or part.is_empty:
                continue
            for ring in (part.exterior, *part.interiors):
                pts = np.asarray(ring.coords, dtype=np.float64)
                rows_ring = self._ring_rows(pts)
                if rows_ring is not None:
                    rows.append(rows_ring)
        if not rows:
            return np.zeros((0, _SEG_COLS))
        return np.ascontiguousarray(np.concatenate(rows, axis=0))

    @staticmethod
    def _ring_rows(pts: FloatArray) -> FloatArray | None:
        if np.array_equal(pts[0], pts[-1]):
            pts = pts[:-1]
        # Drop repeated consecutive vertices.
        keep = np.any(pts != np.roll(pts, 1, axis=0), axis=1)
        pts = pts[keep]
        if len(pts) < 3:
            return None
        a = pts
        b = np.roll(pts, -1, axis=0)
        e = b - a
        length = np.hypot(e[:, 0], e[:, 1])
        n = np.stack([-e[:, 1] / length, e[:, 0] / length], axis=1)  # left normal: into free space
        # Pseudo-normal at vertex a_k: bisector of the normals of segments k-1 and k.
        nv = n + np.roll(n, 1, axis=0)
        nvl = np.hypot(nv[:, 0], nv[:, 1])
        bad = nvl < 1e-12
        nvl = np.where(bad, 1.0, nvl)
        nv = np.where(bad[:, None], n, nv / nvl[:, None])
        na = nv
        nb = np.roll(nv, -1, axis=0)
        inv_l2 = 1.0 / (length * length)
        out: FloatArray = np.column_stack([a, e, inv_l2, n, na, nb])
        return out

    def _candidates(self, segs: FloatArray) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int32]]:
        """CSR (ptr, idx) of the segments that can be nearest in each cell."""
        ny, nx = self.shape
        ncell = ny * nx
        if len(segs) == 0:
            return np.zeros(ncell + 1, dtype=np.int64), np.zeros(0, dtype=np.int32)
        r = self.resolution
        x0, y0 = self.origin
        ax, ay, ex, ey = segs[:, 0], segs[:, 1], segs[:, 2], segs[:, 3]
        coords = np.stack([np.column_stack([ax, ay]), np.column_stack([ax + ex, ay + ey])], axis=1)
        tree = shapely.STRtree(shapely.linestrings(coords))
        rho = r / math.sqrt(2.0)
        near_seg = self._near_segment_per_cell(segs)
        counts = np.zeros(ncell, dtype=np.int64)
        idx_parts: list[npt.NDArray[np.int32]] = []
        for start in range(0, ncell, _CHUNK_CELLS):
            cells = np.arange(start, min(ncell, start + _CHUNK_CELLS))
            ci, cj = np.divmod(cells, nx)
            cx = x0 + (cj + 0.5) * r
            cy = y0 + (ci + 0.5) * r
            pts = shapely.points(cx, cy)
            sc = near_seg[cells]
            u = np.zeros(len(cells))
            for dxc, dyc in ((-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)):
                u = np.maximum(u, _seg_dist(cx + dxc * r, cy + dyc * r, segs[sc]))
            tol = 1e-9 * max(1.0, self._diag)
            pairs = tree.query(pts, predicate="dwithin", distance=u + rho + tol)
            order = np.lexsort((pairs[1], pairs[0]))
            p0 = pairs[0][order]
            counts[start : start + len(cells)] = np.bincount(p0, minlength=len(cells))
            idx_parts.append(pairs[1][order].astype(np.int32))
        ptr = np.zeros(ncell + 1, dtype=np.int64)
        np.cumsum(counts, out=ptr[1:])
        return ptr, np.concatenate(idx_parts)

    def _near_segment_per_cell(self, segs: FloatArray) -> npt.NDArray[np.int64]:
        """For each cell, a segment passing near it (not necessarily the nearest).

        Segments are sampled every r/2 and marked in the cells they cross; an
        EDT over the cells gives each cell the closest marked cell's segment.
        Any segment gives a valid bound ``U_C``; a near one keeps it tight.
        """
        ny, nx = self.shape
        r = self.resolution
        x0, y0 = self.origin
        length = np.sqrt(1.0 / segs[:, 4])
        nsamp = np.ceil(length / (0.5 * r)).astype(np.int64) + 1
        seg_of = np.repeat(np.arange(len(segs)), nsamp)
        first = np.cumsum(nsamp) - nsamp
        t = (np.arange(int(nsamp.sum())) - first[seg_of]) / (nsamp[seg_of] - 1)
        sx = segs[seg_of, 0] + t * segs[seg_of, 2]
        sy = segs[seg_of, 1] + t * segs[seg_of, 3]
        sj = np.clip(((sx - x0) / r).astype(np.int64), 0, nx - 1)
        si = np.clip(((sy - y0) / r).astype(np.int64), 0, ny - 1)
        owner = np.full(ny * nx, -1, dtype=np.int64)
        owner[si * nx + sj] = seg_of
        marked = (owner >= 0).reshape(ny, nx)
        ind = ndimage.distance_transform_edt(~marked, return_distances=False, return_indices=True)
        nearest_cell = (ind[0].astype(np.int64) * nx + ind[1]).ravel()
        result: npt.NDArray[np.int64] = owner[nearest_cell]
        return result

    def _upper_bounds(self) -> FloatArray:
        """Exact to ``margin`` and 1-Lipschitz: at most ``d(c) + ρ + margin`` on a cell."""
        ny, nx = self.shape
        r = self.resolution
        xs = self.origin[0] + (np.arange(nx) + 0.5) * r
        ys = self.origin[1] + (np.arange(ny) + 0.5) * r
        xx, yy = np.meshgrid(xs, ys)
        d = self._inside_many(xx.ravel(), yy.ravel())[0].reshape(ny, nx)
        out: FloatArray = d + (r / math.sqrt(2.0) + self.margin)
        return out

    def query(self, x: float, y: float) -> tuple[float, tuple[float, float]]:
        if x - x != 0.0 or y - y != 0.0:  # NaN or ±inf
            return _NAN_RESULT
        x0, y0, inv_r, nx, ny, xmin, ymin, xmax, ymax = self._p
        if not (xmin <= x <= xmax and ymin <= y <= ymax):
            return self._outside(x, y)
        j = int((x - x0) * inv_r)
        i = int((y - y0) * inv_r)
        if j >= nx:
            j = nx - 1
        if i >= ny:
            i = ny - 1
        k = i * nx + j
        ptr = self._a_ptr
        a = ptr[k]
        b = ptr[k + 1]
        if a == b:  # no free space anywhere (a zone part: the zone is farther than the map)
            return self._empty_result
        rows = self._seg_rows
        idx = self._a_idx
        best = math.inf
        brow = rows[0]
        bt = bqx = bqy = 0.0
        for m in range(a, b):
            row = rows[idx[m]]
            ax, ay, ex, ey, il2 = row[0], row[1], row[2], row[3], row[4]
            t = ((x - ax) * ex + (y - ay) * ey) * il2
            if t < 0.0:
                t = 0.0
            elif t > 1.0:
                t = 1.0
            qx = ax + t * ex
            qy = ay + t * ey
            dx = x - qx
            dy = y - qy
            d2 = dx * dx + dy * dy
            if d2 < best:
                best = d2
                brow = row
                bt = t
                bqx = qx
                bqy = qy
        if bt == 0.0:
            nrx, nry = brow[7], brow[8]
        elif bt == 1.0:
            nrx, nry = brow[9], brow[10]
        else:
            nrx, nry = brow[5], brow[6]
        dx = x - bqx
        dy = y - bqy
        dist = math.sqrt(best)
        if dist > 0.0:
            if dx * nrx + dy * nry >= 0.0:
                return (dist, (dx / dist, dy / dist))
            return (-dist, (-dx / dist, -dy / dist))
        return (0.0, (nrx, nry))

    def _inside_many(
        self, xc: FloatArray, yc: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        x0, y0, inv_r, nx, ny, *_ = self._p
        n = xc.shape[0]
        empty_d = self._empty_result[0]
        if len(self._segs) == 0:
            return np.full(n, empty_d), np.ones(n), np.zeros(n)
        j = np.minimum(((xc - x0) * inv_r).astype(np.int64), nx - 1)
        i = np.minimum(((yc - y0) * inv_r).astype(np.int64), ny - 1)
        k = i * nx + j
        a = self._ptr[k]
        cnt = self._ptr[k + 1] - a
        if not cnt.all():  # cells with no candidate: the empty answer
            d = np.full(n, empty_d)
            gx = np.ones(n)
            gy = np.zeros(n)
            some = cnt > 0
            if some.any():
                d[some], gx[some], gy[some] = _PolygonField._inside_many(self, xc[some], yc[some])
            return d, gx, gy
        starts = np.cumsum(cnt) - cnt
        total = int(cnt.sum())
        grp = np.repeat(np.arange(n), cnt)
        m = np.repeat(a - starts, cnt) + np.arange(total)
        s = self._idx[m]
        seg = self._segs[s]
        px = xc[grp]
        py = yc[grp]
        ax, ay, ex, ey, il2 = seg[:, 0], seg[:, 1], seg[:, 2], seg[:, 3], seg[:, 4]
        t = ((px - ax) * ex + (py - ay) * ey) * il2
        t = np.where(t < 0.0, 0.0, np.where(t > 1.0, 1.0, t))
        qx = ax + t * ex
        qy = ay + t * ey
        dx = px - qx
        dy = py - qy
        d2 = dx * dx + dy * dy
        order = np.lexsort((d2, grp))  # stable: first minimum of each group
        sel = order[starts]
        best = d2[sel]
        bt = t[sel]
        bseg = seg[sel]
        nrx = np.where(bt == 0.0, bseg[:, 7], np.where(bt == 1.0, bseg[:, 9], bseg[:, 5]))
        nry = np.where(bt == 0.0, bseg[:, 8], np.where(bt == 1.0, bseg[:, 10], bseg[:, 6]))
        ddx = dx[sel]
        ddy = dy[sel]
        dist = np.sqrt(best)
        pos = dist > 0.0
        safe = np.where(pos, dist, 1.0)
        sgn = np.where(ddx * nrx + ddy * nry >= 0.0, 1.0, -1.0)
        d = np.where(pos, sgn * dist, 0.0)
        gx = np.where(pos, np.where(sgn > 0.0, ddx / safe, -ddx / safe), nrx)
        gy = np.where(pos, np.where(sgn > 0.0, ddy / safe, -ddy / safe), nry)
        return d, gx, gy

    def _to_obj(self) -> dict[str, Any]:
        """Format-2 body: segments (float64, bit-exact), per-cell counts, indices.

        Counts use the narrowest of uint8/16/32 that holds the largest
        (``count_bytes``), indices uint16 when there are at most 65536
        segments, else uint32. Segments stay float64: they are few (kB) and
        rounding them would break the ``1e-9`` m margin.
        """
        counts = np.diff(self._ptr)
        cmax = int(counts.max()) if counts.size else 0
        cb = 1 if cmax <= 0xFF else 2 if cmax <= 0xFFFF else 4
        nseg = len(self._segs)
        return {
            "kind": "polygons",
            "shape": list(self.shape),
            "resolution": self.resolution,
            "origin": list(self.origin),
            "nseg": nseg,
            "nidx": len(self._idx),
            "count_bytes": cb,
            "segs": _deflate(self._segs.astype("<f8").tobytes()),
            "counts": _deflate(counts.astype(f"<u{cb}").tobytes()),
            "idx": _deflate(self._idx.astype(_idx_dtype(nseg)).tobytes()),
        }


def _seg_dist(px: FloatArray, py: FloatArray, seg: FloatArray) -> FloatArray:
    ax, ay, ex, ey, il2 = seg[:, 0], seg[:, 1], seg[:, 2], seg[:, 3], seg[:, 4]
    t = np.clip(((px - ax) * ex + (py - ay) * ey) * il2, 0.0, 1.0)
    out: FloatArray = np.hypot(px - ax - t * ex, py - ay - t * ey)
    return out


# --------------------------------------------------------------- zone parts
#: Cells per side of the tiles over which a zone part's search window is found.
_TILE = 16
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


class _ZoneField(_PolygonField):
    """One forbidden zone's exact signed distance, kept only where it can beat the base's.

    A part of a union (:meth:`DistanceField.with_zone_parts`), never a field on its
    own: on a window of the base's lattice (its own ``origin`` and ``shape``), each
    cell stores the zone's boundary segments that can be nearest in it — or none
    where the zone's distance exceeds the base's everywhere in the cell, and
    outside its window. There (and only there) it answers ``+inf``, so the union's
    minimum is the base's, exactly as with the full zone field (proof in
    :meth:`DistanceField.zone_part`).
    """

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

    def _many_in_box(
        self, xs: npt.ArrayLike, ys: npt.ArrayLike, box: tuple[float, float, float, float]
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Vectorised :meth:`_in_box` (the same formulas as :meth:`DistanceField.query_many`)."""
        x, y = np.broadcast_arrays(
            np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
        )
        shp = x.shape
        xf, yf = x.ravel(), y.ravel()
        finite = np.isfinite(xf) & np.isfinite(yf)
        xs0 = np.where(finite, xf, box[0])
        ys0 = np.where(finite, yf, box[1])
        xc = np.minimum(np.maximum(xs0, box[0]), box[2])
        yc = np.minimum(np.maximum(ys0, box[1]), box[3])
        d, gx, gy = self._inside_many(xc, yc)
        ox = xc - xs0
        oy = yc - ys0
        out = ((ox != 0.0) | (oy != 0.0)) & np.isfinite(d)
        if out.any():
            dist = np.sqrt(ox[out] * ox[out] + oy[out] * oy[out])
            d[out] = d[out] - dist
            gx[out] = ox[out] / dist
            gy[out] = oy[out] / dist
        d[~finite] = np.nan
        gx[~finite] = 0.0
        gy[~finite] = 0.0
        return d.reshape(shp), gx.reshape(shp), gy.reshape(shp)

    def cell_upper_bounds(self) -> FloatArray:
        raise TypeError("a zone part bounds nothing: ask the field it is a part of")

    def _to_obj(self) -> dict[str, Any]:
        return {**super()._to_obj(), "kind": "zone", "key": self.key}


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


def _check_on_lattice(part: DistanceField, base: DistanceField) -> None:
    """ValueError unless ``part``'s window is whole cells of ``base``'s grid."""
    r = base.resolution
    ny, nx = base.shape
    fj = (part.origin[0] - base.origin[0]) / r
    fi = (part.origin[1] - base.origin[1]) / r
    j0, i0 = round(fj), round(fi)
    h, w = part.shape
    if (
        not _same_float(part.resolution, r, r)
        or abs(fj - j0) > 1e-6
        or abs(fi - i0) > 1e-6
        or j0 < 0
        or i0 < 0
        or j0 + w > nx
        or i0 + h > ny
    ):
        raise ValueError(
            f"zone part {getattr(part, 'key', '?')!r} is not on the field's lattice: window"
            f" origin {part.origin}, shape {part.shape}, resolution {part.resolution}; field"
            f" origin {base.origin}, shape {base.shape}, resolution {r}"
        )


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


# -------------------------------------------------------------------- union
class _UnionField(DistanceField):
    def __init__(self, children: list[DistanceField]) -> None:
        first = children[0]
        if isinstance(first, _ZoneField):
            raise ValueError("a union's first child is a base field, not a zone part")
        self._init_grid(first.resolution, first.origin, first.shape)
        self._children = children
        self.margin = max(c.margin for c in children)
        self._base: DistanceField | None = None

    @property
    def zone_parts(self) -> dict[str, DistanceField]:
        return {c.key: c for c in self._children if isinstance(c, _ZoneField)}

    @property
    def base_field(self) -> DistanceField:
        if self._base is None:
            kids = [c for c in self._children if not isinstance(c, _ZoneField)]
            same = len(kids) == len(self._children)
            self._base = self if same else kids[0] if len(kids) == 1 else _UnionField(kids)
        return self._base

    def _upper_bounds(self) -> FloatArray:
        kids = [c for c in self._children if not isinstance(c, _ZoneField)]
        out = kids[0].cell_upper_bounds().copy()
        for c in kids[1:]:
            np.minimum(out, c.cell_upper_bounds(), out=out)
        return out

    def query(self, x: float, y: float) -> tuple[float, tuple[float, float]]:
        best = self._children[0].query(x, y)
        if best[0] != best[0]:
            return best
        for child in self._children[1:]:
            if isinstance(child, _ZoneField):
                res = child._in_box(x, y, self.bounds)
            else:
                res = child.query(x, y)
            if res[0] < best[0]:
                best = res
        return best

    def _inside_many(
        self, xc: FloatArray, yc: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        d, gx, gy = self._children[0]._inside_many(xc, yc)
        for child in self._children[1:]:
            d2, gx2, gy2 = child._inside_many(xc, yc)
            upd = d2 < d
            d = np.where(upd, d2, d)
            gx = np.where(upd, gx2, gx)
            gy = np.where(upd, gy2, gy)
        return d, gx, gy

    def query_many(
        self, xs: npt.ArrayLike, ys: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        # The outside-box rule is applied per child, as query() does.
        d, gx, gy = self._children[0].query_many(xs, ys)
        for child in self._children[1:]:
            if isinstance(child, _ZoneField):
                d2, gx2, gy2 = child._many_in_box(xs, ys, self.bounds)
            else:
                d2, gx2, gy2 = child.query_many(xs, ys)
            upd = d2 < d
            d = np.where(upd, d2, d)
            gx = np.where(upd, gx2, gx)
            gy = np.where(upd, gy2, gy)
        return d, gx, gy

    def _to_obj(self) -> dict[str, Any]:
        return {"kind": "union", "children": [c._wire_obj() for c in self._children]}


# ------------------------------------------------------------------ decoding
def _get(obj: dict[str, Any], key: str, typ: type | tuple[type, ...]) -> Any:
    if key not in obj:
        raise FieldFormatError(f"distance field: missing field {key!r}")
    val = obj[key]
    if not isinstance(val, typ) or isinstance(val, bool):
        raise FieldFormatError(f"distance field: field {key!r} has wrong type {type(val).__name__}")
    return val


def _grid_params(obj: dict[str, Any]) -> tuple[tuple[int, int], float, tuple[float, float]]:
    shape = _get(obj, "shape", list)
    origin = _get(obj, "origin", list)
    res = float(_get(obj, "resolution", (int, float)))
    if (
        len(shape) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in shape)
        or len(origin) != 2
        or not all(isinstance(v, int | float) and math.isfinite(v) for v in origin)
        or not (math.isfinite(res) and res > 0.0)
    ):
        raise FieldFormatError(
            f"distance field: bad grid (shape {shape!r}, origin {origin!r}, resolution {res!r})"
        )
    return (shape[0], shape[1]), res, (float(origin[0]), float(origin[1]))


def _to_obj_v1(f: DistanceField) -> dict[str, Any]:
    """Format-1 body of ``f``: the raster only; the reader re-runs the EDT."""
    if isinstance(f, _UnionField):
        return {"kind": "union", "children": [_to_obj_v1(c) for c in f._children]}
    grid = {"shape": list(f.shape), "resolution": f.resolution, "origin": list(f.origin)}
    if isinstance(f, _OccupancyField):
        return {"kind": "occupancy", **grid, "grid": np.packbits(f._grid.ravel()).tobytes()}
    if isinstance(f, _ZoneField):
        raise ValueError("format 1 has no zone parts")
    assert isinstance(f, _PolygonField)
    return {
        "kind": "polygons",
        **grid,
        "segs": f._segs.astype("<f8").tobytes(),
        "ptr": np.diff(f._ptr).astype("<u4").tobytes(),
        "idx": f._idx.astype("<i4").tobytes(),
    }


def to_bytes_v1(f: DistanceField) -> bytes:
    """``f`` in wire format 1 (what an older EDF server sends), beside its reader
    :func:`_from_obj_v1`: for compatibility tests and as the benchmark's reference."""
    body = msgpack.packb(_to_obj_v1(f), use_bin_type=True)
    payload = zlib.compress(body, 6)
    digest = hashlib.sha256(body).digest()
    return _HEADER.pack(MAGIC, 1, 0, digest, len(payload)) + payload


def _check_union_depth(depth: int) -> None:
    if depth >= _MAX_UNION_DEPTH:
        raise FieldFormatError(
            f"distance field: unions nested deeper than {_MAX_UNION_DEPTH} levels "
            "(a writer flattens unions: one level)"
        )


def _from_obj_v1(obj: Any, depth: int = 0) -> DistanceField:
    """Format-1 body (occupancy bits: recomputes the EDT; raw polygon tables)."""
    if not isinstance(obj, dict):
        raise FieldFormatError(f"distance field: body must be a map (got {type(obj).__name__})")
    kind = _get(obj, "kind", str)
    if kind == "union":
        _check_union_depth(depth)
        children = _get(obj, "children", list)
        if not children:
            raise FieldFormatError("distance field: union with no children")
        fields = [_from_obj_v1(c, depth + 1) for c in children]
        for f in fields[1:]:
            if f.shape != fields[0].shape:
                raise FieldFormatError(
                    f"distance field: shape mismatch in union ({f.shape} vs {fields[0].shape})"
                )
        return _UnionField(fields)
    shape, res, origin = _grid_params(obj)
    ny, nx = shape
    if kind == "occupancy":
        raw = _get(obj, "grid", bytes)
        need = (ny * nx + 7) // 8
        if len(raw) != need:
            raise FieldFormatError(
                f"distance field: shape mismatch: grid has {len(raw)} bytes, "
                f"shape {shape} needs {need}"
            )
        bits = np.unpackbits(np.frombuffer(raw, dtype=np.uint8), count=ny * nx)
        return _OccupancyField(bits.reshape(ny, nx).astype(bool), res, origin)
    if kind == "polygons":
        segs_b = _get(obj, "segs", bytes)
        ptr_b = _get(obj, "ptr", bytes)
        idx_b = _get(obj, "idx", bytes)
        if len(segs_b) % (8 * _SEG_COLS) or len(ptr_b) != 4 * ny * nx or len(idx_b) % 4:
            raise FieldFormatError(
                f"distance field: shape mismatch: segs {len(segs_b)} B, ptr {len(ptr_b)} B, "
                f"idx {len(idx_b)} B for shape {shape}"
            )
        segs = np.frombuffer(segs_b, dtype="<f8").reshape(-1, _SEG_COLS).astype(np.float64)
        counts = np.frombuffer(ptr_b, dtype="<u4").astype(np.int64)
        ptr = np.zeros(ny * nx + 1, dtype=np.int64)
        np.cumsum(counts, out=ptr[1:])
        idx = np.frombuffer(idx_b, dtype="<i4").astype(np.int32)
        if int(ptr[-1]) != len(idx) or (len(idx) and (idx.min() < 0 or idx.max() >= len(segs))):
            raise FieldFormatError(
                f"distance field: shape mismatch: {len(idx)} candidate indices, ptr ends at "
                f"{int(ptr[-1])}, {len(segs)} segments"
            )
        if len(segs) and int(counts.min()) == 0:
            raise FieldFormatError("distance field: shape mismatch: a cell has no candidate")
        r0 = res
        return _PolygonField(
            None,
            (origin[0], origin[1], origin[0] + nx * r0, origin[1] + ny * r0),
            r0,
            arrays=(segs, ptr, idx),
            shape=shape,
        )
    raise FieldFormatError(f"distance field: unknown kind {kind!r}")


# ------------------------------------------------------------ format 2 tables
def _deflate(raw: bytes) -> bytes:
    return zlib.compress(raw, _ZLIB_LEVEL)


def _inflate(blob: bytes, limit: int, what: str) -> bytes:
    """zlib-inflate ``blob`` to at most ``limit`` bytes (a bomb or junk raises)."""
    dec = zlib.decompressobj()
    try:
        out = dec.decompress(blob, limit)
    except zlib.error as exc:
        raise FieldFormatError(f"distance field: corrupt payload in {what} ({exc})") from exc
    if dec.unconsumed_tail or not dec.eof:
        raise FieldFormatError(
            f"distance field: corrupt payload in {what} (incomplete, or more than {limit} bytes)"
        )
    return out


def _idx_dtype(nseg: int) -> str:
    return "<u2" if nseg <= 0x10000 else "<u4"


def _table(obj: dict[str, Any], key: str, dtype: str, count: int) -> npt.NDArray[Any]:
    """Array ``key`` of ``count`` items of ``dtype``, inflated and size-checked."""
    blob = _get(obj, key, bytes)
    need = count * np.dtype(dtype).itemsize
    raw = _inflate(blob, need, repr(key))
    if len(raw) != need:
        raise FieldFormatError(
            f"distance field: shape mismatch: {key!r} has {len(raw)} bytes, needs {need}"
        )
    return np.frombuffer(raw, dtype=dtype)


def _occupancy_v2(
    obj: dict[str, Any], shape: tuple[int, int], res: float, origin: tuple[float, float]
) -> DistanceField:
    ny, nx = shape
    if nx + 1 > _MAX_VERTICES_PER_SIDE or ny + 1 > _MAX_VERTICES_PER_SIDE:
        raise FieldFormatError(
            f"distance field: grid too large: shape {shape}, at most 65534 cells per side"
        )
    bits = _table(obj, "grid", "u1", (ny * nx + 7) // 8)
    grid = np.unpackbits(bits, count=ny * nx).reshape(ny, nx).view(bool)
    empty = obj.get("empty")
    if not isinstance(empty, bool):
        raise FieldFormatError(f"distance field: field 'empty' missing or not a bool ({empty!r})")
    if empty != bool(grid.all()):
        raise FieldFormatError(
            f"distance field: 'empty' is {empty} but the grid has "
            f"{int(grid.size - np.count_nonzero(grid))} free cells"
        )
    nv = (ny + 1) * (nx + 1)
    if empty:
        codes = np.full(nv, -1, dtype=np.int64)
        return _OccupancyField(grid, res, origin, codes=codes)
    shp = (ny + 1, nx + 1)
    u16 = np.uint16
    fj = _table(obj, "dj", "<u2", nv).reshape(shp) + np.arange(nx + 1, dtype=u16)
    fi = _table(obj, "di", "<u2", nv).reshape(shp) + np.arange(ny + 1, dtype=u16)[:, None]
    stars = _table(obj, "stars", "u1", nv)
    jmax, imax = int(fj.max()), int(fi.max())
    if jmax > nx or imax > ny:
        raise FieldFormatError(
            f"distance field: feature vertex ({imax}, {jmax}) out of range for shape {shape}"
        )
    codes = stars.astype(np.int64)
    codes <<= 16
    codes |= fi.ravel()
    codes <<= 16
    codes |= fj.ravel()
    return _OccupancyField(grid, res, origin, codes=codes)


def _polygons_v2(
    obj: dict[str, Any], shape: tuple[int, int], res: float, origin: tuple[float, float]
) -> DistanceField:
    bounds = (origin[0], origin[1], origin[0] + shape[1] * res, origin[1] + shape[0] * res)
    arrays = _polygon_tables(obj, shape, empty_cells=False)
    return _PolygonField(None, bounds, res, arrays=arrays, shape=shape)


def _zone_v2(
    obj: dict[str, Any], shape: tuple[int, int], res: float, origin: tuple[float, float]
) -> DistanceField:
    key = _get(obj, "key", str)
    if not 0 < len(key) <= 256:
        raise FieldFormatError(f"distance field: zone part key of {len(key)} characters")
    return _ZoneField(key, res, origin, shape, _polygon_tables(obj, shape, empty_cells=True))


def _polygon_tables(
    obj: dict[str, Any], shape: tuple[int, int], *, empty_cells: bool
) -> tuple[FloatArray, npt.NDArray[np.int64], npt.NDArray[np.int32]]:
    """The segment table and candidate lists of a polygon field or zone part, checked
    (``empty_cells``: whether a cell may have no candidate, as a zone part's may)."""
    ny, nx = shape
    ncell = ny * nx
    nseg = _get(obj, "nseg", int)
    nidx = _get(obj, "nidx", int)
    cb = _get(obj, "count_bytes", int)
    if nseg < 0 or nidx < 0 or cb not in (1, 2, 4) or nseg >= 1 << 31:
        raise FieldFormatError(
            f"distance field: bad table sizes (nseg {nseg}, nidx {nidx}, count_bytes {cb})"
        )
    segs = _table(obj, "segs", "<f8", nseg * _SEG_COLS).reshape(nseg, _SEG_COLS)
    if nseg and not (
        np.isfinite(segs).all()
        and float(np.abs(segs[:, [0, 1, 2, 3, 5, 6, 7, 8, 9, 10]]).max()) <= _MAX_SEG_ABS
        and float(segs[:, 4].min()) > 0.0
    ):
        raise FieldFormatError(
            f"distance field: segment table out of range (|value| > {_MAX_SEG_ABS:g} m, "
            "non-finite, or 1/|e|² ≤ 0)"
        )
    counts = _table(obj, "counts", f"<u{cb}", ncell)
    idx = _table(obj, "idx", _idx_dtype(nseg), nidx).astype(np.int32)
    ptr = np.zeros(ncell + 1, dtype=np.int64)
    np.cumsum(counts, out=ptr[1:])
    if int(ptr[-1]) != nidx or (nidx and int(idx.max()) >= nseg):
        raise FieldFormatError(
            f"distance field: shape mismatch: {nidx} candidate indices, counts sum to "
            f"{int(ptr[-1])}, {nseg} segments"
        )
    if nseg and not empty_cells and int(counts.min()) == 0:
        raise FieldFormatError("distance field: shape mismatch: a cell has no candidate")
    return segs.astype(np.float64), ptr, idx


def _from_obj(obj: Any, depth: int = 0) -> DistanceField:
    """Format-2 body: tables only, no distance transform, no geometry."""
    if not isinstance(obj, dict):
        raise FieldFormatError(f"distance field: body must be a map (got {type(obj).__name__})")
    kind = _get(obj, "kind", str)
    if kind == "union":
        _check_union_depth(depth)
        children = _get(obj, "children", list)
        if not children:
            raise FieldFormatError("distance field: union with no children")
        fields = [_from_obj(c, depth + 1) for c in children]
        f0 = fields[0]
        if isinstance(f0, _ZoneField):
            raise FieldFormatError("distance field: a union's first child is a zone part")
        keys = [f.key for f in fields if isinstance(f, _ZoneField)]
        if keys != sorted(set(keys)):
            raise FieldFormatError(
                f"distance field: a union's zone parts must have distinct keys in order ({keys})"
            )
        for f in fields[1:]:
            if isinstance(f, _ZoneField):
                try:
                    _check_on_lattice(f, f0)
                except ValueError as exc:
                    raise FieldFormatError(f"distance field: {exc}") from exc
                continue
            if (
                f.shape != f0.shape
                or not _same_float(f.resolution, f0.resolution, f0.resolution)
                or not _same_float(f.origin[0], f0.origin[0], f0._diag)
                or not _same_float(f.origin[1], f0.origin[1], f0._diag)
            ):
                raise FieldFormatError(
                    f"distance field: shape mismatch in union ({f.shape} vs {f0.shape}, "
                    f"resolution {f.resolution} vs {f0.resolution}, origin {f.origin} vs "
                    f"{f0.origin})"
                )
        return _UnionField(fields)
    shape, res, origin = _grid_params(obj)
    if shape[0] * shape[1] > _MAX_DECODE_CELLS:
        raise FieldFormatError(
            f"distance field: grid too large: shape {shape}, at most {_MAX_DECODE_CELLS} cells"
        )
    if kind == "occupancy":
        field = _occupancy_v2(obj, shape, res, origin)
    elif kind == "polygons":
        field = _polygons_v2(obj, shape, res, origin)
    elif kind == "zone" and depth > 0:
        field = _zone_v2(obj, shape, res, origin)
    else:
        raise FieldFormatError(f"distance field: unknown kind {kind!r}")
    field._obj = obj
    return field
