"""A CPU hog: spin on one core for a bounded time (``python -m app.chaos.hog``).

``--core N`` pins the process to core N (``os.sched_setaffinity``), ``--seconds S``
bounds it: the loop ends by itself after S seconds (the campaign also stops it, by
its pid, when its event ends or the run does). It opens no socket and writes no
file.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence


def spin(seconds: float) -> int:
    """Busy-loop for ``seconds`` (wall time); returns the iterations done."""
    end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < end:
        for _ in range(10_000):
            n += 1
    return n


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m app.chaos.hog", description=__doc__)
    ap.add_argument("--core", type=int, required=True, help="the core to spin on")
    ap.add_argument("--seconds", type=float, required=True, help="how long, s (0-600)")
    args = ap.parse_args(argv)
    if not 0.0 <= args.seconds <= 600.0:
        ap.error(f"--seconds must be in [0, 600] (got {args.seconds})")
    if args.core not in os.sched_getaffinity(0):
        ap.error(f"--core {args.core} is not one this process may use")
    os.sched_setaffinity(0, {args.core})
    spin(args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
