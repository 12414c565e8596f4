"""``python -m services.planner``: the path planner (one process).

Usage::

    python -m services.planner [--config FILE | --scenario FILE | --map MAP.yaml]
        [--start X,Y] [--goal X,Y] [--inflation M] [--resolution M] [--no-pose]
        [--republish-period S]
        [common bus options]

Without a map source the map comes from ``Topics.map`` (MapMsg). Exit 0 on
SIGINT/SIGTERM, 2 on a configuration error (one line on stderr).
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from safenav.bus import Bus
from safenav.runtime.config import parse_float, parse_point
from safenav.runtime.main import node_main
from safenav.runtime.options import CommonOptions, add_common_args
from services.planner.config import PlannerConfig, load_config
from services.planner.node import SERVICE, PlannerNode
from services.static_map import load_static_map

PROG = "python -m services.planner"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for launchers and docs)."""
    p = argparse.ArgumentParser(prog=PROG, description="Path planner (map ∪ zones → Path).")
    src = p.add_argument_group("map (at most one; none: MapMsg on the bus)")
    src.add_argument("--config", help="service config YAML (see services.planner.config)")
    src.add_argument("--scenario", help="scenario YAML; its map, start and goal are used")
    src.add_argument("--map", dest="map_yaml", help="ROS map_server YAML (+ PGM)")
    p.add_argument("--start", help="fixed start X,Y (m)")
    p.add_argument("--goal", help="fixed goal X,Y (m)")
    p.add_argument("--inflation", help="clearance from obstacles, m (inflation_m)")
    p.add_argument("--resolution", help="planning cell edge, m (resolution_m)")
    p.add_argument("--no-pose", action="store_true", help="ignore the pose estimate (use --start)")
    p.add_argument(
        "--republish-period",
        help="re-send the current path every S seconds (default "
        f"{PlannerConfig.model_fields['republish_period_s'].default:g}; 0: only on change)",
    )
    add_common_args(p)
    return p


def _make(
    args: argparse.Namespace, opts: CommonOptions, _stop: threading.Event
) -> Callable[[Bus], PlannerNode]:
    given: dict[str, Any] = {
        "start": parse_point(args.start, "--start"),
        "goal": parse_point(args.goal, "--goal"),
        "inflation_m": parse_float(args.inflation, "--inflation"),
        "resolution_m": parse_float(args.resolution, "--resolution"),
    }
    overrides = {k: v for k, v in given.items() if v is not None}
    period = parse_float(args.republish_period, "--republish-period")
    if period is not None:
        overrides["republish_period_s"] = period if period > 0 else None
    if args.no_pose:
        overrides["use_pose"] = False
    config = load_config(
        config=args.config, scenario=args.scenario, map_yaml=args.map_yaml, overrides=overrides
    )
    static_map = load_static_map(config.map) if config.map is not None else None

    def make(bus: Bus) -> PlannerNode:
        return PlannerNode(bus, config, robot=opts.robot, static_map=static_map)

    return make


def main(argv: Sequence[str] | None = None) -> int:
    """Run the planner; returns the exit status."""
    return node_main(PROG, argv, build_parser(), SERVICE, _make)


if __name__ == "__main__":
    sys.exit(main())
