"""The look-ahead follower steers toward the path and stops at the goal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.path_follower.core import FollowerParams, PathFollower
from safenav.errors import ConfigError


def test_heads_for_the_carrot_at_cruise_speed() -> None:
    f = PathFollower(np.array([[0.0, 0.0], [10.0, 0.0]]), FollowerParams(lookahead_m=1.0))
    vx, vy = f.command(0.0, -1.0)
    assert math.hypot(vx, vy) == pytest.approx(0.5)
    assert vx == pytest.approx(vy)  # carrot at (1, 0): 45° toward the path


def test_progress_never_jumps_back_to_an_earlier_segment() -> None:
    # a hairpin: the first leg passes close to the second
    path = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 0.4], [0.0, 0.4]])
    f = PathFollower(path, FollowerParams(lookahead_m=0.5, search_window_m=2.0))
    for x in np.linspace(0.0, 4.0, 20):
        f.command(float(x), 0.05)
    s = f.progress_m
    assert s == pytest.approx(4.0, abs=0.05)
    f.command(1.0, 0.35)  # near the return leg, but that is ahead of the window
    assert f.progress_m >= s


def test_slows_near_and_stops_at_the_goal() -> None:
    f = PathFollower(np.array([[0.0, 0.0], [1.0, 0.0]]), FollowerParams(goal_tolerance_m=0.1))
    v_near = math.hypot(*f.command(0.8, 0.0))
    assert v_near == pytest.approx(0.2)
    assert f.command(0.95, 0.0) == (0.0, 0.0)
    assert f.reached(0.95, 0.0)


def test_nan_pose_gives_zero_and_bad_params_name_the_field() -> None:
    f = PathFollower(np.array([[0.0, 0.0], [1.0, 0.0]]), FollowerParams())
    assert f.command(math.nan, 0.0) == (0.0, 0.0)
    with pytest.raises(ConfigError, match=r"follower\.lookahead_m"):
        FollowerParams(lookahead_m=-1.0)
    with pytest.raises(ConfigError, match="path"):
        PathFollower(np.array([[0.0, math.inf]]), FollowerParams())


def test_progress_at_the_very_end_of_the_path_does_not_index_past_it() -> None:
    f = PathFollower(
        np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]), FollowerParams(goal_tolerance_m=0.05)
    )
    f.progress_m = f.length_m  # e.g. after a replan, not yet within the goal tolerance
    assert f.project(1.2, 0.9) == pytest.approx(f.length_m)
    vx, vy = f.command(1.2, 0.8)
    assert math.isfinite(vx)
    assert math.isfinite(vy)


def test_a_single_point_path_commands_toward_it() -> None:
    f = PathFollower(np.array([[2.0, 0.0]]), FollowerParams())
    vx, vy = f.command(0.0, 0.0)
    assert vx > 0
    assert vy == 0.0


def test_progress_check_skips_the_part_of_the_path_the_robot_cannot_follow() -> None:
    path = np.array([[0.0, 0.0], [10.0, 0.0]])
    params = FollowerParams(lookahead_m=0.5, blocked_time_s=3.0, blocked_distance_m=0.05)
    f = PathFollower(path, params)
    # held at x = 2 m (e.g. by the safety filter) while the carrot stays ahead
    for k in range(29):
        f.command(2.0, 0.0, 0.1 * k)
    assert f.skips == 0
    assert f.progress_m == pytest.approx(2.0)
    f.command(2.0, 0.01, 3.0)  # 3 s within 5 cm: one look-ahead skipped
    assert f.skips == 1
    assert f.progress_m == pytest.approx(2.5, abs=1e-9)
    for k in range(1, 61):  # still held: one more skip every 3 s
        f.command(2.0, 0.0, 3.0 + 0.1 * k)
    assert f.skips == 3
    assert f.progress_m == pytest.approx(3.5, abs=1e-9)
    # moving again: no more skips, and the carrot is ahead of the skipped part
    ux, _ = f.command(2.0, 0.0, 9.1)
    assert ux == pytest.approx(0.5)  # carrot at 4.0 m
    for k in range(1, 50):
        f.command(2.0 + 0.05 * k, 0.0, 9.1 + 0.1 * k)
    assert f.skips == 3


def test_progress_check_is_off_by_default_and_without_time() -> None:
    path = np.array([[0.0, 0.0], [4.0, 0.0]])
    f = PathFollower(path, FollowerParams(lookahead_m=0.5))
    g = PathFollower(path, FollowerParams(lookahead_m=0.5, blocked_time_s=1.0))
    for k in range(100):
        f.command(1.0, 0.0, 0.1 * k)
        g.command(1.0, 0.0)  # no time given: no check
    assert f.skips == g.skips == 0
    assert f.progress_m == g.progress_m == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("name", "value"),
    [("blocked_time_s", 0.0), ("blocked_time_s", math.inf), ("blocked_distance_m", -1.0)],
)
def test_progress_check_settings_are_validated(name: str, value: float) -> None:
    with pytest.raises(ConfigError, match=name):
        FollowerParams(**{name: value})


def test_the_node_configs_defaults_are_the_followers() -> None:
    from robot.path_follower.config import FollowerConfig

    assert FollowerConfig().params == FollowerParams()
