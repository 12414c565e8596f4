"""``python -m robot.safety_filter``: the onboard RCBF safety filter (one process).

Usage::

    python -m robot.safety_filter [--scenario FILE] [--config FILE]
        [--rate HZ] [--epsilon M] [--constraint beta|ball|local_beta] [--braking] …
        [--pose-timeout S] [--check-stamps] … [common bus options]

One flag per setting of :class:`~robot.safety_filter.config.SafetyFilterConfig`: every
filter option and the node's rates and timeouts, derived from their declarations
(``--help`` lists them). Layers, later wins: defaults, the scenario's ``filter``
section, its ``stack`` timeouts and its ``plant``, the config YAML (see
:mod:`robot.safety_filter.config`), the flags. Common options: see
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
from safenav.runtime.config import add_layer_args, config_from_args, model_flags
from safenav.runtime.main import node_main
from safenav.runtime.options import CommonOptions, add_common_args

PROG = "python -m robot.safety_filter"

#: The flags: one per documented field of the node's config (every filter option and the
#: node's settings), derived from the declarations (safenav.runtime.config.model_flags).
FLAGS = model_flags(SafetyFilterConfig)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for launchers and docs)."""
    p = argparse.ArgumentParser(prog=PROG, description="Onboard RCBF safety filter.")
    add_layer_args(
        p, FLAGS, section="filter", config_help="filter config YAML (robot.safety_filter.config)"
    )
    add_common_args(p)
    return p


def load_config(args: argparse.Namespace) -> SafetyFilterConfig:
    """The config from the scenario, the config file and the flags."""
    return config_from_args(SafetyFilterConfig, args, FLAGS)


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
