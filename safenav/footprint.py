"""The robot's footprint: the shape the filter keeps clear of obstacles (robot frame, m).

A footprint is one of three kinds, each one class that registers itself (:data:`KINDS`):

- ``point`` — the paper's robot: a point, the safety distance γ is all of its size
  (the default: no ``footprint`` in the filter config);
- ``circle`` — a disc of ``radius_m`` around the robot's origin (Nav2's
  ``robot_radius``); γ is kept beyond it;
- ``polygon`` — Nav2's ``footprint`` parameter, ``[[x, y], ...]`` in the robot's base
  frame (x forward, y left), given as a list or as Nav2's string form.

Every kind is described to the filter the same way: a convex set K = hull ⊕ disc(radius)
(:attr:`Footprint.hull`, :attr:`Footprint.radius_m`), its boundary samples
(:attr:`Footprint.samples`, at most :data:`SAMPLE_SPACING_M` apart along the boundary,
the largest gap :attr:`Footprint.gap_m`), and the radius of the smallest disc about the
origin that holds it (:attr:`Footprint.r_max_m`). A non-convex polygon is replaced by
its convex hull for the constraint (the hull holds the polygon, so every distance to
the hull is at most the distance to the polygon: conservative,
docs/robust_constraint.md § 11); the simulator's truth uses the polygon itself.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Sequence
from typing import Any, ClassVar, Final

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry

from safenav.errors import ConfigError

FloatArray = npt.NDArray[np.float64]

#: Largest distance between two consecutive boundary samples of a polygon (m).
SAMPLE_SPACING_M: Final = 0.05
#: Most vertices a footprint polygon may have (Nav2's are a handful).
MAX_VERTICES: Final = 32

#: The footprint kinds by name; a subclass with a ``KIND`` registers itself.
KINDS: Final[dict[str, type[Footprint]]] = {}


class Footprint:
    """A footprint (module docstring): the convex set ``hull ⊕ disc(radius_m)``."""

    KIND: ClassVar[str] = ""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.KIND:
            KINDS[cls.KIND] = cls

    def __init__(self, hull: FloatArray, radius_m: float, samples: FloatArray, gap_m: float):
        #: The convex hull's vertices, counter-clockwise (robot frame, m; one point for a
        #: point or a circle).
        self.hull = hull
        #: The disc added around the hull (m).
        self.radius_m = float(radius_m)
        #: Boundary samples the map field is read at (robot frame, m; the origin alone
        #: for a point or a circle, whose radius joins γ).
        self.samples = samples
        #: The largest distance between consecutive samples along the boundary (m): every
        #: boundary point is within gap/2 of a sample.
        self.gap_m = float(gap_m)
        #: The radius of the smallest disc about the origin that holds the footprint (m).
        self.r_max_m = float(np.max(np.hypot(hull[:, 0], hull[:, 1])) + self.radius_m)

    @property
    def is_polygon(self) -> bool:
        """Whether the footprint has corners (the map is read at several points)."""
        return len(self.samples) > 1

    def distance(self, xs: FloatArray, ys: FloatArray) -> FloatArray:
        """Signed distance (m) from robot-frame points to the footprint's convex set K
        (≤ 0 inside)."""
        return np.asarray(hull_distance(self.hull, xs, ys) - self.radius_m, dtype=np.float64)

    def shape(self, x_m: float, y_m: float, yaw_rad: float) -> BaseGeometry:
        """The footprint as it is (the polygon itself, not its hull) at the pose, map frame."""
        raise NotImplementedError

    def describe(self) -> str:
        """A short description for logs and status (≤ 64 characters)."""
        raise NotImplementedError


class PointFootprint(Footprint):
    """The paper's robot: a point; γ is its whole size."""

    KIND: ClassVar[str] = "point"

    def __init__(self) -> None:
        origin = np.zeros((1, 2))
        super().__init__(origin, 0.0, origin.copy(), 0.0)

    def shape(self, x_m: float, y_m: float, yaw_rad: float) -> BaseGeometry:  # noqa: ARG002
        return Point(x_m, y_m)

    def describe(self) -> str:
        return "point"


class CircleFootprint(Footprint):
    """A disc of ``radius_m`` about the origin (Nav2's ``robot_radius``)."""

    KIND: ClassVar[str] = "circle"

    def __init__(self, radius_m: float) -> None:
        origin = np.zeros((1, 2))
        super().__init__(origin, radius_m, origin.copy(), 0.0)

    def shape(self, x_m: float, y_m: float, yaw_rad: float) -> BaseGeometry:  # noqa: ARG002
        return Point(x_m, y_m).buffer(self.radius_m, quad_segs=32)

    def describe(self) -> str:
        return f"circle {self.radius_m:g} m"


class PolygonFootprint(Footprint):
    """Nav2's footprint polygon (robot frame); the constraint uses its convex hull."""

    KIND: ClassVar[str] = "polygon"

    def __init__(self, vertices: Sequence[tuple[float, float]]) -> None:
        self.vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 2)
        hull = convex_hull(self.vertices)
        samples, gap = boundary_samples(hull, SAMPLE_SPACING_M)
        super().__init__(hull, 0.0, samples, gap)

    def shape(self, x_m: float, y_m: float, yaw_rad: float) -> BaseGeometry:
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        v = self.vertices
        return Polygon(
            np.stack((x_m + c * v[:, 0] - s * v[:, 1], y_m + s * v[:, 0] + c * v[:, 1]), axis=1)
        )

    def describe(self) -> str:
        return f"polygon of {len(self.vertices)} vertices"


def convex_hull(vertices: FloatArray) -> FloatArray:
    """The convex hull of ``vertices``, counter-clockwise, no repeated first vertex."""
    hull = shapely.convex_hull(shapely.multipoints(vertices))
    if not isinstance(hull, Polygon):
        raise ConfigError("has no area (its vertices are on a line)", field="footprint")
    ring = np.asarray(hull.exterior.coords, dtype=np.float64)[:-1]
    if shapely.LinearRing(ring).is_ccw:
        return ring
    return np.ascontiguousarray(ring[::-1])


def boundary_samples(hull: FloatArray, spacing_m: float) -> tuple[FloatArray, float]:
    """Points on the boundary of the polygon ``hull``: its vertices and, on every edge, equally
    spaced points at most ``spacing_m`` apart; and the largest spacing used (m)."""
    out: list[FloatArray] = []
    gap = 0.0
    n = len(hull)
    for i in range(n):
        a, b = hull[i], hull[(i + 1) % n]
        length = float(np.hypot(*(b - a)))
        k = max(1, math.ceil(length / spacing_m))
        gap = max(gap, length / k)
        t = np.arange(k) / k
        out.append(a[None, :] + t[:, None] * (b - a)[None, :])
    return np.concatenate(out), gap


def hull_distance(hull: FloatArray, xs: FloatArray, ys: FloatArray) -> FloatArray:
    """Signed distance from points to the convex polygon ``hull`` (counter-clockwise; one
    vertex: a point), m, ≤ 0 inside (vectorised reference of the kernels')."""
    xs = np.asarray(xs, dtype=np.float64)
    ys = np.asarray(ys, dtype=np.float64)
    n = len(hull)
    if n == 1:
        return np.asarray(np.hypot(xs - hull[0, 0], ys - hull[0, 1]), dtype=np.float64)
    best = np.full(xs.shape, np.inf)
    inside = np.ones(xs.shape, dtype=bool)
    for i in range(n):
        ax, ay = hull[i]
        bx, by = hull[(i + 1) % n]
        ex, ey = bx - ax, by - ay
        t = np.clip(((xs - ax) * ex + (ys - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        best = np.minimum(best, np.hypot(xs - ax - t * ex, ys - ay - t * ey))
        inside &= ex * (ys - ay) - ey * (xs - ax) >= 0.0
    return np.asarray(np.where(inside, -best, best), dtype=np.float64)


#: What a filter config's ``footprint`` holds: a radius (m) or a polygon's vertices.
FootprintValue = float | tuple[tuple[float, float], ...]


def parse_footprint(value: object) -> FootprintValue | None:
    """A config's ``footprint`` value in its canonical form: None (a point), a radius (m) or
    the polygon's vertices; Nav2's string form ``"[[0.2, 0.15], ...]"`` is read as JSON.
    Raises ValueError (the config's validator turns it into a ConfigError) on a bad one."""
    if value is None:
        return None
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except ValueError:
            raise ValueError(f"not Nav2's footprint form [[x, y], ...]: {value!r}") from None
    if isinstance(value, bool):
        raise ValueError("must be a radius (m) or a polygon [[x, y], ...]")
    if isinstance(value, int | float):
        r = float(value)
        if not (math.isfinite(r) and r > 0.0):
            raise ValueError(f"a radius must be finite and > 0 m (got {value!r})")
        return r
    if not isinstance(value, list | tuple):
        raise ValueError("must be a radius (m) or a polygon [[x, y], ...]")
    pts: list[tuple[float, float]] = []
    for p in value:
        if not (isinstance(p, list | tuple) and len(p) == 2):
            raise ValueError(f"every vertex must be [x, y] (got {p!r})")
        x, y = (float(c) for c in p)
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"vertex {p!r} is not finite")
        pts.append((x, y))
    if not 3 <= len(pts) <= MAX_VERTICES:
        raise ValueError(f"a polygon needs 3 to {MAX_VERTICES} vertices (got {len(pts)})")
    from safenav.messages import polygon_problem  # noqa: PLC0415 (shapely validity)

    problem = polygon_problem(pts)
    if problem is not None:
        raise ValueError(f"the polygon {problem}")
    return tuple(pts)


@functools.lru_cache(maxsize=64)
def footprint_of(value: FootprintValue | None) -> Footprint:
    """The footprint of a config's (canonical) ``footprint`` value."""
    if value is None:
        return PointFootprint()
    if isinstance(value, float):
        return CircleFootprint(value)
    return PolygonFootprint(value)
