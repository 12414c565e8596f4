"""The safety filter node: binds the running filter (:func:`build_filter`) to a Bus and a Clock.

Inputs: ``Topics.pose_estimate`` (Pose2D x̂), ``Topics.cmd_ref``
(VelocityCommand u_ref), ``Topics.field`` (FieldMsg, subscribed with history
for latched fields) and, when an option reads the base's velocity
(``braking``; ``sampled_data`` on a lagging plant), ``Topics.velocity``
(MeasuredVelocity). At start, and every ``field_query_period_s`` while it has
no field, it also queries ``Topics.field_query``.

**Filtering on arrival.** A new reference is filtered and published at once;
a newer pose re-filters the held reference, at most ``refilter_max_hz``
(default ``rate_hz``) times a second; and when nothing was published for one period
(1 / ``rate_hz``) the heartbeat publishes, applying the stale-input rules.
Every published command is filtered at the newest pose and carries its window
(:class:`VelocityCommand`): ``start_by_s`` = its stamp + ``command_latency_s``
and ``deadline_s`` = its stamp + the horizon H = 1 / ``rate_hz`` +
``command_jitter_s``, the hold ``sampled_data`` and ``braking`` certify; the
base brakes at the deadline, so a starved filter (or a lost command) never
makes it hold a command longer than certified; a command begun late (up to the
latency) from a velocity measured a while ago is covered by the switch margin
(docs/robust_constraint.md § 5c). After each command a :class:`FilterStep` on
``Topics.filter_step`` reports the step's exact inputs (pose and its age, u_ref, the
measured velocity and its age, the field version and swaps), so that a recording
replays exactly (``safenav replay``). A FilterStatus goes out at ``status_rate_hz``
on ``Topics.filter_status``, with the filter configuration it runs
(``config``: :meth:`FilterConfig.filter_values` plus the plant). Rules, first
match wins (ages on the bus clock):

1. no valid field yet → u = 0, mode ``no_field``; a newer field refused because it
   was built for a smaller reach than this filter reads (a misconfigured EDF server:
   the field in use may lack what the newer one has) → u = 0, mode
   ``field_refused``, until a field it can use arrives;
2. no pose, or pose age > ``pose_timeout_s`` → u = 0, mode ``stale_pose``;
3. an option reads the velocity and none came, or it is older than
   ``velocity_timeout_s`` → u = 0, mode ``stale_velocity`` (counted, logged
   at most once per 5 s);
3b. an obstacle source of the config's ``sources`` has no reading yet, or its reading is
   older than its ``timeout_s`` → u = 0, mode ``stale_source`` (counted, logged at most once
   per 5 s; collision_monitor's ``source_timeout``). Each source's messages come on its
   kind's topic (``Topics.scan``, ``cloud``, ``costmap``, ``occupancy_grid``; the message
   names its source) and become a local field at arrival
   (:class:`robot.safety_filter.sources.SourceInputs`);
4. with ``neighbours`` (mutual awareness): a robot of the fleet (``fleet``, the
   scenario's ``robots:``) not heard yet, or any robot heard whose last announcement
   arrived more than ``neighbour_timeout_s`` ago → u = 0, mode ``stale_neighbour``
   (counted, logged at most once per 5 s): what is not heard may be anywhere;
5. no reference, or its age > ``ref_timeout_s`` → the filter is applied to
   u_ref = 0 and its result is sent (inside the margin a filtered zero
   backs the robot out), mode ``stale_ref``;
6. otherwise u = filter(u_ref) at x̂ (with the pose's age and yaw, the measured velocity,
   the sources' local fields with their ages and the other robots' announcements, aged:
   :mod:`robot.safety_filter.neighbours`), mode ``filtering``; a reading within its error
   of the footprint stops the robot, mode ``in_contact`` (counted, logged);

and a solver result with status invalid_input / solver_error / infeasible
is replaced by u = 0, mode ``invalid``. Nothing unfiltered is ever sent.

**Announcements.** Every 1 / ``announce_rate_hz`` (once it has a pose) the node puts
its robot's :class:`~safenav.messages.Announcement` on ``Topics.announce``: the newest
x̂ with its age, ε, V (``v_max_mps``; without one the messages' speed bound), its disc
footprint (``radius_m``, else γ), ``cooperative`` = it runs with ``neighbours``, and
``path_m`` (:meth:`FilterConfig.path_bound_m`). With ``neighbours`` it reads every
robot's (``safenav/*/announce``); a robot heard for the first time voids the braking
check's certificate (it never checked against it).

Fields are swapped in whole or not at all: decode (checksum of the message),
:meth:`DistanceField.from_bytes` (its own checksum), then one swap of the
field and the solver's margin for it. A field that fails any step, or that was
built for a smaller reach than the filter's (:meth:`SafetyFilterCore.set_field`), is
counted in ``rejected`` and the old one kept. Which field is newer is the rule of
:class:`safenav.versions.VersionGate`: within one producer run (``origin``) a
higher version; another origin's field when its version is higher, or when
the held origin has been silent for ``field_origin_timeout_s`` (its server is
gone: a restart on another host or after a reboot may start lower; counted in
``origin_changes``). An older version of the held origin is counted in ``old``
and ignored; the current version again (a latched re-send) is ignored.
Messages that fail decode are counted in ``rejected``; an older or equal
``seq`` than the last accepted is counted in ``old`` and ignored (see
:class:`safenav.runtime.intake.Inbox`).

On a WallClock, field decoding and the blocking field query run on a worker
thread (:class:`safenav.runtime.intake.Offloader`); on a SimClock everything is inline
and deterministic.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from robot.safety_filter.build import build_filter
from robot.safety_filter.config import FilterConfig, SafetyFilterConfig
from robot.safety_filter.neighbours import Heard, NeighbourTable
from robot.safety_filter.rcbf import FilterResult, SolveStatus
from robot.safety_filter.sources import SourceInputs
from robot.safety_filter.warmup import warm_up
from safenav.bus import Bus
from safenav.errors import FieldFormatError, FieldReachError, MessageError
from safenav.field import DistanceField
from safenav.messages import (
    MAX_SPEED_MPS,
    Announcement,
    DiscFootprint,
    FieldDeltaMsg,
    FieldMsg,
    FilterMode,
    FilterStatus,
    FilterStep,
    Footprint,
    MeasuredVelocity,
    Message,
    PolygonFootprint,
    Pose2D,
    VelocityCommand,
    decode,
    encode,
)
from safenav.ratelog import RateLimitedLog
from safenav.roster import Roster
from safenav.runtime.intake import Inbox, Intake, Offloader
from safenav.runtime.node import NodeBase
from safenav.sources import KINDS
from safenav.topics import DEFAULT_ROBOT, Topics
from safenav.versions import VersionGate

log = logging.getLogger(__name__)

SERVICE = Roster.safety_filter.name
_BAD = (SolveStatus.INVALID_INPUT, SolveStatus.SOLVER_ERROR, SolveStatus.INFEASIBLE)
#: Counter names reported in FilterStatus.counts.
COUNT_NAMES = (
    "commands",
    "stops",
    "rejected",
    "old",
    "origin_changes",
    "field_swaps",
    "delta_swaps",
    "delta_no_base",
    "field_queries",
    "stale_velocity",
    "uncertified",
    "relaxed",
    "stale_source",
    "contact",
    "stale_neighbour",
    "announcements",
)


@dataclass(frozen=True)
class _Decoded:
    """Result of the (possibly offloaded) decode of a field or a zone delta."""

    msg: FieldMsg | FieldDeltaMsg | None
    field: DistanceField | None
    error: str | None
    #: Checksum of the field's base (what a zone delta must name to apply on it).
    base_checksum: str | None = None
    #: Not built: the version gate refused it when the decode was submitted.
    skipped: bool = False


class SafetyFilterNode(NodeBase):
    """Safety filter for ``robot`` on ``bus`` (see the module docstring).

    ``offload``: decode fields and run the field query on a worker thread
    (default: only when the bus clock is not a SimClock).
    """

    SERVICE = SERVICE

    def __init__(
        self,
        bus: Bus,
        config: SafetyFilterConfig,
        *,
        robot: str = DEFAULT_ROBOT,
        offload: bool | None = None,
    ) -> None:
        super().__init__(bus, robot=robot)
        self.config = config
        self.core = build_filter(
            config.filter,
            config.plant,
            max_pose_age_s=config.pose_timeout_s,
            max_velocity_age_s=config.velocity_timeout_s,
        )
        self.pose: Inbox[Pose2D] = Inbox(config.pose_timeout_s, check_stamps=config.check_stamps)
        self.ref: Inbox[VelocityCommand] = Inbox(
            config.ref_timeout_s, check_stamps=config.check_stamps
        )
        self.velocity: Inbox[MeasuredVelocity] = Inbox(
            config.velocity_timeout_s, check_stamps=config.check_stamps
        )
        #: The obstacle sources' last readings as local fields (none without ``sources``).
        self.sources = SourceInputs(config.filter, config.plant, check_stamps=config.check_stamps)
        #: What the node runs, as it reports it (FilterStatus.config).
        self.running_config: dict[str, bool | int | float | str | None] = {
            **config.filter.filter_values(),
            **{f"plant_{k}": v for k, v in config.plant.model_dump().items()},
        }
        self._period_s = 1.0 / config.rate_hz
        #: Every u_safe's window: begun within the latency, held until the horizon the step
        #: certified (its period plus the jitter), then the base brakes.
        self._latency_s = config.command_latency_s
        self._horizon_s = config.horizon_s
        self._refilter_s = 1.0 / (config.refilter_max_hz or config.rate_hz)
        self._published_s = -math.inf
        self._due_s = math.nan  # when the heartbeat is due (bus clock)
        self._ratelog = RateLimitedLog(log)
        #: The last whole field swapped in (deltas since are in :attr:`field_version`).
        self.field_msg: FieldMsg | None = None
        #: Which field is newer: versions within an origin, another origin's field once
        #: the held one's producer fell silent (safenav.versions).
        self.versions = VersionGate(config.field_origin_timeout_s)
        self.field_rx_s = -math.inf
        #: (origin, version) of a newer field refused for its reach (None: none since the
        #: field in use): the filter stops in mode field_refused until it can use one.
        self._refused: tuple[str, int] | None = None
        self._base_checksum: str | None = None
        self._pending_delta: bytes | None = None
        #: The other robots' announcements (with ``neighbours``).
        self.neighbours = NeighbourTable(
            robot,
            config.fleet,
            timeout_s=config.neighbour_timeout_s,
            capacity=config.max_neighbours,
            check_stamps=config.check_stamps,
        )
        self._announce_seq = 0
        self.mode = FilterMode.NO_FIELD
        self.last_result: FilterResult | None = None
        self.last_command: VelocityCommand | None = None
        #: The arguments of the last step that ran (pose, its age, u_ref, v_now, v_now's
        #: age): what its FilterStep reports; None where the rules stopped before the step.
        self.step_args: (
            tuple[Pose2D, float, tuple[float, float], tuple[float, float] | None, float] | None
        ) = None
        #: The neighbour rows the last step that ran was given (flat), None without them.
        self.step_rows: list[float] | None = None
        self.counts: Counter[str] = Counter(dict.fromkeys(COUNT_NAMES, 0))
        self.intake = Intake(self.counts, log)
        inline = None if offload is None else not offload
        self._offload = Offloader(self.clock, inline=inline, name="safety_filter")
        self._query_in_flight = False
        self._seq = 0
        self._status_seq = 0

    # --- lifecycle ------------------------------------------------------------------

    def on_start(self) -> None:
        """Compile (or load) the step's kernels, subscribe, ask for the field, start the timers,
        declare liveliness."""
        log.info("filter step compiled in %.2f s", warm_up(self.config.filter))
        t = self.topics
        self.subscribe(t.field, self._on_field, history=True)
        self.subscribe(t.field_delta, self._on_delta, history=True)
        self.subscribe(t.pose_estimate, self._on_pose)
        self.subscribe(t.cmd_ref, self._on_ref)
        if self.core.needs_velocity:
            self.subscribe(t.velocity, self._on_velocity)
        for kind in sorted({s.kind for s in self.sources.specs}):
            topic = Topics.carrying(KINDS[kind].MESSAGE)
            self.subscribe(getattr(t, topic.name), self._on_source)
        if self.config.neighbours:
            self.subscribe(t.readable(Topics.announce), self._on_announce)
        self.every(1.0 / self.config.announce_rate_hz, self.announce)
        self.request_field()
        self.every(self.config.field_query_period_s, self._maybe_query)
        self._arm_heartbeat()
        self.every(1.0 / self.config.status_rate_hz, self.publish_status)
        self.declare_alive()
        log.info(
            "safety_filter up: %g Hz, %s, plant %s%s",
            self.config.rate_hz,
            self.config.label(),
            self.config.plant.model,
            ", reads the measured velocity" if self.core.needs_velocity else "",
        )

    def on_close(self) -> None:
        """Stop the worker thread (pending results are dropped)."""
        self._offload.close()

    # --- state ----------------------------------------------------------------------

    @property
    def field(self) -> DistanceField | None:
        """The field in use (None before the first valid one)."""
        return self.core.field

    # --- filtering ------------------------------------------------------------------

    def compute(
        self, now: float | None = None
    ) -> tuple[FilterMode, FilterResult | None, tuple[float, float]]:
        """Apply the rules (module docstring) at ``now`` (default the clock's):
        ``(mode, solver result, u_safe)``."""
        now = self.clock.now() if now is None else now
        self.step_args = None
        if self.core.field is None:
            return FilterMode.NO_FIELD, None, (0.0, 0.0)
        if self._refused is not None:
            return FilterMode.FIELD_REFUSED, None, (0.0, 0.0)
        pose = self.pose.msg
        pose_age = self.pose.age_s(now)
        if pose is None or pose_age is None or pose_age > self.pose.timeout_s:
            return FilterMode.STALE_POSE, None, (0.0, 0.0)
        v_now: tuple[float, float] | None = None
        v_now_age = 0.0
        if self.core.needs_velocity:
            vel = self.velocity.msg
            age = self.velocity.age_s(now)
            if vel is None or age is None or not self.velocity.fresh(now):
                return FilterMode.STALE_VELOCITY, None, (0.0, 0.0)
            v_now, v_now_age = (vel.vx_mps, vel.vy_mps), age
        ages: tuple[float, ...] = ()
        if self.sources:
            if self.sources.stale(now) is not None:
                return FilterMode.STALE_SOURCE, None, (0.0, 0.0)
            ages = self.sources.ages(now)
        rows = None
        if self.config.neighbours:
            if self.neighbours.missing(now):
                return FilterMode.STALE_NEIGHBOUR, None, (0.0, 0.0)
            rows = self.neighbours.rows[: self.neighbours.fill(now, pose.x_m, pose.y_m)]
        ref = self.ref.msg
        if ref is not None and self.ref.fresh(now):
            mode, u_ref = FilterMode.FILTERING, (ref.vx_mps, ref.vy_mps)
        else:
            mode, u_ref = FilterMode.STALE_REF, (0.0, 0.0)
        self.step_args = (pose, pose_age, u_ref, v_now, v_now_age)
        self.step_rows = None if rows is None else rows.ravel().tolist()
        res = self.core.step(
            pose.x_m,
            pose.y_m,
            u_ref,
            pose_age_s=pose_age,
            v_now=v_now,
            v_now_age_s=v_now_age,
            neighbours=rows,
            yaw_rad=pose.yaw_rad,
            source_ages_s=ages,
        )
        ux, uy = float(res.u[0]), float(res.u[1])
        if res.status in _BAD or not (math.isfinite(ux) and math.isfinite(uy)):
            return FilterMode.INVALID, res, (0.0, 0.0)
        if res.contact:
            return FilterMode.IN_CONTACT, res, (0.0, 0.0)
        return mode, res, (ux, uy)

    def tick(self) -> None:
        """Filter now and publish u_safe (a new reference, a newer pose, or a direct call)."""
        self._publish(heartbeat=False)

    def _on_heartbeat(self) -> None:
        self._publish(heartbeat=True)

    def _publish(self, *, heartbeat: bool) -> None:
        if self._closed:
            return
        # One instant for the inputs' ages and the command's window: a pause between the
        # two (a starved process) shortens the window, it never stretches it.
        now = self.clock.now()
        mode, res, (ux, uy) = self.compute(now)
        if mode != self.mode:
            log.info("filter mode %s -> %s", self.mode.value, mode.value)
        if mode is FilterMode.STALE_SOURCE:
            self.counts["stale_source"] += 1
            name = self.sources.stale(now)
            age = None if name is None else self.sources.ages_by_name(now).get(name)
            self._ratelog.warning(
                "source",
                "stopping: obstacle source %s is %s",
                name,
                "silent (no reading yet)" if age is None else f"{age:.3f} s old",
            )
        if mode is FilterMode.IN_CONTACT:
            self.counts["contact"] += 1
            self._ratelog.warning(
                "contact",
                "stopping: a reading within its error of the footprint (in contact: %s)",
                ", ".join(self.sources.in_contact()) or "a reading at the footprint's edge",
            )
        if mode is FilterMode.STALE_VELOCITY:
            self.counts["stale_velocity"] += 1
            age = self.velocity.age_s(self.clock.now())
            self._ratelog.warning(
                "velocity",
                "stopping: the measured velocity (%s) is %s",
                self.topics.velocity,
                "missing" if age is None else f"{age:.3f} s old",
            )
        if mode is FilterMode.STALE_NEIGHBOUR:
            self.counts["stale_neighbour"] += 1
            self._ratelog.warning(
                "neighbour",
                "stopping: not heard (within %.2f s): %s",
                self.neighbours.timeout_s,
                ", ".join(self.neighbours.missing(now)),
            )
        self.mode, self.last_result = mode, res
        if mode is not FilterMode.FILTERING:
            self.counts["stops"] += 1
        if res is not None and res.certified is False:
            self.counts["uncertified"] += 1  # the braking check could not certify it
        if res is not None and res.slack > 0.0:
            self.counts["relaxed"] += 1  # the constraint needed slack: no guarantee claimed
        self._seq += 1
        cmd = VelocityCommand(
            vx_mps=ux,
            vy_mps=uy,
            source=SERVICE,
            seq=self._seq,
            stamp_s=now,
            start_by_s=now + self._latency_s,
            deadline_s=now + self._horizon_s,
        )
        self.last_command = cmd
        self.counts["commands"] += 1
        self.bus.publish(self.topics.cmd_safe, encode(cmd))
        self._published_s = self.clock.now()
        self._arm_heartbeat(heartbeat)
        self._publish_step(cmd, mode)

    def _publish_step(self, cmd: VelocityCommand, mode: FilterMode) -> None:
        """The step's exact inputs (:class:`FilterStep`), after its command went out."""
        ran = self.step_args
        pose, age, ref, v_now, v_age = ran if ran is not None else (None,) * 5
        step = FilterStep(
            mode=mode,
            command_seq=cmd.seq,
            x_m=None if pose is None else pose.x_m,
            y_m=None if pose is None else pose.y_m,
            pose_seq=None if pose is None else pose.seq,
            pose_age_s=age,
            ref=ref,
            v_now=v_now,
            v_now_age_s=v_age if v_now is not None else None,
            field_version=self.field_version,
            field_swaps=self.counts["field_swaps"] + self.counts["delta_swaps"],
            neighbours=self.step_rows if ran is not None else None,
            seq=cmd.seq,
            stamp_s=cmd.stamp_s,
        )
        self.bus.publish(self.topics.filter_step, encode(step))

    def _arm_heartbeat(self, after_heartbeat: bool = False) -> None:
        """Publish again one period after the last command, whatever arrives meanwhile.

        After a heartbeat the next one is due one period after the *due* time (a
        late timer does not stretch the period), unless it fell a period behind.
        """
        now = self.clock.now()
        due = self._due_s + self._period_s if after_heartbeat else now + self._period_s
        if not due > now:  # also NaN: the first arming
            due = now + self._period_s
        self._due_s = due
        self.later("heartbeat", due - now, self._on_heartbeat)

    def status(self) -> FilterStatus:
        """The current FilterStatus message."""
        now = self.clock.now()
        res = self.last_result
        h = None if res is None or not math.isfinite(res.h) else float(res.h)
        slack = 0.0 if res is None or not math.isfinite(res.slack) else max(0.0, float(res.slack))
        self._status_seq += 1
        return FilterStatus(
            mode=self.mode,
            h_m=h,
            slack=slack,
            field_version=self.field_version,
            field_age_s=None if self.field_msg is None else max(0.0, now - self.field_rx_s),
            pose_age_s=self.pose.age_s(now),
            ref_age_s=self.ref.age_s(now),
            velocity_age_s=self.velocity.age_s(now),
            source_ages_s=self.sources.ages_by_name(now),
            counts=dict(self.counts),
            config=self.running_config,
            seq=self._status_seq,
            stamp_s=now,
        )

    def publish_status(self) -> None:
        """Publish :meth:`status` on ``Topics.filter_status``."""
        if not self._closed:
            self.bus.publish(self.topics.filter_status, encode(self.status()))

    # --- the fleet --------------------------------------------------------------------

    def announcement(self, now: float | None = None) -> Announcement | None:
        """This robot's announcement at ``now`` (None before its first pose)."""
        now = self.clock.now() if now is None else now
        pose, age = self.pose.msg, self.pose.age_s(now)
        if pose is None or age is None:
            return None
        cfg = self.config
        v = cfg.v_max_mps if cfg.v_max_mps is not None else MAX_SPEED_MPS
        self._announce_seq += 1
        return Announcement(
            x_m=pose.x_m,
            y_m=pose.y_m,
            frame=pose.frame,
            epsilon_m=cfg.epsilon_m,
            pose_age_s=max(0.0, age),
            v_max_mps=v,
            footprint=announced_footprint(cfg),
            cooperative=cfg.neighbours,
            path_m=cfg.replace(v_max_mps=v).path_bound_m(cfg.plant),
            seq=self._announce_seq,
            stamp_s=now,
        )

    def announce(self) -> None:
        """Put this robot's announcement on ``Topics.announce`` (nothing before a pose)."""
        msg = None if self._closed else self.announcement()
        if msg is not None:
            self.bus.publish(self.topics.announce, encode(msg))
            self.counts["announcements"] += 1

    def _on_announce(self, key: str, payload: bytes) -> None:
        robot = self.topics.robot_of(key)
        if robot is None or robot == self.topics.robot:
            return
        msg = self.intake.decode(payload, Announcement, "announcement")
        if msg is None:
            return
        if msg.frame != "map":
            self.intake.reject("announcement", f"frame {msg.frame!r} is not 'map'")
            return
        held = self.neighbours.heard.get(robot)
        now = self.clock.now()
        if held is not None and msg.stamp_s <= held.stamp_s and now - held.rx_s <= 1.0:
            self.counts["old"] += 1  # an older one (reordered, replayed): ignored
            return
        if self.neighbours.hear(robot, Heard.of(msg, now)):
            log.info("heard %s (cooperative: %s)", robot, msg.cooperative)
            self.core.neighbour_joined()

    # --- inputs ---------------------------------------------------------------------

    def _reject(self, what: str, exc: Exception | str) -> None:
        self.intake.reject(what, exc)

    def _on_pose(self, _key: str, payload: bytes) -> None:
        now = self.clock.now()
        held = self.pose.msg
        self.intake.pose(payload, self.pose, now)
        if (
            self.pose.msg is not held
            and self.ref.fresh(now)
            and now - self._published_s >= self._refilter_s
        ):
            self.tick()  # the held reference at the newer pose

    def _on_ref(self, _key: str, payload: bytes) -> None:
        msg = self.intake.decode(payload, VelocityCommand, "u_ref")
        if msg is not None and self.intake.offer(self.ref, msg, self.clock.now()):
            self.tick()  # filter on arrival

    def _on_source(self, key: str, payload: bytes) -> None:
        """A source's reading: its local field, held with its arrival time (robot frame)."""
        decl = Topics.topic_of(key)
        if decl is None:
            return
        msg: Message | None = self.intake.decode(payload, decl.message, "source")
        if msg is None:
            return
        name = getattr(msg, "source", "")
        if self.sources.spec(name) is None:
            return  # a source this filter is not configured for
        try:
            lf = self.sources.offer(msg, self.clock.now())
        except (TypeError, ValueError) as exc:
            self._reject("source", f"{name}: {exc}")
            return
        if lf is None:
            self.counts["old"] += 1
            return
        self.core.set_local_field(lf)

    def _on_velocity(self, _key: str, payload: bytes) -> None:
        msg = self.intake.decode(payload, MeasuredVelocity, "velocity")
        if msg is None:
            return
        if msg.frame != "map":
            self.intake.reject("velocity", f"frame {msg.frame!r} is not 'map'")
            return
        self.intake.offer(self.velocity, msg, self.clock.now())

    @property
    def field_version(self) -> int | None:
        """Version of the field in use (None before the first)."""
        return self.versions.version

    def _wanted(self) -> Callable[[str, int], bool]:
        """Whether a field ``(origin, version)`` would be taken now (for the decode worker:
        a re-send or an older field is not built; the swap decides again)."""
        gate, now = self.versions, self.clock.now()
        return lambda origin, version: gate.accepts(origin, version, now)

    def _on_field(self, _key: str, payload: bytes) -> None:
        if self._closed:
            return
        wanted = self._wanted()

        def work() -> _Decoded:
            return _decode_field(payload, wanted)

        self._offload.submit(work, lambda dec: self._swap(dec, payload))

    def _on_delta(self, _key: str, payload: bytes) -> None:
        if self._closed:
            return
        wanted, base, base_checksum = self._wanted(), self.core.field, self._base_checksum

        def work() -> _Decoded:
            return _decode_delta(payload, wanted, base, base_checksum)

        self._offload.submit(work, lambda dec: self._swap(dec, payload, delta=True))

    def _swap(self, dec: _Decoded, payload: bytes, *, delta: bool = False) -> None:
        """Swap in a decoded field or zone delta whole, or reject / ignore it."""
        if self._closed:
            return
        kind = "delta" if delta else "field"
        now = self.clock.now()
        gate, current = self.versions, self.versions.version
        if dec.msg is not None:  # it decoded (its checksum holds): its producer is alive
            gate.heard(dec.msg.origin, now)
        if dec.error is not None:
            self._reject(kind, dec.error)
            return
        msg = dec.msg
        assert msg is not None
        if not gate.accepts(msg.origin, msg.version, now):
            if current is not None and msg.version < current:
                self.counts["old"] += 1
                log.info("ignored %s v%d (have v%d)", kind, msg.version, current)
            return
        if dec.skipped:  # refused when submitted, taken now (its origin's rival fell silent)
            (self._on_delta if delta else self._on_field)(self.topics.field, payload)
            return
        if current is not None and msg.version <= current:
            self.counts["origin_changes"] += 1
            log.warning(
                "field source changed: origin %s silent for %.1f s; taking %s v%d of origin %s",
                gate.origin,
                gate.origin_timeout_s,
                kind,
                msg.version,
                msg.origin,
            )
        field = dec.field
        if field is None or (delta and dec.base_checksum != self._base_checksum):
            # A delta on a base this node does not hold (yet): keep the field in use,
            # apply the delta once its base arrives, ask for the whole field now.
            assert delta
            self._pending_delta = payload
            self.counts["delta_no_base"] += 1
            self._ratelog.warning(
                "delta_no_base", "zone delta v%d on a base this node lacks: asking", msg.version
            )
            self.request_field()
            return
        try:
            # One swap: the field and the solver's margin for it, on the clock thread.
            self.core.set_field(field)
        except FieldReachError as exc:  # built for a smaller reach than this filter's
            # A newer field exists that this filter cannot use: the one it holds may lack
            # what the newer one has (a zone). Stop until a field it can use arrives.
            self._refused = (msg.origin, msg.version)
            self._reject(kind, str(exc))
            return
        except Exception as exc:  # a field with an unusable margin
            self._reject(kind, f"unusable margin {field.margin!r}: {exc}")
            return
        gate.took(msg.origin, msg.version, now)
        self._refused = None
        self.field_rx_s = now
        if isinstance(msg, FieldMsg):
            self.field_msg = msg
            self._base_checksum = dec.base_checksum
            self.counts["field_swaps"] += 1
            log.info("field v%d swapped in (%s)", msg.version, field.shape)
            pending, self._pending_delta = self._pending_delta, None
            if pending is not None:
                self._on_delta(self.topics.field_delta, pending)
        else:
            self.counts["delta_swaps"] += 1
            log.info(
                "field v%d swapped in (delta, %d zone parts)", msg.version, len(field.zone_parts)
            )

    # --- field query ----------------------------------------------------------------

    def _maybe_query(self) -> None:
        if self.core.field is None:
            self.request_field()

    def request_field(self) -> None:
        """Ask the EDF server's queryable for the current field (one query at a time)."""
        if self._closed or self._query_in_flight:
            return
        self._query_in_flight = True
        self.counts["field_queries"] += 1
        key, timeout = self.topics.field_query, self.config.field_query_timeout_s

        def work() -> list[bytes]:
            try:
                return self.bus.query(key, timeout_s=timeout)
            except Exception as exc:  # a transport problem is data, not a crash
                log.warning("field query failed: %s", exc)
                return []

        self._offload.submit(work, self._on_replies)

    def _on_replies(self, replies: list[bytes]) -> None:
        self._query_in_flight = False
        if not replies:
            log.debug("field query: no reply")
        for payload in replies:
            self._on_field(self.topics.field_query, payload)


def announced_footprint(cfg: FilterConfig) -> Footprint:
    """What a robot announces of its shape: its polygon footprint's convex hull grown by γ
    (its circumscribed disc, the pair constraint's, is ``cfg.radius``), else the disc of
    ``cfg.radius`` (``radius_m``, or a circle footprint's radius + γ, or γ)."""
    fp = cfg.footprint_shape
    if cfg.radius_m is None and fp.is_polygon:
        pts = [(float(x), float(y)) for x, y in fp.hull]
        return PolygonFootprint(points=pts, padding_m=float(cfg.gamma_m) + fp.radius_m)
    return DiscFootprint(radius_m=cfg.radius)


def _decode_field(payload: bytes, wanted: Callable[[str, int], bool]) -> _Decoded:
    """Decode and verify a FieldMsg and its field (if ``wanted``); never raises."""
    try:
        msg = decode(payload, FieldMsg)
    except MessageError as exc:
        return _Decoded(None, None, str(exc))
    if not wanted(msg.origin, msg.version):
        return _Decoded(msg, None, None, skipped=True)  # old or a re-send: not built
    try:
        field = DistanceField.from_bytes(msg.data)
        base_checksum = field.base_field.checksum
    except FieldFormatError as exc:
        return _Decoded(msg, None, str(exc))
    except Exception as exc:  # malformed inner structure
        return _Decoded(msg, None, f"undecodable field: {type(exc).__name__}: {exc}")
    return _Decoded(msg, field, None, base_checksum)


def _decode_delta(
    payload: bytes,
    wanted: Callable[[str, int], bool],
    field: DistanceField | None,
    base_checksum: str | None,
) -> _Decoded:
    """Decode a FieldDeltaMsg and apply it (if ``wanted``) on the base of ``field`` (whose
    base has ``base_checksum``); ``field`` None in the result when the delta names
    another base. Never raises."""
    try:
        msg = decode(payload, FieldDeltaMsg)
    except MessageError as exc:
        return _Decoded(None, None, str(exc))
    if not wanted(msg.origin, msg.version):
        return _Decoded(msg, None, None, skipped=True)
    if field is None or msg.base_checksum != base_checksum:
        return _Decoded(msg, None, None, msg.base_checksum)
    try:
        new = field.with_zone_delta(msg.data)
    except FieldFormatError as exc:
        return _Decoded(msg, None, str(exc))
    except Exception as exc:  # malformed inner structure
        return _Decoded(msg, None, f"undecodable zone delta: {type(exc).__name__}: {exc}")
    return _Decoded(msg, new, None, base_checksum)
