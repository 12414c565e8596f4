"""``localization analyze`` warns where its ε should not be trusted (issue 24, item 5), and exits
non-zero on a warning with ``--strict``; the shipped example has none."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from safenav.errors import ConfigError
from safenav.localization.analysis import analyze
from safenav.localization.cli import localization_main
from safenav.localization.readers import read_tum
from safenav.localization.trajectory import Trajectory
from safenav.localization.trust import Limits, check, rotation_se_deg

ROOT = Path(__file__).resolve().parents[3]
DATA = ROOT / "sim" / "data" / "localization"
EST, REF = DATA / "estimate.tum", DATA / "groundtruth.tum"


def _checks(ref: Trajectory, est: Trajectory, limits: Limits | None = None) -> set[str]:
    return {w.check for w in check(analyze(ref, est), limits)}


def _shifted(tr: Trajectory, dt_s: float) -> Trajectory:
    return Trajectory(tr.t_s + dt_s, tr.xyz_m, source=f"{tr.source} + {dt_s:g} s")


def test_the_shipped_example_is_trusted() -> None:
    a = analyze(read_tum(REF), read_tum(EST))
    assert check(a) == []
    assert rotation_se_deg(a) < 0.1  # 582 pairs over the room: the rotation is determined


def test_three_poses_warn_too_few_pairs_and_an_undetermined_rotation() -> None:
    """The issue's case: 3 poses, a fitted rotation of tens of degrees, ε 0.01 m."""
    est = read_tum(EST)
    three = Trajectory(est.t_s[100:103], est.xyz_m[100:103], source="three")
    a = analyze(read_tum(REF), three)
    assert a.epsilon.epsilon_m <= 0.02  # the figure that misleads
    assert a.alignment.rotation_deg > 20.0
    ws = {w.check: w for w in check(a)}
    assert set(ws) == {"too_few_pairs", "rotation_undetermined"}
    assert "only 3 associated pairs" in ws["too_few_pairs"].found
    assert "at least 100 pairs" in ws["too_few_pairs"].remedy


def test_the_estimate_as_its_own_reference_warns_identical() -> None:
    est = read_tum(EST)
    a = analyze(est, est)
    assert a.epsilon.epsilon_m == 0.0
    (w,) = check(a)
    assert w.check == "identical"
    assert "give the ground truth" in w.remedy


def test_a_reference_20_s_off_warns_few_paired() -> None:
    """382 of 582 pairs and ε = 4.56 m in the issue."""
    a = analyze(_shifted(read_tum(REF), 20.0), read_tum(EST))
    assert a.stats.n == 382
    assert a.epsilon.epsilon_m == pytest.approx(4.56)
    ws = {w.check: w for w in check(a)}
    assert "few_paired" in ws
    assert "382 of the 582 poses" in ws["few_paired"].found
    assert "the two overlap 38.1 s of 58.1 s" in ws["few_paired"].found
    assert "same clock" in ws["few_paired"].remedy


def test_bounds_on_the_fitted_rotation_and_offset_warn_only_when_given() -> None:
    """The shipped reference is a motion-capture frame (12°, 4.9 m from the map): no bound by
    default; with both in one frame a large alignment is an error the filter would see."""
    ref, est = read_tum(REF), read_tum(EST)
    assert _checks(ref, est) == set()
    tight = Limits(max_rotation_deg=5.0, max_offset_m=1.0)
    assert _checks(ref, est, tight) == {"rotation_out_of_bounds", "offset_out_of_bounds"}
    assert _checks(ref, est, Limits(max_rotation_deg=15.0, max_offset_m=5.0)) == set()
    with pytest.raises(ConfigError, match="--min-paired-fraction"):
        Limits(min_paired_fraction=1.5)


def test_strict_exits_1_on_a_warning_and_results_json_lists_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["analyze", "--estimate", str(EST), "--reference", str(EST), "--out", str(tmp_path)]
    assert localization_main(argv) == 0  # a warning, not an error
    out = capsys.readouterr().out
    assert "warning: do not trust this epsilon: the estimate and the reference are the same" in out
    doc = json.loads((tmp_path / "results.json").read_text())
    assert doc["trusted"] is False
    assert [w["check"] for w in doc["warnings"]] == ["identical"]
    assert localization_main([*argv, "--strict"]) == 1
    good = ["analyze", "--estimate", str(EST), "--reference", str(REF), "--strict"]
    assert localization_main([*good, "--out", str(tmp_path / "g")]) == 0
    assert json.loads((tmp_path / "g" / "results.json").read_text())["trusted"] is True
    assert localization_main([*good, "--max-rotation-deg", "5"]) == 1


def test_the_rotations_standard_error_grows_as_the_area_shrinks() -> None:
    """The check follows the data: the same noise over a smaller area leaves the rotation
    less determined."""
    rng = np.random.default_rng(1)
    t = np.arange(200) * 0.1
    for size_m, undetermined in ((5.0, False), (0.05, True)):
        ang = np.linspace(0, 2 * np.pi, 200)
        xyz = np.stack([size_m * np.cos(ang), size_m * np.sin(ang), np.zeros(200)], axis=1)
        noisy = xyz + np.pad(rng.normal(0, 0.02, (200, 2)), ((0, 0), (0, 1)))
        a = analyze(Trajectory(t, xyz, source="ref"), Trajectory(t, noisy, source="est"))
        assert ("rotation_undetermined" in {w.check for w in check(a)}) is undetermined
