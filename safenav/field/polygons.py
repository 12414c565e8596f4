"""The polygon field: the exact signed distance to shapely polygons inside a box, from
each cell's candidate boundary segments (:meth:`DistanceField.from_polygons` has the rule)."""

from __future__ import annotations

import array
import math
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely
from scipy import ndimage

from safenav.errors import FieldFormatError
from safenav.field.base import _NAN_RESULT, KIND_POLYGONS, DistanceField, _flat
from safenav.field.codec import _SEG_COLS, FloatArray, _deflate, _get, _idx_dtype, _polygon_tables
from safenav.maps import grid_shape_for_bounds

_POLY_MARGIN_M = 1e-9
_CHUNK_CELLS = 250_000


class _PolygonField(DistanceField, kind="polygons"):
    kernel_kind = KIND_POLYGONS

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

    @classmethod
    def _new_polygons(
        cls, polygons: list[Any], bounds: tuple[float, float, float, float], resolution: float
    ) -> DistanceField:
        return _PolygonField(polygons, bounds, resolution)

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
            **self._grid_obj(),
            "nseg": nseg,
            "nidx": len(self._idx),
            "count_bytes": cb,
            "segs": _deflate(self._segs.astype("<f8").tobytes()),
            "counts": _deflate(counts.astype(f"<u{cb}").tobytes()),
            "idx": _deflate(self._idx.astype(_idx_dtype(nseg)).tobytes()),
        }

    @classmethod
    def _from_tables(
        cls, obj: dict[str, Any], shape: tuple[int, int], res: float, origin: tuple[float, float]
    ) -> DistanceField:
        bounds = (origin[0], origin[1], origin[0] + shape[1] * res, origin[1] + shape[0] * res)
        arrays = _polygon_tables(obj, shape, empty_cells=False)
        return _PolygonField(None, bounds, res, arrays=arrays, shape=shape)

    def _to_obj_v1(self) -> dict[str, Any]:
        return {
            **self._grid_obj(),
            "segs": self._segs.astype("<f8").tobytes(),
            "ptr": np.diff(self._ptr).astype("<u4").tobytes(),
            "idx": self._idx.astype("<i4").tobytes(),
        }

    @classmethod
    def _from_tables_v1(
        cls, obj: dict[str, Any], shape: tuple[int, int], res: float, origin: tuple[float, float]
    ) -> DistanceField:
        ny, nx = shape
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

    def _kernel_part(self) -> dict[str, npt.NDArray[Any]]:
        return {
            "segs": _flat(self._segs, np.float64).reshape(-1, _SEG_COLS),
            "ptr": _flat(self._ptr, np.int64),
            "idx": _flat(self._idx, np.int32),
        }

    def _defect_m(self) -> float:
        return self.margin  # L = the margin, a rounding tolerance (see KernelTables)


def _seg_dist(px: FloatArray, py: FloatArray, seg: FloatArray) -> FloatArray:
    ax, ay, ex, ey, il2 = seg[:, 0], seg[:, 1], seg[:, 2], seg[:, 3], seg[:, 4]
    t = np.clip(((px - ax) * ex + (py - ay) * ey) * il2, 0.0, 1.0)
    out: FloatArray = np.hypot(px - ax - t * ex, py - ay - t * ey)
    return out
