"""rmw_zenoh's wire format, reproduced without ROS: keys, tokens, attachments, CDR.

Everything here is pure (no Zenoh session) and was read from rmw_zenoh's
sources and docs (``docs/design.md``, ``rmw_zenoh_cpp/src/detail/
liveliness_utils.cpp``, ``attachment_helpers.cpp``, ``rmw_publisher_data.cpp``,
``qos.cpp``; Jazzy/Rolling, zenoh 1.x).

Data key (``TopicInfo`` in liveliness_utils.cpp)::

    <domain_id>/<topic without leading/trailing '/'>/<pkg>::msg::dds_::<Type>_/<type hash>

The type hash is ``RIHS01_`` + hex SHA-256 of the REP-2016 type description,
computed by the rosbags typestore of the chosen distribution; Humble has no
type hashes and uses ``TypeHashNotSupported``. Subscribers declare the exact
key, so a wrong hash means silence, not an error.

Liveliness tokens (``Entity`` in liveliness_utils.cpp), one ``NN`` per node
plus one per publisher (``MP``) / subscription (``MS``)::

    @ros2_lv/<domain>/<zid>/<node id>/<node id>/NN/<enclave>/<namespace>/<node>
    @ros2_lv/<domain>/<zid>/<node id>/<entity id>/MP/<enclave>/<namespace>/<node>/<topic>/<type>/<hash>/<qos>

with every ``/`` inside a name replaced by ``%`` (so ``/`` → ``%``) and the
QoS written by :meth:`Qos.to_keyexpr` (only fields that differ from
rmw_zenoh's defaults are written).

Attachment (``AttachmentData::serialize_to_zbytes``): zenoh-ext serializer of
``(int64 sequence_number, int64 source_timestamp_ns, uint8[16] gid)`` =
``<q`` + ``<q`` + LEB128 length ``0x10`` + 16 bytes, 33 bytes in all. rmw_zenoh
drops samples that lack it. Sequence numbers start at 1.

Payload: classic CDR, little-endian, header ``00 01 00 00``.
"""  # noqa: E501

from __future__ import annotations

import functools
import hashlib
import struct
from dataclasses import dataclass
from typing import Any, Final, Literal

from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from safenav.errors import ConfigError

Distro = Literal["humble", "iron", "jazzy", "kilted"]
#: The rosbags typestore of each supported ROS 2 distribution.
DISTROS: Final[dict[str, Stores]] = {
    "humble": Stores.ROS2_HUMBLE,
    "iron": Stores.ROS2_IRON,
    "jazzy": Stores.ROS2_JAZZY,
    "kilted": Stores.ROS2_KILTED,
}
#: What rmw_zenoh's Humble branch puts where the type hash goes.
TYPE_HASH_NOT_SUPPORTED: Final = "TypeHashNotSupported"
#: Hermetic prefix of every rmw_zenoh liveliness token.
ADMIN_SPACE: Final = "@ros2_lv"
#: The CDR encapsulation header: classic CDR, little-endian.
CDR_LE_HEADER: Final = b"\x00\x01\x00\x00"
#: Size of an rmw_zenoh attachment, bytes.
ATTACHMENT_BYTES: Final = 33
#: Size of an rmw GID (RMW_GID_STORAGE_SIZE in Jazzy), bytes.
GID_BYTES: Final = 16

# rmw QoS enums (rmw/types.h).
RELIABILITY_RELIABLE: Final = 1
RELIABILITY_BEST_EFFORT: Final = 2
DURABILITY_TRANSIENT_LOCAL: Final = 1
DURABILITY_VOLATILE: Final = 2
HISTORY_KEEP_LAST: Final = 1
HISTORY_KEEP_ALL: Final = 2

EntityKind = Literal["NN", "MP", "MS", "SS", "SC"]


def check_distro(distro: str) -> str:
    """Return ``distro`` if supported, else raise ConfigError naming it."""
    if distro not in DISTROS:
        raise ConfigError(f"must be one of {', '.join(DISTROS)}", field="distro", value=distro)
    return distro


@functools.cache
def typestore(distro: str = "jazzy") -> Typestore:
    """The rosbags typestore (message classes, CDR, hashes) of ``distro``."""
    return get_typestore(DISTROS[check_distro(distro)])


def dds_type_name(ros_type: str) -> str:
    """``geometry_msgs/msg/Twist`` → ``geometry_msgs::msg::dds_::Twist_`` (rosidl DDS name)."""
    parts = ros_type.split("/")
    if len(parts) != 3 or not all(parts):
        raise ConfigError("must look like pkg/msg/Type", field="ros_type", value=ros_type)
    pkg, kind, name = parts
    return f"{pkg}::{kind}::dds_::{name}_"


def type_hash(ros_type: str, distro: str = "jazzy") -> str:
    """REP-2016 hash ``RIHS01_<sha256 hex>`` of ``ros_type`` (``TypeHashNotSupported`` on Humble)."""  # noqa: E501
    if check_distro(distro) == "humble":
        return TYPE_HASH_NOT_SUPPORTED
    return str(typestore(distro).hash_rihs01(ros_type))


def mangle(name: str) -> str:
    """rmw_zenoh's ``mangle_name``: every ``/`` becomes ``%``; an empty name is ``%``."""
    return (name or "/").replace("/", "%")


def strip_slashes(name: str) -> str:
    """A topic name without its leading and trailing ``/``."""
    return name.strip("/")


def fully_qualified(topic: str, namespace: str = "/") -> str:
    """``cmd_vel`` in namespace ``/r1`` → ``/r1/cmd_vel``; absolute names stay as they are."""
    if topic.startswith("/"):
        return topic
    ns = namespace.rstrip("/")
    return f"{ns}/{topic}"


def topic_key(domain_id: int, topic: str, ros_type: str, hash_: str) -> str:
    """The data key expression of a topic (see the module docstring)."""
    return f"{domain_id}/{strip_slashes(topic)}/{dds_type_name(ros_type)}/{hash_}"


@dataclass(frozen=True)
class Qos:
    """The QoS fields rmw_zenoh writes into a token; defaults are rmw_zenoh's (qos.cpp).

    rmw_zenoh's defaults: RELIABLE, VOLATILE, KEEP_LAST, depth 42, infinite
    deadline / lifespan / lease, AUTOMATIC liveliness. Only non-default values
    are written, so the default QoS is ``::,:,:,:,,``.
    """

    reliability: int = RELIABILITY_RELIABLE
    durability: int = DURABILITY_VOLATILE
    history: int = HISTORY_KEEP_LAST
    depth: int = 42

    @property
    def transient_local(self) -> bool:
        """True for latched topics (``/map``)."""
        return self.durability == DURABILITY_TRANSIENT_LOCAL

    def to_keyexpr(self) -> str:
        """``qos_to_keyexpr``: ``<rel>:<dur>:<hist>,<depth>:<deadline s,ns>:<lifespan s,ns>:<liv,s,ns>``."""  # noqa: E501
        d = Qos()

        def f(v: int, dv: int) -> str:
            return "" if v == dv else str(v)

        rel = f(self.reliability, d.reliability)
        dur = f(self.durability, d.durability)
        hist = f(self.history, d.history)
        depth = f(self.depth, d.depth)
        return f"{rel}:{dur}:{hist},{depth}:,:,:,,"


#: ``rclcpp::SystemDefaultsQoS`` / ``QoS(10)``: what a Nav2 controller's cmd_vel uses.
QOS_DEFAULT_10: Final = Qos(depth=10)
#: ``/map`` from map_server: reliable, transient local, depth 1.
QOS_MAP: Final = Qos(durability=DURABILITY_TRANSIENT_LOCAL, depth=1)
#: ``/amcl_pose`` as AMCL offers it: reliable, transient local, depth 1 (a late
#: subscriber still gets the last pose).
QOS_AMCL_POSE: Final = Qos(durability=DURABILITY_TRANSIENT_LOCAL, depth=1)


def node_token(
    domain_id: int, zid: str, node_id: int, node: str, *, namespace: str = "/", enclave: str = "/"
) -> str:
    """The ``NN`` liveliness token of a node."""
    parts = [ADMIN_SPACE, str(domain_id), zid, str(node_id), str(node_id), "NN"]
    parts += [mangle(enclave), mangle(namespace), mangle(node)]
    return "/".join(parts)


def entity_token(  # noqa: PLR0917
    kind: EntityKind,
    domain_id: int,
    zid: str,
    node_id: int,
    entity_id: int,
    node: str,
    topic: str,
    ros_type: str,
    hash_: str,
    qos: Qos,
    *,
    namespace: str = "/",
    enclave: str = "/",
) -> str:
    """The liveliness token of a publisher (``MP``), subscription (``MS``) or service."""
    parts = [ADMIN_SPACE, str(domain_id), zid, str(node_id), str(entity_id), kind]
    parts += [mangle(enclave), mangle(namespace), mangle(node)]
    parts += [mangle(fully_qualified(topic, namespace)), dds_type_name(ros_type), hash_]
    parts.append(qos.to_keyexpr())
    return "/".join(parts)


@dataclass(frozen=True)
class Token:
    """A parsed liveliness token (names demangled)."""

    domain_id: int
    zid: str
    node_id: str
    entity_id: str
    kind: str
    enclave: str
    namespace: str
    node: str
    topic: str | None = None
    dds_type: str | None = None
    type_hash: str | None = None
    qos: str | None = None


def parse_token(key: str) -> Token | None:
    """Parse a liveliness token; None if it is not a well-formed rmw_zenoh token."""
    parts = key.split("/")
    if len(parts) < 9 or parts[0] != ADMIN_SPACE or any(not p for p in parts):
        return None
    if parts[5] not in ("NN", "MP", "MS", "SS", "SC") or not parts[1].isdigit():
        return None

    def dm(s: str) -> str:
        return s.replace("%", "/")

    base = Token(
        int(parts[1]), parts[2], parts[3], parts[4], parts[5], dm(parts[6]), dm(parts[7]),
        dm(parts[8]),
    )  # fmt: skip
    if parts[5] == "NN":
        return base if len(parts) == 9 else None
    if len(parts) != 13:
        return None
    return Token(**{**base.__dict__, "topic": dm(parts[9]), "dds_type": parts[10],
                    "type_hash": parts[11], "qos": parts[12]})  # fmt: skip


def gid_for(token: str) -> bytes:
    """A stable 16-byte GID for an entity, derived from its token.

    rmw_zenoh takes XXH3-128 of the token; receivers treat the GID as an opaque
    id, so a BLAKE2b-128 of the token (no extra dependency) serves the same
    purpose: stable per entity, distinct between entities.
    """
    return hashlib.blake2b(token.encode(), digest_size=GID_BYTES).digest()


_ATT = struct.Struct("<qqB16s")


@dataclass(frozen=True)
class Attachment:
    """rmw_zenoh's per-sample attachment: sequence number, source time (ns), publisher GID."""

    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    def encode(self) -> bytes:
        """The 33 attachment bytes (see the module docstring)."""
        if len(self.gid) != GID_BYTES:
            raise ValueError(f"gid must have {GID_BYTES} bytes (got {len(self.gid)})")
        return _ATT.pack(self.sequence_number, self.source_timestamp_ns, GID_BYTES, self.gid)

    @classmethod
    def decode(cls, data: bytes | None) -> Attachment | None:
        """Parse attachment bytes; None when absent or malformed (never raises)."""
        if data is None or len(data) != ATTACHMENT_BYTES:
            return None
        seq, ts, n, gid = _ATT.unpack(data)
        if n != GID_BYTES:
            return None
        return cls(seq, ts, bytes(gid))


def serialize(msg: Any, ros_type: str, distro: str = "jazzy") -> bytes:
    """CDR bytes (little-endian, with header) of a rosbags message object."""
    return bytes(typestore(distro).serialize_cdr(msg, ros_type))


def deserialize(data: bytes, ros_type: str, distro: str = "jazzy") -> Any | None:
    """A rosbags message object from CDR bytes; None if the bytes do not decode."""
    if len(data) < 4 or data[:2] != b"\x00\x01":
        return None
    try:
        return typestore(distro).deserialize_cdr(data, ros_type)
    except Exception:  # malformed payload is data, not a crash
        return None


def msg_class(ros_type: str, distro: str = "jazzy") -> Any:
    """The rosbags message class of ``ros_type`` (e.g. to build a message)."""
    return typestore(distro).types[ros_type]
