"""The project's own exceptions.

Errors a user can fix (a bad file, a bad config value) raise a subclass of
:class:`SafenavError` whose message names *what* and *where*: the file, the
field and the offending value. The CLI turns them into one line and a
non-zero exit. The hot path (filter, field query) never raises; it returns a
status instead.
"""

from __future__ import annotations

from pathlib import Path


class SafenavError(Exception):
    """Base class of every error safenav raises on purpose."""


class ConfigError(SafenavError):
    """A configuration or scenario value is invalid.

    The message reads ``<source>: <field>: <problem> (got <value>)``.
    """

    def __init__(
        self,
        problem: str,
        *,
        source: str | Path | None = None,
        field: str | None = None,
        value: object = None,
        has_value: bool = False,
    ) -> None:
        self.source = str(source) if source is not None else None
        self.field = field
        self.value = value
        self.problem = problem
        parts = [p for p in (self.source, field) if p]
        msg = ": ".join([*parts, problem])
        if has_value or value is not None:
            msg += f" (got {value!r})"
        super().__init__(msg)


class MapError(SafenavError):
    """A map file (ROS map_server YAML + PGM) cannot be read or is invalid."""


class FieldFormatError(SafenavError):
    """Serialized distance-field bytes are malformed, of a wrong version, or corrupt."""


class FieldReachError(SafenavError):
    """A distance field built for a smaller reach than its receiver reads (a zone part kept
    only within a distance the filter's constraints can exceed): refused, not used."""


class MessageError(SafenavError):
    """A wire message failed validation on decode."""


class TrajectoryError(SafenavError):
    """A trajectory file cannot be read or is unusable."""


class RuleError(ValueError):
    """A cross-field rule of a config model failed (raised inside a pydantic validator).

    ``field`` is the dotted field the rule is about, relative to the model that
    raised it; the pydantic-to-ConfigError conversion appends it to the model's
    location, so the ConfigError names e.g. ``filter.v_max_mps``.
    """

    def __init__(self, field: str, problem: str, value: object = None) -> None:
        self.field = field
        self.problem = problem
        self.value = value
        super().__init__(f"{field}: {problem}")
