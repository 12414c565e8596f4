"""ROS 2 messages ↔ safenav messages (pure functions, rosbags message objects).

Frames: ROS ``cmd_vel`` is in the robot's body frame (``base_link``: x
forward, y left); the filter works on map-frame velocities. With the
estimate's yaw ψ, ``u_map = R(ψ) v_body`` and back ``v_body = R(ψ)ᵀ u_map``
(:func:`body_to_map`, :func:`map_to_body`).

Covariance: ``PoseWithCovarianceStamped`` carries a row-major 6×6 over
``(x, y, z, roll, pitch, yaw)``; :func:`pose_from_ros` keeps the 3×3 block of
``(x, y, yaw)`` (indices 0, 1, 5) in :attr:`Pose2D.covariance`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from safenav.messages import FilterMode, FilterStatus, MapMsg, Path, Pose2D, Zone, ZoneList
from safenav.ros2 import wire

#: Occupancy (%) at or above which a cell is an obstacle (map_server occupied_thresh 0.65).
OCCUPIED_PERCENT = 65
#: DiagnosticStatus levels (diagnostic_msgs/DiagnosticStatus).
DIAG_OK, DIAG_WARN, DIAG_ERROR, DIAG_STALE = 0, 1, 2, 3
_LEVEL = {
    FilterMode.FILTERING: DIAG_OK,
    FilterMode.STALE_REF: DIAG_WARN,
    FilterMode.NO_FIELD: DIAG_ERROR,
    FilterMode.STALE_POSE: DIAG_ERROR,
    FilterMode.INVALID: DIAG_ERROR,
    FilterMode.STALE_SOURCE: DIAG_ERROR,
    FilterMode.IN_CONTACT: DIAG_ERROR,
}


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Yaw ψ (rad) of a unit quaternion: ``atan2(2(wz + xy), 1 − 2(y² + z²))``."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def body_to_map(vx: float, vy: float, yaw: float) -> tuple[float, float]:
    """Rotate a body-frame velocity (m/s) into the map frame: ``R(ψ) v``."""
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * vx - s * vy, s * vx + c * vy)


def map_to_body(ux: float, uy: float, yaw: float) -> tuple[float, float]:
    """Rotate a map-frame velocity (m/s) into the body frame: ``R(ψ)ᵀ u``."""
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * ux + s * uy, -s * ux + c * uy)


def stamp_s(header: Any) -> float:
    """A ROS header stamp in seconds."""
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def _time(ts_ns: int, distro: str) -> Any:
    t = wire.msg_class("builtin_interfaces/msg/Time", distro)
    return t(sec=int(ts_ns // 1_000_000_000), nanosec=int(ts_ns % 1_000_000_000))


def header(ts_ns: int, frame: str, distro: str = "jazzy") -> Any:
    """A ``std_msgs/Header`` at ``ts_ns`` (ns since the epoch) in ``frame``."""
    h = wire.msg_class("std_msgs/msg/Header", distro)
    return h(stamp=_time(ts_ns, distro), frame_id=frame)


def quaternion(yaw: float, distro: str = "jazzy") -> Any:
    """A ``geometry_msgs/Quaternion`` of the planar rotation by ``yaw`` (rad)."""
    q = wire.msg_class("geometry_msgs/msg/Quaternion", distro)
    return q(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def pose_msg(x: float, y: float, yaw: float, distro: str = "jazzy") -> Any:
    """A ``geometry_msgs/Pose`` at ``(x, y)`` (m, z = 0) heading ``yaw`` (rad)."""
    p = wire.msg_class("geometry_msgs/msg/Point", distro)
    return wire.msg_class("geometry_msgs/msg/Pose", distro)(
        position=p(x=x, y=y, z=0.0), orientation=quaternion(yaw, distro)
    )


def pose_from_ros(msg: Any, *, seq: int, stamp: float | None = None) -> Pose2D | None:
    """A Pose2D from PoseWithCovarianceStamped, PoseStamped or Odometry; None if not finite."""
    cov: tuple[float, ...] | None = None
    if hasattr(msg, "pose") and hasattr(msg.pose, "pose"):  # *WithCovariance*
        p = msg.pose.pose
        c = np.asarray(msg.pose.covariance, dtype=np.float64).reshape(6, 6)
        idx = [0, 1, 5]
        block = c[np.ix_(idx, idx)].ravel()
        cov = tuple(float(v) for v in block) if np.all(np.isfinite(block)) else None
    else:
        p = msg.pose
    q = p.orientation
    x, y = float(p.position.x), float(p.position.y)
    yaw = yaw_from_quaternion(q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        return None
    t = stamp_s(msg.header) if stamp is None else stamp
    frame = msg.header.frame_id.lstrip("/") or "map"
    return Pose2D(x_m=x, y_m=y, yaw_rad=yaw, frame=frame, covariance=cov, seq=seq, stamp_s=t)  # type: ignore[arg-type]


def twist_parts(msg: Any) -> tuple[float, float, float] | None:
    """``(linear.x, linear.y, angular.z)`` of a Twist or TwistStamped; None if not finite."""
    tw = msg.twist if hasattr(msg, "twist") else msg
    vals = (float(tw.linear.x), float(tw.linear.y), float(tw.angular.z))
    return vals if all(math.isfinite(v) for v in vals) else None


def twist_msg(
    vx: float,
    vy: float,
    wz: float,
    *,
    stamped: bool = False,
    ts_ns: int = 0,
    frame: str = "base_link",
    distro: str = "jazzy",
) -> Any:
    """A Twist (or TwistStamped) with ``linear = (vx, vy, 0)``, ``angular = (0, 0, wz)``."""
    v3 = wire.msg_class("geometry_msgs/msg/Vector3", distro)
    tw = wire.msg_class("geometry_msgs/msg/Twist", distro)(
        linear=v3(x=float(vx), y=float(vy), z=0.0), angular=v3(x=0.0, y=0.0, z=float(wz))
    )
    if not stamped:
        return tw
    ts = wire.msg_class("geometry_msgs/msg/TwistStamped", distro)
    return ts(header=header(ts_ns, frame, distro), twist=tw)


def map_from_ros(msg: Any, *, seq: int = 0) -> MapMsg:
    """A MapMsg from a ``nav_msgs/OccupancyGrid`` (raises MessageError/ValueError if invalid)."""
    info = msg.info
    o = info.origin
    yaw = yaw_from_quaternion(o.orientation.x, o.orientation.y, o.orientation.z, o.orientation.w)
    data = np.asarray(msg.data, dtype=np.int8).tobytes()
    return MapMsg(
        width=int(info.width),
        height=int(info.height),
        resolution_m=float(info.resolution),
        origin=(float(o.position.x), float(o.position.y), float(yaw)),
        data=data,
        frame=msg.header.frame_id.lstrip("/") or "map",
        seq=seq,
        stamp_s=stamp_s(msg.header),
    )


def occupancy_grid(msg: MapMsg) -> np.ndarray[Any, np.dtype[np.bool_]]:
    """Boolean ``(height, width)`` grid: occupied ≥ 65 % or unknown (−1). Row 0 at the origin."""
    cells = np.frombuffer(msg.data, dtype=np.int8).reshape(msg.height, msg.width)
    return (cells >= OCCUPIED_PERCENT) | (cells < 0)


def path_from_ros(msg: Any, *, seq: int, plan_id: int) -> Path:
    """A Path from a ``nav_msgs/Path`` (positions only)."""
    pts = [(float(p.pose.position.x), float(p.pose.position.y)) for p in msg.poses]
    pts = [p for p in pts if math.isfinite(p[0]) and math.isfinite(p[1])]
    frame = msg.header.frame_id.lstrip("/") or "map"
    return Path(poses=pts, frame=frame, plan_id=plan_id, seq=seq, stamp_s=stamp_s(msg.header))


def zones_from_polygon(msg: Any, *, zone_id: str, seq: int) -> ZoneList:
    """A ZoneList with the one zone of a ``geometry_msgs/PolygonStamped`` (< 3 points: none)."""
    pts = [(float(p.x), float(p.y)) for p in msg.polygon.points]
    pts = [p for p in pts if math.isfinite(p[0]) and math.isfinite(p[1])]
    zones = [Zone(zone_id=zone_id, polygon=pts)] if len(pts) >= 3 else []
    frame = msg.header.frame_id.lstrip("/") or "map"
    return ZoneList(zones=zones, frame=frame, seq=seq, stamp_s=stamp_s(msg.header))


def diagnostics(status: FilterStatus, *, ts_ns: int, name: str, distro: str = "jazzy") -> Any:
    """A ``diagnostic_msgs/DiagnosticArray`` with one status describing the filter."""
    kv = wire.msg_class("diagnostic_msgs/msg/KeyValue", distro)
    ds = wire.msg_class("diagnostic_msgs/msg/DiagnosticStatus", distro)
    da = wire.msg_class("diagnostic_msgs/msg/DiagnosticArray", distro)

    def fmt(v: float | int | None) -> str:
        return "" if v is None else f"{v:.6g}"

    values = [
        kv(key="mode", value=status.mode.value),
        kv(key="h_m", value=fmt(status.h_m)),
        kv(key="slack", value=fmt(status.slack)),
        kv(key="field_version", value=fmt(status.field_version)),
        kv(key="pose_age_s", value=fmt(status.pose_age_s)),
        kv(key="ref_age_s", value=fmt(status.ref_age_s)),
    ]
    values += [kv(key=f"count.{k}", value=str(v)) for k, v in sorted(status.counts.items())]
    level = _LEVEL.get(status.mode, DIAG_ERROR)
    st = ds(
        level=level,
        name=name,
        message=status.mode.value,
        hardware_id="safenav",
        values=values,
    )
    return da(header=header(ts_ns, "", distro), status=[st])
