"""``python -m robot.path_follower``: the onboard path follower (one process).

Usage::

    python -m robot.path_follower [--scenario FILE] [--config FILE]
        [--rate HZ] [--lookahead M] [--speed MPS] [--goal-tolerance M]
        [--pose-timeout S] [--scenario-path] [common bus options]

Layers, later wins: defaults, the scenario's ``follower`` section, the config
YAML (see :mod:`robot.path_follower.config`), the flags. ``--scenario-path``
follows the scenario's ``path`` until a planner publishes one. Exit 0 on
SIGINT/SIGTERM, 2 on a configuration error (one line on stderr).
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Callable, Sequence

from robot.path_follower.config import PathFollowerConfig
from robot.path_follower.node import SERVICE, PathFollowerNode
from safenav.bus import Bus
from safenav.errors import ConfigError
from safenav.runtime.config import add_layer_args, config_from_args, read_scenario
from safenav.runtime.main import node_main
from safenav.runtime.options import CommonOptions, add_common_args

PROG = "python -m robot.path_follower"

#: Numeric flags and the config field each sets.
FLAGS = (
    ("--rate", "rate", "rate_hz", "u_ref rate, Hz"),
    ("--lookahead", "lookahead", "lookahead_m", "carrot distance, m"),
    ("--speed", "speed", "speed_mps", "cruise speed, m/s"),
    ("--goal-tolerance", "goal_tolerance", "goal_tolerance_m", "arrival radius, m"),
    ("--pose-timeout", "pose_timeout", "pose_timeout_s", "no u_ref from an older pose, s"),
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for launchers and docs)."""
    p = argparse.ArgumentParser(prog=PROG, description="Onboard look-ahead path follower.")
    add_layer_args(
        p,
        FLAGS,
        section="follower",
        config_help="follower config YAML (robot.path_follower.config)",
    )
    p.add_argument(
        "--scenario-path",
        action="store_true",
        help="follow the scenario's path until a Path message arrives",
    )
    add_common_args(p)
    return p


def _make(
    args: argparse.Namespace, opts: CommonOptions, _stop: threading.Event
) -> Callable[[Bus], PathFollowerNode]:
    path = None
    if args.scenario_path:
        if not args.scenario:
            raise ConfigError("needs --scenario", field="--scenario-path")
        data, source = read_scenario(args.scenario)
        if not data.get("path"):
            raise ConfigError("scenario has no path", source=source, field="path")
        path = PathFollowerConfig.scenario_path(data, source)
    config = config_from_args(PathFollowerConfig, args, FLAGS)
    return lambda bus: PathFollowerNode(bus, config, robot=opts.robot, path=path)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the path follower; returns the exit status."""
    return node_main(PROG, argv, build_parser(), SERVICE, _make)


if __name__ == "__main__":
    sys.exit(main())
