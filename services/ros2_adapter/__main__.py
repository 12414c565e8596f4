"""``python -m services.ros2_adapter``: put safenav's filter into an rmw_zenoh (Nav2) graph.

Usage::

    python -m services.ros2_adapter [--config FILE] [--ros-connect ENDPOINT]
        [--domain-id N] [--distro jazzy] [--cmd-in /cmd_vel] [--cmd-out /cmd_vel_safe]
        [common bus options]

``--connect``/``--listen`` are the safenav bus; ``--ros-connect`` is rmw_zenohd
(default: :class:`~services.ros2_adapter.config.AdapterConfig`'s ``ros_connect``, as
every default here). Exit 0 on SIGINT/SIGTERM, 2 on a
configuration error (one line on stderr).
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from safenav.bus import Bus
from safenav.runtime.main import node_main
from safenav.runtime.options import CommonOptions, add_common_args
from services.ros2_adapter.config import AdapterConfig, load_config
from services.ros2_adapter.node import SERVICE, AdapterProcessNode

PROG = "python -m services.ros2_adapter"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for launchers and docs)."""
    p = argparse.ArgumentParser(prog=PROG, description="ROS 2 (rmw_zenoh) adapter for safenav.")
    p.add_argument("--config", help="adapter config YAML (see services.ros2_adapter.config)")
    p.add_argument("--ros-connect", action="append", metavar="ENDPOINT", help="rmw_zenohd endpoint")
    p.add_argument("--domain-id", help="ROS_DOMAIN_ID")
    p.add_argument("--distro", help="humble, iron, jazzy or kilted")
    default = AdapterConfig()  # the one set of defaults
    p.add_argument("--cmd-in", help=f"reference Twist topic (default {default.cmd_in})")
    p.add_argument("--cmd-out", help=f"safe Twist topic (default {default.cmd_out})")
    add_common_args(p)
    return p


def _make(
    args: argparse.Namespace, opts: CommonOptions, _stop: threading.Event
) -> Callable[[Bus], AdapterProcessNode]:
    over: dict[str, Any] = {}
    if args.ros_connect:
        over["ros_connect"] = tuple(args.ros_connect)
    if args.domain_id is not None:
        over["domain_id"] = args.domain_id
    for name in ("distro", "cmd_in", "cmd_out"):
        if getattr(args, name) is not None:
            over[name] = getattr(args, name)
    config = load_config(args.config, over)

    def make(bus: Bus) -> AdapterProcessNode:
        return AdapterProcessNode(bus, config, robot=opts.robot)

    return make


def main(argv: Sequence[str] | None = None) -> int:
    """Run the adapter; returns the exit status."""
    return node_main(PROG, argv, build_parser(), SERVICE, _make)


if __name__ == "__main__":
    sys.exit(main())
