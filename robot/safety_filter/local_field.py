r"""A source's local field: its readings, robot frame, to the rows the filter's step reads.

The local field of a reading (docs/robust_constraint.md § 11) keeps, for each of S
sectors of directions (``obstacle_sectors``), the nearest reading whose *footprint
normal* falls in the sector: for a reading p outside the footprint's convex set K, its
distance ``D_p = d_K(p)`` and its normal ``n(p) = (p − π_K(p)) / D_p`` (π_K the nearest
point of K), binned by the angle of n(p). A sector's row is ``(D_k, c_k, σ, age)``: the
smallest D in it, the sector's centre direction c_k (robot frame), the reading's error
bound σ (m) and its age (s; set at each step). As a field it is

    L(z) = min_k (D_k − c_k·z)     (z a displacement of the robot, robot frame, m),

a minimum of affine functions with unit normals, hence 1-Lipschitz, and a lower bound on
the footprint distance of every reading of sector k after the robot moved by z, up to the
sector's half-width (``d_K(p − z) ≥ D_p − n(p)·z`` since K lies in the half-plane behind
π_K(p) with normal n(p)); the step adds the margins (§ 11) and combines it with the map
field (their minimum: every constraint of both is enforced).

A reading inside K (``D ≤ 0``) is contact: it is binned by its bearing with its D ≤ 0,
which the step turns into a stop in mode ``in_contact``. Readings farther than the
filter's source reach (``FilterConfig.source_reach_m``) are left out: no step could
depend on them.

Compiled with numba (its own on-disk cache, apart from the step's kernels: the local
field does not depend on the step's layouts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from safenav.footprint import Footprint
from safenav.sources import Reading

FloatArray = npt.NDArray[np.float64]

#: Columns of a local field's row (what the step's ``obstacle`` rows hold, in order).
ROW_COLUMNS = ("distance_m", "cx", "cy", "noise_m", "age_s")
ROW_WIDTH = len(ROW_COLUMNS)


@numba.njit(cache=True, error_model="numpy")
def _sectors(  # pragma: no cover - compiled
    px: FloatArray,
    py: FloatArray,
    hull: FloatArray,
    radius: float,
    r_max: float,
    nsec: int,
    cap: float,
    dist: FloatArray,
) -> tuple[int, float, int]:
    """Each sector's smallest footprint distance into ``dist`` (inf: none); returns (readings
    inside the footprint, the smallest distance of all, readings kept)."""
    for k in range(nsec):
        dist[k] = math.inf
    nh = hull.shape[0]
    contact = 0
    kept = 0
    dmin = math.inf
    width = 2.0 * math.pi / nsec
    for i in range(px.shape[0]):
        x = px[i]
        y = py[i]
        if not (math.isfinite(x) and math.isfinite(y)):
            continue
        if math.sqrt(x * x + y * y) - r_max > cap:
            continue  # beyond the reach: d_K ≥ |p| − r_max > cap
        kept += 1
        if nh == 1:
            qx = hull[0, 0]
            qy = hull[0, 1]
            best = math.sqrt((x - qx) ** 2 + (y - qy) ** 2)
            inside = False
        else:
            best = math.inf
            inside = True
            qx = 0.0
            qy = 0.0
            for j in range(nh):
                ax = hull[j, 0]
                ay = hull[j, 1]
                jb = j + 1 if j + 1 < nh else 0
                ex = hull[jb, 0] - ax
                ey = hull[jb, 1] - ay
                t = ((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey)
                if t < 0.0:
                    t = 0.0
                elif t > 1.0:
                    t = 1.0
                cx = ax + t * ex
                cy = ay + t * ey
                dd = math.sqrt((x - cx) ** 2 + (y - cy) ** 2)
                if dd < best:
                    best = dd
                    qx = cx
                    qy = cy
                if ex * (y - ay) - ey * (x - ax) < 0.0:
                    inside = False
        d = (-best if inside else best) - radius
        if d < dmin:
            dmin = d
        if d <= 0.0 or best == 0.0:
            contact += 1
            ang = math.atan2(y, x)  # no normal: binned by its bearing
        else:
            ang = math.atan2(y - qy, x - qx)
        k = int((ang + math.pi) / width)
        if k >= nsec:
            k = nsec - 1
        elif k < 0:
            k = 0
        if d < dist[k]:
            dist[k] = d
    return contact, dmin, kept


@dataclass(frozen=True)
class LocalField:
    """One reading of one source as the step reads it (module docstring).

    ``rows`` (n × :data:`ROW_WIDTH`): the non-empty sectors, their age column 0 until a
    step sets it; ``contact``: a reading inside the footprint; ``nearest_m``: the smallest
    footprint distance of any reading kept (m, inf without one); ``readings``: how many
    readings were within the reach.
    """

    source: str
    stamp_s: float
    rows: FloatArray
    contact: bool
    nearest_m: float
    readings: int

    @classmethod
    def build(
        cls,
        source: str,
        reading: Reading,
        footprint: Footprint,
        *,
        sectors: int,
        reach_m: float,
    ) -> LocalField:
        """The local field of ``reading`` for ``footprint``: ``sectors`` sectors, readings
        whose footprint distance may be below ``reach_m`` (m)."""
        pts = np.ascontiguousarray(reading.points, dtype=np.float64).reshape(-1, 2)
        dist = np.empty(sectors)
        contact, nearest, kept = _sectors(
            np.ascontiguousarray(pts[:, 0]),
            np.ascontiguousarray(pts[:, 1]),
            np.ascontiguousarray(footprint.hull),
            footprint.radius_m,
            footprint.r_max_m,
            sectors,
            reach_m if math.isfinite(reach_m) else 1e300,
            dist,
        )
        k = np.flatnonzero(np.isfinite(dist))
        ang = -math.pi + (k + 0.5) * (2.0 * math.pi / sectors)
        rows = np.zeros((len(k), ROW_WIDTH))
        rows[:, 0] = dist[k]
        rows[:, 1] = np.cos(ang)
        rows[:, 2] = np.sin(ang)
        rows[:, 3] = reading.noise_m
        return cls(source, reading.stamp_s, rows, contact > 0, float(nearest), int(kept))
