"""The simulated world as a node: plant, localization error, truth, drive watchdog.

On its timer (``rate_hz``; the bus clock — wall clock when networked) each
tick at time ``t`` (s since :meth:`WorldNode.start`):

1. integrates the scenario's plant (``plant:`` — the ideal single integrator
   or the first-order lag with an acceleration limit, the same
   :mod:`sim.plant` classes and steps as :mod:`sim.run`: equal sub-steps of at
   most 1 / ``rate_hz``) up to ``t``. The base executes a ``u_safe`` from
   ``Topics.cmd_safe`` when it *arrives* (the plant is integrated up to the
   arrival time with the old command, then switches); nothing else ever moves
   the plant;
2. command deadlines and the drive watchdog: a certified ``u_safe`` is applied
   from its arrival until its ``deadline_s`` (capped at arrival + its offset:
   :meth:`VelocityCommand.window`), and the plant is integrated with u = 0 from
   that instant on (the base brakes at the deadline, also when the node itself
   was paused and catches up); one that arrives after its ``start_by_s`` is
   dropped (counted ``late``) and the previous one runs out. A command without
   a deadline is stopped by the watchdog: when the last ``u_safe`` is older
   than ``watchdog_s`` (or none came yet) the velocity is set to zero;
3. samples the error model, publishes ``x̂ = x + e(t)`` (Pose2D) on
   ``Topics.pose_estimate``, ``x`` (TruePose) on ``Topics.pose_true`` and the
   plant's velocity (MeasuredVelocity, map frame: the base's odometry) on
   ``Topics.velocity``;
3b. with a ``lidar:`` section, scans the true world from the true pose at the lidar's
   rate (the map and the unmapped ``obstacles`` where they are then; zones are flat:
   :mod:`sim.lidar`) and publishes each scan (LaserScanMsg) on ``Topics.scan``, for the
   filter's source of that name; the estimate's yaw is the base's (``run.yaw_rad``, kept)
   off by ``run.yaw_error_rad``;
4. evaluates the truth: ``d`` from the robot's footprint at its true pose (the filter's
   ``footprint``: a point without one) to the exact world geometry, the
   forbidden zones active at ``t`` (the scenario's timeline, in the same time
   base as the external sensor when both get the same ``--t0``) and the unmapped
   obstacles where they are at ``t`` (:func:`sim.obstacles.true_clearance`), ``h = d − γ``;
   the run is *violated* once ``h < 0``; *reached* when ``‖x̂ − goal‖ ≤``
   ``goal_tolerance_m``; done when reached or ``max_time_s`` elapsed. The
   outcome (same words as :mod:`sim.run`): ``violated`` (wins), ``reached``,
   else ``stuck``;
5. records ``(t, x, x̂, u)`` while not done, and the time each ``u_safe`` it took
   arrived (``cmd_rx_t_s``: the gaps the base saw between commands).

After done the plant stays put (u = 0) and estimates keep flowing. In a fleet
(``fleet``: the scenario's ``robots:``) a robot that is done is still there — standing
at its goal, localized, announced by its filter, an obstacle to the others — so its
world calls ``on_done`` (``--exit-on-done``: the process ends) only once every robot of
the fleet has said it is done (their WorldStatus), or ``max_time_s`` + 10 s have passed. A ``t0``
in the future holds the robot at its start until then: estimates flow (with
the error's first sample), commands are taken but the plant does not move,
and nothing is recorded, so the run starts at t = 0 with every service up, as
the in-process loop does. ``t0_s = inf`` (``--t0 run``) waits for the
launcher's RunStart, which comes once every node is alive: a slow start-up
delays the run, it never shortens it. A
WorldStatus (``t_s``, ``done``, ``outcome``, ``min_distance_m`` = the smallest
true ``d(x)`` so far) goes out at ``status_rate_hz`` and at once when done.
``close()`` writes the record (:meth:`WorldNode.record`, with the plant it
ran) atomically as JSON when a ``record_path`` was given.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

from safenav.bus import Bus
from safenav.errors import MessageError
from safenav.footprint import Footprint, PointFootprint
from safenav.io import atomic_write_json
from safenav.messages import (
    MeasuredVelocity,
    Pose2D,
    TruePose,
    VelocityCommand,
    WorldStatus,
    decode,
    encode,
)
from safenav.plantspec import SINGLE_INTEGRATOR, FirstOrderLagSpec, SingleIntegratorSpec
from safenav.roster import Roster
from safenav.runtime.node import NodeBase
from safenav.topics import DEFAULT_ROBOT, Topics
from sim.error_models import ErrorModel, make_error_model
from sim.lidar import Lidar
from sim.obstacles import Obstacle, obstacles_of, true_clearance
from sim.plant import advance, make_plant
from sim.scenario import LidarSpec, Scenario
from sim.world import TimedZone, World, build_world, zones_of
from sim.world_config import WorldConfig

log = logging.getLogger(__name__)

SERVICE = Roster.sim.name


class WorldNode(NodeBase):
    """The world for ``robot`` on ``bus``: ``world`` is the truth, ``error_model`` e(t).

    ``on_done`` is called once when the run is done; ``record_path`` is where
    :meth:`close` writes the trajectories (JSON), if given; ``plant`` the base's
    dynamics (default the ideal single integrator).
    """

    SERVICE = SERVICE

    def __init__(
        self,
        bus: Bus,
        config: WorldConfig,
        *,
        world: World,
        error_model: ErrorModel,
        robot: str = DEFAULT_ROBOT,
        name: str = "",
        on_done: Callable[[], None] | None = None,
        record_path: str | Path | None = None,
        zones: list[TimedZone] | None = None,
        t0_s: float | None = None,
        plant: SingleIntegratorSpec | FirstOrderLagSpec = SINGLE_INTEGRATOR,
        obstacles: list[Obstacle] | None = None,
        lidar: LidarSpec | None = None,
        footprint: Footprint | None = None,
        yaw_rad: float = 0.0,
        yaw_error_rad: float = 0.0,
    ) -> None:
        super().__init__(bus, robot=robot)
        self.zones = list(zones or [])
        #: The unmapped obstacles, the robot's footprint (the truth's) and its lidar.
        self.obstacles = list(obstacles or [])
        self.footprint = footprint if footprint is not None else PointFootprint()
        self.yaw_rad, self.yaw_estimate_rad = yaw_rad, yaw_rad + yaw_error_rad
        self.lidar = (
            None if lidar is None else Lidar(lidar, world.obstacles, self.obstacles, config.seed)
        )
        self._scan_due_s = -math.inf
        self.min_obstacle_distance_m = math.inf
        self._t0_given = t0_s
        self.config = config
        self.world = world
        self.error_model = error_model
        self.name = name
        self.on_done = on_done
        self.record_path = None if record_path is None else Path(record_path)
        self.plant_spec = plant
        self.plant = make_plant(plant)
        self.plant.reset(config.start)
        self._max_step_s = 1.0 / config.rate_hz
        self.error_model.reset(config.seed)
        self.cmd: VelocityCommand | None = None
        self.cmd_rx_s = -math.inf
        #: When the base must brake: the current command's deadline (+inf: none).
        self.deadline_s = math.inf
        self.u_mps = np.zeros(2)
        self.xhat_m = np.array(config.start, dtype=float)
        self.t0_s = math.nan
        self.t_s = 0.0
        self.done = False
        self.reached = False
        self.violated = False
        self.min_distance_m = math.inf
        self.counts: Counter[str] = Counter({"ticks": 0, "watchdog": 0, "rejected": 0, "old": 0})
        self._last_s = math.nan
        self._last_tick_s = math.nan
        #: The error held before t0 (its first sample), so x̂ does not wander at the start.
        self._e_hold: tuple[float, float] | None = None
        self._t: list[float] = []
        self._x: list[tuple[float, float]] = []
        self._xh: list[tuple[float, float]] = []
        self._u: list[tuple[float, float]] = []
        self._h: list[float] = []
        #: Arrival times (s since t0) of the commands taken while the run went on.
        self._cmd_rx: list[float] = []
        self._seq = 0
        #: The other robots of the fleet, and those heard done.
        self.fleet = tuple(r for r in config.fleet if r != self.topics.robot)
        self.fleet_done: set[str] = set()
        self._told_done = False
        #: When the run was done (s since t0; NaN before).
        self.done_t_s = math.nan

    @classmethod
    def from_scenario(
        cls,
        bus: Bus,
        scn: Scenario,
        config: WorldConfig | None = None,
        *,
        robot: str = DEFAULT_ROBOT,
        on_done: Callable[[], None] | None = None,
        record_path: str | Path | None = None,
        t0_s: float | None = None,
    ) -> WorldNode:
        """A world from the scenario's geometry and error model (config: from the scenario)."""
        return cls(
            bus,
            config if config is not None else WorldConfig.from_scenario(scn),
            world=build_world(scn.map, scn),
            error_model=make_error_model(scn),
            robot=robot,
            name=scn.name,
            on_done=on_done,
            record_path=record_path,
            zones=zones_of(scn),
            t0_s=t0_s,
            plant=scn.plant,
            obstacles=obstacles_of(scn),
            lidar=scn.lidar,
            footprint=scn.filter.footprint_shape,
            yaw_rad=scn.run.yaw_rad,
            yaw_error_rad=scn.run.yaw_error_rad,
        )

    # --- lifecycle ------------------------------------------------------------------

    def on_start(self) -> None:
        """Subscribe to u_safe, publish the first estimate, start the timers, declare liveliness."""
        self.subscribe(self.topics.cmd_safe, self._on_cmd)
        if self.fleet:
            self.subscribe(self.topics.readable(Topics.world_status), self._on_fleet_status)
        self._last_s = self._last_tick_s = self.clock.now()
        self.t0_s = self._last_s if self._t0_given is None else self._t0_given
        if math.isinf(self.t0_s):
            self.on_run_start(self._run_starts)
        self.tick()
        self.every(1.0 / self.config.rate_hz, self.tick)
        self._timers.append(
            self.clock.call_every(1.0 / self.config.status_rate_hz, self.publish_status)
        )
        self.declare_alive()
        log.info("sim world up: %g Hz, start %s, goal %s", self.config.rate_hz, *self._ends())

    def _run_starts(self, t0_s: float) -> None:
        """The launcher's RunStart: the run (and its clock) begins at ``t0_s``."""
        self.t0_s = t0_s

    def _ends(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return self.config.start, self.config.goal

    def on_close(self) -> None:
        """Write the record (after the timers and declarations are gone)."""
        if self.record_path is not None:
            atomic_write_json(self.record_path, self.record())
            log.info("wrote %s", self.record_path)

    # --- state ----------------------------------------------------------------------

    @property
    def position_m(self) -> tuple[float, float]:
        """The true position x (m)."""
        return float(self.plant.position_m[0]), float(self.plant.position_m[1])

    @property
    def outcome(self) -> str | None:
        """``violated`` / ``reached`` / ``stuck`` once done (``violated`` as soon as it is)."""
        if self.violated:
            return "violated"
        if not self.done:
            return None
        return "reached" if self.reached else "stuck"

    def status(self) -> WorldStatus:
        """The current WorldStatus message."""
        md = self.min_distance_m
        return WorldStatus(
            t_s=self.t_s if math.isfinite(self.t_s) else 0.0,  # before the run: 0
            done=self.done,
            outcome=self.outcome if self.done else None,
            min_distance_m=md if math.isfinite(md) else None,
            seq=self._seq,
            stamp_s=self.clock.now(),
        )

    def publish_status(self) -> None:
        """Publish :meth:`status` on ``Topics.world_status``."""
        if not self._closed:
            self.bus.publish(self.topics.world_status, encode(self.status()))

    def record(self) -> dict[str, Any]:
        """The run as a JSON-ready dict: summary plus per-tick ``t_s``, ``x_m``, ``xhat_m``,
        ``u_safe_mps`` (the command applied from that tick on) and ``true_h_m``; the
        arrival time of every ``u_safe`` taken during the run (``cmd_rx_t_s``, s since t0)
        and the longest silence between two of them (``max_cmd_gap_s``)."""
        h = self._h
        # the gap from the recorded (rounded) arrivals, so that a gap an analysis finds in
        # ``cmd_rx_t_s`` is never larger than the run's
        rx = [round(t, 4) for t in self._cmd_rx]
        return {
            "scenario": self.name,
            "robot": self.topics.robot,
            "start_xy_m": list(self.config.start),
            "goal_xy_m": list(self.config.goal),
            "outcome": self.outcome if self.done else None,
            "done": self.done,
            "reached": self.reached,
            "violated": self.violated,
            "time_s": round(self.done_t_s if self.done else self.t_s, 6),
            "min_distance_m": None if not h else round(self.min_distance_m, 6),
            "min_true_h_m": None if not h else round(min(h), 6),
            "min_obstacle_h_m": (
                None
                if not h or not self.obstacles
                else round(self.min_obstacle_distance_m - self.config.gamma_m, 6)
            ),
            "gamma_m": self.config.gamma_m,
            "rate_hz": self.config.rate_hz,
            "plant": self.plant_spec.model_dump(),
            "counts": dict(self.counts),
            "t_s": [round(t, 6) for t in self._t],
            "x_m": [[round(a, 6), round(b, 6)] for a, b in self._x],
            "xhat_m": [[round(a, 6), round(b, 6)] for a, b in self._xh],
            "u_safe_mps": [[round(a, 6), round(b, 6)] for a, b in self._u],
            "true_h_m": [round(v, 6) for v in h],
            "cmd_rx_t_s": rx,
            "max_cmd_gap_s": round(max_gap_s(rx), 4),
        }

    # --- the timer ------------------------------------------------------------------

    def tick(self) -> None:
        """One simulation step (see the module docstring)."""
        if self._closed:
            return
        now = self.clock.now()
        dt = max(0.0, now - self._last_tick_s)
        self._last_tick_s = now
        self.t_s = now - self.t0_s
        self.counts["ticks"] += 1
        self._integrate(now)
        if not self._cmd_fresh(now) and np.any(self.u_mps != 0.0):
            log.warning("drive watchdog: u_safe is %.3f s old, stopping", now - self.cmd_rx_s)
            self.counts["watchdog"] += 1
            self.u_mps = np.zeros(2)
        x, y = self.position_m
        if self.t_s >= 0.0:
            ex, ey = self.error_model.sample(self.t_s, dt if dt > 0 else self._max_step_s)
        else:
            if self._e_hold is None:
                self._e_hold = self.error_model.sample(0.0, self._max_step_s)
            ex, ey = self._e_hold
        xh = (x + ex, y + ey)
        self.xhat_m = np.array(xh)
        self._seq += 1
        self.bus.publish(
            self.topics.pose_estimate,
            encode(
                Pose2D(
                    x_m=xh[0], y_m=xh[1], yaw_rad=self.yaw_estimate_rad, seq=self._seq, stamp_s=now
                )
            ),
        )
        self.bus.publish(
            self.topics.pose_true,
            encode(TruePose(x_m=x, y_m=y, yaw_rad=self.yaw_rad, seq=self._seq, stamp_s=now)),
        )
        self._scan(now, x, y)
        v = self.plant.velocity_mps
        self.bus.publish(
            self.topics.velocity,
            encode(
                MeasuredVelocity(
                    vx_mps=float(v[0]),
                    vy_mps=float(v[1]),
                    source=SERVICE,
                    seq=self._seq,
                    stamp_s=now,
                )
            ),
        )
        if self.done:
            self._maybe_done()
        if self.done or self.t_s < 0.0:
            return  # before t0 the robot is held at its start (nothing to record)
        dist, d_obs = true_clearance(
            self.world, self.zones, self.obstacles, self.footprint, np.array([self.t_s]),
            np.array([x]), np.array([y]), self.yaw_rad,
        )  # fmt: skip
        d = float(dist[0])
        self.min_obstacle_distance_m = min(self.min_obstacle_distance_m, float(d_obs[0]))
        h = d - self.config.gamma_m
        self.min_distance_m = min(self.min_distance_m, d)
        if h < 0.0 and not self.violated:
            self.violated = True
            log.warning(
                "true state violation at t=%.3f s: h=%.4f m at (%.3f, %.3f)", self.t_s, h, x, y
            )
        self._t.append(self.t_s)
        self._x.append((x, y))
        self._xh.append(xh)
        self._u.append((float(self.u_mps[0]), float(self.u_mps[1])))
        self._h.append(h)
        gx, gy = self.config.goal
        if math.hypot(xh[0] - gx, xh[1] - gy) <= self.config.goal_tolerance_m:
            self.reached = True
        if self.reached or self.t_s >= self.config.max_time_s - 1e-9:
            self._finish()

    def _scan(self, now: float, x: float, y: float) -> None:
        """Publish a lidar scan from the true pose when one is due (run time; before t0 the
        robot stands at its start and the scans see it there)."""
        if self.lidar is None or now < self._scan_due_s:
            return
        nxt = self._scan_due_s + self.lidar.period_s
        self._scan_due_s = nxt if nxt > now else now + self.lidar.period_s  # fell behind
        t = self.t_s if math.isfinite(self.t_s) else 0.0
        msg = self.lidar.scan(max(t, 0.0), x, y, self.yaw_rad, stamp_s=now)
        self.bus.publish(self.topics.scan, encode(msg))

    def _integrate(self, now: float) -> None:
        """Move the plant to ``now`` with the velocity held since the last change (ZOH) up
        to the command's deadline and u = 0 after it; before ``t0`` the plant is held at
        the start."""
        start = max(self._last_s, self.t0_s)
        if now > start and not self.done:
            held_until = min(now, max(start, self.deadline_s))
            if held_until > start:
                advance(self.plant, self.u_mps, held_until - start, self._max_step_s)
            if now > held_until:
                self._brake_at_deadline()
                advance(self.plant, self.u_mps, now - held_until, self._max_step_s)
        elif now >= self.deadline_s:
            self._brake_at_deadline()
        self._last_s = max(self._last_s, now)

    def _brake_at_deadline(self) -> None:
        if np.any(self.u_mps != 0.0):
            self.counts["deadline"] += 1
            log.info("u_safe deadline passed: braking")
            self.u_mps = np.zeros(2)
        self.deadline_s = math.inf

    def _cmd_fresh(self, now: float) -> bool:
        return self.cmd is not None and now - self.cmd_rx_s <= self.config.watchdog_s

    def _finish(self) -> None:
        self.done = True
        self.done_t_s = self.t_s
        self.u_mps = np.zeros(2)
        log.info(
            "run done at t=%.2f s: %s (min distance %.4f m)",
            self.t_s,
            self.outcome,
            self.min_distance_m,
        )
        self.publish_status()
        self._maybe_done()

    def _maybe_done(self) -> None:
        """Call ``on_done`` once: the run is done and so is every robot of the fleet (or the
        time limit is 10 s behind)."""
        if self._told_done or not self.done:
            return
        waiting = set(self.fleet) - self.fleet_done
        if waiting and self.t_s < self.config.max_time_s + 10.0:
            return
        self._told_done = True
        if self.on_done is not None:
            self.on_done()

    def _on_fleet_status(self, key: str, payload: bytes) -> None:
        robot = self.topics.robot_of(key)
        if robot is None or robot == self.topics.robot or robot not in self.fleet:
            return
        try:
            msg = decode(payload, WorldStatus)
        except MessageError:
            self.counts["rejected"] += 1
            return
        if msg.done:
            self.fleet_done.add(robot)
            self._maybe_done()

    # --- inputs ---------------------------------------------------------------------

    def _on_cmd(self, _key: str, payload: bytes) -> None:
        try:
            msg = decode(payload, VelocityCommand)
        except MessageError as exc:
            self.counts["rejected"] += 1
            log.warning("rejected u_safe: %s", exc)
            return
        now = self.clock.now()
        if self.cmd is not None and msg.seq <= self.cmd.seq and self._cmd_fresh(now):
            self.counts["old"] += 1
            return
        start_by, deadline = msg.window(now)
        if now > start_by:  # too late to begin: the previous command runs out
            self.counts["late"] += 1
            return
        self.cmd, self.cmd_rx_s = msg, now
        if not self.done and now >= self.t0_s:
            self._cmd_rx.append(now - self.t0_s)
        if not self.done:  # the base executes a command when it arrives
            self._integrate(now)
            self.u_mps = np.array([msg.vx_mps, msg.vy_mps])
            self.deadline_s = deadline


def max_gap_s(times_s: list[float]) -> float:
    """The longest interval between consecutive ``times_s`` (s); 0 with fewer than two."""
    return max((b - a for a, b in pairwise(times_s)), default=0.0)
