"""What ``safenav up`` checks before it starts any process: the files and the tasks.

A scenario that cannot run is refused with the reason, before the router or
any service starts (nothing to clean up, no log to read):

- every file it names: the map YAML and its image (a missing, unreadable or
  malformed file is a :class:`safenav.errors.MapError` naming the file, the
  field and the value, as the services would raise it later);
- every robot's start and goal: inside the map's box, not inside an obstacle,
  and joined by a path (the planner's own core on the map, with the stack's
  inflation: what the planner service will answer). With a scenario ``path:``
  (no planner) the start and goal are checked for the box and obstacles only.

Zones are not obstacles here: they appear later, and a goal a zone covers is
the scenario's point (the filter keeps the robot out, it ends ``stuck``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from safenav.errors import SafenavError
from services.planner.config import PlannerConfig
from services.planner.core import PlannerCore, PlanStatus
from services.static_map import StaticMap, load_static_map
from sim.scenario import RobotSpec, Scenario

#: What a planner status means, said to a user.
_REASONS = {
    PlanStatus.OUT_OF_BOUNDS: "the start or the goal lies outside the map",
    PlanStatus.START_BLOCKED: "the start is inside an obstacle (no free cell within reach)",
    PlanStatus.GOAL_BLOCKED: "the goal is inside an obstacle or closer to one than the"
    " planner's inflation",
    PlanStatus.NO_PATH: "no path joins the start and the goal",
}


def _point_problem(static: StaticMap, xy: tuple[float, float], gamma_m: float) -> str | None:
    """Why a robot cannot stand at ``xy`` (None: it can)."""
    xmin, ymin, xmax, ymax = static.bounds
    x, y = xy
    if not (xmin <= x <= xmax and ymin <= y <= ymax):
        return f"outside the map ({xmin:g}..{xmax:g} × {ymin:g}..{ymax:g} m)"
    d = float(static.field.query(x, y)[0])
    if d < gamma_m:
        inside = "inside an obstacle" if d <= 0.0 else f"{d:.2f} m from an obstacle"
        return f"{inside}: closer than the filter's γ = {gamma_m:g} m"
    return None


def check(scn: Scenario, tasks: Sequence[RobotSpec]) -> StaticMap:
    """Refuse ``scn`` with ``tasks`` if a file is bad or a task cannot be done; returns the
    loaded map.

    Raises:
        MapError: the map file or its image is missing, unreadable or malformed.
        SafenavError: a start or goal off the map, in an obstacle, or with no path.
    """
    base = Path(scn.source).parent if scn.source is not None else None
    static = load_static_map(scn.map, base_dir=base)
    gamma = scn.filter.gamma_m
    for task in tasks:
        for what, xy in (("start", task.start), ("goal", task.goal)):
            problem = _point_problem(static, xy, gamma)
            if problem is not None:
                raise SafenavError(
                    f"{task.name}: {what} ({xy[0]:g}, {xy[1]:g}) is {problem}; nothing started"
                )
    if scn.path is not None:  # the follower drives the scenario's path: no planner
        return static
    inflation = scn.stack.planner_inflation_m  # as the planner reads it (None: its default)
    config = PlannerConfig() if inflation is None else PlannerConfig(inflation_m=inflation)
    core = PlannerCore(config.params)
    core.set_map(static.field)
    for task in tasks:
        result = core.plan(task.start, task.goal)
        if not result.ok:
            reason = _REASONS.get(result.status, result.status.value)
            raise SafenavError(
                f"{task.name}: cannot reach the goal ({task.goal[0]:g}, {task.goal[1]:g}) from"
                f" ({task.start[0]:g}, {task.start[1]:g}): {reason} (planner inflation"
                f" {config.inflation_m:g} m); nothing started"
            )
    return static
