"""The driver and the stack continue every process they paused and stop every hog they
started, also when the run fails (real child processes standing in for the services)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from app.chaos.driver import Driver
from app.chaos.schedule import schedule_of
from app.stack import Stack
from tests.app.standins import stand_in_stack, state, wait


@pytest.fixture
def stack(tmp_path: Path) -> Stack:
    return stand_in_stack(tmp_path / "run")


def test_a_failing_run_continues_what_it_paused_and_stops_its_hog(stack: Stack) -> None:
    sched = schedule_of(
        {
            "events": [
                {"kind": "pause", "t_s": 0.1, "target": "safety_filter", "duration_s": 2.0},
                {"kind": "pause", "t_s": 0.2, "target": "planner", "duration_s": 2.0},
                {"kind": "cpu_hog", "t_s": 0.0, "duration_s": 30.0},
                {"kind": "pause", "t_s": 30.0, "target": "sim", "duration_s": 1.0},
            ]
        },
        source="test",
    )
    pids = {n: stack.group.get(n).proc.pid for n in ("safety_filter", "planner")}
    driver = Driver(sched, cores=[0])

    def failing_run() -> None:
        with driver.attach(stack):
            assert wait(lambda: len(stack.paused()) == 2), "both pauses began"
            assert wait(lambda: {state(p) for p in pids.values()} == {"T"})
            assert driver._hogs is not None
            hogs = driver._hogs
            assert wait(lambda: any(c.name.startswith("cpu_hog") for c in hogs.children))
            hog = hogs.children[0].proc.pid
            assert wait(lambda: os.sched_getaffinity(hog) == {0})  # pinned to its one core
            raise RuntimeError("the run failed")  # e.g. a service died mid-run

    try:
        with pytest.raises(RuntimeError, match="the run failed"):
            failing_run()
        assert stack.paused() == []
        assert {state(p) for p in pids.values()} <= {"S", "R"}  # continued, running
        assert driver._hogs is not None
        assert driver._hogs.children == []  # the hog was stopped (and reaped)
        out = driver.outcomes
        assert out[0]["fired"] is True
        assert 0.0 < out[0]["paused_s"] < 2.0  # cut short when the run ended
        assert out[2]["core"] == 0
        assert out[2]["ran_s"] < 30.0
        assert out[3]["fired"] is False  # its time never came
    finally:
        codes = stack.stop()
    assert codes == {"safety_filter": 0, "planner": 0}  # SIGTERM handled: they ran again
