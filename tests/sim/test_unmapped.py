"""The unmapped-obstacles campaign counts violations against what the map does not show."""

from __future__ import annotations

from pathlib import Path

import pytest

from sim.experiments import unmapped
from sim.experiments.robot import filter_for
from sim.scenario import builtin_scenario, load_scenario


def test_scan_configurations_read_the_lidar_and_the_others_do_not() -> None:
    scn = load_scenario(builtin_scenario("fig1_person"))
    assert filter_for(scn, "robust").sources == []
    (src,) = filter_for(scn, "certified+scan").sources
    assert src.name == "scan"
    assert filter_for(scn, "certified+scan").braking
    robot_fig7 = load_scenario(builtin_scenario("robot_fig7"))
    with pytest.raises(Exception, match="lidar"):
        filter_for(robot_fig7, "robust+scan")


def test_the_campaign_counts_obstacle_violations_and_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    doc = unmapped.main("aisle_pallet", tmp_path, runs=2, workers=1,
                        configs=["robust", "robust+scan"])  # fmt: skip
    rows = {r["config"]: r for r in doc["summary"]}
    assert rows["robust"]["obstacle_violation_runs"] == 2  # drives into the pallet
    assert rows["robust+scan"]["obstacle_violation_runs"] == 0
    assert rows["robust+scan"]["min_obstacle_h_m"]["min"] > 0.0
    assert (tmp_path / "unmapped.png").stat().st_size > 10_000
    assert "viol. obstacle" in capsys.readouterr().out
    again = unmapped.main("aisle_pallet", tmp_path, runs=2, workers=1,
                          configs=["robust", "robust+scan"])  # fmt: skip
    assert again["runs_total"] == 4  # nothing run twice
