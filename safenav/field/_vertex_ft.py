"""Exact feature transform of the occupancy lattice, compiled with numba.

:func:`vertex_codes` returns the per-vertex codes of
``_OccupancyField._vertex_codes`` (star bits and nearest boundary vertex, see
there) **bit for bit** as the scipy reference computes them, 4–6× faster and
without its ``(2, ny+1, nx+1)`` index arrays. The algorithm is the one behind
``scipy.ndimage.distance_transform_edt(return_indices=True)`` (Maurer, Qi and
Raghavan, *A linear time algorithm for computing exact Euclidean distance
transforms of binary images in arbitrary dimensions*, IEEE PAMI 25, 2003),
specialised to two dimensions:

1. per column, the nearest seed row (ties: the lower row);
2. per row, the lower envelope of the column candidates: Maurer's removal
   test ``c·v − b·u − a·w − a·b·c > 0`` on a stack, then scipy's monotone
   scan, which advances only to a strictly nearer candidate (ties: the lower
   column), here as the run of columns each candidate covers.

Every quantity is an integer (squared offsets, products below 2⁵⁰ for the
largest grid allowed, 65534 cells per side), so the integer arithmetic here
takes exactly the decisions scipy takes in ``double`` (exact there too), tie
for tie. The star bits of every vertex are computed in the column pass from
the four cells around it, and the row pass packs each vertex's code straight
into the output buffer. Large grids run both passes as two halves in two
threads (the kernels release the GIL).

Importing this module imports numba and loads the kernels (from numba's
on-disk cache after the first compilation); :mod:`safenav.field` imports it
only when it builds an occupancy field, never to decode or query one.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar, cast

import numba
import numpy as np
import numpy.typing as npt

__all__ = ["vertex_codes"]

_F = TypeVar("_F", bound=Callable[..., Any])
# No nearest seed below / above (column pass): far enough that any real seed wins.
_NONE_BELOW = -(1 << 20)
_NONE_ABOVE = 1 << 21
# Grids with at least this many vertices use two threads (if the machine has two cores).
_THREAD_MIN_VERTICES = 1 << 18


def _kernel(fn: _F) -> _F:
    return cast(_F, numba.njit(cache=True, nogil=True, boundscheck=False)(fn))


@_kernel
def _columns(  # noqa: PLR0917 (numba kernels take positional arguments)
    pad: npt.NDArray[np.uint8],
    stars: npt.NDArray[np.uint8],
    rows: npt.NDArray[np.int32],
    has: npt.NDArray[np.bool_],
    j0: int,
    j1: int,
) -> None:
    """Star bits and nearest seed row of vertex columns ``j0 ≤ j < j1``.

    ``pad`` is the grid with a ring of occupied cells (1 = occupied); vertex
    ``(i, j)`` touches padded cells ``(i, j)``, ``(i, j+1)``, ``(i+1, j)``,
    ``(i+1, j+1)``. A seed is a vertex touching an occupied and a free cell.
    ``rows[i, j]`` gets the nearest seed row in column ``j`` (ties: the lower);
    ``has[j]`` whether column ``j`` has a seed at all.
    """
    nvi = pad.shape[0] - 1
    w = j1 - j0
    last = np.full(w, _NONE_BELOW, np.int32)
    for i in range(nvi):
        lo = pad[i, j0 : j1 + 1]
        hi = pad[i + 1, j0 : j1 + 1]
        s = stars[i, j0:j1]
        r = rows[i, j0:j1]
        for k in range(w):
            ll = lo[k]
            lr = lo[k + 1]
            ul = hi[k]
            ur = hi[k + 1]
            # An edge leaving the vertex is in S iff a cell beside it is occupied,
            # in the free closure iff a cell beside it is free.
            e_r = lr | ur
            e_l = ll | ul
            e_u = ul | ur
            e_d = ll | lr
            f_r = lr & ur
            f_l = ll & ul
            f_u = ul & ur
            f_d = ll & lr
            s[k] = (
                e_r
                | (e_l << 1)
                | (e_u << 2)
                | (e_d << 3)
                | ((f_r ^ 1) << 4)
                | ((f_l ^ 1) << 5)
                | ((f_u ^ 1) << 6)
                | ((f_d ^ 1) << 7)
            )
            seed = (e_r | e_l) & ((f_r & f_l) ^ 1)
            up = i if seed else last[k]
            last[k] = up
            r[k] = up
    for k in range(w):
        has[j0 + k] = last[k] >= 0
    nxt = np.full(w, _NONE_ABOVE, np.int32)
    for i in range(nvi - 1, -1, -1):
        r = rows[i, j0:j1]
        for k in range(w):
            up = r[k]
            n = i if up == i else nxt[k]
            nxt[k] = n
            r[k] = n if n - i < i - up else up


@_kernel
def _rows(  # noqa: PLR0917
    rows: npt.NDArray[np.int32],
    has: npt.NDArray[np.bool_],
    stars: npt.NDArray[np.uint8],
    codes: npt.NDArray[np.int64],
    i0: int,
    i1: int,
) -> None:
    """Nearest seed of every vertex of rows ``i0 ≤ i < i1``, packed into ``codes``."""
    nvj = rows.shape[1]
    g = np.empty(nvj, np.int64)  # stack of candidate columns
    h = np.empty(nvj, np.int64)  # their squared row offsets
    end = np.empty(nvj, np.int64)  # first column each no longer covers
    for i in range(i0, i1):
        r = rows[i]
        top = -1
        for q in range(nvj):
            if not has[q]:
                continue
            t = np.int64(r[q]) - i
            w2 = t * t
            while top >= 1:
                c1 = g[top]
                a = c1 - g[top - 1]
                b = q - c1
                c = a + b
                if c * h[top] - b * h[top - 1] - a * w2 - a * b * c <= 0:
                    break
                top -= 1
            top += 1
            g[top] = q
            h[top] = w2
        # scipy's scan moves from candidate k to k + 1 at the first j where
        # k + 1 is strictly nearer, j > s_k with s_k the abscissa where both
        # are equally near (non-decreasing in k): candidate k covers the j
        # with s_(k-1) < j ≤ s_k. floor(s_k) in double is exact (a ratio of
        # integers below 2^53, denominator below 2^18).
        for k in range(top):
            d = g[k + 1] - g[k]
            s_k = min((d * (g[k + 1] + g[k]) + h[k + 1] - h[k]) / (2.0 * d), float(nvj))
            end[k] = np.int64(np.floor(s_k)) + 1
        end[top] = nvj
        base = i * nvj
        j = 0
        for k in range(top + 1):
            stop = min(end[k], nvj)
            if stop > j:
                col = g[k]
                rc = r[col]
                code = (np.int64(stars[rc, col]) << 32) | (np.int64(rc) << 16) | col
                for m in range(base + j, base + stop):
                    codes[m] = code
                j = stop


def _halves(fn: Callable[..., None], args: tuple[Any, ...], n: int, threads: int) -> None:
    """``fn(*args, lo, hi)`` over ``[0, n)``: whole, or two halves in two threads."""
    if threads < 2 or n < 2:
        fn(*args, 0, n)
        return
    mid = n // 2
    with ThreadPoolExecutor(max_workers=1) as pool:
        upper = pool.submit(fn, *args, mid, n)
        fn(*args, 0, mid)
        upper.result()  # re-raises the worker's exception, if any


def vertex_codes(
    grid: npt.NDArray[np.bool_],
    out: npt.NDArray[np.int64] | None = None,
    *,
    threads: int | None = None,
) -> npt.NDArray[np.int64]:
    """Codes of the ``(ny+1)·(nx+1)`` lattice vertices of ``grid`` (flat, row-major).

    ``star_bits << 32 | w_i << 16 | w_j`` per vertex, ``-1`` everywhere when no
    vertex is a seed (every cell occupied). ``out`` (int64, that size) receives
    the codes if given. ``threads``: 1 or 2 (default: 2 from 2¹⁸ vertices up
    where the machine has two cores); the result does not depend on it.
    """
    ny, nx = grid.shape
    nvi, nvj = ny + 1, nx + 1
    pad = np.ones((ny + 2, nx + 2), dtype=np.uint8)
    pad[1:-1, 1:-1] = grid
    stars = np.empty((nvi, nvj), dtype=np.uint8)
    rows = np.empty((nvi, nvj), dtype=np.int32)
    has = np.empty(nvj, dtype=np.bool_)
    if threads is None:
        threads = 2 if nvi * nvj >= _THREAD_MIN_VERTICES and (os.cpu_count() or 1) >= 2 else 1
    _halves(_columns, (pad, stars, rows, has), nvj, threads)
    codes = np.empty(nvi * nvj, dtype=np.int64) if out is None else out
    if not has.any():
        codes.fill(-1)
        return codes
    _halves(_rows, (rows, has, stars, codes), nvi, threads)
    return codes
