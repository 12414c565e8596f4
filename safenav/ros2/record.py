"""Record every ``safenav/**`` message of a run to MCAP with ROS 2 schemas (Foxglove-ready).

``python -m safenav.ros2.record --out FILE.mcap --connect tcp/127.0.0.1:7447
[--robot r1] [--mode client] [--tls-dir DIR [--identity recorder]]``
subscribes to ``safenav/<robot>/**`` and writes each
sample, converted to a standard ROS 2 message, as CDR with a ``ros2msg``
schema (the full ``.msg`` text with its dependencies, as rosbag2 writes it),
on the topic ``/<key>`` (e.g. ``/safenav/r1/pose/estimate``), log time = the
receive time (ns since the epoch). Foxglove Studio and ``ros2 bag`` open the
file without plug-ins.

===============  =============================================
safenav          ROS 2 type written
===============  =============================================
Pose2D           geometry_msgs/PoseWithCovarianceStamped
TruePose, Goal   geometry_msgs/PoseStamped
VelocityCommand  geometry_msgs/TwistStamped (map frame)
MeasuredVelocity geometry_msgs/TwistStamped (map frame)
FilterStatus     diagnostic_msgs/DiagnosticArray
WorldStatus      diagnostic_msgs/DiagnosticArray
Path             nav_msgs/Path
ZoneList         geometry_msgs/PolygonStamped, one per zone
MapMsg           nav_msgs/OccupancyGrid
===============  =============================================

Distance fields (``FieldMsg``, ``FieldDeltaMsg``) and undecodable samples are not written; they
are counted in :attr:`McapRecorder.counts`. The file is finished (summary and
index written) on close — on SIGINT/SIGTERM for the process.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import threading
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any, Final

import numpy as np
from mcap.writer import CompressionType, Writer

from safenav.bus import Bus
from safenav.clock import wall_time_ns
from safenav.errors import MessageError
from safenav.messages import (
    FieldDeltaMsg,
    FieldMsg,
    FilterStatus,
    Goal,
    MapMsg,
    MeasuredVelocity,
    Message,
    Pose2D,
    RunStart,
    TruePose,
    VelocityCommand,
    WorldStatus,
    ZoneList,
    decode,
)
from safenav.messages import Path as PathMsg
from safenav.ros2 import convert, wire
from safenav.runtime.node import NodeBase
from safenav.topics import ALL, DEFAULT_ROBOT

log = logging.getLogger(__name__)

SERVICE = "recorder"


def _quat(yaw: float, distro: str) -> Any:
    q = wire.msg_class("geometry_msgs/msg/Quaternion", distro)
    return q(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def _pose(x: float, y: float, yaw: float, distro: str) -> Any:
    p = wire.msg_class("geometry_msgs/msg/Point", distro)
    return wire.msg_class("geometry_msgs/msg/Pose", distro)(
        position=p(x=x, y=y, z=0.0), orientation=_quat(yaw, distro)
    )


def _ns(stamp_s: float) -> int:
    return max(0, int(round(stamp_s * 1e9))) if math.isfinite(stamp_s) else 0  # noqa: RUF046


RosOut = list[tuple[str, Any]]


def _pose2d(msg: Pose2D, ts: int, distro: str) -> RosOut:
    cls = wire.msg_class
    cov = np.zeros((6, 6))
    if msg.covariance is not None:
        c3 = np.asarray(msg.covariance).reshape(3, 3)
        idx = [0, 1, 5]
        cov[np.ix_(idx, idx)] = c3
    pwc = cls("geometry_msgs/msg/PoseWithCovariance", distro)(
        pose=_pose(msg.x_m, msg.y_m, msg.yaw_rad, distro), covariance=cov.ravel()
    )
    t = "geometry_msgs/msg/PoseWithCovarianceStamped"
    return [(t, cls(t, distro)(header=convert.header(ts, msg.frame, distro), pose=pwc))]


def _pose_stamped(msg: TruePose | Goal, ts: int, distro: str) -> RosOut:
    t = "geometry_msgs/msg/PoseStamped"
    pose = _pose(msg.x_m, msg.y_m, msg.yaw_rad or 0.0, distro)
    return [(t, wire.msg_class(t, distro)(header=convert.header(ts, msg.frame, distro), pose=pose))]


def _twist(msg: VelocityCommand | MeasuredVelocity, ts: int, distro: str) -> RosOut:
    tw = convert.twist_msg(
        msg.vx_mps, msg.vy_mps, 0.0, stamped=True, ts_ns=ts, frame="map", distro=distro
    )
    return [("geometry_msgs/msg/TwistStamped", tw)]


def _filter_status(msg: FilterStatus, ts: int, distro: str) -> RosOut:
    diag = convert.diagnostics(msg, ts_ns=ts, name="safety_filter", distro=distro)
    return [("diagnostic_msgs/msg/DiagnosticArray", diag)]


def _world_status(msg: WorldStatus, ts: int, distro: str) -> RosOut:
    cls = wire.msg_class
    kv = cls("diagnostic_msgs/msg/KeyValue", distro)
    values = [
        kv(key="t_s", value=f"{msg.t_s:.6g}"),
        kv(key="min_distance_m", value=f"{msg.min_distance_m}"),
    ]
    st = cls("diagnostic_msgs/msg/DiagnosticStatus", distro)(
        level=0,
        name="sim",
        message=msg.outcome or ("done" if msg.done else "running"),
        hardware_id="safenav",
        values=values,
    )
    t = "diagnostic_msgs/msg/DiagnosticArray"
    return [(t, cls(t, distro)(header=convert.header(ts, "", distro), status=[st]))]


def _path(msg: PathMsg, ts: int, distro: str) -> RosOut:
    cls = wire.msg_class
    ps = cls("geometry_msgs/msg/PoseStamped", distro)
    h = convert.header(ts, msg.frame, distro)
    poses = [ps(header=h, pose=_pose(x, y, 0.0, distro)) for x, y in msg.poses]
    t = "nav_msgs/msg/Path"
    return [(t, cls(t, distro)(header=h, poses=poses))]


def _zones(msg: ZoneList, ts: int, distro: str) -> RosOut:
    cls = wire.msg_class
    p32 = cls("geometry_msgs/msg/Point32", distro)
    poly = cls("geometry_msgs/msg/Polygon", distro)
    t = "geometry_msgs/msg/PolygonStamped"
    h = convert.header(ts, msg.frame, distro)
    stamped = cls(t, distro)
    return [
        (t, stamped(header=h, polygon=poly(points=[p32(x=x, y=y, z=0.0) for x, y in z.polygon])))
        for z in msg.zones
    ]


def _map(msg: MapMsg, ts: int, distro: str) -> RosOut:
    cls = wire.msg_class
    info = cls("nav_msgs/msg/MapMetaData", distro)(
        map_load_time=convert.header(ts, "", distro).stamp,
        resolution=msg.resolution_m,
        width=msg.width,
        height=msg.height,
        origin=_pose(msg.origin[0], msg.origin[1], msg.origin[2], distro),
    )
    t = "nav_msgs/msg/OccupancyGrid"
    data = np.frombuffer(msg.data, dtype=np.int8)
    return [(t, cls(t, distro)(header=convert.header(ts, msg.frame, distro), info=info, data=data))]


#: The ROS 2 form of each safenav message (None: not recorded): the one lookup table.
TO_ROS: Final[dict[type[Message], Callable[[Any, int, str], RosOut] | None]] = {
    Pose2D: _pose2d,
    TruePose: _pose_stamped,
    Goal: _pose_stamped,
    VelocityCommand: _twist,
    MeasuredVelocity: _twist,
    FilterStatus: _filter_status,
    WorldStatus: _world_status,
    PathMsg: _path,
    ZoneList: _zones,
    MapMsg: _map,
    FieldMsg: None,  # distance fields are the project's own: counted, not written
    FieldDeltaMsg: None,
    RunStart: None,  # the run's time origin: the stack's own bookkeeping
}


def to_ros(msg: Message, distro: str = "jazzy") -> RosOut:
    """The ROS 2 message(s) ``(ros_type, object)`` recorded for one safenav message."""
    conv = TO_ROS.get(type(msg))
    return [] if conv is None else conv(msg, _ns(msg.stamp_s), distro)


class McapRecorder:
    """Writes converted samples to one MCAP file; :meth:`close` finishes it."""

    def __init__(self, path: str | Path, *, distro: str = "jazzy") -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.distro = wire.check_distro(distro)
        self._fh: IO[bytes] = self.path.open("wb")
        self._w = Writer(self._fh, compression=CompressionType.NONE)
        self._w.start(profile="ros2", library="safenav")
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._seq: Counter[int] = Counter()
        self.counts: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._closed = False

    def _channel(self, topic: str, ros_type: str) -> int:
        ch = self._channels.get((topic, ros_type))
        if ch is not None:
            return ch
        sid = self._schemas.get(ros_type)
        if sid is None:
            text, _ = wire.typestore(self.distro).generate_msgdef(ros_type, ros_version=2)
            sid = self._w.register_schema(name=ros_type, encoding="ros2msg", data=text.encode())
            self._schemas[ros_type] = sid
        ch = self._w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid)
        self._channels[(topic, ros_type)] = ch
        return ch

    def write(self, key: str, payload: bytes, log_time_ns: int | None = None) -> int:
        """Convert and write one sample on ``key``; returns the number of messages written."""
        try:
            msg = decode(payload)
        except MessageError:
            self.counts["undecodable"] += 1
            return 0
        if isinstance(msg, FieldMsg | FieldDeltaMsg):
            self.counts["skipped:field"] += 1
            return 0
        now = wall_time_ns() if log_time_ns is None else log_time_ns
        out = to_ros(msg, self.distro)
        with self._lock:
            if self._closed:
                return 0
            for ros_type, obj in out:
                ch = self._channel("/" + key, ros_type)
                data = wire.serialize(obj, ros_type, self.distro)
                self._seq[ch] += 1
                pub = _ns(msg.stamp_s) or now
                self._w.add_message(
                    channel_id=ch, log_time=now, publish_time=pub, data=data, sequence=self._seq[ch]
                )
                self.counts["written"] += 1
        return len(out)

    def close(self) -> None:
        """Write the summary and close the file; idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._w.finish()  # type: ignore[no-untyped-call]
            self._fh.close()
        log.info("recorded %d messages to %s", self.counts["written"], self.path)


class RecorderNode(NodeBase):
    """Subscribes ``safenav/**`` on ``bus`` and writes every sample to ``recorder``."""

    SERVICE = SERVICE

    def __init__(self, bus: Bus, recorder: McapRecorder, *, robot: str | None = None) -> None:
        super().__init__(bus, robot=robot or DEFAULT_ROBOT)
        self.recorder = recorder
        self.robot = robot

    def on_start(self) -> None:
        # one robot's namespace when it is given (all an access-controlled
        # router lets the recorder identity see), else every robot
        if self.robot is None:
            self.subscribe(ALL, self._on_sample)
        else:  # the robot's namespace and its site's
            self.subscribe(self.topics.all, self._on_sample)
            self.subscribe(self.topics.site_all, self._on_sample)
        if self.robot is not None:
            self.declare_alive()

    def _on_sample(self, key: str, payload: bytes) -> None:
        self.recorder.write(key, payload)

    def on_close(self) -> None:
        self.recorder.close()


PROG = "python -m safenav.ros2.record"


def main(argv: Sequence[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM; 0 on success, 2 on a bad option."""
    from safenav.runtime.main import cli_main, run_node  # noqa: PLC0415 (light start)
    from safenav.runtime.options import CommonOptions, add_common_args  # noqa: PLC0415

    ap = argparse.ArgumentParser(prog=PROG, description=__doc__)
    ap.add_argument("--out", required=True, help="MCAP file to write")
    ap.add_argument("--distro", default="jazzy")
    add_common_args(ap)  # --robot, --mode, --connect, --tls-dir/--identity, …
    ap.set_defaults(mode="client")

    def run(args: argparse.Namespace, opts: CommonOptions) -> int:
        def make(bus: Bus) -> RecorderNode:
            return RecorderNode(bus, McapRecorder(args.out, distro=args.distro), robot=opts.robot)

        return run_node(SERVICE, opts, make)

    # only --fault rules given here: $SAFENAV_FAULTS is meant for the services
    return cli_main(PROG, argv, ap, run, environ={})


if __name__ == "__main__":
    sys.exit(main())
