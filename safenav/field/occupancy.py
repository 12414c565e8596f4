"""The occupancy field: the occupied cell squares of a grid, from one exact feature
transform over the vertex lattice (:meth:`DistanceField.from_occupancy` has the method
and the proof of its margin)."""

from __future__ import annotations

import array
import functools
import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from safenav.errors import FieldFormatError
from safenav.field.base import _NAN_RESULT, KIND_OCCUPANCY, DistanceField, _flat
from safenav.field.codec import FloatArray, _deflate, _get, _table

# The package's logger, as before the split into modules.
_LOG = logging.getLogger("safenav.field")

# Occupancy margin in cells (proof in DistanceField.from_occupancy).
_OCC_MARGIN_CELLS = 0.54
# Star bits of an obstacle lattice vertex: which unit edges leaving it lie in the set.
_R, _L, _U, _D = 1, 2, 4, 8
# Feature code of a lattice vertex: star_bits << 32 | fi << 16 | fj (fi, fj < 2**16).
_MAX_VERTICES_PER_SIDE = 0xFFFF


class _OccupancyField(DistanceField, kind="occupancy"):
    kernel_kind = KIND_OCCUPANCY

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

    @classmethod
    def _new_occupancy(
        cls, grid: npt.ArrayLike, resolution: float, origin: tuple[float, float]
    ) -> DistanceField:
        g = np.asarray(grid)
        if g.ndim != 2 or g.shape[0] < 1 or g.shape[1] < 1:
            raise ValueError(f"grid must be a non-empty 2-D array (got shape {g.shape})")
        r = float(resolution)
        if not (math.isfinite(r) and r > 0.0):
            raise ValueError(f"resolution must be finite and > 0 (got {resolution!r})")
        ox, oy = float(origin[0]), float(origin[1])
        if not (math.isfinite(ox) and math.isfinite(oy)):
            raise ValueError(f"origin must be finite (got {origin!r})")
        return cls(g.astype(bool), r, (ox, oy))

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

        The transform is :mod:`safenav.field._vertex_ft` (numba), bit-identical to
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
            **self._grid_obj(),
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

    @classmethod
    def _from_tables(
        cls, obj: dict[str, Any], shape: tuple[int, int], res: float, origin: tuple[float, float]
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
            raise FieldFormatError(
                f"distance field: field 'empty' missing or not a bool ({empty!r})"
            )
        if empty != bool(grid.all()):
            raise FieldFormatError(
                f"distance field: 'empty' is {empty} but the grid has "
                f"{int(grid.size - np.count_nonzero(grid))} free cells"
            )
        nv = (ny + 1) * (nx + 1)
        if empty:
            codes = np.full(nv, -1, dtype=np.int64)
            return cls(grid, res, origin, codes=codes)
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
        return cls(grid, res, origin, codes=codes)

    def _to_obj_v1(self) -> dict[str, Any]:
        return {**self._grid_obj(), "grid": np.packbits(self._grid.ravel()).tobytes()}

    @classmethod
    def _from_tables_v1(
        cls, obj: dict[str, Any], shape: tuple[int, int], res: float, origin: tuple[float, float]
    ) -> DistanceField:
        ny, nx = shape
        raw = _get(obj, "grid", bytes)
        need = (ny * nx + 7) // 8
        if len(raw) != need:
            raise FieldFormatError(
                f"distance field: shape mismatch: grid has {len(raw)} bytes, "
                f"shape {shape} needs {need}"
            )
        bits = np.unpackbits(np.frombuffer(raw, dtype=np.uint8), count=ny * nx)
        return cls(bits.reshape(ny, nx).astype(bool), res, origin)

    def _kernel_part(self) -> tuple[float, dict[str, npt.NDArray[Any]]]:
        # L = r (see KernelTables).
        tables = {"cells": _flat(self._cells, np.uint8), "codes": _flat(self._codes, np.int64)}
        return self.resolution, tables


@functools.cache
def _fast_vertex_codes() -> (
    Callable[[npt.NDArray[np.bool_], npt.NDArray[np.int64] | None], npt.NDArray[np.int64]] | None
):
    """:func:`safenav.field._vertex_ft.vertex_codes`, or None where numba cannot load it.

    Imported on the first occupancy build only (decoding and queries never
    import numba). Where it fails (numba missing, or no writable cache
    location for its compiled kernels) the build falls back to the scipy
    reference, which gives the same codes, and says so once in the log.
    """
    try:
        # lazy: numba only where fields are built
        from safenav.field._vertex_ft import vertex_codes  # noqa: PLC0415
    except (ImportError, RuntimeError) as exc:
        _LOG.warning("occupancy fields: numba feature transform unavailable (%s); using scipy", exc)
        return None
    return vertex_codes


def _vertex_codes_scipy(grid: npt.NDArray[np.bool_], nxv: int) -> npt.NDArray[np.int64]:
    """``_OccupancyField._vertex_codes`` with scipy's feature transform: the reference.

    :mod:`safenav.field._vertex_ft` computes the same codes bit for bit (the tests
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
