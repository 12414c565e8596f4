"""The replay with obstacle sources: a bag's commands against its own sensor or costmap topics.

``safenav replay BAG --cmd-topic TOPIC --obstacle-topic TOPIC [--obstacle-topic ...]``:
each obstacle topic (``sensor_msgs/LaserScan``, ``sensor_msgs/PointCloud2``,
``nav2_msgs/Costmap`` — its type read from the bag's own message definitions, it is in no
distribution's typestore — or ``nav_msgs/OccupancyGrid``) is one of the filter's sources
(:mod:`safenav.sources`: the config's source whose ``ros_topic`` it is, else one of its
kind with that kind's defaults, named after the topic). Its messages become the safenav
messages the ROS 2 adapter would publish (their frame placed in the base frame by the
bag's static TF, or taken as the base frame when it is ``base_link`` / ``base_footprint``
/ ``--base-frame``), then local fields, as the filter node builds them.

- **Without a map or a pose** the filter runs against the sources alone, in the robot's
  frame: the robot at the origin, yaw 0 (the readings are relative to it; no
  localization error applies).
- **With a map and poses** (``--map`` or ``/map``, and TF or a pose topic, as
  :mod:`app.replay.core` finds them) it runs against both, in the map frame.

Every command is filtered at its log time with the node's rules: a source with no
message yet, or whose last one is older than its ``timeout_s`` (log times: the
recorder's clock, as the node ages its inputs by arrival), is a stop (``stale_source``);
a reading within its error of the footprint stops (``in_contact``). Without ``--v-max``
the speed bound V is the largest command in the bag (the sources need one; no command
is clipped by it). ``ref_wz`` passes when the filter is filtering (clipped to
``yaw_rate_max_rps`` with a polygon footprint or sources), else it is 0.

:func:`replay_sources` returns a :class:`SourceReplay`: one :class:`Row` per command
(``t_s``: log time since the bag's first message; reference and filtered body-frame
velocities; the mode), the counts and what ran; :mod:`app.replay.score` scores it as
collision_monitor's tests do.
"""

from __future__ import annotations

import bisect
import csv
import dataclasses
import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import app.replay.core as replay_core
from app.replay.core import CMD_TYPES, ODOM_TYPE, TF_TYPE, ReplayOptions
from robot.safety_filter.build import build_filter
from robot.safety_filter.local_field import LocalField
from robot.safety_filter.rcbf import SolveStatus
from robot.safety_filter.sources import SourceInputs
from safenav.errors import ConfigError, TrajectoryError
from safenav.field import DistanceField
from safenav.maps import OccupancyMap
from safenav.messages import FilterMode, Message
from safenav.ros2 import convert
from safenav.ros2.bag import open_bag
from safenav.ros2.tf import PlanarTf
from safenav.sources import KINDS, Mount, SourceSpec, kind_of_ros_type, source_of

_BAD = (SolveStatus.INVALID_INPUT, SolveStatus.SOLVER_ERROR, SolveStatus.INFEASIBLE)
#: Frames taken as the robot's base frame when the bag has no TF for them.
BASE_FRAMES = ("base_link", "base_footprint")
CSV_COLUMNS = ("t_s", "ref_vx", "ref_vy", "ref_wz", "safe_vx", "safe_vy", "safe_wz", "mode")


@dataclass(frozen=True)
class Row:
    """One replayed command: its log time since the bag's first message (s), the reference
    and the filtered command in the body frame (m/s, rad/s) and the filter's mode."""

    t_s: float
    ref: tuple[float, float, float]
    safe: tuple[float, float, float]
    mode: str


@dataclass
class SourceReplay:
    """What :func:`replay_sources` did: its rows, the sources it read, what ran, the counts."""

    bag: str
    cmd_topic: str
    frame: str  # "robot" (the sources alone) or "map"
    sources: list[dict[str, Any]]
    filter: dict[str, Any]
    v_max_note: str
    rows: list[Row] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    map_source: str | None = None

    def csv_text(self) -> str:
        """``replay.csv``: one row per command (:data:`CSV_COLUMNS`)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for r in self.rows:
            w.writerow([f"{r.t_s:.6f}", *(f"{v:.6g}" for v in (*r.ref, *r.safe)), r.mode])
        return buf.getvalue()

    def to_json(self) -> dict[str, Any]:
        modes: dict[str, int] = {}
        for r in self.rows:
            modes[r.mode] = modes.get(r.mode, 0) + 1
        doc: dict[str, Any] = {
            "bag": self.bag,
            "cmd_topic": self.cmd_topic,
            "frame": self.frame,
            "map": self.map_source,
            "sources": self.sources,
            "filter": self.filter,
            "v_max": self.v_max_note,
            "counts": {**self.counts, "filtered": len(self.rows)},
            "modes": modes,
        }
        return doc


@dataclass
class _Source:
    """One obstacle topic: its spec, its messages (log time since the start, message) and
    their local fields (built on first use)."""

    topic: str
    spec: SourceSpec
    times: list[float] = field(default_factory=list)
    msgs: list[Message] = field(default_factory=list)
    fields: dict[int, LocalField] = field(default_factory=dict)


def _name(topic: str) -> str:
    """A source name from a topic: ``/local_costmap/costmap`` → ``local_costmap.costmap``."""
    name = re.sub(r"[^A-Za-z0-9_.-]+", ".", topic.strip("/")).strip(".") or "source"
    return name[:64]


def source_specs(
    topics: list[str], types: dict[str, str], configured: list[SourceSpec], bag: Path
) -> list[SourceSpec]:
    """The filter's source for each obstacle topic (module docstring)."""
    out: list[SourceSpec] = []
    for topic in topics:
        ros_type = types.get(topic)
        kind = kind_of_ros_type(ros_type or "")
        if kind is None:
            known = ", ".join(t for k in KINDS.values() for t in k.ROS_TYPES)
            raise TrajectoryError(
                f"{bag}: --obstacle-topic {topic}: {ros_type or 'not in the bag'}; a source is"
                f" one of {known}"
            )
        spec = next((s for s in configured if s.ros_topic == topic), None)
        if spec is not None and spec.kind != kind:
            raise ConfigError(
                f"the config's source {spec.name} is a {spec.kind}; {topic} is a {ros_type}",
                field="--obstacle-topic",
                value=topic,
            )
        out.append(spec or KINDS[kind].SPEC(name=_name(topic), kind=kind, ros_topic=topic))
    return out


def _mount(tf: PlanarTf, frame: str, base: str) -> Mount | None:
    """The pose of ``frame`` in the base frame from the bag's TF, or None when unknown."""
    f = frame.lstrip("/")
    if f in (base, *BASE_FRAMES):
        return Mount()
    for b in (base, *BASE_FRAMES):
        p = tf.lookup(b, f, 0.0, max_gap_s=math.inf, hold_s=math.inf)
        if p is not None:
            return Mount(p[0], p[1], p[2])
    return None


def replay_sources(
    bag: str | Path, opts: ReplayOptions, obstacle_topics: list[str]
) -> tuple[SourceReplay, OccupancyMap | None]:
    """Filter every command against the bag's obstacle topics (module docstring)."""
    path = Path(bag)
    b = open_bag(path)
    cmd_type = b.topics.get(opts.cmd_topic)
    if cmd_type not in (*CMD_TYPES, ODOM_TYPE):
        raise TrajectoryError(
            f"{b.path}: no Twist/TwistStamped (or Odometry) topic {opts.cmd_topic}; topics in"
            f" the bag: {b.describe()}"
        )
    specs = source_specs(obstacle_topics, b.topics, list(opts.filter.sources), b.path)
    tf_topics = [t for t in ("/tf", "/tf_static") if b.topics.get(t) == TF_TYPE]
    tf = PlanarTf()
    srcs = [_Source(t, s) for t, s in zip(obstacle_topics, specs, strict=True)]
    by_topic = {s.topic: s for s in srcs}
    cmds: list[tuple[float, Any]] = []
    raw: list[tuple[_Source, float, Any]] = []
    counts = {"commands": 0, "source_messages": 0, "unplaced_frames": 0}
    read = list(b.messages({opts.cmd_topic, *obstacle_topics, *tf_topics}))
    # the bag's first message; a bag read by scanning (cut short) does not say: the first read
    start_s = (b.start_ns or min((m.log_time_ns for m in read), default=0)) * 1e-9
    for m in read:
        t = m.log_time_ns * 1e-9 - start_s
        if m.topic in tf_topics:
            tf.add_message(m.msg, static=m.topic == "/tf_static")
        elif m.topic == opts.cmd_topic:
            cmds.append((t, m.msg))
        else:
            raw.append((by_topic[m.topic], t, m.msg))
    counts["commands"] = len(cmds)
    for src, t, ros in raw:  # after TF is read: the frames' mounts are known
        frame = ros.header.frame_id if hasattr(ros, "header") else ""
        mount = _mount(tf, frame, opts.base_frame)
        if mount is None:
            counts["unplaced_frames"] += 1
            mount = Mount()
        msg = source_of(src.spec).from_ros(
            ros, src.spec, stamp_s=convert.stamp_s(ros.header), mount=mount, seq=len(src.msgs) + 1
        )
        src.times.append(t)
        src.msgs.append(msg)
        counts["source_messages"] += 1
    speeds = [_cmd_speed(msg, cmd_type) for _, msg in cmds]  # body frame: the norm is the same
    v_note = f"{opts.filter.v_max_mps} m/s (the filter's)"
    changes: dict[str, Any] = {"sources": [s.model_dump() for s in specs]}
    if opts.filter.v_max_mps is None:
        v = max([s for s in speeds if math.isfinite(s)], default=0.0) or 0.1
        changes["v_max_mps"] = v
        v_note = f"{v:g} m/s: the largest command in the bag (give --v-max)"
    cfg = opts.filter.replace(**changes)
    field_, occ, map_src, poses = _map_and_poses(path, opts, b.topics)
    frame = "map" if field_ is not None else "robot"
    core = build_filter(cfg, opts.plant, field_)
    if core.needs_velocity and frame == "robot":
        raise ConfigError(
            "options that read the base's velocity need the map frame (a map and poses)",
            field="--obstacle-topic",
        )
    inputs = SourceInputs(cfg, opts.plant)
    rep = SourceReplay(
        str(path), opts.cmd_topic, frame,
        [{"topic": s.topic, "name": s.spec.name, "kind": s.spec.kind, "messages": len(s.msgs),
          "timeout_s": s.spec.timeout_s, "noise_m": s.spec.noise_m} for s in srcs],
        {k: v for k, v in cfg.filter_values().items() if v is not None}, v_note,
        map_source=map_src,
    )  # fmt: skip
    clip_wz = bool(cfg.sources) or cfg.footprint_shape.is_polygon
    for t, msg in cmds:
        body = convert.twist_parts(msg.twist if cmd_type == ODOM_TYPE else msg)
        if body is None:
            counts["invalid"] = counts.get("invalid", 0) + 1
            continue
        ref = (float(body[0]), float(body[1]), float(body[2]))
        pose, pose_age = (0.0, 0.0, 0.0), 0.0
        if poses is not None:
            found = poses.at(msg, t + start_s)
            if found is None:
                rep.rows.append(Row(t, ref, (0.0, 0.0, 0.0), FilterMode.STALE_POSE.value))
                continue
            pose, pose_age = found
        ages = []
        stale = False
        for src in srcs:
            k = bisect.bisect_right(src.times, t) - 1
            age = math.inf if k < 0 else t - src.times[k]
            if k < 0 or not source_of(src.spec).fresh(src.spec, age):
                stale = True
                break
            lf = src.fields.get(k)
            if lf is None:
                lf = src.fields[k] = inputs.local_field(src.msgs[k])
            core.set_local_field(lf)
            ages.append(age)
        if stale:
            rep.rows.append(Row(t, ref, (0.0, 0.0, 0.0), FilterMode.STALE_SOURCE.value))
            continue
        x, y, yaw = pose
        u_ref = convert.body_to_map(ref[0], ref[1], yaw)
        res = core.step(x, y, u_ref, pose_age_s=pose_age, yaw_rad=yaw, source_ages_s=tuple(ages))
        if res.status in _BAD:
            mode, u = FilterMode.INVALID, (0.0, 0.0)
        elif res.contact:
            mode, u = FilterMode.IN_CONTACT, (0.0, 0.0)
        else:
            mode, u = FilterMode.FILTERING, (float(res.u[0]), float(res.u[1]))
        vx, vy = convert.map_to_body(u[0], u[1], yaw)
        wz = 0.0
        if mode is FilterMode.FILTERING:
            lim = cfg.yaw_rate_max_rps if clip_wz else math.inf
            wz = max(-lim, min(lim, ref[2])) + 0.0  # (no −0)
        rep.rows.append(Row(t, ref, (vx, vy, wz), mode.value))
    rep.counts = counts
    return rep, occ


def _cmd_speed(msg: Any, cmd_type: str | None) -> float:
    body = convert.twist_parts(msg.twist if cmd_type == ODOM_TYPE else msg)
    return math.inf if body is None else math.hypot(float(body[0]), float(body[1]))


def _map_and_poses(
    path: Path, opts: ReplayOptions, topics: dict[str, str]
) -> tuple[DistanceField | None, OccupancyMap | None, str | None, _PoseLookup | None]:
    """The map's field and the poses when the bag has a map (or ``--map``) and poses; else
    None (the sources alone, robot frame)."""
    has_map = (
        opts.map_yaml is not None or topics.get(opts.map_topic) == "nav_msgs/msg/OccupancyGrid"
    )
    has_pose = any(topics.get(t) == TF_TYPE for t in ("/tf",)) or any(
        topics.get(t) in replay_core.POSE_TYPES
        for t in ([opts.pose_topic] if opts.pose_topic else replay_core.DEFAULT_POSE_TOPICS)
    )
    if not (has_map and has_pose):
        return None, None, None, None
    rec = replay_core._read(path, opts)
    field_, occ, src = replay_core._field(rec.grid, opts, path)
    return field_, occ, src, _PoseLookup(rec, opts)


class _PoseLookup:
    """The map-frame pose of a command, as :mod:`app.replay.core` finds it."""

    def __init__(self, rec: Any, opts: ReplayOptions) -> None:
        self.opts = opts
        self.rec = rec
        self.times = [t for t, _ in rec.poses]

    def at(self, msg: Any, log_s: float) -> tuple[tuple[float, float, float], float] | None:
        tb = self.rec.time_base  # the command on the replay's time base (app.replay.core)
        t = log_s if tb is None else tb.time(round(log_s * 1e9), msg)
        pose, _how, age = replay_core._pose_at(self.rec, t, self.opts, self.times)
        return None if pose is None else (pose, age)


def run_options(opts: ReplayOptions, **changes: Any) -> ReplayOptions:
    """``opts`` with ``changes`` (a frozen dataclass)."""
    return dataclasses.replace(opts, **changes)
