"""Every Zenoh key expression safenav uses, declared once, with who may use it.

Keys live under ``safenav/<robot>/...`` — what one robot sends and receives —
or, for what every robot of a site shares (the map, the forbidden zones, the
distance field of map ∪ zones), under ``safenav/<site>/...`` (``site`` by
default), so a fleet shares one Zenoh network and one edge: the EDF server
computes one field per map and publishes it once for every robot. Each topic
is **one declaration** in :class:`Topics`: its scope (robot or site), its key
suffix,
its message class, whether it is latched (advanced publisher with a cache,
subscribers fetch history) or a queryable, which identities publish it (or
answer the query) and which subscribe to it (or query it) — the processes'
names of :class:`safenav.roster.Roster`, where each process is declared once. From that one
table come the per-robot keys (``Topics("r1").cmd_safe`` →
``"safenav/r1/cmd_vel/safe"``, a :class:`Key` that also knows its message
class), the access policy of :mod:`safenav.security.zenoh_config`
(:func:`grants`), the documentation table below, and :meth:`Key.pack`
(a message of the wrong class for its key is refused). Nothing else in the
project writes a key as a string literal.

Adding a topic is one declaration here (plus its tests); adding a message is
its class in :mod:`safenav.messages` (it registers itself) and, to record it,
its ROS type in :mod:`safenav.ros2.channels`.

=====================  =====================================  ==================
attribute              key                                    message
=====================  =====================================  ==================
``pose_estimate``      ``safenav/<r>/pose/estimate``          ``Pose2D`` (x̂)
``pose_true``          ``safenav/<r>/pose/true``              ``TruePose`` (eval)
``cmd_ref``            ``safenav/<r>/cmd_vel/ref``            ``VelocityCommand``
``cmd_safe``           ``safenav/<r>/cmd_vel/safe``           ``VelocityCommand``
``velocity``           ``safenav/<r>/velocity/measured``      ``MeasuredVelocity``
``filter_status``      ``safenav/<r>/filter/status``          ``FilterStatus``
``filter_step``        ``safenav/<r>/filter/step``            ``FilterStep`` (replay)
``path``               ``safenav/<r>/path``                   ``Path`` (latched)
``goal``               ``safenav/<r>/goal``                   ``Goal`` (latched)
``world_status``       ``safenav/<r>/sim/status``             ``WorldStatus`` (fleet)
``announce``           ``safenav/<r>/announce``               ``Announcement`` (fleet)
``run_start``          ``safenav/<site>/run/start``           ``RunStart`` (latched)
``zones``              ``safenav/<site>/zones``               ``ZoneList`` (latched)
``field``              ``safenav/<site>/field``               ``FieldMsg`` (latched)
``field_delta``        ``safenav/<site>/field/delta``         ``FieldDeltaMsg`` (latched)
``field_query``        ``safenav/<site>/field/query``         queryable → ``FieldMsg``
``map``                ``safenav/<site>/map``                 ``MapMsg`` (latched)
``scan``               ``safenav/<r>/obstacles/scan``         ``LaserScanMsg``
``cloud``              ``safenav/<r>/obstacles/cloud``        ``PointCloudMsg``
``costmap``            ``safenav/<r>/obstacles/costmap``      ``CostmapMsg``
``occupancy_grid``     ``safenav/<r>/obstacles/occupancy``    ``OccupancyGridMsg``
``alive(service)``     ``safenav/<r>/alive/<service>``        liveliness token (onboard)
``site_alive(svc)``    ``safenav/<site>/alive/<service>``     liveliness token (edge)
``alive_any``          ``safenav/<r>/alive/*``                liveliness wildcard
``all``                ``safenav/<r>/**``                     everything (recorder)
``site_all``           ``safenav/<site>/**``                  the site's everything
=====================  =====================================  ==================
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Final, Generic, Literal, TypeVar, overload

from safenav.errors import ConfigError, MessageError
from safenav.messages import (
    Announcement,
    CostmapMsg,
    FieldDeltaMsg,
    FieldMsg,
    FilterStatus,
    FilterStep,
    Goal,
    LaserScanMsg,
    MapMsg,
    MeasuredVelocity,
    Message,
    OccupancyGridMsg,
    Path,
    PointCloudMsg,
    Pose2D,
    RunStart,
    TruePose,
    VelocityCommand,
    WorldStatus,
    ZoneList,
    encode,
)
from safenav.roster import ONBOARD_SERVICES, SITE_SERVICES

PREFIX: Final = "safenav"
#: Robot namespace used when none is given (``--robot``).
DEFAULT_ROBOT: Final = "r1"
#: The site's namespace: what every robot of the site shares (map, zones, field).
DEFAULT_SITE: Final = "site"


def identity(service: str, robot: str = DEFAULT_ROBOT) -> str:
    """The identity (certificate common name) of ``service`` on ``robot``: an onboard node's
    carries its robot's name (``safety_filter.r3``) and may use only that robot's keys; the
    default robot's keep the plain service names (``safety_filter``), and the edge services,
    the launcher and the recorder are one identity for the whole site."""
    if service not in ONBOARD_SERVICES or robot == DEFAULT_ROBOT:
        return service
    return f"{service}.{robot}"


#: A robot or service name: one key chunk without any Zenoh special character.
NAME_RE: Final = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")

#: Every robot's everything (for recorders and debugging tools).
ALL: Final = f"{PREFIX}/**"
#: Every liveliness token of every robot.
ALIVE_ALL: Final = f"{PREFIX}/*/alive/*"

M = TypeVar("M", bound=Message)


def validate_name(name: str, *, what: str = "robot") -> str:
    """Return ``name`` if it is a valid single key chunk, else raise ConfigError.

    Allowed: letters, digits, ``_ . -`` (not first), 1–64 characters. This
    excludes every Zenoh special character (``/ * $ # ? @``) and whitespace.
    """
    if not isinstance(name, str) or NAME_RE.fullmatch(name) is None:
        raise ConfigError(
            "must be 1-64 characters of [A-Za-z0-9_.-] starting with a letter or digit",
            field=what,
            value=name,
            has_value=True,
        )
    return name


class Key(str, Generic[M]):
    """A concrete key expression (a ``str``) that knows its topic and message class."""

    message: type[M]
    topic: str
    latched: bool

    def __new__(cls, value: str, message: type[M], topic: str, latched: bool) -> Key[M]:
        key = super().__new__(cls, value)
        key.message, key.topic, key.latched = message, topic, latched
        return key

    def pack(self, msg: M) -> bytes:
        """``msg`` encoded for this key; MessageError if it is not of the topic's class."""
        if not isinstance(msg, self.message):
            raise MessageError(
                f"{type(msg).__name__} on {self!s}, which carries {self.message.__name__}"
            )
        return encode(msg)


@dataclass(frozen=True)
class Topic(Generic[M]):
    """One topic's declaration (see the module docstring); a descriptor of :class:`Topics`.

    ``publishers`` publish it (for a queryable: answer it); ``subscribers``
    subscribe to it (for a queryable: query it). Identities are the services'
    names (their certificates' common names); ``launcher`` is ``safenav up``'s
    monitor.
    """

    suffix: str
    message: type[M]
    publishers: tuple[str, ...]
    subscribers: tuple[str, ...]
    kind: Literal["topic", "latched", "queryable"] = "topic"
    scope: Literal["robot", "site"] = "robot"
    #: Whose copies a subscriber reads: its own robot's (``own``), or every robot's of the
    #: site (``fleet``: ``safenav/*/<suffix>``, e.g. the robots' announcements). A
    #: publisher always puts its own robot's only.
    readers: Literal["own", "fleet"] = "own"
    name: str = ""

    def __set_name__(self, owner: type, name: str) -> None:
        object.__setattr__(self, "name", name)

    @overload
    def __get__(self, obj: None, owner: type | None = None) -> Topic[M]: ...
    @overload
    def __get__(self, obj: Topics, owner: type | None = None) -> Key[M]: ...
    def __get__(self, obj: Topics | None, owner: type | None = None) -> Topic[M] | Key[M]:
        if obj is None:
            return self
        base = obj.base if self.scope == "robot" else obj.site_base
        key = Key(f"{base}/{self.suffix}", self.message, self.name, self.latched)
        obj.__dict__[self.name] = key  # cached: later lookups skip the descriptor
        return key

    @property
    def latched(self) -> bool:
        return self.kind == "latched"


class Topics:
    """All key expressions of one robot namespace, e.g. ``Topics(robot="r1")``."""

    pose_estimate = Topic(
        "pose/estimate", Pose2D, ("sim",), ("planner", "path_follower", "safety_filter")
    )
    pose_true = Topic("pose/true", TruePose, ("sim",), ("launcher",))
    cmd_ref = Topic("cmd_vel/ref", VelocityCommand, ("path_follower",), ("safety_filter",))
    cmd_safe = Topic("cmd_vel/safe", VelocityCommand, ("safety_filter",), ("sim", "launcher"))
    velocity = Topic("velocity/measured", MeasuredVelocity, ("sim",), ("safety_filter",))
    filter_status = Topic("filter/status", FilterStatus, ("safety_filter",), ("launcher",))
    #: Each step's exact inputs, for replaying a recording (recorded and seen live only).
    filter_step = Topic("filter/step", FilterStep, ("safety_filter",), ())
    path = Topic("path", Path, ("planner",), ("path_follower", "launcher"), "latched")
    goal = Topic("goal", Goal, ("launcher",), ("planner",), "latched")
    world_status = Topic("sim/status", WorldStatus, ("sim",), ("launcher", "sim"), readers="fleet")
    announce = Topic(
        "announce", Announcement, ("safety_filter",), ("safety_filter", "launcher"),
        readers="fleet",
    )  # fmt: skip
    run_start = Topic(
        "run/start",
        RunStart,
        ("launcher",),
        ("edf_server", "planner", "external_sensor", "safety_filter", "path_follower", "sim"),
        "latched",
        "site",
    )
    zones = Topic(
        "zones",
        ZoneList,
        ("external_sensor",),
        ("edf_server", "planner", "launcher"),
        "latched",
        "site",
    )
    field = Topic(
        "field", FieldMsg, ("edf_server",), ("safety_filter", "launcher"), "latched", "site"
    )
    field_delta = Topic(
        "field/delta",
        FieldDeltaMsg,
        ("edf_server",),
        ("safety_filter", "launcher"),
        "latched",
        "site",
    )
    field_query = Topic(
        "field/query",
        FieldMsg,
        ("edf_server",),
        ("safety_filter", "launcher"),
        "queryable",
        "site",
    )
    map = Topic("map", MapMsg, ("launcher",), ("planner",), "latched", "site")
    # The robot's own obstacle sources, robot frame (safenav.sources): the simulator's lidar,
    # or the ROS 2 adapter (no identity: not in the access policy) from the robot's topics.
    scan = Topic("obstacles/scan", LaserScanMsg, ("sim",), ("safety_filter",))
    cloud = Topic("obstacles/cloud", PointCloudMsg, (), ("safety_filter",))
    costmap = Topic("obstacles/costmap", CostmapMsg, (), ("safety_filter",))
    occupancy_grid = Topic("obstacles/occupancy", OccupancyGridMsg, (), ("safety_filter",))

    def __init__(self, robot: str = DEFAULT_ROBOT, *, site: str = DEFAULT_SITE) -> None:
        self.robot = validate_name(robot, what="robot")
        self.site = validate_name(site, what="site")
        if robot == site:
            raise ConfigError(
                f"a robot cannot be named as its site ({site!r})", field="robot", value=robot
            )
        self.base = f"{PREFIX}/{robot}"
        self.site_base = f"{PREFIX}/{site}"
        #: Every liveliness token of the site's (edge) services.
        self.site_alive_any = f"{self.site_base}/alive/*"
        #: Every liveliness token of this robot.
        self.alive_any = f"{self.base}/alive/*"
        #: Everything of this robot (the recorder's read-only view, with ``site_all``).
        self.all = f"{self.base}/**"
        #: Everything of the site (map, zones, field, the edge services' tokens).
        self.site_all = f"{self.site_base}/**"

    def __repr__(self) -> str:
        return f"Topics(robot={self.robot!r}, site={self.site!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Topics) and (other.robot, other.site) == (self.robot, self.site)

    def __hash__(self) -> int:
        return hash(("Topics", self.robot, self.site))

    def alive(self, service: str) -> str:
        """Liveliness key of ``service`` (e.g. ``"safety_filter"``) on this robot."""
        return f"{self.base}/alive/{validate_name(service, what='service')}"

    def site_alive(self, service: str) -> str:
        """Liveliness key of an edge ``service`` of the site (e.g. ``"edf_server"``)."""
        return f"{self.site_base}/alive/{validate_name(service, what='service')}"

    def token(self, service: str) -> str:
        """The liveliness key ``service`` declares: the site's for an edge service
        (:data:`SITE_SERVICES`), else this robot's."""
        return self.site_alive(service) if service in SITE_SERVICES else self.alive(service)

    def of_robot(self, robot: str) -> Topics:
        """The keys of another robot of the same site."""
        return Topics(robot, site=self.site)

    def robot_of(self, key: str) -> str | None:
        """The robot a robot-scoped key belongs to (``safenav/<r>/…``), or None."""
        parts = key.split("/")
        if len(parts) < 3 or parts[0] != PREFIX or parts[1] == self.site:
            return None
        return parts[1] if NAME_RE.fullmatch(parts[1]) else None

    def readable(self, topic: Topic[Any]) -> str:
        """What a subscriber of ``topic`` on this robot subscribes to: its own key, or every
        robot's (``safenav/*/<suffix>``) for a ``fleet`` topic."""
        if topic.readers == "fleet":
            return self.every_robot(topic)
        return str(topic.__get__(self))

    def every_robot(self, topic: Topic[Any]) -> str:
        """The key expression of ``topic`` on every robot: ``safenav/*/<suffix>``."""
        if topic.scope != "robot":
            raise ValueError(f"{topic.name} is a site topic")
        return f"{PREFIX}/*/{topic.suffix}"

    @staticmethod
    def service_of(alive_key: str) -> str:
        """The service name of a liveliness key (its last chunk)."""
        return alive_key.rsplit("/", 1)[-1]

    @classmethod
    def declared(cls) -> Iterator[Topic[Any]]:
        """Every declared topic, in declaration order."""
        for v in vars(cls).values():
            if isinstance(v, Topic):
                yield v

    @classmethod
    def carrying(cls, message: type[Message]) -> Topic[Any]:
        """The one topic that carries ``message`` (KeyError: none, or more than one)."""
        found = [t for t in cls.declared() if t.message is message and t.kind != "queryable"]
        if len(found) != 1:
            raise KeyError(f"{message.__name__} is carried by {len(found)} topics")
        return found[0]

    @classmethod
    def topic_of(cls, key: str) -> Topic[Any] | None:
        """The declared topic of a concrete key ``safenav/<robot or site>/<suffix>``, or None
        (suffixes are unique across scopes: the namespace need not be known)."""
        parts = key.split("/", 2)
        if len(parts) < 3 or parts[0] != PREFIX:
            return None
        return _BY_SUFFIX.get(parts[2])


#: Every declared topic by key suffix (:meth:`Topics.topic_of`).
_BY_SUFFIX: Final[dict[str, Topic[Any]]] = {t.suffix: t for t in Topics.declared()}

#: What each identity does, derived from the table: attribute names of :class:`Topics`
#: by ``publishes``, ``latched_publishes``, ``queryables``, ``subscribes``,
#: ``latched_subscribes`` and ``queries``.
Grants = Mapping[str, Mapping[str, tuple[str, ...]]]


def grants() -> dict[str, dict[str, tuple[str, ...]]]:
    """Per identity, which topics it publishes, subscribes to, answers or queries."""
    out: dict[str, dict[str, list[str]]] = {}
    pub = {"topic": "publishes", "latched": "latched_publishes", "queryable": "queryables"}
    sub = {"topic": "subscribes", "latched": "latched_subscribes", "queryable": "queries"}
    for t in Topics.declared():
        for who in t.publishers:
            out.setdefault(who, {}).setdefault(pub[t.kind], []).append(t.name)
        for who in t.subscribers:
            out.setdefault(who, {}).setdefault(sub[t.kind], []).append(t.name)
    return {who: {k: tuple(v) for k, v in g.items()} for who, g in out.items()}
