"""The ROS 2 form of every safenav message: the one "bus topic → recorded channel" mapping.

Each sample on ``safenav/**`` is written, converted to a standard ROS 2
message, on the topic ``/<key>`` (e.g. ``/safenav/r1/pose/estimate``) in the
``map`` frame unless the message names another:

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

Distance fields (``FieldMsg``, ``FieldDeltaMsg``) have no ROS form here (None in
:data:`TO_ROS`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Final

import numpy as np

from safenav.messages import (
    FieldDeltaMsg,
    FieldMsg,
    FilterStatus,
    Goal,
    MapMsg,
    MeasuredVelocity,
    Message,
    Pose2D,
    TruePose,
    VelocityCommand,
    WorldStatus,
    ZoneList,
)
from safenav.messages import Path as PathMsg
from safenav.ros2 import convert, wire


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
}


def to_ros(msg: Message, distro: str = "jazzy") -> RosOut:
    """The ROS 2 message(s) ``(ros_type, object)`` recorded for one safenav message."""
    conv = TO_ROS.get(type(msg))
    return [] if conv is None else conv(msg, _ns(msg.stamp_s), distro)
