from __future__ import annotations

import threading
import time
from collections.abc import Callable

import pytest

from safenav.clock import Clock, SimClock, TimerHandle, WallClock
from safenav.errors import ConfigError


def test_simclock_fires_timers_in_time_order_with_now_at_deadline() -> None:
    clock = SimClock()
    seen: list[tuple[str, float]] = []
    clock.call_later(0.3, lambda: seen.append(("c", clock.now())))
    clock.call_later(0.1, lambda: seen.append(("a", clock.now())))
    clock.call_later(0.1, lambda: seen.append(("b", clock.now())))  # tie: scheduling order
    assert clock.advance(0.2) == 2
    assert seen == [("a", 0.1), ("b", 0.1)]
    assert clock.now() == pytest.approx(0.2)
    clock.run_until(1.0)
    assert seen[-1] == ("c", 0.3)
    assert clock.now() == 1.0


def test_simclock_periodic_timer_does_not_drift_and_cancels() -> None:
    clock = SimClock()
    ticks: list[float] = []
    handle = clock.call_every(0.1, lambda: ticks.append(clock.now()))
    clock.run_until(1.0)
    assert len(ticks) == 10
    assert ticks[-1] == pytest.approx(1.0)
    handle.cancel()
    clock.run_until(2.0)
    assert len(ticks) == 10


def test_timer_scheduled_from_callback_fires_in_same_run() -> None:
    clock = SimClock()
    seen: list[float] = []
    clock.call_later(0.1, lambda: clock.call_later(0.0, lambda: seen.append(clock.now())))
    clock.advance(0.1)
    assert seen == [pytest.approx(0.1)]


def test_periodic_timer_can_cancel_itself() -> None:
    clock = SimClock()
    count = [0]

    def tick() -> None:
        count[0] += 1
        if count[0] == 3:
            handle.cancel()

    handle = clock.call_every(1.0, tick, first_delay_s=0.0)
    clock.run_until(10.0)
    assert count[0] == 3
    assert clock.pending() == 0


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf")])
def test_bad_delays_raise_config_error(bad: float) -> None:
    clock = SimClock()
    with pytest.raises(ConfigError, match="delay_s"):
        clock.call_later(bad, lambda: None)
    with pytest.raises(ConfigError, match="period_s"):
        clock.call_every(0.0, lambda: None)


def test_wallclock_runs_timers_on_one_thread_and_survives_exceptions() -> None:
    with WallClock() as clock:
        assert isinstance(clock, Clock)
        done = threading.Event()
        threads: set[int] = set()
        ticks = [0]

        def boom() -> None:
            raise RuntimeError("timer failure must not kill the scheduler")

        def tick() -> None:
            threads.add(threading.get_ident())
            ticks[0] += 1
            if ticks[0] >= 3:
                done.set()

        clock.call_later(0.0, boom)
        handle = clock.call_every(0.01, tick)
        clock.call_later(0.005, lambda: threads.add(threading.get_ident()))
        assert done.wait(5.0)
        handle.cancel()
        assert len(threads) == 1
        assert threading.get_ident() not in threads
        assert clock.now() <= clock.now()


def test_wallclock_run_serially_runs_in_the_timers_series_and_raises_here() -> None:
    with WallClock() as clock:
        seen: list[str] = []
        clock.call_later(0.0, lambda: seen.append("due timer"))
        clock.run_serially(lambda: seen.append(threading.current_thread().name))
        assert seen == ["due timer", "safenav-clock"]

        def boom() -> None:
            raise ValueError("from the start")

        with pytest.raises(ValueError, match="from the start"):
            clock.run_serially(boom)
        inner: list[bool] = []  # from the scheduler thread itself: at once, no deadlock
        inside = lambda: inner.append(clock.in_scheduler_thread())  # noqa: E731
        clock.run_serially(lambda: clock.run_serially(inside))
        assert inner == [True]
    with pytest.raises(RuntimeError, match="closed"):
        clock.run_serially(lambda: None)


def _run_serially_in_thread(clock: WallClock, fn: Callable[[], object]) -> Callable[[], str]:
    """Call ``clock.run_serially(fn)`` in a thread; returns a join that gives "ran" or the
    error's message."""
    outcome: list[str] = []

    def call() -> None:
        try:
            clock.run_serially(fn)
            outcome.append("ran")
        except RuntimeError as exc:
            outcome.append(str(exc))

    thread = threading.Thread(target=call)
    thread.start()

    def join() -> str:
        thread.join(10.0)
        assert not thread.is_alive(), "run_serially never returned"
        return outcome[0]

    return join


def test_wallclock_run_serially_dropped_by_close_raises_and_never_runs() -> None:
    clock = WallClock()
    busy, release = threading.Event(), threading.Event()

    def hold_the_scheduler() -> None:
        busy.set()
        release.wait(10.0)

    clock.call_later(0.0, hold_the_scheduler)
    assert busy.wait(5.0)
    ran: list[bool] = []
    join = _run_serially_in_thread(clock, lambda: ran.append(True))  # queued behind the timer
    clock.close(timeout_s=0.1)  # the scheduler is still in the timer
    assert "closed" in join()
    release.set()
    time.sleep(0.2)
    assert ran == []


def test_wallclock_run_serially_taken_by_the_scheduler_runs_even_if_the_clock_closes(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The scheduler took the call, then the clock closed before the call began: the call
    runs, and its caller hears that it ran, not "closed"."""
    clock = WallClock()
    taken, go = threading.Event(), threading.Event()
    schedule = clock.call_later

    def gated(delay_s: float, fn: Callable[[], object]) -> TimerHandle:
        def taken_then_run() -> None:
            taken.set()
            go.wait(10.0)
            fn()

        return schedule(delay_s, taken_then_run)

    monkeypatch.setattr(clock, "call_later", gated)
    ran: list[bool] = []
    join = _run_serially_in_thread(clock, lambda: ran.append(True))
    assert taken.wait(5.0)
    clock.close(timeout_s=1.2)  # longer than the caller's 0.5 s poll; then the call begins
    go.set()
    assert join() == "ran"
    assert ran == [True]
