"""The in-process closed loop: plant, localization error, follower, filter.

Deterministic per seed and faster than real time. Each component runs at its
own rate on the simulation's step grid (zero-order hold in between): the
filter and the follower every ``round(sim_rate / rate)`` steps.

Outcomes (precise definitions, used everywhere):

- **violated** — at some simulation step the *true* position had
  ``h_true(x) = dist(x, obstacles) − γ < 0`` (exact geometry). This wins over
  the others: a run that violated and then reached the goal is ``violated``.
- **reached** — the robot declared arrival: ``‖x̂ − goal‖ ≤ goal_tolerance``
  (the robot only knows ``x̂``), with no violation.
- **stuck** — neither, because the true position stayed within
  ``stuck_distance_m`` of one point for ``stuck_window_s`` seconds, or
  ``max_time_s`` ran out.

The truth includes the forbidden zones active at each step
(:func:`sim.world.true_distance_at`). The filter's field is swapped whole
at each zone event (appear/expire): :func:`prepare` builds the field of
every active zone set of the scenario's timeline once. The plant is the
scenario's ``plant`` (ideal single integrator or first-order lag with an
acceleration limit). With ``run.pose_latency_s = L`` the follower and the
filter see the estimate of ``L`` seconds ago (its age ``L`` is passed to
the filter). ``path: null`` is planned from the map (no zones: the plan is
made before any zone is reported) with :mod:`services.planner.core`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from dataclasses import field as dc_field
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from robot.path_follower.core import PathFollower
from robot.safety_filter.build import build_filter
from robot.safety_filter.config import FilterConfig
from robot.safety_filter.core import SafetyFilterCore
from robot.safety_filter.neighbours import NEIGHBOUR_COLUMNS
from robot.safety_filter.rcbf import FilterResult
from safenav.errors import ConfigError, SafenavError
from safenav.field import DistanceField
from safenav.footprint import Footprint, PointFootprint
from services.planner.core import PlannerCore, PlannerParams
from sim.error_models import OuFit, fit_error_model, make_error_model
from sim.fleet_outcomes import Collision, DeadlockRule, DeadlockWatch, separations
from sim.obstacles import Obstacle, obstacles_of, true_clearance
from sim.plant import make_plant
from sim.scenario import RobotSpec, Scenario
from sim.sensing import Senses
from sim.world import TimedZone, World, build_world, zones_of

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
Outcome = Literal["reached", "stuck", "violated", "deadlock"]


@dataclass
class RunResult:
    """What one run reports. Arrays are per simulation step (rows), map frame."""

    outcome: Outcome
    reached: bool
    violated: bool
    min_true_h_m: float
    min_estimate_h_m: float
    time_s: float
    path_length_m: float
    t_s: FloatArray
    x_m: FloatArray
    xhat_m: FloatArray
    u_ref_mps: FloatArray
    u_mps: FloatArray
    slack: FloatArray
    true_h_m: FloatArray
    estimate_h_m: FloatArray
    first_violation: tuple[float, float, float] | None = None
    end: tuple[float, float] = (math.nan, math.nan)
    first_estimate_violation: tuple[float, float, float] | None = None
    zones: list[TimedZone] = dc_field(default_factory=list)
    plans: list[tuple[float, FloatArray]] = dc_field(default_factory=list)
    labels: dict[str, Any] = dc_field(default_factory=dict)
    #: Filter steps whose command the braking check could not certify (None: no check).
    uncertified_steps: int | None = None
    #: Times (s) of the first and the last of those steps.
    uncertified_span_s: tuple[float, float] | None = None
    #: The smallest true h against the unmapped obstacles alone (m; None: the scenario has
    #: none), and filter steps stopped for a stale source or for contact.
    min_obstacle_h_m: float | None = None
    source_stops: int = 0
    contact_stops: int = 0

    def summary(self) -> dict[str, Any]:
        """The JSON-ready record (no per-step arrays)."""
        return {
            **self.labels,
            "outcome": self.outcome,
            "reached": self.reached,
            "violated": self.violated,
            "true_violation": self.violated,
            "estimate_violation": bool(self.min_estimate_h_m < 0),
            "min_true_h_m": round(self.min_true_h_m, 6),
            "min_estimate_h_m": round(self.min_estimate_h_m, 6),
            "time_s": round(self.time_s, 4),
            "path_length_m": round(self.path_length_m, 4),
            "max_slack": round(float(np.max(self.slack, initial=0.0)), 6),
            "min_obstacle_h_m": (
                None if self.min_obstacle_h_m is None else round(self.min_obstacle_h_m, 6)
            ),
            "obstacle_violation": bool(
                self.min_obstacle_h_m is not None and self.min_obstacle_h_m < 0.0
            ),
            "source_stops": self.source_stops,
            "contact_stops": self.contact_stops,
            "uncertified_steps": self.uncertified_steps,
            "uncertified_span_s": (
                None
                if self.uncertified_span_s is None
                else [round(v, 3) for v in self.uncertified_span_s]
            ),
            "first_violation": (
                None
                if self.first_violation is None
                else dict(zip(("t_s", "x_m", "y_m"), self.first_violation, strict=True))
            ),
            "first_estimate_violation": (
                None
                if self.first_estimate_violation is None
                else dict(zip(("t_s", "x_m", "y_m"), self.first_estimate_violation, strict=True))
            ),
            "end_xy_m": [round(self.end[0], 4), round(self.end[1], 4)],
        }


StepFn = Callable[..., FilterResult]


def make_filter_core(
    scn: Scenario, fspec: FilterConfig, field_: DistanceField
) -> tuple[SafetyFilterCore, StepFn]:
    """The onboard filter for ``fspec`` on the scenario's plant (:func:`build_filter`) and a
    step function ``(x̂, ŷ, u_ref, pose_age_s, v_now, *, yaw_rad=0, source_ages_s=()) ->
    FilterResult``."""
    core = build_filter(fspec, scn.plant, field_)

    def step(
        x: float,
        y: float,
        u: tuple[float, float],
        age: float,
        v: tuple[float, float],
        *,
        yaw_rad: float = 0.0,
        source_ages_s: tuple[float, ...] = (),
    ) -> FilterResult:
        return core.step(
            x, y, u, pose_age_s=age, v_now=v, yaw_rad=yaw_rad, source_ages_s=source_ages_s
        )

    return core, step


def _every(sim_rate: float, rate: float, name: str) -> int:
    k = sim_rate / rate
    n = round(k)
    if n < 1 or abs(k - n) > 1e-9:
        raise ConfigError(
            f"rate must divide the simulation rate {sim_rate:g} Hz", field=name, value=rate
        )
    return n


def _grid(scn: Scenario, fspec: FilterConfig) -> tuple[float, int, int, int, float]:
    """The loop's step grid: (the simulation step dt in s, the filter's and the follower's
    periods in steps, the pose latency in steps and in s)."""
    rs = scn.run
    dt = 1.0 / rs.rate_hz
    n_lat = round(rs.pose_latency_s * rs.rate_hz)
    return (
        dt,
        _every(rs.rate_hz, fspec.rate_hz, "filter.rate_hz"),
        _every(rs.rate_hz, scn.follower.rate_hz, "follower.rate_hz"),
        n_lat,
        n_lat * dt,
    )


@dataclass
class Prepared:
    """The expensive, reusable part of a scenario: world geometry, fields, path, error fit.

    ``field`` is the map's field (no zones); ``zone_fields`` the field of the map
    ∪ each set of active zones (keyed by the zone indices), built once.
    """

    scenario: Scenario
    world: World
    field: DistanceField
    path: FloatArray
    zones: list[TimedZone] = dc_field(default_factory=list)
    zone_fields: dict[frozenset[int], DistanceField] = dc_field(default_factory=dict)
    error_fit: OuFit | None = None
    planner: PlannerCore | None = None
    #: The unmapped obstacles (the truth and the lidar have them; the field does not).
    obstacles: list[Obstacle] = dc_field(default_factory=list)

    def field_for(self, active: frozenset[int]) -> DistanceField:
        """The field of the map ∪ the zones ``active`` (built on first use, then cached)."""
        f = self.zone_fields.get(active)
        if f is None:
            if not active:
                f = self.field
            else:
                f = self.world.build_field([self.zones[i].polygon for i in sorted(active)])
            self.zone_fields[active] = f
        return f


def active_indices(zones: Sequence[TimedZone], t_s: float) -> frozenset[int]:
    """The indices of the ``zones`` active at ``t_s``."""
    return frozenset(i for i, z in enumerate(zones) if bool(z.active(np.asarray(t_s))))


def plan_path(
    prep: Prepared,
    start: tuple[float, float],
    goal: tuple[float, float],
    zones: Sequence[TimedZone] = (),
) -> FloatArray:
    """A path from ``start`` to ``goal`` on the map and ``zones`` with the planner core."""
    if prep.planner is None:
        inflation = prep.scenario.stack.planner_inflation_m
        params = PlannerParams() if inflation is None else PlannerParams(inflation_m=inflation)
        planner = PlannerCore(params)
        planner.set_map(prep.field)
        prep.planner = planner
    prep.planner.set_zones([z.zone for z in zones])
    res = prep.planner.plan(start, goal)
    if not res.ok:
        raise SafenavError(
            f"{prep.scenario.name}: no path from {start} to {goal}: {res.status.value}"
        )
    return np.asarray(res.poses, dtype=float)


def prepare(scn: Scenario) -> Prepared:
    """Build the world, the map field, every zone-set field of the timeline, the path
    (planned when ``path: null``) and the error fit."""
    world = build_world(scn.map, scn)
    field_ = world.build_field()
    prep = Prepared(scn, world, field_, np.zeros((0, 2)), zones_of(scn))
    prep.obstacles = obstacles_of(scn)
    prep.zone_fields[frozenset()] = field_
    for t in sorted({0.0, *(z.appear_s for z in prep.zones)}):
        prep.field_for(active_indices(prep.zones, t))
    prep.path = (
        np.asarray(scn.path, dtype=float)
        if scn.path is not None
        else plan_path(prep, scn.start, scn.goal)
    )
    prep.error_fit = fit_error_model(scn)
    return prep


@dataclass(frozen=True)
class Variation:
    """What a Monte Carlo draw changes: start (m), path, zone appear times (s), bias (m)."""

    start: tuple[float, float]
    path: FloatArray
    zone_appear_s: tuple[float, ...] | None = None
    bias_m: tuple[float, float] | None = None


@dataclass
class _Trace:
    """The per-step record of a run (preallocated for ``n`` steps; map frame)."""

    t: FloatArray
    x: FloatArray
    xh: FloatArray
    u_ref: FloatArray
    u: FloatArray
    slack: FloatArray

    @classmethod
    def empty(cls, n: int) -> _Trace:
        return cls(
            np.empty(n), np.empty((n, 2)), np.empty((n, 2)), np.zeros((n, 2)), np.zeros((n, 2)),
            np.zeros(n),
        )  # fmt: skip

    def head(self, n: int) -> _Trace:
        return _Trace(
            self.t[:n], self.x[:n], self.xh[:n], self.u_ref[:n], self.u[:n], self.slack[:n]
        )


def _varied(
    prep: Prepared, variation: Variation | None, dt: float
) -> tuple[FloatArray, tuple[float, float], list[TimedZone]]:
    """The path, start and zones of a run: the scenario's, or a Monte Carlo variation's."""
    if variation is None:
        return prep.path, prep.scenario.start, prep.zones
    zones = prep.zones
    if variation.zone_appear_s is not None:
        zones = [
            z.at(a, None if z.expire_s is None else max(z.expire_s, a + dt))
            for z, a in zip(prep.zones, variation.zone_appear_s, strict=True)
        ]
    return variation.path, variation.start, zones


def run(
    prep: Prepared,
    *,
    filter_spec: FilterConfig | None = None,
    seed: int | None = None,
    labels: dict[str, Any] | None = None,
    progress: Callable[[float], None] | None = None,
    variation: Variation | None = None,
) -> RunResult:
    """One closed-loop run of ``prep.scenario`` (optionally with another filter spec,
    another error seed and a Monte Carlo ``variation``)."""
    scn = prep.scenario
    fspec = filter_spec or scn.filter
    rs = scn.run
    dt, n_filter, n_follow, n_lat, age_s = _grid(scn, fspec)
    path, start, zones = _varied(prep, variation, dt)
    events = sorted({t for z in zones for t in (z.appear_s, z.expire_s) if t is not None})
    follower = PathFollower(path, scn.follower.params)
    active = active_indices(zones, 0.0)
    core, fstep = make_filter_core(scn, fspec, prep.field_for(active))
    err = make_error_model(scn, prep.error_fit, None if variation is None else variation.bias_m)
    err.reset(rs.seed if seed is None else seed)
    plant = make_plant(scn.plant)
    plant.reset(start)
    senses = Senses(scn, prep.world, prep.obstacles, core, rs.seed if seed is None else seed)
    stops = {"source": 0, "contact": 0}

    n_max = math.ceil(rs.max_time_s / dt)
    tr = _Trace.empty(n_max + 1)
    u_ref = (0.0, 0.0)
    u = np.zeros(2)
    slack = 0.0
    anchor = plant.position_m.copy()
    anchor_t = 0.0
    reached = False
    ev = 0
    goal = (float(path[-1, 0]), float(path[-1, 1]))
    replan_at = math.inf
    plans: list[tuple[float, FloatArray]] = [(0.0, path)]
    uncertified: int | None = None
    unc_span: tuple[float, float] | None = None
    k = 0
    for k in range(n_max + 1):
        t = k * dt
        x = plant.position_m
        ex, ey = err.sample(t, dt)
        tr.t[k], tr.x[k] = t, x
        tr.xh[k, 0], tr.xh[k, 1] = float(x[0]) + ex, float(x[1]) + ey
        j = max(k - n_lat, 0)
        xh = (float(tr.xh[j, 0]), float(tr.xh[j, 1]))  # the pose the robot has now
        if follower.reached(*xh):
            reached = True
            break
        if math.hypot(x[0] - anchor[0], x[1] - anchor[1]) > rs.stuck_distance_m:
            anchor, anchor_t = x.copy(), t
        elif t - anchor_t >= rs.stuck_window_s:
            break
        if k == n_max:
            break
        while ev < len(events) and t >= events[ev] - 1e-12:
            ev += 1
            now = active_indices(zones, t)
            if now != active:
                active = now
                core.set_field(prep.field_for(active))
                if rs.replan_on_zones:
                    replan_at = t + rs.replan_delay_s
        if t >= replan_at - 1e-12:
            replan_at = math.inf
            try:
                new = plan_path(prep, xh, goal, [zones[i] for i in sorted(active)])
            except SafenavError:
                log.info("replan at t = %.2f s found no path; keeping the old one", t)
            else:
                follower.set_path(new)
                plans.append((t, new))
        if k % n_follow == 0:
            u_ref = follower.command(xh[0], xh[1], t)
        senses.sense(t, float(x[0]), float(x[1]))
        if k % n_filter == 0 and senses.stale(t):
            stops["source"] += 1  # a silent or stale source: stop (the node's rule)
            u, slack = np.zeros(2), 0.0
        elif k % n_filter == 0:
            v = plant.velocity_mps
            res = fstep(
                xh[0], xh[1], u_ref, age_s, (float(v[0]), float(v[1])),
                yaw_rad=senses.yaw_estimate_rad, source_ages_s=senses.ages(t),
            )  # fmt: skip
            u, slack = res.u, float(res.slack)
            stops["contact"] += res.contact
            if res.certified is not None:
                uncertified = (uncertified or 0) + (not res.certified)
                if not res.certified:
                    unc_span = (t, t) if unc_span is None else (unc_span[0], t)
        tr.u_ref[k], tr.u[k], tr.slack[k] = u_ref, u, slack
        plant.step(u, dt)
        if progress is not None and k % 1000 == 0:
            progress(t)
    result = _result(
        prep, zones, tr.head(k + 1), fspec.gamma_m, reached=reached, plans=plans,
        labels={**(labels or {}), "replans": len(plans) - 1},
        uncertified=(uncertified, unc_span), footprint=fspec.footprint_shape,
    )  # fmt: skip
    result.source_stops, result.contact_stops = stops["source"], stops["contact"]
    return result


def _result(
    prep: Prepared,
    zones: list[TimedZone],
    tr: _Trace,
    gamma: float,
    *,
    reached: bool,
    plans: list[tuple[float, FloatArray]],
    labels: dict[str, Any],
    uncertified: tuple[int | None, tuple[float, float] | None],
    footprint: Footprint | None = None,
) -> RunResult:
    """The run's result: the outcome against the exact truth (map ∪ zones active at t ∪ the
    unmapped obstacles where they are at t, from the footprint at the true pose)."""
    fp = footprint if footprint is not None else PointFootprint()
    yaw = prep.scenario.run.yaw_rad
    d, d_obs = true_clearance(
        prep.world, zones, prep.obstacles, fp, tr.t, tr.x[:, 0], tr.x[:, 1], yaw
    )
    h_true = d - gamma
    h_est = (
        true_clearance(prep.world, zones, prep.obstacles, fp, tr.t, tr.xh[:, 0], tr.xh[:, 1], yaw)[
            0
        ]
        - gamma
    )
    violated = bool(np.any(h_true < 0))

    def first_below(h: FloatArray, P: FloatArray) -> tuple[float, float, float] | None:
        if not np.any(h < 0):
            return None
        i = int(np.argmax(h < 0))
        return (float(tr.t[i]), float(P[i, 0]), float(P[i, 1]))

    outcome: Outcome = "violated" if violated else ("reached" if reached else "stuck")
    steps = np.diff(tr.x, axis=0)
    return RunResult(
        outcome=outcome,
        reached=reached,
        violated=violated,
        min_true_h_m=float(h_true.min()),
        min_estimate_h_m=float(h_est.min()),
        time_s=float(tr.t[-1]),
        path_length_m=float(np.hypot(steps[:, 0], steps[:, 1]).sum()),
        t_s=tr.t,
        x_m=tr.x,
        xhat_m=tr.xh,
        u_ref_mps=tr.u_ref,
        u_mps=tr.u,
        slack=tr.slack,
        true_h_m=h_true,
        estimate_h_m=h_est,
        first_violation=first_below(h_true, tr.x),
        end=(float(tr.x[-1, 0]), float(tr.x[-1, 1])),
        first_estimate_violation=first_below(h_est, tr.xh),
        zones=zones,
        plans=plans,
        labels=labels,
        uncertified_steps=uncertified[0],
        uncertified_span_s=uncertified[1],
        min_obstacle_h_m=float(np.min(d_obs) - gamma) if prep.obstacles else None,
    )


# ---------------------------------------------------------------------------
# A fleet in one world


@dataclass
class FleetResult:
    """One in-process fleet run: per robot its :class:`RunResult` (its outcome against the
    map and zones; ``deadlock`` for the robots of a deadlocked group) and its least
    separation from the others; the fleet's collisions (true positions) and outcome."""

    outcome: str
    robots: dict[str, RunResult]
    radii: dict[str, float]
    min_separation_m: dict[str, float]
    collisions: list[Collision]
    deadlock: list[str] | None
    deadlock_t_s: float | None
    aware: bool
    time_s: float
    #: When each robot reached its goal (s; None: it did not).
    reached_t_s: dict[str, float | None]
    #: Each robot's task (start, goal, whether it cooperates).
    tasks: dict[str, RobotSpec] = dc_field(default_factory=dict)

    @property
    def makespan_s(self) -> float | None:
        """When the last robot reached its goal (s); None unless all did."""
        times = list(self.reached_t_s.values())
        return None if any(t is None for t in times) else max(t for t in times if t is not None)

    def summary(self) -> dict[str, Any]:
        """The JSON-ready record: per robot (with ``min_separation_m``) and the fleet's."""
        robots = []
        for name, r in self.robots.items():
            rec = r.summary()
            rec["robot"] = name
            task = self.tasks.get(name)
            if task is not None:
                rec["start_xy_m"] = [round(v, 4) for v in task.start]
                rec["goal_xy_m"] = [round(v, 4) for v in task.goal]
                rec["cooperative"] = task.cooperative
            rec["min_separation_m"] = round(self.min_separation_m[name], 6)
            rec["collided"] = any(name in (c.a, c.b) for c in self.collisions)
            rec["radius_m"] = self.radii[name]
            robots.append(rec)
        return {
            "outcome": self.outcome,
            "awareness": self.aware,
            "robots": robots,
            "collisions": [c.record() for c in self.collisions],
            "deadlock": (
                None
                if self.deadlock is None
                else {"robots": self.deadlock, "t_s": round(self.deadlock_t_s or 0.0, 3)}
            ),
            "makespan_s": None if self.makespan_s is None else round(self.makespan_s, 3),
            "time_s": round(self.time_s, 3),
            "min_separation_m": round(min(self.min_separation_m.values()), 6),
        }


def fleet_outcome(
    violated: bool, collisions: Sequence[Collision], deadlock: bool, outcomes: Sequence[str]
) -> str:
    """The fleet's outcome: ``violated`` (a robot's true h < 0, or a collision), else
    ``deadlock``, else ``reached`` when every robot did, else ``stuck``."""
    if violated or collisions:
        return "violated"
    if deadlock:
        return "deadlock"
    return "reached" if all(o == "reached" for o in outcomes) else "stuck"


@dataclass
class _Member:
    """One robot of an in-process fleet: its task, its path following and filter, its error
    model and body, its record."""

    spec: RobotSpec
    follower: PathFollower
    core: SafetyFilterCore
    config: FilterConfig
    err: Any
    plant: Any
    trace: _Trace
    path: FloatArray
    done_t: float | None = None
    u_ref: tuple[float, float] = (0.0, 0.0)
    u: FloatArray = dc_field(default_factory=lambda: np.zeros(2))
    slack: float = 0.0
    uncertified: int | None = None
    plans: list[tuple[float, FloatArray]] = dc_field(default_factory=list)


class FleetController(Protocol):
    """Another way of turning the fleet's references into commands, in place of the robots'
    filters (a benchmark's reference tool: ORCA): called every filter period with what
    the robots know — their estimates, their references (n × 2, map frame) — and their
    bodies' velocities; returns the commands (n × 2, m/s)."""

    def commands(
        self, t_s: float, estimates: FloatArray, references: FloatArray, velocities: FloatArray
    ) -> FloatArray: ...


def run_fleet(
    prep: Prepared,
    robots: Sequence[RobotSpec],
    *,
    filter_spec: FilterConfig | None = None,
    aware: bool = True,
    seed: int | None = None,
    labels: dict[str, Any] | None = None,
    controller: FleetController | None = None,
) -> FleetResult:
    """``robots`` in one world: each its own path (planned from its start to its goal),
    follower, filter, localization error (seeded per robot) and body on the scenario's
    plant. Every filter period each robot announces itself (its estimate, ε, V, radius,
    whether it cooperates, its path bound; the age is the pose latency) and every filter
    gets the others' (``aware``: the ``neighbours`` option on for every cooperative
    robot; off: nobody sees anybody). A robot at its goal stops and stays, an obstacle
    to the others. The run ends when every robot has reached its goal, a group is
    deadlocked (:class:`sim.fleet_outcomes.DeadlockWatch`) or ``max_time_s`` runs out.
    ``controller`` (:class:`FleetController`) replaces the filters, on the same starts,
    goals, references, errors, bodies and time step."""
    scn = prep.scenario
    base = filter_spec or scn.filter
    rs = scn.run
    dt, n_filter, n_follow, n_lat, age_s = _grid(scn, base)
    run_seed = rs.seed if seed is None else seed
    zones = prep.zones
    events = sorted({t for z in zones for t in (z.appear_s, z.expire_s) if t is not None})
    active = active_indices(zones, 0.0)
    n_max = math.ceil(rs.max_time_s / dt)
    members: list[_Member] = []
    for i, spec in enumerate(robots):
        config = base.replace(neighbours=aware and spec.cooperative)
        path = plan_path(prep, spec.start, spec.goal, [zones[k] for k in sorted(active)])
        core = build_filter(config, scn.plant, prep.field_for(active))
        err = make_error_model(scn, prep.error_fit, None)
        err.reset(run_seed * 1000 + i)
        plant = make_plant(scn.plant)
        plant.reset(spec.start)
        m = _Member(spec, PathFollower(path, scn.follower.params), core, config, err, plant,
                    _Trace.empty(n_max + 1), path)  # fmt: skip
        m.plans.append((0.0, path))
        members.append(m)
    names = [m.spec.name for m in members]
    radii = {m.spec.name: m.config.radius for m in members}
    width = len(NEIGHBOUR_COLUMNS)
    board = np.zeros((len(members), width))  # every robot's announcement, one row each
    paths = np.array([m.config.path_bound_m(scn.plant) for m in members])
    watch = DeadlockWatch(names, radii, DeadlockRule(
        rs.deadlock_speed_mps, rs.deadlock_window_s, rs.deadlock_link_m))  # fmt: skip
    watch_every = max(1, round(0.1 * rs.rate_hz))
    deadlock: list[str] | None = None
    deadlock_t: float | None = None
    ev = 0
    k = 0
    for k in range(n_max + 1):
        t = k * dt
        for m in members:
            x = m.plant.position_m
            ex, ey = m.err.sample(t, dt)
            m.trace.t[k], m.trace.x[k] = t, x
            m.trace.xh[k, 0], m.trace.xh[k, 1] = float(x[0]) + ex, float(x[1]) + ey
            j = max(k - n_lat, 0)
            xh = (float(m.trace.xh[j, 0]), float(m.trace.xh[j, 1]))
            if m.done_t is None and m.follower.reached(*xh):
                m.done_t = t
        if all(m.done_t is not None for m in members) or k == n_max:
            break
        if k % watch_every == 0:
            xy = np.array([m.plant.position_m for m in members])
            group = watch.update(t, xy, [m.done_t is not None for m in members])
            if group is not None:
                deadlock, deadlock_t = group, t
                break
        while ev < len(events) and t >= events[ev] - 1e-12:
            ev += 1
            now = active_indices(zones, t)
            if now != active:
                active = now
                for m in members:
                    m.core.set_field(prep.field_for(active))
        j = max(k - n_lat, 0)
        if k % n_follow == 0:
            for m in members:
                if m.done_t is None:
                    m.u_ref = m.follower.command(m.trace.xh[j, 0], m.trace.xh[j, 1], t)
        if k % n_filter == 0 and controller is not None:
            live = [i for i, m in enumerate(members) if m.done_t is None]
            cmds = controller.commands(
                t,
                np.array([m.trace.xh[j] for m in members]),
                np.array([m.u_ref if m.done_t is None else (0.0, 0.0) for m in members]),
                np.array([m.plant.velocity_mps for m in members]),
            )
            for i, m in enumerate(members):
                m.u = np.asarray(cmds[i], dtype=float) if i in live else np.zeros(2)
        elif k % n_filter == 0:
            for i, m in enumerate(members):
                v = float(m.config.v_max_mps or 0.0)
                board[i] = (m.trace.xh[j, 0], m.trace.xh[j, 1], m.config.epsilon_m, age_s, v,
                            radii[m.spec.name], float(m.config.neighbours), paths[i])  # fmt: skip
            for i, m in enumerate(members):
                if m.done_t is not None:
                    m.u = np.zeros(2)
                    continue
                xh = (float(m.trace.xh[j, 0]), float(m.trace.xh[j, 1]))
                rows = None
                if m.config.neighbours:
                    others = np.delete(board, i, axis=0)
                    dist = np.hypot(others[:, 0] - xh[0], others[:, 1] - xh[1])
                    rows = others[np.argsort(dist, kind="stable")[: m.config.max_neighbours]]
                vel = m.plant.velocity_mps
                v_now = (float(vel[0]), float(vel[1]))
                res = m.core.step(
                    xh[0], xh[1], m.u_ref, pose_age_s=age_s, v_now=v_now, neighbours=rows
                )
                m.u, m.slack = res.u, float(res.slack)
                if res.certified is not None:
                    m.uncertified = (m.uncertified or 0) + (not res.certified)
        for m in members:
            m.trace.u_ref[k], m.trace.u[k], m.trace.slack[k] = m.u_ref, m.u, m.slack
            m.plant.step(m.u, dt)
    t_all = members[0].trace.t[: k + 1]
    least, hits = separations(t_all, {m.spec.name: m.trace.x[: k + 1] for m in members}, radii)
    collided = {n for c in hits for n in (c.a, c.b)}
    results: dict[str, RunResult] = {}
    for m in members:
        r = _result(
            prep,
            zones,
            m.trace.head(k + 1),
            m.config.gamma_m,
            reached=m.done_t is not None,
            plans=m.plans,
            labels={**(labels or {}), "robot": m.spec.name},
            uncertified=(m.uncertified, None),
        )
        if m.spec.name in collided:
            r.outcome = "violated"  # it drove into another robot
        elif deadlock is not None and m.spec.name in deadlock and r.outcome == "stuck":
            r.outcome = "deadlock"
        if m.done_t is not None:
            r.time_s = m.done_t
        results[m.spec.name] = r
    outcomes = [r.outcome for r in results.values()]
    return FleetResult(
        outcome=fleet_outcome(
            any(r.violated for r in results.values()), hits, deadlock is not None, outcomes
        ),
        robots=results,
        radii=radii,
        min_separation_m=least,
        collisions=hits,
        deadlock=deadlock,
        deadlock_t_s=deadlock_t,
        aware=aware,
        time_s=float(t_all[-1]),
        reached_t_s={m.spec.name: m.done_t for m in members},
        tasks={m.spec.name: m.spec for m in members},
    )
