"""One time base per replay: header stamps where every topic has them on one clock, else log
times; a mismatch between the two is said."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from safenav.errors import ConfigError
from safenav.ros2 import timebase
from safenav.ros2.timebase import Clock, TopicTimes, choose

WALL0, SIM0 = 1.78e9, 924.0


def _stamped(t_s: float) -> Any:
    sec = int(t_s)
    return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(
        sec=sec, nanosec=round((t_s - sec) * 1e9))))  # fmt: skip


def _topic(name: str, log0: float, stamp0: float | None, n: int = 50) -> TopicTimes:
    """``n`` messages 0.1 s apart, logged from ``log0``; stamped from ``stamp0`` (None: a type
    without a header)."""
    t = TopicTimes(name, "x/msg/Y")
    for k in range(n):
        msg = SimpleNamespace() if stamp0 is None else _stamped(stamp0 + 0.1 * k)
        t.add(round((log0 + 0.1 * k) * 1e9), msg)
    return t


def _clock(rtf: float = 1.0) -> Clock:
    log = WALL0 + np.arange(0, 10, 0.05)
    return Clock(log, SIM0 + (log - WALL0) * rtf)


def test_header_stamps_on_one_clock_are_the_base() -> None:
    tb = choose([_topic("/odom", WALL0, WALL0 - 0.003), _topic("/tf", WALL0, WALL0)], None)
    assert tb.kind == "header"
    assert tb.mismatch == {}
    assert "one clock" in tb.describe()


def test_a_topic_without_a_header_makes_log_times_the_base_and_the_mismatch_is_said() -> None:
    """The issue's bag: sim-time stamps (≈ 924 s), wall-clock log times (≈ 1.78e9 s), Twist."""
    pose, cmd = _topic("/amcl_pose", WALL0, SIM0), _topic("/cmd_vel", WALL0, None)
    tb = choose([cmd, pose], _clock())
    assert tb.kind == "log"
    assert tb.unstamped == ("/cmd_vel",)
    assert tb.mismatch == {"/amcl_pose": pytest.approx(WALL0 - SIM0)}
    text = tb.describe()
    assert "log times" in text
    assert "/cmd_vel (x/msg/Y) has no header" in text
    assert "1.78e+09 s behind the log times" in text
    assert "on /clock's time" in text
    # the base puts both on one clock: the pose is 0.05 s older than a command, not 1.78e9 s
    assert tb.time(round(WALL0 * 1e9), _stamped(SIM0)) == pytest.approx(WALL0)


def test_forcing_header_stamps_on_a_topic_without_them_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"--time: .*/cmd_vel \(x/msg/Y\) has no header"):
        choose([_topic("/cmd_vel", WALL0, None)], None, "header")
    forced = choose([_topic("/odom", WALL0, SIM0)], None, "log")
    assert (forced.kind, forced.forced) == ("log", True)
    assert "(--time)" in forced.describe()


def test_stamps_that_agree_with_clock_are_the_base_even_far_from_the_log_times() -> None:
    """A sim-time bag whose topics all have headers: /clock maps the log times to sim time,
    even with the simulation running slower than real time."""
    rtf = 0.9
    tb = choose(
        [_topic("/odom", WALL0, SIM0), _topic("/amcl_pose", WALL0 + 1.0, SIM0 + 1.0 * rtf)],
        _clock(rtf),
    )
    assert tb.kind == "header"
    assert tb.on_clock == {"/odom": True, "/amcl_pose": True}
    assert set(tb.mismatch) == {"/odom", "/amcl_pose"}  # far from the log times: said
    assert "agree with /clock" in tb.describe()


def test_stamps_that_disagree_with_clock_or_with_each_other_make_log_times_the_base() -> None:
    wall = _topic("/cmd_vel", WALL0, WALL0)  # a node without use_sim_time: wall stamps
    sim = _topic("/amcl_pose", WALL0, SIM0)
    tb = choose([wall, sim], _clock())
    assert tb.kind == "log"
    assert "/cmd_vel do not agree with /clock" in tb.reason
    tb = choose([wall, sim], None)  # no /clock: their offsets from the log times differ
    assert tb.kind == "log"
    assert "different clocks" in tb.reason


def test_a_zero_stamp_is_no_stamp() -> None:
    t = TopicTimes("/odom", "nav_msgs/msg/Odometry")
    t.add(10**18, _stamped(0.0))
    t.add(10**18 + 1, _stamped(5.0))
    assert not t.stamped
    assert "1 message(s) with a zero header stamp" in t.lacks()
    assert timebase.header_stamp_s(_stamped(0.0)) is None
