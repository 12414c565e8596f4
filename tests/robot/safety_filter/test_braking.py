"""The braking check: its path model against the simulator's plant, and safety in closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, box

from robot.safety_filter import braking
from robot.safety_filter.braking import LagModel, clearance_m, motion_path, stopping_m
from robot.safety_filter.build import build_filter
from robot.safety_filter.config import FilterConfig
from robot.safety_filter.variants import gate
from safenav.errors import ConfigError
from safenav.field import DistanceField
from safenav.plantspec import FirstOrderLagSpec
from sim.plant import FirstOrderLag

EPS = 0.25
GAMMA = 0.29


def _sim_path(v0: np.ndarray, u: np.ndarray, model: LagModel, sub: int) -> np.ndarray:
    """The simulator's plant (``sub`` steps per period): u held for dt, then 0 until at rest."""
    plant = FirstOrderLag(model.tau_s, model.accel_max_mps2)
    plant.reset((0.0, 0.0))
    plant.velocity_mps = v0.copy()
    h = model.dt_s / sub
    pts = [plant.position_m.copy()]
    for _ in range(sub):
        plant.step(u, h)
        pts.append(plant.position_m.copy())
    for _ in range(20_000):
        plant.step(np.zeros(2), h)
        pts.append(plant.position_m.copy())
        if math.hypot(*plant.velocity_mps) < 1e-6:
            break
    return np.array(pts)


@pytest.mark.parametrize(("tau", "amax"), [(0.6, 0.3), (0.3, 1.0), (0.2, None), (0.0, 0.5)])
def test_motion_path_covers_the_simulated_plant_within_its_allowance(
    tau: float, amax: float | None
) -> None:
    """Every point the simulated robot passes (10 steps per period, as in the scenarios)
    lies within the allowance of the check's sampled path."""
    rng = np.random.default_rng(11)
    model = LagModel(0.1, tau, amax)
    for _ in range(40):
        v0 = rng.normal(size=2) * 0.3
        u = rng.normal(size=2) * 0.3
        path, length, sigma = motion_path(tuple(v0), tuple(u), model)
        sim = _sim_path(v0, u, model, 10)
        dist = np.min(
            np.hypot(sim[:, None, 0] - path[None, :, 0], sim[:, None, 1] - path[None, :, 1]), axis=1
        )
        allowance = 0.5 * sigma + braking.ALLOW_REL * length + braking.ALLOW_ABS_M
        assert float(np.max(dist)) <= allowance
        # and the check's path ends where the robot stops
        assert np.hypot(*(sim[-1] - path[-1])) <= braking.ALLOW_REL * length + braking.ALLOW_ABS_M


def test_stopping_distance_closed_forms() -> None:
    assert stopping_m(0.5, 0.6, 0.3) == pytest.approx(0.47, abs=0.005)  # robot_fig7's plant
    assert stopping_m(0.5, 0.0, 0.5) == pytest.approx(0.25)  # v²/2a
    assert stopping_m(0.5, 0.2, None) == pytest.approx(0.1)  # vτ
    assert stopping_m(0.5, 0.0, None) == 0.0  # single integrator


def _wall() -> tuple[DistanceField, object]:
    wall = [box(-1.0, -1.0, 11.0, 0.0)]
    bounds = (-1.0, -1.0, 11.0, 4.0)
    field = DistanceField.from_polygons(wall, bounds=bounds, resolution=0.1)
    obst = shapely.union_all([*wall, box(-2, -2, 12, 5).difference(box(*bounds))])
    return field, obst


def test_the_check_refuses_what_cannot_stop_in_time_and_accepts_what_can() -> None:
    field, _ = _wall()
    model = LagModel(0.1, 0.6, 0.3)
    stop = stopping_m(0.5, 0.6, 0.3)
    need = GAMMA + EPS + 0.05
    # heading at the wall at 0.5 m/s from just more / less than the braking path
    far = (5.0, need + stop + 0.05 + 0.05)
    near = (5.0, need + stop - 0.05)
    for xy, ok in ((far, True), (near, False)):
        c, _ = clearance_m(
            field, xy, (0.0, -0.5), eps_m=EPS, gamma_m=GAMMA, v_now=(0.0, -0.5), model=model
        )
        assert (c >= 0.0) is ok, (xy, c)
    # along the wall at the same height: accepted
    c, _ = clearance_m(
        field, near, (0.5, 0.0), eps_m=EPS, gamma_m=GAMMA, v_now=(0.5, 0.0), model=model
    )
    assert c >= 0.0


def test_gate_brakes_when_certified_and_steers_away_when_not() -> None:
    field, _ = _wall()
    model = LagModel(0.1, 0.6, 0.3)
    xy = (5.0, 0.8)  # too close to certify a 0.5 m/s approach
    toward = (0.0, -0.5)
    kw = {"eps_m": EPS, "gamma_m": GAMMA, "v_now": toward, "model": model}
    g = gate(field, xy, toward, **kw, certified_before=True)  # type: ignore[arg-type]
    assert g.u == (0.0, 0.0)
    assert g.certified
    # no certificate (e.g. a zone just appeared): the command that brakes hardest
    g = gate(field, xy, toward, **kw, certified_before=False)  # type: ignore[arg-type]
    # (with a_max = 0.3 m/s² every command ≤ 0.25 m/s brakes at the same limit: a tie,
    # broken towards the longer command)
    assert g.scale <= 0.5
    assert not g.certified
    # at rest inside the band, the filter's command away from the wall is applied, uncertified
    away = (0.0, 0.4)
    g = gate(
        field,
        (5.0, 0.5),
        away,
        eps_m=EPS,
        gamma_m=GAMMA,
        v_now=(0.0, 0.0),
        model=model,
        certified_before=False,
    )
    assert g.u == away
    assert not g.certified


def _approach(cfg: FilterConfig, tau: float, amax: float | None):
    """Drive at the wall (y ≤ 0) at 10 Hz through a lagged plant, estimate ε farther away."""
    field, obst = _wall()
    core = build_filter(
        cfg, FirstOrderLagSpec(model="first_order_lag", tau_s=tau, accel_max_mps2=amax), field
    )
    plant = FirstOrderLag(tau, amax)
    plant.reset((1.0, 2.5))
    min_h, certified = math.inf, []
    for _ in range(120):
        xh = plant.position_m + np.array((0.0, EPS))
        v = plant.velocity_mps
        res = core.step(float(xh[0]), float(xh[1]), (0.2, -0.5), v_now=(float(v[0]), float(v[1])))
        certified.append(res.certified)
        for _ in range(10):
            plant.step(res.u, 0.01)
            min_h = min(min_h, obst.distance(Point(plant.position_m)) - GAMMA)
    return min_h, float(plant.position_m[0]), certified


@pytest.mark.parametrize(("tau", "amax"), [(0.6, 0.3), (0.3, 1.0)])
def test_braking_check_keeps_a_robot_with_weak_brakes_safe_at_10hz(
    tau: float, amax: float | None
) -> None:
    """α = 2/s, V = 0.6 m/s, 10 Hz, the estimate ε farther from the wall than the robot.

    Plain "ball" violates (inertia); with the braking check every step is certified and
    the true h stays ≥ 0 (robot_fig7's brakes: a_max = 0.3 m/s² < α·V), and "ball" still
    moves along the wall."""
    cfg = FilterConfig(
        rate_hz=10.0, epsilon_m=EPS, beta=0.95, gamma_m=GAMMA, alpha_per_s=2.0, v_max_mps=0.6
    )
    plain_h, _, plain_cert = _approach(cfg.replace(constraint="ball"), tau, amax)
    assert plain_cert == [None] * len(plain_cert)  # no check, nothing claimed
    assert plain_h < 0.0  # the certified ball constraint alone: broken by the inertia
    opts = cfg.replace(latency_aware=True, braking=True)
    for o in (opts, opts.replace(constraint="ball")):
        h, x_end, cert = _approach(o, tau, amax)
        assert all(cert), cert.index(False)
        assert h >= 0.0
        if o.constraint == "ball":
            assert x_end > 2.5  # still moving along the wall (β = 0.95 cannot slide)


def test_braking_needs_a_speed_bound() -> None:
    with pytest.raises(ConfigError, match="v_max_mps: must be set"):
        FilterConfig.from_dict({"braking": True})


def _track(
    v0: np.ndarray, inputs: list[tuple[np.ndarray, float]], tau: float, amax: float | None
) -> np.ndarray:
    """Positions every 1 ms of the simulator's plant from the origin at velocity ``v0`` under
    ``(u, duration)`` pieces, then u = 0 until at rest (at most 20 s)."""
    plant = FirstOrderLag(tau, amax)
    plant.reset((0.0, 0.0))
    plant.velocity_mps = v0.copy()
    h = 1e-3
    pts = [plant.position_m.copy()]
    for u, duration in inputs:
        for _ in range(round(duration / h)):
            plant.step(u, h)
            pts.append(plant.position_m.copy())
    for _ in range(20_000):
        plant.step(np.zeros(2), h)
        pts.append(plant.position_m.copy())
        if math.hypot(*plant.velocity_mps) < 1e-7:
            break
    return np.array(pts)


def _speed_bounded(rng: np.random.Generator, v: float) -> np.ndarray:
    w = rng.normal(size=2)
    return w / np.linalg.norm(w) * rng.uniform(0.0, v)


@pytest.mark.parametrize(("tau", "amax"), [(0.6, 0.3), (0.3, 0.5), (0.2, None), (0.0, 0.5)])
def test_a_late_begin_from_an_aged_velocity_stays_within_the_switch_margin(
    tau: float, amax: float | None
) -> None:
    """Lemma 6 (docs/robust_constraint.md § 5c), numerically: the base applies the previous
    command for δ ≤ the latency, then u until the horizon H, then brakes, starting from the
    true velocity, which the filter knew only ``age`` s earlier; the modelled path (u from
    the measured velocity for H, then braking) is never further than the margin, at any
    time (random commands, velocities, delays and ages)."""
    rng = np.random.default_rng(int(tau * 10) + (0 if amax is None else int(amax * 100)))
    v_max, horizon, latency = 0.8, 0.15, 0.05
    model = LagModel(horizon, tau, amax)
    worst = 0.0
    for _ in range(40):
        age = float(rng.uniform(0.0, 0.1))
        delay = float(rng.uniform(0.0, latency))
        u_prev, u, u_before = (_speed_bounded(rng, v_max) for _ in range(3))
        v_meas = _speed_bounded(rng, v_max)
        # the velocity the filter measured, age s before its instant, then the plant ran on
        # under the command in force then: the true velocity at the filter's instant
        probe = FirstOrderLag(tau, amax)
        probe.reset((0.0, 0.0))
        probe.velocity_mps = v_meas.copy()
        for _ in range(round(age / 1e-3)):
            probe.step(u_before, 1e-3)
        v_true = probe.velocity_mps.copy()
        modelled = _track(v_meas, [(u, horizon)], tau, amax)
        actual = _track(v_true, [(u_prev, delay), (u, horizon - delay)], tau, amax)
        n = max(len(modelled), len(actual))
        a, b = (np.vstack([p, np.repeat(p[-1:], n - len(p), axis=0)]) for p in (modelled, actual))
        gap = float(np.max(np.linalg.norm(a - b, axis=1)))
        margin = braking.switch_margin_m(v_max, model, latency, age)
        assert gap <= margin + 1e-4, (gap, margin, age, delay)
        worst = max(worst, gap / margin if margin else 0.0)
    print(f"\nτ {tau} a_max {amax}: the largest gap is {worst:.2f} of the margin")
    assert worst > 0.05  # the cases come near the bound, not trivially far below it
