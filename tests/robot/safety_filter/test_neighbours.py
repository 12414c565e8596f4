"""The pair constraint checked numerically (docs/robust_constraint.md §10).

Random pairs of robots: both true positions drawn anywhere in what each robot may know
of them (the estimate within ε of where the robot was when it was taken, the robot
having moved at most V since: its own pose's age, the other's announcement's age), both
filters given exactly what they would be given (each its own estimate and the other's
aged announcement), their commands held over the horizon H the filter certifies. The
true separation must keep ``h(t) ≥ e^{−a t}·h(0)`` (so never below the two radii) over
the held period whenever the hypothesis holds (no slack): a cooperative pair each
taking its half, a non-cooperative neighbour driving anywhere at its V. The same draws
with the announcement's age withheld from the filter, or without the pair rows at all,
break it: the test can fail.

On a lag plant with the braking check: a command the check applies keeps the robot's
whole path (held, then braked, integrated by the simulator's plant from any true start)
apart from every point a cooperative neighbour's own certified path can reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from shapely.geometry import box

from robot.safety_filter import warmup
from robot.safety_filter.build import build_filter
from robot.safety_filter.config import FilterConfig
from robot.safety_filter.core import SafetyFilterCore
from robot.safety_filter.neighbours import NEIGHBOUR_COLUMNS, Heard, NeighbourTable
from safenav.field import DistanceField
from safenav.messages import Announcement, DiscFootprint
from safenav.plantspec import SINGLE_INTEGRATOR, FirstOrderLagSpec
from sim.plant import FirstOrderLag, advance

pytestmark = [pytest.mark.timeout(600)]

#: An empty 40 m hall (one far obstacle): the field rows never bind near the robots.
FIELD = DistanceField.from_polygons(
    [box(18.0, 18.0, 19.0, 19.0)], bounds=(-20.0, -20.0, 20.0, 20.0), resolution=0.25
)


@pytest.fixture(scope="module", autouse=True)
def _compiled() -> None:
    warmup.warm_up()


def _in_disc(rng: np.random.Generator, radius: float) -> np.ndarray:
    """A point of the disc of ``radius`` about 0 (one in four on its circle)."""
    r = radius if rng.random() < 0.25 else radius * math.sqrt(rng.random())
    t = rng.uniform(0.0, 2.0 * math.pi)
    return np.array((r * math.cos(t), r * math.sin(t)))


@dataclass
class Robot:
    """One robot of a drawn pair: its config, the truth now and what is known of it."""

    config: FilterConfig
    x: np.ndarray  # true position now
    own_age: float  # the age of its own estimate
    xhat: np.ndarray  # its own estimate (taken own_age ago)

    @property
    def radius(self) -> float:
        return self.config.radius

    def announced(self, rng: np.random.Generator, age: float) -> tuple[np.ndarray, float]:
        """What another robot holds of this one: an estimate taken ``age`` ago (true within
        ε then; the robot moved at most V since) and that age."""
        v = float(self.config.v_max_mps or 0.0)
        past = self.x + _in_disc(rng, v * age)
        return past + _in_disc(rng, self.config.epsilon_m), age

    def row(self, rng: np.random.Generator, age: float, *, cooperative: bool) -> np.ndarray:
        at, a = self.announced(rng, age)
        return np.array(
            [[at[0], at[1], self.config.epsilon_m, a, self.config.v_max_mps, self.radius,
              1.0 if cooperative else 0.0, self.config.path_bound_m(SINGLE_INTEGRATOR)]]
        )  # fmt: skip


def _robot(rng: np.random.Generator, x: np.ndarray, **cfg: object) -> Robot:
    eps = float(rng.choice([0.0, 0.15, 0.25]))
    config = FilterConfig(
        epsilon_m=eps,
        beta=float(rng.choice([0.0, 0.95])),
        gamma_m=0.29,
        alpha_per_s=float(rng.uniform(0.5, 3.0)),
        v_max_mps=float(rng.uniform(0.3, 0.8)),
        rate_hz=10.0,
        radius_m=float(rng.uniform(0.15, 0.35)),
        neighbours=True,
        side_preference_rad=float(rng.choice([0.0, 0.6])),
        **cfg,
    )
    age = float(rng.uniform(0.0, 0.1))
    v = float(config.v_max_mps or 0.0)
    xhat = x + _in_disc(rng, v * age) + _in_disc(rng, eps)
    return Robot(config, x, age, xhat)


def _toward(
    rng: np.random.Generator, a: np.ndarray, b: np.ndarray, v: float
) -> tuple[float, float]:
    """A reference from a heading near b at up to v."""
    d = b - a
    t = math.atan2(d[1], d[0]) + float(rng.normal(0.0, 0.5))
    s = v * float(rng.uniform(0.3, 1.0))
    return (s * math.cos(t), s * math.sin(t))


def _holds(
    xi: np.ndarray,
    xj: np.ndarray,
    ui: np.ndarray,
    uj: np.ndarray,
    *,
    radii: float,
    a: float,
    horizon: float,
) -> float:
    """The smallest ``h(t) − e^{−a t}h(0)`` over the held period (m), h = separation − radii."""
    t = np.linspace(0.0, horizon, 400)
    p = (xi - xj)[None, :] + (ui - uj)[None, :] * t[:, None]
    h = np.hypot(p[:, 0], p[:, 1]) - radii
    return float(np.min(h - np.exp(-a * t) * h[0]))  # fmt: skip


def _step(
    core: SafetyFilterCore, r: Robot, u_ref: tuple[float, float], rows: np.ndarray
) -> tuple[np.ndarray, float]:
    res = core.step(float(r.xhat[0]), float(r.xhat[1]), u_ref, pose_age_s=r.own_age,
                    neighbours=rows)  # fmt: skip
    return np.asarray(res.u), float(res.slack)


def _draw_pair(rng: np.random.Generator) -> tuple[Robot, Robot]:
    xi = rng.uniform(-3.0, 3.0, 2)
    ri = _robot(rng, xi)
    ang = rng.uniform(0.0, 2.0 * math.pi)
    rj_radius_guess = 0.35
    gap = ri.radius + rj_radius_guess + float(rng.uniform(0.0, 1.8))
    xj = xi + gap * np.array((math.cos(ang), math.sin(ang)))
    rj = _robot(rng, xj)
    return ri, rj


def _cooperative_trials(
    n: int, *, withhold_age: bool = False, aware: bool = True, max_age_s: float = 0.4
) -> tuple[int, int, float]:
    """(pairs where neither relaxed, pairs where the bound broke, the worst margin)."""
    rng = np.random.default_rng(20)
    held = broke = 0
    worst = math.inf
    for _ in range(n):
        ri, rj = _draw_pair(rng)
        radii = ri.radius + rj.radius
        if float(np.hypot(*(ri.x - rj.x))) - radii < 0.0:
            continue  # not a safe start
        ci = build_filter(ri.config if aware else ri.config.replace(neighbours=False), field=FIELD)
        cj = build_filter(rj.config if aware else rj.config.replace(neighbours=False), field=FIELD)
        a_ij, a_ji = float(rng.uniform(0.0, max_age_s)), float(rng.uniform(0.0, max_age_s))
        row_j = rj.row(rng, a_ij, cooperative=True)  # what i holds of j
        row_i = ri.row(rng, a_ji, cooperative=True)  # what j holds of i
        if withhold_age:
            row_j[0, NEIGHBOUR_COLUMNS.index("age_s")] = 0.0
            row_i[0, NEIGHBOUR_COLUMNS.index("age_s")] = 0.0
        ui, si = _step(
            ci, ri, _toward(rng, ri.xhat, rj.xhat, float(ri.config.v_max_mps or 0)), row_j
        )
        uj, sj = _step(
            cj, rj, _toward(rng, rj.xhat, ri.xhat, float(rj.config.v_max_mps or 0)), row_i
        )
        if si > 0.0 or sj > 0.0:
            continue  # the hypothesis (no slack) fails: nothing is claimed
        held += 1
        # each enforces its half of its own α·h: ḣ ≥ −(a_i + a_j)/2 · h
        a = 0.5 * (ri.config.alpha_per_s + rj.config.alpha_per_s)
        m = _holds(ri.x, rj.x, ui, uj, radii=radii, a=a, horizon=ri.config.horizon_s)
        worst = min(worst, m)
        broke += m < -1e-9
    return held, broke, worst


@pytest.mark.parametrize("max_age_s", [0.4, 1.5])
def test_a_cooperative_pair_keeps_its_separation_over_the_held_period(max_age_s: float) -> None:
    held, broke, worst = _cooperative_trials(3000, max_age_s=max_age_s)
    assert held >= 500, held  # enough draws meet the hypothesis
    assert broke == 0, (broke, worst)


def test_the_same_draws_break_the_bound_without_the_age_or_without_the_pair_rows() -> None:
    _, broke_age, _ = _cooperative_trials(3000, withhold_age=True, max_age_s=1.5)
    _, broke_blind, _ = _cooperative_trials(3000, aware=False)
    assert broke_age > 0
    assert broke_blind > 100


def test_against_a_non_cooperative_robot_the_filter_takes_it_all() -> None:
    """j does not run the filter: it drives anywhere at up to its V (straight at i, or any
    other way); i alone keeps the pair apart."""
    rng = np.random.default_rng(21)
    held = broke = 0
    for _ in range(3000):
        ri, rj = _draw_pair(rng)
        radii = ri.radius + rj.radius
        if float(np.hypot(*(ri.x - rj.x))) - radii < 0.0:
            continue
        ci = build_filter(ri.config, field=FIELD)
        row_j = rj.row(rng, float(rng.uniform(0.0, 0.4)), cooperative=False)
        ui, si = _step(
            ci, ri, _toward(rng, ri.xhat, rj.xhat, float(ri.config.v_max_mps or 0)), row_j
        )
        if si > 0.0:
            continue
        held += 1
        vj = float(rj.config.v_max_mps or 0.0)
        at_i = (ri.x - rj.x) / float(np.hypot(*(ri.x - rj.x)))
        for uj in (vj * at_i, _in_disc(rng, vj), vj * _in_disc(rng, 1.0)):
            a, hold = ri.config.alpha_per_s, ri.config.horizon_s
            m = _holds(ri.x, rj.x, ui, uj, radii=radii, a=a, horizon=hold)
            broke += m < -1e-9
    assert held >= 500, held
    assert broke == 0


LAG = FirstOrderLagSpec(model="first_order_lag", tau_s=0.4, accel_max_mps2=0.8)


def test_with_the_braking_check_a_lag_robot_keeps_clear_of_a_cooperative_neighbours_path() -> None:
    """A command the check applies (certified, from a passing check): the simulated plant's
    whole path (held for H, then braked to a stop) from any true start keeps the two radii
    from every point the neighbour can reach under its own certified path."""
    rng = np.random.default_rng(22)
    applied = moving = 0
    for _ in range(600):
        ri, rj = _draw_pair(rng)
        cfg = ri.config.replace(constraint="ball", braking=True, latency_aware=True, beta=0.0)
        core = build_filter(cfg, LAG, FIELD)
        core.brake_certified = False  # no certificate to fall back on: a passing check only
        age_j = float(rng.uniform(0.0, 0.4))
        at, _ = rj.announced(rng, age_j)
        path_j = rj.config.path_bound_m(LAG)
        row = np.array([[at[0], at[1], rj.config.epsilon_m, age_j, rj.config.v_max_mps,
                         rj.radius, 1.0, path_j]])  # fmt: skip
        v_now = _in_disc(rng, 0.8 * float(cfg.v_max_mps or 0.0))
        u_ref = _toward(rng, ri.xhat, at, float(cfg.v_max_mps or 0.0))
        res = core.step(float(ri.xhat[0]), float(ri.xhat[1]), u_ref, pose_age_s=ri.own_age,
                        v_now=(float(v_now[0]), float(v_now[1])), neighbours=row)  # fmt: skip
        if not res.certified:
            continue
        applied += 1
        moving += float(np.hypot(*res.u)) > 0.0
        # the true i: anywhere the filter's ε' allows, with the velocity it measured
        plant = FirstOrderLag(tau_s=LAG.tau_s, accel_max_mps2=LAG.accel_max_mps2)
        start = ri.xhat + _in_disc(rng, cfg.epsilon_m + float(cfg.v_max_mps or 0) * ri.own_age)
        plant.reset((float(start[0]), float(start[1])))
        plant.velocity_mps = v_now.copy()
        pts = [plant.position_m.copy()]
        for _k in range(round(cfg.horizon_s / 0.01)):
            advance(plant, np.asarray(res.u), 0.01, 0.01)
            pts.append(plant.position_m.copy())
        for _k in range(1000):  # braking until it stands (10 s)
            advance(plant, np.zeros(2), 0.01, 0.01)
            pts.append(plant.position_m.copy())
        path_i = np.array(pts)
        # every point j may reach: its true position now (within ε_j + V_j·age of the
        # announcement) and up to path_j from there
        reach_j = rj.config.epsilon_m + float(rj.config.v_max_mps or 0) * age_j + path_j
        d = np.hypot(path_i[:, 0] - at[0], path_i[:, 1] - at[1]) - reach_j
        assert float(d.min()) >= ri.radius + rj.radius - 1e-9, (d.min(), res)
    assert applied >= 100, applied
    assert moving >= 50, moving


def test_the_table_ages_announcements_and_names_who_is_missing() -> None:
    table = NeighbourTable("r1", ("r1", "r2", "r3"), timeout_s=0.5, capacity=2)
    assert table.missing(0.0) == ["r2", "r3"]  # never heard: a stop
    msg = Announcement(x_m=1.0, y_m=0.0, epsilon_m=0.1, pose_age_s=0.05, v_max_mps=0.5,
                       footprint=DiscFootprint(radius_m=0.2), cooperative=True, path_m=0.1,
                       stamp_s=9.0)  # fmt: skip
    assert table.hear("r2", Heard.of(msg, 10.0)) is True
    assert table.hear("r2", Heard.of(msg, 10.1)) is False  # not new
    assert table.hear("r1", Heard.of(msg, 10.0)) is False  # itself: ignored
    table.hear("r3", Heard.of(msg.model_copy(update={"x_m": 5.0}), 10.0))
    table.hear("r4", Heard.of(msg.model_copy(update={"x_m": 2.0}), 10.2))  # not listed: counts
    assert table.missing(10.3) == []
    assert table.missing(10.65) == ["r2", "r3"]  # older than 0.5 s by arrival
    n = table.fill(10.3, 0.0, 0.0)
    assert n == 2  # the two nearest
    rows = table.rows[:n]
    assert rows[:, 0].tolist() == [1.0, 2.0]
    age = NEIGHBOUR_COLUMNS.index("age_s")
    assert rows[0, age] == pytest.approx(0.05 + 0.2)  # its age when sent + since arrival
    table.check_stamps = True  # shared clocks: the stamp says 1.3 s since sending
    table.fill(10.3, 0.0, 0.0)
    assert table.rows[0, age] == pytest.approx(0.05 + 1.3)
