"""Stack.pause: a paused process is continued before the stack stops it; a stopping stack
starts nothing (real child processes standing in for the services)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from app.stack import Stack
from safenav.errors import SafenavError
from tests.app.standins import stand_in_stack, state, wait


@pytest.fixture
def stack(tmp_path: Path) -> Stack:
    return stand_in_stack(tmp_path / "run")


def test_stopping_the_stack_continues_a_paused_process_first(stack: Stack) -> None:
    child = stack.group.get("safety_filter")
    got: list[float] = []
    th = threading.Thread(target=lambda: got.append(stack.pause("safety_filter", 60.0)))
    th.start()
    assert wait(lambda: state(child.proc.pid) == "T")
    t = time.monotonic()
    codes = stack.stop()
    th.join(5.0)
    assert codes["safety_filter"] == 0  # it handled SIGTERM: it had been continued
    assert time.monotonic() - t < 10.0  # and did not wait for the pause (60 s)
    assert got
    assert got[0] < 60.0
    assert stack.paused() == []
    assert not stack.failed()
    with pytest.raises(SafenavError, match="stopping"):
        stack._spawn("planner")  # a stopped stack starts nothing (e.g. a late restart)
