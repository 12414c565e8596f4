"""``python -m services.recorder``: record a run to MCAP with ROS 2 schemas (one process).

Usage::

    python -m services.recorder --out FILE.mcap [--distro jazzy] [--robot r1]
        [--connect ENDPOINT] [--tls-dir DIR [--identity recorder]] [common bus options]

A client of the router by default (``--mode client``). Records until
SIGINT/SIGTERM, then finishes the file; exit 0, or 2 on a bad option (one line
on stderr). ``$SAFENAV_FAULTS`` is not applied (it is meant for the services);
``--fault`` rules are.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from safenav.bus import Bus
from safenav.runtime.main import cli_main, run_node
from safenav.runtime.options import CommonOptions, add_common_args
from services.recorder.config import RecorderConfig
from services.recorder.core import McapRecorder
from services.recorder.node import SERVICE, RecorderNode

PROG = "python -m services.recorder"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for launchers and docs)."""
    p = argparse.ArgumentParser(prog=PROG, description="Record safenav's bus to MCAP (ROS 2).")
    p.add_argument("--out", required=True, help="MCAP file to write")
    p.add_argument("--distro", default="jazzy", help="humble, iron, jazzy or kilted")
    add_common_args(p)  # --robot, --mode, --connect, --tls-dir/--identity, …
    p.set_defaults(mode="client")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM; 0 on success, 2 on a bad option."""

    def run(args: argparse.Namespace, opts: CommonOptions) -> int:
        config = RecorderConfig.from_dict({"out": args.out, "distro": args.distro})

        def make(bus: Bus) -> RecorderNode:
            recorder = McapRecorder(config.out, distro=config.distro)
            return RecorderNode(bus, recorder, robot=opts.robot)

        return run_node(SERVICE, opts, make)

    # only --fault rules given here: $SAFENAV_FAULTS is meant for the services
    return cli_main(PROG, argv, build_parser(), run, environ={})


if __name__ == "__main__":
    sys.exit(main())
