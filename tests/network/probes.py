"""Probes of the network tests: clients of a running stack's router that record what they hear."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from app.stack import Stack
from safenav.bus.zenoh_bus import ZenohBus, ZenohBusConfig
from safenav.field import DistanceField
from safenav.messages import FieldDeltaMsg, FieldMsg, decode


@dataclass(frozen=True)
class HeardField:
    """One field version as the probe first heard it: whole or as a zone delta."""

    version: int
    kind: str  # "whole" (FieldMsg on field) or "delta" (FieldDeltaMsg on field/delta)
    field: DistanceField | None  # the content (None: a delta heard before any whole field)
    arrived_s: float  # time.monotonic() of the first arrival


class FieldProbe:
    """Every field version the site's EDF server publishes, from the messages themselves.

    A client of the stack's router subscribes (with history: the latched ones too) to
    ``field`` and ``field/delta``: the two topics a filter takes a version from. A
    delta's content is the delta applied on a whole field heard before (any whole field
    of the map: the delta replaces every zone part). Each version is kept once, and a
    version heard again with other content is recorded in :attr:`conflicts` (a version
    must name one content). Use as a context manager.
    """

    def __init__(self, stack: Stack) -> None:
        self.versions: dict[int, HeardField] = {}
        self.conflicts: list[tuple[int, str]] = []
        self._raw: dict[tuple[int, str], bytes] = {}
        self._whole: DistanceField | None = None
        self._lock = threading.Lock()
        self._bus = ZenohBus.open(ZenohBusConfig(mode="client", connect=(stack.endpoint,)))
        self._bus.subscribe(stack.topics.field, self._on_field, history=True)
        self._bus.subscribe(stack.topics.field_delta, self._on_delta, history=True)

    def __enter__(self) -> FieldProbe:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._bus.close()

    def _heard(self, version: int, kind: str, raw: bytes) -> None:
        """Record ``raw`` (a whole field's or a delta's data) as ``version``."""
        with self._lock:
            seen = self._raw.get((version, kind))
            if seen is not None:  # a re-send: the same bytes, or a conflict
                if seen != raw:
                    self.conflicts.append((version, kind))
                return
            self._raw[(version, kind)] = raw
            if kind == "whole":
                self._whole = DistanceField.from_bytes(raw)
            field = self._content(kind, raw)
            first = self.versions.get(version)
            if first is None:
                self.versions[version] = HeardField(version, kind, field, time.monotonic())
            elif first.field is None:
                self.versions[version] = HeardField(version, first.kind, field, first.arrived_s)
            elif field is not None and field.checksum != first.field.checksum:
                self.conflicts.append((version, kind))
            if kind == "whole":  # deltas heard before the first whole field get their content
                for v, h in list(self.versions.items()):
                    if h.field is None:
                        content = self._content("delta", self._raw[(v, "delta")])
                        self.versions[v] = HeardField(v, h.kind, content, h.arrived_s)

    def _content(self, kind: str, raw: bytes) -> DistanceField | None:
        if kind == "whole":
            return self._whole
        return None if self._whole is None else self._whole.with_zone_delta(raw)

    def _on_field(self, _key: str, payload: bytes) -> None:
        msg = decode(payload, FieldMsg)
        self._heard(msg.version, "whole", msg.data)

    def _on_delta(self, _key: str, payload: bytes) -> None:
        msg = decode(payload, FieldDeltaMsg)
        self._heard(msg.version, "delta", msg.data)

    def heard(self) -> dict[int, HeardField]:
        """A copy of the versions heard so far."""
        with self._lock:
            return dict(self.versions)

    def newest(self) -> int:
        """The highest version heard (0 before any)."""
        with self._lock:
            return max(self.versions, default=0)

    def where(self, test: Callable[[DistanceField], bool]) -> set[int]:
        """The versions whose content passes ``test`` (a delta with no content yet: no)."""
        with self._lock:
            return {v for v, h in self.versions.items() if h.field is not None and test(h.field)}
