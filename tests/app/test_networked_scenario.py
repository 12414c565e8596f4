"""The scenario of one networked Monte Carlo run: the in-process run's variation, as a file."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from app import networked
from safenav.errors import ConfigError
from sim.experiments import monte_carlo
from sim.experiments.robot import filter_for
from sim.scenario import builtin_scenario, load_scenario, scenario_from_dict


def test_a_networked_run_gets_the_variation_filter_and_delays_of_the_in_process_run(
    tmp_path: Path,
) -> None:
    path = str(builtin_scenario("robot_fig7"))
    prep = monte_carlo.prepared_scenario(path)
    data, var = networked.run_scenario(prep, "ball+braking", 3)
    same = monte_carlo.vary(prep, 3)  # the same draw as in-process (paired)
    assert (var.start, var.zone_appear_s, var.bias_m) == (
        same.start,
        same.zone_appear_s,
        same.bias_m,
    )
    assert (var.path == same.path).all()
    assert data["start"] == [float(v) for v in var.start]
    assert data["goal"] == [float(v) for v in var.path[-1]]
    assert [z["appear_s"] for z in data["zones"]] == list(var.zone_appear_s or ())
    assert data["run"]["seed"] == 3
    assert data["filter"] == filter_for(prep.scenario, "ball+braking").model_dump()
    # the in-process planner's 1 s edge delay, as a delay on the planner's path output
    assert data["faults"]["planner"] == [
        {"key_expr": "safenav/*/path", "direction": "out", "delay_s": 1.0}
    ]
    # file references are absolute: the run's file lives elsewhere
    f = tmp_path / "run" / "scenario.yaml"
    f.parent.mkdir()
    f.write_text(yaml.safe_dump(data))
    scn = load_scenario(f)
    assert Path(scn.localization.file).is_absolute()  # type: ignore[union-attr]
    assert Path(scn.localization.file).is_file()  # type: ignore[union-attr]
    assert scn.filter.braking
    assert scn.plant == prep.scenario.plant


def test_a_bad_configuration_fails_before_any_process_starts() -> None:
    prep = monte_carlo.prepared_scenario(str(builtin_scenario("robot_fig7")))
    with pytest.raises(ConfigError, match="unknown configuration"):
        networked.run_scenario(prep, "no_such_config", 0)
    bad = {**yaml.safe_load(builtin_scenario("robot_fig7").read_text()), "filter": {"beta": 3}}
    with pytest.raises(ConfigError, match=r"filter\.beta"):
        scenario_from_dict(bad, source="x.yaml")
