"""The simulated lidar, the unmapped obstacles and the truth with them and the footprint."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon, box

from safenav.footprint import footprint_of, parse_footprint
from sim.lidar import Lidar, cast, segments_of
from sim.obstacles import Obstacle, true_clearance
from sim.run import prepare, run
from sim.scenario import (
    LidarSpec,
    ObstacleSpec,
    builtin_scenario,
    load_scenario,
    scenario_from_dict,
)
from sim.world import TimedZone, World


def _random_world(rng: np.random.Generator) -> Polygon:
    parts = []
    for _ in range(int(rng.integers(3, 8))):
        c = rng.uniform(-4, 4, 2)
        k = int(rng.integers(3, 9))
        ang = np.sort(rng.uniform(0, 2 * math.pi, k))
        r = rng.uniform(0.1, 1.0, k)
        parts.append(Polygon(np.stack((c[0] + r * np.cos(ang), c[1] + r * np.sin(ang)), 1)))
    return shapely.union_all([p.buffer(0) for p in parts])


def test_rays_hit_what_shapely_says_they_hit() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        geom = _random_world(rng)
        origin = (float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)))
        if geom.contains(Point(origin)):
            continue
        angles = rng.uniform(-math.pi, math.pi, 50)
        got = cast(origin, angles, segments_of(geom), 6.0)
        for a, r in zip(angles, got, strict=True):
            ray = LineString([origin, (origin[0] + 6 * math.cos(a), origin[1] + 6 * math.sin(a))])
            hit = ray.intersection(geom)
            want = math.inf if hit.is_empty else Point(origin).distance(hit)
            assert (math.isinf(r) and math.isinf(want)) or r == pytest.approx(want, abs=1e-9)


def test_a_scan_sees_the_map_and_the_obstacles_where_they_are_within_its_noise() -> None:
    world = box(-5, -5, 5, 5).difference(box(-4.9, -4.9, 4.9, 4.9))  # a room's walls
    walker = Obstacle.of(
        ObstacleSpec(
            obstacle_id="p",
            circle=(2.0, -2.0, 0.25),
            path=[(2.0, -2.0), (2.0, 2.0)],
            speed_mps=1.0,
            start_s=1.0,
        )
    )
    spec = LidarSpec(beams=720, noise_m=0.01, range_max_m=8.0)
    lidar = Lidar(spec, world, [walker], seed=3)
    exact = Lidar(spec.model_copy(update={"noise_m": 0.0}), world, [walker], seed=3)
    for t, centre in ((0.0, (2.0, -2.0)), (3.0, (2.0, 0.0)), (9.0, (2.0, 2.0))):
        r = lidar.ranges(t, 0.0, 0.0, 0.3)
        r0 = exact.ranges(t, 0.0, 0.0, 0.3)
        assert np.all(np.abs(r - r0) <= 0.01 + 1e-12)
        pts = np.stack((r0 * np.cos(lidar.angles + 0.3), r0 * np.sin(lidar.angles + 0.3)), 1)
        d = np.hypot(pts[:, 0] - centre[0], pts[:, 1] - centre[1])
        # the walker's circle is a 64-gon: its edges are within r(1 − cos(π/64)) of it
        on_walker = (d <= 0.25 + 1e-9) & (d >= 0.25 * math.cos(math.pi / 64) - 1e-9)
        on_wall = np.abs(np.maximum(np.abs(pts[:, 0]), np.abs(pts[:, 1])) - 4.9) < 1e-9
        assert np.all(on_walker | on_wall)
        assert 5 < on_walker.sum() < 80  # the walker is seen, and hides part of the wall


def test_zones_are_flat_and_the_map_does_not_hold_the_obstacles() -> None:
    scn = load_scenario(builtin_scenario("aisle_pallet"))
    data = scn.model_dump(exclude={"source"})
    data["zones"] = [{"zone_id": "spill", "polygon": [[3, 2], [4, 2], [4, 3], [3, 3]]}]
    data["start"], data["goal"] = [0.8, 2.5], [2.0, 2.5]
    prep = prepare(scenario_from_dict(data))
    lidar = Lidar(prep.scenario.lidar, prep.world.obstacles, prep.obstacles, seed=0)  # type: ignore[arg-type]
    r = lidar.ranges(0.0, 2.0, 2.5, 0.0)
    ahead = r[len(r) // 2]  # beam at 0 rad: straight ahead, over the spill, to the pallet
    assert ahead == pytest.approx(6.4 - 2.0, abs=0.011)
    d, _ = prep.field.query(6.5, 2.4)  # inside the pallet: free space in the map's field
    assert d > 0.5


def test_an_obstacle_walks_its_path_and_stands_at_its_inner_points() -> None:
    ob = Obstacle.of(
        ObstacleSpec(
            obstacle_id="p",
            circle=(0.0, 0.0, 0.2),
            path=[(0, 0), (2, 0), (2, 1)],
            speed_mps=1.0,
            start_s=1.0,
            dwell_s=2.0,
        )
    )
    assert ob.offset(0.5) == (0.0, 0.0)
    assert ob.offset(2.0) == pytest.approx((1.0, 0.0))
    assert ob.offset(4.0) == pytest.approx((2.0, 0.0))  # standing 3 → 5 s
    assert ob.offset(5.5) == pytest.approx((2.0, 0.5))
    assert ob.offset(60.0) == pytest.approx((2.0, 1.0))  # stops at the end
    back = Obstacle.of(
        ObstacleSpec(
            obstacle_id="q",
            polygon=[(0, 0), (1, 0), (1, 1)],
            path=[(0, 0), (1, 0)],
            speed_mps=0.5,
            repeat="back_and_forth",
        )
    )
    assert back.offset(1.0)[0] == pytest.approx(0.5)
    assert back.offset(3.0)[0] == pytest.approx(0.5)  # on its way back
    assert back.offset(4.0)[0] == pytest.approx(0.0, abs=1e-12)


def test_the_truth_is_the_footprints_distance_at_the_true_pose() -> None:
    rng = np.random.default_rng(2)
    world = World(_random_world(rng), (-5, -5, 5, 5), 0.05)
    zone = TimedZone.of(
        __import__("safenav.messages", fromlist=["Zone"]).Zone(
            zone_id="z", polygon=[(-1, -1), (-0.5, -1), (-0.5, -0.5)], appear_s=2.0
        )
    )
    walker = Obstacle.of(
        ObstacleSpec(obstacle_id="p", circle=(3.0, 3.0, 0.3), path=[(3, 3), (-3, 3)], speed_mps=1.0)
    )
    fp = footprint_of(parse_footprint([[0.3, 0.1], [0.0, 0.25], [-0.2, 0.0], [0.1, -0.2]]))
    t = np.linspace(0.0, 6.0, 40)
    xs, ys = rng.uniform(-3, 3, 40), rng.uniform(-3, 3, 40)
    d, d_obs = true_clearance(world, [zone], [walker], fp, t, xs, ys, 0.7)
    for i in range(40):
        shape = fp.shape(float(xs[i]), float(ys[i]), 0.7)
        want_obs = shape.distance(walker.at(float(t[i])))
        want = min(shape.distance(world.obstacles), want_obs)
        if t[i] >= 2.0:
            want = min(want, shape.distance(zone.polygon))
        assert d_obs[i] == pytest.approx(want_obs, abs=1e-9)
        assert d[i] == pytest.approx(want, abs=1e-9)


def test_a_scenario_whose_lidar_is_noisier_than_its_source_fails_naming_it() -> None:
    scn = load_scenario(builtin_scenario("aisle_pallet"))
    data = scn.model_dump(exclude={"source"})
    data["lidar"]["noise_m"] = 0.05
    with pytest.raises(Exception, match=r"lidar\.noise_m"):
        scenario_from_dict(data)


@pytest.mark.parametrize("name", ["aisle_pallet", "fig1_person"])
def test_the_scan_keeps_the_robot_off_what_the_map_does_not_show(name: str) -> None:
    """In-process, one seed: reading only the map, the robot drives into the unmapped
    obstacle; with the scan source it does not."""
    scn = load_scenario(builtin_scenario(name))
    prep = prepare(scn)
    blind = run(prep, filter_spec=scn.filter.replace(sources=[]), seed=3)
    seeing = run(prep, seed=3)
    assert blind.min_obstacle_h_m is not None
    assert blind.min_obstacle_h_m < 0.0
    assert blind.summary()["obstacle_violation"]
    assert seeing.min_obstacle_h_m is not None
    assert seeing.min_obstacle_h_m > 0.0
    assert not seeing.violated
    assert seeing.source_stops == 0  # every scan in time
