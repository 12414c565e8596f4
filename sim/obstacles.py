"""Obstacles that are not in the map, and the truth with them and with the robot's footprint.

A scenario's ``obstacles:`` (:class:`sim.scenario.ObstacleSpec`) are in the truth — the
simulator judges every run against them — and in what the simulated lidar sees
(:mod:`sim.lidar`); the map, the planner and the EDF server do not know them. A moving
one keeps its shape and translates along its path (:meth:`Obstacle.offset`).

:func:`true_clearance` is the truth of a run: per step, the distance from the robot's
*footprint* at its true pose (a point for the paper's robot, the disc, or the polygon
itself: :meth:`safenav.footprint.Footprint.shape`) to the map and the zones active at
that time, and to the unmapped obstacles where they are at that time; the run's
``h = d − γ``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
import shapely.affinity
from numpy.typing import NDArray
from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry

from safenav.footprint import Footprint
from sim.scenario import ObstacleSpec, Scenario
from sim.world import TimedZone, World

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Obstacle:
    """One unmapped obstacle: its shape where it starts, and how it moves."""

    spec: ObstacleSpec
    shape: Polygon
    path: FloatArray  # (k, 2) waypoints, the first the shape's start (a static one: one point)
    #: One pass along the path: the times (s from the start of the pass) at which it is at
    #: the positions ``key_xy`` (arrival at and departure from each inner point).
    key_t: FloatArray
    key_xy: FloatArray

    @classmethod
    def of(cls, spec: ObstacleSpec) -> Obstacle:
        if spec.circle is not None:
            cx, cy, r = spec.circle
            shape = Point(cx, cy).buffer(r, quad_segs=16)
            start = (cx, cy)
        else:
            assert spec.polygon is not None
            shape = Polygon(spec.polygon)
            c = shape.centroid
            start = (float(c.x), float(c.y))
        pts = np.asarray(spec.path if spec.path is not None else [start], dtype=float)
        times, xy = [0.0], [pts[0]]
        for i in range(1, len(pts)):
            times.append(times[-1] + float(np.hypot(*(pts[i] - pts[i - 1]))) / spec.speed_mps)
            xy.append(pts[i])
            if i < len(pts) - 1 and spec.dwell_s > 0.0:
                times.append(times[-1] + spec.dwell_s)
                xy.append(pts[i])
        return cls(spec, shape, pts, np.asarray(times), np.asarray(xy))

    @property
    def moves(self) -> bool:
        return len(self.path) > 1

    def offset(self, t_s: float) -> tuple[float, float]:
        """How far it has moved from its start at ``t_s`` (m, map frame)."""
        if not self.moves:
            return (0.0, 0.0)
        total = float(self.key_t[-1])
        tau = max(0.0, t_s - self.spec.start_s)
        if self.spec.repeat == "loop":
            tau = math.fmod(tau, total)
        elif self.spec.repeat == "back_and_forth":
            tau = math.fmod(tau, 2.0 * total)
            tau = 2.0 * total - tau if tau > total else tau
        x = float(np.interp(tau, self.key_t, self.key_xy[:, 0]))
        y = float(np.interp(tau, self.key_t, self.key_xy[:, 1]))
        return (x - float(self.path[0][0]), y - float(self.path[0][1]))

    def at(self, t_s: float) -> BaseGeometry:
        """Its shape at ``t_s`` (map frame)."""
        dx, dy = self.offset(t_s)
        return self.shape if dx == dy == 0.0 else shapely.affinity.translate(self.shape, dx, dy)


def obstacles_of(scn: Scenario) -> list[Obstacle]:
    return [Obstacle.of(o) for o in scn.obstacles]


def _shapes(
    footprint: Footprint, xs: FloatArray, ys: FloatArray, yaw_rad: float
) -> NDArray[np.object_]:
    """The footprint at every pose (shapely geometries; points for the paper's robot)."""
    if not footprint.is_polygon and footprint.radius_m == 0.0:
        return np.asarray(shapely.points(xs, ys))
    return np.array(
        [footprint.shape(float(x), float(y), yaw_rad) for x, y in zip(xs, ys, strict=True)]
    )


def true_clearance(  # noqa: PLR0917 (the truth's seven inputs, as the loop holds them)
    world: World,
    zones: list[TimedZone],
    obstacles: list[Obstacle],
    footprint: Footprint,
    t_s: FloatArray,
    xs: FloatArray,
    ys: FloatArray,
    yaw_rad: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """Per step: the true distance (m) from the footprint at ``(xs, ys, yaw)`` to everything
    (map, the zones active at ``t_s``, the unmapped obstacles where they are then), and to the
    unmapped obstacles alone (+inf without any). 0 where they overlap."""
    xs = np.asarray(xs, dtype=float)
    ys = np.asarray(ys, dtype=float)
    t_s = np.asarray(t_s, dtype=float)
    shapes = _shapes(footprint, xs, ys, yaw_rad)
    d = np.asarray(shapely.distance(world.obstacles, shapes), dtype=float)
    for z in zones:
        on = z.active(t_s)
        if np.any(on):
            d[on] = np.minimum(d[on], np.asarray(shapely.distance(z.polygon, shapes[on]), float))
    d_obs = np.full(len(xs), math.inf)
    for ob in obstacles:
        if not ob.moves:
            d_obs = np.minimum(d_obs, np.asarray(shapely.distance(ob.shape, shapes), float))
            continue
        offs = np.array([ob.offset(float(t)) for t in t_s]).reshape(-1, 2)
        # the distance to the moved shape is the distance from its start to the moved-back pose
        moved = _shapes(footprint, xs - offs[:, 0], ys - offs[:, 1], yaw_rad)
        d_obs = np.minimum(d_obs, np.asarray(shapely.distance(ob.shape, moved), float))
    return np.minimum(d, d_obs), d_obs
