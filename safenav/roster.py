"""Every process of the stack, declared once: where it runs, what runs it, who it is.

Each entry of :class:`Roster` is **one declaration** (a :class:`Service`) as
each topic is one in :class:`safenav.topics.Topics`:

- its **name** (the attribute): the service's name, its process's name, its
  liveliness token's last chunk and its identity (certificate common name);
- its **side**: ``edge`` (offloaded, beside the router: one for the site) or
  ``onboard`` (on the robot: one per robot of a fleet, whose identity carries
  the robot's name, ``safety_filter.r2``; :func:`safenav.topics.identity`);
- its **kind**: a ``service`` (a bus node with a liveliness token), an
  ``observer`` (watches robots without serving them: the launcher's monitor,
  the recorder; one identity for the site, granted each robot's keys) or the
  ``router``;
- its **module** (``python -m <module>``; empty: no process of its own — the
  launcher's monitor runs inside ``safenav up``);
- its **args**: its own part of the command line, after the bus options, as
  templates (:meth:`Service.command`: ``{scenario}``, ``{t0}``, ``{record}``,
  ``{mcap}``, ``{live}``) — the one place the launcher (``app.stack``) gets them from, and
  what the compose files must pass (a test reads them);
- whether it has an **identity** (a certificate of the development CA and a
  subject of the access policy under ``--secure``);
- **launch**: whether ``safenav up`` starts it ``always``, with ``--record``
  only, with ``--live`` only, or ``never`` (started by hand);
- **compose**: whether ``docker-compose*.yml`` run it (a test checks the files'
  services and certificates against this table).

Derived from the table: :data:`SITE_SERVICES`, :data:`ONBOARD_SERVICES`,
:data:`IDENTITIES` (:mod:`safenav.security.certs` makes one certificate each),
the launcher's processes and their command lines (:func:`launched`,
:meth:`Service.command`), and each node's ``SERVICE`` (``Roster.planner.name``).
``tests/test_roster.py`` checks what cannot import this module: every declared
service has its folder, and the compose files run what the table says.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Final, Literal

from safenav.errors import ConfigError

Side = Literal["edge", "onboard"]
Kind = Literal["service", "observer", "router"]
Launch = Literal["always", "record", "live", "never"]
#: The placeholders a command-line template may use (see :meth:`Service.command`).
PLACEHOLDERS: Final = frozenset({"scenario", "t0", "record", "mcap", "live"})


@dataclass(frozen=True)
class Service:
    """One process of the stack (see the module docstring); a descriptor of :class:`Roster`."""

    side: Side
    module: str
    args: tuple[str, ...] = ()
    kind: Kind = "service"
    identity: bool = True
    launch: Launch = "always"
    compose: bool = False
    name: str = ""

    def __set_name__(self, owner: type, name: str) -> None:
        object.__setattr__(self, "name", name)

    @property
    def per_robot(self) -> bool:
        """One per robot of a fleet (onboard), else one for the site."""
        return self.side == "onboard"

    def command(self, values: Mapping[str, str]) -> list[str]:
        """Its own command-line arguments with the placeholders filled from ``values``
        (e.g. ``{"scenario": "run/scenario.yaml", "t0": "12.5"}``)."""
        try:
            return [a.format_map(values) for a in self.args]
        except KeyError as exc:
            raise ConfigError(
                f"no value for {{{exc.args[0]}}}", field=f"{self.name}.args"
            ) from None


class Roster:
    """The processes of the stack, in start order (see the module docstring)."""

    router = Service("edge", "safenav.router", kind="router", compose=True)
    edf_server = Service("edge", "services.edf_server", ("--scenario", "{scenario}"), compose=True)
    planner = Service("edge", "services.planner", ("--scenario", "{scenario}"), compose=True)
    external_sensor = Service(
        "edge", "services.external_sensor", ("--scenario", "{scenario}", "--t0", "{t0}"),
        compose=True,
    )  # fmt: skip
    safety_filter = Service(
        "onboard", "robot.safety_filter", ("--scenario", "{scenario}"), compose=True
    )
    path_follower = Service(
        "onboard", "robot.path_follower", ("--scenario", "{scenario}"), compose=True
    )
    sim = Service(
        "onboard", "sim",
        ("--scenario", "{scenario}", "--record", "{record}", "--t0", "{t0}", "--exit-on-done"),
        compose=True,
    )  # fmt: skip
    #: Nav2's bridge: replaces the world (and the follower) on a real robot; not in the
    #: access policy (it would have to publish what they do), so it has no identity.
    ros2_adapter = Service("onboard", "services.ros2_adapter", identity=False, launch="never")
    recorder = Service(
        "edge", "services.recorder", ("--out", "{mcap}"), kind="observer", launch="record"
    )
    #: The Foxglove live view (``safenav up --live``, ``safenav view``): read-only, it takes
    #: the recorder's identity under ``--secure`` (no certificate of its own).
    live = Service(
        "edge", "services.live", ("--live", "{live}"), kind="observer", identity=False,
        launch="live",
    )  # fmt: skip
    #: ``safenav up``'s own monitor: it publishes the goal and the map and listens.
    launcher = Service("edge", "", kind="observer", launch="never")

    @classmethod
    def declared(cls) -> Iterator[Service]:
        """Every declared process, in declaration (start) order."""
        for v in vars(cls).values():
            if isinstance(v, Service):
                yield v

    @classmethod
    def get(cls, name: str) -> Service:
        """The declaration of ``name``; KeyError if there is none."""
        v = vars(cls).get(name)
        if not isinstance(v, Service):
            raise KeyError(name)
        return v


def launched(side: Side) -> dict[str, Service]:
    """The services ``safenav up`` always starts on ``side``, by name, in start order."""
    return {
        s.name: s
        for s in Roster.declared()
        if s.side == side and s.kind == "service" and s.launch == "always"
    }


#: The edge services: one per site, serving every robot; their liveliness tokens live in
#: the site's namespace (``Topics.site_alive``), their grants cover every robot's keys.
SITE_SERVICES: Final = tuple(
    s.name for s in Roster.declared() if s.side == "edge" and s.kind == "service"
)
#: The onboard nodes with an identity: one of each per robot, each with an identity of its
#: robot's (:func:`safenav.topics.identity`), granted only that robot's keys.
ONBOARD_SERVICES: Final = tuple(s.name for s in Roster.declared() if s.per_robot and s.identity)
#: Every identity of the stack (one certificate each): the router, the services that
#: have one, the launcher and the recorder.
IDENTITIES: Final = tuple(s.name for s in Roster.declared() if s.identity)
