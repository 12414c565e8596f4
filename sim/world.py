"""The simulated world: exact obstacle geometry (the truth) and the field built from it.

The truth is shapely geometry in the map frame; violations are judged against
it exactly (``h_true(x) = dist(x, obstacles) − γ``), never against the
discretised field that the filter uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon, box
from shapely.geometry.base import BaseGeometry

from safenav.field import DistanceField
from safenav.maps import OccupancyMap, load_map_yaml
from safenav.mapspec import MapSpec, spec_shapes
from safenav.messages import Zone
from safenav.zones import zone_active_at
from sim.scenario import Scenario

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class World:
    """Obstacles (truth), the field's extent and the field the robot receives."""

    obstacles: BaseGeometry
    bounds: tuple[float, float, float, float]
    resolution_m: float

    def true_distance(self, xs: FloatArray, ys: FloatArray) -> FloatArray:
        """Exact distance (m) from each point to the obstacles; 0 inside."""
        pts = shapely.points(np.asarray(xs, dtype=float), np.asarray(ys, dtype=float))
        return np.asarray(shapely.distance(self.obstacles, pts), dtype=float)

    def build_field(self, extra: list[Polygon] | None = None) -> DistanceField:
        """The distance field of the obstacles (plus ``extra`` polygons, e.g. zones)."""
        geoms = _polygons_of(self.obstacles) + list(extra or [])
        return DistanceField.from_polygons(geoms, bounds=self.bounds, resolution=self.resolution_m)

    def with_zones(self, zones: list[Polygon]) -> World:
        return World(shapely.union_all([self.obstacles, *zones]), self.bounds, self.resolution_m)


@dataclass(frozen=True)
class TimedZone:
    """A forbidden zone of the truth: the zone (:class:`safenav.messages.Zone`, active by
    the one rule :func:`safenav.zones.zone_active`) and its geometry."""

    zone: Zone
    polygon: Polygon

    @classmethod
    def of(cls, zone: Zone) -> TimedZone:
        return cls(zone, Polygon(zone.polygon))

    @property
    def appear_s(self) -> float:
        """When it appears (s; a scenario's zones always say: 0 unless given)."""
        return 0.0 if self.zone.appear_s is None else self.zone.appear_s

    @property
    def expire_s(self) -> float | None:
        return self.zone.expire_s

    def at(self, appear_s: float, expire_s: float | None) -> TimedZone:
        """The same zone appearing at ``appear_s`` and expiring at ``expire_s``."""
        times = {"appear_s": appear_s, "expire_s": expire_s}
        return TimedZone(self.zone.model_copy(update=times), self.polygon)

    def active(self, t_s: FloatArray) -> NDArray[np.bool_]:
        return zone_active_at(self.zone, t_s)


def zones_of(scenario: Scenario) -> list[TimedZone]:
    return [TimedZone.of(z) for z in scenario.zones]


def true_distance_at(
    world: World, zones: list[TimedZone], t_s: FloatArray, xs: FloatArray, ys: FloatArray
) -> FloatArray:
    """Exact distance (m) at time ``t_s[i]`` from ``(xs[i], ys[i])`` to the map and the
    forbidden zones active at that time."""
    xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    d = world.true_distance(xs, ys)
    for z in zones:
        on = z.active(t_s)
        if np.any(on):
            pts = shapely.points(xs[on], ys[on])
            d[on] = np.minimum(d[on], np.asarray(shapely.distance(z.polygon, pts), dtype=float))
    return d


def _polygons_of(g: BaseGeometry) -> list[Polygon]:
    if isinstance(g, Polygon):
        return [g]
    return [p for p in getattr(g, "geoms", []) if isinstance(p, Polygon)]


def occupancy_geometry(occ: OccupancyMap) -> BaseGeometry:
    """Union of the occupied cells' squares, merged per row run (exact, compact)."""
    grid = np.asarray(occ.grid, dtype=bool)
    r = occ.resolution_m
    ox, oy = occ.origin_xy_m
    boxes = []
    for i in range(grid.shape[0]):
        row = np.concatenate([[False], grid[i], [False]])
        edges = np.flatnonzero(np.diff(row.astype(np.int8)))
        for j0, j1 in zip(edges[::2], edges[1::2], strict=True):
            boxes.append(box(ox + j0 * r, oy + i * r, ox + j1 * r, oy + (i + 1) * r))
    return shapely.union_all(boxes) if boxes else shapely.GeometryCollection()


def build_world(spec: MapSpec, scenario: Scenario | None = None) -> World:
    """Geometry from polygons, circles and/or a map file, plus room walls on the bounds."""
    parts: list[BaseGeometry] = []
    bounds = spec.bounds
    if spec.file is not None:
        path = scenario.resolve(spec.file) if scenario is not None else spec.file
        occ = load_map_yaml(path)
        parts.append(occupancy_geometry(occ))
        bounds = bounds or occ.bounds
    assert bounds is not None  # MapSpec guarantees it
    parts += spec_shapes(spec, bounds)
    x0, y0, x1, y1 = bounds
    return World(shapely.union_all(parts), (x0, y0, x1, y1), spec.resolution_m)
