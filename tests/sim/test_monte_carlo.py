"""A small Monte Carlo campaign end to end, including resumption after an interruption."""

from __future__ import annotations

import json
from pathlib import Path

from sim.experiments import monte_carlo
from sim.scenario import builtin_scenario

CONFIGS = ["nominal", "robust"]


def _campaign(out: Path, **kw: object) -> dict[str, object]:
    return monte_carlo.campaign(
        [builtin_scenario("robot_fig7")],
        out,
        runs=3,
        workers=2,
        configs=CONFIGS,
        echo=False,
        **kw,  # type: ignore[arg-type]
    )


def test_campaign_summary_and_records(tmp_path: Path) -> None:
    doc = _campaign(tmp_path)
    lines = (tmp_path / "runs.jsonl").read_text().splitlines()
    assert len(lines) == 6
    recs = [json.loads(x) for x in lines]
    assert {(r["config"], r["seed"]) for r in recs} == {(c, s) for c in CONFIGS for s in range(3)}
    rows = {r["config"]: r for r in doc["summary"]}  # type: ignore[attr-defined]
    assert rows["robust"]["runs"] == 3
    assert rows["robust"]["violation_rate_true"] == 0.0
    for key in ("violation_rate_estimate", "min_true_h_m", "success_rate", "time_to_goal_s"):
        assert key in rows["nominal"]
    assert set(rows["nominal"]["min_true_h_m"]) == {"min", "p5", "median"}
    assert json.loads((tmp_path / "summary.json").read_text()) == doc
    # same seed, same variation for every configuration (paired comparison)
    by = {(r["config"], r["seed"]): r for r in recs}
    assert by[("nominal", 1)]["start_xy_m"] == by[("robust", 1)]["start_xy_m"]


def test_resume_after_interruption_gives_the_same_summary(tmp_path: Path) -> None:
    full = _campaign(tmp_path / "full")
    part = tmp_path / "part"
    _campaign(part, max_new=4)  # interrupted after 4 of 6 runs
    jl = part / "runs.jsonl"
    data = jl.read_bytes()
    jl.write_bytes(data[: len(data) - 40])  # the last write was cut mid-line
    assert len(jl.read_text().splitlines()) == 4
    resumed = _campaign(part)
    lines = jl.read_text().splitlines()
    assert len(lines) == 6  # the truncated record was redone, nothing twice
    assert all(json.loads(x) for x in lines)

    def rows(d: dict[str, object]) -> list[dict[str, object]]:
        summary = d["summary"]
        assert isinstance(summary, list)
        return sorted(summary, key=lambda r: str(r["config"]))

    assert rows(resumed) == rows(full)


def test_zone_reported_closer_than_the_stopping_distance_is_counted_separately() -> None:
    from sim.run import prepare
    from sim.scenario import load_scenario

    prep = prepare(load_scenario(builtin_scenario("robot_fig7")))
    # 0.5 m/s on the lag plant (τ = 0.6 s, 0.3 m/s²): one period of travel + braking
    need = monte_carlo.stopping_distance_m(prep, 0.5)
    assert 0.45 < need < 0.6
    assert monte_carlo.stopping_distance_m(prep, 0.0) == 0.0
    recs = [
        {
            "scenario": "s",
            "config": "c",
            "seed": i,
            "outcome": o,
            "true_violation": v,
            "estimate_violation": v,
            "min_true_h_m": -0.1 if v else 0.1,
            "time_s": 30.0,
            "zone_assumption_ok": ok,
        }
        for i, (o, v, ok) in enumerate(
            [("violated", True, False), ("reached", False, True), ("reached", False, False)]
        )
    ]
    row = monte_carlo.summarize(recs)[0]
    assert row["violation_rate_true"] == round(1 / 3, 4)  # nothing dropped
    assert row["assumption_violated_runs"] == 2
    assert row["violations_assumption_violated"] == 1
    assert (row["violations_assumption_ok"], row["runs_assumption_ok"]) == (0, 1)


def test_braking_configuration_reports_its_uncertified_steps(tmp_path: Path) -> None:
    doc = monte_carlo.campaign(
        [builtin_scenario("robot_fig7")],
        tmp_path,
        runs=2,
        workers=2,
        configs=["robust", "ball+braking"],
        echo=False,
    )
    rows = {r["config"]: r for r in doc["summary"]}  # type: ignore[attr-defined]
    assert rows["robust"]["runs_uncertified"] is None  # no braking check: nothing claimed
    assert isinstance(rows["ball+braking"]["runs_uncertified"], int)
    # in robot_fig7 the braking check loses its certificate only at the zone report
    assert rows["ball+braking"]["runs_uncertified_other"] == 0
    recs = [json.loads(x) for x in (tmp_path / "runs.jsonl").read_text().splitlines()]
    for r in recs:
        assert (r["uncertified_steps"] is None) == (r["config"] == "robust")
        if r["uncertified_steps"]:
            first, last = r["uncertified_span_s"]
            assert first <= last
    assert all(not r["true_violation"] for r in recs if r["config"] == "ball+braking")
    assert "uncert." in monte_carlo.table(doc["summary"])  # type: ignore[arg-type]
