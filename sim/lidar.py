"""The simulated 2D lidar: rays cast from the true pose against the true world.

:class:`Lidar` (a scenario's ``lidar:`` section, :class:`sim.scenario.LidarSpec`) casts
``beams`` rays from the sensor (mounted at ``mount`` on the base, the base at its true
pose) against the map's obstacles and the unmapped ``obstacles`` where they are at that
time (:mod:`sim.obstacles`); forbidden zones are flat, a lidar does not see a spill. Each
beam's range is the first hit (exact segment intersection), with a uniform error of at
most ``noise_m``; no hit within ``range_max_m`` is ``inf`` (no reading), as a real scanner
reports it. :meth:`Lidar.scan` gives the :class:`~safenav.messages.LaserScanMsg` the
world node publishes and the in-process loop reads.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from safenav.messages import LaserScanMsg
from sim.obstacles import Obstacle
from sim.scenario import LidarSpec

FloatArray = NDArray[np.float64]


def segments_of(geom: BaseGeometry) -> FloatArray:
    """Every boundary segment of a (multi)polygon's rings, shape (n, 4): ax, ay, bx, by."""
    out: list[FloatArray] = []
    polys = getattr(geom, "geoms", [geom])
    for p in polys:
        if p.is_empty or not hasattr(p, "exterior"):
            continue
        for ring in (p.exterior, *p.interiors):
            c = np.asarray(ring.coords, dtype=float)
            out.append(np.concatenate((c[:-1], c[1:]), axis=1))
    return np.concatenate(out) if out else np.zeros((0, 4))


def cast(
    origin: tuple[float, float], angles: FloatArray, segs: FloatArray, range_max: float
) -> FloatArray:
    """The distance along each ray from ``origin`` at ``angles`` (map frame) to the nearest
    segment (inf: none within ``range_max``)."""
    ox, oy = origin
    out = np.full(len(angles), math.inf)
    if len(segs) == 0:
        return out
    ax, ay, bx, by = segs.T
    # segments that can be within reach
    ex, ey = bx - ax, by - ay
    t = np.clip(((ox - ax) * ex + (oy - ay) * ey) / np.maximum(ex * ex + ey * ey, 1e-300), 0, 1)
    near = np.hypot(ax + t * ex - ox, ay + t * ey - oy) <= range_max
    if not np.any(near):
        return out
    ax, ay, ex, ey = ax[near], ay[near], ex[near], ey[near]
    dx, dy = np.cos(angles)[:, None], np.sin(angles)[:, None]
    # o + r·d = a + s·e: r = cross(a − o, e) / cross(d, e), s = cross(a − o, d) / cross(d, e)
    wx, wy = ax - ox, ay - oy
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        r = (wx * ey - wy * ex) / den
        s = (wx * dy - wy * dx) / den
    hit = (np.abs(den) > 1e-15) & (r >= 0.0) & (s >= 0.0) & (s <= 1.0)
    r = np.where(hit, r, math.inf)
    out = r.min(axis=1)
    out[out > range_max] = math.inf
    return np.asarray(out, dtype=np.float64)


class Lidar:
    """A simulated lidar on the robot (module docstring)."""

    def __init__(
        self, spec: LidarSpec, world_obstacles: BaseGeometry, obstacles: list[Obstacle], seed: int
    ) -> None:
        self.spec = spec
        self.map_segments = segments_of(world_obstacles)
        self.obstacles = obstacles
        self.rng = np.random.default_rng([seed, 0x11DA5])
        inc = (spec.angle_max_rad - spec.angle_min_rad) / spec.beams
        self.increment_rad = inc
        self.angles = spec.angle_min_rad + inc * np.arange(spec.beams)
        self._obstacle_segments = [segments_of(o.shape) for o in obstacles]
        self.seq = 0

    @property
    def period_s(self) -> float:
        return 1.0 / self.spec.rate_hz

    def ranges(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> FloatArray:
        """The ranges (m; inf: no reading) of a scan at ``t_s`` from the true pose."""
        mx, my, myaw = self.spec.mount
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        origin = (x_m + c * mx - s * my, y_m + s * mx + c * my)
        segs = [self.map_segments]
        for ob, own in zip(self.obstacles, self._obstacle_segments, strict=True):
            dx, dy = ob.offset(t_s)
            segs.append(own + np.array([dx, dy, dx, dy]))
        r = cast(origin, self.angles + yaw_rad + myaw, np.concatenate(segs), self.spec.range_max_m)
        noise = self.rng.uniform(-self.spec.noise_m, self.spec.noise_m, len(r))
        r = np.where(np.isfinite(r), r + noise, math.inf)
        r[r < self.spec.range_min_m] = math.inf
        return r

    def scan(
        self, t_s: float, x_m: float, y_m: float, yaw_rad: float, *, stamp_s: float
    ) -> LaserScanMsg:
        """The scan at ``t_s`` from the true pose, stamped ``stamp_s`` (the sender's clock)."""
        r = self.ranges(t_s, x_m, y_m, yaw_rad)
        self.seq += 1
        sp = self.spec
        return LaserScanMsg(
            source=sp.source,
            frame="laser",
            mount=sp.mount,
            angle_min_rad=sp.angle_min_rad,
            angle_increment_rad=self.increment_rad,
            range_min_m=sp.range_min_m,
            range_max_m=sp.range_max_m,
            ranges=r.astype("<f4").tobytes(),
            seq=self.seq,
            stamp_s=stamp_s,
        )
