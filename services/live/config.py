"""The live view's configuration (frozen, validated at start).

``--live HOST:PORT`` is where the Foxglove WebSocket server listens (default
``127.0.0.1:8765``: this host only; ``0.0.0.0:8765`` serves every interface).
``backlog`` bounds what the server buffers per client: past it the oldest
data message for that client is dropped (a slow client loses frames, nothing
waits for it). ``max_keys`` bounds the hand-off from the bus to the server's
worker (:class:`services.live.core.Handoff`); ``max_hz`` thins a channel faster
than a display needs (a 50 Hz pose to 30 Hz). ``robots``: the robots to
watch (their namespaces and the site's); none: every robot there is.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from safenav.errors import ConfigError
from safenav.runtime.config import model_from_dict
from safenav.topics import validate_name
from services.live import DEFAULT_ADDRESS


def parse_address(text: str, *, what: str = "--live") -> tuple[str, int]:
    """``HOST:PORT`` → ``(host, port)`` with 1 ≤ port ≤ 65535; ConfigError naming ``what``."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65_535:
        raise ConfigError("must be HOST:PORT with a port in 1..65535", field=what, value=text)
    return host.strip("[]"), int(port)


_HOST, _PORT = parse_address(DEFAULT_ADDRESS)


class LiveConfig(BaseModel):
    """Validated live-view settings."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    host: Annotated[str, Field(min_length=1, max_length=255)] = _HOST
    #: 0: any free port (the server says which).
    port: Annotated[int, Field(ge=0, le=65_535)] = _PORT
    #: Messages buffered per client before its oldest data message is dropped.
    backlog: Annotated[int, Field(ge=8, le=65_536)] = 256
    #: Keys whose newest sample may wait for the worker at once.
    max_keys: Annotated[int, Field(ge=16, le=1_000_000)] = 4096
    #: Most messages a second served on one channel (a faster stream is thinned: a display
    #: shows no more, the recording keeps every one); 0: no limit. Latched channels: all.
    max_hz: Annotated[float, Field(ge=0.0, le=10_000.0, allow_inf_nan=False)] = 30.0
    robots: tuple[str, ...] = ()

    @classmethod
    def from_dict(cls, data: Any, *, source: str | Path | None = None) -> LiveConfig:
        """Validate a mapping; ConfigError names the bad field."""
        cfg = model_from_dict(cls, data, source=source)
        for r in cfg.robots:
            validate_name(r, what="robots")
        return cfg

    @property
    def url(self) -> str:
        """The address a Foxglove client opens."""
        return f"ws://{self.host}:{self.port}"
