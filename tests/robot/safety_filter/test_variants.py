"""Tests of the filter options beyond the paper against exact (shapely) geometry."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, Polygon, box

from robot.safety_filter.build import build_filter
from robot.safety_filter.config import FilterConfig, SafetyFilterConfig
from robot.safety_filter.core import SafetyFilterCore
from robot.safety_filter.rcbf import RcbfParams, SolveStatus, solve
from robot.safety_filter.variants import ball_constraints, inertia_drift_m, local_beta
from safenav.errors import ConfigError
from safenav.field import DistanceField
from safenav.plantspec import SINGLE_INTEGRATOR, FirstOrderLagSpec, SingleIntegratorSpec
from sim.plant import FirstOrderLag

EPS = 0.25
GAMMA = 0.29
#: Numerical tolerance of the true CBF condition (m/s): rounding of the field and the solver.
TOL_MPS = 1e-7
PARAMS = RcbfParams(epsilon=EPS, beta=0.95, gamma=GAMMA, alpha=1.0, v_max_mps=0.5)
#: The same filter as a configuration (what the builder takes).
CFG = FilterConfig(epsilon_m=EPS, beta=0.95, gamma_m=GAMMA, alpha_per_s=1.0, v_max_mps=0.5)


def make(
    field: DistanceField | None,
    plant: SingleIntegratorSpec | FirstOrderLagSpec = SINGLE_INTEGRATOR,
    cfg: FilterConfig = CFG,
    **options: Any,
) -> SafetyFilterCore:
    """The running filter of ``cfg`` with ``options`` on ``plant`` (the one builder)."""
    return build_filter(cfg.replace(**options), plant, field)


def lag(tau: float, amax: float | None) -> FirstOrderLagSpec:
    return FirstOrderLagSpec(model="first_order_lag", tau_s=tau, accel_max_mps2=amax)


def _true_condition(obst: Any, pts: np.ndarray, u: np.ndarray, p: RcbfParams) -> np.ndarray:
    """``∇h(x)·u + a·h(x)`` (m/s) at each point, with the exact nearest obstacle point."""
    lines = shapely.shortest_line(obst.boundary, shapely.points(pts))
    q = shapely.get_coordinates(lines).reshape(-1, 2, 2)[:, 0, :]
    v = pts - q
    dist = np.hypot(v[:, 0], v[:, 1])
    return (v @ u) / dist + p.alpha * (dist - p.gamma)


def _disc(rng: np.random.Generator, c: np.ndarray, r: float, k: int) -> np.ndarray:
    rad = r * np.sqrt(rng.uniform(0.0, 1.0, k))
    th = rng.uniform(0.0, 2.0 * math.pi, k)
    ring = np.linspace(0.0, 2.0 * math.pi, 200, endpoint=False)
    inner = np.stack((c[0] + rad * np.cos(th), c[1] + rad * np.sin(th)), axis=1)
    edge = np.stack((c[0] + r * np.cos(ring), c[1] + r * np.sin(ring)), axis=1)
    return np.concatenate((inner, edge))


def _corridor() -> tuple[DistanceField, Any]:
    """A 1.1 m corridor with flat walls (y ≤ 0 and y ≥ 1.1), 10 m long."""
    polys = [box(-1.0, -1.0, 11.0, 0.0), box(-1.0, 1.1, 11.0, 2.1)]
    bounds = (-1.0, -1.0, 11.0, 2.1)
    field = DistanceField.from_polygons(polys, bounds=bounds, resolution=0.1)
    obst = shapely.union_all([*polys, box(-2, -2, 12, 3).difference(box(*bounds))])
    return field, obst


def test_ball_moves_along_a_1_1m_corridor_where_beta_2_is_stuck() -> None:
    field, obst = _corridor()
    rng = np.random.default_rng(0)
    ball = make(field, constraint="ball")
    stuck = make(field, beta=2.0)
    for x in (2.0, 5.0, 8.0):
        for y in (0.55, 0.545, 0.555):
            res = ball.step(x, y, (0.5, 0.0))
            assert res.status is not SolveStatus.RELAXED
            assert res.u[0] >= 0.45  # a useful speed along the walls
            pts = _disc(rng, np.array((x, y)), EPS, 2000)
            assert np.min(_true_condition(obst, pts, res.u, PARAMS)) >= -TOL_MPS
            assert np.hypot(*stuck.step(x, y, (0.5, 0.0)).u) <= 0.01  # β = 2: ≈ 0


def test_ball_holds_the_true_cbf_condition_over_the_ball_in_random_worlds() -> None:
    rng = np.random.default_rng(7)
    bounds = (0.0, 0.0, 6.0, 6.0)
    p = dataclasses.replace(PARAMS, field_margin_m=1e-9)
    cases = relaxed = 0
    while cases < 300:
        polys = []
        for _ in range(int(rng.integers(3, 8))):
            c = rng.uniform(0.5, 5.5, 2)
            k = int(rng.integers(3, 7))
            ang = np.sort(rng.uniform(0.0, 2.0 * math.pi, k))
            rr = rng.uniform(0.2, 1.0) * rng.uniform(0.5, 1.0, k)
            poly = Polygon(np.stack((c[0] + rr * np.cos(ang), c[1] + rr * np.sin(ang)), axis=1))
            polys.append(poly.buffer(0) if rng.random() < 0.5 else poly.convex_hull)
        field = DistanceField.from_polygons(polys, bounds=bounds, resolution=0.1)
        obst = shapely.union_all([*polys, box(-1, -1, 7, 7).difference(box(*bounds))])
        core = make(field, constraint="ball")
        for _ in range(10):
            while True:  # an estimate near the robust boundary d = γ + ε, the ball in free space
                xh = rng.uniform(0.3, 5.7, 2)
                pt = Point(xh)
                if not obst.contains(pt) and 0.45 < obst.distance(pt) < 0.8:
                    break
            q = np.array(shapely.get_coordinates(shapely.shortest_line(obst.boundary, pt))[0])
            n = (xh - q) / np.linalg.norm(xh - q)
            u_ref = -n * rng.uniform(-0.2, 1.0) + np.array((-n[1], n[0])) * rng.normal()
            u_ref *= 0.5 / np.linalg.norm(u_ref)
            res = core.step(float(xh[0]), float(xh[1]), (float(u_ref[0]), float(u_ref[1])))
            cases += 1
            if res.status is SolveStatus.RELAXED:  # slack > 1e-9 m/s: no guarantee claimed
                relaxed += 1
                continue
            worst = np.min(_true_condition(obst, _disc(rng, xh, EPS, 2000), res.u, p))
            assert worst >= -TOL_MPS, (xh.tolist(), u_ref.tolist(), res)
    assert relaxed < 30  # the check is not vacuous


def test_default_options_reproduce_the_paper_filter_exactly() -> None:
    field, _ = _corridor()
    paper = dataclasses.replace(PARAMS, field_margin_m=field.margin)
    new = make(field)
    assert new.is_paper
    rng = np.random.default_rng(3)
    for _ in range(200):
        x, y = float(rng.uniform(0, 10)), float(rng.uniform(0.1, 1.0))
        u = (float(rng.normal()), float(rng.normal()))
        d, grad = field.query(x, y)
        a = solve(u, d, grad, paper)  # the paper's filter: one query, the closed form
        b = new.step(x, y, u, pose_age_s=0.3, v_now=(0.2, 0.1))
        assert a.u.tolist() == b.u.tolist()
        assert (a.slack, a.status, a.h, a.multiplier, a.residual) == (
            b.slack,
            b.status,
            b.h,
            b.multiplier,
            b.residual,
        )


def test_local_beta_is_zero_at_a_flat_wall_and_two_inside_a_1_1m_opening() -> None:
    field, _ = _corridor()
    assert local_beta(field, 5.0, 0.82, EPS) <= 1e-9  # the ball on one side of the ridge
    polys = [box(-1.0, -1.0, 11.0, 0.0)]
    wall = DistanceField.from_polygons(polys, bounds=(-1.0, -1.0, 11.0, 5.0), resolution=0.1)
    assert local_beta(wall, 5.0, 1.0, EPS) <= 1e-9
    assert local_beta(field, 5.0, 0.55, EPS) == pytest.approx(2.0)


def test_latency_aware_widens_the_ball_by_v_max_times_age() -> None:
    field, obst = _corridor()
    core = make(field, constraint="ball", latency_aware=True)
    # 0.2 s old at 0.5 m/s: the true robot may be 0.35 m away; near the wall that needs moving away.
    res = core.step(5.0, 0.7, (0.0, -0.5), pose_age_s=0.2)
    rng = np.random.default_rng(1)
    pts = _disc(rng, np.array((5.0, 0.7)), EPS + 0.5 * 0.2, 2000)
    if res.slack == 0.0:
        assert np.min(_true_condition(obst, pts, res.u, PARAMS)) >= -TOL_MPS
    fresh = make(field, constraint="ball").step(5.0, 0.7, (0.0, -0.5))
    assert res.u[1] > fresh.u[1]  # the late pose is treated more cautiously
    beta = make(field, latency_aware=True)
    ref = make(field, epsilon_m=EPS + 0.1)
    a = beta.step(5.0, 0.7, (0.3, -0.4), pose_age_s=0.2)
    b = ref.step(5.0, 0.7, (0.3, -0.4))
    assert a.u == pytest.approx(b.u, abs=1e-12)


@pytest.mark.parametrize(
    ("tau", "amax"), [(0.2, None), (0.2, 1.0), (0.0, 2.0), (0.05, 0.5), (0.3, 5.0)]
)
def test_inertia_drift_bounds_the_plants_deviation_from_u_dt(
    tau: float, amax: float | None
) -> None:
    rng = np.random.default_rng(5)
    dt = 0.1
    for _ in range(30):
        v0 = rng.normal(size=2) * 0.4
        u = rng.normal(size=2) * 0.4
        bound = inertia_drift_m(float(np.linalg.norm(v0 - u)), dt, tau, amax)
        for steps, rel, abs_m in ((1000, 1e-3, 1e-7), (10, 0.05, 1e-5)):
            # fine steps: the continuous plant; 10 steps: the simulator's discretisation
            plant = FirstOrderLag(tau, amax)
            plant.reset((0.0, 0.0))
            plant.velocity_mps = v0.copy()
            worst = 0.0
            for k in range(1, steps + 1):
                plant.step(u, dt / steps)
                worst = max(worst, float(np.linalg.norm(plant.position_m - u * dt * k / steps)))
            assert worst <= bound * (1 + rel) + abs_m


def _wall_run(cfg: FilterConfig, tau: float, amax: float | None) -> tuple[float, float]:
    """Drive at a wall (y ≤ 0) at 10 Hz through a lagged plant; estimate ε farther away.

    Returns (min true h over the run (m), final x (m)).
    """
    wall = [box(-1.0, -1.0, 11.0, 0.0)]
    bounds = (-1.0, -1.0, 11.0, 4.0)
    field = DistanceField.from_polygons(wall, bounds=bounds, resolution=0.1)
    obst = shapely.union_all([*wall, box(-2, -2, 12, 5).difference(box(*bounds))])
    core = build_filter(cfg, lag(tau, amax), field)
    plant = FirstOrderLag(tau, amax)
    plant.reset((1.0, 2.0))
    dt = 0.1
    min_h = math.inf
    for _ in range(100):
        xh = plant.position_m + np.array((0.0, EPS))
        v = plant.velocity_mps
        res = core.step(float(xh[0]), float(xh[1]), (0.2, -0.5), v_now=(float(v[0]), float(v[1])))
        for _ in range(10):
            plant.step(res.u, dt / 10)
            min_h = min(min_h, obst.distance(Point(plant.position_m)) - GAMMA)
    return min_h, float(plant.position_m[0])


@pytest.mark.parametrize(("tau", "amax"), [(0.3, 1.0), (0.2, None)])
def test_sampled_data_margin_keeps_a_robot_with_inertia_safe_at_10hz(
    tau: float, amax: float | None
) -> None:
    """α = 2/s, v_max = 0.5 m/s (a_max ≥ α·v_max): plain "ball" violates, the margin does not."""
    cfg = CFG.replace(alpha_per_s=2.0, rate_hz=10.0)
    plain_h, _ = _wall_run(cfg.replace(constraint="ball"), tau, amax)
    opts = cfg.replace(constraint="ball", sampled_data=True)
    safe_h, x_end = _wall_run(opts, tau, amax)
    assert plain_h < 0.0
    assert safe_h >= 0.0
    assert x_end > 2.5  # it still moves along the wall
    beta_h, _ = _wall_run(opts.replace(constraint="beta"), tau, amax)
    assert beta_h >= 0.0


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"constraint": "cone"}, "constraint"),
        ({"ball_samples": 2}, "ball_samples"),
        ({"ball_samples": 257}, "ball_samples"),
        ({"latency_aware": True, "v_max_mps": None}, "v_max_mps"),
        ({"braking": True, "v_max_mps": None}, "v_max_mps"),
        ({"sampled_data": True, "v_max_mps": None}, "v_max_mps"),
        ({"backend": "osqp", "constraint": "ball"}, "backend"),
        ({"plant": {"model": "first_order_lag", "tau_s": -1.0}}, "plant.tau_s"),
        ({"plant": {"model": "first_order_lag", "tau_s": 0.2, "accel_max_mps2": 0.0}},
         "plant.accel_max_mps2"),
        ({"backend": "osqp", "sampled_data": True,
          "plant": {"model": "first_order_lag", "tau_s": 0.3}}, "backend"),
    ],
)  # fmt: skip
def test_options_are_validated_naming_the_field(changes: dict[str, Any], field: str) -> None:
    data = {**CFG.model_dump(), **changes}
    with pytest.raises(ConfigError, match=f"cfg.yaml: {field}: ") as err:
        SafetyFilterConfig.from_dict(data, source="cfg.yaml")
    assert err.value.field == field
    if "plant" not in changes:  # the filter section alone (a scenario's filter:)
        with pytest.raises(ConfigError, match=field):
            FilterConfig.from_dict(data, source="cfg.yaml")


def test_the_builder_refuses_an_option_the_plant_cannot_run() -> None:
    cfg = CFG.replace(backend="osqp", sampled_data=True)
    build_filter(cfg, SINGLE_INTEGRATOR, None)  # no lag: the β margins only, osqp solves them
    with pytest.raises(ConfigError, match=r"filter\.backend"):
        build_filter(cfg, lag(0.3, None), None)


def test_variant_step_never_raises_and_stops_on_bad_input() -> None:
    field, _ = _corridor()
    core = make(field, constraint="ball", latency_aware=True)
    assert core.step(5.0, 0.55, (math.nan, 0.0)).status is SolveStatus.INVALID_INPUT
    assert core.step(5.0, 0.55, (0.1, 0.0), pose_age_s=math.inf).status is (
        SolveStatus.INVALID_INPUT
    )
    assert core.step(math.nan, 0.55, (0.1, 0.0)).status is SolveStatus.INVALID_INPUT
    res = core.step(5.0, 0.55, (0.1, 0.0), v_now=(math.nan, 1.0))
    assert np.all(np.isfinite(res.u))


def test_ball_constraints_are_one_half_plane_per_wall_in_a_corridor() -> None:
    field, _ = _corridor()
    bc = ball_constraints(field, 5.0, 0.55, EPS, PARAMS)
    assert bc.n_vertices == 0
    assert len(bc.b) == 2  # the two walls, after removing duplicates
