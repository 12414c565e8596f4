"""``python -m services.external_sensor``: forbidden zones from a timeline (one process).

Usage::

    python -m services.external_sensor (--config FILE | --scenario FILE) [--t0 T]
        [--republish-period S] [common bus options]

``--scenario`` takes the timeline from a scenario file's ``zones:`` list.

Exit 0 on SIGINT/SIGTERM, 2 on a configuration error (one line on stderr).
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from safenav.bus import Bus
from safenav.runtime.config import load_yaml_mapping, parse_float, parse_t0
from safenav.runtime.main import node_main
from safenav.runtime.options import CommonOptions, add_common_args
from services.external_sensor.config import ExternalSensorConfig, load_config
from services.external_sensor.node import SERVICE, ExternalSensorNode

PROG = "python -m services.external_sensor"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for launchers and docs)."""
    p = argparse.ArgumentParser(prog=PROG, description="External sensor: timed forbidden zones.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--config", help="timeline YAML (services.external_sensor)")
    src.add_argument("--scenario", help="scenario YAML: its zones: list is the timeline")
    p.add_argument(
        "--t0",
        help="time origin on the monotonic clock, s, or 'run': the run's start, told on the"
        " bus by the launcher (default: start)",
    )
    p.add_argument("--republish-period", help="re-send the active set every S seconds")
    add_common_args(p)
    return p


def _make(
    args: argparse.Namespace, opts: CommonOptions, _stop: threading.Event
) -> Callable[[Bus], ExternalSensorNode]:
    overrides: dict[str, Any] = {}
    period = parse_float(args.republish_period, "--republish-period")
    if period is not None:
        overrides["republish_period_s"] = period
    if args.scenario is not None:
        zones = load_yaml_mapping(args.scenario).get("zones") or []
        config = ExternalSensorConfig.from_dict(
            {"zones": zones, **overrides}, source=f"{args.scenario}: zones"
        )
    else:
        config = load_config(args.config, overrides)
    t0 = parse_t0(args.t0, "--t0")

    def make(bus: Bus) -> ExternalSensorNode:
        return ExternalSensorNode(bus, config, robot=opts.robot, t0_s=t0)

    return make


def main(argv: Sequence[str] | None = None) -> int:
    """Run the external sensor; returns the exit status."""
    return node_main(PROG, argv, build_parser(), SERVICE, _make)


if __name__ == "__main__":
    sys.exit(main())
