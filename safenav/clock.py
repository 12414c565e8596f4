"""Clocks and timers: the wall clock for networked runs, a simulated one for tests.

Both implement :class:`Clock`: ``now()`` in seconds (monotonic, never goes
back), ``call_later(delay_s, fn)`` and ``call_every(period_s, fn)``, each
returning a :class:`TimerHandle` whose ``cancel()`` stops it.

Thread-safety and execution model:

- :class:`SimClock` runs every timer in the thread that calls
  :meth:`SimClock.advance` / :meth:`SimClock.run_until`, in deadline order
  (ties in scheduling order), with ``now()`` equal to the timer's deadline
  while it runs. Fully deterministic; not meant for use from several threads.
  An exception raised by a timer propagates out of ``advance``.
- :class:`WallClock` runs every timer on **one** scheduler thread (started on
  first use). ``call_later`` / ``call_every`` / ``cancel`` may be called from
  any thread. Because timers never run concurrently with each other, code
  whose callbacks all go through one WallClock needs no locks;
  :meth:`WallClock.run_serially` runs other code (a node's start) in that
  same series. An exception
  raised by a timer is logged and the scheduler goes on; a periodic timer
  keeps running. ``now()`` is ``time.monotonic()``, which on Linux is shared
  by all processes of one host.

Periodic timers fire at ``t0 + k·period_s`` (no drift); a WallClock that
falls behind skips the missed ticks instead of bursting.

Only log times and ROS stamps read the wall clock (:func:`wall_time_ns`); nothing
that orders or ages data does. ``$SAFENAV_WALL_CLOCK_OFFSET_S`` (seconds, may be
negative) shifts this process's wall clock: what a clock step looks like to it
(the chaos campaign's ``clock_step``).
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
import os
import threading
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

from safenav.errors import ConfigError

log = logging.getLogger(__name__)

#: Environment variable: seconds added to this process's wall clock (a clock step).
WALL_CLOCK_OFFSET_ENV = "SAFENAV_WALL_CLOCK_OFFSET_S"


def _wall_offset_ns() -> int:
    raw = os.environ.get(WALL_CLOCK_OFFSET_ENV, "").strip()
    if not raw:
        return 0
    try:
        value = float(raw)
    except ValueError:
        raise ConfigError(
            "must be a number of seconds", field=WALL_CLOCK_OFFSET_ENV, value=raw
        ) from None
    if not math.isfinite(value):
        raise ConfigError("must be finite", field=WALL_CLOCK_OFFSET_ENV, value=raw)
    return round(value * 1e9)


def wall_time_ns() -> int:
    """This process's wall clock, ns since the Unix epoch (log times, ROS stamps):
    ``time.time_ns()`` plus ``$SAFENAV_WALL_CLOCK_OFFSET_S``."""
    return time.time_ns() + _wall_offset_ns()


class TimerHandle:
    """A scheduled one-shot or periodic timer; :meth:`cancel` stops it."""

    __slots__ = ("_cancelled", "deadline_s", "fn", "period_s")

    def __init__(self, deadline_s: float, fn: Callable[[], object], period_s: float | None) -> None:
        self.deadline_s = deadline_s
        self.fn = fn
        self.period_s = period_s
        self._cancelled = False

    def cancel(self) -> None:
        """Stop the timer; idempotent, safe from inside its own callback."""
        self._cancelled = True

    @property
    def cancelled(self) -> bool:
        """True once :meth:`cancel` was called."""
        return self._cancelled


@runtime_checkable
class Clock(Protocol):
    """A monotonic time source with timers."""

    def now(self) -> float:
        """Current time, s (monotonic)."""
        ...

    def call_later(self, delay_s: float, fn: Callable[[], object]) -> TimerHandle:
        """Run ``fn()`` once, ``delay_s`` ≥ 0 seconds from now."""
        ...

    def call_every(
        self, period_s: float, fn: Callable[[], object], *, first_delay_s: float | None = None
    ) -> TimerHandle:
        """Run ``fn()`` every ``period_s`` > 0 seconds, first after ``first_delay_s``
        (default: one period)."""
        ...


def _check_delay(delay_s: float, name: str) -> float:
    if not math.isfinite(delay_s) or delay_s < 0.0:
        raise ConfigError("must be a finite number >= 0", field=name, value=delay_s)
    return float(delay_s)


def _check_period(period_s: float) -> float:
    if not math.isfinite(period_s) or period_s <= 0.0:
        raise ConfigError("must be a finite number > 0", field="period_s", value=period_s)
    return float(period_s)


class _Queue:
    """A heap of timers ordered by (deadline, insertion order)."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, TimerHandle]] = []
        self._counter = itertools.count()

    def push(self, handle: TimerHandle) -> None:
        heapq.heappush(self._heap, (handle.deadline_s, next(self._counter), handle))

    def peek_deadline(self) -> float | None:
        while self._heap and self._heap[0][2].cancelled:
            heapq.heappop(self._heap)
        return self._heap[0][0] if self._heap else None

    def pop(self) -> TimerHandle:
        return heapq.heappop(self._heap)[2]

    def drop_all(self) -> None:
        """Cancel and forget every queued timer (not one already popped to run)."""
        for _, _, handle in self._heap:
            handle.cancel()
        self._heap.clear()

    def __len__(self) -> int:
        return sum(1 for _, _, h in self._heap if not h.cancelled)


class SimClock:
    """A simulated clock: time moves only through :meth:`advance` / :meth:`run_until`."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._now = float(start_s)
        self._queue = _Queue()

    def now(self) -> float:
        """Simulated time, s."""
        return self._now

    def call_later(self, delay_s: float, fn: Callable[[], object]) -> TimerHandle:
        """Schedule ``fn`` at ``now() + delay_s``; zero delay runs at the next advance."""
        handle = TimerHandle(self._now + _check_delay(delay_s, "delay_s"), fn, None)
        self._queue.push(handle)
        return handle

    def call_every(
        self, period_s: float, fn: Callable[[], object], *, first_delay_s: float | None = None
    ) -> TimerHandle:
        """Schedule ``fn`` at ``now() + first_delay_s + k·period_s``, k = 0, 1, …"""
        period = _check_period(period_s)
        first = period if first_delay_s is None else _check_delay(first_delay_s, "first_delay_s")
        handle = TimerHandle(self._now + first, fn, period)
        self._queue.push(handle)
        return handle

    def run_until(self, t_s: float) -> int:
        """Fire every timer due at or before ``t_s`` in time order, then set now to ``t_s``.

        Timers scheduled by callbacks for times ≤ ``t_s`` also fire. Returns the
        number of callbacks run. ``t_s`` earlier than now only runs due timers.
        """
        fired = 0
        while True:
            deadline = self._queue.peek_deadline()
            if deadline is None or deadline > t_s:
                break
            handle = self._queue.pop()
            self._now = max(self._now, deadline)
            if handle.period_s is not None:
                handle.deadline_s += handle.period_s
                self._queue.push(handle)
            fired += 1
            handle.fn()
        self._now = max(self._now, float(t_s))
        return fired

    def advance(self, dt_s: float) -> int:
        """Move time forward by ``dt_s`` ≥ 0, firing due timers; returns callbacks run."""
        return self.run_until(self._now + _check_delay(dt_s, "dt_s"))

    def next_deadline(self) -> float | None:
        """Deadline of the earliest pending timer, or None."""
        return self._queue.peek_deadline()

    def pending(self) -> int:
        """Number of pending (not cancelled) timers."""
        return len(self._queue)


class WallClock:
    """Real time with a single scheduler thread for timers (see module docstring)."""

    def __init__(self, *, name: str = "safenav-clock") -> None:
        self._queue = _Queue()
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None
        self._closed = False
        self._name = name

    def now(self) -> float:
        """``time.monotonic()``, s."""
        return time.monotonic()

    def call_later(self, delay_s: float, fn: Callable[[], object]) -> TimerHandle:
        """Run ``fn`` on the scheduler thread after ``delay_s`` seconds."""
        handle = TimerHandle(self.now() + _check_delay(delay_s, "delay_s"), fn, None)
        self._schedule(handle)
        return handle

    def call_every(
        self, period_s: float, fn: Callable[[], object], *, first_delay_s: float | None = None
    ) -> TimerHandle:
        """Run ``fn`` on the scheduler thread every ``period_s`` seconds."""
        period = _check_period(period_s)
        first = period if first_delay_s is None else _check_delay(first_delay_s, "first_delay_s")
        handle = TimerHandle(self.now() + first, fn, period)
        self._schedule(handle)
        return handle

    def _schedule(self, handle: TimerHandle) -> None:
        with self._cv:
            if self._closed:
                log.debug("WallClock closed; timer ignored")
                handle.cancel()
                return
            self._queue.push(handle)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
                self._thread.start()
            self._cv.notify()

    def in_scheduler_thread(self) -> bool:
        """True when called from this clock's scheduler thread."""
        return threading.current_thread() is self._thread

    def run_serially(self, fn: Callable[[], object]) -> None:
        """Run ``fn`` on the scheduler thread, after the timers already due, and return when
        it has run; its exception is raised here. So ``fn`` never runs concurrently with
        this clock's timers (nor, on a bus that dispatches to this clock, with its sample
        callbacks). From the scheduler thread, ``fn`` runs at once. Raises RuntimeError if
        the clock closes before ``fn`` has run."""
        if self.in_scheduler_thread():
            fn()
            return
        done = threading.Event()
        failure: list[BaseException] = []

        def run() -> None:
            try:
                fn()
            except BaseException as exc:  # re-raised in the caller's thread
                failure.append(exc)
            finally:
                done.set()

        handle = self.call_later(0.0, run)
        # close() cancels what is still queued, never a call the scheduler has taken: so a
        # cancelled handle will not run, and one not cancelled will.
        while not done.is_set():
            if handle.cancelled:
                raise RuntimeError("WallClock closed before the call had run")
            done.wait(0.5)
        if failure:
            raise failure[0]

    def _run(self) -> None:
        while True:
            with self._cv:
                while True:
                    if self._closed:
                        return
                    deadline = self._queue.peek_deadline()
                    now = self.now()
                    if deadline is not None and deadline <= now:
                        handle = self._queue.pop()
                        break
                    self._cv.wait(None if deadline is None else deadline - now)
                if handle.period_s is not None:
                    nxt = handle.deadline_s + handle.period_s
                    if nxt <= now:  # fell behind: skip missed ticks
                        nxt += math.ceil((now - nxt) / handle.period_s + 1e-12) * handle.period_s
                        if nxt <= now:
                            nxt += handle.period_s
                    handle.deadline_s = nxt
                    self._queue.push(handle)
            try:
                handle.fn()
            except Exception:
                log.exception("timer callback %r raised", handle.fn)

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the scheduler thread; pending timers are dropped. Idempotent."""
        with self._cv:
            self._closed = True
            self._queue.drop_all()
            self._cv.notify_all()
            thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout_s)

    def __enter__(self) -> WallClock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
