"""Planner core: cost grid from the distance field, MCP path, clearance, replanning."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry

from safenav.mapspec import MapSpec, spec_shapes
from safenav.messages import Zone
from services.planner.core import PlannerCore, PlannerParams, PlanResult, PlanStatus
from services.static_map import load_static_map

START, GOAL = (1.0, 1.0), (5.0, 1.0)
PARAMS = PlannerParams(resolution_m=0.05, inflation_m=0.3)


def _zone(zid: str, x0: float, y0: float, x1: float, y1: float) -> Zone:
    return Zone(zone_id=zid, polygon=[(x0, y0), (x1, y0), (x1, y1), (x0, y1)])


@pytest.fixture
def spec(room_map: dict[str, object]) -> MapSpec:
    return MapSpec.model_validate(room_map)


@pytest.fixture
def core(spec: MapSpec) -> PlannerCore:
    c = PlannerCore(PARAMS)
    c.set_map(load_static_map(spec).field)
    return c


def _obstacles(spec: MapSpec, zones: list[Zone] = []) -> BaseGeometry:  # noqa: B006
    assert spec.bounds is not None
    return shapely.union_all(
        [*spec_shapes(spec, spec.bounds), *(Polygon(z.polygon) for z in zones)]
    )


def _clearance(result: PlanResult, obstacles: BaseGeometry) -> float:
    line = LineString(result.poses)
    pts = [line.interpolate(s) for s in np.arange(0.0, line.length, 0.005)]
    return float(np.min(shapely.distance(obstacles, pts)))


def test_path_joins_start_and_goal_keeping_the_inflation_clearance(
    core: PlannerCore, spec: MapSpec
) -> None:
    result = core.plan(START, GOAL)
    assert result.status is PlanStatus.OK
    assert result.poses[0] == START
    assert result.poses[-1] == GOAL
    assert 2 < len(result.poses) < 20  # simplified, not one pose per cell
    assert _clearance(result, _obstacles(spec)) >= PARAMS.inflation_m
    assert max(y for _, y in result.poses) > 2.6  # over the wall through the gap


def test_replans_around_a_new_zone(core: PlannerCore, spec: MapSpec) -> None:
    before = core.plan(START, GOAL)
    zone = _zone("crate", 4.0, 2.0, 4.6, 2.8)  # on the old path, right of the wall
    assert _clearance(before, _obstacles(spec, [zone])) < PARAMS.inflation_m
    assert core.set_zones([zone]) is True
    assert core.set_zones([zone]) is False  # same set: nothing to do
    after = core.plan(START, GOAL)
    assert after.status is PlanStatus.OK
    assert _clearance(after, _obstacles(spec, [zone])) >= PARAMS.inflation_m


def test_no_path_when_a_zone_closes_the_gap(core: PlannerCore) -> None:
    core.set_zones([_zone("gate", 2.8, 2.5, 3.2, 4.0)])
    assert core.plan(START, GOAL).status is PlanStatus.NO_PATH
    core.set_zones([])
    assert core.plan(START, GOAL).ok


def test_blocked_goal_outside_point_and_missing_map_are_reported() -> None:
    spec = MapSpec(bounds=(0.0, 0.0, 4.0, 4.0), polygons=(((1.5, 1.5), (2.5, 1.5), (2.0, 2.5)),))
    core = PlannerCore(PARAMS)
    assert core.plan((0.5, 0.5), (3.5, 3.5)).status is PlanStatus.NO_MAP
    core.set_map(load_static_map(spec).field)
    assert core.plan((0.5, 0.5), (2.0, 1.8)).status is PlanStatus.GOAL_BLOCKED
    assert core.plan((0.5, 0.5), (9.0, 1.0)).status is PlanStatus.OUT_OF_BOUNDS


def test_a_start_inside_the_inflation_band_first_leaves_it(core: PlannerCore) -> None:
    start = (2.8, 1.0)  # 0.1 m from the wall
    result = core.plan(start, (1.0, 3.0))
    assert result.status is PlanStatus.OK
    assert result.escaped_start
    assert result.poses[0] == start


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="resolution_m"):
        PlannerParams(resolution_m=0.0)
    with pytest.raises(ValueError, match="inflation_m"):
        PlannerParams(inflation_m=float("nan"))
