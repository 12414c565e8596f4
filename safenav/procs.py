"""Owned child processes: every process started is tracked and stopped, by its id.

:class:`ProcessGroup` starts each child in its own session (so a Ctrl-C in the
terminal reaches only the launcher, which then stops the children in order),
logs its output to a file, and on :meth:`stop` sends SIGTERM, waits, and
SIGKILLs what is left. Used by ``safenav up`` and by the network tests.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from safenav.errors import SafenavError

log = logging.getLogger(__name__)


def interrupt_on_sigterm() -> None:
    """Make SIGTERM raise KeyboardInterrupt in the main thread, as Ctrl-C does: a
    ``with ProcessGroup(...)`` block then stops its children (which run in sessions of
    their own, so the signal reaches only this process) before the process ends."""

    def on_term(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)


@contextlib.contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """:func:`interrupt_on_sigterm` meanwhile, the previous handler put back after. Off the
    main thread (which alone may set handlers) it changes nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.getsignal(signal.SIGTERM)
    interrupt_on_sigterm()
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago (bind to port 0 and read it back)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def wait_port(port: int, timeout_s: float, host: str = "127.0.0.1") -> None:
    """Wait until something accepts TCP connections on ``host:port``; SafenavError on timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex((host, port)) == 0:
                return
        time.sleep(0.05)
    raise SafenavError(f"nothing listens on {host}:{port} after {timeout_s:g} s")


@dataclass
class Child:
    name: str
    proc: subprocess.Popen[bytes]
    log_path: Path
    _log: IO[bytes] = field(repr=False)


@dataclass
class ProcessGroup:
    """Children of this process, stopped in reverse start order."""

    log_dir: Path
    env: dict[str, str] | None = None
    children: list[Child] = field(default_factory=list)

    def start(self, name: str, module: str, args: list[str]) -> Child:
        """``python -m module *args`` with stdout+stderr to ``log_dir/name.log``."""
        return self.start_argv(name, [sys.executable, "-m", module, *args])

    def start_argv(self, name: str, argv: list[str]) -> Child:
        """Any command, owned like the others."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{name}.log"  # a name "r2/sim" logs to r2/sim.log
        log_path.parent.mkdir(parents=True, exist_ok=True)
        fh = log_path.open("wb")
        env = {**os.environ, **(self.env or {}), "PYTHONUNBUFFERED": "1"}
        proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=fh,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
        )
        child = Child(name, proc, log_path, fh)
        self.children.append(child)
        log.info("started %s (pid %d): %s", name, proc.pid, " ".join(argv))
        return child

    def get(self, name: str) -> Child:
        for c in self.children:
            if c.name == name:
                return c
        raise KeyError(name)

    def dead(self) -> list[Child]:
        """Children that exited on their own."""
        return [c for c in self.children if c.proc.poll() is not None]

    def stop_one(self, name: str, *, timeout_s: float = 5.0, sig: int = signal.SIGTERM) -> int:
        """Stop one child (SIGTERM, then SIGKILL after ``timeout_s``); returns its exit code."""
        c = self.get(name)
        code = _stop(c, timeout_s, sig)
        self.children.remove(c)
        return code

    def stop(self, *, timeout_s: float = 5.0) -> dict[str, int]:
        """Stop every child, newest first; returns their exit codes."""
        codes = {}
        for c in reversed(self.children):
            codes[c.name] = _stop(c, timeout_s, signal.SIGTERM)
        self.children.clear()
        return codes

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _stop(c: Child, timeout_s: float, sig: int) -> int:
    if c.proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            c.proc.send_signal(sig)
        deadline = time.monotonic() + timeout_s
        while c.proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        if c.proc.poll() is None:
            log.warning("%s (pid %d) did not stop; killing it", c.name, c.proc.pid)
            c.proc.kill()
            c.proc.wait(timeout=5.0)
    c._log.close()
    return int(c.proc.returncode)
