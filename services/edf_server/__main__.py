"""``python -m services.edf_server``: the distance-field server (one process).

Usage::

    python -m services.edf_server (--config FILE | --scenario FILE | --map MAP.yaml)
        [--resolution M] [--republish-period S] [--zone-wait S] [--t0 T]
        [common bus options]

The first field is published once the external sensor's zone list arrived,
or ``--zone-wait`` seconds after start (default: the config's ``zone_wait_s``) without one.

Common options: see :mod:`safenav.runtime.options`. Exit 0 on SIGINT/SIGTERM,
2 on a configuration error (one line on stderr).
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from safenav.bus import Bus
from safenav.runtime.config import parse_float
from safenav.runtime.main import node_main
from safenav.runtime.options import CommonOptions, add_common_args
from services.edf_server.config import EdfServerConfig, load_config
from services.edf_server.node import SERVICE, EdfServerNode
from services.static_map import load_static_map

PROG = "python -m services.edf_server"


def _default(name: str) -> str:
    """A config default, as the help names it (declared once, in EdfServerConfig)."""
    return f"{EdfServerConfig.model_fields[name].default:g}"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for launchers and docs)."""
    p = argparse.ArgumentParser(prog=PROG, description="Distance-field server (map ∪ zones).")
    src = p.add_argument_group("map (exactly one)")
    src.add_argument("--config", help="service config YAML (see services.edf_server.config)")
    src.add_argument("--scenario", help="scenario YAML; its map section is used")
    src.add_argument("--map", dest="map_yaml", help="ROS map_server YAML (+ PGM)")
    p.add_argument("--resolution", help="field cell edge for polygon maps, m (overrides config)")
    p.add_argument(
        "--republish-period",
        help=f"re-send the current field every S seconds (default {_default('republish_period_s')};"
        " 0: only on change)",
    )
    p.add_argument(
        "--zone-wait",
        help=f"wait up to S seconds for the zone list before the first field (default "
        f"{_default('zone_wait_s')}; 0: none)",
    )
    p.add_argument("--t0", help="zone time origin on the monotonic clock, s (default: start)")
    add_common_args(p)
    return p


def _make(
    args: argparse.Namespace, opts: CommonOptions, _stop: threading.Event
) -> Callable[[Bus], EdfServerNode]:
    overrides: dict[str, Any] = {}
    if args.republish_period is not None:
        period = parse_float(args.republish_period, "--republish-period")
        overrides["republish_period_s"] = period if period else None
    if args.zone_wait is not None:
        overrides["zone_wait_s"] = parse_float(args.zone_wait, "--zone-wait")
    config = load_config(config=args.config, scenario=args.scenario, map_yaml=args.map_yaml)
    if args.resolution is not None:
        res = parse_float(args.resolution, "--resolution")
        spec = config.map.model_copy(update={"resolution_m": res})
        overrides["map"] = spec.model_dump()
    if overrides:
        config = type(config).from_dict({**config.model_dump(), **overrides}, source="command line")
    t0 = parse_float(args.t0, "--t0")
    static_map = load_static_map(config.map)  # map errors before the bus opens

    def make(bus: Bus) -> EdfServerNode:
        return EdfServerNode(
            bus,
            config,
            robot=opts.robot,
            t0_s=t0,
            static_map=static_map,
        )

    return make


def main(argv: Sequence[str] | None = None) -> int:
    """Run the EDF server; returns the exit status."""
    return node_main(PROG, argv, build_parser(), SERVICE, _make)


if __name__ == "__main__":
    sys.exit(main())
