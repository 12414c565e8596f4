"""The planner's config: a scenario's stack section sets its inflation; one default otherwise."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from services.planner.config import PlannerConfig, load_config
from services.planner.core import PlannerParams


def test_a_scenario_sets_the_inflation_through_its_stack_section(
    write_yaml: Callable[[str, object], Path], room_map: dict[str, object]
) -> None:
    scn = {"map": room_map, "start": [0.5, 0.5], "goal": [5.0, 3.0]}
    with_stack = write_yaml("a.yaml", {**scn, "stack": {"planner_inflation_m": 0.62}})
    assert load_config(scenario=str(with_stack)).inflation_m == 0.62
    # an explicit value (--inflation) still wins
    assert load_config(scenario=str(with_stack), overrides={"inflation_m": 0.4}).inflation_m == 0.4
    without = write_yaml("b.yaml", scn)
    assert load_config(scenario=str(without)).inflation_m == PlannerParams().inflation_m


def test_the_configs_defaults_are_the_cores() -> None:
    assert PlannerConfig().params == PlannerParams()
