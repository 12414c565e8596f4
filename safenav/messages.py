"""Every wire message safenav sends, and the one codec for them.

Each message is a frozen pydantic v2 model (``extra="forbid"``) carrying
``schema_version`` (always :data:`SCHEMA_VERSION`), ``seq`` (sender's
counter, ≥ 0) and ``stamp_s`` (sender's clock, s, finite). Floats are finite
(no NaN/inf), counts are non-negative, lists are bounded.

Wire format: ``msgpack([tag, body])`` with ``use_bin_type=True``, where ``tag``
names the message class (:attr:`Message.TAG`) and ``body`` is the model's
field map. :func:`decode` bounds the size *before* unpacking, reads the tag
from the first bytes and checks it (and the class's size bound) before the
body is unpacked, unpacks the body with per-class bounds on every declared
length (strings, byte strings, lists, maps), checks the schema version and the
total vertex count of a ZoneList, then validates every field, and raises only
:class:`safenav.errors.MessageError`.

Hostile input (every bound is checked at decode, before any node sees the
message): sizes (:data:`MAX_MESSAGE_BYTES`, per-class ``MAX_BYTES``), list
lengths, finite numbers only, coordinates within ±:data:`MAX_COORD_M`,
speeds within :data:`MAX_SPEED_MPS` (per component and in norm; a caller may
tighten it with ``decode(..., max_speed_mps=v)``), positive resolutions, map
data of exactly ``width × height`` valid cells, at most :data:`MAX_ZONES`
zones with at most :data:`MAX_POLYGON_VERTICES` vertices each and
:data:`MAX_ZONE_VERTICES_TOTAL` in all, polygons that are valid, simple and of
positive area (shapely), field data matching its SHA-256 checksum. A distance field's
inner shape, resolution and checksum are checked by
:meth:`safenav.field.DistanceField.from_bytes`, which every consumer calls
before using a field.

Frames: positions are in the ``map`` frame (m) unless ``frame`` says
otherwise; yaw is counter-clockwise from +x (rad).
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Callable
from enum import StrEnum
from typing import (
    Annotated,
    Any,
    ClassVar,
    Final,
    Literal,
    Self,
    TypedDict,
    TypeVar,
    overload,
)

import msgpack
from pydantic import (
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    SerializeAsAny,
    Strict,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from safenav.errors import MessageError

#: Version of every message schema; decode rejects any other.
SCHEMA_VERSION: Final = 1
#: No encoded message may exceed this (checked before unpacking), bytes.
MAX_MESSAGE_BYTES: Final = 64 * 1024 * 1024
#: Largest polygon (zone) accepted, vertices.
MAX_POLYGON_VERTICES: Final = 1_000
#: Largest number of zones in one ZoneList (each costs a shapely validity check).
MAX_ZONES: Final = 250
#: Most vertices of all zones of one ZoneList together. Checked on the unpacked
#: body before any polygon is validated, so that a ZoneList at both caps validates
#: in well under 50 ms on 2 cores (measured: 37 ms for 250 zones × 40 vertices,
#: 11 ms for 10 × 1,000, on a loaded machine; tests/fuzz/test_decode_cost.py).
MAX_ZONE_VERTICES_TOTAL: Final = 10_000
#: Longest path accepted, poses.
MAX_PATH_POSES: Final = 100_000
#: Largest serialized distance field or map, bytes.
MAX_GRID_BYTES: Final = 48 * 1024 * 1024
#: Largest zone delta (the zone parts of one field).
MAX_DELTA_BYTES: Final = 8 * 1024 * 1024
#: Largest |coordinate| accepted anywhere (map frame), m.
MAX_COORD_M: Final = 1.0e6
#: Largest speed a VelocityCommand may carry (each component and the norm), m/s.
#: A plausibility bound far above any robot of the project; nodes may pass
#: their own, tighter limit to :func:`decode` (``max_speed_mps``).
MAX_SPEED_MPS: Final = 20.0

Float = Annotated[float, Strict(), AllowInfNan(False)]
"""A finite float; ints are accepted, strings are not."""
NonNegFloat = Annotated[float, Strict(), AllowInfNan(False), Field(ge=0.0)]
PosFloat = Annotated[float, Strict(), AllowInfNan(False), Field(gt=0.0)]
Prob = Annotated[float, Strict(), AllowInfNan(False), Field(ge=0.0, le=1.0)]
NonNegInt = Annotated[int, Strict(), Field(ge=0, le=2**63 - 1)]
Name = Annotated[str, Strict(), Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:/-]+$")]
Coord = Annotated[float, Strict(), AllowInfNan(False), Field(ge=-MAX_COORD_M, le=MAX_COORD_M)]
"""A finite map coordinate within ±MAX_COORD_M, m."""
Speed = Annotated[float, Strict(), AllowInfNan(False), Field(ge=-MAX_SPEED_MPS, le=MAX_SPEED_MPS)]
"""A finite velocity component within ±MAX_SPEED_MPS, m/s."""
Point = tuple[Coord, Coord]
"""A point ``(x_m, y_m)``."""
ConfigValue = (
    Annotated[bool, Strict()]
    | Annotated[int, Strict(), Field(ge=-(2**63), le=2**63 - 1)]
    | Float
    | Annotated[str, Strict(), Field(max_length=64)]
    | None
)
"""A scalar configuration value as reported on the wire."""


#: Every message class by wire tag; a class with a ``TAG`` registers itself when defined.
REGISTRY: Final[dict[str, type[Message]]] = {}


class Message(BaseModel):
    """Base of every wire message: header fields and the strict model config.

    A subclass that sets ``TAG`` is registered in :data:`REGISTRY` (decodable);
    one without (a shared base such as a planar velocity) is not.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=False)

    #: Wire tag of the concrete class; unique.
    TAG: ClassVar[str] = ""
    #: Largest encoded size accepted for this class, bytes.
    MAX_BYTES: ClassVar[int] = 1024 * 1024

    schema_version: Annotated[int, Strict()] = SCHEMA_VERSION
    seq: NonNegInt = 0
    stamp_s: Float = 0.0

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        if cls.TAG:
            if cls.TAG in REGISTRY:
                msg = f"message tag {cls.TAG!r} of {cls.__name__} is taken by {REGISTRY[cls.TAG]}"
                raise TypeError(msg)
            REGISTRY[cls.TAG] = cls

    @field_validator("schema_version")
    @classmethod
    def _check_version(cls, v: int) -> int:
        if v != SCHEMA_VERSION:
            msg = f"schema_version {v} is not supported (expected {SCHEMA_VERSION})"
            raise ValueError(msg)
        return v


class Pose2D(Message):
    """The localization estimate x̂ (map frame).

    ``covariance`` is the 3×3 covariance of ``(x_m, y_m, yaw_rad)`` flattened
    row-major (m², m·rad, rad²), or None when unknown.
    """

    TAG: ClassVar[str] = "pose2d"
    x_m: Coord
    y_m: Coord
    yaw_rad: Float = 0.0
    frame: Name = "map"
    covariance: tuple[Float, Float, Float, Float, Float, Float, Float, Float, Float] | None = None


class TruePose(Message):
    """The true pose x from the simulator; for evaluation only, never for control."""

    TAG: ClassVar[str] = "true_pose"
    x_m: Coord
    y_m: Coord
    yaw_rad: Float = 0.0
    frame: Name = "map"


class _PlanarVelocity(Message):
    """A planar velocity ``(vx_mps, vy_mps)`` (m/s) whose norm is bounded.

    ``‖(vx, vy)‖ ≤ MAX_SPEED_MPS``, or the tighter ``max_speed_mps`` in the
    validation context (:func:`decode`'s keyword).
    """

    vx_mps: Speed
    vy_mps: Speed

    @model_validator(mode="after")
    def _check_speed(self, info: ValidationInfo) -> Self:
        limit = MAX_SPEED_MPS
        ctx = info.context
        if isinstance(ctx, dict) and ctx.get("max_speed_mps") is not None:
            limit = min(limit, float(ctx["max_speed_mps"]))
        speed = math.hypot(self.vx_mps, self.vy_mps)
        if speed > limit:
            msg = f"speed {speed:.6g} m/s exceeds the limit of {limit:g} m/s"
            raise ValueError(msg)
        return self


class VelocityCommand(_PlanarVelocity):
    """A planar velocity command (map frame, m/s); ``source`` names the sender.

    A certified command (the safety filter's ``u_safe``) says for how long it may be
    applied, in the stack's time base (the host's monotonic clock, what ``stamp_s`` is
    on): ``start_by_s``, the latest time the base may begin to apply it (a command that
    arrives later is dropped: the previous one runs out), and ``deadline_s``, when the
    base must brake (u = 0) unless a newer command came. The filter certified exactly
    holding it until ``deadline_s`` and braking from there
    (docs/robust_constraint.md § 5c). An executor also caps both at its own receive time
    plus the same offsets (a sender whose clock runs ahead cannot stretch them). None:
    not certified (a reference, u_ref): only the executor's watchdog applies.
    """

    TAG: ClassVar[str] = "velocity_command"
    source: Name = "unknown"
    start_by_s: Float | None = None
    deadline_s: Float | None = None

    @model_validator(mode="after")
    def _check_window(self) -> Self:
        if (self.start_by_s is None) != (self.deadline_s is None):
            msg = "start_by_s and deadline_s come together"
            raise ValueError(msg)
        if (
            self.deadline_s is not None
            and self.start_by_s is not None
            and not self.stamp_s <= self.start_by_s <= self.deadline_s
        ):
            msg = (
                f"need stamp_s <= start_by_s <= deadline_s (got {self.stamp_s},"
                f" {self.start_by_s}, {self.deadline_s})"
            )
            raise ValueError(msg)
        return self

    def window(self, rx_s: float) -> tuple[float, float]:
        """``(start_by, deadline)`` for a command received at ``rx_s`` (receiver clock): the
        sender's values capped at ``rx_s`` plus their offsets from ``stamp_s``; (+inf, +inf)
        for a command without a deadline."""
        if self.start_by_s is None or self.deadline_s is None:
            return math.inf, math.inf
        return (
            min(self.start_by_s, rx_s + (self.start_by_s - self.stamp_s)),
            min(self.deadline_s, rx_s + (self.deadline_s - self.stamp_s)),
        )


class MeasuredVelocity(_PlanarVelocity):
    """The robot's measured velocity (odometry's twist), rotated into the map frame (m/s).

    ``stamp_s`` is when it was measured (sender clock). The safety filter's
    options that model the base (``sampled_data`` with a lag, ``braking``)
    need it; ``source`` names the sender (``sim``, ``ros2_adapter``).
    """

    TAG: ClassVar[str] = "measured_velocity"
    frame: Name = "map"
    source: Name = "unknown"


class FilterMode(StrEnum):
    """What the safety filter did with the last command."""

    NO_FIELD = "no_field"  # no valid distance field yet: stop
    FIELD_REFUSED = "field_refused"  # a newer field was built for too small a reach: stop
    STALE_POSE = "stale_pose"  # pose older than its timeout: stop
    STALE_REF = "stale_ref"  # reference older than its timeout: stop
    STALE_VELOCITY = "stale_velocity"  # an option needs the measured velocity; none fresh: stop
    FILTERING = "filtering"  # normal operation
    INVALID = "invalid"  # non-finite input or solver failure: stop
    STALE_SOURCE = "stale_source"  # an obstacle source older than its timeout (or none yet): stop
    IN_CONTACT = "in_contact"  # a reading inside the footprint (or as close as its errors): stop
    STALE_NEIGHBOUR = "stale_neighbour"  # a robot of the fleet not heard (lately): stop


class FilterStatus(Message):
    """The safety filter's state, published at its own rate.

    ``h_m`` is the barrier ``h(x̂) = d(x̂) − γ`` (m) or None without a field;
    ``slack`` the relaxation δ ≥ 0 used; ages are receiver-side ages (s) of
    the last field, pose, reference and measured velocity, or None if never
    received. ``counts`` are cumulative event counters (e.g. ``commands``,
    ``stops``, ``rejected``, ``stale_source``, ``contact``). ``source_ages_s`` the age of
    each obstacle source's last reading. ``config`` is the filter configuration the node
    runs (the keys of ``robot.safety_filter.config.FilterConfig``, and the
    plant as ``plant_model``, ``plant_tau_s``, ``plant_accel_max_mps2``).
    """

    TAG: ClassVar[str] = "filter_status"
    mode: FilterMode
    h_m: Float | None = None
    slack: NonNegFloat = 0.0
    field_version: NonNegInt | None = None
    field_age_s: NonNegFloat | None = None
    pose_age_s: NonNegFloat | None = None
    ref_age_s: NonNegFloat | None = None
    velocity_age_s: NonNegFloat | None = None
    #: The age of each obstacle source's last reading (s), by source name.
    source_ages_s: Annotated[dict[Name, NonNegFloat], Field(max_length=16)] = Field(
        default_factory=dict
    )
    counts: Annotated[dict[Name, NonNegInt], Field(max_length=64)] = Field(default_factory=dict)
    config: Annotated[dict[Name, ConfigValue], Field(max_length=64)] = Field(default_factory=dict)


#: Another robot as a filter's step is given it (one row, by column: robot.safety_filter's
#: neighbours and kernels read it by these names; a FilterStep carries the rows): its
#: estimate (m, map frame), its ε (m), the announcement's age (s), its speed bound (m/s),
#: its footprint's disc (m), 1 if it cooperates else 0, the longest path it may still
#: travel under the command it holds (m).
NEIGHBOUR_COLUMNS: Final = (
    "x_m",
    "y_m",
    "epsilon_m",
    "age_s",
    "v_max_mps",
    "radius_m",
    "cooperative",
    "path_m",
)
#: Numbers per neighbour row, and the most rows a FilterStep carries (a filter takes ≤ 64).
NEIGHBOUR_ROW: Final = len(NEIGHBOUR_COLUMNS)
MAX_NEIGHBOUR_ROWS: Final = 64


class FilterStep(Message):
    """What one step of the safety filter was given and gave: exactly the arguments of the
    running filter's step, so that it can run again offline and give the same command
    (``safenav replay`` of a recording of the stack).

    Published by the safety filter right after each u_safe; ``command_seq`` is that
    command's ``seq``, ``stamp_s`` the same instant (the command's ``stamp_s``). ``mode``
    is the node's rule that applied. Where the step ran (``filtering``, ``stale_ref``,
    ``invalid``): ``x_m``, ``y_m`` the estimate it used (map frame, m), ``pose_seq`` that
    pose's ``seq``, ``pose_age_s`` its age (s, the node's clock), ``ref`` the reference it
    was given (m/s, map frame; ``(0, 0)`` for ``stale_ref``), ``v_now`` the measured
    velocity (m/s, map frame) where an option reads it and ``v_now_age_s`` its age (s);
    None where no step ran (no field,
    a stale pose or velocity: u = 0). ``field_version`` is the field in use and
    ``field_swaps`` how many fields (whole or as zone deltas) the node had swapped in so
    far: every swap resets the braking check's certificate, so a replay swaps the field
    exactly where this count changes.
    """

    TAG: ClassVar[str] = "filter_step"
    mode: FilterMode
    command_seq: NonNegInt
    x_m: Coord | None = None
    y_m: Coord | None = None
    pose_seq: NonNegInt | None = None
    pose_age_s: NonNegFloat | None = None
    ref: tuple[Speed, Speed] | None = None
    v_now: tuple[Speed, Speed] | None = None
    v_now_age_s: NonNegFloat | None = None
    field_version: NonNegInt | None = None
    field_swaps: NonNegInt = 0
    #: The other robots' rows the step was given (its ``neighbours``, row after row of
    #: :data:`NEIGHBOUR_ROW` numbers: robot.safety_filter.neighbours.NEIGHBOUR_COLUMNS);
    #: None without the option or where no step ran.
    neighbours: (
        Annotated[list[Float], Field(max_length=MAX_NEIGHBOUR_ROWS * NEIGHBOUR_ROW)] | None
    ) = None

    @model_validator(mode="after")
    def _check_step(self) -> Self:
        ran = (self.x_m, self.y_m, self.pose_age_s, self.ref)
        if any(v is None for v in ran) and any(v is not None for v in ran):
            msg = "x_m, y_m, pose_age_s and ref come together (a step that ran) or not at all"
            raise ValueError(msg)
        if (self.v_now is None) != (self.v_now_age_s is None):
            msg = "v_now and v_now_age_s come together"
            raise ValueError(msg)
        if self.neighbours is not None and len(self.neighbours) % NEIGHBOUR_ROW:
            msg = f"neighbours holds whole rows of {NEIGHBOUR_ROW} numbers"
            raise ValueError(msg)
        return self

    @property
    def stepped(self) -> bool:
        """Whether the filter's step ran (else the node sent u = 0 without it)."""
        return self.ref is not None


class Path(Message):
    """A planned path: ``poses`` as ``(x_m, y_m)`` points in ``frame``."""

    TAG: ClassVar[str] = "path"
    MAX_BYTES: ClassVar[int] = 4 * 1024 * 1024
    poses: Annotated[list[Point], Field(max_length=MAX_PATH_POSES)]
    frame: Name = "map"
    plan_id: NonNegInt = 0


class Goal(Message):
    """A navigation goal (map frame)."""

    TAG: ClassVar[str] = "goal"
    x_m: Coord
    y_m: Coord
    yaw_rad: Float | None = None
    frame: Name = "map"
    goal_id: NonNegInt = 0


class Zone(BaseModel):
    """One forbidden zone: a simple polygon (≥ 3 vertices, map frame, m).

    ``appear_s`` / ``expire_s`` (sender clock, s) bound when it is active;
    None means always.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")
    zone_id: Name
    polygon: Annotated[list[Point], Field(min_length=3, max_length=MAX_POLYGON_VERTICES)]
    appear_s: Float | None = None
    expire_s: Float | None = None

    @model_validator(mode="after")
    def _check_times(self) -> Self:
        a, e = self.appear_s, self.expire_s
        if a is not None and e is not None and e <= a:
            msg = f"expire_s ({e}) must be after appear_s ({a})"
            raise ValueError(msg)
        return self

    @model_validator(mode="after")
    def _check_polygon(self) -> Self:
        problem = polygon_problem(self.polygon)
        if problem is not None:
            msg = f"zone {self.zone_id!r}: polygon {problem}"
            raise ValueError(msg)
        return self


def polygon_problem(vertices: list[tuple[float, float]]) -> str | None:
    """Why ``vertices`` is not a valid simple polygon of positive area, or None if it is.

    Uses shapely: the ring must be simple (no self-intersection) and the
    polygon valid (``is_valid``) with area > 0 m².
    """
    from shapely.geometry import LinearRing, Polygon  # noqa: PLC0415 (heavy import)

    try:
        ring = LinearRing(vertices)
        if not ring.is_simple:
            return "self-intersects"
        poly = Polygon(ring)
        if not poly.is_valid or not poly.area > 0.0:
            return "is not a valid polygon of positive area"
    except Exception as exc:  # shapely/GEOS errors on degenerate input
        return f"is degenerate ({type(exc).__name__})"
    return None


class ZoneList(Message):
    """The complete current set of forbidden zones (replaces the previous set)."""

    TAG: ClassVar[str] = "zone_list"
    #: MAX_ZONE_VERTICES_TOTAL float pairs (19 bytes each) + MAX_ZONES zone headers, rounded up.
    MAX_BYTES: ClassVar[int] = 256 * 1024
    zones: Annotated[list[Zone], Field(max_length=MAX_ZONES)]
    frame: Name = "map"


def field_checksum(data: bytes) -> str:
    """The checksum :class:`FieldMsg` carries: SHA-256 of ``data``, hex."""
    return hashlib.sha256(data).hexdigest()


#: Who minted a field: one run of one producer (:func:`safenav.versions.new_origin`).
Origin = Annotated[str, Strict(), Field(max_length=64, pattern=r"^[A-Za-z0-9_.:/-]*$")]


class FieldMsg(Message):
    """A versioned distance field: ``data`` is ``DistanceField.to_bytes()``.

    ``version`` orders the fields of one ``origin`` (the producer's run; the
    receiver's rule is :class:`safenav.versions.VersionGate`). ``checksum`` must
    equal :func:`field_checksum` of ``data`` (checked on construction and on
    decode). Build one with :meth:`from_data`.
    """

    TAG: ClassVar[str] = "field"
    MAX_BYTES: ClassVar[int] = MAX_GRID_BYTES + 4096
    version: NonNegInt
    origin: Origin = ""
    checksum: Annotated[str, Strict(), Field(pattern=r"^[0-9a-f]{64}$")]
    data: Annotated[bytes, Strict(), Field(min_length=1, max_length=MAX_GRID_BYTES)]

    @model_validator(mode="after")
    def _check_checksum(self) -> Self:
        if field_checksum(self.data) != self.checksum:
            msg = "checksum does not match data"
            raise ValueError(msg)
        return self

    @classmethod
    def from_data(
        cls, version: int, data: bytes, *, origin: str = "", seq: int = 0, stamp_s: float = 0.0
    ) -> Self:
        """Wrap serialized field bytes, computing the checksum."""
        return cls(
            version=version,
            origin=origin,
            checksum=field_checksum(data),
            data=data,
            seq=seq,
            stamp_s=stamp_s,
        )


def delta_checksum(base_checksum: str, data: bytes) -> str:
    """The checksum :class:`FieldDeltaMsg` carries: SHA-256 over its base's checksum
    (32 bytes) and ``data``, hex — it covers base + delta."""
    return hashlib.sha256(bytes.fromhex(base_checksum) + data).hexdigest()


class FieldDeltaMsg(Message):
    """The zone parts of field ``version`` on a base field the receiver holds.

    ``data`` is ``DistanceField.zone_delta_bytes()`` (every zone part of the field,
    cumulative: the latest delta alone completes the base). ``base_checksum`` is
    the base's ``DistanceField.checksum`` (content, not version: a restarted server
    with the same map keeps its base); ``base_version`` the version of the
    ``FieldMsg`` that carried it. ``checksum`` must equal :func:`delta_checksum` of
    the two. Build one with :meth:`from_data`.
    """

    TAG: ClassVar[str] = "field_delta"
    MAX_BYTES: ClassVar[int] = MAX_DELTA_BYTES + 4096
    version: NonNegInt
    origin: Origin = ""
    base_version: NonNegInt
    base_checksum: Annotated[str, Strict(), Field(pattern=r"^[0-9a-f]{64}$")]
    checksum: Annotated[str, Strict(), Field(pattern=r"^[0-9a-f]{64}$")]
    data: Annotated[bytes, Strict(), Field(min_length=1, max_length=MAX_DELTA_BYTES)]

    @model_validator(mode="after")
    def _check_checksum(self) -> Self:
        if delta_checksum(self.base_checksum, self.data) != self.checksum:
            msg = "checksum does not match base_checksum + data"
            raise ValueError(msg)
        if self.base_version >= self.version:
            msg = f"base_version {self.base_version} must be below version {self.version}"
            raise ValueError(msg)
        return self

    @classmethod
    def from_data(
        cls,
        version: int,
        base_version: int,
        base_checksum: str,
        data: bytes,
        *,
        origin: str = "",
        seq: int = 0,
        stamp_s: float = 0.0,
    ) -> Self:
        """Wrap a zone delta on a base, computing the checksum."""
        return cls(
            version=version,
            origin=origin,
            base_version=base_version,
            base_checksum=base_checksum,
            checksum=delta_checksum(base_checksum, data),
            data=data,
            seq=seq,
            stamp_s=stamp_s,
        )


class MapMsg(Message):
    """An occupancy map like ROS ``nav_msgs/OccupancyGrid``.

    ``data`` has ``width * height`` int8 cells, row-major, row 0 at
    ``origin`` (the map-frame pose ``(x_m, y_m, yaw_rad)`` of cell (0, 0)'s
    corner); values −1 (unknown) or 0–100 (occupancy %).
    """

    TAG: ClassVar[str] = "map"
    MAX_BYTES: ClassVar[int] = MAX_GRID_BYTES + 4096
    width: Annotated[int, Strict(), Field(ge=1, le=65_536)]
    height: Annotated[int, Strict(), Field(ge=1, le=65_536)]
    resolution_m: PosFloat
    origin: tuple[Float, Float, Float] = (0.0, 0.0, 0.0)
    data: Annotated[bytes, Strict(), Field(max_length=MAX_GRID_BYTES)]
    frame: Name = "map"

    @model_validator(mode="after")
    def _check_data(self) -> Self:
        if len(self.data) != self.width * self.height:
            n = self.width * self.height
            msg = f"data has {len(self.data)} bytes, expected width*height = {n}"
            raise ValueError(msg)
        # int8 values 101..127 and -128..-2 are the bytes 0x65..0xFE.
        bad = self.data.translate(None, _VALID_OCC)
        if bad:
            msg = f"data has occupancy values outside -1..100 (first byte {bad[0]:#x})"
            raise ValueError(msg)
        return self


_VALID_OCC: Final = bytes([*range(101), 0xFF])


#: Most beams of one LaserScanMsg.
MAX_SCAN_BEAMS: Final = 8192
#: Most points of one PointCloudMsg.
MAX_CLOUD_POINTS: Final = 200_000
#: Largest side of a local grid (CostmapMsg, OccupancyGridMsg), cells.
MAX_LOCAL_GRID_SIDE: Final = 1024

Pose2DTuple = tuple[Float, Float, Float]
"""A planar pose ``(x_m, y_m, yaw_rad)``."""


class _ObstacleReading(Message):
    """What every obstacle source's message says: which configured source it is (``source``,
    the name in the filter's ``sources``), its frame, and when it was measured
    (``stamp_s``, sender clock)."""

    source: Name
    frame: Name = "base_footprint"


class LaserScanMsg(_ObstacleReading):
    """A planar scan like ``sensor_msgs/LaserScan``, in the sensor's frame.

    ``ranges`` are float32 little-endian, one per beam, beam i at ``angle_min_rad +
    i·angle_increment_rad`` (counter-clockwise from the sensor's x axis); a range outside
    ``[range_min_m, range_max_m]`` or not finite is no reading. ``mount`` is the sensor
    frame's planar pose in the robot's base frame ``(x_m, y_m, yaw_rad)`` (its static TF).
    """

    TAG: ClassVar[str] = "laser_scan"
    MAX_BYTES: ClassVar[int] = 4 * MAX_SCAN_BEAMS + 4096
    frame: Name = "laser"
    mount: Pose2DTuple = (0.0, 0.0, 0.0)
    angle_min_rad: Float
    angle_increment_rad: Float
    range_min_m: NonNegFloat = 0.0
    range_max_m: PosFloat
    ranges: Annotated[bytes, Strict(), Field(min_length=4, max_length=4 * MAX_SCAN_BEAMS)]

    @model_validator(mode="after")
    def _check_scan(self) -> Self:
        if len(self.ranges) % 4:
            msg = f"ranges has {len(self.ranges)} bytes, not a whole number of float32"
            raise ValueError(msg)
        if self.angle_increment_rad == 0.0:
            msg = "angle_increment_rad must not be 0"
            raise ValueError(msg)
        if not self.range_max_m > self.range_min_m:
            msg = f"range_max_m ({self.range_max_m}) must exceed range_min_m"
            raise ValueError(msg)
        return self

    @property
    def beams(self) -> int:
        return len(self.ranges) // 4


class PointCloudMsg(_ObstacleReading):
    """A point cloud like ``sensor_msgs/PointCloud2`` (fields x, y, z), in the robot's base
    frame (``frame``; the sender applies the sensor's TF): ``points`` are float32
    little-endian ``x, y, z`` triples (m). A point that is not finite is no reading."""

    TAG: ClassVar[str] = "point_cloud"
    MAX_BYTES: ClassVar[int] = 12 * MAX_CLOUD_POINTS + 4096
    points: Annotated[bytes, Strict(), Field(max_length=12 * MAX_CLOUD_POINTS)]

    @model_validator(mode="after")
    def _check_points(self) -> Self:
        if len(self.points) % 12:
            msg = f"points has {len(self.points)} bytes, not a whole number of float32 x, y, z"
            raise ValueError(msg)
        return self


class _LocalGrid(_ObstacleReading):
    """A grid around the robot, in the robot's base frame: ``width × height`` cells of
    ``resolution_m``, row-major, row 0 at ``origin`` (the base-frame pose of cell (0, 0)'s
    corner)."""

    MAX_BYTES: ClassVar[int] = MAX_LOCAL_GRID_SIDE**2 + 4096
    width: Annotated[int, Strict(), Field(ge=1, le=MAX_LOCAL_GRID_SIDE)]
    height: Annotated[int, Strict(), Field(ge=1, le=MAX_LOCAL_GRID_SIDE)]
    resolution_m: PosFloat
    origin: Pose2DTuple = (0.0, 0.0, 0.0)
    data: Annotated[bytes, Strict(), Field(max_length=MAX_LOCAL_GRID_SIDE**2)]

    @model_validator(mode="after")
    def _check_cells(self) -> Self:
        if len(self.data) != self.width * self.height:
            n = self.width * self.height
            msg = f"data has {len(self.data)} bytes, expected width*height = {n}"
            raise ValueError(msg)
        return self


class CostmapMsg(_LocalGrid):
    """A local costmap like ``nav2_msgs/Costmap``: cells are costs 0–255 (254 lethal, 253
    inscribed, 255 no information)."""

    TAG: ClassVar[str] = "costmap"


class OccupancyGridMsg(_LocalGrid):
    """A local occupancy grid like ``nav_msgs/OccupancyGrid`` around the robot: cells −1
    (unknown) or 0–100 (occupancy %)."""

    TAG: ClassVar[str] = "occupancy_grid"

    @model_validator(mode="after")
    def _check_occupancy(self) -> Self:
        bad = self.data.translate(None, _VALID_OCC)
        if bad:
            msg = f"data has occupancy values outside -1..100 (first byte {bad[0]:#x})"
            raise ValueError(msg)
        return self


class WorldStatus(Message):
    """The simulator's state: sim time ``t_s`` (s), whether the run is done, and why."""

    TAG: ClassVar[str] = "world_status"
    t_s: Float
    done: Annotated[bool, Strict()] = False
    outcome: Name | None = None
    min_distance_m: Float | None = None


class RunStart(Message):
    """When the run begins: ``t0_s`` on the stack's time base (the host's monotonic clock).

    ``safenav up`` publishes it (latched) once every node is alive; the nodes started with
    ``--t0 run`` (the world, the external sensor) and ``--fault-t0 run`` hold their
    timelines until it arrives, so a slow start delays the run and never shortens it.
    """

    TAG: ClassVar[str] = "run_start"
    t0_s: Float


#: Largest footprint radius a robot may announce, m.
MAX_FOOTPRINT_M: Final = 100.0
#: Largest localization error bound a robot may announce, m.
MAX_EPSILON_M: Final = 100.0
#: Every footprint kind by its ``kind``; a class with a ``KIND`` registers itself when defined.
FOOTPRINTS: Final[dict[str, type[Footprint]]] = {}


class Footprint(BaseModel):
    """A robot's footprint about its pose (map frame), one class per kind (``kind`` on the
    wire). A kind registers itself (``KIND``) and says the radius of the disc about the pose
    that holds it (:meth:`bounding_radius_m`): what the robots' pair constraint uses, sound
    for every kind. The disc is the only kind so far; a polygon adds a class here and no
    new message."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    #: Wire value of ``kind`` of the concrete class; unique.
    KIND: ClassVar[str] = ""
    kind: Annotated[str, Strict()]

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        if cls.KIND:
            if cls.KIND in FOOTPRINTS:
                msg = f"footprint kind {cls.KIND!r} of {cls.__name__} is taken"
                raise TypeError(msg)
            FOOTPRINTS[cls.KIND] = cls

    def bounding_radius_m(self) -> float:
        """The radius (m) of the smallest disc about the pose that holds the footprint."""
        raise NotImplementedError

    @classmethod
    def parse(cls, value: object) -> Footprint:
        """A footprint from its wire form (``{"kind": …, …}``) or itself; ValueError names an
        unknown kind."""
        if isinstance(value, Footprint):
            return value
        if not isinstance(value, dict):
            msg = f"a footprint is a map with a kind, got {type(value).__name__}"
            raise ValueError(msg)
        kind = value.get("kind")
        if not isinstance(kind, str) or kind not in FOOTPRINTS:
            msg = f"unknown footprint kind {str(kind)[:32]!r}; known: {', '.join(FOOTPRINTS)}"
            raise ValueError(msg)
        return FOOTPRINTS[kind].model_validate(value)


class DiscFootprint(Footprint):
    """A disc of ``radius_m`` about the pose."""

    KIND: ClassVar[str] = "disc"
    kind: Literal["disc"] = "disc"
    radius_m: Annotated[float, Strict(), AllowInfNan(False), Field(gt=0.0, le=MAX_FOOTPRINT_M)]

    def bounding_radius_m(self) -> float:
        return float(self.radius_m)


#: Most vertices an announced polygon may have (safenav.footprint's bound on a config's).
MAX_FOOTPRINT_VERTICES: Final = 32
_FootprintCoord = Annotated[
    float, Strict(), AllowInfNan(False), Field(ge=-MAX_FOOTPRINT_M, le=MAX_FOOTPRINT_M)
]


class PolygonFootprint(Footprint):
    """A polygon ``points`` (``[[x, y], ...]``, the robot's frame, m: Nav2's ``footprint``)
    grown by ``padding_m`` (m: the margin it keeps, its γ). It turns with the robot's yaw,
    which the receiver does not know to better than the sender's yaw error: the pair
    constraint takes its circumscribed disc about the pose, of radius
    ``max ‖p‖ + padding_m`` — it holds the padded polygon at every yaw
    (docs/robust_constraint.md § 11.6)."""

    KIND: ClassVar[str] = "polygon"
    kind: Literal["polygon"] = "polygon"
    points: Annotated[
        list[tuple[_FootprintCoord, _FootprintCoord]],
        Field(min_length=3, max_length=MAX_FOOTPRINT_VERTICES),
    ]
    padding_m: Annotated[float, Strict(), AllowInfNan(False), Field(ge=0.0, le=MAX_FOOTPRINT_M)] = (
        0.0
    )

    def bounding_radius_m(self) -> float:
        return max(math.hypot(x, y) for x, y in self.points) + float(self.padding_m)


class Announcement(Message):
    """A robot tells the fleet where it is and how it may move (``safenav/<robot>/announce``;
    the robot is the key's, which only its filter may put).

    ``x_m, y_m``: its pose estimate x̂ (``frame``), true within ``epsilon_m`` (m) when it was
    taken, ``pose_age_s`` (s) before the announcement was sent; ``v_max_mps``: its speed
    bound (m/s); ``footprint``: its shape about the pose (:class:`Footprint`, a kind);
    ``cooperative``: it runs the safety filter with its neighbours and takes its part of
    every pair's constraint (docs/robust_constraint.md §10); ``path_m``: the farthest it may
    still travel under the command it holds (hold at most its horizon, then brake), m. A
    receiver ages it by its own clock from its arrival (and with shared clocks by
    ``stamp_s``): the robot may have moved ``v_max_mps`` × that age since.
    """

    TAG: ClassVar[str] = "announcement"
    MAX_BYTES: ClassVar[int] = 64 * 1024
    x_m: Coord
    y_m: Coord
    frame: Name = "map"
    epsilon_m: Annotated[float, Strict(), AllowInfNan(False), Field(ge=0.0, le=MAX_EPSILON_M)]
    pose_age_s: NonNegFloat = 0.0
    v_max_mps: Annotated[float, Strict(), AllowInfNan(False), Field(gt=0.0, le=MAX_SPEED_MPS)]
    footprint: SerializeAsAny[Footprint]
    cooperative: Annotated[bool, Strict()] = False
    path_m: NonNegFloat = 0.0

    @field_validator("footprint", mode="before")
    @classmethod
    def _footprint(cls, v: object) -> Footprint:
        return Footprint.parse(v)


M = TypeVar("M", bound=Message)


def encode(msg: Message) -> bytes:
    """Serialize ``msg`` to msgpack bytes ``[tag, body]``."""
    body = msg.model_dump(mode="python")
    return msgpack.packb([msg.TAG, body], use_bin_type=True)


@overload
def decode(
    data: bytes | bytearray | memoryview,
    expected: type[M],
    *,
    max_speed_mps: float | None = None,
) -> M: ...
@overload
def decode(
    data: bytes | bytearray | memoryview,
    expected: None = None,
    *,
    max_speed_mps: float | None = None,
) -> Message: ...
def decode(
    data: bytes | bytearray | memoryview,
    expected: type[M] | None = None,
    *,
    max_speed_mps: float | None = None,
) -> Message:
    """Parse and validate a message; raise :class:`MessageError` on any problem.

    With ``expected``, the message must be of exactly that class and within
    its ``MAX_BYTES``; the size is bounded before anything is unpacked.
    ``max_speed_mps`` tightens :data:`MAX_SPEED_MPS` for VelocityCommand.
    """
    try:
        return _decode(data, expected, max_speed_mps)
    except MessageError:
        raise
    except Exception as exc:  # never let anything else out
        msg = f"undecodable message: {type(exc).__name__}: {exc}"
        raise MessageError(msg) from exc


#: Longest tag accepted in the header, bytes.
_MAX_TAG_BYTES: Final = 64


class _Limits(TypedDict):
    """Declared-length bounds for unpacking a body (msgpack checks them before allocating)."""

    max_str_len: int
    max_bin_len: int
    max_array_len: int
    max_map_len: int
    max_ext_len: int


_DEFAULT_LIMITS: Final = _Limits(
    max_str_len=256, max_bin_len=0, max_array_len=16, max_map_len=128, max_ext_len=0
)
_BODY_LIMITS: Final[dict[type[Message], _Limits]] = {
    Path: {**_DEFAULT_LIMITS, "max_array_len": MAX_PATH_POSES},
    ZoneList: {**_DEFAULT_LIMITS, "max_array_len": max(MAX_ZONES, MAX_POLYGON_VERTICES)},
    FieldMsg: {**_DEFAULT_LIMITS, "max_bin_len": MAX_GRID_BYTES},
    FieldDeltaMsg: {**_DEFAULT_LIMITS, "max_bin_len": MAX_DELTA_BYTES},
    MapMsg: {**_DEFAULT_LIMITS, "max_bin_len": MAX_GRID_BYTES},
    LaserScanMsg: {**_DEFAULT_LIMITS, "max_bin_len": 4 * MAX_SCAN_BEAMS},
    PointCloudMsg: {**_DEFAULT_LIMITS, "max_bin_len": 12 * MAX_CLOUD_POINTS},
    CostmapMsg: {**_DEFAULT_LIMITS, "max_bin_len": MAX_LOCAL_GRID_SIDE**2},
    OccupancyGridMsg: {**_DEFAULT_LIMITS, "max_bin_len": MAX_LOCAL_GRID_SIDE**2},
    FilterStep: {**_DEFAULT_LIMITS, "max_array_len": MAX_NEIGHBOUR_ROWS * NEIGHBOUR_ROW},
}


def _header(data: memoryview) -> tuple[str, int]:
    """``(tag, offset of the body)`` of ``[tag, body]``, read from the first bytes only.

    Accepts the array header of 2 as fixarray, array 16 or array 32 and the tag as
    fixstr, str 8, str 16 or str 32 of at most ``_MAX_TAG_BYTES`` bytes.
    """
    n = len(data)
    if n < 2:
        msg = "not a safenav message (expected [tag, body])"
        raise MessageError(msg)
    b0 = data[0]
    if b0 == 0x92:
        off = 1
    elif b0 == 0xDC and n >= 3 and bytes(data[1:3]) == b"\x00\x02":
        off = 3
    elif b0 == 0xDD and n >= 5 and bytes(data[1:5]) == b"\x00\x00\x00\x02":
        off = 5
    else:
        msg = "not a safenav message (expected [tag, body])"
        raise MessageError(msg)
    t0 = data[off] if off < n else -1
    if 0xA0 <= t0 <= 0xBF:
        size, off = t0 & 0x1F, off + 1
    elif t0 in (0xD9, 0xDA, 0xDB):
        width = {0xD9: 1, 0xDA: 2, 0xDB: 4}[t0]
        size = int.from_bytes(data[off + 1 : off + 1 + width], "big")
        off += 1 + width
    else:
        msg = "not a safenav message (expected [tag, body] with a string tag)"
        raise MessageError(msg)
    if size > _MAX_TAG_BYTES or off + size > n:
        msg = f"bad message tag: {size} bytes declared, at most {_MAX_TAG_BYTES}"
        raise MessageError(msg)
    try:
        tag = bytes(data[off : off + size]).decode("utf-8")
    except UnicodeDecodeError as exc:
        msg = f"bad message tag: not UTF-8 ({exc})"
        raise MessageError(msg) from exc
    return tag, off + size


_LIMIT_NAMES: Final = {
    "max_array_len": "a list",
    "max_map_len": "a map",
    "max_str_len": "a string",
    "max_bin_len": "a byte string",
    "max_ext_len": "an extension",
}


def _unpack_problem(exc: Exception) -> str:
    """msgpack's error in words: ``"1001 exceeds max_array_len(1000)"`` names the bound."""
    m = re.fullmatch(r"(\d+) exceeds (max_\w+_len)\((\d+)\)", str(exc))
    if m is not None:
        what = _LIMIT_NAMES.get(m[2], m[2])
        return f"{what} of length {m[1]} exceeds this message's limit of {m[3]}"
    return f"body is not msgpack: {type(exc).__name__} {exc}".rstrip()


def _check_zone_vertices(body: memoryview) -> None:
    """Refuse a ZoneList body declaring over MAX_ZONES zones or MAX_ZONE_VERTICES_TOTAL vertices.

    Reads only msgpack headers (the polygons' declared lengths) and skips the
    rest, stopping as soon as the total is over the cap, so the cost is bounded
    by the cap, not by the message: nothing is unpacked into Python objects.
    Malformed input ends the scan; the full unpack then reports it.
    """
    up = msgpack.Unpacker(raw=False, max_buffer_size=max(len(body), 1), **_BODY_LIMITS[ZoneList])
    up.feed(body)
    total = n_zones = 0

    def header(read: Callable[[], int]) -> int | None:
        try:
            return read()
        except ValueError:  # not a map/list here: skip the value, the validator says why
            up.skip()
            return None

    try:
        for _ in range(up.read_map_header()):
            if up.unpack() != "zones" or (nz := header(up.read_array_header)) is None:
                up.skip()
                continue
            if nz > MAX_ZONES:
                msg = f"ZoneList: {nz} zones exceed the limit of {MAX_ZONES} zones per message"
                raise MessageError(msg)
            for _ in range(nz):
                n_zones += 1
                for _ in range(header(up.read_map_header) or 0):
                    if up.unpack() != "polygon" or (nv := header(up.read_array_header)) is None:
                        up.skip()
                        continue
                    total += nv
                    if total > MAX_ZONE_VERTICES_TOTAL:
                        msg = (
                            f"ZoneList: more than {MAX_ZONE_VERTICES_TOTAL} vertices per message "
                            f"(over the limit after {total} vertices in {n_zones} zones)"
                        )
                        raise MessageError(msg)
                    for _ in range(nv):
                        up.skip()
    except MessageError:
        raise
    except Exception:  # malformed or truncated: msgpack.unpackb reports it next
        return


def _decode(
    data: bytes | bytearray | memoryview,
    expected: type[Message] | None,
    max_speed_mps: float | None,
) -> Message:
    if not isinstance(data, bytes | bytearray | memoryview):
        msg = f"message must be bytes, got {type(data).__name__}"
        raise MessageError(msg)
    limit = expected.MAX_BYTES if expected is not None else MAX_MESSAGE_BYTES
    if len(data) > limit:
        what = expected.__name__ if expected is not None else "message"
        msg = f"{what} of {len(data)} bytes exceeds the limit of {limit} bytes"
        raise MessageError(msg)
    view = memoryview(data).cast("B")
    tag, off = _header(view)
    cls = REGISTRY.get(tag)
    if cls is None:
        msg = f"unknown message type tag {tag[:64]!r}"
        raise MessageError(msg)
    if expected is not None and cls is not expected:
        msg = f"expected {expected.__name__}, got {cls.__name__}"
        raise MessageError(msg)
    if len(data) > cls.MAX_BYTES:
        msg = f"{cls.__name__} of {len(data)} bytes exceeds the limit of {cls.MAX_BYTES} bytes"
        raise MessageError(msg)
    if cls is ZoneList:
        _check_zone_vertices(view[off:])
    try:
        body = msgpack.unpackb(
            view[off:],
            raw=False,
            strict_map_key=True,
            use_list=True,
            **_BODY_LIMITS.get(cls, _DEFAULT_LIMITS),
        )
    except Exception as exc:
        raise MessageError(f"{cls.__name__}: {_unpack_problem(exc)}") from exc
    if not isinstance(body, dict):
        msg = f"{cls.__name__}: body must be a map"
        raise MessageError(msg)
    version = body.get("schema_version")
    if version != SCHEMA_VERSION:
        msg = (
            f"{cls.__name__}: schema_version {version!r} is not supported"
            f" (expected {SCHEMA_VERSION})"
        )
        raise MessageError(msg)
    try:
        ctx = None if max_speed_mps is None else {"max_speed_mps": max_speed_mps}
        return cls.model_validate(body, context=ctx)
    except ValidationError as exc:
        raise MessageError(_describe(cls, exc)) from exc


def _describe(cls: type[Message], exc: ValidationError) -> str:
    parts = []
    for err in exc.errors(include_url=False)[:3]:
        loc = ".".join(str(p) for p in err["loc"]) or "<body>"
        value: Any = err.get("input")
        shown = repr(value) if not isinstance(value, bytes | list | dict) else type(value).__name__
        if isinstance(value, float) and not math.isfinite(value):
            shown = repr(value)
        parts.append(f"{loc}: {err['msg']} (got {shown[:80]})")
    more = exc.error_count() - len(parts)
    tail = f" (+{more} more)" if more > 0 else ""
    return f"{cls.__name__}: " + "; ".join(parts) + tail
