"""Planar TF: map→odom ∘ odom→base_link at a command's time, as Nav2 composes the pose."""

from __future__ import annotations

import math

import pytest

from safenav.ros2.tf import PlanarTf, compose


def test_compose_rotates_the_child_into_the_parent() -> None:
    x, y, yaw = compose((1.0, 2.0, math.pi / 2), (1.0, 0.0, 0.1))
    assert (x, y) == pytest.approx((1.0, 3.0))
    assert yaw == pytest.approx(math.pi / 2 + 0.1)


def test_pose_interpolates_odometry_and_holds_localization() -> None:
    tf = PlanarTf()
    tf.add("map", "odom", 10.0, (1.0, 0.0, 0.0))  # one AMCL correction
    tf.add("odom", "base_link", 10.0, (0.0, 0.0, 0.0))
    tf.add("odom", "base_link", 10.1, (0.02, 0.0, 0.2))
    p = tf.pose(10.05, localization_hold_s=2.0, odom_gap_s=0.25)
    assert p is not None
    assert p == pytest.approx((1.01, 0.0, 0.1))
    assert tf.pose(9.9, localization_hold_s=2.0, odom_gap_s=0.25) is None  # before any TF
    # the correction is held for 2 s, odometry for one gap past its last sample
    assert tf.pose(10.3, localization_hold_s=2.0, odom_gap_s=0.25) is not None
    assert tf.pose(10.4, localization_hold_s=2.0, odom_gap_s=0.25) is None
    tf.add("odom", "base_link", 13.0, (0.5, 0.0, 0.0))
    assert tf.pose(12.5, localization_hold_s=2.0, odom_gap_s=0.25) is None  # stale map→odom


def test_yaw_interpolates_the_short_way_and_gaps_are_not_bridged() -> None:
    tf = PlanarTf()
    tf.add("odom", "base_link", 0.0, (0.0, 0.0, math.pi - 0.1))
    tf.add("odom", "base_link", 1.0, (0.0, 0.0, -math.pi + 0.1))
    v = tf.lookup("odom", "base_link", 0.5, max_gap_s=2.0, hold_s=0.1)
    assert v is not None
    assert abs(abs(v[2]) - math.pi) < 1e-9
    assert tf.lookup("odom", "base_link", 0.5, max_gap_s=0.5, hold_s=0.1) is None
