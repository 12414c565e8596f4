"""Planner configuration (frozen, validated at start).

YAML (``--config FILE``)::

    map:                   # see safenav.mapspec; omit (or null) to use MapMsg on Topics.map
      file: maps/lab.yaml
    start: [0.5, 0.5]      # fixed start (m), used while no pose estimate arrived (or always
                           # with use_pose: false); null: wait for Topics.pose_estimate
    goal: [8.0, 4.0]       # fixed goal (m) until a Goal message arrives; null: wait for one
    use_pose: true         # start from the latest Pose2D on Topics.pose_estimate
    resolution_m: 0.05     # planning cell edge
    inflation_m: 0.35      # guaranteed clearance of the path from obstacles and zones
    soft_m: 0.5            # soft-cost band width beyond the blocked band
    soft_weight: 4.0       # extra cost at the band's inner edge (dimensionless)
    simplify_tol_m: 0.03   # Ramer–Douglas–Peucker tolerance
    start_escape_m: 1.0    # search radius for a free cell when the start is blocked
    republish_period_s: 1.0  # re-send the current path every N s (repairs a lost sample;
                           # the follower ignores an identical re-send); null: only on change

``--scenario FILE`` reads a scenario's ``map``, its robots' goals (the
``robots:`` list of a fleet, else ``start`` and ``goal``) and
``stack.planner_inflation_m`` (the inflation, when it sets one).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from safenav.errors import ConfigError
from safenav.mapspec import MapSpec
from safenav.messages import Name
from safenav.runtime.config import load_yaml_mapping, model_from_dict
from safenav.runtime.stack import StackSpec
from services.edf_server.config import resolve_map_file
from services.planner.core import PlannerParams

PosFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class PlannerConfig(BaseModel):
    """Validated planner settings."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    map: MapSpec | None = None
    start: tuple[Finite, Finite] | None = None
    goal: tuple[Finite, Finite] | None = None
    #: The fleet's goals by robot (a scenario's ``robots:`` list); ``start``/``goal`` are
    #: the node's own robot's (``--robot``).
    goals: dict[Name, tuple[Finite, Finite]] = {}
    use_pose: bool = True
    # the planner's parameters: their defaults are the core's (PlannerParams)
    resolution_m: PosFloat = PlannerParams.resolution_m
    inflation_m: NonNegFloat = PlannerParams.inflation_m
    soft_m: PosFloat = PlannerParams.soft_m
    soft_weight: NonNegFloat = PlannerParams.soft_weight
    simplify_tol_m: NonNegFloat = PlannerParams.simplify_tol_m
    start_escape_m: NonNegFloat = PlannerParams.start_escape_m
    republish_period_s: PosFloat | None = 1.0

    @property
    def params(self) -> PlannerParams:
        """The core's parameters."""
        return PlannerParams(
            resolution_m=self.resolution_m,
            inflation_m=self.inflation_m,
            soft_m=self.soft_m,
            soft_weight=self.soft_weight,
            simplify_tol_m=self.simplify_tol_m,
            start_escape_m=self.start_escape_m,
        )

    @classmethod
    def from_dict(
        cls, data: Any, *, source: str | Path | None = None, base_dir: Path | None = None
    ) -> PlannerConfig:
        """Validate a mapping; a relative ``map.file`` is made absolute against ``base_dir``."""
        cfg = model_from_dict(cls, data, source=source)
        if cfg.map is None:
            return cfg
        return cfg.model_copy(update={"map": resolve_map_file(cfg.map, base_dir)})


def load_config(
    *,
    config: str | None = None,
    scenario: str | None = None,
    map_yaml: str | None = None,
    overrides: dict[str, Any] | None = None,
) -> PlannerConfig:
    """Build the config from at most one of ``config`` / ``scenario`` / ``map_yaml``
    (none: map from Topics.map), then apply ``overrides`` (CLI values)."""
    sources = (("--config", config), ("--scenario", scenario), ("--map", map_yaml))
    given = [name for name, value in sources if value]
    if len(given) > 1:
        raise ConfigError(
            "give at most one of --config, --scenario, --map", field="map", value=given
        )
    data: dict[str, Any] = {}
    source: str = "command line"
    if config is not None:
        data, source = load_yaml_mapping(config), config
    elif scenario is not None:
        scn = load_yaml_mapping(scenario)
        if "map" not in scn:
            raise ConfigError("scenario has no map section", source=scenario, field="map")
        if scn.get("robots"):
            robots = scn["robots"]
            if not isinstance(robots, list) or not all(isinstance(r, dict) for r in robots):
                raise ConfigError("must be a list of {name, start, goal}", source=scenario,
                                  field="robots")  # fmt: skip
            data = {"goals": {r.get("name"): r.get("goal") for r in robots}}
        else:
            data = {k: scn[k] for k in ("start", "goal") if k in scn}
        data["map"] = scn["map"]
        inflation = StackSpec.of(scn, scenario).planner_inflation_m
        if inflation is not None:
            data["inflation_m"] = inflation
        source = scenario
    elif map_yaml is not None:
        data = {"map": {"file": str(Path(map_yaml).resolve()), "walls": False}}
        source = map_yaml
    data = {**data, **(overrides or {})}
    base = Path(source).parent if source != "command line" else None
    return PlannerConfig.from_dict(data, source=source, base_dir=base)
