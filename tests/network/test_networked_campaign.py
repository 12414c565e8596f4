"""``safenav experiment monte-carlo --networked``: whole stacks as processes, resumable."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from app import networked
from sim.experiments import monte_carlo
from sim.scenario import SCENARIO_DIR

pytestmark = [pytest.mark.network, pytest.mark.slow, pytest.mark.timeout(600)]


def test_networked_campaign_records_resumes_and_compares(tmp_path: Path) -> None:
    # the certified corridor, with a simulation rate the in-process loop can also run
    data = yaml.safe_load((SCENARIO_DIR / "net_corridor_certified.yaml").read_text())
    data["run"]["rate_hz"] = 100
    scn = tmp_path / "corridor.yaml"
    scn.write_text(yaml.safe_dump(data))
    out = tmp_path / "mc"
    doc = networked.campaign(
        [scn], out, runs=1, configs=["ball+braking"], start_delay_s=10.0, echo=False
    )
    recs = monte_carlo.read_runs(out / "runs.jsonl")
    assert len(recs) == 1
    rec = recs[0]
    assert rec["networked"] is True
    assert not rec["late_start"]  # every service was up before the run's t = 0
    assert rec["filter_config"]["constraint"] == "ball"
    assert rec["filter_config"]["braking"] is True
    assert rec["plant"]["model"] == "first_order_lag"
    assert rec["true_violation"] is False
    assert rec["outcome"] == "reached"
    assert rec["uncertified_steps"] is not None
    assert (out / "runs" / "net_corridor_certified" / "ball+braking" / "seed0000" / "logs").is_dir()
    assert doc["summary"][0]["runs"] == 1
    assert doc["in_process"][0]["runs"] == 1  # the same seed in-process, beside it
    # resume: nothing left to run, the same record
    again = networked.campaign(
        [scn], out, runs=1, configs=["ball+braking"], compare=False, echo=False
    )
    assert again["runs_total"] == 1
    assert monte_carlo.read_runs(out / "runs.jsonl") == recs
