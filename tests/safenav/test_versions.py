"""Field versions that survive clock steps: safenav.versions."""

from __future__ import annotations

import time

import pytest

from safenav.clock import WALL_CLOCK_OFFSET_ENV, wall_time_ns
from safenav.errors import ConfigError
from safenav.versions import VersionGate, first_version, new_origin


def test_the_gate_orders_versions_within_an_origin_and_switches_only_when_it_is_silent() -> None:
    gate = VersionGate(origin_timeout_s=3.0)
    assert gate.accepts("a", 5, 0.0)  # nothing held yet
    gate.took("a", 5, 0.0)
    assert not gate.accepts("a", 5, 0.5)  # a re-send
    assert not gate.accepts("a", 4, 0.5)  # older, same producer
    assert gate.accepts("a", 6, 0.5)
    assert gate.accepts("b", 9, 0.5)  # another producer, higher: at once
    assert not gate.accepts("b", 2, 2.9)  # lower, while "a" is still heard (a split brain)
    gate.heard("a", 2.0)
    assert not gate.accepts("b", 2, 4.9)
    assert gate.accepts("b", 2, 5.0)  # "a" silent for 3 s: its server is gone
    assert not gate.accepts("a", 2, 100.0)  # ... but never an older field of the one held
    gate.heard("b", 4.0)  # another origin's message does not keep "a" alive
    assert gate.silent(5.0)
    with pytest.raises(ValueError, match="origin_timeout_s"):
        VersionGate(0.0)


def test_first_versions_come_from_the_monotonic_clock_and_ignore_the_wall_clock(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    now = time.monotonic()
    before = first_version(now)
    monkeypatch.setenv(WALL_CLOCK_OFFSET_ENV, "-3600")  # the wall clock stepped back 1 h
    assert abs(wall_time_ns() - (time.time_ns() - 3_600_000_000_000)) < 1_000_000_000
    assert first_version(time.monotonic()) >= before  # versions do not care
    assert first_version(0.0) == 1
    assert new_origin() != new_origin()
    monkeypatch.setenv(WALL_CLOCK_OFFSET_ENV, "soon")
    with pytest.raises(ConfigError, match=WALL_CLOCK_OFFSET_ENV):
        wall_time_ns()
