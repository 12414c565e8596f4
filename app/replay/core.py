"""The replay: the safety filter offline on a ROS 2 recording (no files written, no plots).

The bag is a bare ``.mcap`` file or a rosbag2 folder (MCAP or sqlite3), read
by :mod:`safenav.ros2.bag`. For every command:

- **its time** is its header stamp (TwistStamped, Odometry), else its log time;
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
command poses lie within the map's extent or more than ``max_in_obstacles``
(0.5) of them lie inside obstacles (d ≤ 0); ``check_map=False``
(``--no-map-check``) replays anyway.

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

from robot.safety_filter.build import build_filter
from robot.safety_filter.config import (
    SINGLE_INTEGRATOR,
    FilterConfig,
    FirstOrderLagSpec,
    SingleIntegratorSpec,
)
from robot.safety_filter.rcbf import SolveStatus
from safenav.errors import ConfigError, TrajectoryError
from safenav.field import DistanceField
from safenav.maps import OccupancyMap, load_map_yaml
from safenav.messages import Pose2D
from safenav.ros2 import convert
from safenav.ros2.bag import Bag, open_bag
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

    def __post_init__(self) -> None:
        for name in ("pose_timeout_s", "odom_timeout_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigError("must be a time > 0 s", field=f"replay.{name}", value=v)
        for name in ("min_map_coverage", "max_in_obstacles"):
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


def _msg_time(msg: Any, log_time_ns: int) -> float:
    header = getattr(msg, "header", None)
    if header is not None and (header.stamp.sec or header.stamp.nanosec):
        return convert.stamp_s(header)
    return log_time_ns * 1e-9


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
    wanted = {opts.cmd_topic, *tf_topics, *([pose_topic] if pose_topic else [])}
    if odom_topic:
        wanted.add(odom_topic)
    if grid_topic and opts.map_yaml is None:
        wanted.add(grid_topic)
    n_pose = 0
    for m in bag.messages(wanted):
        if m.topic in tf_topics:
            rec.tf.add_message(m.msg, static=m.topic == "/tf_static")
        if m.topic == opts.cmd_topic:
            rec.cmds.append((_msg_time(m.msg, m.log_time_ns), m.msg))
        if m.topic == pose_topic:
            t = _msg_time(m.msg, m.log_time_ns)
            pose = convert.pose_from_ros(m.msg, seq=n_pose, stamp=t)
            n_pose += 1
            if pose is not None:
                rec.poses.append((t, pose))
        if m.topic == grid_topic and rec.grid is None:
            rec.grid = m.msg
        if m.topic == odom_topic:
            parts = convert.twist_parts(m.msg.twist)
            if parts is not None:
                rec.odom.append((_msg_time(m.msg, m.log_time_ns), parts[0], parts[1]))
    rec.cmds.sort(key=lambda c: c[0])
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
) -> tuple[float, float] | None:
    """The odometry's velocity (map frame) at ``t``: the latest sample no older than
    ``odom_timeout_s``, rotated with the pose's yaw; None without one."""
    i = bisect.bisect_right(times, t) - 1
    if i < 0 or t - rec.odom[i][0] > opts.odom_timeout_s:
        return None
    _, vx, vy = rec.odom[i]
    return convert.body_to_map(vx, vy, yaw)


def check_map(
    xy_m: np.ndarray[Any, np.dtype[np.float64]],
    occ: OccupancyMap,
    field_: DistanceField,
    opts: ReplayOptions,
    source: str,
) -> dict[str, Any]:
    """The map check (see the module docstring); raises ConfigError when it fails."""
    n = len(xy_m)
    if n == 0:
        return {"poses": 0}
    x0, y0, x1, y1 = occ.bounds
    inside = (xy_m[:, 0] >= x0) & (xy_m[:, 0] <= x1) & (xy_m[:, 1] >= y0) & (xy_m[:, 1] <= y1)
    d = field_.query_many(xy_m[:, 0], xy_m[:, 1])[0]
    in_obst = inside & (np.asarray(d) <= 0.0)
    res = {
        "poses": n,
        "in_map_fraction": round(float(inside.mean()), 4),
        "in_obstacles_fraction": round(float(in_obst.mean()), 4),
        "min_map_coverage": opts.min_map_coverage,
        "max_in_obstacles": opts.max_in_obstacles,
        "checked": opts.check_map,
    }
    if not opts.check_map:
        return res
    why = []
    if res["in_map_fraction"] < opts.min_map_coverage:
        why.append(
            f"only {100 * res['in_map_fraction']:.1f} % of the {n} poses lie within its extent "
            f"[{x0:g}, {x1:g}] × [{y0:g}, {y1:g}] m (needs ≥ {100 * opts.min_map_coverage:g} %)"
        )
    if res["in_obstacles_fraction"] > opts.max_in_obstacles:
        why.append(
            f"the robot sits inside obstacles at {100 * res['in_obstacles_fraction']:.1f} % of "
            f"the poses (at most {100 * opts.max_in_obstacles:g} %)"
        )
    if why:
        raise ConfigError(
            f"is not the map of this recording: {'; '.join(why)}. Give the robot's map with "
            "--map, or --no-map-check to replay anyway",
            source=source,
            field="--map",
        )
    return res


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
    for t, msg in rec.cmds:
        pose, how, age = _pose_at(rec, t, opts, times)
        if pose is None:
            counts["stale_pose" if how == "stale" else "no_pose"] += 1
            continue
        counts["pose_from_tf" if how == "tf" else "pose_from_topic"] += 1
        parts = convert.twist_parts(msg.twist if rec.cmd_source == MEASURED else msg)
        if parts is None:
            counts["invalid"] += 1
            continue
        steps.append((t, pose, convert.body_to_map(parts[0], parts[1], pose[2]), age))
    xy = np.asarray([p[:2] for _, p, _, _ in steps], dtype=np.float64).reshape(-1, 2)
    map_check = check_map(xy, occ, field_, opts, src)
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
    for t, (x, y, yaw), u_ref, age in steps:
        v_now = _velocity_at(rec, t, yaw, opts, odom_times) if core.needs_velocity else None
        if core.needs_velocity and v_now is None:
            counts["stale_velocity"] += 1  # the node's rule: no fresh velocity → stop
            res = None
        else:
            res = core.step(x, y, u_ref, pose_age_s=age, v_now=v_now)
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
    return rep, occ
