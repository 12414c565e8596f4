"""Where the robots of a fleet start and go: the scenario's ``robots:`` list, or N placed.

:func:`place_robots` draws N starts and goals in the free space of a
scenario's map, deterministically from the seed: each at least
``monte_carlo.min_clearance_m`` from every obstacle and every zone the
scenario will report (exact geometry), starts
and goals at least ``2·γ + clearance`` apart from each other (the robots do
not see each other), and a goal the planner can reach from its start on the
map. :func:`fleet` gives a scenario's fleet: its ``robots:`` list, N placed
robots, or the one robot of ``start``/``goal``.
"""

from __future__ import annotations

import math

import numpy as np

from safenav.errors import ConfigError, SafenavError
from sim.run import Prepared, plan_path, prepare
from sim.scenario import RobotSpec, Scenario

#: Draws per robot before the placement gives up.
_TRIES = 400
#: The shortest trip a placed robot is given (m).
MIN_TRIP_M = 2.0


def place_robots(prep: Prepared, n: int, seed: int) -> list[RobotSpec]:
    """``n`` robots ``r1 … rn`` on free, separated starts and reachable goals (see module)."""
    if n < 1:
        raise ConfigError("must be >= 1", field="--robots", value=n)
    scn = prep.scenario
    rng = np.random.default_rng([seed, 0xF1EE7])
    # the free space at every time: clear of the map and of every zone it will report
    space = prep.world.with_zones([z.polygon for z in prep.zones])
    x0, y0, x1, y1 = space.bounds
    clearance = scn.monte_carlo.min_clearance_m
    apart = 2.0 * scn.filter.gamma_m + clearance
    taken: list[tuple[float, float]] = []

    def free_point() -> tuple[float, float] | None:
        for _ in range(_TRIES):
            p = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)))
            d = float(space.true_distance(np.array([p[0]]), np.array([p[1]]))[0])
            if d >= clearance and all(math.dist(p, q) >= apart for q in taken):
                return p
        return None

    def task(name: str) -> RobotSpec | None:
        for _ in range(_TRIES):
            start, goal = free_point(), free_point()
            if start is None or goal is None:
                return None
            if math.dist(start, goal) < MIN_TRIP_M:
                continue
            try:
                plan_path(prep, start, goal)
            except SafenavError:
                continue
            taken.extend((start, goal))
            return RobotSpec(name=name, start=start, goal=goal)
        return None

    robots: list[RobotSpec] = []
    for i in range(n):
        r = task(f"r{i + 1}")
        if r is not None:
            robots.append(r)
        else:
            raise ConfigError(
                f"found room for only {len(robots)} robot(s) in {scn.name}'s free space"
                f" (each start and goal {clearance:g} m from obstacles, {apart:g} m apart)",
                field="--robots",
                value=n,
            )
    return robots


def fleet(scn: Scenario, n: int | None = None, *, robot: str = "r1") -> list[RobotSpec]:
    """The robots a run of ``scn`` drives: ``n`` placed from the seed, else the scenario's
    ``robots:`` list, else the one robot ``robot`` from ``start`` to ``goal``."""
    if n is not None:
        return place_robots(prepare(scn), n, scn.run.seed)
    if scn.robots:
        return list(scn.robots)
    return [RobotSpec(name=robot, start=scn.start, goal=scn.goal)]
