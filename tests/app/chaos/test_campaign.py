"""The chaos campaign without stacks: plans, replay's plan, bad input, the table, the figure."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from shapely.geometry import box

from app import cli
from app.chaos import analysis, campaign, report
from app.chaos.schedule import KINDS
from safenav.errors import ConfigError
from safenav.messages import FilterMode, FilterStatus
from sim.scenario import SCENARIO_DIR

CORRIDOR = SCENARIO_DIR / "net_corridor_certified.yaml"


def test_a_plan_is_the_seeds_and_replay_finds_the_same_one(tmp_path: Path) -> None:
    plan = campaign.plan_run(CORRIDOR, campaign.CERTIFIED, 5)
    assert plan == campaign.plan_run(CORRIDOR, campaign.CERTIFIED, 5)
    assert plan.schedule != campaign.plan_run(CORRIDOR, campaign.CERTIFIED, 6).schedule
    assert plan.run_id == "net_corridor_certified/ball+braking/seed0005"
    # by its folder (plan.json is written before the run starts)
    folder = tmp_path / "runs" / plan.run_id
    folder.mkdir(parents=True)
    (folder / "plan.json").write_text(json.dumps(plan.model_dump(mode="json")))
    for target in (str(folder), plan.run_id):
        again, rec = campaign.find_run(target, tmp_path)
        assert again == plan
        assert rec is None  # not finished
    # by its id in runs.jsonl (the record carries the plan)
    other = tmp_path / "other"
    other.mkdir()
    rec = {**plan.model_dump(mode="json"), "run_id": plan.run_id, "outcome": "reached"}
    (other / "runs.jsonl").write_text(json.dumps(rec) + "\n")
    again, found = campaign.find_run(plan.run_id, other)
    assert again == plan
    assert found == rec
    with pytest.raises(ConfigError, match="--replay: no run folder"):
        campaign.find_run("net_corridor_certified/ball+braking/seed0099", other)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["no_such_scenario"], "no shipped scenario 'no_such_scenario'"),
        (["net_corridor_certified", "--runs", "0"], "--runs: must be >= 1 (got 0)"),
        (["net_corridor_certified", "--kinds", "pause", "flood"], "kinds must be among"),
        (["net_corridor_certified", "--schedule", "missing.yaml"], "--schedule: no such file"),
        (["net_corridor_certified", "--configs", "fast"], "unknown configuration"),
        (["net_corridor_certified", "--events", "3", "1"], "events: needs (min, max)"),
        (["net_corridor_certified", "--replay", "x/y/seed0001"], "--replay: takes no scenario"),
    ],
)
def test_bad_input_fails_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    out = tmp_path / "chaos"
    assert cli.main(["experiment", "chaos", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("safenav: error: ")
    assert message in err
    assert not (out / "runs").exists()
    assert not (out / "runs.jsonl").exists()


def test_chaos_options_belong_to_the_chaos_experiment(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["experiment", "robot", "--schedule", "filter_pauses"]) == 2
    assert "--schedule: for the chaos experiment only" in capsys.readouterr().err
    assert cli.main(["experiment", "robot", "robot_fig7", "fig1_room"]) == 2
    assert "robot takes one scenario (got 2)" in capsys.readouterr().err


def test_other_settings_in_the_same_folder_are_refused(tmp_path: Path) -> None:
    (tmp_path / "campaign.json").write_text(
        json.dumps(campaign._settings([campaign.CERTIFIED], None, ["pause"], (1, 2)))
    )
    with pytest.raises(ConfigError, match=r"other settings \(kinds: \['pause'\]"):
        campaign.campaign([CORRIDOR], tmp_path, runs=1, max_new=0, echo=False)
    doc = campaign.campaign(
        [CORRIDOR], tmp_path, runs=1, kinds=["pause"], events=(1, 2), max_new=0, echo=False
    )
    assert doc["runs_total"] == 0  # the same settings: nothing to refuse (and none run)


def _rec(kinds: list[str], *, h: float, z_ok: bool = True, z_late: bool = False) -> dict[str, Any]:
    events = [
        {"kind": k, "target": "safety_filter", "fired": True, "max_cmd_gap_s": 0.1 * (i + 1),
         "stops": 2} for i, k in enumerate(kinds)
    ] + [{"kind": "restart", "target": "planner", "fired": False}]  # fmt: skip
    return {
        "outcome": "violated" if h < 0 else "reached",
        "true_violation": h < 0,
        "min_true_h_m": h,
        "zone_assumption_ok": z_ok,
        "zone_assumption_ok_delivered": not z_late,
        "events": events,
        "stale_entries": 1,
    }


def test_the_table_counts_each_kind_that_fired_and_excuses_only_broken_z(tmp_path: Path) -> None:
    recs = [
        _rec(["pause", "netem"], h=-0.02),  # a violation, (Z) held: counted against both
        _rec(["pause"], h=-0.05, z_ok=False),  # (Z) broken at the report: excused
        _rec(["cpu_hog"], h=-0.01, z_late=True),  # (Z) held at report, not at delivery
        _rec([], h=0.3),  # nothing fired
    ]
    rows = {r["kind"]: r for r in report.per_kind(recs)}
    assert list(rows) == [*KINDS, "none", "all"]
    assert rows["pause"]["runs"] == 2
    assert rows["pause"]["violations"] == 2
    assert rows["pause"]["z_excused"] == 1
    assert rows["pause"]["violations_z_ok"] == 1
    assert rows["pause"]["min_true_h_m"] == -0.05
    assert rows["netem"]["max_cmd_gap_s"] == 0.2
    assert rows["cpu_hog"]["z_late"] == 1
    assert rows["restart"]["runs"] == 0  # it never fired
    assert rows["none"]["runs"] == 1
    assert rows["all"]["violations_z_ok"] == 1  # the late one: the fault delayed the report
    assert rows["all"]["stops"] == 8
    targets = {r["kind"]: r for r in report.per_target(recs)}
    assert set(targets) == {"pause safety_filter", "netem safety_filter", "cpu_hog safety_filter"}
    text = report.table(report.per_kind(recs))
    assert text.splitlines()[2].startswith("pause")
    assert "| pause | 2 | 2 | 2 | 1 | 1 |" in report.markdown(report.per_kind(recs))
    png = report.figure(recs, tmp_path / "chaos.png", watchdog_s=0.5)
    assert png.stat().st_size > 10_000


def test_a_robot_in_a_zone_before_it_reached_the_filter_breaks_z_at_delivery() -> None:
    zone = SimpleNamespace(polygon=box(3.6, 0.9, 4.4, 2.1))
    t = np.linspace(0.0, 10.0, 101)
    x = np.column_stack((1.0 + 0.7 * t, np.full_like(t, 1.5)))  # through the zone at 3.7 s
    kw = {"zones": [zone], "appear_s": [1.8], "gamma_m": 0.29}
    # told at 8.4 s, when the robot had crossed it (its margin then looks fine)
    assert analysis.inside_before_delivery(t, x, delivered_s=[8.4], **kw)
    assert analysis.inside_before_delivery(t, x, delivered_s=[None], **kw)  # never told
    assert not analysis.inside_before_delivery(t, x, delivered_s=[2.0], **kw)  # told in time


def _status(mode: FilterMode, version: int | None, stops: int) -> FilterStatus:
    return FilterStatus(mode=mode, field_version=version, counts={"stops": stops})


def test_analysis_reads_gaps_modes_and_when_a_zone_reached_the_filter() -> None:
    rx = [0.0, 0.1, 0.2, 0.9, 1.0]  # a 0.7 s silence from 0.2 s
    assert analysis.max_gap_in(rx, 0.0, 5.0) == pytest.approx(0.7)
    assert analysis.max_gap_in(rx, 0.5, 0.6) == pytest.approx(0.7)  # it spans the window
    assert analysis.max_gap_in(rx, 0.95, 2.0) == pytest.approx(0.1)
    f, s = FilterMode.FILTERING, FilterMode.STALE_POSE
    sts = [(0.0, _status(f, 1, 0)), (1.0, _status(s, 1, 3)), (1.1, _status(s, 1, 4)),
           (1.2, _status(f, 1, 4)), (2.0, _status(f, 7, 4)), (3.0, _status(s, 7, 6))]  # fmt: skip
    assert analysis.mode_entries(sts) == {"stale_pose": 2}
    assert analysis.counter_delta(sts, "stops", 0.5, 1.5) == 4
    assert analysis.zone_delivery_s(sts, [1.5, 2.5]) == [2.0, None]
    world = {"time_s": 10.0, "t_s": [0.5, 1.0, 1.5, 2.0], "true_h_m": [0.4, 0.3, 0.2, 0.1],
             "cmd_rx_t_s": rx}  # fmt: skip
    ev = {"planned_t_s": 0.4, "planned_end_s": 0.6, "fired": True, "fired_t_s": 0.5,
          "ended_t_s": 0.6}  # fmt: skip
    got = analysis.event_effects(ev, world, sts, settle_s=1.0)
    assert got["fired"] is True
    assert got["max_cmd_gap_s"] == pytest.approx(0.7)
    assert got["min_true_h_m"] == 0.2  # ticks from 0.5 s to 1.6 s
    assert got["modes"] == ["stale_pose"]
    late = {"planned_t_s": 12.0, "planned_end_s": 13.0, "by": "bus"}
    assert analysis.event_effects(late, world, sts) == {"fired": False}  # after the run ended
