"""Stand-ins for the stack's services: small real processes the tests can pause and stop."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

from app.stack import Stack
from sim.scenario import SCENARIO_DIR

#: A stand-in service: exits 0 on SIGTERM (as the nodes do), which a stopped process
#: does only once it is continued.
SERVICE = (
    "import signal, sys, time\n"
    "signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))\n"
    "print('ready', flush=True)\n"
    "time.sleep(120)\n"
)


def state(pid: int) -> str:
    """The process's state letter in /proc (``T``: stopped)."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    return stat.rsplit(")", 1)[1].split()[0]


def wait(cond: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return False


def stand_in_stack(out: Path, names: tuple[str, ...] = ("safety_filter", "planner")) -> Stack:
    """A stack (not started: no router) whose services are stand-ins, t0 = now."""
    st = Stack(SCENARIO_DIR / "net_corridor_certified.yaml", out)
    for name in names:
        st.group.start_argv(name, [sys.executable, "-c", SERVICE])
    for c in st.group.children:  # its SIGTERM handler is in place
        assert wait(lambda c=c: c.log_path.read_text().startswith("ready"))
    st.t0 = time.monotonic()
    return st
