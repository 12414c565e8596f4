"""The launcher's live status line: where each robot is, how far its goal, how much is done."""

from __future__ import annotations

import pytest

from app.monitor import Monitor, progress, remaining_m, status_line
from safenav.messages import FilterMode, FilterStatus, Path, TruePose, WorldStatus, encode


def _pose(m: Monitor, x: float, y: float) -> None:
    m.on_true_pose("k", encode(TruePose(x_m=x, y_m=y)))


def test_the_rest_of_a_path_is_measured_from_its_point_nearest_the_robot() -> None:
    path = [(0.0, 0.0), (4.0, 0.0), (4.0, 3.0)]
    assert remaining_m((0.0, 0.0), path) == pytest.approx(7.0)
    assert remaining_m((1.0, 0.5), path) == pytest.approx(6.0)  # projected onto (1, 0)
    assert remaining_m((5.0, 2.0), path) == pytest.approx(1.0)  # nearest (4, 2)
    assert remaining_m((9.0, 9.0), path) == pytest.approx(0.0)  # past the end
    assert remaining_m((1.0, 1.0), [(4.0, 5.0)]) == pytest.approx(5.0)
    assert remaining_m((1.0, 1.0), []) == 0.0


def test_progress_is_the_way_driven_over_the_whole_way_and_survives_a_replan() -> None:
    m = Monitor(goal=(4.0, 3.0))
    assert progress(m) is None  # no pose yet
    m.on_path("k", encode(Path(poses=[(0.0, 0.0), (4.0, 0.0), (4.0, 3.0)], plan_id=1)))
    _pose(m, 0.0, 0.0)
    _pose(m, 2.0, 0.0)
    where = progress(m)
    assert where is not None
    xy, to_goal, done = where
    assert xy == (2.0, 0.0)
    assert to_goal == pytest.approx((2.0**2 + 3.0**2) ** 0.5)
    assert done == pytest.approx(2.0 / 7.0)
    # a replan from where the robot is: the way driven stays, the rest is the new path's
    m.on_path("k", encode(Path(poses=[(2.0, 0.0), (4.0, 3.0)], plan_id=2)))
    _, _, done = progress(m) or (None, None, None)
    assert done == pytest.approx(2.0 / (2.0 + 13.0**0.5))
    _pose(m, 4.0, 3.0)
    _, to_goal, done = progress(m) or (None, None, None)
    assert to_goal == pytest.approx(0.0)
    assert done == pytest.approx(1.0)


def test_the_status_line_shows_position_goal_distance_progress_and_the_filter() -> None:
    m = Monitor(goal=(9.0, 4.8))
    line = status_line(m, 1.0)
    assert "goal" not in line  # nothing heard yet
    _pose(m, 1.0, 1.0)
    _pose(m, 1.5, 1.0)
    m.on_world("k", encode(WorldStatus(t_s=3.0, min_distance_m=0.8)))
    m.on_filter("k", encode(FilterStatus(mode=FilterMode.FILTERING, h_m=0.4, field_version=2)))
    line = status_line(m, 3.2)
    assert "x ( 1.50,  1.00)" in line
    assert "goal  8.41 m" in line  # hypot(7.5, 3.8)
    assert "%" in line
    assert "filtering" in line
    assert "v2" in line
    no_goal = Monitor()
    _pose(no_goal, 2.0, 2.0)
    assert "x ( 2.00,  2.00)" in status_line(no_goal, 0.0)
    assert "goal" not in status_line(no_goal, 0.0)
