"""The EDF server as a real process on loopback Zenoh (peer mode)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from safenav.bus.zenoh_bus import ZenohBus, ZenohBusConfig
from safenav.messages import FieldMsg, decode
from safenav.topics import Topics

pytestmark = [pytest.mark.network, pytest.mark.timeout(90)]


def test_serves_the_field_and_stops_on_sigterm(
    kit: Any, write_yaml: Callable[[str, object], Path], room_map: dict[str, object]
) -> None:
    cfg = write_yaml("edf.yaml", {"map": room_map})
    proc = kit.spawn(
        ["services.edf_server", "--config", str(cfg), "--robot", "t1", "--listen", kit.endpoint]
    )
    topics = Topics("t1")
    bus = ZenohBus.open(ZenohBusConfig(mode="peer", connect=(kit.endpoint,)))
    try:
        latched: list[bytes] = []
        bus.subscribe(topics.field, lambda _k, p: latched.append(p), history=True)
        replies: list[bytes] = []

        def answered() -> bool:
            replies.extend(bus.query(topics.field_query, timeout_s=0.5))
            return bool(replies) or proc.poll() is not None

        assert kit.wait_for(answered)
        assert proc.poll() is None
        version = decode(replies[0], FieldMsg).version
        assert kit.wait_for(lambda: bool(latched))
        assert decode(latched[0], FieldMsg).version == version
        assert kit.wait_for(lambda: bus.liveliness_get(topics.site_alive_any) != [])
        assert kit.sigterm(proc) == 0
    finally:
        bus.close()
        kit.kill_all()
