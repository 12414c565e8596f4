"""Aligned error statistics agree with evo's APE (translation part) to 1e-6 m.

evo is a test-only reference. Same association (nearest stamp, max_diff) and
alignment settings; SE(2) is compared with evo's projection to the xy plane
done *before* its Umeyama alignment.
"""

from __future__ import annotations

import copy
from pathlib import Path

import pytest

from safenav.localization import analyze, read_tum
from tests.safenav.localization.repeated_stamp import REPEATED_S, write_pair

pytest.importorskip("evo")
from evo.core import metrics, sync
from evo.core.trajectory import Plane
from evo.tools import file_interface

ROOT = Path(__file__).resolve().parents[3]
SHIPPED = ROOT / "sim" / "data" / "localization"
EVO = ROOT / "tests" / "data" / "evo"

CASES = [
    (SHIPPED / "groundtruth.tum", SHIPPED / "estimate.tum", "se2", False),
    (SHIPPED / "groundtruth.tum", SHIPPED / "estimate.tum", "se3", False),
    (
        EVO / "freiburg1_xyz-groundtruth.txt",
        EVO / "freiburg1_xyz-rgbdslam_drift_short.txt",
        "se3",
        False,
    ),
    (
        EVO / "freiburg1_xyz-groundtruth.txt",
        EVO / "freiburg1_xyz-rgbdslam_drift_short.txt",
        "se2",
        False,
    ),
    (EVO / "freiburg1_xyz-groundtruth.txt", EVO / "freiburg1_xyz-ORB_kf_mono.txt", "se3", True),
    (EVO / "freiburg1_xyz-groundtruth.txt", EVO / "freiburg1_xyz-ORB_kf_mono.txt", "none", True),
    (
        EVO / "freiburg1_xyz-groundtruth.txt",
        EVO / "freiburg1_xyz-rgbdslam_drift_short.txt",
        "none",
        False,
    ),
]


def _evo_ape(ref_f: Path, est_f: Path, mode: str, scale: bool, max_diff: float) -> dict[str, float]:
    ref = file_interface.read_tum_trajectory_file(str(ref_f))
    est = file_interface.read_tum_trajectory_file(str(est_f))
    ref, est = sync.associate_trajectories(ref, est, max_diff=max_diff)
    est = copy.deepcopy(est)
    if mode == "se2":
        ref.project(Plane.XY)
        est.project(Plane.XY)
    if mode != "none" or scale:
        est.align(ref, correct_scale=scale, correct_only_scale=scale and mode == "none")
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    st = ape.get_all_statistics()
    st["n"] = float(len(ape.error))
    return st


@pytest.mark.parametrize(
    ("ref_f", "est_f", "mode", "scale"),
    CASES,
    ids=[f"{c[1].stem}-{c[2]}{'-scale' if c[3] else ''}" for c in CASES],
)
def test_matches_evo_ape(ref_f: Path, est_f: Path, mode: str, scale: bool) -> None:
    ours = analyze(
        read_tum(ref_f),
        read_tum(est_f),
        max_diff_s=0.01,
        align_mode=mode,  # type: ignore[arg-type]
        with_scale=scale,
    )
    theirs = _evo_ape(ref_f, est_f, mode, scale, 0.01)
    assert ours.stats.n == theirs["n"]
    assert abs(ours.stats.rmse_m - theirs["rmse"]) <= 1e-6
    assert abs(ours.stats.max_m - theirs["max"]) <= 1e-6
    assert abs(ours.stats.mean_m - theirs["mean"]) <= 1e-6
    assert abs(ours.stats.median_m - theirs["median"]) <= 1e-6


@pytest.mark.parametrize("mode", ["se2", "se3"])
@pytest.mark.parametrize("swap", [False, True], ids=["gt-longer", "estimate-as-reference"])
def test_repeated_timestamps_are_read_and_paired_as_evo_does(
    tmp_path: Path, mode: str, swap: bool
) -> None:
    """Ground truth with repeated stamps (freiburg2_desk's structure): same APE as evo."""
    ref_f, est_f = write_pair(tmp_path)
    if swap:  # the file with more repeats as the base of the association
        ref_f, est_f = est_f, ref_f
    ref, est = read_tum(ref_f), read_tum(est_f)
    assert ref.duplicates.size
    assert est.duplicates.size
    assert REPEATED_S in ref.t_s[ref.duplicates] or REPEATED_S in est.t_s[est.duplicates]
    ours = analyze(ref, est, max_diff_s=0.01, align_mode=mode)  # type: ignore[arg-type]
    theirs = _evo_ape(ref_f, est_f, mode, False, 0.01)
    assert ours.stats.n == theirs["n"]
    for key in ("rmse", "max", "mean", "median"):
        assert abs(getattr(ours.stats, f"{key}_m") - theirs[key]) <= 1e-6, key


def test_equal_lengths_use_evos_base(tmp_path: Path) -> None:
    """With as many poses on both sides evo pairs from the estimate; so does the analysis."""
    ref_f, est_f = write_pair(tmp_path)
    est = read_tum(est_f)
    ref_all = read_tum(ref_f)
    keep = slice(0, len(est))
    short = tmp_path / "gt_short.txt"
    rows = [r for r in ref_f.read_text().splitlines() if not r.startswith("#")]
    short.write_text("\n".join(rows[keep]) + "\n")
    assert len(read_tum(short)) == len(est) < len(ref_all)
    ours = analyze(read_tum(short), est, max_diff_s=0.02, align_mode="se3")
    theirs = _evo_ape(short, est_f, "se3", False, 0.02)
    assert ours.stats.n == theirs["n"]
    assert abs(ours.stats.rmse_m - theirs["rmse"]) <= 1e-6
