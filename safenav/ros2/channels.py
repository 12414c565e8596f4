"""What a bus sample becomes in a recording: its ROS 2 message, channel and schema.

The one mapping from safenav's bus to ROS 2 tooling, shared by the MCAP
recorder (:mod:`services.recorder`) and any live view: a sample on the bus key
``K`` becomes, per :func:`samples`, one or more messages on the channel
``/K`` (:func:`channel_topic`, e.g. ``/safenav/r1/pose/estimate``), each a
standard ROS 2 message (:data:`TO_ROS`) encoded as CDR
(:data:`MESSAGE_ENCODING`) with a ``ros2msg`` schema (:data:`SCHEMA_ENCODING`:
the full ``.msg`` text with its dependencies, as rosbag2 writes it;
:func:`schema`), stamped and framed as the safenav message is (header stamp =
``stamp_s``, ``frame_id`` = its ``frame``). Foxglove Studio and ``ros2 bag``
read it without plug-ins.

===============  =============================================
safenav          ROS 2 type
===============  =============================================
Pose2D           geometry_msgs/PoseWithCovarianceStamped
Announcement     geometry_msgs/PoseWithCovarianceStamped (x̂, ε² on the diagonal)
TruePose, Goal   geometry_msgs/PoseStamped
VelocityCommand  geometry_msgs/TwistStamped (map frame)
MeasuredVelocity geometry_msgs/TwistStamped (map frame)
FilterStatus     diagnostic_msgs/DiagnosticArray
FilterStep       safenav_msgs/FilterStep (the step's exact inputs, for a replay)
WorldStatus      diagnostic_msgs/DiagnosticArray
Path             nav_msgs/Path
ZoneList         geometry_msgs/PolygonStamped, one per zone
MapMsg           nav_msgs/OccupancyGrid
LaserScanMsg     sensor_msgs/LaserScan (its sensor frame)
PointCloudMsg    sensor_msgs/PointCloud2 (x, y, z float32; base frame)
CostmapMsg       nav2_msgs/Costmap (base frame; the type registered from its definition)
OccupancyGridMsg nav_msgs/OccupancyGrid (base frame)
===============  =============================================

Distance fields (``FieldMsg``, ``FieldDeltaMsg``) have no ROS form of their own
(None in :data:`TO_ROS`); they feed views (below).

**Views** (:data:`VIEWS`): channels derived from the messages, for what a viewer
must see that the messages hold only as numbers. Each is ``/<key of its
topic><suffix>`` (``<r>`` a robot, ``site`` the site), or a name of its own
(``/map``), in the ``map`` frame:

- ``/safenav/site/field/grid`` (nav_msgs/OccupancyGrid): the field in use (map ∪
  zones, from ``field`` and ``field/delta``), cell = ``100·(1 − d / FIELD_RANGE_M)``
  clipped to 0…100 (100: inside an obstacle; 0, transparent in Foxglove's costmap
  colours, from 2 m on); a field over FIELD_GRID_MAX_CELLS a side is sampled coarser.
- ``/map`` (nav_msgs/OccupancyGrid, :data:`MAP_TOPIC`): the map, the field's base
  without zones: 100 where ``d ≤ 0``, else 0 — where a viewer and a replay (and ``ros2
  bag play``, offered transient local like map_server's) look for it.
- ``/safenav/site/zones/markers`` (visualization_msgs/MarkerArray): the active
  zones' outlines, after a DELETEALL (a zone removed disappears).
- ``/safenav/<r>/pose/estimate/epsilon`` (visualization_msgs/Marker): the ε disc
  around x̂, where the true position is.
- ``/safenav/<r>/pose/estimate/footprint``, ``/safenav/<r>/pose/true/footprint``
  (Marker): the γ circle around x̂, the γ disc around x (γ = robot radius + margin,
  what the filter keeps clear of obstacles).
- ``/safenav/<r>/cmd_vel/ref/arrow``, ``/safenav/<r>/cmd_vel/safe/arrow`` (Marker):
  u_ref and u_safe as arrows from x̂, ARROW_S (1 m) per m/s.
- ``/safenav/<r>/filter/status/state`` (safenav_msgs/FilterState): the filter's mode,
  h, slack, field version, ages, ε, γ and counts as numbers (plottable; the
  DiagnosticArray on ``…/filter/status`` holds them as text).
- ``/safenav/<r>/filter/status/config`` (std_msgs/String, latched): the configuration
  the filter reports it runs (``FilterStatus.config``: FilterConfig's keys and the
  plant) as JSON, written when it changes: what a replay rebuilds the filter from.
- Recording only (:attr:`View.recording_only`; never served live): the fields' bytes,
  ``/safenav/site/field`` (safenav_msgs/Field) and ``/safenav/site/field/delta``
  (safenav_msgs/FieldDelta), once per version: what the filter filtered on, for
  :mod:`app.replay.recorded`.

ε and γ are the ones the robot's filter reports (``FilterStatus.config``); a view
that needs what has not arrived yet (the disc before the first status, an arrow
before the first estimate, a delta before its base) is left out until it has.
:class:`Scene` turns one sample into every channel it feeds (its :data:`TO_ROS`
form and its views): the recorder (:mod:`services.recorder`) writes them, the
live view (:mod:`services.live`) serves them, so a recording and a live run have
the same topics, types and frames (but for the recording-only fields' data: a
recording's :class:`Scene` has ``recording=True``).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from rosbags.typesys import get_types_from_msg
from rosbags.typesys.store import Typestore

from safenav.field import DistanceField
from safenav.messages import (
    Announcement,
    CostmapMsg,
    FieldDeltaMsg,
    FieldMsg,
    FilterMode,
    FilterStatus,
    FilterStep,
    Goal,
    LaserScanMsg,
    MapMsg,
    MeasuredVelocity,
    Message,
    OccupancyGridMsg,
    PointCloudMsg,
    Pose2D,
    RunStart,
    TruePose,
    VelocityCommand,
    WorldStatus,
    ZoneList,
)
from safenav.messages import Path as PathMsg
from safenav.ros2 import convert, wire
from safenav.topics import PREFIX, Topic, Topics

log = logging.getLogger(__name__)

#: How a sample's payload is encoded (MCAP ``message_encoding``).
MESSAGE_ENCODING: Final = "cdr"
#: How a channel's schema is written (MCAP ``schema.encoding``).
SCHEMA_ENCODING: Final = "ros2msg"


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
        pose=convert.pose_msg(msg.x_m, msg.y_m, msg.yaw_rad, distro), covariance=cov.ravel()
    )
    t = "geometry_msgs/msg/PoseWithCovarianceStamped"
    return [(t, cls(t, distro)(header=convert.header(ts, msg.frame, distro), pose=pwc))]


def _announcement(msg: Announcement, ts: int, distro: str) -> RosOut:
    """x̂ with ε² on the position's diagonal: the bound, in the field a viewer draws (not a
    variance); the footprint and the rest are the message's own."""
    cls = wire.msg_class
    cov = np.zeros((6, 6))
    cov[0, 0] = cov[1, 1] = msg.epsilon_m**2
    pwc = cls("geometry_msgs/msg/PoseWithCovariance", distro)(
        pose=convert.pose_msg(msg.x_m, msg.y_m, 0.0, distro), covariance=cov.ravel()
    )
    t = "geometry_msgs/msg/PoseWithCovarianceStamped"
    return [(t, cls(t, distro)(header=convert.header(ts, msg.frame, distro), pose=pwc))]


def _pose_stamped(msg: TruePose | Goal, ts: int, distro: str) -> RosOut:
    t = "geometry_msgs/msg/PoseStamped"
    pose = convert.pose_msg(msg.x_m, msg.y_m, msg.yaw_rad or 0.0, distro)
    return [(t, wire.msg_class(t, distro)(header=convert.header(ts, msg.frame, distro), pose=pose))]


def _twist(msg: VelocityCommand | MeasuredVelocity, ts: int, distro: str) -> RosOut:
    tw = convert.twist_msg(
        msg.vx_mps, msg.vy_mps, 0.0, stamped=True, ts_ns=ts, frame="map", distro=distro
    )
    return [("geometry_msgs/msg/TwistStamped", tw)]


def _filter_step(msg: FilterStep, ts: int, distro: str) -> RosOut:
    nan = math.nan
    x, y = (msg.x_m, msg.y_m) if msg.x_m is not None and msg.y_m is not None else (nan, nan)
    rx, ry = msg.ref if msg.ref is not None else (nan, nan)
    vx, vy = msg.v_now if msg.v_now is not None else (nan, nan)
    obj = typestore(distro).types[FILTER_STEP](
        header=convert.header(ts, "map", distro),
        mode=msg.mode.value,
        command_seq=msg.command_seq,
        stepped=msg.stepped,
        x_m=float(x),
        y_m=float(y),
        pose_seq=-1 if msg.pose_seq is None else msg.pose_seq,
        pose_age_s=nan if msg.pose_age_s is None else float(msg.pose_age_s),
        ref_vx_mps=float(rx),
        ref_vy_mps=float(ry),
        has_v_now=msg.v_now is not None,
        v_now_vx_mps=float(vx),
        v_now_vy_mps=float(vy),
        v_now_age_s=nan if msg.v_now_age_s is None else float(msg.v_now_age_s),
        field_version=-1 if msg.field_version is None else msg.field_version,
        field_swaps=msg.field_swaps,
        neighbours=np.asarray(msg.neighbours or [], dtype=np.float64),
    )
    return [(FILTER_STEP, obj)]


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
    poses = [ps(header=h, pose=convert.pose_msg(x, y, 0.0, distro)) for x, y in msg.poses]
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


def _map(msg: MapMsg | OccupancyGridMsg, ts: int, distro: str) -> RosOut:
    """A map, or a source's local occupancy grid: ``nav_msgs/OccupancyGrid``."""
    cls = wire.msg_class
    info = cls("nav_msgs/msg/MapMetaData", distro)(
        map_load_time=convert.header(ts, "", distro).stamp,
        resolution=msg.resolution_m,
        width=msg.width,
        height=msg.height,
        origin=convert.pose_msg(msg.origin[0], msg.origin[1], msg.origin[2], distro),
    )
    t = "nav_msgs/msg/OccupancyGrid"
    data = np.frombuffer(msg.data, dtype=np.int8)
    return [(t, cls(t, distro)(header=convert.header(ts, msg.frame, distro), info=info, data=data))]


def _laser_scan(msg: LaserScanMsg, ts: int, distro: str) -> RosOut:
    ranges = np.frombuffer(msg.ranges, dtype="<f4").astype(np.float32)
    t = "sensor_msgs/msg/LaserScan"
    return [
        (
            t,
            wire.msg_class(t, distro)(
                header=convert.header(ts, msg.frame, distro),
                angle_min=msg.angle_min_rad,
                angle_max=msg.angle_min_rad + msg.angle_increment_rad * (len(ranges) - 1),
                angle_increment=msg.angle_increment_rad,
                time_increment=0.0,
                scan_time=0.0,
                range_min=msg.range_min_m,
                range_max=msg.range_max_m,
                ranges=ranges,
                intensities=np.zeros(0, dtype=np.float32),
            ),
        )
    ]


def _point_cloud(msg: PointCloudMsg, ts: int, distro: str) -> RosOut:
    cls = wire.msg_class
    field = cls("sensor_msgs/msg/PointField", distro)
    n = len(msg.points) // 12
    t = "sensor_msgs/msg/PointCloud2"
    return [
        (
            t,
            cls(t, distro)(
                header=convert.header(ts, msg.frame, distro),
                height=1,
                width=n,
                fields=[
                    field(name=c, offset=4 * i, datatype=7, count=1) for i, c in enumerate("xyz")
                ],
                is_bigendian=False,
                point_step=12,
                row_step=12 * n,
                data=np.frombuffer(msg.points, dtype=np.uint8).copy(),
                is_dense=False,
            ),
        )
    ]


def _costmap(msg: CostmapMsg, ts: int, distro: str) -> RosOut:
    cls = wire.msg_class
    typestore(distro)  # nav2_msgs registered
    stamp = convert.header(ts, "", distro).stamp
    meta = cls(COSTMAP_META, distro)(
        map_load_time=stamp,
        update_time=stamp,
        layer=msg.source,
        resolution=msg.resolution_m,
        size_x=msg.width,
        size_y=msg.height,
        origin=convert.pose_msg(msg.origin[0], msg.origin[1], msg.origin[2], distro),
    )
    data = np.frombuffer(msg.data, dtype=np.uint8).copy()
    return [
        (
            COSTMAP,
            cls(COSTMAP, distro)(
                header=convert.header(ts, msg.frame, distro), metadata=meta, data=data
            ),
        )
    ]


#: The ROS 2 form of each safenav message (None: not recorded): the one lookup table.
#: Every registered message has an entry (a test checks it).
TO_ROS: Final[dict[type[Message], Callable[[Any, int, str], RosOut] | None]] = {
    Pose2D: _pose2d,
    Announcement: _announcement,
    TruePose: _pose_stamped,
    Goal: _pose_stamped,
    VelocityCommand: _twist,
    MeasuredVelocity: _twist,
    FilterStatus: _filter_status,
    FilterStep: _filter_step,
    WorldStatus: _world_status,
    PathMsg: _path,
    ZoneList: _zones,
    MapMsg: _map,
    LaserScanMsg: _laser_scan,
    PointCloudMsg: _point_cloud,
    CostmapMsg: _costmap,
    OccupancyGridMsg: _map,
    FieldMsg: None,  # distance fields are the project's own: views (and, recorded, the data)
    FieldDeltaMsg: None,
    RunStart: None,  # the run's time origin: the stack's own bookkeeping
}


def to_ros(msg: Message, distro: str = "jazzy") -> RosOut:
    """The ROS 2 message(s) ``(ros_type, object)`` recorded for one safenav message."""
    conv = TO_ROS.get(type(msg))
    return [] if conv is None else conv(msg, _ns(msg.stamp_s), distro)


# --- safenav's own ROS 2 message ---------------------------------------------------------

#: The filter's status as numbers: what a plot panel can draw (DiagnosticArray holds text).
FILTER_STATE: Final = "safenav_msgs/msg/FilterState"
#: Its definition: ``mode_code`` is the mode's index in :class:`FilterMode` (constants below);
#: NaN where the filter reports nothing (h without a field, ages of inputs never received),
#: −1 for ``field_version`` without a field.
FILTER_STATE_MSG: Final = "".join(f"uint8 {m.name}={i}\n" for i, m in enumerate(FilterMode)) + (
    "std_msgs/Header header\n"
    "string mode\n"
    "uint8 mode_code\n"
    "float64 h_m\n"
    "float64 slack\n"
    "int64 field_version\n"
    "float64 field_age_s\n"
    "float64 pose_age_s\n"
    "float64 ref_age_s\n"
    "float64 velocity_age_s\n"
    "float64 epsilon_m\n"
    "float64 gamma_m\n"
    "uint64 commands\n"
    "uint64 stops\n"
    "uint64 rejected\n"
)
#: Nav2's costmap (not in the distributions' typestores): its definitions, as nav2_msgs has them.
COSTMAP: Final = "nav2_msgs/msg/Costmap"
COSTMAP_META: Final = "nav2_msgs/msg/CostmapMetaData"
NAV2_TYPES: Final = {
    COSTMAP_META: (
        "builtin_interfaces/Time map_load_time\n"
        "builtin_interfaces/Time update_time\n"
        "string layer\n"
        "float32 resolution\n"
        "uint32 size_x\n"
        "uint32 size_y\n"
        "geometry_msgs/Pose origin\n"
    ),
    COSTMAP: "std_msgs/Header header\nnav2_msgs/CostmapMetaData metadata\nuint8[] data\n",
}
#: One filter step's exact inputs (:class:`~safenav.messages.FilterStep`): NaN (−1 for the
#: seqs and ``field_version``) where the step did not run or an input is absent;
#: ``stepped`` says whether it ran, ``has_v_now`` whether it was given a velocity;
#: ``neighbours`` the other robots' rows it was given, flat (8 numbers a row; empty: none).
FILTER_STEP: Final = "safenav_msgs/msg/FilterStep"
FILTER_STEP_MSG: Final = (
    "std_msgs/Header header\n"
    "string mode\n"
    "uint64 command_seq\n"
    "bool stepped\n"
    "float64 x_m\n"
    "float64 y_m\n"
    "int64 pose_seq\n"
    "float64 pose_age_s\n"
    "float64 ref_vx_mps\n"
    "float64 ref_vy_mps\n"
    "bool has_v_now\n"
    "float64 v_now_vx_mps\n"
    "float64 v_now_vy_mps\n"
    "float64 v_now_age_s\n"
    "int64 field_version\n"
    "uint64 field_swaps\n"
    "float64[] neighbours\n"
)
#: A distance field as the stack sends it (recordings only: what a replay filters on):
#: ``data`` is ``DistanceField.to_bytes()`` (safenav.field's checksummed wire format).
FIELD_DATA: Final = "safenav_msgs/msg/Field"
FIELD_DATA_MSG: Final = (
    "std_msgs/Header header\nuint64 version\nstring origin\nstring checksum\nuint8[] data\n"
)
#: A zone delta on a base field (recordings only): ``data`` is
#: ``DistanceField.zone_delta_bytes()``, applied on the base whose checksum it names.
FIELD_DELTA_DATA: Final = "safenav_msgs/msg/FieldDelta"
FIELD_DELTA_DATA_MSG: Final = (
    "std_msgs/Header header\nuint64 version\nstring origin\nuint64 base_version\n"
    "string base_checksum\nstring checksum\nuint8[] data\n"
)
_OWN_TYPES: Final = {
    FILTER_STATE: FILTER_STATE_MSG,
    FILTER_STEP: FILTER_STEP_MSG,
    FIELD_DATA: FIELD_DATA_MSG,
    FIELD_DELTA_DATA: FIELD_DELTA_DATA_MSG,
    **NAV2_TYPES,
}
_REGISTER = threading.Lock()


def typestore(distro: str = "jazzy") -> Typestore:
    """The typestore of ``distro`` (:func:`safenav.ros2.wire.typestore`) with safenav's
    own message types registered (once; ``wire.serialize`` then knows them too)."""
    store = wire.typestore(distro)
    if any(t not in store.types for t in _OWN_TYPES):
        with _REGISTER:
            for name, text in _OWN_TYPES.items():
                if name not in store.types:
                    store.register(get_types_from_msg(text, name))
    return store


@functools.cache
def schema(ros_type: str, distro: str = "jazzy") -> bytes:
    """The ``ros2msg`` schema of ``ros_type``: its ``.msg`` text with every dependency (as
    rosbag2 and Foxglove read it; safenav's own types included)."""
    text, _ = typestore(wire.check_distro(distro)).generate_msgdef(ros_type, ros_version=2)
    return str(text).encode()


def serialize(obj: Any, ros_type: str, distro: str = "jazzy") -> bytes:
    """CDR bytes of a ROS object of any type this module writes (safenav's own included)."""
    return bytes(typestore(distro).serialize_cdr(obj, ros_type))


# --- views --------------------------------------------------------------------------------

#: Distance at which the field grid's value reaches 0 (transparent in a costmap palette), m.
FIELD_RANGE_M: Final = 2.0
#: Largest side of a field grid, cells: a larger field is sampled on a coarser lattice.
FIELD_GRID_MAX_CELLS: Final = 1000
#: An arrow's length per unit of speed, s (1 m per m/s).
ARROW_S: Final = 1.0

#: The map a viewer and a replay expect, as map_server publishes it (transient local).
MAP_TOPIC: Final = "/map"
STRING: Final = "std_msgs/msg/String"
#: rosbag2's ``offered_qos_profiles`` of a channel (MCAP channel metadata): a latched one is
#: offered transient local with depth 1, as map_server offers /map, so that a player (``ros2
#: bag play``) re-offers it to late subscribers; the others reliable and volatile.
QOS_VOLATILE: Final = (
    "- history: keep_last\n  depth: 10\n  reliability: reliable\n  durability: volatile\n"
    "  deadline: {sec: 0, nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n  liveliness: automatic\n"
    "  liveliness_lease_duration: {sec: 0, nsec: 0}\n  avoid_ros_namespace_conventions: false\n"
)
QOS_LATCHED: Final = QOS_VOLATILE.replace("depth: 10", "depth: 1").replace(
    "durability: volatile", "durability: transient_local"
)


def qos_profile(latched: bool) -> str:
    """The ``offered_qos_profiles`` metadata of a channel (see QOS_VOLATILE)."""
    return QOS_LATCHED if latched else QOS_VOLATILE


MARKER: Final = "visualization_msgs/msg/Marker"
MARKER_ARRAY: Final = "visualization_msgs/msg/MarkerArray"
GRID: Final = "nav_msgs/msg/OccupancyGrid"

Rgba = tuple[float, float, float, float]
_EPS_RGBA: Final[Rgba] = (0.2, 0.5, 1.0, 0.3)
_EST_RGBA: Final[Rgba] = (0.2, 0.5, 1.0, 1.0)
_TRUE_RGBA: Final[Rgba] = (0.15, 0.15, 0.15, 0.8)
_REF_RGBA: Final[Rgba] = (1.0, 0.55, 0.0, 1.0)
_SAFE_RGBA: Final[Rgba] = (0.0, 0.75, 0.25, 1.0)
_ZONE_RGBA: Final[Rgba] = (0.9, 0.1, 0.1, 1.0)
_CIRCLE_POINTS: Final = 48
# visualization_msgs/Marker types and actions
_ARROW, _CYLINDER, _LINE_STRIP = 0, 3, 4
_ADD, _DELETEALL = 0, 3


@dataclass
class _Robot:
    """What the views of one robot remember: the last estimate and the filter's ε, γ."""

    estimate: tuple[float, float] | None = None
    epsilon_m: float | None = None
    gamma_m: float | None = None
    #: The filter configuration last written on the config channel (written when it changes).
    config: dict[str, Any] | None = None


@dataclass
class _Site:
    """What the field views remember: the field in use, its version, its base's checksum,
    and a delta that arrived before its base."""

    field: DistanceField | None = None
    version: int | None = None
    base_checksum: str | None = None
    pending: FieldDeltaMsg | None = None
    #: The fields and deltas already written as data, by (kind, origin, version).
    written: set[tuple[str, str, int]] = dataclasses.field(default_factory=set)


@dataclass
class _Ctx:
    """One sample being converted: its namespace's state, stamp (ns since the epoch, the
    sender's clock) and the distribution."""

    space: str
    robot: _Robot
    site: _Site
    ts: int
    distro: str
    #: Set by the field grid view when this sample changed the field in use (the base map
    #: view, next, then sends the base when the sample was a whole field).
    took_field: bool = False

    def header(self, frame: str = "map") -> Any:
        return convert.header(self.ts, frame, self.distro)


def _color(rgba: Rgba, distro: str) -> Any:
    r, g, b, a = rgba
    return wire.msg_class("std_msgs/msg/ColorRGBA", distro)(r=r, g=g, b=b, a=a)


def _point(x: float, y: float, distro: str) -> Any:
    return wire.msg_class("geometry_msgs/msg/Point", distro)(x=float(x), y=float(y), z=0.0)


def _marker(
    c: _Ctx,
    kind: int,
    rgba: Rgba,
    *,
    xy: tuple[float, float] = (0.0, 0.0),
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0),
    points: list[tuple[float, float]] | None = None,
    ns: str | None = None,
    marker_id: int = 0,
    action: int = _ADD,
) -> Any:
    """A visualization_msgs/Marker in the map frame (ns: the sample's namespace)."""
    cls = wire.msg_class
    d = c.distro
    sx, sy, sz = scale
    return cls(MARKER, d)(
        header=c.header(),
        ns=c.space if ns is None else ns,
        id=marker_id,
        type=kind,
        action=action,
        pose=convert.pose_msg(xy[0], xy[1], 0.0, d),
        scale=cls("geometry_msgs/msg/Vector3", d)(x=sx, y=sy, z=sz),
        color=_color(rgba, d),
        lifetime=cls("builtin_interfaces/msg/Duration", d)(sec=0, nanosec=0),
        frame_locked=False,
        points=[_point(x, y, d) for x, y in (points or [])],
        colors=[],
        texture_resource="",
        texture=cls("sensor_msgs/msg/CompressedImage", d)(
            header=convert.header(0, "", d), format="", data=np.zeros(0, np.uint8)
        ),
        uv_coordinates=[],
        text="",
        mesh_resource="",
        mesh_file=cls("visualization_msgs/msg/MeshFile", d)(
            filename="", data=np.zeros(0, np.uint8)
        ),
        mesh_use_embedded_materials=False,
    )


def _disc(c: _Ctx, xy: tuple[float, float], radius_m: float | None, rgba: Rgba) -> list[Any]:
    if radius_m is None:
        return []
    dia = 2.0 * max(radius_m, 0.0)
    return [_marker(c, _CYLINDER, rgba, xy=xy, scale=(dia, dia, 0.01))]


def _circle(c: _Ctx, xy: tuple[float, float], radius_m: float | None, rgba: Rgba) -> list[Any]:
    if radius_m is None:
        return []
    a = np.linspace(0.0, 2.0 * math.pi, _CIRCLE_POINTS + 1)
    pts = list(zip(xy[0] + radius_m * np.cos(a), xy[1] + radius_m * np.sin(a), strict=True))
    return [_marker(c, _LINE_STRIP, rgba, scale=(0.02, 0.0, 0.0), points=pts)]


def _note_estimate(c: _Ctx, msg: Pose2D) -> None:
    c.robot.estimate = (msg.x_m, msg.y_m)


def _estimate_epsilon(c: _Ctx, msg: Pose2D) -> list[Any]:
    return _disc(c, (msg.x_m, msg.y_m), c.robot.epsilon_m, _EPS_RGBA)


def _estimate_footprint(c: _Ctx, msg: Pose2D) -> list[Any]:
    return _circle(c, (msg.x_m, msg.y_m), c.robot.gamma_m, _EST_RGBA)


def _true_footprint(c: _Ctx, msg: TruePose) -> list[Any]:
    return _disc(c, (msg.x_m, msg.y_m), c.robot.gamma_m, _TRUE_RGBA)


def _arrow(c: _Ctx, msg: VelocityCommand, rgba: Rgba) -> list[Any]:
    if c.robot.estimate is None:
        return []
    x, y = c.robot.estimate
    tip = (x + ARROW_S * msg.vx_mps, y + ARROW_S * msg.vy_mps)
    return [_marker(c, _ARROW, rgba, scale=(0.04, 0.08, 0.08), points=[(x, y), tip])]


def _cmd_ref_arrow(c: _Ctx, msg: VelocityCommand) -> list[Any]:
    return _arrow(c, msg, _REF_RGBA)


def _cmd_safe_arrow(c: _Ctx, msg: VelocityCommand) -> list[Any]:
    return _arrow(c, msg, _SAFE_RGBA)


def _config_m(msg: FilterStatus, key: str) -> float | None:
    v = msg.config.get(key)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def _note_filter(c: _Ctx, msg: FilterStatus) -> None:
    r = c.robot  # a status that does not report them keeps the last ones
    r.epsilon_m = _config_m(msg, "epsilon_m") or r.epsilon_m
    r.gamma_m = _config_m(msg, "gamma_m") or r.gamma_m


def _filter_state(c: _Ctx, msg: FilterStatus) -> list[Any]:

    def num(v: float | None) -> float:
        return math.nan if v is None else float(v)

    modes = list(FilterMode)
    return [
        typestore(c.distro).types[FILTER_STATE](
            header=c.header(""),
            mode=msg.mode.value,
            mode_code=modes.index(msg.mode),
            h_m=num(msg.h_m),
            slack=float(msg.slack),
            field_version=-1 if msg.field_version is None else msg.field_version,
            field_age_s=num(msg.field_age_s),
            pose_age_s=num(msg.pose_age_s),
            ref_age_s=num(msg.ref_age_s),
            velocity_age_s=num(msg.velocity_age_s),
            epsilon_m=num(c.robot.epsilon_m),
            gamma_m=num(c.robot.gamma_m),
            commands=msg.counts.get("commands", 0),
            stops=msg.counts.get("stops", 0),
            rejected=msg.counts.get("rejected", 0),
        )
    ]


def _zone_markers(c: _Ctx, msg: ZoneList) -> list[Any]:
    d = c.distro
    out = [_marker(c, _ARROW, _ZONE_RGBA, ns="", action=_DELETEALL)]
    for z in msg.zones:
        ring = [*z.polygon, z.polygon[0]]
        out.append(
            _marker(c, _LINE_STRIP, _ZONE_RGBA, scale=(0.05, 0.0, 0.0), points=ring, ns=z.zone_id)
        )
    return [wire.msg_class(MARKER_ARRAY, d)(markers=out)]


def _grid_msg(
    c: _Ctx, cells: np.ndarray[Any, np.dtype[np.int8]], resolution_m: float, f: DistanceField
) -> Any:
    cls = wire.msg_class
    d = c.distro
    ny, nx = cells.shape
    info = cls("nav_msgs/msg/MapMetaData", d)(
        map_load_time=c.header().stamp,
        resolution=float(resolution_m),
        width=int(nx),
        height=int(ny),
        origin=convert.pose_msg(f.origin[0], f.origin[1], 0.0, d),
    )
    return cls(GRID, d)(header=c.header(), info=info, data=cells.ravel())


def _sampled(f: DistanceField) -> tuple[np.ndarray[Any, np.dtype[np.float64]], float]:
    """The signed distance at the cell centres of ``f``'s lattice, or of a coarser one
    (cells k times as large, inside the field's box) when a side exceeds
    FIELD_GRID_MAX_CELLS; and its cell size."""
    ny, nx = f.shape
    k = max(1, math.ceil(max(nx, ny) / FIELD_GRID_MAX_CELLS))
    if k == 1:
        return f.distance_grid, f.resolution
    r = f.resolution * k
    xs = f.origin[0] + (np.arange(max(1, nx // k)) + 0.5) * r
    ys = f.origin[1] + (np.arange(max(1, ny // k)) + 0.5) * r
    xx, yy = np.meshgrid(xs, ys)
    return f.query_many(xx, yy)[0], r


def field_cells(f: DistanceField) -> tuple[np.ndarray[Any, np.dtype[np.int8]], float]:
    """The field grid's cells ``100·(1 − d/FIELD_RANGE_M)`` clipped to 0…100, and cell size."""
    dist, r = _sampled(f)
    cells = np.clip(np.rint(100.0 * (1.0 - dist / FIELD_RANGE_M)), 0, 100)
    return np.nan_to_num(cells, nan=100.0).astype(np.int8), r


def map_cells(f: DistanceField) -> tuple[np.ndarray[Any, np.dtype[np.int8]], float]:
    """The map grid of a field's base: 100 where ``d ≤ 0``, else 0; and cell size."""
    dist, r = _sampled(f.base_field)
    return np.where(~(dist > 0.0), 100, 0).astype(np.int8), r


def _on_field(s: _Site, msg: FieldMsg) -> bool:
    """Take a whole field in (True), or ignore an old version or a re-send (False)."""
    if s.version is not None and msg.version <= s.version:
        return False
    s.field, s.version = DistanceField.from_bytes(msg.data), msg.version
    s.base_checksum = s.field.base_field.checksum
    pending, s.pending = s.pending, None
    if pending is not None:
        _on_delta(s, pending)
    return True


def _on_delta(s: _Site, msg: FieldDeltaMsg) -> bool:
    """Apply a zone delta on the base held (True); hold it until its base arrives, or ignore
    an old version (False)."""
    if s.version is not None and msg.version <= s.version:
        return False
    if s.field is None or msg.base_checksum != s.base_checksum:
        s.pending = msg
        return False
    s.field, s.version = s.field.base_field.with_zone_delta(msg.data), msg.version
    return True


def _field_grid(c: _Ctx, msg: FieldMsg | FieldDeltaMsg) -> list[Any]:
    s = c.site
    c.took_field = _on_field(s, msg) if isinstance(msg, FieldMsg) else _on_delta(s, msg)
    if not c.took_field or s.field is None:
        return []
    cells, r = field_cells(s.field)
    return [_grid_msg(c, cells, r, s.field)]


def _filter_config(c: _Ctx, msg: FilterStatus) -> list[Any]:
    """The configuration the filter reports it runs, as JSON, when it changes (latched)."""
    if not msg.config or msg.config == c.robot.config:
        return []
    c.robot.config = dict(msg.config)
    text = json.dumps(msg.config, sort_keys=True, allow_nan=False)
    return [wire.msg_class(STRING, c.distro)(data=text)]


def _data_once(c: _Ctx, ros_type: str, msg: FieldMsg | FieldDeltaMsg, **extra: Any) -> list[Any]:
    """A field's or a zone delta's bytes as ``ros_type``, once per (kind, origin, version): a
    latched re-send is not written again."""
    key = (ros_type, msg.origin, msg.version)
    if key in c.site.written:
        return []
    c.site.written.add(key)
    data = np.frombuffer(msg.data, dtype=np.uint8)
    return [
        typestore(c.distro).types[ros_type](
            header=c.header(), version=msg.version, origin=msg.origin, checksum=msg.checksum,
            data=data, **extra,
        )
    ]  # fmt: skip


def _field_data(c: _Ctx, msg: FieldMsg) -> list[Any]:
    return _data_once(c, FIELD_DATA, msg)


def _field_delta_data(c: _Ctx, msg: FieldDeltaMsg) -> list[Any]:
    base = {"base_version": msg.base_version, "base_checksum": msg.base_checksum}
    return _data_once(c, FIELD_DELTA_DATA, msg, **base)


def _field_base(c: _Ctx, _msg: FieldMsg) -> list[Any]:
    """After :func:`_field_grid` took a whole field in: the map grid of its base."""
    f = c.site.field
    if not c.took_field or f is None:
        return []
    cells, r = map_cells(f)
    return [_grid_msg(c, cells, r, f.base_field)]


@dataclass(frozen=True)
class View:
    """A channel derived from the messages of one class.

    Its topic is ``/<key><suffix>`` where ``key`` is the sample's key, or (``at``) the key
    of that :class:`~safenav.topics.Topics` attribute in the sample's namespace; ``on``
    (a Topics attribute) restricts it to the samples of that topic. ``note`` updates the
    namespace's state from every sample (what other views read: the last estimate, ε and
    γ), ``make`` returns 0 or more messages of ``ros_type`` when the channel is wanted. The
    views of one sample run in declaration order.
    """

    source: type[Message]
    suffix: str
    ros_type: str
    make: Callable[[_Ctx, Any], list[Any]]
    on: str | None = None
    at: str | None = None
    note: Callable[[_Ctx, Any], None] | None = None
    #: A channel of its own name (``/map``), whatever the sample's key.
    name: str | None = None
    #: Latched although its source topic is not (a viewer that comes later needs it).
    latched: bool = False
    #: Written by a recording only, never served live (data for a replay, not a view).
    recording_only: bool = False

    def topic(self, key: str, space: str) -> str:
        """This view's channel for a sample on ``key`` in namespace ``space``."""
        if self.name is not None:
            return self.name
        if self.at is None:
            return f"{channel_topic(key)}{self.suffix}"
        decl: Topic[Any] = getattr(Topics, self.at)
        return f"/{PREFIX}/{space}/{decl.suffix}{self.suffix}"


#: Every view, by source class (see the module docstring's table).
VIEWS: Final[tuple[View, ...]] = (
    View(Pose2D, "/epsilon", MARKER, _estimate_epsilon, note=_note_estimate),
    View(Pose2D, "/footprint", MARKER, _estimate_footprint),
    View(TruePose, "/footprint", MARKER, _true_footprint),
    View(VelocityCommand, "/arrow", MARKER, _cmd_ref_arrow, on="cmd_ref"),
    View(VelocityCommand, "/arrow", MARKER, _cmd_safe_arrow, on="cmd_safe"),
    View(FilterStatus, "/state", FILTER_STATE, _filter_state, note=_note_filter),
    View(FilterStatus, "/config", STRING, _filter_config, latched=True),
    View(ZoneList, "/markers", MARKER_ARRAY, _zone_markers),
    View(FieldMsg, "/grid", GRID, _field_grid, at="field"),
    View(FieldMsg, "", GRID, _field_base, name=MAP_TOPIC),
    View(FieldDeltaMsg, "/grid", GRID, _field_grid, at="field"),
    View(FieldMsg, "", FIELD_DATA, _field_data, at="field", recording_only=True),
    View(FieldDeltaMsg, "", FIELD_DELTA_DATA, _field_delta_data, at="field_delta",
         recording_only=True),
)  # fmt: skip


@dataclass(frozen=True)
class Out:
    """One message for one channel: ``topic`` (``/safenav/…``), its ROS type and object,
    and whether the channel is latched (its source topic is: a viewer that joins later
    needs its last message)."""

    topic: str
    ros_type: str
    obj: Any
    latched: bool


def _always(_topic: str) -> bool:
    return True


@dataclass
class Scene:
    """Turns samples into every channel they feed (see the module docstring); keeps the
    state the views need, per namespace. Never raises: a sample or view that cannot be
    converted is counted in :attr:`failed` (by class name) and left out."""

    distro: str = "jazzy"
    robots: dict[str, _Robot] = field(default_factory=dict)
    sites: dict[str, _Site] = field(default_factory=dict)
    failed: dict[str, int] = field(default_factory=dict)
    #: A recording's scene: also the recording-only views (the fields' data for a replay).
    recording: bool = False

    def convert(
        self, key: str, msg: Message, wanted: Callable[[str], bool] | None = None
    ) -> list[Out]:
        """The channels of one sample on ``key`` (``safenav/<namespace>/…``); only those
        ``wanted`` says yes to (by topic; default all) are built, but every sample updates
        the state, and a latched topic's channels are always built (a viewer that comes
        later needs their last message)."""
        parts = key.split("/")
        space = parts[1] if len(parts) > 2 and parts[0] == PREFIX else ""
        decl = Topics.topic_of(key)
        latched = decl is not None and decl.latched
        want = wanted if wanted is not None and not latched else _always
        ctx = _Ctx(
            space,
            self.robots.setdefault(space, _Robot()),
            self.sites.setdefault(space, _Site()),
            _ns(msg.stamp_s),
            self.distro,
        )
        out: list[Out] = []
        try:
            base = TO_ROS.get(type(msg))
            if base is not None and want(channel_topic(key)):
                ros = base(msg, ctx.ts, self.distro)
                out += [Out(channel_topic(key), t, obj, latched) for t, obj in ros]
            for v in VIEWS:
                if v.source is type(msg) and (v.on is None or (decl and decl.name == v.on)):
                    if v.recording_only and not self.recording:
                        continue
                    if v.note is not None:
                        v.note(ctx, msg)
                    chan = v.topic(key, space)
                    if v.latched or want(chan):
                        made = v.make(ctx, msg)
                        out += [Out(chan, v.ros_type, o, latched or v.latched) for o in made]
        except Exception as exc:  # a bad sample is data: count it, never raise
            name = type(msg).__name__
            self.failed[name] = self.failed.get(name, 0) + 1
            log.debug("cannot convert %s on %s: %s", name, key, exc)
        return out


def schema_reader(name: str, text: str) -> Callable[[bytes], Any]:
    """A CDR decoder of ``name`` built from its ``ros2msg`` schema text alone (no typestore
    of a distribution: what a viewer such as Foxglove does with an advertised schema).
    Raises TypesysError/ValueError on a bad schema; the decoder raises on bad bytes."""
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415

    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, name))

    def read(data: bytes) -> Any:
        return store.deserialize_cdr(data, name)

    return read


def recorded(message: type[Message]) -> bool:
    """Whether messages of this class give samples: a ROS form, or a view."""
    return TO_ROS.get(message) is not None or any(v.source is message for v in VIEWS)


def channel_topic(key: str) -> str:
    """The channel (ROS topic) a bus key's own ROS form is recorded on: ``/`` + the key."""
    return "/" + key


@dataclass(frozen=True)
class Sample:
    """One recorded message: its channel ``topic``, its schema's name ``ros_type``, the CDR
    ``data`` and ``publish_time_ns`` (the message's stamp, ns; 0 when it has none)."""

    topic: str
    ros_type: str
    data: bytes
    publish_time_ns: int
    #: Its channel is latched (offered transient local: :func:`qos_profile`).
    latched: bool = False


def samples(
    key: str, msg: Message, distro: str = "jazzy", *, scene: Scene | None = None
) -> list[Sample]:
    """What ``msg`` received on the bus key ``key`` becomes: one sample per message of
    :meth:`Scene.convert` (its ROS form on :func:`channel_topic` of ``key``, its views),
    serialized. ``scene`` holds what the views remember across samples (a recorder keeps
    one); without it, the sample alone."""
    sc = scene if scene is not None else Scene(distro=distro, recording=True)
    ts = _ns(msg.stamp_s)
    return [
        Sample(o.topic, o.ros_type, serialize(o.obj, o.ros_type, sc.distro), ts, o.latched)
        for o in sc.convert(key, msg)
    ]
