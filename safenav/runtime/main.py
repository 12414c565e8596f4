"""How a node process runs: the one run loop and the one command-line entry.

Every node's ``__main__`` is :func:`node_main` (or :func:`cli_main` for a
process that is not a bus node): parse the arguments, validate the common
options, build the config — a user-fixable error (:class:`SafenavError`: a
bad config value, a bad map file, an unusable endpoint) prints ``<prog>:
error: <message>`` on one line to stderr and exits with status 2, before the
bus opens — then :func:`run_node`: open the bus, build and start the node,
wait for SIGINT/SIGTERM (or the node's own stop event), close the node and
the bus, return 0. The router and the MCAP recorder use the same loop
(:func:`run_until_stopped`).

Nodes implement :class:`Node` (see :class:`safenav.runtime.node.NodeBase`):
``start()`` subscribes, publishes and declares the liveliness token
``Topics(robot).token(<service>)`` once ready (the site's for an edge service,
else the robot's); ``close()`` undeclares
everything (idempotent).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from types import FrameType
from typing import Literal, Protocol

from safenav.bus import Bus, FaultyBus
from safenav.clock import WallClock
from safenav.errors import MessageError, SafenavError
from safenav.messages import RunStart, decode
from safenav.runtime.options import CommonOptions, common_options, open_bus
from safenav.topics import Topics

log = logging.getLogger(__name__)

#: Exit status for a configuration error (bad value, bad file).
EXIT_CONFIG = 2


class Node(Protocol):
    """What :func:`run_node` drives."""

    def start(self) -> None:
        """Subscribe, publish initial state, declare the liveliness token."""
        ...

    def close(self) -> None:
        """Undeclare everything; idempotent."""
        ...


@contextmanager
def signals_stop(stop: threading.Event, name: str) -> Iterator[threading.Event]:
    """SIGINT and SIGTERM set ``stop`` while inside (main thread only; restored after)."""

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        log.info("%s: signal %d, stopping", name, signum)
        stop.set()

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, on_signal)
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def run_until_stopped(stop: threading.Event, poll_s: float = 0.5) -> None:
    """Block until ``stop`` is set (the run loop of every process)."""
    while not stop.wait(poll_s):
        pass


def run_node(
    service: str,
    opts: CommonOptions,
    make_node: Callable[[Bus], Node],
    *,
    stop: threading.Event | None = None,
    dispatch: Literal["clock", "direct"] = "clock",
) -> int:
    """Open the bus (``dispatch``: see :func:`open_bus`), start the node, run until
    SIGINT/SIGTERM (or ``stop``), close; return 0."""
    stop = stop if stop is not None else threading.Event()
    with signals_stop(stop, service):
        bus = open_bus(opts, service=service, dispatch=dispatch)
        node: Node | None = None
        try:
            _fault_time_base_from_run_start(bus, opts)
            node = make_node(bus)
            start_node(node, bus, dispatch)
            log.info("%s: running for robot %s", service, opts.robot)
            run_until_stopped(stop)
        finally:
            if node is not None:
                node.close()
            bus.close()
    log.info("%s: stopped", service)
    return 0


def start_node(node: Node, bus: Bus, dispatch: Literal["clock", "direct"]) -> None:
    """Start ``node``: when the bus hands its callbacks to a WallClock (``dispatch="clock"``),
    on that clock's thread, so the callbacks of what the start subscribes to (latched
    samples arrive at once) run after it, never beside it. That is the bus's promise
    that a node needs no locks. Started on the caller's thread instead, a planner's
    first-pose callback planned while its start was planning (two first plans, and
    ``plan_id += 1`` from two threads)."""
    clock = bus.clock
    if dispatch == "clock" and isinstance(clock, WallClock):
        clock.run_serially(node.start)
    else:
        node.start()


def _fault_time_base_from_run_start(bus: Bus, opts: CommonOptions) -> None:
    """With ``--fault-t0 run``, the fault windows count from the run's start (RunStart, heard
    on the inner bus: the faults themselves do not delay or drop it)."""
    if not (isinstance(bus, FaultyBus) and opts.fault_t0_s == math.inf):
        return

    def on_sample(_key: str, payload: bytes) -> None:
        try:
            t0 = decode(payload, RunStart).t0_s
        except MessageError as exc:
            log.warning("rejected run start: %s", exc)
            return
        if bus.t0_s == math.inf:
            bus.set_time_base(t0)
            log.info("fault windows count from the run's start, t0 = %.3f", t0)

    bus.inner.subscribe(Topics(opts.robot).run_start, on_sample, history=True)


def setup_logging(level: str) -> None:
    """Log to stderr at ``level`` with the service name in each line."""
    logging.basicConfig(
        level=getattr(logging, level, logging.INFO),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )


def fail(prog: str, exc: SafenavError) -> int:
    """``<prog>: error: <message>`` on one line to stderr; the exit status 2."""
    print(f"{prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
    return EXIT_CONFIG


def cli_main(
    prog: str,
    argv: Sequence[str] | None,
    parser: argparse.ArgumentParser,
    run: Callable[[argparse.Namespace, CommonOptions], int],
    *,
    environ: Mapping[str, str] | None = None,
) -> int:
    """Parse ``argv``, validate the common options, call ``run``; errors → one line, exit 2."""
    args = parser.parse_args(list(argv) if argv is not None else None)
    try:
        opts = common_options(args, os.environ if environ is None else environ)
        setup_logging(opts.log_level)
        return run(args, opts)
    except SafenavError as exc:
        return fail(prog, exc)


def node_main(
    prog: str,
    argv: Sequence[str] | None,
    parser: argparse.ArgumentParser,
    service: str,
    make: Callable[[argparse.Namespace, CommonOptions, threading.Event], Callable[[Bus], Node]],
    *,
    dispatch: Literal["clock", "direct"] = "clock",
) -> int:
    """The ``main`` of a node process. ``make(args, opts, stop)`` builds the config (an
    error exits 2 before the bus opens) and returns the node's factory; setting ``stop``
    ends the run (as SIGINT/SIGTERM do). Then :func:`run_node` (with ``dispatch``)."""

    def run(args: argparse.Namespace, opts: CommonOptions) -> int:
        stop = threading.Event()
        return run_node(service, opts, make(args, opts, stop), stop=stop, dispatch=dispatch)

    return cli_main(prog, argv, parser, run)
