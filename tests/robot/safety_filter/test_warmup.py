"""The warm-up: what it compiles for which filter, and what it says while it compiles."""

from __future__ import annotations

import logging
import time

import pytest

from robot.safety_filter import warmup
from robot.safety_filter.config import FilterConfig


def test_the_papers_filter_warms_up_only_its_own_kernels_and_options_every_kernel(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    ran: list[str] = []
    monkeypatch.setattr(warmup, "_exercise_paper", lambda: ran.append("paper"))
    monkeypatch.setattr(warmup, "_exercise", lambda: ran.append("all"))
    warmup.warm_up(FilterConfig())
    warmup.warm_up(FilterConfig(constraint="ball"))
    warmup.warm_up()  # python -m robot.safety_filter.warmup: everything
    assert ran == ["paper", "all", "all"]


def test_a_long_warm_up_says_it_is_compiling_and_how_long_it_takes(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setattr(warmup, "SAY_AFTER_S", 0.05)
    monkeypatch.setattr(warmup, "_exercise", lambda: time.sleep(0.3))
    monkeypatch.setattr(warmup, "_exercise_paper", lambda: None)
    with caplog.at_level(logging.WARNING, logger=warmup.__name__):
        warmup.warm_up(FilterConfig(braking=True, v_max_mps=0.5))
        warmup.warm_up(FilterConfig())  # quick: says nothing
    notices = [r.getMessage() for r in caplog.records]
    assert len(notices) == 1
    assert notices[0].startswith("compiling the filter, first run")
    assert f"about {warmup.COLD_COMPILE_S['all']} s" in notices[0]
