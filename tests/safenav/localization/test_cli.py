"""``safenav localization analyze`` on the shipped example reproduces the paper's numbers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from safenav.localization.cli import localization_main

ROOT = Path(__file__).resolve().parents[3]
EX = ROOT / "sim" / "data" / "localization"


def test_shipped_example_gives_paper_numbers(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = localization_main(
        [
            "analyze",
            "--estimate",
            str(EX / "estimate.tum"),
            "--reference",
            str(EX / "groundtruth.tum"),
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "SE(2) Umeyama" in out
    assert "recommended epsilon: 0.25 m" in out
    res = json.loads((tmp_path / "results.json").read_text())
    for key in ("rmse_m", "mean_m", "median_m", "p95_m", "p99_m", "max_m", "epsilon_m", "n_pairs"):
        assert key in res
    assert res["epsilon_m"] == pytest.approx(0.25)
    assert 0.23 <= res["max_m"] <= 0.25  # one excursion near 25 cm
    assert res["fraction_above"]["0.15"] < 0.05  # mostly 0–15 cm
    assert res["p95_m"] < 0.15
    assert (tmp_path / "localization.png").stat().st_size > 10_000
    header = (tmp_path / "error_series.csv").read_text().splitlines()[0]
    assert header == "t_s,ex_m,ey_m"


def test_epsilon_options_add_margin_and_latency(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = localization_main(
        [
            "analyze",
            "--estimate",
            str(EX / "estimate.tum"),
            "--reference",
            str(EX / "groundtruth.tum"),
            "--quantile",
            "0.95",
            "--margin-m",
            "0.05",
            "--vmax-mps",
            "0.5",
            "--latency-s",
            "0.1",
            "--round-m",
            "0",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 0
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["epsilon_m"] == pytest.approx(res["p95_m"] + 0.05 + 0.05)


def test_bad_input_is_one_line_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "est.tum"
    bad.write_text("1 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n")
    rc = localization_main(
        ["analyze", "--estimate", str(bad), "--reference", str(EX / "groundtruth.tum")]
    )
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert str(bad) in err
    assert "line 2" in err
    far = tmp_path / "far.tum"
    far.write_text("".join(f"{k} 0 0 0 0 0 0 1\n" for k in range(10)))
    assert (
        localization_main(
            ["analyze", "--estimate", str(far), "--reference", str(EX / "groundtruth.tum")]
        )
        == 2
    )
    assert "no overlap in time" in capsys.readouterr().err


def test_repeated_timestamps_are_reported_and_the_series_stays_usable(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sim.error_models import fit_ou, load_error_series
    from tests.safenav.localization.repeated_stamp import write_pair

    ref, est = write_pair(tmp_path)
    argv = ["analyze", "--estimate", str(est), "--reference", str(ref)]
    assert localization_main([*argv, "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "reference: 2 repeated timestamp(s) at line 61 (t = 1311868229.576000)" in out
    assert "estimate: 1 repeated timestamp(s)" in out
    assert "each repeated pose is kept as a pose of its own, as evo does" in out
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    assert res["duplicate_stamps"]["reference"]["count"] == 2
    assert res["duplicate_stamps"]["estimate"]["count"] == 1
    t, e = load_error_series(tmp_path / "out" / "error_series.csv")
    fit_ou(t, e)  # the simulator's fit needs strictly increasing times
