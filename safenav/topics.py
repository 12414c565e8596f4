"""Every Zenoh key expression safenav uses, defined once.

Keys live under ``safenav/<robot>/...`` so several robots can share one Zenoh
network. Nothing else in the project writes a key as a string literal: it asks
a :class:`Topics` instance (per robot) or uses the module-level wildcards.

=====================  =====================================  ==================
attribute              key                                    message
=====================  =====================================  ==================
``pose_estimate``      ``safenav/<r>/pose/estimate``          ``Pose2D`` (x̂)
``pose_true``          ``safenav/<r>/pose/true``              ``TruePose`` (eval)
``cmd_ref``            ``safenav/<r>/cmd_vel/ref``            ``VelocityCommand``
``cmd_safe``           ``safenav/<r>/cmd_vel/safe``           ``VelocityCommand``
``velocity``           ``safenav/<r>/velocity/measured``      ``MeasuredVelocity``
``filter_status``      ``safenav/<r>/filter/status``          ``FilterStatus``
``path``               ``safenav/<r>/path``                   ``Path``
``goal``               ``safenav/<r>/goal``                   ``Goal``
``zones``              ``safenav/<r>/zones``                  ``ZoneList``
``field``              ``safenav/<r>/field``                  ``FieldMsg``
``field_query``        ``safenav/<r>/field/query``            queryable → ``FieldMsg``
``map``                ``safenav/<r>/map``                    ``MapMsg``
``world_status``       ``safenav/<r>/sim/status``             ``WorldStatus``
``alive(service)``     ``safenav/<r>/alive/<service>``        liveliness token
``alive_any``          ``safenav/<r>/alive/*``                liveliness wildcard
=====================  =====================================  ==================
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from typing import Final

from safenav.errors import ConfigError

PREFIX: Final = "safenav"
#: Robot namespace used when none is given (``--robot``).
DEFAULT_ROBOT: Final = "r1"

#: A robot or service name: one key chunk without any Zenoh special character.
NAME_RE: Final = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")

#: Every robot's everything (for recorders and debugging tools).
ALL: Final = f"{PREFIX}/**"
#: Every liveliness token of every robot.
ALIVE_ALL: Final = f"{PREFIX}/*/alive/*"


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


@dataclass(frozen=True)
class Topics:
    """All key expressions of one robot namespace, e.g. ``Topics(robot="r1")``."""

    robot: str
    pose_estimate: str = dataclasses.field(init=False)
    pose_true: str = dataclasses.field(init=False)
    cmd_ref: str = dataclasses.field(init=False)
    cmd_safe: str = dataclasses.field(init=False)
    velocity: str = dataclasses.field(init=False)
    filter_status: str = dataclasses.field(init=False)
    path: str = dataclasses.field(init=False)
    goal: str = dataclasses.field(init=False)
    zones: str = dataclasses.field(init=False)
    field: str = dataclasses.field(init=False)
    field_query: str = dataclasses.field(init=False)
    map: str = dataclasses.field(init=False)
    world_status: str = dataclasses.field(init=False)
    alive_any: str = dataclasses.field(init=False)
    all: str = dataclasses.field(init=False)

    def __post_init__(self) -> None:
        validate_name(self.robot, what="robot")
        base = f"{PREFIX}/{self.robot}"
        keys = {
            "pose_estimate": f"{base}/pose/estimate",
            "pose_true": f"{base}/pose/true",
            "cmd_ref": f"{base}/cmd_vel/ref",
            "cmd_safe": f"{base}/cmd_vel/safe",
            "velocity": f"{base}/velocity/measured",
            "filter_status": f"{base}/filter/status",
            "path": f"{base}/path",
            "goal": f"{base}/goal",
            "zones": f"{base}/zones",
            "field": f"{base}/field",
            "field_query": f"{base}/field/query",
            "map": f"{base}/map",
            "world_status": f"{base}/sim/status",
            "alive_any": f"{base}/alive/*",
            "all": f"{base}/**",
        }
        for name, key in keys.items():
            object.__setattr__(self, name, key)

    def alive(self, service: str) -> str:
        """Liveliness key of ``service`` (e.g. ``"safety_filter"``) on this robot."""
        return f"{PREFIX}/{self.robot}/alive/{validate_name(service, what='service')}"

    @staticmethod
    def service_of(alive_key: str) -> str:
        """The service name of a liveliness key (its last chunk)."""
        return alive_key.rsplit("/", 1)[-1]
