"""The replay: the safety filter offline on a ROS 2 recording (no files written, no plots).

The bag is a bare ``.mcap`` file or a rosbag2 folder (MCAP or sqlite3), read
by :mod:`safenav.ros2.bag`. For every command:

- **its time** is on the replay's one time base (:mod:`safenav.ros2.timebase`): the
  messages' header stamps where every topic used (commands, poses, TF, odometry, scans)
  has them and they are on one clock (they agree with ``/clock`` when the bag has it),
  else the bag's log times for every topic; ``time_base`` (``--time header|log``)
  forces one. A mismatch between stamps and log times (a recording made in simulation:
  stamps on ``/clock``'s time, log times on the wall clock) is detected and said;
- **the robot's pose** at that time comes from TF the way Nav2 composes it:
  ``map→odom`` (localization: AMCL's correction, held between its updates for
  at most ``pose_timeout_s``) ∘ ``odom→base_link`` (odometry, interpolated
  between samples at most ``odom_timeout_s`` apart), both interpolated to the
  command's time (:class:`safenav.ros2.tf.PlanarTf`). Where TF does not give
  it, the latest message of the pose topic (default the first of
  ``/amcl_pose``, ``/pose``, ``/odom`` present) at or before the command, if
  not older than ``pose_timeout_s``; else the command is counted
  (``no_pose``/``stale_pose``) and not filtered. The defaults suit AMCL-rate
  localization (≈ 1–2 Hz): a 2 s hold, 0.25 s odometry gaps;
- **the command** is ``cmd_topic``: Twist or TwistStamped (``/cmd_vel``), or,
  when it names an Odometry topic (``--cmd-topic /odom``), its twist — the
  *measured* velocity, not what was commanded (said in the output); body frame,
  rotated into the map frame with the pose's yaw;

and is passed through the filter at that pose — the filter the node runs,
built by :func:`robot.safety_filter.build.build_filter` from the same
configuration (``--config`` the node's config YAML, or ``--scenario`` a
scenario's ``filter`` and ``plant`` sections; the ε/β/γ/α/V flags override),
with the pose's age (``latency_aware``) and, where an option reads the base's
velocity (``braking``; ``sampled_data`` on a lagging plant), the twist of the
bag's Odometry topic at the command's time (``--odom-topic``, default the
first Odometry topic; a command without a velocity sample within
``odom_timeout_s`` is counted ``stale_velocity`` and answered with a stop,
as the node does).

The map is ``--map MAP.yaml`` or ``/map`` in the bag. Before filtering, the
replay checks that the map is the robot's: it refuses (ConfigError naming the
map and the numbers) when fewer than ``min_map_coverage`` (0.9) of the
command poses lie within the map's extent, when more than ``max_in_obstacles``
(0.5) of them lie inside obstacles (d ≤ 0), or, where the bag has a LaserScan
(``scan_topic``), when fewer than ``min_scan_fit`` (0.7) of the scans' endpoints
lie within ``scan_tolerance_m`` of the map's obstacles at the replay's poses
(:mod:`app.replay.scancheck`: a map a metre off still holds the poses in free
space, not the scans' endpoints on its walls); ``check_map=False``
(``--no-map-check``) replays anyway. Without a scan the report says the map was
checked only for extent and obstacles. A replay in which no command had a pose is
an error that says why (the poses' ages, the time base), never a map accepted
unchecked. The report's notes say how the bag was read (a recording cut short:
what was recovered), the time base, poses of another frame used as map-frame
poses (``--no-tf`` with ``/odom``), and where h(x̂) < 0.

:func:`replay` returns a :class:`ReplayReport`: the sources (pose, commands),
counts, the map check, the fraction of commands the filter changed by more
than ``threshold_mps``, max / mean ``‖u_safe − u_ref‖`` and every changed
command (t, x̂, u_ref, u_safe, h). :mod:`app.replay.figure` draws it;
:mod:`app.replay.cli` is the command (``--out DIR``: ``replay.json`` and
``replay.png``).
"""

from __future__ import annotations

import bisect
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.replay.scancheck import SCAN_TYPE, ScanFit, scan_fit
from robot.safety_filter.build import build_filter
from robot.safety_filter.config import FilterConfig
from robot.safety_filter.rcbf import SolveStatus
from safenav.errors import ConfigError, TrajectoryError
from safenav.field import DistanceField
from safenav.maps import OccupancyMap, load_map_yaml
from safenav.messages import Pose2D
from safenav.plantspec import SINGLE_INTEGRATOR, FirstOrderLagSpec, SingleIntegratorSpec
from safenav.ros2 import convert, timebase
from safenav.ros2.bag import Bag, BagMessage, open_bag
from safenav.ros2.tf import PlanarTf

log = logging.getLogger(__name__)

POSE_TYPES = (
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "geometry_msgs/msg/PoseStamped",
    "nav_msgs/msg/Odometry",
)
CMD_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
ODOM_TYPE = "nav_msgs/msg/Odometry"
TF_TYPE = "tf2_msgs/msg/TFMessage"
DEFAULT_POSE_TOPICS = ("/amcl_pose", "/pose", "/odom")
MEASURED = "measured velocity (Odometry twist), not commands"
#: The paper's filter with its defaults (ε 0.25 m, β 0.95, γ 0.29 m, α 1/s).
DEFAULT_FILTER = FilterConfig()
_BAD = (SolveStatus.INVALID_INPUT, SolveStatus.SOLVER_ERROR, SolveStatus.INFEASIBLE)


@dataclass(frozen=True)
class ReplayOptions:
    """What to read and how to filter (``filter`` on a base with ``plant``; times in s)."""

    pose_topic: str | None = None
    cmd_topic: str = "/cmd_vel"
    map_topic: str = "/map"
    map_yaml: Path | None = None
    filter: FilterConfig = DEFAULT_FILTER
    plant: SingleIntegratorSpec | FirstOrderLagSpec = SINGLE_INTEGRATOR
    odom_topic: str | None = None
    pose_timeout_s: float = 2.0
    odom_timeout_s: float = 0.25
    threshold_mps: float = 0.01
    use_tf: bool = True
    map_frame: str = "map"
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    check_map: bool = True
    min_map_coverage: float = 0.9
    max_in_obstacles: float = 0.5
    #: The time base (safenav.ros2.timebase): ``auto``, or forced ``header`` / ``log``.
    time_base: timebase.Choice = "auto"
    #: The LaserScan topic of the map check's scan fit (default: /scan, else the first).
    scan_topic: str | None = None
    #: Refuse a map that fewer of the scan endpoints lie near (app.replay.scancheck).
    min_scan_fit: float = 0.7
    #: An endpoint fits within this distance of the map's obstacles, m.
    scan_tolerance_m: float = 0.15

    def __post_init__(self) -> None:
        for name in ("pose_timeout_s", "odom_timeout_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigError("must be a time > 0 s", field=f"replay.{name}", value=v)
        if self.time_base not in ("auto", "header", "log"):
            raise ConfigError("must be auto, header or log", field="--time", value=self.time_base)
        if not (math.isfinite(self.scan_tolerance_m) and self.scan_tolerance_m > 0.0):
            raise ConfigError(
                "must be a distance > 0 m", field="replay.scan_tolerance_m",
                value=self.scan_tolerance_m,
            )  # fmt: skip
        for name in ("min_map_coverage", "max_in_obstacles", "min_scan_fit"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ConfigError("must be a fraction in [0, 1]", field=f"replay.{name}", value=v)


@dataclass
class ReplayReport:
    """What the filter would have done to every recorded command."""

    bag: str
    pose_topic: str
    cmd_topic: str
    map_source: str
    t_s: list[float] = field(default_factory=list)
    xy_m: list[tuple[float, float]] = field(default_factory=list)
    u_ref: list[tuple[float, float]] = field(default_factory=list)
    u_safe: list[tuple[float, float]] = field(default_factory=list)
    h_m: list[float] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    poses_xy_m: list[tuple[float, float]] = field(default_factory=list)
    threshold_mps: float = 0.01
    pose_source: str = ""
    cmd_source: str = "commands"
    map_check: dict[str, Any] = field(default_factory=dict)
    #: The time base chosen (safenav.ros2.timebase.TimeBase.as_dict).
    time_base: dict[str, Any] = field(default_factory=dict)
    #: What the user must know about this replay, one line each (printed; in the JSON).
    notes: list[str] = field(default_factory=list)
    #: A recording of the stack replayed from its filter steps (app.replay.recorded): how
    #: the commands compare with the recorded u_safe; empty for other bags.
    recorded: dict[str, Any] = field(default_factory=dict)

    def delta(self) -> np.ndarray[Any, np.dtype[np.float64]]:
        """``‖u_safe − u_ref‖`` (m/s) per filtered command."""
        if not self.u_ref:
            return np.zeros(0)
        diff = np.asarray(self.u_safe, dtype=np.float64) - np.asarray(self.u_ref, dtype=np.float64)
        return np.asarray(np.linalg.norm(diff, axis=1), dtype=np.float64)

    def to_json(self) -> dict[str, Any]:
        d = self.delta()
        changed = np.flatnonzero(d > self.threshold_mps)
        return {
            "bag": self.bag,
            "pose_topic": self.pose_topic,
            "pose_source": self.pose_source,
            "cmd_topic": self.cmd_topic,
            "cmd_source": self.cmd_source,
            "map": self.map_source,
            "map_check": self.map_check,
            "time_base": self.time_base,
            "notes": self.notes,
            **({"recorded": self.recorded} if self.recorded else {}),
            "counts": {**self.counts, "filtered": len(d), "changed": len(changed)},
            "changed_fraction": float(len(changed) / len(d)) if len(d) else 0.0,
            "max_change_mps": float(d.max()) if len(d) else 0.0,
            "mean_change_mps": float(d.mean()) if len(d) else 0.0,
            "threshold_mps": self.threshold_mps,
            "min_h_m": float(np.nanmin(self.h_m)) if self.h_m else None,
            "changed": [
                {
                    "t_s": self.t_s[i],
                    "x_m": self.xy_m[i][0],
                    "y_m": self.xy_m[i][1],
                    "u_ref_mps": list(self.u_ref[i]),
                    "u_safe_mps": list(self.u_safe[i]),
                    "change_mps": float(d[i]),
                    "h_m": self.h_m[i],
                }
                for i in changed
            ],
        }


@dataclass
class _Recording:
    """What the replay needs from the bag, read once."""

    bag: Bag
    cmd_topic: str
    cmd_source: str
    pose_topic: str
    cmds: list[tuple[float, Any]] = field(default_factory=list)
    poses: list[tuple[float, Pose2D]] = field(default_factory=list)
    #: Odometry twists ``(t, vx, vy)`` in the body frame, when the filter reads the velocity.
    odom_topic: str = ""
    odom: list[tuple[float, float, float]] = field(default_factory=list)
    tf: PlanarTf = field(default_factory=PlanarTf)
    grid: Any | None = None
    time_base: timebase.TimeBase | None = None
    #: The frames the pose topic's poses are in.
    pose_frames: set[str] = field(default_factory=set)
    #: The LaserScan topic and its scans ``(t, msg)``, for the map check.
    scan_topic: str = ""
    scans: list[tuple[float, Any]] = field(default_factory=list)
    #: ``/tf_static``'s edges (sensor mounts), read with or without TF poses.
    mounts: PlanarTf = field(default_factory=PlanarTf)


def _tf_stamp(msg: Any) -> Any:
    """A TFMessage's stamp for the time base: its first transform's header (a TFMessage has
    no header of its own)."""
    return msg.transforms[0] if msg.transforms else msg


def _time_base(
    bag: Bag, raw: list[BagMessage], used: list[str], choice: timebase.Choice
) -> timebase.TimeBase:
    """The replay's one time base (:mod:`safenav.ros2.timebase`) for the topics ``used``."""
    times = {t: timebase.TopicTimes(t, bag.topics[t]) for t in used}
    clock = []
    for m in raw:
        if m.topic == timebase.CLOCK_TOPIC:
            clock.append((m.log_time_ns, m.msg))
        elif m.topic in times:
            times[m.topic].add(m.log_time_ns, _tf_stamp(m.msg) if m.msgtype == TF_TYPE else m.msg)
    return timebase.choose(list(times.values()), timebase.Clock.from_samples(clock), choice)


def _read(path: Path, opts: ReplayOptions, *, needs_velocity: bool = False) -> _Recording:
    bag = open_bag(path)
    have = bag.describe()
    cmd_type = bag.topics.get(opts.cmd_topic)
    if cmd_type not in (*CMD_TYPES, ODOM_TYPE):
        odoms = bag.of_type(ODOM_TYPE)
        hint = f"; to replay the measured velocity, --cmd-topic {odoms[0]}" if odoms else ""
        raise TrajectoryError(
            f"{bag.path}: no Twist/TwistStamped (or Odometry) topic {opts.cmd_topic}; "
            f"topics in the bag: {have}{hint}"
        )
    pose_topic = opts.pose_topic or next(
        (t for t in DEFAULT_POSE_TOPICS if bag.topics.get(t) in POSE_TYPES), ""
    )
    if opts.pose_topic is not None and bag.topics.get(pose_topic) not in POSE_TYPES:
        raise TrajectoryError(
            f"{bag.path}: no pose topic {pose_topic} (PoseWithCovarianceStamped, PoseStamped "
            f"or Odometry); topics in the bag: {have}"
        )
    tf_topics = (
        [t for t in ("/tf", "/tf_static") if bag.topics.get(t) == TF_TYPE] if opts.use_tf else []
    )
    if not tf_topics and not pose_topic:
        raise TrajectoryError(
            f"{bag.path}: no pose: neither /tf nor a pose topic "
            f"({', '.join(DEFAULT_POSE_TOPICS)}); topics in the bag: {have}"
        )
    odom_topic = ""
    if needs_velocity:
        odom_topic = opts.odom_topic or next(iter(bag.of_type(ODOM_TYPE)), "")
        if bag.topics.get(odom_topic) != ODOM_TYPE:
            raise ConfigError(
                f"{bag.path}: the filter's options ({'+'.join(opts.filter.option_names())}) read"
                f" the base's measured velocity, and the bag has no Odometry topic"
                f" {odom_topic or ''}; topics in the bag: {have}",
                field="--odom-topic",
            )
    rec = _Recording(
        bag, opts.cmd_topic, MEASURED if cmd_type == ODOM_TYPE else "commands", pose_topic
    )
    rec.odom_topic = odom_topic
    grid_topic = (
        opts.map_topic if bag.topics.get(opts.map_topic) == "nav_msgs/msg/OccupancyGrid" else None
    )
    scans = bag.of_type(SCAN_TYPE)
    rec.scan_topic = opts.scan_topic or ("/scan" if "/scan" in scans else next(iter(scans), ""))
    if opts.scan_topic is not None and opts.scan_topic not in scans:
        raise TrajectoryError(
            f"{bag.path}: no LaserScan topic {opts.scan_topic}; topics in the bag: {have}"
        )
    # the topics whose times are compared: commands, poses (topic and TF), velocities, scans
    used = [opts.cmd_topic, *([pose_topic] if pose_topic else []), *tf_topics[:1]]
    used += [t for t in (odom_topic, rec.scan_topic) if t and t not in used]
    wanted = {*used, *tf_topics}
    if bag.topics.get("/tf_static") == TF_TYPE:
        wanted.add("/tf_static")
    if bag.topics.get(timebase.CLOCK_TOPIC) == timebase.CLOCK_TYPE:
        wanted.add(timebase.CLOCK_TOPIC)
    if grid_topic and opts.map_yaml is None:
        wanted.add(grid_topic)
    raw = list(bag.messages(wanted))
    tb = rec.time_base = _time_base(bag, raw, [t for t in used if t in bag.topics], opts.time_base)
    n_pose = 0
    for m in raw:
        t = tb.time(m.log_time_ns, _tf_stamp(m.msg) if m.msgtype == TF_TYPE else m.msg)
        if m.topic in tf_topics:
            static = m.topic == "/tf_static"
            rec.tf.add_message(m.msg, static=static, t_s=None if tb.kind == "header" else t)
        if m.topic == "/tf_static":
            rec.mounts.add_message(m.msg, static=True)
        if m.topic == rec.scan_topic:
            rec.scans.append((t, m.msg))
        if m.topic == opts.cmd_topic:
            rec.cmds.append((t, m.msg))
        if m.topic == pose_topic:
            pose = convert.pose_from_ros(m.msg, seq=n_pose, stamp=t)
            n_pose += 1
            if pose is not None:
                rec.poses.append((t, pose))
                rec.pose_frames.add(pose.frame)
        if m.topic == grid_topic and rec.grid is None:
            rec.grid = m.msg
        if m.topic == odom_topic:
            parts = convert.twist_parts(m.msg.twist)
            if parts is not None:
                rec.odom.append((t, parts[0], parts[1]))
    rec.cmds.sort(key=lambda c: c[0])
    rec.scans.sort(key=lambda c: c[0])
    rec.poses.sort(key=lambda p: p[0])
    rec.odom.sort(key=lambda o: o[0])
    return rec


def _field(
    grid: Any | None, opts: ReplayOptions, bag: Path
) -> tuple[DistanceField, OccupancyMap, str]:
    if opts.map_yaml is not None:
        occ = load_map_yaml(opts.map_yaml)
        return DistanceField.from_map(occ), occ, str(opts.map_yaml)
    if grid is None:
        raise ConfigError(
            f"{bag}: no {opts.map_topic} in the bag; give --map MAP.yaml", field="--map"
        )
    m = convert.map_from_ros(grid)
    occ = OccupancyMap(convert.occupancy_grid(m), m.resolution_m, (m.origin[0], m.origin[1]))
    return DistanceField.from_map(occ), occ, f"{opts.map_topic} (in the bag)"


def _pose_at(
    rec: _Recording, t: float, opts: ReplayOptions, times: list[float]
) -> tuple[tuple[float, float, float] | None, str, float]:
    """``((x, y, yaw), source, age_s)`` at ``t``; source ``tf``, the pose topic, ``stale`` or
    ``none``. TF poses are interpolated to ``t`` (age 0); a pose message is as old as it is."""
    if rec.tf.has(opts.map_frame, opts.odom_frame) and rec.tf.has(opts.odom_frame, opts.base_frame):
        p = rec.tf.pose(
            t,
            map_frame=opts.map_frame,
            odom_frame=opts.odom_frame,
            base_frame=opts.base_frame,
            localization_hold_s=opts.pose_timeout_s,
            odom_gap_s=opts.odom_timeout_s,
        )
        if p is not None:
            return p, "tf", 0.0
    i = bisect.bisect_right(times, t) - 1
    if i < 0:
        return None, "none", math.nan
    tp, pose = rec.poses[i]
    if t - tp > opts.pose_timeout_s:
        return None, "stale", t - tp
    return (pose.x_m, pose.y_m, pose.yaw_rad), rec.pose_topic, t - tp


def _velocity_at(
    rec: _Recording, t: float, yaw: float, opts: ReplayOptions, times: list[float]
) -> tuple[tuple[float, float], float] | None:
    """The odometry's velocity (map frame) at ``t`` and its age (s): the latest sample no
    older than ``odom_timeout_s``, rotated with the pose's yaw; None without one."""
    i = bisect.bisect_right(times, t) - 1
    if i < 0 or t - rec.odom[i][0] > opts.odom_timeout_s:
        return None
    t_v, vx, vy = rec.odom[i]
    return convert.body_to_map(vx, vy, yaw), t - t_v


def check_map(
    xy_m: np.ndarray[Any, np.dtype[np.float64]],
    occ: OccupancyMap,
    field_: DistanceField,
    opts: ReplayOptions,
    source: str,
    *,
    scan: ScanFit | None = None,
) -> dict[str, Any]:
    """The map check (see the module docstring): the poses' extent and obstacles, and with
    ``scan`` the scan endpoints' fit; raises ConfigError when it fails."""
    n = len(xy_m)
    if n == 0:
        return {"poses": 0}
    x0, y0, x1, y1 = occ.bounds
    inside = (xy_m[:, 0] >= x0) & (xy_m[:, 0] <= x1) & (xy_m[:, 1] >= y0) & (xy_m[:, 1] <= y1)
    d = field_.query_many(xy_m[:, 0], xy_m[:, 1])[0]
    in_obst = inside & (np.asarray(d) <= 0.0)
    in_map, in_obstacles = round(float(inside.mean()), 4), round(float(in_obst.mean()), 4)
    res: dict[str, Any] = {
        "poses": n,
        "in_map_fraction": in_map,
        "in_obstacles_fraction": in_obstacles,
        "min_map_coverage": opts.min_map_coverage,
        "max_in_obstacles": opts.max_in_obstacles,
        "checked": opts.check_map,
        "checked_with": "extent, obstacles, scan" if scan is not None else "extent, obstacles",
        "scan": None if scan is None else {**scan.as_dict(), "min_fit": opts.min_scan_fit},
    }
    if not opts.check_map:
        return res
    why = []
    if in_map < opts.min_map_coverage:
        why.append(
            f"only {100 * in_map:.1f} % of the {n} poses lie within its extent "
            f"[{x0:g}, {x1:g}] × [{y0:g}, {y1:g}] m (needs ≥ {100 * opts.min_map_coverage:g} %)"
        )
    if in_obstacles > opts.max_in_obstacles:
        why.append(
            f"the robot sits inside obstacles at {100 * in_obstacles:.1f} % of "
            f"the poses (at most {100 * opts.max_in_obstacles:g} %)"
        )
    if scan is not None and scan.fit < opts.min_scan_fit:
        why.append(
            f"only {100 * scan.fit:.1f} % of the {scan.endpoints} endpoints of {scan.scans} scans"
            f" ({scan.topic}) lie within {scan.tolerance_m:g} m of its obstacles (needs ≥"
            f" {100 * opts.min_scan_fit:g} %, --min-scan-fit)"
        )
    if why:
        raise ConfigError(
            f"is not the map of this recording: {'; '.join(why)}. Give the robot's map with "
            "--map, or --no-map-check to replay anyway",
            source=source,
            field="--map",
        )
    return res


def _scan_fit(
    rec: _Recording, opts: ReplayOptions, field_: DistanceField, times: list[float]
) -> ScanFit | None:
    """The scans' fit to the map at the replay's poses (None without scans)."""
    if not rec.scans:
        return None
    frame = rec.scans[0][1].header.frame_id
    mount = rec.mounts.static_between(opts.base_frame, frame)
    return scan_fit(
        rec.scan_topic, rec.scans, lambda t: _pose_at(rec, t, opts, times)[0], mount, field_,
        tolerance_m=opts.scan_tolerance_m,
    )  # fmt: skip


def _map_notes(rep: ReplayReport, rec: _Recording, opts: ReplayOptions) -> list[str]:
    """What the map check did not see: without scans, only extent and obstacles; a laser
    mount not found; the estimate inside the γ margin of the map's obstacles."""
    out = []
    scan = rep.map_check.get("scan")
    if scan is None:
        out.append(
            "the map was checked only for extent and obstacles (no sensor_msgs/LaserScan in the"
            " bag): a map offset by less than the robot's free space around it passes"
        )
    elif scan["mount_in_base"] is None:
        frame = rec.scans[0][1].header.frame_id
        out.append(
            f"no {opts.base_frame}→{frame} in /tf_static: the laser was taken at the base for"
            " the scan fit"
        )
    h = [v for v in rep.h_m if math.isfinite(v)]
    if h and min(h) < 0.0:
        i = rep.h_m.index(min(h))
        out.append(
            f"min h(x̂) {min(h):.3f} m at t = {rep.t_s[i] - rep.t_s[0]:.1f} s ({rep.xy_m[i][0]:.2f},"
            f" {rep.xy_m[i][1]:.2f}): the estimate came within γ = {opts.filter.gamma_m:g} m"
            " of the map's obstacles — the robot drove that close, or the map is off"
            + ("" if scan is not None else " (a LaserScan topic would tell)")
        )
    return out


def _nothing_replayed(
    rec: _Recording, opts: ReplayOptions, counts: dict[str, int], stale_ages: list[float]
) -> str:
    """Why no command could be filtered (an error: there is nothing to check a map with)."""
    tb = rec.time_base
    why = [f"{rec.bag.path}: nothing to replay: none of the {len(rec.cmds)} commands on"
           f" {rec.cmd_topic} had a pose"]  # fmt: skip
    if stale_ages:
        why.append(
            f"{counts['stale_pose']} had one older than --pose-timeout {opts.pose_timeout_s:g} s"
            f" (median age {np.median(stale_ages):.4g} s)"
        )
    if counts["no_pose"]:
        why.append(f"{counts['no_pose']} came before the first pose")
    if tb is not None:
        why.append(tb.describe())
        if tb.mismatch and not tb.forced:
            why.append("if the stamps are what the commands should be compared with, --time header")
    return "; ".join(why)


def _pose_notes(rec: _Recording, opts: ReplayOptions, counts: dict[str, int]) -> list[str]:
    """What the user must know about where the poses came from."""
    if counts["pose_from_topic"] and rec.pose_frames - {opts.map_frame}:
        frames = ", ".join(sorted(rec.pose_frames - {opts.map_frame}))
        return [
            f"{counts['pose_from_topic']} poses of {rec.pose_topic} are in the {frames} frame,"
            f" not {opts.map_frame}: used as {opts.map_frame}-frame poses (no {opts.map_frame}→"
            f"{opts.odom_frame} correction: odometry drift goes uncorrected"
            + (", --no-tf" if not opts.use_tf else "")
            + ")"
        ]
    return []


def replay(bag: str | Path, opts: ReplayOptions | None = None) -> tuple[ReplayReport, OccupancyMap]:
    """Filter every recorded command offline; see the module docstring."""
    opts = opts if opts is not None else ReplayOptions()
    bag = Path(bag)
    core = build_filter(opts.filter, opts.plant)  # an option that cannot run fails here
    rec = _read(bag, opts, needs_velocity=core.needs_velocity)
    field_, occ, src = _field(rec.grid, opts, bag)
    core.set_field(field_)
    times = [t for t, _ in rec.poses]
    odom_times = [o[0] for o in rec.odom]
    counts = {
        "commands": len(rec.cmds),
        "poses": len(rec.poses),
        "no_pose": 0,
        "stale_pose": 0,
        "invalid": 0,
        "pose_from_tf": 0,
        "pose_from_topic": 0,
        "stale_velocity": 0,
    }
    steps: list[tuple[float, tuple[float, float, float], tuple[float, float], float]] = []
    stale_ages: list[float] = []
    for t, msg in rec.cmds:
        pose, how, age = _pose_at(rec, t, opts, times)
        if pose is None:
            counts["stale_pose" if how == "stale" else "no_pose"] += 1
            if how == "stale":
                stale_ages.append(age)
            continue
        counts["pose_from_tf" if how == "tf" else "pose_from_topic"] += 1
        parts = convert.twist_parts(msg.twist if rec.cmd_source == MEASURED else msg)
        if parts is None:
            counts["invalid"] += 1
            continue
        steps.append((t, pose, convert.body_to_map(parts[0], parts[1], pose[2]), age))
    if not steps:
        raise TrajectoryError(_nothing_replayed(rec, opts, counts, stale_ages))
    xy = np.asarray([p[:2] for _, p, _, _ in steps], dtype=np.float64).reshape(-1, 2)
    fit = _scan_fit(rec, opts, field_, times)
    map_check = check_map(xy, occ, field_, opts, src, scan=fit)
    pose_source = (
        f"tf {opts.map_frame}→{opts.odom_frame}→{opts.base_frame}"
        + (f", {rec.pose_topic} where TF has no pose" if rec.pose_topic else "")
        if counts["pose_from_tf"]
        else rec.pose_topic
    )
    rep = ReplayReport(
        str(bag), rec.pose_topic, rec.cmd_topic, src, threshold_mps=opts.threshold_mps,
        pose_source=pose_source, cmd_source=rec.cmd_source, map_check=map_check,
    )  # fmt: skip
    rep.poses_xy_m = [(float(x), float(y)) for x, y in xy]
    assert rec.time_base is not None
    rep.time_base = rec.time_base.as_dict()
    rep.notes = [rec.time_base.describe(), *rec.bag.notes(), *_pose_notes(rec, opts, counts)]
    if stale_ages:
        rep.notes.append(
            f"{len(stale_ages)} of {len(rec.cmds)} commands skipped: the pose was older than"
            f" --pose-timeout {opts.pose_timeout_s:g} s (median age {np.median(stale_ages):.3g} s)"
        )
    for t, (x, y, yaw), u_ref, age in steps:
        vel = _velocity_at(rec, t, yaw, opts, odom_times) if core.needs_velocity else None
        v_now, v_age = vel if vel is not None else (None, 0.0)
        if core.needs_velocity and v_now is None:
            counts["stale_velocity"] += 1  # the node's rule: no fresh velocity → stop
            res = None
        else:
            res = core.step(x, y, u_ref, pose_age_s=age, v_now=v_now, v_now_age_s=v_age)
        if res is None or res.status in _BAD:
            counts["invalid"] += res is not None
            u = (0.0, 0.0)
        else:
            u = (float(res.u[0]), float(res.u[1]))
        rep.t_s.append(t)
        rep.xy_m.append((x, y))
        rep.u_ref.append(u_ref)
        rep.u_safe.append(u)
        rep.h_m.append(float(res.h) if res is not None and math.isfinite(res.h) else math.nan)
    rep.counts = counts
    rep.notes += _map_notes(rep, rec, opts)
    return rep, occ
