"""``safenav experiment chaos``: one short run of the real stack under a reduced schedule,
recorded with its schedule and what each event did, then resumed (nothing left to run)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.chaos import campaign
from app.chaos.schedule import load_schedule
from sim.experiments import monte_carlo
from sim.scenario import SCENARIO_DIR

pytestmark = [pytest.mark.network, pytest.mark.slow, pytest.mark.timeout(600)]

SCHEDULE = """\
events:
  - {kind: cpu_hog, t_s: 1.0, duration_s: 2.0}
  - {kind: partition, t_s: 1.0, target: planner, duration_s: 1.5}
  - {kind: netem, t_s: 1.0, target: safety_filter, key_expr: safenav/r1/pose/estimate,
     direction: in, delay_s: 0.05, drop_p: 0.1, duration_s: 3.0}
  - {kind: pause, t_s: 2.5, target: safety_filter, duration_s: 0.6}
"""


def test_a_short_chaos_campaign_records_its_run_and_resumes(tmp_path: Path) -> None:
    sched_file = tmp_path / "reduced.yaml"
    sched_file.write_text(SCHEDULE)
    out = tmp_path / "chaos"
    corridor = SCENARIO_DIR / "net_corridor_certified.yaml"
    kw = {"runs": 1, "schedule": str(sched_file), "start_delay_s": 8.0, "echo": False}
    doc = campaign.campaign([corridor], out, **kw)  # type: ignore[arg-type]
    recs = monte_carlo.read_runs(out / "runs.jsonl")
    assert len(recs) == 1
    rec = recs[0]
    assert rec["run_id"] == "net_corridor_certified/ball+braking/seed0000"
    assert rec["schedule"] == load_schedule(sched_file).model_dump(mode="json")
    assert rec["filter_config"]["constraint"] == "ball"
    assert rec["filter_config"]["braking"] is True
    assert rec["plant"]["model"] == "first_order_lag"
    assert rec["outcome"] != "error", rec.get("error")
    events = {e["kind"]: e for e in rec["events"]}
    assert all(e["fired"] for e in events.values())
    pause = events["pause"]
    assert pause["paused_s"] == pytest.approx(0.6, abs=0.1)
    assert pause["max_cmd_gap_s"] >= 0.5  # the world heard nothing while the filter was stopped
    assert events["cpu_hog"]["exit"] == 0  # it ran its time and ended by itself
    assert rec["max_cmd_gap_s"] >= pause["max_cmd_gap_s"]
    folder = out / "runs" / rec["run_id"]
    assert json.loads((folder / "plan.json").read_text())["schedule"] == rec["schedule"]
    assert (folder / "logs" / "safety_filter.log").is_file()
    assert (folder / "logs" / "chaos" / "cpu_hog.1.log").is_file()
    assert (out / "chaos.png").stat().st_size > 10_000
    rows = {r["kind"]: r for r in doc["per_kind"]}
    assert rows["pause"]["runs"] == rows["cpu_hog"]["runs"] == 1
    assert rows["restart"]["runs"] == 0
    assert rows["all"]["violations"] == int(rec["true_violation"])
    assert json.loads((out / "results.json").read_text())["per_kind"] == doc["per_kind"]
    # a second invocation finds the run done: nothing runs, the same record
    again = campaign.campaign([corridor], out, **kw)  # type: ignore[arg-type]
    assert again["runs_total"] == 1
    assert monte_carlo.read_runs(out / "runs.jsonl") == recs
