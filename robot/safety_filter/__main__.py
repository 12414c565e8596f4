"""``python -m robot.safety_filter``: the onboard RCBF safety filter (one process).

Usage::

    python -m robot.safety_filter [--scenario FILE] [--config FILE]
        [--rate HZ] [--status-rate HZ] [--epsilon M] [--beta B] [--gamma M]
        [--alpha PER_S] [--v-max MPS] [--pose-timeout S] [--ref-timeout S]
        [--velocity-timeout S] [--refilter-max HZ] [--check-stamps] [common bus options]

Layers, later wins: defaults, the scenario's ``filter`` section (every
option: constraint, braking, …), its ``stack`` timeouts and its ``plant``,
the config YAML (see :mod:`robot.safety_filter.config`), the flags. Common options: see
:mod:`safenav.runtime.options`. Exit 0 on SIGINT/SIGTERM, 2 on a configuration error
(one line on stderr).
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Callable, Sequence

from robot.safety_filter.config import SafetyFilterConfig
from robot.safety_filter.node import SERVICE, SafetyFilterNode
from safenav.bus import Bus
from safenav.runtime.config import add_layer_args, config_from_args
from safenav.runtime.main import node_main
from safenav.runtime.options import CommonOptions, add_common_args

PROG = "python -m robot.safety_filter"

#: Numeric flags and the config field each sets.
FLAGS = (
    ("--rate", "rate", "rate_hz", "filter rate, Hz"),
    ("--status-rate", "status_rate", "status_rate_hz", "FilterStatus rate, Hz"),
    ("--epsilon", "epsilon", "epsilon_m", "localization error bound, m"),
    ("--beta", "beta", "beta", "robustness gain"),
    ("--gamma", "gamma", "gamma_m", "safety distance, m"),
    ("--alpha", "alpha", "alpha_per_s", "class-K gain, 1/s"),
    ("--v-max", "v_max", "v_max_mps", "speed limit, m/s"),
    ("--pose-timeout", "pose_timeout", "pose_timeout_s", "stop when the pose is older, s"),
    ("--ref-timeout", "ref_timeout", "ref_timeout_s", "filtered stop when u_ref is older, s"),
    (
        "--velocity-timeout",
        "velocity_timeout",
        "velocity_timeout_s",
        "stop when the measured velocity an option needs is older, s",
    ),
    (
        "--refilter-max",
        "refilter_max",
        "refilter_max_hz",
        "re-filter the held u_ref on a newer pose at most this often, Hz",
    ),
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for launchers and docs)."""
    p = argparse.ArgumentParser(prog=PROG, description="Onboard RCBF safety filter.")
    add_layer_args(
        p, FLAGS, section="filter", config_help="filter config YAML (robot.safety_filter.config)"
    )
    p.add_argument(
        "--check-stamps",
        action="store_true",
        help="also age inputs by their sender stamps (same host / shared clock only)",
    )
    add_common_args(p)
    return p


def load_config(args: argparse.Namespace) -> SafetyFilterConfig:
    """The config from the scenario, the config file and the flags."""
    extra = {"check_stamps": True} if args.check_stamps else None
    return config_from_args(SafetyFilterConfig, args, FLAGS, extra=extra)


def _make(
    args: argparse.Namespace, opts: CommonOptions, _stop: threading.Event
) -> Callable[[Bus], SafetyFilterNode]:
    config = load_config(args)
    return lambda bus: SafetyFilterNode(bus, config, robot=opts.robot)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the safety filter; returns the exit status."""
    return node_main(PROG, argv, build_parser(), SERVICE, _make)


if __name__ == "__main__":
    sys.exit(main())
