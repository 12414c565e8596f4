"""``python -m sim``: the simulated world (plant, localization error, truth) as a process.

Usage::

    python -m sim --scenario PATH_OR_NAME [--config FILE] [--rate HZ]
        [--status-rate HZ] [--max-time S] [--watchdog S] [--seed N]
        [--record FILE] [--exit-on-done] [common bus options]

Layers, later wins: the scenario, the config YAML (see
:mod:`sim.world_config`), the flags. ``--record FILE`` writes the
trajectories as JSON when the node stops; ``--exit-on-done`` stops it once
the run is done (reached or out of time). Exit 0 on stop, 2 on a
configuration error (one line on stderr).
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from safenav.bus import Bus
from safenav.errors import ConfigError
from safenav.runtime.config import (
    add_layer_args,
    config_from_args,
    parse_point,
    parse_t0,
)
from safenav.runtime.main import node_main
from safenav.runtime.options import CommonOptions, add_common_args
from sim.scenario import load_scenario, scenario_path
from sim.world_config import WorldConfig
from sim.world_node import SERVICE, WorldNode

PROG = "python -m sim"

#: Numeric flags and the config field each sets.
FLAGS = (
    ("--rate", "rate", "rate_hz", "plant and estimate rate, Hz"),
    ("--status-rate", "status_rate", "status_rate_hz", "WorldStatus rate, Hz"),
    ("--max-time", "max_time", "max_time_s", "done after this long, s"),
    ("--watchdog", "watchdog", "watchdog_s", "stop the plant when u_safe is older, s"),
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for launchers and docs)."""
    p = argparse.ArgumentParser(prog=PROG, description="Simulated world: plant, x̂, truth.")
    add_layer_args(
        p,
        FLAGS,
        section="run",
        config_help="world config YAML (see sim.world_config)",
        scenario_required=True,
    )
    p.add_argument("--seed", help="localization error seed (default: the scenario's)")
    p.add_argument(
        "--start",
        help="the robot's start X,Y, m (default: its entry of the scenario's robots:, else start)",
    )
    p.add_argument(
        "--goal",
        help="the robot's goal X,Y, m (default: its entry of the scenario's robots:, else goal)",
    )
    p.add_argument("--record", metavar="FILE", help="write the trajectories as JSON on stop")
    p.add_argument("--exit-on-done", action="store_true", help="stop once the run is done")
    p.add_argument(
        "--t0",
        help="time origin on the monotonic clock, s, or 'run': the run's start, told on the"
        " bus by the launcher (default: start); the robot is held at its start until then",
    )
    add_common_args(p)
    return p


def _make(
    args: argparse.Namespace, opts: CommonOptions, stop: threading.Event
) -> Callable[[Bus], WorldNode]:
    args.scenario = str(scenario_path(args.scenario))  # a path, or a shipped scenario's name
    scn = load_scenario(args.scenario)
    extra: dict[str, Any] = {}
    if args.seed is not None:
        try:
            extra["seed"] = int(args.seed)
        except ValueError:
            raise ConfigError("must be an integer", field="--seed", value=args.seed) from None
    mine = next((r for r in scn.robots if r.name == opts.robot), None)
    if scn.robots and mine is None:
        raise ConfigError(
            f"no robot {opts.robot!r} in the scenario's robots: list",
            source=args.scenario,
            field="--robot",
        )
    for flag in ("start", "goal"):
        point = parse_point(getattr(args, flag), f"--{flag}")
        if point is None and mine is not None:
            point = getattr(mine, flag)
        if point is not None:
            extra[flag] = point
    config = config_from_args(WorldConfig, args, FLAGS, extra=extra)
    on_done = stop.set if args.exit_on_done else None
    t0 = parse_t0(args.t0, "--t0")
    return lambda bus: WorldNode.from_scenario(
        bus, scn, config, robot=opts.robot, on_done=on_done, record_path=args.record, t0_s=t0
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the world node; returns the exit status."""
    return node_main(PROG, argv, build_parser(), SERVICE, _make)


if __name__ == "__main__":
    sys.exit(main())
