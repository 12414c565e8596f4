"""``python -m services.live``: the running stack, live, for Foxglove (one process).

Usage::

    python -m services.live --connect tcp/127.0.0.1:7447 [--live HOST:PORT]
        [--watch ROBOT ...] [--backlog N] [common bus options]

Serves ``ws://HOST:PORT`` (default 127.0.0.1:8765) with the Foxglove SDK: open it
in Foxglove (Open connection → Foxglove WebSocket) with the layout
docs/foxglove/safenav_layout.json. ``--watch`` limits it to those robots (and their
site); without it every robot is shown. Exit 0 on SIGINT/SIGTERM, 2 on a
configuration error (one line on stderr).
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from safenav.bus import Bus
from safenav.runtime.main import node_main
from safenav.runtime.options import CommonOptions, add_common_args
from services.live import DEFAULT_ADDRESS
from services.live.config import LiveConfig, parse_address
from services.live.node import SERVICE, LiveNode

PROG = "python -m services.live"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for launchers and docs)."""
    p = argparse.ArgumentParser(prog=PROG, description="Live view of the stack for Foxglove.")
    p.add_argument(
        "--live", default=DEFAULT_ADDRESS, metavar="HOST:PORT", help="serve ws://HOST:PORT"
    )
    p.add_argument(
        "--watch", action="append", default=[], metavar="ROBOT", help="show only these robots"
    )
    p.add_argument("--backlog", type=int, default=None, help="messages buffered per client")
    p.add_argument(
        "--max-hz", type=float, default=None, help="most messages a second per channel (0: all)"
    )
    add_common_args(p)
    p.set_defaults(mode="client")
    return p


def _make(
    args: argparse.Namespace, opts: CommonOptions, _stop: threading.Event
) -> Callable[[Bus], LiveNode]:
    host, port = parse_address(args.live)
    data: dict[str, Any] = {"host": host, "port": port, "robots": list(args.watch)}
    if args.backlog is not None:
        data["backlog"] = args.backlog
    if args.max_hz is not None:
        data["max_hz"] = args.max_hz
    config = LiveConfig.from_dict(data, source="command line")

    def make(bus: Bus) -> LiveNode:
        os.nice(NICE)  # this process, once its configuration and bus are good
        return LiveNode(bus, config, robot=opts.robot)

    return make


#: The live view's scheduling priority (``nice``): an observer yields the CPU to the stack.
NICE = 10


def main(argv: Sequence[str] | None = None) -> int:
    """Run the live view (at nice :data:`NICE`); returns the exit status."""
    # the bus callback only hands the sample over: run it on Zenoh's thread, no clock hop
    return node_main(PROG, argv, build_parser(), SERVICE, _make, dispatch="direct")


if __name__ == "__main__":
    sys.exit(main())
