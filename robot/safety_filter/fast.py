r"""The onboard step compiled with numba: field queries, the "ball" constraint, the
half-plane solve, the inertia pass and the braking gate.

Why numba: the step is a few hundred scalar operations on tiny arrays (17 field
samples, at most a few dozen half-planes, a few hundred path samples of the braking
check), each with branches. Vectorised numpy pays ~1 µs per array operation for
such sizes (the step has hundreds of them) and cannot skip work; compiled scalar
code pays nanoseconds and can stop a loop as soon as the answer is known.

Every kernel computes what the implementation it replaced (:mod:`oracle.safety_filter`,
the test oracle outside the wheel) computes, operation for operation where that decides
anything, with three exact shortcuts:

* **Half-planes** (:func:`_hp_solve`): the enumeration of the reference (every
  candidate point of every active set, the feasible one of least objective) is run
  on a *working set* W of rows and grown by the most violated row until the
  candidate of W violates no other row: then its objective over all rows equals
  its objective over W, which is a lower bound of the full problem's (a relaxation),
  so it is the full problem's optimum. W holds 1–6 rows where the reference
  enumerates all k (up to ~70: O(k⁴)). Candidates are generated in the reference's
  order, so ties resolve alike.
* **Braking check** (:func:`_clearance`): the field is 1-Lipschitz up to a known
  defect L (``KernelTables.lipschitz_defect_m``), so once a path sample has the
  distance d, the next samples within ``d − T − L`` of it (arc length ≤ σ apart)
  are at least T and are not queried, T being what must be decided: the required
  distance while no sample has failed, then the smallest distance so far (the
  check keeps the exact minimum of the samples, as the reference). Failing
  candidates whose minimum can no longer matter stop early.
* Objective and violation loops stop as soon as a candidate cannot become the best.

Floating point: ``math.hypot`` of CPython (correctly rounded, not libm's) is
reimplemented (:func:`_pyhypot`) where the reference calls it; numpy's BLAS
products (which may fuse multiply-adds) are plain products here, which moves
some results by an ulp. ``error_model="numpy"``: division by zero gives inf/nan
as numpy does, nothing here raises.

Compilation: ``cache=True`` (the compiled code is stored next to this file, or
where NUMBA_CACHE_DIR says); a missing or unwritable cache falls back to
compiling in memory. :func:`warm_up` compiles or loads every kernel (call it at
start, before the first step; otherwise the first step compiles).

Why this is one file: numba freezes every global a kernel reads into its compiled
code (the vector layouts ``C``, ``IN``, ``OUT``, the status codes ``ST``, the constraint
codes ``CONSTRAINT``, the field tables' columns ``META``, ``OFFS``, ``SEG``, the helpers
it calls or inlines), and it drops a kernel's on-disk cache only when the file the
kernel stands in changes. Kernels that inline each other must be compiled against the
same constants, and no cached kernel may outlive a change of them, so every kernel and
what it freezes is here. What is frozen from other files is generated from its one
declaration — the layouts, by name, from the options of
:class:`robot.safety_filter.config.FilterConfig` (:mod:`robot.safety_filter.options`),
the status codes from :class:`~robot.safety_filter.result.SolveStatus`, the field
tables' columns and kinds from :mod:`safenav.field.base` and its codec — and its digest
is part of every cache key (:class:`_LayoutCache`): declaring an option recompiles.
"""

from __future__ import annotations

import collections
import hashlib
import logging
import math
from collections.abc import Callable, Iterable
from typing import Any, Literal, TypeVar, cast

import numba
import numpy as np
import numpy.typing as npt
from numba.core.caching import FunctionCache

from robot.safety_filter.config import DECLARED
from robot.safety_filter.neighbours import NEIGHBOUR_COLUMNS
from robot.safety_filter.result import SolveStatus
from safenav.field.base import KERNEL_TABLES, KIND_OCCUPANCY, KIND_ZONE, META_COLS
from safenav.field.codec import SEG_COLUMNS

_log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
_F = TypeVar("_F", bound=Callable[..., Any])


def _jit(fn: _F) -> _F:
    """``numba.njit`` with an on-disk cache, or without one where no cache can be kept."""
    return _compile(fn, "never")


def _jit_inline(fn: _F) -> _F:
    """:func:`_jit`, inlined into its callers by numba (a call between compiled
    functions costs more than the field query itself, made hundreds of times a step)."""
    return _compile(fn, "always")


_NO_CACHE: list[str] = []  # kernels compiled without the on-disk cache


def _compile(fn: _F, inline: Literal["never", "always"]) -> _F:
    try:
        kernel: Any = numba.njit(cache=True, error_model="numpy", inline=inline)(fn)
        kernel._cache = _LayoutCache(fn)  # type: ignore[no-untyped-call]
    except Exception as exc:  # no cache locator (read-only tree, no writable cache dir)
        if not _NO_CACHE:
            _log.warning("numba cache unavailable (%s): kernels compile in memory", exc)
        _NO_CACHE.append(fn.__name__)
        return cast(_F, numba.njit(cache=False, error_model="numpy", inline=inline)(fn))
    return cast(_F, kernel)


class _LayoutCache(FunctionCache):
    """numba's on-disk cache of one kernel, its entries keyed also by :data:`LAYOUT_DIGEST`.

    numba's own key is the kernel's bytecode and signature, and the cache is dropped
    when this file changes; the layouts below are made from declarations in other
    files, so a kernel compiled for another layout (another set of options) must not
    be loaded: the digest of the layouts is part of every key.
    """

    def _index_key(self, sig: Any, codegen: Any) -> Any:
        key: tuple[Any, ...] = super()._index_key(sig, codegen)  # type: ignore[no-untyped-call]
        return (*key, LAYOUT_DIGEST)


def _layout(name: str, entries: Iterable[tuple[str, int]]) -> tuple[Any, int]:
    """Offsets of named entries of a vector, each ``width`` long, in order: (a namedtuple
    of the offsets by name, the length). The kernels index with it (``cfg[C.alpha]``):
    numba freezes a global namedtuple, so every offset is a compile-time constant."""
    names: list[str] = []
    offsets: list[int] = []
    at = 0
    for entry, width in entries:
        names.append(entry)
        offsets.append(at)
        at += width
    make: Any = collections.namedtuple
    return make(name, names)(*offsets), at


#: Status codes: a status's position in :class:`~robot.safety_filter.result.SolveStatus`
#: (``ST.OK``, ``ST.ACTIVE``, …), as the Python side reads them (``STATUS_BY_CODE``).
ST, _ = _layout("Status", ((s.name, 1) for s in SolveStatus))

# The kernels' vectors, generated from the option declarations (robot.safety_filter.options):
# the configuration cfg (the options' slots, the plant's and the field's, the constants), the
# per-step input inp (every step's inputs, then the options'), and the output out.
#: Offsets in ``cfg`` by slot name (``cfg[C.alpha_per_s]``).
C, CFG_LEN = _layout("Cfg", DECLARED.cfg_entries())
#: Offsets in ``inp`` by input name (``inp[IN.x_m]``); variable-length inputs follow INP_LEN.
IN, INP_LEN = _layout("Inp", DECLARED.input_entries())
#: Offsets in ``out`` by name; ``certified``: −1 None, 0 False, 1 True; ``brake_certified``:
#: the core's new certificate, −1 unchanged; ``contact``: 1 when a source's reading is within
#: its error of the footprint (the step stops).
OUT, OUT_LEN = _layout(
    "Out",
    ((n, 1) for n in (
        "status", "u_x", "u_y", "slack", "h", "multiplier", "residual", "certified",
        "brake_certified", "contact",
    )),
)  # fmt: skip

#: The value of ``cfg[C.constraint]`` for each constraint: its position among the choices
#: of ``FilterConfig.constraint`` (``CONSTRAINT.ball``).
CONSTRAINT, _ = _layout("Constraint", ((c, 1) for c in DECLARED.choices("constraint")))
#: The field's tables (safenav.field.base.KernelTables), by name: the columns of ``meta``
#: (``meta[c, META.xmin]``), of ``offs`` (``offs[c, OFFS.segs]``) and of ``segs``
#: (``segs[s, SEG.nx]``); and the kinds of a child.
META, _ = _layout("Meta", ((c, 1) for c in META_COLS))
OFFS, _ = _layout("Offs", ((t, 1) for t in KERNEL_TABLES))
SEG, _ = _layout("Seg", ((c, 1) for c in SEG_COLUMNS))
#: A neighbour's row (robot.safety_filter.neighbours.NEIGHBOUR_COLUMNS), by name
#: (row j of the rows at ``at`` of ``inp``: ``inp[at + j * NB_W + NB.x_m]``), and its width.
NB, NB_W = _layout("Nb", ((c, 1) for c in NEIGHBOUR_COLUMNS))

#: What the kernels freeze from other files (the layouts, the field kinds), for
#: :class:`_LayoutCache`.
LAYOUT_DIGEST = hashlib.sha256(
    repr((ST, C, IN, OUT, CONSTRAINT, META, OFFS, SEG, NB, KIND_OCCUPANCY, KIND_ZONE)).encode()
).hexdigest()[:16]

_INF = math.inf
_NAN = math.nan
_DBL_MIN = 2.2250738585072014e-308
_SPLIT = 134217729.0  # 2**27 + 1 (Veltkamp)
#: Absolute tolerance (m) on the field's Lipschitz bound for skipping path samples.
_SKIP_TOL_M = 1e-9
#: Most samples of one path (per part) the braking check takes before it refuses to run.
_MAX_SAMPLES = 1e8


# ---------------------------------------------------------------------------
# Scalars as CPython computes them


@_jit
def _pmax(a: float, b: float) -> float:
    """Python's ``max(a, b)``: b only if b > a."""
    return b if b > a else a


@_jit
def _pmin(a: float, b: float) -> float:
    """Python's ``min(a, b)``: b only if b < a."""
    return b if b < a else a


@_jit
def _prod_err(a: float, b: float, p: float) -> float:
    """The rounding error of ``p = a * b`` (Dekker: ``a * b = p + err`` exactly)."""
    c = _SPLIT * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLIT * b
    bh = c - (c - b)
    bl = b - bh
    return ((ah * bh - p) + ah * bl + al * bh) + al * bl


@_jit
def _vnorm(ax: float, ay: float, mx: float) -> float:
    _, e = math.frexp(mx)
    scale = math.ldexp(1.0, -e)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    for v in (ax, ay):
        xs = v * scale
        hi = xs * xs
        lo = _prod_err(xs, xs, hi)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi = -h * h
    lo = _prod_err(-h, h, hi)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return h / scale


@_jit
def _pyhypot(x: float, y: float) -> float:
    """CPython's ``math.hypot(x, y)`` (``vector_norm``), bit for bit."""
    ax = abs(x)
    ay = abs(y)
    mx = 0.0
    if ax > mx:
        mx = ax
    if ay > mx:
        mx = ay
    if math.isinf(mx):
        return mx
    if ax != ax or ay != ay:
        return _NAN
    if mx == 0.0:
        return mx
    if mx < 2.0**-1023:  # frexp exponent < -1023: subnormal, scale up first
        return _DBL_MIN * _vnorm(ax / _DBL_MIN, ay / _DBL_MIN, mx / _DBL_MIN)
    return _vnorm(ax, ay, mx)


# ---------------------------------------------------------------------------
# The distance field (safenav.field: DistanceField.query, one child at a time)


@_jit_inline
def _cell_query(
    meta: FloatArray,
    offs: IntArray,
    cells: npt.NDArray[np.uint8],
    codes: IntArray,
    segs: FloatArray,
    ptr: IntArray,
    idx: npt.NDArray[np.int32],
    c: int,
    x: float,
    y: float,
) -> tuple[float, float, float]:
    """``query`` of child c at a finite point inside its box.

    The hot path takes the field's arrays one by one, not as a tuple: unpacking a
    tuple in an inlined function costs reference counting on every array, 4× the
    query itself.
    """
    x0 = meta[c, META.x0]
    y0 = meta[c, META.y0]
    inv_r = meta[c, META.inv_r]
    r = meta[c, META.r]
    nx = int(meta[c, META.nx])
    ny = int(meta[c, META.ny])
    j = int((x - x0) * inv_r)
    i = int((y - y0) * inv_r)
    if j >= nx:
        j = nx - 1
    if i >= ny:
        i = ny - 1
    if meta[c, META.kind] == KIND_OCCUPANCY:
        nxv = int(meta[c, META.nxv])
        inside = cells[offs[c, OFFS.cells] + i * nx + j] != 0
        sh = 36 if inside else 32
        k = offs[c, OFFS.codes] + i * nxv + j
        c0 = codes[k]
        if c0 < 0:
            return -meta[c, META.diag], 1.0, 0.0
        c1 = codes[k + 1]
        c2 = codes[k + nxv]
        c3 = codes[k + nxv + 1]
        ncand = 1 if (c1 == c0 and c2 == c0 and c3 == c0) else 4
        best = _INF
        bqx = 0.0
        bqy = 0.0
        for q in range(ncand):
            cc = c0 if q == 0 else (c1 if q == 1 else (c2 if q == 2 else c3))
            m = cc >> sh
            wx = x0 + (cc & 0xFFFF) * r
            wy = y0 + ((cc >> 16) & 0xFFFF) * r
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
                return -dist, (bqx - x) / dist, (bqy - y) / dist
            return dist, (x - bqx) / dist, (y - bqy) / dist
        ux = x0 + (j + 0.5) * r - x
        uy = y0 + (i + 0.5) * r - y
        nn = math.sqrt(ux * ux + uy * uy)
        if inside:
            return 0.0, -ux / nn, -uy / nn
        return 0.0, ux / nn, uy / nn
    # polygons, or a zone part (kind 2: no candidate means the zone is farther than the base)
    k = offs[c, OFFS.ptr] + i * nx + j
    a = ptr[k]
    b = ptr[k + 1]
    if a == b:
        if meta[c, META.kind] == KIND_ZONE:
            return _INF, 1.0, 0.0
        return -meta[c, META.diag], 1.0, 0.0
    so = offs[c, OFFS.segs]
    io = offs[c, OFFS.idx]
    best = _INF
    brow = so
    bt = 0.0
    bqx = 0.0
    bqy = 0.0
    for mm in range(a, b):
        s = so + idx[io + mm]
        ax = segs[s, SEG.ax]
        ay = segs[s, SEG.ay]
        ex = segs[s, SEG.ex]
        ey = segs[s, SEG.ey]
        t = ((x - ax) * ex + (y - ay) * ey) * segs[s, SEG.inv_len2]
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
            brow = s
            bt = t
            bqx = qx
            bqy = qy
    if bt == 0.0:
        nrx = segs[brow, SEG.nax]
        nry = segs[brow, SEG.nay]
    elif bt == 1.0:
        nrx = segs[brow, SEG.nbx]
        nry = segs[brow, SEG.nby]
    else:
        nrx = segs[brow, SEG.nx]
        nry = segs[brow, SEG.ny]
    dx = x - bqx
    dy = y - bqy
    dist = math.sqrt(best)
    if dist > 0.0:
        if dx * nrx + dy * nry >= 0.0:
            return dist, dx / dist, dy / dist
        return -dist, -dx / dist, -dy / dist
    return 0.0, nrx, nry


@_jit_inline
def _child_query(
    meta: FloatArray,
    offs: IntArray,
    cells: npt.NDArray[np.uint8],
    codes: IntArray,
    segs: FloatArray,
    ptr: IntArray,
    idx: npt.NDArray[np.int32],
    c: int,
    x: float,
    y: float,
) -> tuple[float, float, float]:
    """``query`` of child c at a finite point, with the outside-box rule (``_outside``)."""
    xmin = meta[c, META.xmin]
    ymin = meta[c, META.ymin]
    xmax = meta[c, META.xmax]
    ymax = meta[c, META.ymax]
    inside = xmin <= x <= xmax and ymin <= y <= ymax
    xc = x if inside else _pmin(_pmax(x, xmin), xmax)
    yc = y if inside else _pmin(_pmax(y, ymin), ymax)
    d, gx, gy = _cell_query(meta, offs, cells, codes, segs, ptr, idx, c, xc, yc)
    if inside:
        return d, gx, gy
    ox = xc - x
    oy = yc - y
    dist = math.sqrt(ox * ox + oy * oy)
    return d - dist, ox / dist, oy / dist


@_jit_inline
def _zone_query(
    meta: FloatArray,
    offs: IntArray,
    cells: npt.NDArray[np.uint8],
    codes: IntArray,
    segs: FloatArray,
    ptr: IntArray,
    idx: npt.NDArray[np.int32],
    c: int,
    x: float,
    y: float,
) -> tuple[float, float, float]:
    """A zone part's answer (``_ZoneField._in_box``): the point clamped to the union's box
    (child 0's), +inf outside the part's window, the outside-box rule of the union."""
    xc = _pmin(_pmax(x, meta[0, META.xmin]), meta[0, META.xmax])
    yc = _pmin(_pmax(y, meta[0, META.ymin]), meta[0, META.ymax])
    if not (
        meta[c, META.xmin] <= xc <= meta[c, META.xmax]
        and meta[c, META.ymin] <= yc <= meta[c, META.ymax]
    ):
        return _INF, 1.0, 0.0
    d, gx, gy = _cell_query(meta, offs, cells, codes, segs, ptr, idx, c, xc, yc)
    if xc == x and yc == y:
        return d, gx, gy
    ox = xc - x
    oy = yc - y
    dist = math.sqrt(ox * ox + oy * oy)
    return d - dist, ox / dist, oy / dist


@_jit_inline
def _query(
    meta: FloatArray,
    offs: IntArray,
    cells: npt.NDArray[np.uint8],
    codes: IntArray,
    segs: FloatArray,
    ptr: IntArray,
    idx: npt.NDArray[np.int32],
    x: float,
    y: float,
) -> tuple[float, float, float]:
    """``DistanceField.query`` (and ``query_many``): NaN for a non-finite point, else the
    smallest child's answer (the first of equals)."""
    if x - x != 0.0 or y - y != 0.0:
        return _NAN, 0.0, 0.0
    d = _INF
    gx = 0.0
    gy = 0.0
    for c in range(meta.shape[0]):
        if meta[c, META.kind] == KIND_ZONE:
            d2, gx2, gy2 = _zone_query(meta, offs, cells, codes, segs, ptr, idx, c, x, y)
        else:
            d2, gx2, gy2 = _child_query(meta, offs, cells, codes, segs, ptr, idx, c, x, y)
        if c == 0 or d2 < d:
            d = d2
            gx = gx2
            gy = gy2
    return d, gx, gy


@_jit
def query_rows(tb: Any, P: FloatArray, lo: int, hi: int) -> None:
    """The field at the points ``(P[0, i], P[1, i])``, i in [lo, hi), into
    ``P[2:5, i]`` (d, ∇d) — ``DistanceField.query``, bit for bit."""
    meta, offs, cells, codes, segs, ptr, idx = tb
    for i in range(lo, hi):
        d, gx, gy = _query(meta, offs, cells, codes, segs, ptr, idx, P[0, i], P[1, i])
        P[2, i] = d
        P[3, i] = gx
        P[4, i] = gy


@_jit_inline
def _hypot_le(x: float, y: float, tol: float) -> bool:
    """``np.hypot(x, y) <= tol`` (libm's hypot, as numba's ``math.hypot``), called only
    where the sum of squares does not decide it (hypot is within an ulp of its root)."""
    s2 = x * x + y * y
    t2 = tol * tol
    if s2 > 1.01 * t2:
        return False
    if s2 < 0.99 * t2:
        return True
    return math.hypot(x, y) <= tol


# ---------------------------------------------------------------------------
# Ball features and half-planes (variants._Features, _features_rows, _cone_rows, _prune)


@_jit
def _features(
    tb: Any,
    x: float,
    y: float,
    eps: float,
    n: int,
    ring: FloatArray,
    tol_g: float,
    tol_p: float,
    F: FloatArray,
    FI: IntArray,
    V: FloatArray,
) -> tuple[int, int]:
    """Samples at x̂ and on the circle of radius ε/cos(π/n); the found points classified.

    Rows of F: sample x, y, d, gx, gy, obstacle point px, py. FI[0, :m] the samples
    with finite d > 0 (in order), FI[1] their "corner" flag, FI[2] "confirmed".
    V[:nv] the distinct vertices. Returns (m, nv).
    """
    rho = eps / math.cos(math.pi / n)
    F[0, 0] = x
    F[1, 0] = y
    for i in range(n):
        F[0, i + 1] = x + rho * ring[0, i]
        F[1, i + 1] = y + rho * ring[1, i]
    query_rows(tb, F, 0, n + 1)
    m = 0
    for i in range(n + 1):
        d = F[2, i]
        F[5, i] = F[0, i] - d * F[3, i]
        F[6, i] = F[1, i] - d * F[4, i]
        if math.isfinite(d) and d > 0.0:
            FI[0, m] = i
            m += 1
    tolp = tol_p * (1.0 + abs(x) + abs(y))
    for a in range(m):
        FI[1, a] = 0  # corner: the same point seen with another gradient
        FI[2, a] = 0  # confirmed: another point of the same line with the same normal
    for a in range(m):
        i = FI[0, a]
        for bb in range(a + 1, m):  # same_p and same_g are symmetric (hypot of negated terms)
            j = FI[0, bb]
            dpx = F[5, i] - F[5, j]
            dpy = F[6, i] - F[6, j]
            same_p = _hypot_le(dpx, dpy, tolp)
            same_g = _hypot_le(F[3, i] - F[3, j], F[4, i] - F[4, j], tol_g)
            if same_p and not same_g:
                FI[1, a] = 1
                FI[1, bb] = 1
            if same_g and not same_p:
                if abs(dpx * F[3, i] + dpy * F[4, i]) <= tolp:
                    FI[2, a] = 1
                if abs(-dpx * F[3, j] + -dpy * F[4, j]) <= tolp:
                    FI[2, bb] = 1
    nv = 0
    for a in range(m):
        if FI[1, a] == 1 or FI[2, a] == 0:
            qx = F[5, FI[0, a]]
            qy = F[6, FI[0, a]]
            dup = False
            for v in range(nv):
                if abs(qx - V[v, 0]) + abs(qy - V[v, 1]) <= 2 * tol_p:
                    dup = True
                    break
            if not dup:
                V[nv, 0] = qx
                V[nv, 1] = qy
                nv += 1
    return m, nv


@_jit
def _sub_arc_c(
    i: int, th: float, arcs: int, dist: float, eps: float, a: float, gam: float, mu: float
) -> float:
    """c̃ of sub-arc i of a vertex cone (``_cone_rows``' ``ct[i]``)."""
    lo = -th + 2.0 * th * i / arcs
    hi = -th + 2.0 * th * (i + 1) / arcs
    if lo <= 0.0 <= hi:
        ps = 0.0
    else:
        ps = lo if abs(lo) < abs(hi) else hi
    sn = math.sin(ps)
    r = dist * math.cos(ps) - math.sqrt(_pmax(0.0, eps * eps - dist * dist * sn * sn))
    c = a * (r - gam) - mu
    return c * math.cos(th / arcs) if c >= 0.0 else c


@_jit
def _cone_rows(
    px: float,
    py: float,
    x: float,
    y: float,
    eps: float,
    a: float,
    gam: float,
    mu: float,
    arcs: int,
    RA: FloatArray,
    RB: FloatArray,
    k: int,
) -> int:
    """Half-planes of the vertex (px, py) over the ball, appended at row k; the new count."""
    vx = x - px
    vy = y - py
    dist = _pyhypot(vx, vy)
    if dist <= eps * (1.0 + 1e-12) or dist == 0.0:
        c = -a * gam - mu
        for j in range(8):
            t = 2.0 * math.pi * j / 8
            RA[k, 0] = math.cos(t)
            RA[k, 1] = math.sin(t)
            RB[k] = -c if c < 0.0 else -c * math.cos(math.pi / 8)
            k += 1
        return k
    e0x = vx / dist
    e0y = vy / dist
    th = math.asin(_pmin(1.0, eps / dist))
    for j in range(arcs + 1):
        ps = -th + 2.0 * th * j / arcs
        if j == 0:
            c = _sub_arc_c(0, th, arcs, dist, eps, a, gam, mu)
        elif j == arcs:
            c = _sub_arc_c(arcs - 1, th, arcs, dist, eps, a, gam, mu)
        else:
            c = _pmin(
                _sub_arc_c(j - 1, th, arcs, dist, eps, a, gam, mu),
                _sub_arc_c(j, th, arcs, dist, eps, a, gam, mu),
            )
        cs = math.cos(ps)
        sn = math.sin(ps)
        RA[k, 0] = e0x * cs - e0y * sn
        RA[k, 1] = e0x * sn + e0y * cs
        RB[k] = -c
        k += 1
    return k


@_jit
def _feature_rows(
    F: FloatArray,
    FI: IntArray,
    V: FloatArray,
    m: int,
    nv: int,
    x: float,
    y: float,
    eps: float,
    a: float,
    gam: float,
    mu: float,
    arcs_few: int,
    arcs_many: int,
    RA: FloatArray,
    RB: FloatArray,
) -> tuple[int, int]:
    """Edge half-planes, then the vertex cones, from row 0: (rows, edges)."""
    k = 0
    for aa in range(m):
        if FI[1, aa] == 1:
            continue
        i = FI[0, aa]
        g0 = F[3, i]
        g1 = F[4, i]
        off = (x - F[5, i]) * g0 + (y - F[6, i]) * g1
        RA[k, 0] = g0
        RA[k, 1] = g1
        RB[k] = -a * (off - eps - gam) + mu
        k += 1
    ne = k
    arcs = arcs_few if nv <= 4 else arcs_many
    for v in range(nv):
        k = _cone_rows(V[v, 0], V[v, 1], x, y, eps, a, gam, mu, arcs, RA, RB, k)
    return k, ne


@_jit
def _prune(
    RA: FloatArray,
    RB: FloatArray,
    nrows: int,
    vmax: float,
    has_vmax: bool,
    same: float,
    PA: FloatArray,
    PB: FloatArray,
) -> int:
    """Rows implied by ‖u‖ ≤ v_max dropped; a normal within ``same`` of a kept one (each
    component) merged into it, keeping the largest b (``_prune``)."""
    k = 0
    for i in range(nrows):
        r1 = RA[i, 0]
        r2 = RA[i, 1]
        bv = RB[i]
        if has_vmax and bv <= -vmax * _pyhypot(r1, r2):
            continue
        found = -1
        for j in range(k):
            if abs(r1 - PA[j, 0]) <= same and abs(r2 - PA[j, 1]) <= same:
                found = j
                break
        if found >= 0:
            if bv > PB[found]:
                PB[found] = bv
        elif bv > -_INF:
            PA[k, 0] = r1
            PA[k, 1] = r2
            PB[k] = bv
            k += 1
    return k


@_jit
def _local_beta(F: FloatArray, FI: IntArray, V: FloatArray, m: int, nv: int, eps: float) -> float:
    """β(x̂) from the features (``variants._local_beta_eps``)."""
    g0x = F[3, 0]
    g0y = F[4, 0]
    if not (m > 0 and FI[0, 0] == 0):
        return 2.0
    beta = -_INF
    for aa in range(m):
        i = FI[0, aa]
        v = math.hypot(F[3, i] - g0x, F[4, i] - g0y)
        if v > beta:
            beta = v
    x0 = F[5, 0] + F[2, 0] * g0x
    y0 = F[6, 0] + F[2, 0] * g0y
    for v in range(nv):
        vx = x0 - V[v, 0]
        vy = y0 - V[v, 1]
        dist = _pyhypot(vx, vy)
        if dist <= eps:
            return 2.0
        th = math.asin(eps / dist)
        ang0 = math.atan2(vy, vx)
        beta = _pmax(beta, _pyhypot(math.cos(ang0 - th) - g0x, math.sin(ang0 - th) - g0y))
        beta = _pmax(beta, _pyhypot(math.cos(ang0 + th) - g0x, math.sin(ang0 + th) - g0y))
        if -(g0x * vx + g0y * vy) / dist >= math.cos(th):
            return 2.0
    return _pmin(2.0, beta)


# ---------------------------------------------------------------------------
# The paper's constraint, closed form (rcbf.solve, whose docstring derives it)


@_jit
def _phi(
    lam: float,
    r1: float,
    r2: float,
    g1: float,
    g2: float,
    c: float,
    beta: float,
    vmax: float,
    gg: float,
    rg: float,
) -> tuple[float, float, float, float]:
    w1 = r1 + lam * g1
    w2 = r2 + lam * g2
    n = _pyhypot(w1, w2)
    if n <= 0.0:
        return -c, 0.0, 0.0, 0.0
    sig = n - lam * beta
    pw = rg + lam * gg
    ratio = pw / n
    q = _pmax(gg * n * n - pw * pw, 0.0)
    if sig <= 0.0:
        return -c, 0.0, 0.0, 0.0
    if sig >= vmax:
        k = vmax / n
        return vmax * (ratio - beta) - c, w1 * k, w2 * k, vmax * q / (n * n * n)
    k = sig / n
    dev = ratio - beta
    return sig * dev - c, w1 * k, w2 * k, dev * dev + sig * q / (n * n * n)


@_jit
def solve_exact(
    r1: float,
    r2: float,
    d: float,
    g1: float,
    g2: float,
    alpha: float,
    fm: float,
    gamma: float,
    eps: float,
    beta: float,
    vmax: float,
    rho: float,
) -> tuple[int, float, float, float, float, float, float]:
    """The paper's closed form (derived in :mod:`robot.safety_filter.rcbf`): (status, u1, u2,
    slack, h, multiplier, residual). ``rcbf.solve`` (exact backend) and the step both call it."""
    h = d - fm - gamma
    c = alpha * (eps - h)
    gg = g1 * g1 + g2 * g2
    rg = r1 * g1 + r2 * g2
    n0 = _pyhypot(r1, r2)
    if n0 > vmax:
        k = vmax / n0
        u1 = r1 * k
        u2 = r2 * k
        s0 = vmax
    else:
        u1 = r1
        u2 = r2
        s0 = n0
    f0 = (s0 * (rg / n0 - beta) - c) if n0 > 0.0 else -c
    if f0 >= 0.0:
        if not (math.isfinite(u1) and math.isfinite(u2) and math.isfinite(f0)):
            return ST.SOLVER_ERROR, 0.0, 0.0, 0.0, h, 0.0, _NAN
        return ST.OK, u1, u2, 0.0, h, 0.0, f0
    fr, u1, u2, _ = _phi(rho, r1, r2, g1, g2, c, beta, vmax, gg, rg)
    if fr < 0.0:
        slack = -fr
        if not (math.isfinite(u1) and math.isfinite(u2) and math.isfinite(slack)):
            return ST.SOLVER_ERROR, 0.0, 0.0, 0.0, h, 0.0, _NAN
        return ST.RELAXED, u1, u2, slack, h, rho, fr
    tol = 1e-13 * (1.0 + abs(c))
    lo = 0.0
    hi = rho
    lam = 0.0
    f = f0
    fp = _phi(0.0, r1, r2, g1, g2, c, beta, vmax, gg, rg)[3]
    hi_u1 = u1
    hi_u2 = u2
    hi_f = fr
    for _ in range(100):
        if fp > 0.0:
            nxt = lam - f / fp
            if not lo < nxt < hi:
                nxt = 0.5 * (lo + hi)
        else:
            nxt = 0.5 * (lo + hi)
        lam = nxt
        f, u1, u2, fp = _phi(lam, r1, r2, g1, g2, c, beta, vmax, gg, rg)
        if f >= 0.0:
            hi = lam
            hi_u1 = u1
            hi_u2 = u2
            hi_f = f
            if f <= tol:
                break
        else:
            lo = lam
            if -f <= tol:
                break
        if hi - lo <= 4e-16 * hi:
            lam = hi
            u1 = hi_u1
            u2 = hi_u2
            f = hi_f
            break
    if not (math.isfinite(u1) and math.isfinite(u2) and math.isfinite(f)):
        return ST.SOLVER_ERROR, 0.0, 0.0, 0.0, h, 0.0, _NAN
    return ST.ACTIVE, u1, u2, 0.0, h, lam, f


# ---------------------------------------------------------------------------
# Half-plane sets (rcbf.solve_halfplanes; the reference enumeration on a working set)


@_jit
def _hp_cand(u0: float, u1: float, ctx: Any) -> None:
    """Offer one candidate. ``ctx``: (r0, r1, A, b, W, |W|, ρ, V, V set, slack, tol, best),
    ``best`` = [objective, u0, u1, found, max violation over W]."""
    r0, r1, A, b, W, nw, rho, vmax, has_vmax, use_slack, tol, best = ctx
    if not (math.isfinite(u0) and math.isfinite(u1)):
        return
    if has_vmax:
        # ‖u‖ (np.hypot) against V only where the sum of squares does not decide it
        s2 = u0 * u0 + u1 * u1
        v2 = vmax * vmax
        if s2 > v2 * (1.0 + 1e-9):
            return  # ‖u‖ > V(1 + 1e-12): dropped
        if not s2 < v2 * (1.0 - 1e-9):
            nrm = math.hypot(u0, u1)
            if nrm > vmax:
                f = vmax / nrm
                u0 = u0 * f
                u1 = u1 * f
            if not nrm <= vmax * (1.0 + 1e-12):
                return
    e0 = u0 - r0
    e1 = u1 - r1
    q = 0.5 * (e0 * e0 + e1 * e1)
    found = best[3] != 0.0
    if found and q >= best[0]:
        return
    vm = -_INF
    for t in range(nw):
        i = W[t]
        v = b[i] - (u0 * A[i, 0] + u1 * A[i, 1])
        if v > vm:
            vm = v
        if use_slack:
            if found and q + rho * (vm if vm > 0.0 else 0.0) >= best[0]:
                return
        elif v > tol:
            return
    obj = q + rho * (vm if vm > 0.0 else 0.0) if use_slack else q
    if (not found) or obj < best[0]:
        best[0] = obj
        best[1] = u0
        best[2] = u1
        best[3] = 1.0
        best[4] = vm


@_jit
def _hp_line_circle(e0: float, e1: float, f: float, sign: float, ctx: Any) -> None:
    """One intersection of the line ``e·u = f`` with ‖u‖ = V (``_line_circle``)."""
    radius = ctx[7]
    ee = e0 * e0 + e1 * e1
    t = f / ee
    half = math.sqrt(radius * radius - f * f / ee)
    se = math.sqrt(ee)
    p0 = -e1 / se
    p1 = e0 / se
    if sign > 0.0:
        _hp_cand(t * e0 + half * p0, t * e1 + half * p1, ctx)
    else:
        _hp_cand(t * e0 - half * p0, t * e1 - half * p1, ctx)


@_jit
def _solve3(
    a00: float,
    a01: float,
    a10: float,
    a11: float,
    a20: float,
    a21: float,
    b0: float,
    b1: float,
    b2: float,
) -> tuple[bool, float, float]:
    """The system ``[aᵢ 1]·(u, δ) = bᵢ`` (i = 0..2) by LU with partial pivoting:
    (|det| > 1e-12, u0, u1)."""
    m00, m01, m02, c0 = a00, a01, 1.0, b0
    m10, m11, m12, c1 = a10, a11, 1.0, b1
    m20, m21, m22, c2 = a20, a21, 1.0, b2
    sign = 1.0
    # column 0
    if abs(m10) > abs(m00) and abs(m10) >= abs(m20):
        m00, m01, m02, c0, m10, m11, m12, c1 = m10, m11, m12, c1, m00, m01, m02, c0
        sign = -sign
    elif abs(m20) > abs(m00) and abs(m20) > abs(m10):
        m00, m01, m02, c0, m20, m21, m22, c2 = m20, m21, m22, c2, m00, m01, m02, c0
        sign = -sign
    if m00 == 0.0:
        return False, 0.0, 0.0
    inv = 1.0 / m00
    l1 = m10 * inv
    l2 = m20 * inv
    m11 -= l1 * m01
    m12 -= l1 * m02
    c1 -= l1 * c0
    m21 -= l2 * m01
    m22 -= l2 * m02
    c2 -= l2 * c0
    # column 1
    if abs(m21) > abs(m11):
        m11, m12, c1, m21, m22, c2 = m21, m22, c2, m11, m12, c1
        sign = -sign
    if m11 == 0.0:
        return False, 0.0, 0.0
    l2 = m21 / m11
    m22 -= l2 * m12
    c2 -= l2 * c1
    det = sign * m00 * m11 * m22
    if not abs(det) > 1e-12:
        return False, 0.0, 0.0
    x2 = c2 / m22
    x1 = (c1 - m12 * x2) / m11
    x0 = (c0 - m01 * x1 - m02 * x2) / m00
    return True, x0, x1


@_jit
def _hp_enum(
    r0: float,
    r1: float,
    A: FloatArray,
    b: FloatArray,
    W: IntArray,
    nw: int,
    rho: float,
    vmax: float,
    has_vmax: bool,
    use_slack: bool,
    tol: float,
    best: FloatArray,
) -> None:
    """The reference enumeration (``_halfplanes_enumerate``) over the rows W, same order."""
    best[0] = _INF
    best[3] = 0.0
    ctx = (r0, r1, A, b, W, nw, rho, vmax, has_vmax, use_slack, tol, best)
    _hp_cand(r0, r1, ctx)
    for t in range(nw):  # projections on each line
        i = W[t]
        s = (b[i] - (A[i, 0] * r0 + A[i, 1] * r1)) / (A[i, 0] * A[i, 0] + A[i, 1] * A[i, 1])
        _hp_cand(r0 + s * A[i, 0], r1 + s * A[i, 1], ctx)
    for t in range(nw):  # vertices of two lines
        i = W[t]
        for t2 in range(t + 1, nw):
            j = W[t2]
            det = A[i, 0] * A[j, 1] - A[i, 1] * A[j, 0]
            v1 = (b[i] * A[j, 1] - b[j] * A[i, 1]) / det
            v2 = (A[i, 0] * b[j] - A[j, 0] * b[i]) / det
            _hp_cand(v1, v2, ctx)
    if has_vmax:  # a line and the circle
        for sign in (1.0, -1.0):
            for t in range(nw):
                i = W[t]
                _hp_line_circle(A[i, 0], A[i, 1], b[i], sign, ctx)
    if use_slack:
        for t in range(nw):  # one row with slack: u = r + ρaᵢ
            i = W[t]
            _hp_cand(r0 + rho * A[i, 0], r1 + rho * A[i, 1], ctx)
        for t in range(nw):  # two rows with slack: r + ρaᵢ projected on their equal line
            i = W[t]
            w0 = r0 + rho * A[i, 0]
            w1 = r1 + rho * A[i, 1]
            for t2 in range(t + 1, nw):
                j = W[t2]
                e0 = A[i, 0] - A[j, 0]
                e1 = A[i, 1] - A[j, 1]
                s = (b[i] - b[j] - (e0 * w0 + e1 * w1)) / (e0 * e0 + e1 * e1)
                _hp_cand(w0 + s * e0, w1 + s * e1, ctx)
        for t in range(nw):  # three rows with slack
            i = W[t]
            for t2 in range(t + 1, nw):
                j = W[t2]
                for t3 in range(t2 + 1, nw):
                    m = W[t3]
                    ok, x0, x1 = _solve3(
                        A[i, 0], A[i, 1], A[j, 0], A[j, 1], A[m, 0], A[m, 1], b[i], b[j], b[m]
                    )
                    if ok:
                        _hp_cand(x0, x1, ctx)
        if has_vmax:
            for t in range(nw):  # r + ρaᵢ scaled onto the circle
                i = W[t]
                w0 = r0 + rho * A[i, 0]
                w1 = r1 + rho * A[i, 1]
                k = vmax / math.hypot(w0, w1)
                _hp_cand(w0 * k, w1 * k, ctx)
            for sign in (1.0, -1.0):  # an equal line of two rows and the circle
                for t in range(nw):
                    i = W[t]
                    for t2 in range(t + 1, nw):
                        j = W[t2]
                        _hp_line_circle(
                            A[i, 0] - A[j, 0], A[i, 1] - A[j, 1], b[i] - b[j], sign, ctx
                        )
    if has_vmax:
        nr = _pyhypot(r0, r1)
        if nr > 0.0:
            _hp_cand(r0 * (vmax / nr), r1 * (vmax / nr), ctx)


@_jit
def _hp_cut(
    r0: float,
    r1: float,
    A: FloatArray,
    b: FloatArray,
    k: int,
    rho: float,
    vmax: float,
    has_vmax: bool,
    use_slack: bool,
    tol: float,
    W: IntArray,
    inw: IntArray,
    nw: int,
    best: FloatArray,
) -> tuple[bool, int, float]:
    """Grow W until W's optimum violates no other row: (found, |W|, max violation)."""
    while True:
        _hp_enum(r0, r1, A, b, W, nw, rho, vmax, has_vmax, use_slack, tol, best)
        if best[3] == 0.0:
            return False, nw, _NAN
        u0 = best[1]
        u1 = best[2]
        vfull = -_INF
        arg = -1
        for i in range(k):
            v = b[i] - (u0 * A[i, 0] + u1 * A[i, 1])
            if v > vfull:
                vfull = v
                arg = i
        lim = (best[4] if best[4] > 0.0 else 0.0) if use_slack else tol
        if not vfull > lim or arg < 0 or inw[arg] != 0 or nw >= k:
            return True, nw, vfull
        # insert arg, keeping W sorted (the reference's candidate order)
        t = nw
        while t > 0 and W[t - 1] > arg:
            W[t] = W[t - 1]
            t -= 1
        W[t] = arg
        inw[arg] = 1
        nw += 1


@_jit
def _nnls(NN: FloatArray, nc: int, g0: float, g1: float) -> tuple[float, bool]:
    """Lawson–Hanson NNLS for the 2 × nc matrix in NN[0:2]: x ≥ 0 into NN[2]; (‖Mx − g‖, ok)."""
    x = NN[2]
    z = NN[3]
    state = NN[4]  # 0 zero set, 1 passive, 2 dependent on the passive set (excluded)
    scale = 0.0
    for j in range(nc):
        x[j] = 0.0
        state[j] = 0.0
        scale = _pmax(scale, abs(NN[0, j]) + abs(NN[1, j]))
    tolw = 1e-14 * scale * (abs(g0) + abs(g1) + 1e-300)
    it = 0
    while True:
        rx = g0
        ry = g1
        for j in range(nc):
            rx -= NN[0, j] * x[j]
            ry -= NN[1, j] * x[j]
        jmax = -1
        wmax = tolw
        for j in range(nc):
            if state[j] == 0.0:
                w = NN[0, j] * rx + NN[1, j] * ry
                if w > wmax:
                    wmax = w
                    jmax = j
        if jmax < 0:
            break
        state[jmax] = 1.0
        while True:
            it += 1
            if it > 3 * nc + 3:
                return _NAN, False
            p0 = -1
            p1 = -1
            npass = 0
            for j in range(nc):
                if state[j] == 1.0:
                    if npass == 0:
                        p0 = j
                    else:
                        p1 = j
                    npass += 1
            if npass > 2:
                return _NAN, False
            for j in range(nc):
                z[j] = 0.0
            if npass == 1:
                aa = NN[0, p0] * NN[0, p0] + NN[1, p0] * NN[1, p0]
                z[p0] = (NN[0, p0] * g0 + NN[1, p0] * g1) / aa
            else:
                det = NN[0, p0] * NN[1, p1] - NN[0, p1] * NN[1, p0]
                na = abs(NN[0, p0]) + abs(NN[1, p0])
                nb = abs(NN[0, p1]) + abs(NN[1, p1])
                if abs(det) <= 1e-13 * na * nb:
                    state[jmax] = 2.0  # parallel to the passive column: never again
                    break
                z[p0] = (g0 * NN[1, p1] - g1 * NN[0, p1]) / det
                z[p1] = (NN[0, p0] * g1 - NN[1, p0] * g0) / det
            allpos = True
            for j in range(nc):
                if state[j] == 1.0 and not z[j] > 0.0:
                    allpos = False
            if allpos:
                for j in range(nc):
                    x[j] = z[j]
                break
            alpha = _INF
            for j in range(nc):
                if state[j] == 1.0 and not z[j] > 0.0:
                    alpha = _pmin(alpha, x[j] / (x[j] - z[j]))
            for j in range(nc):
                if state[j] == 1.0:
                    x[j] = x[j] + alpha * (z[j] - x[j])
                    if x[j] <= 0.0:
                        x[j] = 0.0
                        state[j] = 0.0
    rx = g0
    ry = g1
    for j in range(nc):
        rx -= NN[0, j] * x[j]
        ry -= NN[1, j] * x[j]
    return math.sqrt(rx * rx + ry * ry), True


@_jit
def _penalty_exact(
    r0: float,
    r1: float,
    u0: float,
    u1: float,
    A: FloatArray,
    b: FloatArray,
    k: int,
    rho: float,
    vmax: float,
    has_vmax: bool,
    NN: FloatArray,
) -> int:
    """1 if the hard optimum u is the slack problem's optimum (KKT multipliers sum ≤ ρ),
    0 if not, -1 if the multipliers were not found (rcbf._penalty_exact)."""
    scale = 0.0
    for i in range(k):
        scale = _pmax(scale, abs(b[i]))
    scale = 1.0 + scale
    nact = 0
    for i in range(k):
        if (A[i, 0] * u0 + A[i, 1] * u1) - b[i] <= 1e-9 * scale:
            NN[0, nact] = A[i, 0]
            NN[1, nact] = A[i, 1]
            nact += 1
    nc = nact
    if has_vmax and _pyhypot(u0, u1) >= vmax * (1.0 - 1e-9):
        NN[0, nc] = -u0
        NN[1, nc] = -u1
        nc += 1
    g0 = u0 - r0
    g1 = u1 - r1
    if nc == 0:
        return 1 if _pyhypot(g0, g1) <= 1e-9 else 0
    resid, ok = _nnls(NN, nc, g0, g1)
    if not ok:
        return -1
    lam = 0.0
    for j in range(nact):
        lam += NN[2, j]
    return 1 if (resid <= 1e-7 * (1.0 + _pyhypot(g0, g1)) and lam <= rho) else 0


@_jit
def hp_solve(
    r0: float,
    r1: float,
    A: FloatArray,
    b: FloatArray,
    k: int,
    rho: float,
    vmax: float,
    has_vmax: bool,
    use_slack: bool,
    WI: IntArray,
    NN: FloatArray,
    best: FloatArray,
) -> tuple[int, float, float, float, float]:
    """``solve_halfplanes`` on finite rows A[:k], b[:k]: (status, u0, u1, slack, residual).

    WI: int64 (2, ≥ k) workspace, NN: float64 (5, ≥ k + 1), best: float64 (5,).
    """
    W = WI[0]
    inw = WI[1]
    scale = 0.0
    for i in range(k):
        scale = _pmax(scale, abs(b[i]))
        inw[i] = 0
    tol = 1e-9 * (1.0 + scale)
    nw = 0
    if use_slack and k > 2:
        found, nw, vfull = _hp_cut(
            r0, r1, A, b, k, rho, vmax, has_vmax, False, tol, W, inw, nw, best
        )
        if found:
            u0 = best[1]
            u1 = best[2]
            pe = _penalty_exact(r0, r1, u0, u1, A, b, k, rho, vmax, has_vmax, NN)
            if pe < 0:
                return ST.SOLVER_ERROR, 0.0, 0.0, 0.0, _NAN
            if pe == 1:
                st = ST.OK if (u0 == r0 and u1 == r1) else ST.ACTIVE
                return st, u0, u1, 0.0, -vfull
    found, nw, vfull = _hp_cut(
        r0, r1, A, b, k, rho, vmax, has_vmax, use_slack, tol, W, inw, nw, best
    )
    if not found:
        if use_slack:
            return ST.SOLVER_ERROR, 0.0, 0.0, 0.0, _NAN
        return ST.INFEASIBLE, 0.0, 0.0, 0.0, _NAN
    u0 = best[1]
    u1 = best[2]
    dl = (vfull if vfull > 0.0 else 0.0) if use_slack else 0.0
    res = -vfull if k > 0 else _INF
    if dl > 1e-9:
        st = ST.RELAXED
    elif u0 == r0 and u1 == r1:
        st = ST.OK
    else:
        st = ST.ACTIVE
    return st, u0, u1, dl, res


# ---------------------------------------------------------------------------
# The braking check (variants.gate; braking.clearance_m, braking.motion_path)


@_jit
def _switch_margin(
    v: float, dt: float, tau: float, amax: float, has_amax: bool, delay: float, age: float
) -> float:
    """``braking.switch_margin_m`` (docs/robust_constraint.md § 5c, Lemma 6)."""
    v = _pmax(0.0, v)
    delay = _pmax(0.0, delay)
    age = _pmax(0.0, age)
    tau = _pmax(0.0, tau)
    if tau == 0.0 and not has_amax:
        return 2.0 * v * delay
    a_v = amax if has_amax else _INF
    if tau > 0.0:
        a_v = _pmin(a_v, 2.0 * v / tau)
    span = dt + tau
    if has_amax:
        span += v / amax
    e_age = _pmin(2.0 * v, a_v * age)
    e_delay = _pmin(2.0 * v, 2.0 * a_v * delay)
    return (e_age + e_delay) * span + _pmin(2.0 * v * delay, a_v * delay * delay)


@_jit
def _drift(w0: float, dt: float, tau: float, amax: float, has_amax: bool) -> float:
    """``braking.inertia_drift_m``."""
    w = _pmax(0.0, w0)
    if w == 0.0 or dt <= 0.0:
        return 0.0
    if tau <= 0.0:
        if not has_amax:
            return 0.0
        t = _pmin(dt, w / amax)
        return w * t - 0.5 * amax * t * t
    if not has_amax or w <= amax * tau:
        return -w * tau * math.expm1(-dt / tau)
    t1 = (w - amax * tau) / amax
    if dt <= t1:
        return w * dt - 0.5 * amax * dt * dt
    lin = w * t1 - 0.5 * amax * t1 * t1
    return lin - amax * tau * tau * math.expm1(-(dt - t1) / tau)


@_jit
def _gap(w0: float, t: float, tau: float, amax: float, has_amax: bool) -> float:
    """``braking._gap``."""
    if w0 <= 0.0:
        return 0.0
    if tau <= 0.0:
        return 0.0 if not has_amax else _pmax(0.0, w0 - amax * t)
    if not has_amax or w0 <= amax * tau:
        return w0 * math.exp(-t / tau)
    t1 = (w0 - amax * tau) / amax
    if t <= t1:
        return w0 - amax * t
    return amax * tau * math.exp(-(t - t1) / tau)


@_jit_inline
def _path(
    ux: float,
    uy: float,
    vx: float,
    vy: float,
    dt: float,
    tau: float,
    amax: float,
    has_amax: bool,
    spacing: float,
) -> tuple[
    float, float, float, float, int, float, float, float, float, float, int, float, float,
    float, float,
]:  # fmt: skip
    """The path of u held for dt from v_now = (vx, vy), then braked (``braking.motion_path``):
    (w0, the gap's direction ex, ey, the held part's top speed, its samples n1 and their
    time step, the speed s1 at dt, the braking length, σ, the path's length, the braking
    part's samples n2 (0: none), the held part's end hx, hy, the braking direction)."""
    gx = vx - ux
    gy = vy - uy
    w0 = _pyhypot(gx, gy)
    vmax = _pmax(_pyhypot(vx, vy), _pyhypot(ux, uy))
    n1 = max(1, math.ceil(vmax * dt / spacing))
    step_h = dt / n1
    if w0 > 0.0:
        ex = gx / w0
        ey = gy / w0
    else:
        ex = 0.0
        ey = 0.0
    w1 = _gap(w0, dt, tau, amax, has_amax)
    v1x = ux + ex * w1
    v1y = uy + ey * w1
    s1 = _pyhypot(v1x, v1y)
    brake = _drift(s1, _INF, tau, amax, has_amax)
    sigma = vmax * dt / n1
    length = vmax * dt + brake
    n2 = 0
    hx = 0.0
    hy = 0.0
    dirx = 0.0
    diry = 0.0
    if not (brake <= 0.0 or s1 == 0.0):
        n2 = max(1, math.ceil(brake / spacing))
        sigma = _pmax(sigma, brake / n2)
        e_end = _drift(w0, dt, tau, amax, has_amax)
        hx = ux * dt + ex * e_end
        hy = uy * dt + ey * e_end
        dirx = v1x / s1
        diry = v1y / s1
    return w0, ex, ey, vmax, n1, step_h, s1, brake, sigma, length, n2, hx, hy, dirx, diry


@_jit
def _clearance(
    tb: Any,
    lip: float,
    fmargin: float,
    x: float,
    y: float,
    ux: float,
    uy: float,
    vx: float,
    vy: float,
    eps: float,
    gamma: float,
    dt: float,
    tau: float,
    amax: float,
    has_amax: bool,
    spacing: float,
    allow_rel: float,
    allow_abs: float,
    mode: int,
    best_d: float,
    d_start: float,
    G: FloatArray,
    ng: int,
) -> tuple[bool, bool, float, bool]:
    """The check of u (``clearance_m``): (accepted, d_min known, d_min, path sampled).

    mode 0: the exact d_min of a refused u is needed; 1: only accepted or not;
    2: a refused u matters only if its d_min > best_d + 1e-9. ``d_start``: the
    field at x̂ (the first sample of every path), NaN if not known yet. ``G[:ng]``: the
    sources' gate rows (:func:`_gate_obstacle_rows`), the field at a path sample p being
    the smaller of the map's and ``min_j (b_j − s_j·ℓ + g_j·p)``.
    """
    meta, offs, cells, codes, segs, ptr, idx = tb
    w0, ex, ey, vmax, n1, step_h, _, brake, sigma, length, n2, hx, hy, dirx, diry = _path(
        ux, uy, vx, vy, dt, tau, amax, has_amax, spacing
    )
    step_b = brake / n2 if n2 > 0 else 0.0
    if not (vmax * dt / spacing <= _MAX_SAMPLES and brake / spacing <= _MAX_SAMPLES):
        return False, False, _NAN, False
    req = gamma + eps + fmargin + (0.5 * sigma + allow_rel * length + allow_abs)
    na = _gate_active(G, ng, length, req)
    if na > 0:
        d_start = _pmin(d_start, _gate_at(G, na, 0.0, 0.0)) if d_start == d_start else d_start
    sig_eff = sigma * (1.0 + 1e-9) + 1e-15  # ≥ the arc between consecutive samples
    total = n1 + 1 + n2
    run_min = _INF
    failed = False
    # Order: the start (x̂ itself, the same for every candidate), the end, then backwards:
    # a path heading into an obstacle has its least distance near the end, and samples
    # farther back are then proved clear (or not the least) from fewer queries.
    d_first = d_start
    j = 0
    while True:
        if j == 0 and d_start == d_start:
            d = d_start
        else:
            if j <= n1:
                t = j * step_h if j < n1 else dt
                e = _drift(w0, t, tau, amax, has_amax)
                px = ux * t + ex * e
                py = uy * t + ey * e
            else:
                s = (j - n1) * step_b if j < total - 1 else brake
                px = hx + dirx * s
                py = hy + diry * s
            d = _query(meta, offs, cells, codes, segs, ptr, idx, x + px, y + py)[0]
            if na > 0:
                d = _pmin(d, _gate_at(G, na, px, py))
        if d != d or d == -_INF:
            return False, True, -_INF, True
        if j == 0:
            d_first = d
        if d < run_min:
            run_min = d
        if d < req:
            failed = True
            if mode == 1 or (mode == 2 and run_min <= best_d + 1e-9):
                return False, False, run_min, True
        floor = run_min if failed else req  # what the samples not queried must be shown above
        if d == _INF:
            break  # no obstacle anywhere: the empty field and no source row within reach
        if j == 0:
            j = total - 1
        else:
            rad = d - floor - lip - _SKIP_TOL_M
            # samples strictly within rad of this one are ≥ floor; then the next one
            j -= math.ceil(rad / sig_eff) if rad > 0.0 else 1
        if j < 1 or j * sig_eff < d_first - floor - lip - _SKIP_TOL_M:
            break  # the rest lie within reach of the start
    return not failed, True, run_min, True


@_jit
def gate(
    tb: Any,
    lip: float,
    fmargin: float,
    x: float,
    y: float,
    u0: float,
    u1: float,
    eps: float,
    gamma: float,
    vn0: float,
    vn1: float,
    dt: float,
    tau: float,
    amax: float,
    has_amax: bool,
    cert_before: bool,
    scales: FloatArray,
    spacing: float,
    allow_rel: float,
    allow_abs: float,
    d_start: float,
    G: FloatArray,
    ng: int,
    nb: FloatArray,
    nb_at: int,
    nb_n: int,
    rself: float,
    nb_nc: bool,
) -> tuple[float, float, float, bool]:
    """``variants.gate``: (u0, u1, scale, certified); scale −1 if a path is too long to sample.

    ``d_start``: the field at x̂ (the first sample of every path); ``G[:ng]`` the sources'
    gate rows (:func:`_clearance`). ``nb_n`` neighbour rows at ``nb_at`` of ``nb`` (``rself``
    this robot's radius): a candidate whose path does not clear them
    (:func:`neighbours_clear`) is neither applied nor kept as the fallback; with a
    non-cooperative neighbour near (``nb_nc``) nothing is certified (docs/robust_constraint.md
    §10: no filter can keep a braking robot from one that drives at it).
    """
    have_best = False
    best_d = 0.0
    best_c0 = 0.0
    best_c1 = 0.0
    best_s = 0.0
    ns = scales.shape[0]
    for q in range(ns + 1):
        s = scales[q] if q < ns else 0.0
        c0 = s * u0
        c1 = s * u1
        if 0.0 < s < 1.0 and _pyhypot(c0, c1) < 1e-6:
            continue
        if nb_n > 0 and not neighbours_clear(
            nb, nb_at, nb_n, x, y, c0, c1, vn0, vn1, eps, rself, dt, tau, amax, has_amax,
            spacing, allow_rel, allow_abs,
        ):  # fmt: skip
            continue
        mode = 1 if cert_before else (2 if have_best else 0)
        acc, known, d_min, sampled = _clearance(
            tb,
            lip,
            fmargin,
            x,
            y,
            c0,
            c1,
            vn0,
            vn1,
            eps,
            gamma,
            dt,
            tau,
            amax,
            has_amax,
            spacing,
            allow_rel,
            allow_abs,
            mode,
            best_d,
            d_start,
            G,
            ng,
        )
        if not sampled:
            return 0.0, 0.0, -1.0, False
        if acc:
            return c0, c1, s, not nb_nc
        if known and (not have_best or d_min > best_d + 1e-9):
            have_best = True
            best_d = d_min
            best_c0 = c0
            best_c1 = c1
            best_s = s
    if cert_before:
        return 0.0, 0.0, 0.0, not nb_nc
    return best_c0, best_c1, best_s, False


# ---------------------------------------------------------------------------
# The footprint and the obstacle sources (docs/robust_constraint.md § 11)


@_jit
def _fp_count(inp: FloatArray) -> int:
    """How many footprint samples the map is read at (1: x̂ itself)."""
    return int(inp[IN.footprint_point_count])


@_jit
def _fp_sample(
    inp: FloatArray, i: int, x: float, y: float, yaw: float
) -> tuple[float, float, float]:
    """Footprint sample i at the estimate, map frame, and its distance from the origin (m)."""
    at = int(inp[IN.footprint_point_at]) + 2 * i
    bx = inp[at]
    by = inp[at + 1]
    c = math.cos(yaw)
    s = math.sin(yaw)
    return x + c * bx - s * by, y + s * bx + c * by, math.sqrt(bx * bx + by * by)


@_jit
def _fp_turn(cfg: FloatArray, age: float) -> float:
    """How far the footprint may be turned from the estimate's yaw (rad): the yaw error and
    the yaw rate over the pose's age (latency_aware) and the hold (sampled_data)."""
    t = 0.0
    if cfg[C.latency_aware] != 0.0:
        t += _pmax(0.0, age)
    if cfg[C.sampled_data] != 0.0:
        t += cfg[C.period_s] + cfg[C.command_jitter_s]
    return _pmin(math.pi, cfg[C.yaw_epsilon_rad] + cfg[C.yaw_rate_max_rps] * t)


@_jit
def _fp_query(
    tb: Any, inp: FloatArray, x: float, y: float, yaw: float, F: FloatArray, last: int
) -> None:
    """The map field at the footprint: into ``F[2:5, last]`` the smallest distance over the
    samples and its gradient (the first of equals); x̂ itself for one sample."""
    n = _fp_count(inp)
    if n <= 1:
        F[0, last] = x
        F[1, last] = y
        query_rows(tb, F, last, last + 1)
        return
    d = _INF
    gx = 0.0
    gy = 0.0
    for i in range(n):
        cx, cy, _ = _fp_sample(inp, i, x, y, yaw)
        F[0, last] = cx
        F[1, last] = cy
        query_rows(tb, F, last, last + 1)
        if i == 0 or F[2, last] < d or F[2, last] != F[2, last]:
            d = F[2, last]
            gx = F[3, last]
            gy = F[4, last]
            if d != d:
                break
    F[2, last] = d
    F[3, last] = gx
    F[4, last] = gy


@_jit
def _obstacle_terms(
    cfg: FloatArray, inp: FloatArray, j: int, hold: float
) -> tuple[float, float, float, float, float]:
    """Obstacle row j's (D, cx, cy, δ, Θ): its footprint distance (m), sector direction
    (robot frame), the distance allowance δ = σ + V·t + arm·ω·t (t its age plus ``hold``, m)
    and the angle Θ its direction may be off by (rad: the normal's change, the yaw error and
    turn of :func:`_fp_turn`, the sector's half-width); Θ = π when the direction is unknown:
    the reading may be touching the footprint, on any side (contact)."""
    at = int(inp[IN.obstacle_at]) + 5 * j
    dist = inp[at]
    t = _pmax(0.0, inp[at + 4]) + hold
    spin = cfg[C.yaw_rate_max_rps]
    arm = cfg[C.footprint_arm_m]
    delta = inp[at + 3] + cfg[C.v_max_mps] * t + arm * spin * t
    ddir = delta + (_pmax(dist, 0.0) + arm) * spin * t
    psi = math.asin(ddir / dist) if 0.0 < ddir < dist else (0.0 if ddir <= 0.0 < dist else math.pi)
    # the estimate's yaw error, and its turn over the pose's age and the hold (§ 11.4)
    turn = _fp_turn(cfg, inp[IN.pose_age_s])
    th = _pmin(math.pi, psi + turn + cfg[C.sector_half_rad])
    return dist, inp[at + 1], inp[at + 2], delta, th


@_jit
def _obstacle_rows(
    cfg: FloatArray,
    inp: FloatArray,
    yaw: float,
    gam: float,
    mu: float,
    RA: FloatArray,
    RB: FloatArray,
    k: int,
) -> tuple[int, bool, float]:
    """The sources' rows appended at row k: per sector ``m̂·u ≥ −a(D − δ − γ_f) + 2 sin(Θ/2)·V
    + ω·arm + μ``, m̂ = −R(ψ̂)c its direction away from the reading, map frame (§ 11).
    Returns (rows, contact: a reading within its error of the footprint — its direction
    unknown —, the smallest D − δ − γ)."""
    hold = cfg[C.period_s] + cfg[C.command_jitter_s] if cfg[C.sampled_data] != 0.0 else 0.0
    c = math.cos(yaw)
    s = math.sin(yaw)
    vb = cfg[C.v_max_mps]
    a = cfg[C.alpha_per_s]
    spin = cfg[C.yaw_rate_max_rps] * cfg[C.footprint_arm_m]
    contact = False
    hmin = _INF
    for j in range(int(inp[IN.obstacle_count])):
        dist, cx, cy, delta, th = _obstacle_terms(cfg, inp, j, hold)
        clear = dist - delta
        if th >= math.pi:
            contact = True  # within its error of the footprint: the direction is unknown
        hmin = _pmin(hmin, clear - cfg[C.gamma_m])
        RA[k, 0] = -(c * cx - s * cy)
        RA[k, 1] = -(s * cx + c * cy)
        RB[k] = -a * (clear - gam) + 2.0 * math.sin(0.5 * th) * vb + spin + mu
        k += 1
    return k, contact, hmin


@_jit
def _obstacles_implied(RA: FloatArray, RB: FloatArray, k0: int, k: int, vmax: float) -> bool:
    """Whether every row in [k0, k) is implied by ‖u‖ ≤ V (``_prune`` drops it)."""
    for i in range(k0, k):  # noqa: SIM110 (numba: a loop, not a generator)
        if not RB[i] <= -vmax * _pyhypot(RA[i, 0], RA[i, 1]):
            return False
    return True


@_jit
def _gate_obstacle_rows(
    cfg: FloatArray, inp: FloatArray, yaw: float, offset: float, G: FloatArray
) -> int:
    """The sources' rows of the braking check into ``G``: per sector (g, b, s) with the
    reading's footprint clearance after a displacement p (map frame) at least
    ``b − s·ℓ + g·p − offset`` for |p| ≤ ℓ (g = m̂, b = D − δ + offset, s = 2 sin(Θ/2));
    ``offset`` = ε + m_f + the gate's γ extra, so that one requirement serves both fields."""
    c = math.cos(yaw)
    s = math.sin(yaw)
    n = int(inp[IN.obstacle_count])
    for j in range(n):
        dist, cx, cy, delta, th = _obstacle_terms(cfg, inp, j, 0.0)
        G[j, 0] = -(c * cx - s * cy)
        G[j, 1] = -(s * cx + c * cy)
        G[j, 2] = dist - delta + offset
        G[j, 3] = 2.0 * math.sin(0.5 * th)
    return n


@_jit
def _gate_active(G: FloatArray, ng: int, length: float, req: float) -> int:
    """The rows that may fall below ``req`` on a path of length ℓ, compacted into
    ``G[:, 4:7]`` as (g, b − s·ℓ); their count."""
    na = 0
    for j in range(ng):
        b = G[j, 2] - G[j, 3] * length
        if b - length <= req:
            G[na, 4] = G[j, 0]
            G[na, 5] = G[j, 1]
            G[na, 6] = b
            na += 1
    return na


@_jit
def _gate_at(G: FloatArray, na: int, px: float, py: float) -> float:
    """The sources' bound at the displacement (px, py): ``min_j b_j + g_j·p``."""
    d = _INF
    for t in range(na):
        d = _pmin(d, G[t, 6] + G[t, 4] * px + G[t, 5] * py)
    return d


@_jit
def _beta_first_pass(
    r0: float,
    r1: float,
    d0: float,
    g0x: float,
    g0y: float,
    cfg: FloatArray,
    inp: FloatArray,
    yaw: float,
    eps: float,
    spin: float,
    beta: float,
    fpg: float,
    RA: FloatArray,
    RB: FloatArray,
    PA: FloatArray,
    PB: FloatArray,
    WI: IntArray,
    NN: FloatArray,
    best: FloatArray,
    k0: int,
) -> tuple[int, float, float, float, float, float, float]:
    """The first pass of beta / local_beta: the paper's closed form, unless a neighbour
    constrains the step (``k0`` > 0: its rows in ``RA[:k0]``) or a source's row is not
    implied by ‖u‖ ≤ V; then its polygonal form (``_beta_rows``) with the neighbours' and
    the sources' rows, solved as half-planes. No map (d = +inf): u_ref within V, or those
    rows alone. (status, u0, u1, slack, h, multiplier, residual); ``spin`` (m/s) joins ε as
    ``spin/a``."""
    alpha = cfg[C.alpha_per_s]
    vmax = cfg[C.v_max_mps]
    gam = cfg[C.gamma_in] + fpg
    h = d0 - cfg[C.field_margin_m] - gam
    nob = int(inp[IN.obstacle_count])
    kb = int(cfg[C.norm_sides]) if d0 != _INF else 0
    if nob > 0 or k0 > 0:
        start = k0 + kb  # the neighbours' rows, beta's, then the sources'
        k = start
        if nob > 0:
            k, _, _ = _obstacle_rows(cfg, inp, yaw, cfg[C.gamma_in], 0.0, RA, RB, start)
        if k0 > 0 or not _obstacles_implied(RA, RB, start, k, vmax):
            if kb > 0:
                c = alpha * (eps - h) + spin
                _beta_rows(g0x, g0y, beta, c, kb, RA, RB, k0)
            st, u0, u1, slack, res = _solve_rows(k, r0, r1, cfg, RA, RB, PA, PB, WI, NN, best)
            return st, u0, u1, slack, h, 0.0, res
    if d0 == _INF:
        n0 = _pyhypot(r0, r1)
        scale = vmax / n0 if (vmax == vmax and n0 > vmax) else 1.0
        return ST.OK, r0 * scale, r1 * scale, 0.0, h, 0.0, _INF  # as solve_exact: OK, in V
    return solve_exact(
        r0, r1, d0, g0x, g0y, alpha, cfg[C.field_margin_m], gam, eps + spin / alpha, beta,
        _INF if math.isnan(vmax) else vmax, cfg[C.slack_weight],
    )  # fmt: skip


# Neighbours: the other robots' announcements (docs/robust_constraint.md §10)


@_jit
def neighbour_ball_m(
    eps_self: float, v_self: float, age_self: float, hold: float, nb: FloatArray, o: int
) -> float:
    """ρ: the ball of the true relative position x_i − x_j about x̂_i − x̂_j over the held
    period (m): both robots' ε, what each may have moved since its pose (V × age) and
    what both may move while the command is held (V × H each); ``o``: the row's offset."""
    rho: float = (
        eps_self
        + v_self * (_pmax(0.0, age_self) + hold)
        + nb[o + NB.epsilon_m]
        + nb[o + NB.v_max_mps] * (_pmax(0.0, nb[o + NB.age_s]) + hold)
    )
    return rho


@_jit
def neighbour_rows(
    nb: FloatArray,
    at: int,
    n: int,
    x: float,
    y: float,
    age_self: float,
    cfg: FloatArray,
    gamma_extra: float,
    margin: float,
    RA: FloatArray,
    RB: FloatArray,
    k: int,
) -> tuple[int, int, bool]:
    """The pair constraint of each neighbour j as half-planes appended at row k:
    ``n(p)·u ≥ −s·a(‖p‖ − r_i − r_j − gamma_extra) + μ`` for every relative position p in
    the ball of radius ρ (:func:`neighbour_ball_m`) about x̂_i − x̂_j — Lemma 2's vertex cone
    with the vertex x̂_j. A cooperative j takes its part: s = ``neighbour_share``, μ =
    s·``margin``; against a non-cooperative one s = 1 and μ = ``margin`` + V_j (it may move
    at V_j towards the robot). Returns (rows, neighbours with a row not implied by
    ‖u‖ ≤ V, whether a non-cooperative one is among them)."""
    a = cfg[C.alpha_per_s]
    vself = cfg[C.v_max_mps]
    hold = cfg[C.period_s] + cfg[C.command_jitter_s]
    rself = _own_radius(cfg)
    share = cfg[C.neighbour_share]
    arcs = int(cfg[C.arcs])
    active = 0
    nc_active = False
    for j in range(n):
        o = at + j * NB_W  # row j
        rho = neighbour_ball_m(cfg[C.epsilon_m], vself, age_self, hold, nb, o)
        gam = rself + nb[o + NB.radius_m] + gamma_extra
        if nb[o + NB.cooperative] != 0.0:
            aa = share * a
            mu = share * margin
        else:
            aa = a
            mu = margin + nb[o + NB.v_max_mps]
        k0 = k
        k = _cone_rows(nb[o + NB.x_m], nb[o + NB.y_m], x, y, rho, aa, gam, mu, arcs, RA, RB, k)
        for i in range(k0, k):
            if RB[i] > -vself * _pyhypot(RA[i, 0], RA[i, 1]):
                active += 1
                if nb[o + NB.cooperative] == 0.0:
                    nc_active = True
                break
    return k, active, nc_active


@_jit
def _own_radius(cfg: FloatArray) -> float:
    """This robot's radius against the other robots (m): ``radius_m``, else γ plus its
    footprint's circumscribed radius (0 for the paper's point; ``FilterConfig.radius``)."""
    r: float = cfg[C.radius_m]
    if math.isnan(r):
        r = cfg[C.gamma_m] + cfg[C.footprint_gate_gamma_m]
    return r


@_jit
def side_preference(
    r0: float,
    r1: float,
    x: float,
    y: float,
    nb: FloatArray,
    at: int,
    n: int,
    cfg: FloatArray,
    age_self: float,
) -> tuple[float, float]:
    """u_ref turned to the right (clockwise) until it passes every near neighbour on its
    right: a neighbour j closer than ``side_distance_m`` (the gap to its danger disc, of
    radius D_j = r_i + r_j + ρ_j + ``side_pad_m``) whose disc u_ref heads into (its
    direction within φ_j = asin(D_j / dist) of the bearing) asks for the turn that puts
    u_ref on the disc's right tangent; the largest turn is taken, at most
    ``side_preference_rad``. Every robot turns the same way, so a head-on pair passes and a
    crowd circles. The reference only: the constraint is the same."""
    theta = cfg[C.side_preference_rad]
    reach = cfg[C.side_distance_m]
    speed = _pyhypot(r0, r1)
    if theta <= 0.0 or speed <= 0.0:
        return r0, r1
    rself = _own_radius(cfg)
    vself = cfg[C.v_max_mps]
    hold = cfg[C.period_s] + cfg[C.command_jitter_s]
    heading = math.atan2(r1, r0)
    turn = 0.0
    for j in range(n):
        o = at + j * NB_W  # row j
        dx = nb[o + NB.x_m] - x
        dy = nb[o + NB.y_m] - y
        dist = _pyhypot(dx, dy)
        rho = neighbour_ball_m(cfg[C.epsilon_m], vself, age_self, hold, nb, o)
        disc = rself + nb[o + NB.radius_m] + rho + cfg[C.side_pad_m]
        if dist <= 0.0 or dist - disc >= reach:
            continue
        phi = math.asin(_pmin(1.0, disc / dist))
        rel = heading - math.atan2(dy, dx)
        psi = math.atan2(math.sin(rel), math.cos(rel))  # u_ref from the bearing, CCW > 0
        if abs(psi) < phi:
            turn = _pmax(turn, psi + phi)
    turn = _pmin(turn, theta)
    if turn <= 0.0:
        return r0, r1
    cs = math.cos(turn)
    sn = math.sin(turn)
    return r0 * cs + r1 * sn, -r0 * sn + r1 * cs


@_jit
def neighbours_clear(
    nb: FloatArray,
    at: int,
    n: int,
    x: float,
    y: float,
    ux: float,
    uy: float,
    vx: float,
    vy: float,
    eps: float,
    rself: float,
    dt: float,
    tau: float,
    amax: float,
    has_amax: bool,
    spacing: float,
    allow_rel: float,
    allow_abs: float,
) -> bool:
    """The braking check's part for the neighbours (``variants`` and the oracle's
    ``_neighbours_clear``): the path of u (held for dt, then braked; the samples of
    :func:`_clearance`) keeps every point at least ``r_i + r_j + ε' + R_j + σ/2 + A`` from
    x̂_j, R_j the ball that holds j: a cooperative j's certified path from where it may be
    now (ε_j + V_j·age + path_j: it checks its own against this robot's), a
    non-cooperative one's reach while the command is held (ε_j + V_j·(age + dt))."""
    if n == 0:
        return True
    w0, ex, ey, _, n1, step_h, _, brake, sigma, length, n2, hx, hy, dirx, diry = _path(
        ux, uy, vx, vy, dt, tau, amax, has_amax, spacing
    )
    has_tail = n2 > 0
    allow = 0.5 * sigma + allow_rel * length + allow_abs
    for j in range(n):
        o = at + j * NB_W  # row j
        cx = nb[o + NB.x_m] - x
        cy = nb[o + NB.y_m] - y
        if nb[o + NB.cooperative] != 0.0:
            hold_j = nb[o + NB.v_max_mps] * _pmax(0.0, nb[o + NB.age_s]) + nb[o + NB.path_m]
        else:
            hold_j = nb[o + NB.v_max_mps] * (_pmax(0.0, nb[o + NB.age_s]) + dt)
        need = rself + nb[o + NB.radius_m] + eps + nb[o + NB.epsilon_m] + hold_j + allow
        if _pyhypot(cx, cy) - length > need:
            continue  # the whole path lies within its length of x̂
        for i in range(n1 + 1):
            t = i * step_h if i < n1 else dt
            e = _drift(w0, t, tau, amax, has_amax)
            if _pyhypot(ux * t + ex * e - cx, uy * t + ey * e - cy) < need:
                return False
        if has_tail:
            # the tail h + dir·s, s ∈ [0, brake]: its point nearest x̂_j
            sp = _pmin(brake, _pmax(0.0, (cx - hx) * dirx + (cy - hy) * diry))
            if _pyhypot(hx + dirx * sp - cx, hy + diry * sp - cy) < need:
                return False
    return True


# ---------------------------------------------------------------------------
# The step (variants.filter_step)


@_jit
def _beta_rows(
    g0x: float, g0y: float, beta: float, c: float, m: int, RA: FloatArray, RB: FloatArray, k: int
) -> int:
    """``variants._beta_rows`` appended at row k."""
    kk = beta / math.cos(math.pi / m)
    for i in range(m):
        t = 2.0 * math.pi * i / m
        RA[k, 0] = g0x - kk * math.cos(t)
        RA[k, 1] = g0y - kk * math.sin(t)
        RB[k] = c
        k += 1
    return k


@_jit
def _trust_rows(
    vn0: float, vn1: float, w: float, m: int, RA: FloatArray, RB: FloatArray, k: int
) -> int:
    """``variants._trust_rows`` appended at row k."""
    ap = w * math.cos(math.pi / m)
    for i in range(m):
        t = 2.0 * math.pi * i / m
        ex = math.cos(t)
        ey = math.sin(t)
        RA[k, 0] = -ex
        RA[k, 1] = -ey
        RB[k] = -(ex * vn0 + ey * vn1) - ap
        k += 1
    return k


@_jit
def _solve_rows(
    nrows: int,
    r0: float,
    r1: float,
    cfg: FloatArray,
    RA: FloatArray,
    RB: FloatArray,
    PA: FloatArray,
    PB: FloatArray,
    WI: IntArray,
    NN: FloatArray,
    best: FloatArray,
) -> tuple[int, float, float, float, float]:
    """``_prune`` then ``solve_halfplanes``: (status, u0, u1, slack, residual)."""
    vmax = cfg[C.v_max_mps]
    has_vmax = not math.isnan(vmax)
    k = _prune(RA, RB, nrows, vmax, has_vmax, cfg[C.same_normal], PA, PB)
    for i in range(k):
        if not (math.isfinite(PA[i, 0]) and math.isfinite(PA[i, 1]) and math.isfinite(PB[i])):
            return ST.INVALID_INPUT, 0.0, 0.0, 0.0, _NAN
    return hp_solve(r0, r1, PA, PB, k, cfg[C.slack_weight], vmax, has_vmax, True, WI, NN, best)


def workspace(n: int, extra: int = 0, neighbours: int = 0) -> tuple[FloatArray, IntArray]:
    """Buffers of the step for ``n`` ball samples, ``extra`` rows more (the obstacles') and up
    to ``neighbours`` neighbour rows (:data:`NEIGHBOUR_ROWS` half-planes each): (float64,
    int64) flat arrays; :func:`_views` reads the row capacity back from the length of the
    second."""
    n1 = n + 1
    cap = row_cap(n, extra) + NEIGHBOUR_ROWS * neighbours
    wf = np.zeros(7 * (n1 + 1) + 2 * n1 + 3 * cap + 3 * cap + 5 * (cap + 1) + 5 + 7 * cap)
    wi = np.zeros(3 * n1 + 2 * cap, dtype=np.int64)
    return wf, wi


def row_cap(n: int, extra: int = 0) -> int:
    """Most half-planes the step builds for n samples: edges, 8 per vertex, 16 + 8 more, and
    ``extra`` (the obstacle rows, and beta's polygonal rows beside them)."""
    return 9 * (n + 1) + 64 + extra


#: Most half-planes one neighbour adds (a cone of arcs + 1 rows, or 8 when the ball holds it).
NEIGHBOUR_ROWS = 8


@_jit
def _views(
    wf: FloatArray, wi: IntArray, n: int
) -> tuple[
    FloatArray,
    IntArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    IntArray,
    FloatArray,
    FloatArray,
]:
    n1 = n + 1
    cap = (wi.shape[0] - 3 * n1) // 2  # the rows' room (workspace: samples and neighbours)
    o = 0
    F = wf[o : o + 7 * (n1 + 1)].reshape((7, n1 + 1))  # the samples, then a scratch column
    o += 7 * (n1 + 1)
    V = wf[o : o + 2 * n1].reshape((n1, 2))
    o += 2 * n1
    RA = wf[o : o + 2 * cap].reshape((cap, 2))
    o += 2 * cap
    RB = wf[o : o + cap]
    o += cap
    PA = wf[o : o + 2 * cap].reshape((cap, 2))
    o += 2 * cap
    PB = wf[o : o + cap]
    o += cap
    NN = wf[o : o + 5 * (cap + 1)].reshape((5, cap + 1))
    o += 5 * (cap + 1)
    best = wf[o : o + 5]
    FI = wi[0 : 3 * n1].reshape((3, n1))
    WI = wi[3 * n1 : 3 * n1 + 2 * cap].reshape((2, cap))
    return F, FI, V, RA, RB, PA, PB, WI, NN, best


@_jit
def _gate_view(wf: FloatArray, wi: IntArray, n: int) -> FloatArray:
    """The sources' braking-check rows (cap × 7), after :func:`_views`' buffers."""
    n1 = n + 1
    cap = (wi.shape[0] - 3 * n1) // 2
    o = 7 * (n1 + 1) + 2 * n1 + 6 * cap + 5 * (cap + 1) + 5
    return wf[o : o + 7 * cap].reshape((cap, 7))


@_jit
def pruned_rows(wf: FloatArray, wi: IntArray, n: int, k: int) -> tuple[FloatArray, FloatArray]:
    """Copies of the first k pruned half-planes ``(A, b)`` in the workspace."""
    views = _views(wf, wi, n)
    PA = views[5]
    PB = views[6]
    return PA[:k].copy(), PB[:k].copy()


@_jit
def ball_rows(
    tb: Any,
    x: float,
    y: float,
    eps: float,
    cfg: FloatArray,
    ring: FloatArray,
    gamma_extra: float,
    margin: float,
    wf: FloatArray,
    wi: IntArray,
) -> tuple[int, int, int]:
    """``ball_constraints``: the pruned rows into the workspace's PA/PB; (k, edges, vertices)."""
    n = int(cfg[C.ball_samples])
    F, FI, V, RA, RB, PA, PB, _, _, _ = _views(wf, wi, n)
    m, nv = _features(tb, x, y, eps, n, ring, cfg[C.tol_g], cfg[C.tol_p_m], F, FI, V)
    gam = cfg[C.gamma_in] + cfg[C.field_margin_m] + gamma_extra
    nrows, ne = _feature_rows(
        F,
        FI,
        V,
        m,
        nv,
        x,
        y,
        eps,
        cfg[C.alpha_per_s],
        gam,
        margin,
        int(cfg[C.arcs]),
        int(cfg[C.arcs_many]),
        RA,
        RB,
    )
    vmax = cfg[C.v_max_mps]
    k = _prune(RA, RB, nrows, vmax, not math.isnan(vmax), cfg[C.same_normal], PA, PB)
    return k, ne, nv


@_jit
def local_beta(
    tb: Any,
    x: float,
    y: float,
    eps: float,
    cfg: FloatArray,
    ring: FloatArray,
    wf: FloatArray,
    wi: IntArray,
) -> float:
    """``variants.local_beta``."""
    n = int(cfg[C.ball_samples])
    views = _views(wf, wi, n)
    F = views[0]
    FI = views[1]
    V = views[2]
    m, nv = _features(tb, x, y, eps, n, ring, cfg[C.tol_g], cfg[C.tol_p_m], F, FI, V)
    return _local_beta(F, FI, V, m, nv, eps)


@_jit
def step(
    tb: Any,
    cfg: FloatArray,
    inp: FloatArray,
    ring: FloatArray,
    wf: FloatArray,
    wi: IntArray,
    out: FloatArray,
) -> None:
    """One step of a filter with options (``variants.filter_step``) into ``out``."""
    n = int(cfg[C.ball_samples])
    F, FI, V, RA, RB, PA, PB, WI, NN, best = _views(wf, wi, n)
    constraint = int(cfg[C.constraint])
    x = inp[IN.x_m]
    y = inp[IN.y_m]
    yaw = inp[IN.yaw_rad]
    # a polygon footprint: the map read at its samples (ball, local_beta: its circumscribed
    # disc at x̂, γ + r_max in footprint_map_gamma_m)
    multi = _fp_count(inp) > 1 and constraint == CONSTRAINT.beta
    fpg = cfg[C.footprint_map_gamma_m]
    r0 = inp[IN.u_ref_x]
    r1 = inp[IN.u_ref_y]
    age = inp[IN.pose_age_s]
    vn0 = inp[IN.v_now_x]
    vn1 = inp[IN.v_now_y]
    has_vn = inp[IN.has_v_now] != 0.0
    vb = cfg[C.v_max_mps]
    has_vb = not math.isnan(vb)
    alpha = cfg[C.alpha_per_s]
    fm = cfg[C.field_margin_m]
    dt = cfg[C.period_s] + cfg[C.command_jitter_s]  # the horizon H a command is held for
    tau = cfg[C.lag_tau_s]
    amax = cfg[C.accel_max_mps2]
    has_amax = not math.isnan(amax)
    out[OUT.certified] = -1.0
    out[OUT.brake_certified] = -1.0
    out[OUT.contact] = 0.0
    nb_at = int(inp[IN.neighbour_at])
    nb_n = 0
    if cfg[C.neighbours] != 0.0:
        nb_n = min(int(inp[IN.neighbour_count]), int(cfg[C.max_neighbours]))
        if nb_n > 0:
            r0, r1 = side_preference(r0, r1, x, y, inp, nb_at, nb_n, cfg, age)
    nb_gam = cfg[C.gamma_in] - cfg[C.gamma_m]  # the braking check's inner allowance
    nb_nc = False
    nb_act = 0
    # a command begun up to command_latency_s late, from a velocity v_now_age_s old (§ 5c)
    switch = 0.0
    if has_vb and (cfg[C.sampled_data] != 0.0 or cfg[C.braking] != 0.0):
        switch = _switch_margin(
            vb, dt, tau, amax, has_amax, cfg[C.command_latency_s], inp[IN.v_now_age_s]
        )
    eps = cfg[C.epsilon_m]
    if cfg[C.latency_aware] != 0.0 and has_vb:
        eps += vb * _pmax(0.0, age)
    if cfg[C.sampled_data] != 0.0 and has_vb:
        eps += vb * dt + switch
    m = 0
    nv = 0
    if constraint != CONSTRAINT.beta and not multi:
        m, nv = _features(tb, x, y, eps, n, ring, cfg[C.tol_g], cfg[C.tol_p_m], F, FI, V)
    last = F.shape[1] - 1  # the scratch column
    _fp_query(tb, inp, x, y, yaw, F, last)
    d0 = F[2, last]
    g0x = F[3, last]
    g0y = F[4, last]
    if d0 != d0 or d0 == -_INF:  # +inf: no map (the sources alone)
        out[OUT.status] = ST.INVALID_INPUT
        out[OUT.u_x] = 0.0
        out[OUT.u_y] = 0.0
        out[OUT.slack] = 0.0
        out[OUT.h] = _NAN
        out[OUT.multiplier] = 0.0
        out[OUT.residual] = _NAN
        return
    h0 = d0 - fm - cfg[C.gamma_m] - fpg
    beta = cfg[C.beta]
    if constraint == CONSTRAINT.local_beta:
        beta = _local_beta(F, FI, V, m, nv, eps)
    arcs = int(cfg[C.arcs])
    arcs_many = int(cfg[C.arcs_many])
    gam = cfg[C.gamma_in] + fm + fpg
    # beta's ε and margin at a polygon: its farthest sample's chord, and ω·r_max
    eps_b = eps
    spin_b = 0.0
    if multi:
        eps_b = eps + cfg[C.footprint_arm_m] * 2.0 * math.sin(0.5 * _fp_turn(cfg, age))
        spin_b = cfg[C.yaw_rate_max_rps] * cfg[C.footprint_arm_m]
    nob = int(inp[IN.obstacle_count])
    contact = False
    h_src = _INF
    # first pass
    if inp[IN.first_pass_given] != 0.0:
        st = int(inp[IN.first_pass_status])
        u0 = inp[IN.first_pass_u_x]
        u1 = inp[IN.first_pass_u_y]
        slack = inp[IN.first_pass_slack]
        h = inp[IN.first_pass_h]
        mult = inp[IN.first_pass_multiplier]
        res = inp[IN.first_pass_residual]
    elif constraint == CONSTRAINT.ball:
        nrows, _ = _feature_rows(
            F, FI, V, m, nv, x, y, eps, alpha, gam + 0.0, 0.0, arcs, arcs_many, RA, RB
        )
        if nob > 0:
            nrows, contact, h_src = _obstacle_rows(
                cfg, inp, yaw, cfg[C.gamma_in], 0.0, RA, RB, nrows
            )
        nrows, _, nb_nc = neighbour_rows(
            inp, nb_at, nb_n, x, y, age, cfg, nb_gam, 0.0, RA, RB, nrows
        )
        st, u0, u1, slack, res = _solve_rows(nrows, r0, r1, cfg, RA, RB, PA, PB, WI, NN, best)
        h = h0
        mult = 0.0
    else:
        nrows, nb_act, nb_nc = neighbour_rows(
            inp, nb_at, nb_n, x, y, age, cfg, nb_gam, 0.0, RA, RB, 0
        )
        # a neighbour that constrains the step: the paper's constraint in its polygonal form
        # (it implies the constraint, §5) with the neighbours' half-planes, together
        st, u0, u1, slack, h, mult, res = _beta_first_pass(
            r0, r1, d0, g0x, g0y, cfg, inp, yaw, eps_b, spin_b, beta, fpg, RA, RB, PA, PB, WI,
            NN, best, nrows if nb_act > 0 else 0,
        )  # fmt: skip
        if nob > 0:
            _, contact, h_src = _obstacle_rows(cfg, inp, yaw, cfg[C.gamma_in], 0.0, RA, RB, 0)
    if cfg[C.inertia] != 0.0 and st != ST.INVALID_INPUT and st != ST.SOLVER_ERROR:
        # second pass: the inertia margins for a trust region around the plant velocity
        vmax_b = vb if has_vb else 0.0
        trust_sides = int(cfg[C.trust_sides])
        if not has_vn:
            w = 2.0 * vmax_b
            trust = False
        else:
            cap = _pyhypot(vn0, vn1) + vmax_b
            w = _pyhypot(u0 - vn0, u1 - vn1) + 0.05 * vmax_b + 1e-3
            w /= math.cos(math.pi / trust_sides)
            trust = w < cap
            w = _pmin(w, cap)
        e_m = _drift(w, dt, tau, amax, has_amax)
        e_m = e_m * (1.0 + cfg[C.drift_rel]) + cfg[C.drift_abs_m]
        mu = alpha * e_m / (-math.expm1(-alpha * dt))
        if constraint == CONSTRAINT.ball:
            nrows, _ = _feature_rows(
                F, FI, V, m, nv, x, y, eps, alpha, gam + e_m, mu, arcs, arcs_many, RA, RB
            )
        else:
            c = alpha * (eps_b - (h0 - e_m)) + mu + spin_b
            nrows = _beta_rows(g0x, g0y, beta, c, int(cfg[C.norm_sides]), RA, RB, 0)
        if nob > 0:
            nrows, _, _ = _obstacle_rows(cfg, inp, yaw, cfg[C.gamma_in] + e_m, mu, RA, RB, nrows)
        nrows, _, nb_nc2 = neighbour_rows(
            inp, nb_at, nb_n, x, y, age, cfg, nb_gam + e_m, mu, RA, RB, nrows
        )
        nb_nc = nb_nc or nb_nc2
        if trust:
            nrows = _trust_rows(vn0, vn1, w, trust_sides, RA, RB, nrows)
        st, u0, u1, slack, res = _solve_rows(nrows, r0, r1, cfg, RA, RB, PA, PB, WI, NN, best)
        h = h0
        mult = 0.0
    if cfg[C.braking] != 0.0 and has_vn and st != ST.INVALID_INPUT and st != ST.SOLVER_ERROR:
        vbg = vb if has_vb else 0.0
        eps_g = cfg[C.epsilon_m] + vbg * _pmax(0.0, age) + switch
        ns = int(cfg[C.nscales])
        G = _gate_view(wf, wi, n)
        gx_extra = cfg[C.footprint_gate_gamma_m]
        ng = _gate_obstacle_rows(cfg, inp, yaw, eps_g + fm + gx_extra, G) if nob > 0 else 0
        gu0, gu1, gs, gc = gate(
            tb,
            inp[IN.lipschitz_defect_m],
            cfg[C.field_margin_m],
            x,
            y,
            u0,
            u1,
            eps_g,
            cfg[C.gamma_m] + gx_extra,
            vn0,
            vn1,
            dt,
            tau,
            amax,
            has_amax,
            inp[IN.brake_certified] != 0.0,
            cfg[C.scales : C.scales + ns],
            cfg[C.spacing_m],
            cfg[C.allow_rel],
            cfg[C.allow_abs_m],
            _NAN if _fp_count(inp) > 1 else d0,  # a polygon's d0 is not the field at x̂
            G,
            ng,
            inp,
            nb_at,
            nb_n,
            _own_radius(cfg),
            nb_nc,
        )
        if gs < 0.0:
            st = ST.SOLVER_ERROR
        else:
            out[OUT.certified] = 1.0 if gc else 0.0
            out[OUT.brake_certified] = out[OUT.certified]
        if 0.0 <= gs != 1.0:
            u0 = gu0
            u1 = gu1
            st = ST.ACTIVE
    if contact and st != ST.INVALID_INPUT and st != ST.SOLVER_ERROR:
        u0 = 0.0  # a reading within its error of the footprint: stop (mode in_contact)
        u1 = 0.0
        st = ST.ACTIVE
        out[OUT.contact] = 1.0
    if st == ST.INVALID_INPUT or st == ST.SOLVER_ERROR:
        u0 = 0.0
        u1 = 0.0
        slack = 0.0
        mult = 0.0
        res = _NAN
    h = _pmin(h, h_src)
    out[OUT.status] = st
    out[OUT.u_x] = u0
    out[OUT.u_y] = u1
    out[OUT.slack] = slack
    out[OUT.h] = h
    out[OUT.multiplier] = mult
    out[OUT.residual] = res


# ---------------------------------------------------------------------------
# Compile / load everything


def _dispatchers() -> list[Any]:
    return [f for f in globals().values() if isinstance(f, numba.core.dispatcher.Dispatcher)]


def uncache() -> None:
    """Stop every kernel from reading or writing the on-disk cache."""
    from numba.core.caching import NullCache  # noqa: PLC0415

    for f in _dispatchers():
        f._cache = NullCache()
