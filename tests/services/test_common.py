"""Shared service plumbing: the common CLI options."""

from __future__ import annotations

import argparse

import pytest

from safenav.errors import ConfigError
from safenav.runtime.config import parse_point
from safenav.runtime.options import CommonOptions, add_common_args, common_options


def _parse(argv: list[str], environ: dict[str, str] | None = None) -> CommonOptions:
    p = argparse.ArgumentParser()
    add_common_args(p)
    return common_options(p.parse_args(argv), environ or {})


def test_defaults_and_repeatable_endpoints() -> None:
    opts = _parse(["--connect", "tcp/127.0.0.1:1", "--connect", "tcp/127.0.0.1:2"])
    assert opts.robot == "r1"
    assert opts.mode == "peer"
    assert opts.connect == ("tcp/127.0.0.1:1", "tcp/127.0.0.1:2")


def test_faults_from_the_environment_come_before_the_cli_ones() -> None:
    env = {"SAFENAV_FAULTS": '[{"key_expr": "safenav/**", "drop_p": 0.1}]'}
    opts = _parse(["--fault", "safenav/*/path:delay=0.2", "--fault-seed", "7"], env)
    rules = opts.faults.rules
    assert [r.drop_p for r in rules] == [0.1, 0.0]
    assert rules[1].delay_s == 0.2
    assert opts.fault_seed == 7


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["--robot", "a/b"], "--robot"),
        (["--mode", "router"], "--mode"),
        (["--listen", "127.0.0.1:7447"], "--connect/--listen"),
        (["--fault-seed", "x"], "--fault-seed"),
        (["--log-level", "loud"], "--log-level"),
    ],
)
def test_bad_options_name_the_option(argv: list[str], option: str) -> None:
    with pytest.raises(ConfigError, match=option):
        _parse(argv)


def test_points_are_x_comma_y() -> None:
    assert parse_point("1.5,-2", "--goal") == (1.5, -2.0)
    with pytest.raises(ConfigError, match="--goal"):
        parse_point("1.5", "--goal")
    with pytest.raises(ConfigError, match="--goal"):
        parse_point("1,nan", "--goal")


def test_fault_t0_aligns_partition_windows_with_a_shared_epoch() -> None:
    from safenav.bus import FaultyBus, MemoryNetwork
    from safenav.bus import wrap as wrap_bus

    opts = _parse(["--fault", "safenav/**:partition=10-15", "--fault-t0", "100.0"])
    assert opts.fault_t0_s == 100.0
    net = MemoryNetwork()
    net.clock.run_until(104.0)  # the process starts 4 s after the stack's t0
    bus = wrap_bus(net.bus("planner"), opts.faults, opts.fault_seed, t0_s=opts.fault_t0_s)
    assert isinstance(bus, FaultyBus)
    got: list[float] = []
    net.bus("probe").subscribe("safenav/r1/path", lambda _k, _p: got.append(net.clock.now()))
    for t in (109.5, 110.5, 114.5, 115.5):  # stack times 9.5, 10.5, 14.5, 15.5 s
        net.clock.run_until(t)
        bus.publish("safenav/r1/path", b"x")
    net.clock.run_until(120.0)
    assert got == [109.5, 115.5]  # cut in [t0 + 10, t0 + 15), not from the process's start


def test_fault_t0_must_be_a_number() -> None:
    with pytest.raises(ConfigError, match="--fault-t0"):
        _parse(["--fault-t0", "soon"])
