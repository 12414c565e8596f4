"""Fleets in one world (sim.run.run_fleet) and what they are judged by (sim.fleet_outcomes)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from app.up import EXIT_CODES, exit_code
from sim.experiments.monte_carlo import prepared_scenario, run_one, summarize, vary_fleet
from sim.fleet_outcomes import DeadlockRule, DeadlockWatch, separations
from sim.run import prepare, run_fleet
from sim.scenario import RobotSpec, Scenario, builtin_scenario, scenario_from_dict

pytestmark = [pytest.mark.timeout(300)]


def circle(n: int, *, eps: float = 0.15, **filt: Any) -> tuple[Scenario, list[RobotSpec]]:
    """n robots on a circle of radius 3 m, each going to the antipode (an open 10 m hall)."""
    robots = []
    for i in range(n):
        a = 2.0 * math.pi * i / n
        s = (3.0 * math.cos(a), 3.0 * math.sin(a))
        robots.append(RobotSpec(name=f"r{i + 1}", start=s, goal=(-s[0], -s[1])))
    loc = {"model": "random_walk", "epsilon_m": eps} if eps > 0 else {"model": "none"}
    scn = scenario_from_dict(
        {
            "name": "circle",
            "map": {"bounds": [-5, -5, 5, 5], "resolution_m": 0.1, "walls": False},
            "start": [0.0, 0.0],
            "goal": [1.0, 1.0],
            "filter": {"rate_hz": 10, "epsilon_m": eps, "beta": 0.0, "gamma_m": 0.2,
                       "alpha_per_s": 1.0, "v_max_mps": 0.5, "radius_m": 0.2, **filt},
            "follower": {"rate_hz": 10, "lookahead_m": 0.6, "speed_mps": 0.5,
                         "goal_tolerance_m": 0.1},
            "localization": loc,
            "run": {"rate_hz": 20, "max_time_s": 90, "seed": 1},
            "stack": {"planner_inflation_m": 0.2},
        },
        source="circle.yaml",
    )  # fmt: skip
    return scn, robots


@pytest.mark.parametrize("n", [4, 8])
def test_an_antipodal_circle_passes_through_without_a_collision_or_a_deadlock(n: int) -> None:
    scn, robots = circle(n)
    res = run_fleet(prepare(scn), robots)
    assert res.outcome == "reached", res.summary()
    assert res.collisions == []
    assert min(res.min_separation_m.values()) >= 0.0
    assert res.makespan_s is not None
    doc = res.summary()
    assert doc["awareness"] is True
    assert all(r["min_separation_m"] >= 0.0 and not r["collided"] for r in doc["robots"])


def test_blind_robots_collide_and_the_pairs_are_named() -> None:
    scn, robots = circle(4)
    res = run_fleet(prepare(scn), robots, aware=False)
    assert res.outcome == "violated"
    assert len(res.collisions) >= 2
    doc = res.summary()
    assert doc["awareness"] is False
    assert {tuple(c["robots"]) for c in doc["collisions"]} <= {
        (a.name, b.name) for i, a in enumerate(robots) for b in robots[i + 1 :]
    }
    assert all(c["min_separation_m"] < 0.0 for c in doc["collisions"])
    assert all(r["outcome"] == "violated" for r in doc["robots"] if r["collided"])


def test_without_the_side_preference_the_circle_deadlocks_and_says_so() -> None:
    scn, robots = circle(4, side_preference_rad=0.0)
    res = run_fleet(prepare(scn), robots)
    assert res.outcome == "deadlock", res.summary()
    assert res.deadlock == sorted(r.name for r in robots)
    assert res.collisions == []
    assert all(r.outcome == "deadlock" for r in res.robots.values())
    assert exit_code({"outcome": res.outcome}) == EXIT_CODES["deadlock"] == 3


def test_a_non_cooperative_robot_is_avoided_by_the_one_that_sees_it() -> None:
    """r2 drives straight through (it sees nobody); r1 takes the whole pair constraint."""
    scn, robots = circle(2)
    robots = [robots[0], robots[1].model_copy(update={"cooperative": False})]
    res = run_fleet(prepare(scn), robots)
    assert res.collisions == [], res.summary()
    assert res.robots["r2"].path_length_m == pytest.approx(6.0, abs=0.3)  # straight on
    assert res.robots["r1"].path_length_m > 6.3  # r1 went around it


def test_separations_and_collisions_come_from_the_true_positions() -> None:
    t = np.linspace(0.0, 1.0, 11)
    a = np.stack((t, np.zeros_like(t)), axis=1)
    b = np.stack((1.0 - t, np.full_like(t, 0.1)), axis=1)
    c = np.full((11, 2), 10.0)
    least, hits = separations(t, {"a": a, "b": b, "c": c}, {"a": 0.2, "b": 0.2, "c": 0.2})
    assert least["a"] == pytest.approx(0.1 - 0.4)
    assert least["c"] > 5.0
    assert [(h.a, h.b) for h in hits] == [("a", "b")]
    assert hits[0].t_s == pytest.approx(0.4)  # first closer than 0.4 m (0.224 m)
    assert hits[0].worst_t_s == pytest.approx(0.5)


def test_a_deadlock_is_a_still_group_some_of_it_away_from_its_goal() -> None:
    rule = DeadlockRule(speed_mps=0.02, window_s=2.0, link_m=1.0)
    names = ["a", "b", "c"]
    radii = dict.fromkeys(names, 0.2)

    def run(xy_of: Any, done: list[bool]) -> list[str] | None:
        w = DeadlockWatch(names, radii, rule)
        out = None
        for k in range(40):
            out = w.update(0.1 * k, np.array(xy_of(0.1 * k)), done) or out
        return out

    near = lambda t: [(0.0, 0.0), (0.6 + 0.001 * math.sin(20 * t), 0.0), (9.0, 9.0)]  # noqa: E731
    assert run(near, [False, False, False]) == ["a", "b"]  # a, b still (b trembles); c alone
    assert run(near, [True, True, False]) is None  # both arrived: nothing is stuck
    assert run(near, [True, False, False]) == ["a", "b"]  # b blocked by a, which stands
    moving = lambda t: [(0.0, 0.0), (0.6 + 0.3 * t, 0.0), (9.0, 9.0)]  # noqa: E731
    assert run(moving, [False, False, False]) is None
    apart = lambda _t: [(0.0, 0.0), (2.0, 0.0), (9.0, 9.0)]  # noqa: E731
    assert run(apart, [False, False, False]) is None  # still, but nobody in anybody's way


def test_a_monte_carlo_run_of_a_fleet_scenario_runs_its_fleet_per_seed() -> None:
    scn = str(builtin_scenario("fleet_cross"))
    a, b = (run_one(scn, "robust", s) for s in (0, 1))
    assert a["fleet"] == 4
    assert a["collisions"] == 0
    assert a["outcome"] == "reached"
    assert [r["start_xy_m"] for r in a["robots"]] != [r["start_xy_m"] for r in b["robots"]]
    rows = summarize([a, b])
    assert rows[0]["robots"] == 4
    assert rows[0]["collision_runs"] == 0
    assert rows[0]["deadlock_runs"] == 0
    assert rows[0]["min_separation_m"]["min"] >= 0.0
    prep = prepared_scenario(scn)
    assert vary_fleet(prep, 3) == vary_fleet(prep, 3)  # deterministic per seed
