"""Fire a schedule's events on a running :class:`app.stack.Stack`, and undo them always.

:class:`Driver` starts one thread per process-level event (pause, restart,
clock step, CPU hog); each waits for its time (the stack's t0 + ``t_s``), takes
the lock of the process it acts on (events on one process never run at once,
even when a restart takes longer than planned) and runs the event through
:class:`StackActions`. Bus-level events (partition, netem) are carried by the
services' own FaultyBus (the schedule's rules are in the run's scenario) and
need nothing here.

Leaving the driver (``with driver.attach(stack):``), also on an exception or
Ctrl-C: no event fires any more, every paused process is continued
(:meth:`Stack.resume_all`; a stopped process would not act on the stack's
SIGTERM), every CPU hog is stopped by its pid, a restart under way is
cancelled, and the threads are joined. What each event did is in
:attr:`Driver.outcomes` (by the event's index in the schedule).
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

from app.chaos.schedule import Event, Schedule
from app.stack import Stack
from safenav.errors import SafenavError
from safenav.procs import ProcessGroup

log = logging.getLogger(__name__)

#: How long leaving the driver waits for its threads (s): a kill takes up to 5 s.
JOIN_S = 15.0


class StackActions:
    """:class:`app.chaos.schedule.Actions` on a running stack, cancelled by ``stop``."""

    def __init__(
        self, stack: Stack, stop: threading.Event, hogs: ProcessGroup, cores: Sequence[int]
    ) -> None:
        self.stack = stack
        self.stop = stop
        self.hogs = hogs
        self.cores = list(cores)
        self._n = 0
        self._lock = threading.Lock()

    def pause(self, name: str, seconds: float) -> float:
        return self.stack.pause(name, seconds, cancel=self.stop)

    def kill(self, name: str) -> None:
        if self.stack.running(name):
            self.stack.kill(name)

    def sleep(self, seconds: float) -> bool:
        return not self.stop.wait(seconds)

    def restart(self, name: str, env: Mapping[str, str] | None = None) -> float:
        started = self.stack.restart(name, env=env, cancel=self.stop)
        return time.monotonic() - started

    def hog(self, core: int, seconds: float) -> dict[str, Any]:
        cpu = self.cores[core % len(self.cores)]
        with self._lock:
            if self.stop.is_set():
                return {"core": cpu, "ran_s": 0.0}
            self._n += 1
            name = f"cpu_hog.{self._n}"
            child = self.hogs.start(
                name, "app.chaos.hog", ["--core", str(cpu), "--seconds", repr(seconds)]
            )
        t = time.monotonic()
        end = t + seconds + 2.0  # its own bound, plus its start-up
        while child.proc.poll() is None and time.monotonic() < end and not self.stop.is_set():
            time.sleep(0.05)
        with self._lock:
            code = self.hogs.stop_one(name, timeout_s=2.0)
        return {"core": cpu, "pid": child.proc.pid, "ran_s": round(time.monotonic() - t, 3),
                "exit": code}  # fmt: skip


class Driver:
    """Fires ``schedule``'s process-level events on a stack (see the module docstring).

    ``cores``: the cores a CPU hog may be pinned to (default: every core this
    process may use); an event's ``core`` is an index into them.
    """

    def __init__(self, schedule: Schedule, *, cores: Sequence[int] | None = None) -> None:
        self.schedule = schedule
        self.cores = sorted(cores if cores is not None else os.sched_getaffinity(0))
        #: What happened, by event index: planned and actual times (s since t0), the
        #: event's own results, ``error`` when it failed.
        self.outcomes: dict[int, dict[str, Any]] = {}
        self.stack: Stack | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._locks: dict[str, threading.Lock] = {}
        self._hogs: ProcessGroup | None = None
        self._actions: StackActions | None = None

    def attach(self, stack: Stack) -> Driver:
        """Bind to a started stack (``with driver.attach(stack): ...``)."""
        self.stack = stack
        return self

    def __enter__(self) -> Driver:
        try:
            self.start()
        except BaseException:
            self.finish()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.finish()

    def start(self) -> None:
        """Start one thread per process-level event."""
        st = self.stack
        if st is None:
            raise SafenavError("the driver is not attached to a stack")
        self._hogs = ProcessGroup(st.out / "logs" / "chaos")
        self._actions = StackActions(st, self._stop, self._hogs, self.cores)
        for i, ev in self.schedule.in_order():
            target = getattr(ev, "target", None)
            out: dict[str, Any] = {"index": i, "kind": ev.kind, "target": target}
            out["label"] = ev.label()
            out |= {"planned_t_s": ev.t_s, "planned_end_s": round(ev.end_s, 3)}
            self.outcomes[i] = out
            if ev.on_bus:
                out["by"] = "bus"  # the services' FaultyBus carries it, from the scenario
                continue
            out |= {"by": "driver", "fired": False}
            if ev.process is not None:
                self._locks.setdefault(ev.process, threading.Lock())
            th = threading.Thread(target=self._fire, args=(i, ev), name=f"chaos-{i}", daemon=True)
            self._threads.append(th)
            th.start()

    def _fire(self, i: int, ev: Event) -> None:
        st, act = self.stack, self._actions
        assert st is not None
        assert act is not None
        out = self.outcomes[i]
        if self._stop.wait(max(0.0, st.t0 + ev.t_s - time.monotonic())):
            return  # the run ended first
        lock = self._locks[ev.process] if ev.process is not None else contextlib.nullcontext()
        with lock:
            if self._stop.is_set():
                return
            out["fired"] = True
            out["fired_t_s"] = round(time.monotonic() - st.t0, 3)
            try:
                out |= ev.run(act)
            except SafenavError as exc:  # e.g. a restart cancelled because the run ended
                out["error"] = str(exc)
            except Exception as exc:  # an event must never take the run down with it
                log.exception("chaos event %d (%s) failed", i, ev.label())
                out["error"] = f"{type(exc).__name__}: {exc}"
            out["ended_t_s"] = round(time.monotonic() - st.t0, 3)
        log.info("chaos event %d: %s", i, out)

    def finish(self) -> None:
        """Stop firing, continue every paused process, stop the hogs, join (idempotent)."""
        self._stop.set()
        if self.stack is not None:
            self.stack.resume_all()
        deadline = time.monotonic() + JOIN_S
        for th in self._threads:
            th.join(max(0.0, deadline - time.monotonic()))
            if th.is_alive():
                log.warning("chaos thread %s still runs after %.0f s", th.name, JOIN_S)
        if self._hogs is not None:
            self._hogs.stop(timeout_s=2.0)
        if self.stack is not None:
            self.stack.resume_all()  # a pause that began while we joined
