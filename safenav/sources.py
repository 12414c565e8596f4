"""Obstacle sources onboard: what the robot's own sensors see, in the robot's frame.

Each kind of source is one class that registers itself (:data:`KINDS`), as Nav2's
collision_monitor has one class per source: its config (:class:`SourceSpec`, a
``sources:`` entry of the filter config, validated by kind), the safenav message it
reads (one per kind, :mod:`safenav.messages`), how a message becomes obstacle points in
the robot's base frame for the time it was measured (:meth:`ObstacleSource.reading`),
whether it is still valid at an age (:meth:`ObstacleSource.fresh`: older than
``timeout_s`` is a stop, collision_monitor's ``source_timeout``), and how a ROS 2 message
of the robot becomes its safenav message (:meth:`ObstacleSource.from_ros`, for the ROS 2
adapter and replay):

==================  ============================  ======================================
kind                safenav message               ROS 2
==================  ============================  ======================================
``laser_scan``      :class:`LaserScanMsg`         ``sensor_msgs/LaserScan``
``point_cloud``     :class:`PointCloudMsg`        ``sensor_msgs/PointCloud2`` (x, y, z;
                                                  kept between ``min_height_m`` and
                                                  ``max_height_m`` in the base frame)
``costmap``         :class:`CostmapMsg`           ``nav2_msgs/Costmap`` (cells of cost
                                                  ≥ ``cost_threshold``, 255 unknown)
``occupancy_grid``  :class:`OccupancyGridMsg`     ``nav_msgs/OccupancyGrid`` (cells of
                                                  occupancy ≥ ``occupied_threshold``)
==================  ============================  ======================================

A reading's error (docs/robust_constraint.md § 11): every true obstacle point the source
reports is within ``noise_m`` of a reported point, plus what its representation adds (a
grid cell's obstacle may be anywhere in the cell: the half-diagonal ``r/√2`` of its
centre, :attr:`Reading.noise_m`). Points are relative to the robot's *true* pose at
``stamp_s``: no localization error applies to them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Final, Literal, NamedTuple, Union

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, model_validator

from safenav.messages import (
    CostmapMsg,
    LaserScanMsg,
    Message,
    OccupancyGridMsg,
    PointCloudMsg,
)

FloatArray = npt.NDArray[np.float64]

#: The source kinds by name; an :class:`ObstacleSource` subclass with a ``KIND`` registers.
KINDS: Final[dict[str, type[ObstacleSource]]] = {}
#: The source kind of each message class.
BY_MESSAGE: Final[dict[type[Message], type[ObstacleSource]]] = {}

_NAME = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"
NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Pos = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class SourceSpec(BaseModel):
    """What every source's config says: its ``name`` (the messages' ``source``), its
    ``kind``, how old its last reading may be before the robot stops (``timeout_s``), the
    bound on a reported point's error (``noise_m``, m), and the robot's ROS 2 topic it comes
    from (``ros_topic``: the ROS 2 adapter subscribes to it)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: Annotated[str, Field(pattern=_NAME)]
    kind: str
    timeout_s: Pos = 0.5
    noise_m: NonNeg = 0.03
    ros_topic: Annotated[str, Field(pattern=r"^/?[A-Za-z0-9_/~.-]{1,128}$")] | None = None


@dataclass(frozen=True)
class Reading:
    """A source's obstacle points in the robot's base frame (m, shape (n, 2)) for the time
    ``stamp_s`` (sender clock), and the bound on their error (m): the spec's noise plus
    what the representation adds."""

    points: FloatArray
    noise_m: float
    stamp_s: float


class ObstacleSource:
    """One kind of source (module docstring); subclasses set ``KIND``, ``MESSAGE``, ``SPEC``."""

    KIND: ClassVar[str] = ""
    MESSAGE: ClassVar[type[Message]]
    SPEC: ClassVar[type[SourceSpec]]
    #: The ROS 2 types it reads.
    ROS_TYPES: ClassVar[tuple[str, ...]] = ()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.KIND:
            KINDS[cls.KIND] = cls
            BY_MESSAGE[cls.MESSAGE] = cls

    @classmethod
    def reading(cls, msg: Any, spec: Any) -> Reading:
        """The obstacle points of ``msg`` (of :attr:`MESSAGE`) for ``spec``."""
        raise NotImplementedError

    @staticmethod
    def fresh(spec: SourceSpec, age_s: float | None) -> bool:
        """Whether a reading ``age_s`` old is still valid (None: there is none)."""
        return age_s is not None and age_s <= spec.timeout_s

    @classmethod
    def from_ros(
        cls, ros: Any, spec: Any, *, stamp_s: float, mount: Mount, seq: int = 0
    ) -> Message:
        """The safenav message of a ROS 2 message of the robot (``mount``: the pose of the
        message's frame in the base frame, from TF)."""
        raise NotImplementedError


class Mount(NamedTuple):
    """Where a sensor's frame is in the robot's base frame: its planar pose (m, rad) and its
    height (m); a sensor that is not level needs its full TF applied first."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    z_m: float = 0.0

    @property
    def planar(self) -> tuple[float, float, float]:
        return (self.x_m, self.y_m, self.yaw_rad)


def _mounted(xs: FloatArray, ys: FloatArray, mount: tuple[float, float, float]) -> FloatArray:
    """Points of a frame mounted at ``mount`` (x, y, yaw in the base frame) in the base frame."""
    mx, my, myaw = mount
    c, s = math.cos(myaw), math.sin(myaw)
    return np.stack((mx + c * xs - s * ys, my + s * xs + c * ys), axis=1)


# --- laser scans -----------------------------------------------------------------------


class LaserScanSpec(SourceSpec):
    """A ``laser_scan`` source."""

    kind: Literal["laser_scan"] = "laser_scan"


class LaserScanSource(ObstacleSource):
    """``sensor_msgs/LaserScan``: one point per beam whose range is finite and within
    ``[range_min, range_max]``."""

    KIND: ClassVar[str] = "laser_scan"
    MESSAGE: ClassVar[type[Message]] = LaserScanMsg
    SPEC: ClassVar[type[SourceSpec]] = LaserScanSpec
    ROS_TYPES: ClassVar[tuple[str, ...]] = ("sensor_msgs/msg/LaserScan",)

    @classmethod
    def reading(cls, msg: LaserScanMsg, spec: SourceSpec) -> Reading:
        r = np.frombuffer(msg.ranges, dtype="<f4").astype(np.float64)
        a = msg.angle_min_rad + msg.angle_increment_rad * np.arange(len(r))
        ok = np.isfinite(r) & (r >= msg.range_min_m) & (r <= msg.range_max_m)
        r, a = r[ok], a[ok]
        pts = _mounted(r * np.cos(a), r * np.sin(a), msg.mount)
        return Reading(pts, spec.noise_m, msg.stamp_s)

    @classmethod
    def from_ros(
        cls, ros: Any, spec: Any, *, stamp_s: float, mount: Mount, seq: int = 0
    ) -> Message:
        ranges = np.asarray(ros.ranges, dtype="<f4")
        return LaserScanMsg(
            source=spec.name,
            frame=ros.header.frame_id or "laser",
            mount=mount.planar,
            angle_min_rad=float(ros.angle_min),
            angle_increment_rad=float(ros.angle_increment),
            range_min_m=max(0.0, float(ros.range_min)),
            range_max_m=float(ros.range_max),
            ranges=ranges.tobytes(),
            seq=seq,
            stamp_s=stamp_s,
        )


# --- point clouds ----------------------------------------------------------------------


class PointCloudSpec(SourceSpec):
    """A ``point_cloud`` source: points whose height z (base frame, m) is within
    ``[min_height_m, max_height_m]`` are obstacles (collision_monitor's height filter)."""

    kind: Literal["point_cloud"] = "point_cloud"
    min_height_m: Annotated[float, Field(allow_inf_nan=False)] = 0.05
    max_height_m: Annotated[float, Field(allow_inf_nan=False)] = 0.5

    @model_validator(mode="after")
    def _heights(self) -> PointCloudSpec:
        if not self.max_height_m > self.min_height_m:
            raise ValueError(
                f"max_height_m ({self.max_height_m}) must exceed min_height_m ({self.min_height_m})"
            )
        return self


class PointCloudSource(ObstacleSource):
    """``sensor_msgs/PointCloud2`` with x, y, z: the finite points within the height band."""

    KIND: ClassVar[str] = "point_cloud"
    MESSAGE: ClassVar[type[Message]] = PointCloudMsg
    SPEC: ClassVar[type[SourceSpec]] = PointCloudSpec
    ROS_TYPES: ClassVar[tuple[str, ...]] = ("sensor_msgs/msg/PointCloud2",)

    @classmethod
    def reading(cls, msg: PointCloudMsg, spec: PointCloudSpec) -> Reading:
        xyz = np.frombuffer(msg.points, dtype="<f4").reshape(-1, 3)
        z = xyz[:, 2]
        ok = (z >= spec.min_height_m) & (z <= spec.max_height_m)
        ok &= np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1])
        return Reading(xyz[ok, :2].astype(np.float64), spec.noise_m, msg.stamp_s)

    @classmethod
    def from_ros(
        cls, ros: Any, spec: Any, *, stamp_s: float, mount: Mount, seq: int = 0
    ) -> Message:
        """Fields ``x``, ``y``, ``z`` (float32) of the cloud, its frame placed in the base frame
        by ``mount`` (a sensor that is not level needs its full TF first)."""
        xyz = cloud_xyz(ros)
        base = _mounted(xyz[:, 0].astype(np.float64), xyz[:, 1].astype(np.float64), mount.planar)
        z = xyz[:, 2:3].astype(np.float64) + mount.z_m
        out = np.concatenate((base, z), axis=1).astype("<f4")
        return PointCloudMsg(
            source=spec.name, points=out.tobytes(), seq=seq, stamp_s=stamp_s, frame="base_footprint"
        )


#: sensor_msgs/PointField datatype FLOAT32.
_FLOAT32 = 7


def cloud_xyz(ros: Any) -> npt.NDArray[np.float32]:
    """The ``x, y, z`` float32 fields of a ROS PointCloud2, shape (n, 3)."""
    offs = {}
    for f in ros.fields:
        if f.name in ("x", "y", "z"):
            if int(f.datatype) != _FLOAT32 or int(f.count) != 1:
                raise ValueError(f"PointCloud2 field {f.name} is not one float32")
            offs[f.name] = int(f.offset)
    if set(offs) != {"x", "y", "z"}:
        raise ValueError("PointCloud2 without x, y, z fields")
    n = int(ros.width) * int(ros.height)
    step = int(ros.point_step)
    raw = np.asarray(ros.data, dtype=np.uint8)
    if len(raw) < n * step or step < 12:
        raise ValueError("PointCloud2 data shorter than width × height × point_step")
    order = ">" if ros.is_bigendian else "<"
    dt = np.dtype({
        "names": ["x", "y", "z"],
        "formats": [order + "f4"] * 3,
        "offsets": [offs["x"], offs["y"], offs["z"]],
        "itemsize": step,
    })  # fmt: skip
    rec = np.frombuffer(raw[: n * step].tobytes(), dtype=dt, count=n)
    return np.stack((rec["x"], rec["y"], rec["z"]), axis=1).astype(np.float32)


# --- local grids -----------------------------------------------------------------------


def _cell_points(msg: CostmapMsg | OccupancyGridMsg, mask: npt.NDArray[np.bool_]) -> FloatArray:
    """The centres of the cells ``mask`` (row-major, shape (height, width)) in the base frame."""
    i, j = np.nonzero(mask.reshape(msg.height, msg.width))
    r = msg.resolution_m
    return _mounted((j + 0.5) * r, (i + 0.5) * r, msg.origin)


def _grid_noise(spec: SourceSpec, resolution_m: float) -> float:
    """A cell's obstacle is anywhere in the cell: within r/√2 of its centre."""
    return spec.noise_m + resolution_m * math.sqrt(0.5)


def _grid_message(
    ros: Any,
    spec: Any,
    cls: type[CostmapMsg | OccupancyGridMsg],
    *,
    stamp_s: float,
    mount: tuple[float, float, float],
    seq: int,
    data: bytes,
) -> Message:
    """A local grid message from a ROS grid whose metadata is ``ros.metadata`` (Costmap) or
    ``ros.info`` (OccupancyGrid); the grid's origin placed in the base frame by ``mount``."""
    meta = ros.metadata if hasattr(ros, "metadata") else ros.info
    o = meta.origin
    from safenav.ros2.convert import yaw_from_quaternion  # noqa: PLC0415

    oyaw = yaw_from_quaternion(o.orientation.x, o.orientation.y, o.orientation.z, o.orientation.w)
    mx, my, myaw = mount
    c, s = math.cos(myaw), math.sin(myaw)
    px, py = float(o.position.x), float(o.position.y)
    origin = (mx + c * px - s * py, my + s * px + c * py, myaw + oyaw)
    w = int(meta.size_x if hasattr(meta, "size_x") else meta.width)
    h = int(meta.size_y if hasattr(meta, "size_y") else meta.height)
    return cls(
        source=spec.name,
        frame="base_footprint",
        width=w,
        height=h,
        resolution_m=float(meta.resolution),
        origin=origin,
        data=data,
        seq=seq,
        stamp_s=stamp_s,
    )


class CostmapSpec(SourceSpec):
    """A ``costmap`` source: cells of cost ≥ ``cost_threshold`` are obstacles (253, Nav2's
    inscribed cost, as collision_monitor; 254 lethal); 255 (no information) is not, unless
    ``unknown_is_obstacle``."""

    kind: Literal["costmap"] = "costmap"
    noise_m: NonNeg = 0.0
    cost_threshold: Annotated[int, Field(ge=1, le=254)] = 253
    unknown_is_obstacle: bool = False


class CostmapSource(ObstacleSource):
    """``nav2_msgs/Costmap``: the centres of its obstacle cells."""

    KIND: ClassVar[str] = "costmap"
    MESSAGE: ClassVar[type[Message]] = CostmapMsg
    SPEC: ClassVar[type[SourceSpec]] = CostmapSpec
    ROS_TYPES: ClassVar[tuple[str, ...]] = ("nav2_msgs/msg/Costmap",)

    @classmethod
    def reading(cls, msg: CostmapMsg, spec: CostmapSpec) -> Reading:
        c = np.frombuffer(msg.data, dtype=np.uint8)
        mask = (c >= spec.cost_threshold) & (c != 255)
        if spec.unknown_is_obstacle:
            mask |= c == 255
        return Reading(_cell_points(msg, mask), _grid_noise(spec, msg.resolution_m), msg.stamp_s)

    @classmethod
    def from_ros(
        cls, ros: Any, spec: Any, *, stamp_s: float, mount: Mount, seq: int = 0
    ) -> Message:
        data = np.asarray(ros.data, dtype=np.uint8).tobytes()
        return _grid_message(
            ros, spec, CostmapMsg, stamp_s=stamp_s, mount=mount.planar, seq=seq, data=data
        )


class OccupancyGridSpec(SourceSpec):
    """An ``occupancy_grid`` source: cells of occupancy ≥ ``occupied_threshold`` (%) are
    obstacles (map_server's 65 %); unknown (−1) is not, unless ``unknown_is_obstacle``."""

    kind: Literal["occupancy_grid"] = "occupancy_grid"
    noise_m: NonNeg = 0.0
    occupied_threshold: Annotated[int, Field(ge=1, le=100)] = 65
    unknown_is_obstacle: bool = False


class OccupancyGridSource(ObstacleSource):
    """``nav_msgs/OccupancyGrid`` of the robot's surroundings: the centres of occupied cells."""

    KIND: ClassVar[str] = "occupancy_grid"
    MESSAGE: ClassVar[type[Message]] = OccupancyGridMsg
    SPEC: ClassVar[type[SourceSpec]] = OccupancyGridSpec
    ROS_TYPES: ClassVar[tuple[str, ...]] = ("nav_msgs/msg/OccupancyGrid",)

    @classmethod
    def reading(cls, msg: OccupancyGridMsg, spec: OccupancyGridSpec) -> Reading:
        c = np.frombuffer(msg.data, dtype=np.int8)
        mask = c >= spec.occupied_threshold
        if spec.unknown_is_obstacle:
            mask |= c < 0
        return Reading(_cell_points(msg, mask), _grid_noise(spec, msg.resolution_m), msg.stamp_s)

    @classmethod
    def from_ros(
        cls, ros: Any, spec: Any, *, stamp_s: float, mount: Mount, seq: int = 0
    ) -> Message:
        data = np.asarray(ros.data, dtype=np.int8).tobytes()
        return _grid_message(
            ros, spec, OccupancyGridMsg, stamp_s=stamp_s, mount=mount.planar, seq=seq, data=data
        )


#: A ``sources:`` entry: the spec of its kind (pydantic picks it by ``kind``). Built from
#: the registered kinds, so a new kind is its class alone.
AnySourceSpec: Any = Annotated[
    Union[tuple(k.SPEC for k in KINDS.values())],  # noqa: UP007 (a union built at import)
    Field(discriminator="kind"),
]


def source_of(spec: SourceSpec) -> type[ObstacleSource]:
    """The source class of a spec."""
    return KINDS[spec.kind]


def kind_of_ros_type(ros_type: str) -> str | None:
    """The source kind that reads the ROS 2 type ``ros_type``, or None."""
    return next((k for k, c in KINDS.items() if ros_type in c.ROS_TYPES), None)
