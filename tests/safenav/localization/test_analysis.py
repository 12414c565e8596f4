"""Association, Umeyama alignment, statistics and ε behave as documented."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safenav.errors import ConfigError, TrajectoryError
from safenav.localization import EpsilonRule, Trajectory, analyze, associate, umeyama
from safenav.localization.stats import recommend_epsilon


def _rot3(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_umeyama_recovers_a_known_similarity() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 3))
    r_true = _rot3(0.7) @ np.array([[1, 0, 0], [0, 0.8, -0.6], [0, 0.6, 0.8]])
    y = 2.5 * x @ r_true.T + np.array([1.0, -2.0, 0.5])
    r, t, c = umeyama(x, y, with_scale=True)
    assert r == pytest.approx(r_true, abs=1e-12)
    assert t == pytest.approx([1.0, -2.0, 0.5], abs=1e-12)
    assert c == pytest.approx(2.5)
    r2, _, c2 = umeyama(x[:, :2], y[:, :2] / 2.5, with_scale=False)
    assert c2 == 1.0
    assert np.linalg.det(r2) == pytest.approx(1.0)


def test_se2_alignment_removes_a_frame_change_exactly() -> None:
    t = np.arange(100) * 0.1
    xy = np.column_stack([np.cos(t), np.sin(2 * t), np.zeros_like(t)])
    ref_xyz = xy @ _rot3(0.3).T + np.array([4.0, -1.0, 0.31])
    a = analyze(Trajectory(t, ref_xyz), Trajectory(t + 0.002, xy), align_mode="se2")
    assert a.stats.max_m < 1e-12
    assert a.error_m.shape == (100, 2)
    assert "SE(2)" in a.alignment.describe()


def test_association_pairs_nearest_within_max_diff() -> None:
    ref = Trajectory(np.arange(0.0, 1.0, 0.01), np.zeros((100, 3)))
    est = Trajectory(np.array([0.104, 0.5, 0.7049, 2.0]), np.zeros((4, 3)))
    assoc = associate(ref, est, max_diff_s=0.005)
    assert assoc.i_est.tolist() == [0, 1, 2]  # 2.0 s has no partner
    assert assoc.i_ref.tolist() == [10, 50, 70]


def test_no_overlap_and_too_few_pairs_are_explained() -> None:
    ref = Trajectory(np.arange(10.0), np.zeros((10, 3)), source="gt.tum")
    late = Trajectory(np.arange(100.0, 110.0), np.zeros((10, 3)), source="est.tum")
    with pytest.raises(TrajectoryError, match=r"no overlap in time: est\.tum spans"):
        associate(ref, late)
    off = Trajectory(np.arange(10.0) + 0.5, np.zeros((10, 3)), source="est.tum")
    with pytest.raises(
        TrajectoryError, match=r"too few associated poses: 0 pairs between est\.tum"
    ):
        associate(ref, off, max_diff_s=0.01)


def test_trajectory_rejects_nan_and_unsorted() -> None:
    with pytest.raises(TrajectoryError, match="pose 1: NaN"):
        Trajectory(np.array([0.0, 1.0]), np.array([[0, 0, 0], [np.nan, 0, 0]]), source="m")
    with pytest.raises(TrajectoryError, match="pose 2: timestamps go backwards"):
        Trajectory(np.array([0.0, 1.0, 0.5]), np.zeros((3, 3)), source="m")
    assert Trajectory(np.array([0.0, 1.0, 1.0]), np.zeros((3, 3))).duplicates.tolist() == [2]


def test_statistics_and_epsilon_rule() -> None:
    r = np.linspace(0.0, 0.2, 201)
    rec = recommend_epsilon(r, EpsilonRule())
    assert rec.epsilon_m == pytest.approx(0.2)
    rec = recommend_epsilon(
        r, EpsilonRule(quantile=0.5, margin_m=0.02, v_max_mps=0.5, latency_s=0.1)
    )
    assert rec.raw_m == pytest.approx(0.1 + 0.02 + 0.05)
    assert rec.epsilon_m == pytest.approx(0.17)
    assert recommend_epsilon(r + 0.0001, EpsilonRule()).epsilon_m == pytest.approx(0.21)
    with pytest.raises(ConfigError, match="quantile"):
        EpsilonRule(quantile=1.5)
