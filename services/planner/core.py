"""The planner's pure logic: a cost grid from the distance field, MCP search, simplification.

Planning grid: square cells of edge ``r = resolution_m`` covering the map box,
row ``i`` at y, column ``j`` at x (row 0 at min y), centres ``c_ij``. With
``d(c)`` the distance to the nearest obstacle (map ∪ active zones; the map
part from its :class:`DistanceField`, minus nothing, the zone part exact with
shapely) the cost of a cell is

    cost(c) = ∞                                         if d(c) < d_block,
    cost(c) = 1 + w · max(0, 1 − (d(c) − d_block) / s)  otherwise,

with ``d_block = inflation_m + r/√2 + simplify_tol_m + margin`` (``w`` =
``soft_weight``, ``s`` = ``soft_m``, ``margin`` the field's overestimate
bound). The minimum-cost 8-connected path comes from scikit-image's
``MCP_Geometric`` (Dijkstra with geometric step lengths); it is extended by
the exact start and goal points and simplified by Ramer–Douglas–Peucker
(shapely ``simplify``) with tolerance ``simplify_tol_m``.

Clearance guarantee: ``d`` is 1-Lipschitz, every point of the cell polyline
is within ``r/√2`` of a free cell centre, and the simplified polyline lies
within ``simplify_tol_m`` of the cell polyline, so every point of the
published path keeps a true distance ``≥ inflation_m`` to every obstacle —
except the first piece when the start itself is inside the blocked band
(then the path first leaves it towards the nearest free cell within
``start_escape_m``; ``PlanResult.escaped_start`` says so).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import numpy.typing as npt
import shapely
from scipy import ndimage
from shapely.geometry import LineString
from skimage.graph import MCP_Geometric

from safenav.field import DistanceField
from safenav.maps import grid_shape_for_bounds
from safenav.messages import Zone
from safenav.zones import zone_geometry, zone_key

log = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
XY = tuple[float, float]


class PlanStatus(StrEnum):
    """Outcome of one planning request."""

    OK = "ok"
    NO_MAP = "no_map"  # no map yet
    OUT_OF_BOUNDS = "out_of_bounds"  # start or goal outside the map box
    START_BLOCKED = "start_blocked"  # start too close to obstacles, no free cell nearby
    GOAL_BLOCKED = "goal_blocked"  # goal within d_block of an obstacle
    NO_PATH = "no_path"  # goal not reachable


@dataclass(frozen=True)
class PlannerParams:
    """Planning parameters (m unless noted).

    Attributes:
        resolution_m: planning cell edge r.
        inflation_m: guaranteed clearance of the path from every obstacle.
        soft_m: width of the soft-cost band outside the blocked band.
        soft_weight: extra cost (dimensionless) at the inner edge of the soft band.
        simplify_tol_m: Ramer–Douglas–Peucker tolerance.
        start_escape_m: how far to look for a free cell when the start is blocked.
    """

    resolution_m: float = 0.05
    inflation_m: float = 0.35
    soft_m: float = 0.5
    soft_weight: float = 4.0
    simplify_tol_m: float = 0.03
    start_escape_m: float = 1.0

    def __post_init__(self) -> None:
        for name in ("resolution_m", "soft_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0 (got {v!r})")
        for name in ("inflation_m", "soft_weight", "simplify_tol_m", "start_escape_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0 (got {v!r})")


@dataclass(frozen=True)
class PlanResult:
    """A plan: ``status``, the simplified ``poses`` (map frame, m) and the path cost."""

    status: PlanStatus
    poses: tuple[XY, ...] = ()
    cost: float = math.inf
    cells: int = 0
    escaped_start: bool = False

    @property
    def ok(self) -> bool:
        """True when a path was found."""
        return self.status is PlanStatus.OK


@dataclass(frozen=True)
class PlanningGrid:
    """Cell geometry of the planning grid."""

    origin: XY
    resolution_m: float
    shape: tuple[int, int]

    @classmethod
    def covering(
        cls, bounds: tuple[float, float, float, float], resolution_m: float
    ) -> PlanningGrid:
        """The grid of ``resolution_m`` cells from ``(xmin, ymin)`` covering ``bounds``."""
        shape = grid_shape_for_bounds(bounds, resolution_m)
        return cls((bounds[0], bounds[1]), resolution_m, shape)

    def centres(self) -> tuple[FloatArray, FloatArray]:
        """``(xx, yy)`` of every cell centre, each of shape ``shape``."""
        ny, nx = self.shape
        r = self.resolution_m
        xs = self.origin[0] + (np.arange(nx) + 0.5) * r
        ys = self.origin[1] + (np.arange(ny) + 0.5) * r
        xx, yy = np.meshgrid(xs, ys)
        return xx, yy

    def cell_of(self, x: float, y: float) -> tuple[int, int] | None:
        """``(i, j)`` of the cell holding ``(x, y)``, or None outside the grid."""
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        j = math.floor((x - self.origin[0]) / self.resolution_m)
        i = math.floor((y - self.origin[1]) / self.resolution_m)
        ny, nx = self.shape
        if 0 <= i < ny and 0 <= j < nx:
            return i, j
        return None

    def centre(self, i: int, j: int) -> XY:
        """Centre of cell ``(i, j)`` (m)."""
        r = self.resolution_m
        return (self.origin[0] + (j + 0.5) * r, self.origin[1] + (i + 0.5) * r)


def blocking_distance_m(params: PlannerParams, margin_m: float) -> float:
    """``d_block = inflation_m + r/√2 + simplify_tol_m + margin_m`` (see module docstring)."""
    half_diag = params.resolution_m / math.sqrt(2.0)
    return params.inflation_m + half_diag + params.simplify_tol_m + margin_m


def cost_grid(d: FloatArray, params: PlannerParams, margin_m: float) -> FloatArray:
    """Costs from cell-centre distances ``d`` (m): ∞ below ``d_block``, soft band above."""
    d_block = blocking_distance_m(params, margin_m)
    soft = np.clip(1.0 - (d - d_block) / params.soft_m, 0.0, 1.0)
    costs = 1.0 + params.soft_weight * soft
    costs[~(d >= d_block)] = np.inf  # also NaN
    return np.asarray(costs, dtype=np.float64)


def plan_on_costs(
    grid: PlanningGrid, costs: FloatArray, start: XY, goal: XY, params: PlannerParams
) -> PlanResult:
    """Minimum-cost path from ``start`` to ``goal`` on ``costs`` (``shape`` of ``grid``)."""
    s = grid.cell_of(*start)
    g = grid.cell_of(*goal)
    if s is None or g is None:
        return PlanResult(PlanStatus.OUT_OF_BOUNDS)
    if not math.isfinite(costs[g]):
        return PlanResult(PlanStatus.GOAL_BLOCKED)
    escaped = False
    if not math.isfinite(costs[s]):
        free = _nearest_free(costs, s, params.start_escape_m / grid.resolution_m)
        if free is None:
            return PlanResult(PlanStatus.START_BLOCKED)
        s, escaped = free, True
    mcp = MCP_Geometric(costs, fully_connected=True)
    cum, _ = mcp.find_costs(starts=[s], ends=[g])
    total = float(cum[g])
    if not math.isfinite(total):
        return PlanResult(PlanStatus.NO_PATH)
    cells = [tuple(int(v) for v in c) for c in mcp.traceback(g)]
    pts = [start, *(grid.centre(i, j) for i, j in cells), goal]
    poses = simplify(pts, params.simplify_tol_m)
    return PlanResult(PlanStatus.OK, poses, total * grid.resolution_m, len(cells), escaped)


def _nearest_free(
    costs: FloatArray, cell: tuple[int, int], max_cells: float
) -> tuple[int, int] | None:
    blocked = ~np.isfinite(costs)
    if blocked.all():
        return None
    dist, idx = ndimage.distance_transform_edt(blocked, return_indices=True)
    i, j = cell
    if float(dist[i, j]) > max_cells:
        return None
    return int(idx[0][i, j]), int(idx[1][i, j])


def simplify(points: Sequence[XY], tol_m: float) -> tuple[XY, ...]:
    """Ramer–Douglas–Peucker simplification (shapely) keeping both ends; no repeated points."""
    dedup: list[XY] = []
    for p in points:
        if not dedup or p != dedup[-1]:
            dedup.append((float(p[0]), float(p[1])))
    if len(dedup) < 2:
        return (dedup[0], dedup[0]) if dedup else ()
    if len(dedup) == 2 or tol_m <= 0.0:
        return tuple(dedup)
    line = LineString(dedup).simplify(tol_m, preserve_topology=False)
    return tuple((float(x), float(y)) for x, y in line.coords)


class PlannerCore:
    """Keeps the map and zone distances on the planning grid; plans on demand.

    ``set_map`` samples the map field once per map; ``set_zones`` recomputes only
    the zone distances (exact, shapely) when the zone set changes.
    """

    def __init__(self, params: PlannerParams) -> None:
        self.params = params
        self.grid: PlanningGrid | None = None
        self._d_map: FloatArray | None = None
        self._d_zones: FloatArray | None = None
        self._margin_m = 0.0
        self._zone_key: object = ()
        self._zones: tuple[Zone, ...] = ()
        self._costs: FloatArray | None = None

    @property
    def has_map(self) -> bool:
        """True once a map was set."""
        return self._d_map is not None

    def set_map(self, field: DistanceField) -> None:
        """Use the obstacles of ``field`` (the planning grid covers ``field.bounds``)."""
        self.grid = PlanningGrid.covering(field.bounds, self.params.resolution_m)
        xx, yy = self.grid.centres()
        self._d_map = field.query_many(xx, yy)[0]
        self._margin_m = float(field.margin)
        self._d_zones = self._zone_distances(self._zones)
        self._costs = None

    def set_zones(self, zones: Sequence[Zone]) -> bool:
        """Use ``zones`` (all of them: the sender filters by time); True if the set changed."""
        key = zone_key(zones)
        if key == self._zone_key:
            return False
        self._zone_key = key
        self._zones = tuple(zones)
        self._d_zones = self._zone_distances(self._zones)
        self._costs = None
        return True

    def _zone_distances(self, zones: Sequence[Zone]) -> FloatArray | None:
        geoms = zone_geometry(zones)
        if self.grid is None or not geoms:
            return None
        xx, yy = self.grid.centres()
        union = shapely.union_all(geoms)
        return np.asarray(shapely.distance(union, shapely.points(xx, yy)), dtype=np.float64)

    def costs(self) -> FloatArray | None:
        """The current cost grid (None without a map)."""
        if self._d_map is None:
            return None
        if self._costs is None:
            d = self._d_map if self._d_zones is None else np.minimum(self._d_map, self._d_zones)
            self._costs = cost_grid(d, self.params, self._margin_m)
        return self._costs

    def plan(self, start: XY, goal: XY) -> PlanResult:
        """Plan from ``start`` to ``goal`` (map frame, m) on the current map and zones."""
        costs = self.costs()
        if costs is None or self.grid is None:
            return PlanResult(PlanStatus.NO_MAP)
        return plan_on_costs(self.grid, costs, start, goal, self.params)
