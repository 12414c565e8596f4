"""Timing is part of the certificate: starved processes cannot make the robot violate.

The certified filter (ball + latency-aware + braking) drives a base with inertia and
weak brakes toward a spill reported well ahead (sim/scenarios/net_spill_ahead_weak_brakes
.yaml). One process of the robot — the filter, the follower or the world — is paused
with SIGSTOP again and again, for 0.45 s every 0.8 s (what a starved CPU does) and for
1 s and 2 s at a time. Every u_safe carries its deadline (its stamp + the horizon the
filter certified) and the base brakes when it passes, whatever its 0.5 s watchdog says:
the true robot never enters the spill or a wall (true h ≥ 0) and stops in front of it.
Before deadlines, the issue's reproduction (the filter paused 0.45 s every 0.8 s)
violated in 1 of 2 runs.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.stack import Stack
from sim.scenario import SCENARIO_DIR

pytestmark = [pytest.mark.network, pytest.mark.slow, pytest.mark.timeout(240)]

SCENARIO = SCENARIO_DIR / "net_spill_ahead_weak_brakes.yaml"
SPILL_X_M = 8.0  # the spill's near edge: the corridor is closed from there


def _schedule(kind: str) -> list[tuple[float, float]]:
    """``(t since the run's start, pause length)`` in s: the issue's 0.45 s every 0.8 s
    through the approach, with 1 s and 2 s pauses while the robot nears the spill."""
    short = [(1.0 + 0.8 * k, 0.45) for k in range(8)]
    long_ = [(8.0, 2.0), (11.0, 1.0), (13.0, 2.0)]
    if kind == "path_follower":  # the reference goes stale: filtered stops
        return [(2.0, 2.0), (5.0, 2.0), *long_]
    return short + long_


@contextlib.contextmanager
def _pauser(stack: Stack, name: str, schedule: list[tuple[float, float]]) -> Iterator[list[float]]:
    """Pause ``name`` (SIGSTOP, then SIGCONT) on ``schedule`` in a thread; yields the pause
    lengths done. Whatever happens, the process is continued before the block exits."""
    done: list[float] = []
    stop = threading.Event()
    pid = stack.group.get(name).proc.pid

    def run() -> None:
        for t_s, length_s in schedule:
            if stop.wait(max(0.0, stack.t0 + t_s - time.monotonic())):
                return
            try:
                os.kill(pid, signal.SIGSTOP)
            except ProcessLookupError:  # it finished its run
                return
            t = time.monotonic()
            try:
                stop.wait(length_s)
            finally:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGCONT)
            done.append(time.monotonic() - t)

    thread = threading.Thread(target=run, name=f"pause-{name}", daemon=True)
    thread.start()
    try:
        yield done
    finally:
        stop.set()
        thread.join(timeout=5.0)
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)


@pytest.mark.parametrize("name", ["safety_filter", "path_follower", "sim"])
def test_a_paused_process_cannot_make_the_robot_violate(tmp_path: Path, name: str) -> None:
    schedule = _schedule(name)
    with Stack(SCENARIO, tmp_path / "st", ready_timeout_s=120.0) as st:
        with _pauser(st, name, schedule) as done:
            assert st.wait_done(st.scn.run.max_time_s + 60.0)
        rec = st.record()
    assert len(done) == len(schedule), done  # every pause happened
    assert max(done) >= 1.9
    assert rec["true_h_m"], "the world recorded no samples"
    st.say(f"{name} paused {len(done)}×: min true h {min(rec['true_h_m']):.3f} m")
    assert rec["violated"] is False
    assert min(rec["true_h_m"]) >= 0.0
    assert rec["outcome"] == "stuck"  # the spill closes the corridor
    assert rec["x_m"][-1][0] < SPILL_X_M  # stopped in front of it
    if name == "safety_filter":  # the base braked at deadlines the silent filter left
        assert rec["counts"].get("deadline", 0) >= len(schedule) // 2
