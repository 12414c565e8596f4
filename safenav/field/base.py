"""The distance field's base: the grid, the generic query rules, the zone-part API,
the serialization entry points and the kernel tables, and the registry of field kinds.

Each kind (:mod:`~safenav.field.occupancy`, :mod:`~safenav.field.polygons`,
:mod:`~safenav.field.zone_parts`, :mod:`~safenav.field.union`) subclasses
:class:`DistanceField` with its wire kind (``class _OccupancyField(DistanceField,
kind="occupancy")``), which registers it in ``_KINDS``. This module imports none of
them: it builds and decodes a kind through the hooks the kind implements
(``_new_*``, ``_decode``, ``_from_tables``), called on the class the registry holds
for it, and asks a field what it is through class attributes (``is_zone_part``,
``kernel_kind``) and methods (``_parts``, ``_part_key``), never by ``isinstance``.
:mod:`safenav.field` imports every kind, so the registry is full once it is imported.
"""

from __future__ import annotations

import hashlib
import math
import zlib
from collections.abc import Iterable
from typing import Any, ClassVar, Final, NamedTuple

import msgpack
import numpy as np
import numpy.typing as npt

from safenav.errors import FieldFormatError
from safenav.field.codec import (
    _HEADER,
    _MAX_V1_BODY_BYTES,
    _MAX_ZONE_PARTS,
    _SEG_COLS,
    FORMAT_VERSION,
    MAGIC,
    FloatArray,
    _get,
    _grid_params,
    _inflate,
    _read_grid,
)
from safenav.maps import OccupancyMap

_NAN_RESULT: tuple[float, tuple[float, float]] = (math.nan, (0.0, 0.0))


def _same_float(a: float, b: float, scale: float) -> bool:
    return abs(a - b) <= 1e-9 * max(1.0, abs(scale))


def _same_grid(a: DistanceField, b: DistanceField) -> bool:
    """Whether ``b`` is on ``a``'s grid: same shape, resolution and origin (to rounding)."""
    return (
        a.shape == b.shape
        and _same_float(b.resolution, a.resolution, a.resolution)
        and _same_float(b.origin[0], a.origin[0], a._diag)
        and _same_float(b.origin[1], a.origin[1], a._diag)
    )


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


#: The children's tables :attr:`KernelTables.arrays` concatenates, in order (the
#: columns of ``offs``); a kind supplies its own in :meth:`DistanceField._kernel_part`.
_KERNEL_TABLES = ("cells", "codes", "segs", "ptr", "idx")


def _flat(a: npt.ArrayLike, dtype: type) -> npt.NDArray[Any]:
    out: npt.NDArray[Any] = np.ascontiguousarray(a, dtype=dtype)
    return out if out.flags.writeable else out.copy()


#: Cells per side of the tiles over which a zone part's search window is found.
_TILE = 16

#: Every concrete field class by wire kind; a subclass given ``kind=`` registers itself.
_KINDS: Final[dict[str, type[DistanceField]]] = {}


class DistanceField:
    """A signed Euclidean distance field on a grid (see the :mod:`safenav.field` docstring).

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

    #: The wire kind of a concrete class (its ``kind=``; the key of ``_KINDS``).
    wire_kind: ClassVar[str] = ""
    #: Whether the kind is a zone part (:meth:`zone_part`): a union's child, never a field
    #: on its own.
    is_zone_part: ClassVar[bool] = False
    #: The ``kind`` column of :attr:`KernelTables.meta` for a field of this kind.
    kernel_kind: ClassVar[float]

    def __init_subclass__(cls, *, kind: str = "", **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if kind:
            if kind in _KINDS:
                msg = f"field kind {kind!r} of {cls.__name__} is taken by {_KINDS[kind]}"
                raise TypeError(msg)
            _KINDS[kind] = cls
            cls.wire_kind = kind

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
        return _KINDS["occupancy"]._new_occupancy(grid, resolution, origin)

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
        return _KINDS["polygons"]._new_polygons(list(polygons), bounds, float(resolution))

    def union(self, other: DistanceField) -> DistanceField:
        """Field of the union of both obstacle sets: ``d = min(d_self, d_other)``.

        Both fields must be on the same grid (resolution, origin, shape), else
        ``ValueError``. The gradient is the one of the smaller ``d`` (``self``
        on a tie). ``margin = max`` of both.
        """
        if not isinstance(other, DistanceField):
            raise TypeError(f"union needs a DistanceField (got {type(other).__name__})")
        if not _same_grid(self, other):
            raise ValueError(
                "union needs fields on the same grid: "
                f"shape {self.shape} vs {other.shape}, resolution {self.resolution} vs "
                f"{other.resolution}, origin {self.origin} vs {other.origin}"
            )
        return _KINDS["union"]._new_union([*self._parts(), *other._parts()])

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
        return self._many_in_box(xs, ys, self.bounds)

    def _many_in_box(
        self, xs: npt.ArrayLike, ys: npt.ArrayLike, box: tuple[float, float, float, float]
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The one vectorised outside-box rule (:meth:`_outside`), for the box ``box``: a
        finite point outside it is answered at the nearest point of the box, less the
        distance to it, with the unit gradient towards the box; a non-finite point gives
        ``(nan, 0, 0)``. An infinite answer at the box point (a zone part's cell it does
        not keep, when ``box`` is its union's) stays as it is. :meth:`query_many` is this
        rule on the field's own box."""
        x, y = np.broadcast_arrays(
            np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
        )
        shp = x.shape
        xf = x.ravel()
        yf = y.ravel()
        finite = np.isfinite(xf) & np.isfinite(yf)
        xmin, ymin, xmax, ymax = box
        xs0 = np.where(finite, xf, xmin)
        ys0 = np.where(finite, yf, ymin)
        xc = np.minimum(np.maximum(xs0, xmin), xmax)
        yc = np.minimum(np.maximum(ys0, ymin), ymax)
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

    def _inside_many(
        self, xc: FloatArray, yc: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        raise NotImplementedError

    def _outside(self, x: float, y: float) -> tuple[float, tuple[float, float]]:
        """Answer for a finite point outside the box (see the :mod:`safenav.field` docstring)."""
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
            self._ktables = _kernel_tables(self._parts())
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
        return _KINDS["zone"]._new_zone_part(self, key, geometry, everywhere)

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
        zs = sorted(parts, key=lambda z: z._part_key() or "")
        keys = [k for k in (z._part_key() for z in zs) if k is not None]
        if len(keys) != len(zs):
            raise ValueError("with_zone_parts takes zone parts (from zone_part)")
        if len(set(keys)) != len(keys):
            raise ValueError(f"with_zone_parts: a key given twice in {keys}")
        for z in zs:
            _check_on_lattice(z, base)
        if not zs:
            return base
        return _KINDS["union"]._new_union([*base._parts(), *zs])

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
        keys = [p._part_key() for p in parts]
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

    def _grid_obj(self) -> dict[str, Any]:
        """The head of a wire body of a kind with a grid: its kind and its grid."""
        return {
            "kind": self.wire_kind,
            "shape": list(self.shape),
            "resolution": self.resolution,
            "origin": list(self.origin),
        }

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

    # ------------------------------------------------- what the kinds implement
    # The base calls the constructors on the class the registry holds for their kind
    # (``_KINDS["union"]._new_union(...)``), and the rest on a field or on the class
    # ``_from_obj`` finds for a wire kind. Each raises here.
    @classmethod
    def _new_occupancy(
        cls, grid: npt.ArrayLike, resolution: float, origin: tuple[float, float]
    ) -> DistanceField:
        """:meth:`from_occupancy` (kind "occupancy")."""
        raise NotImplementedError

    @classmethod
    def _new_polygons(
        cls, polygons: list[Any], bounds: tuple[float, float, float, float], resolution: float
    ) -> DistanceField:
        """:meth:`from_polygons` (kind "polygons")."""
        raise NotImplementedError

    @classmethod
    def _new_union(cls, children: list[DistanceField]) -> DistanceField:
        """The union of ``children`` (plain fields, none a union), in order (kind "union")."""
        raise NotImplementedError

    @classmethod
    def _new_zone_part(
        cls, base: DistanceField, key: str, geometry: Any, everywhere: bool
    ) -> DistanceField | None:
        """:meth:`zone_part` of ``base`` (kind "zone")."""
        raise NotImplementedError

    def _parts(self) -> list[DistanceField]:
        """The plain fields this field is the union of: itself, or a union's children."""
        return [self]

    def _part_key(self) -> str | None:
        """The key of a zone part (:func:`~safenav.field.zone_parts.zone_part_key`), else None."""
        return None

    def _kernel_part(self) -> tuple[float, dict[str, npt.NDArray[Any]]]:
        """This plain field's Lipschitz defect (:class:`KernelTables`) and its own tables
        among ``_KERNEL_TABLES``, as the kernels read them."""
        raise NotImplementedError

    @classmethod
    def _decode(cls, obj: dict[str, Any], depth: int) -> DistanceField:  # noqa: ARG003 (a union's)
        """A field of this kind from its format-2 body ``obj`` (``depth``: how deep in
        unions it stands). A kind with a grid reads it here and its tables in
        :meth:`_from_tables`; a union reads its children instead."""
        shape, res, origin = _read_grid(obj)
        field = cls._from_tables(obj, shape, res, origin)
        field._obj = obj
        return field

    @classmethod
    def _from_tables(
        cls, obj: dict[str, Any], shape: tuple[int, int], res: float, origin: tuple[float, float]
    ) -> DistanceField:
        """A field of this kind on the grid ``(shape, res, origin)`` from the tables of its
        format-2 body ``obj``."""
        raise NotImplementedError

    @classmethod
    def _decode_v1(cls, obj: dict[str, Any], depth: int) -> DistanceField:  # noqa: ARG003
        """:meth:`_decode` for a format-1 body (:meth:`_from_tables_v1`)."""
        shape, res, origin = _grid_params(obj)
        return cls._from_tables_v1(obj, shape, res, origin)

    @classmethod
    def _from_tables_v1(
        cls, obj: dict[str, Any], shape: tuple[int, int], res: float, origin: tuple[float, float]
    ) -> DistanceField:
        """:meth:`_from_tables` for a format-1 body."""
        raise NotImplementedError

    def _to_obj_v1(self) -> dict[str, Any]:
        """The format-1 body of this field (the raster only: the reader re-runs the EDT)."""
        raise NotImplementedError


def _kernel_tables(children: list[DistanceField]) -> KernelTables:
    meta = np.zeros((len(children), len(META_COLS)))
    offs = np.zeros((len(children), len(_KERNEL_TABLES)), dtype=np.int64)
    tables: dict[str, list[npt.NDArray[Any]]] = {name: [] for name in _KERNEL_TABLES}
    sizes = [0] * len(_KERNEL_TABLES)
    lip = 0.0
    for c, f in enumerate(children):
        ny, nx = f.shape
        xmin, ymin, xmax, ymax = f.bounds
        r = f.resolution
        meta[c] = (
            f.kernel_kind,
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
        defect, own = f._kernel_part()
        for k, name in enumerate(_KERNEL_TABLES):
            if name in own:
                tables[name].append(own[name])
                sizes[k] += len(own[name])
        lip = max(lip, defect)

    def cat(parts: list[npt.NDArray[Any]], dtype: type, shape: tuple[int, ...]) -> Any:
        if not parts:
            return np.zeros(shape, dtype=dtype)
        return parts[0] if len(parts) == 1 else np.ascontiguousarray(np.concatenate(parts))

    arrays = (
        meta,
        offs,
        cat(tables["cells"], np.uint8, (0,)),
        cat(tables["codes"], np.int64, (0,)),
        cat(tables["segs"], np.float64, (0, _SEG_COLS)),
        cat(tables["ptr"], np.int64, (0,)),
        cat(tables["idx"], np.int32, (0,)),
    )
    return KernelTables(*arrays, lip, arrays)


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


def _from_obj(obj: Any, depth: int = 0) -> DistanceField:
    """Format-2 body: tables only, no distance transform, no geometry (``depth``: how
    deep in unions ``obj`` stands; a zone part is only ever a union's child)."""
    if not isinstance(obj, dict):
        raise FieldFormatError(f"distance field: body must be a map (got {type(obj).__name__})")
    kind = _get(obj, "kind", str)
    cls = _KINDS.get(kind)
    if cls is None or (cls.is_zone_part and depth == 0):
        _read_grid(obj)  # a bad grid is reported first, as for every kind with a grid
        raise FieldFormatError(f"distance field: unknown kind {kind!r}")
    return cls._decode(obj, depth)


def _from_obj_v1(obj: Any, depth: int = 0) -> DistanceField:
    """Format-1 body (occupancy bits: recomputes the EDT; raw polygon tables)."""
    if not isinstance(obj, dict):
        raise FieldFormatError(f"distance field: body must be a map (got {type(obj).__name__})")
    kind = _get(obj, "kind", str)
    cls = _KINDS.get(kind)
    if cls is None or cls.is_zone_part:  # format 1 has no zone parts
        _grid_params(obj)  # a bad grid is reported first, as for every kind with a grid
        raise FieldFormatError(f"distance field: unknown kind {kind!r}")
    return cls._decode_v1(obj, depth)


def to_bytes_v1(f: DistanceField) -> bytes:
    """``f`` in wire format 1 (what an older EDF server sends), beside its reader
    :func:`_from_obj_v1`: for compatibility tests and as the benchmark's reference."""
    body = msgpack.packb(f._to_obj_v1(), use_bin_type=True)
    payload = zlib.compress(body, 6)
    digest = hashlib.sha256(body).digest()
    return _HEADER.pack(MAGIC, 1, 0, digest, len(payload)) + payload
