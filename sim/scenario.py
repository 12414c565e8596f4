"""Scenario files (YAML): map, start, goal, path, filter, follower, plant, error model.

A scenario is assembled from the components' own config models: the ``filter``
section is :class:`robot.safety_filter.config.FilterConfig`, ``plant`` its
:data:`~safenav.plantspec.PlantSpec`, ``follower``
:class:`robot.path_follower.config.FollowerConfig`, ``stack``
:class:`safenav.runtime.stack.StackSpec`, ``map``
:class:`safenav.mapspec.MapSpec`; each node reads its own sections of the
file (its config's ``scenario_values``), this module validates the whole.

A scenario is validated completely when it is loaded; a bad value raises
:class:`safenav.errors.ConfigError` naming the file, the field (as a dotted
path, e.g. ``filter.beta``) and the value, before anything runs.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from robot.path_follower.config import FollowerConfig
from robot.safety_filter.config import FilterConfig
from safenav.errors import ConfigError, RuleError
from safenav.io import yaml_problem
from safenav.mapspec import MapSpec
from safenav.messages import Zone
from safenav.plantspec import SINGLE_INTEGRATOR, PlantSpec
from safenav.runtime.config import model_from_dict
from safenav.runtime.stack import StackSpec
from safenav.topics import DEFAULT_SITE

Point = tuple[float, float]
PosFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ConstantBiasSpec(_Model):
    model: Literal["constant_bias"]
    bias_m: tuple[Finite, Finite]


class RandomWalkSpec(_Model):
    model: Literal["random_walk"]
    epsilon_m: PosFloat
    sigma_m_per_sqrt_s: PosFloat = 0.05


class ReplaySpec(_Model):
    """A recorded error series: CSV with columns ``t_s, ex_m, ey_m`` (header row)."""

    model: Literal["replay"]
    file: str
    clip_m: PosFloat | None = None


class FittedOuSpec(_Model):
    """A clipped Ornstein–Uhlenbeck error fitted to a measured series (CSV ``t_s, ex_m,
    ey_m``, e.g. the ``error_series.csv`` that ``safenav localization analyze`` writes).

    With ``reference`` set, ``file`` is an estimated trajectory and ``reference``
    the ground truth (TUM, CSV or bag, as ``safenav localization analyze``
    reads them): the error series is computed from the pair (time association,
    SE(2) alignment) and then fitted.
    """

    model: Literal["fitted_ou"]
    file: str
    epsilon_m: PosFloat
    reference: str | None = None


class NoErrorSpec(_Model):
    model: Literal["none"]


LocalizationSpec = Annotated[
    ConstantBiasSpec | RandomWalkSpec | ReplaySpec | FittedOuSpec | NoErrorSpec,
    Field(discriminator="model"),
]


class RunSpec(_Model):
    """Simulation settings. A run is *stuck* when it has not reached the goal and
    the true position moved less than ``stuck_distance_m`` over the last
    ``stuck_window_s`` seconds, or when ``max_time_s`` runs out.

    ``pose_latency_s``: age of the pose the follower and filter get (s).
    ``replan_on_zones``: when the active zone set changes, the (offloaded)
    planner replans from the current estimate with the zones; the new path
    reaches the follower ``replan_delay_s`` later (the filter has the zone at
    once, as the EDF server publishes it)."""

    rate_hz: PosFloat = 100.0
    max_time_s: PosFloat = 120.0
    stuck_window_s: PosFloat = 10.0
    stuck_distance_m: PosFloat = 0.05
    seed: Annotated[int, Field(ge=0)] = 0
    pose_latency_s: NonNegFloat = 0.0
    replan_on_zones: bool = False
    replan_delay_s: NonNegFloat = 0.0
    #: The base's yaw (rad, map frame; the simulated base is holonomic and keeps it), and the
    #: estimate's constant yaw error (rad): what a footprint polygon and the sources turn by.
    yaw_rad: Finite = 0.0
    yaw_error_rad: Finite = 0.0
    #: A fleet's ``deadlock`` (sim.fleet_outcomes): a group within ``deadlock_link_m`` (m,
    #: separation) of which nobody got ``deadlock_speed_mps`` × ``deadlock_window_s`` from
    #: where it was ``deadlock_window_s`` (s) ago, some away from their goals.
    deadlock_speed_mps: PosFloat = 0.03
    deadlock_window_s: PosFloat = 8.0
    deadlock_link_m: PosFloat = 1.0


class MonteCarloSpec(_Model):
    """How ``safenav experiment monte-carlo`` varies a scenario per seed.

    Start and goal are drawn uniformly in a square of half-width
    ``start_jitter_m`` / ``goal_jitter_m`` around the scenario's (resampled
    until both are at least ``min_clearance_m`` from every obstacle); every
    zone's appear time is shifted by a uniform draw in
    ``[zone_time_jitter_s[0], zone_time_jitter_s[1]]`` (s, clipped at t = 0).
    A scenario with a fixed ``path`` keeps it (start jittered, the goal is the
    path's end); a scenario with ``path: null`` is replanned per run. A deterministic error model
    (``constant_bias``) is replaced by a constant bias of the same norm in a
    random direction; the stochastic ones get the run's seed.
    """

    start_jitter_m: NonNegFloat = 0.3
    goal_jitter_m: NonNegFloat = 0.3
    zone_time_jitter_s: tuple[Finite, Finite] = (-3.0, 3.0)
    min_clearance_m: NonNegFloat = 0.6

    @field_validator("zone_time_jitter_s")
    @classmethod
    def _jitter(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[1] < v[0]:
            raise ValueError(f"needs (low, high) with low <= high: {v}")
        return v


class ObstacleSpec(_Model):
    """A thing that is not in the map: the truth (and the simulated lidar) has it; the map, the
    planner and the EDF server do not. A ``polygon`` (map frame) or a ``circle`` ``[x, y, r]``;
    with a ``path`` it moves: its shape is where it is at the path's first point, and from
    ``start_s`` it follows the path at ``speed_mps``, standing ``dwell_s`` at each of its
    inner points (``repeat``: ``stop`` at the end, ``loop`` back to the start,
    ``back_and_forth``)."""

    obstacle_id: Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")]
    polygon: list[tuple[Finite, Finite]] | None = None
    circle: tuple[Finite, Finite, PosFloat] | None = None
    path: list[tuple[Finite, Finite]] | None = None
    speed_mps: NonNegFloat = 0.0
    start_s: NonNegFloat = 0.0
    dwell_s: NonNegFloat = 0.0
    repeat: Literal["stop", "loop", "back_and_forth"] = "stop"

    @model_validator(mode="after")
    def _shape(self) -> ObstacleSpec:
        if (self.polygon is None) == (self.circle is None):
            raise ValueError("needs exactly one of polygon and circle")
        if self.polygon is not None:
            from safenav.messages import polygon_problem  # noqa: PLC0415 (shapely)

            problem = polygon_problem(self.polygon)
            if problem is not None:
                raise RuleError("polygon", problem, self.polygon)
        if self.path is not None:
            if len(self.path) < 2:
                raise RuleError("path", "needs at least 2 points", self.path)
            if not self.speed_mps > 0.0:
                raise RuleError("speed_mps", "must be > 0 m/s for an obstacle with a path", 0.0)
        return self


class LidarSpec(_Model):
    """The simulated 2D lidar (sim/lidar.py): ``beams`` rays over [angle_min_rad,
    angle_max_rad) at ``rate_hz``, cast from ``mount`` (x, y, yaw in the base frame) against
    the true world — the map and the ``obstacles``; forbidden zones are flat, a lidar does not
    see them. Ranges within [range_min_m, range_max_m], each off by a uniform error of at
    most ``noise_m``; published as the filter's source ``source`` (a ``laser_scan``)."""

    source: Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")] = "scan"
    rate_hz: PosFloat = 10.0
    beams: Annotated[int, Field(ge=4, le=8192)] = 360
    angle_min_rad: Finite = -math.pi
    angle_max_rad: Finite = math.pi
    range_min_m: NonNegFloat = 0.12
    range_max_m: PosFloat = 8.0
    noise_m: NonNegFloat = 0.01
    mount: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.0)

    @model_validator(mode="after")
    def _ranges(self) -> LidarSpec:
        if not self.range_max_m > self.range_min_m:
            raise RuleError("range_max_m", "must exceed range_min_m", self.range_max_m)
        if not self.angle_max_rad > self.angle_min_rad:
            raise RuleError("angle_max_rad", "must exceed angle_min_rad", self.angle_max_rad)
        return self


class SweepSpec(_Model):
    betas: list[Annotated[float, Field(ge=0, le=2, allow_inf_nan=False)]] = Field(
        default_factory=lambda: [0.0, 0.5, 0.8, 0.9, 0.95, 1.0, 1.05, 2.0]
    )
    zoom: tuple[Finite, Finite, Finite, Finite] | None = None


class RobotSpec(_Model):
    """One robot of a fleet: its namespace, where it starts and where it goes (map frame, m)."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")]
    start: tuple[Finite, Finite]
    goal: tuple[Finite, Finite]
    #: Whether it runs the filter with its neighbours (takes its part of every pair's
    #: constraint). False: it ignores the other robots (still the map), and they take the
    #: whole constraint against it.
    cooperative: bool = True


class Scenario(_Model):
    name: str
    description: str = ""
    map: MapSpec
    start: tuple[Finite, Finite]
    goal: tuple[Finite, Finite]
    path: list[tuple[Finite, Finite]] | None = None
    filter: FilterConfig = FilterConfig()
    follower: FollowerConfig = FollowerConfig()
    localization: LocalizationSpec = NoErrorSpec(model="none")
    run: RunSpec = RunSpec()
    sweep: SweepSpec = SweepSpec()
    zones: list[Zone] = Field(default_factory=list)
    #: Obstacles that are not in the map (the truth has them; see ObstacleSpec).
    obstacles: list[ObstacleSpec] = Field(default_factory=list)
    #: The simulated lidar (none: no scans).
    lidar: LidarSpec | None = None
    #: A fleet on one edge (``safenav up``): per robot a name, start and goal. Empty: one
    #: robot (``--robot``, default r1) from ``start`` to ``goal``.
    robots: list[RobotSpec] = Field(default_factory=list)
    stack: StackSpec = StackSpec()
    plant: PlantSpec = SINGLE_INTEGRATOR
    monte_carlo: MonteCarloSpec = MonteCarloSpec()
    #: Networked stack only: per service name, fault rules (FaultSpec.from_dict rule maps)
    #: whose partition windows are s since the stack's t0 (checked by the launcher).
    faults: dict[str, list[dict[str, Any]]] = Field(default_factory=dict)
    source: str | None = Field(default=None, exclude=True)

    @model_validator(mode="after")
    def _path(self) -> Scenario:
        if self.path is not None and len(self.path) < 2:
            raise ValueError("path needs at least 2 points")
        return self

    @model_validator(mode="after")
    def _robot_names(self) -> Scenario:
        seen: set[str] = set()
        for i, r in enumerate(self.robots):
            if r.name in seen or r.name == DEFAULT_SITE:
                why = "appears twice" if r.name in seen else "is the site's namespace"
                raise RuleError(f"robots[{i}].name", why, r.name)
            seen.add(r.name)
        return self

    @model_validator(mode="after")
    def _zone_times(self) -> Scenario:
        """A scenario's zones appear at t ≥ 0 (at t = 0 unless they say otherwise)."""
        zones = []
        for i, z in enumerate(self.zones):
            if z.appear_s is not None and z.appear_s < 0.0:
                raise RuleError(f"zones[{i}].appear_s", "must be >= 0 s", z.appear_s)
            zones.append(z if z.appear_s is not None else z.model_copy(update={"appear_s": 0.0}))
        object.__setattr__(self, "zones", zones)
        return self

    @model_validator(mode="after")
    def _lidar_is_a_source(self) -> Scenario:
        """A lidar feeds a laser_scan source of the filter's, whose noise bound covers its
        errors; the estimate's yaw error is within the filter's bound."""
        if abs(self.run.yaw_error_rad) > self.filter.yaw_epsilon_rad:
            raise RuleError(
                "run.yaw_error_rad",
                f"exceeds the filter's yaw_epsilon_rad ({self.filter.yaw_epsilon_rad})",
                self.run.yaw_error_rad,
            )
        lidar = self.lidar
        for i, s in enumerate(self.filter.sources):
            if lidar is None or s.name != lidar.source:
                raise RuleError(
                    f"filter.sources[{i}]",
                    "the simulator feeds only its lidar (lidar.source, a laser_scan)",
                    s.name,
                )
        if lidar is None:
            return self
        src = next((s for s in self.filter.sources if s.name == lidar.source), None)
        if src is None:
            return self  # scans go out; this filter does not read them (a comparison run)
        if src.kind != "laser_scan":
            raise RuleError("lidar.source", f"is the filter's {src.kind} source", lidar.source)
        if lidar.noise_m > src.noise_m:
            raise RuleError(
                "lidar.noise_m",
                f"exceeds the bound of the filter's source {src.name} (noise_m {src.noise_m})",
                lidar.noise_m,
            )
        return self

    @model_validator(mode="after")
    def _filter_on_plant(self) -> Scenario:
        problem = self.filter.plant_problem(self.plant)
        if problem is not None:
            raise RuleError(f"filter.{problem[0]}", problem[1], getattr(self.filter, problem[0]))
        return self

    def resolve(self, rel: str) -> Path:
        """A path named in the scenario, relative to the scenario file."""
        p = Path(rel)
        if p.is_absolute() or self.source is None:
            return p
        return Path(self.source).parent / p


def scenario_from_dict(data: object, *, source: str | Path | None = None) -> Scenario:
    """Validate a scenario mapping; raises ConfigError naming the first bad field."""
    if not isinstance(data, dict):
        raise ConfigError("a scenario must be a mapping", source=source, value=type(data).__name__)
    return model_from_dict(
        Scenario, {**data, "source": str(source) if source else None}, source=source
    )


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario YAML file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError("scenario file not found", source=p)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ConfigError(f"not valid YAML at {yaml_problem(exc)}", source=p) from None
    return scenario_from_dict(data, source=p)


SCENARIO_DIR = Path(__file__).parent / "scenarios"


def absolute_paths(scn: Scenario, data: dict[str, Any]) -> None:
    """Rewrite the file references of ``scn``'s mapping ``data`` as absolute paths (for a copy
    of the scenario written elsewhere)."""
    loc = data.get("localization") or {}
    for key in ("file", "reference"):
        if loc.get(key):
            loc[key] = str(scn.resolve(loc[key]).resolve())
    mp = data.get("map") or {}
    if mp.get("file"):
        mp["file"] = str(scn.resolve(mp["file"]).resolve())


#: The scenario of ``safenav up``, ``python -m sim`` and the compose files (there as
#: ``${SCENARIO:-fig1_room}``) when none is named.
DEFAULT_SCENARIO = "fig1_room"


def scenario_path(text: str | Path | None, default: str = DEFAULT_SCENARIO) -> Path:
    """The one resolver of a scenario argument: a YAML path, or a shipped scenario's name
    (``beta_sweep`` → sim/scenarios/beta_sweep.yaml); ``default`` when empty."""
    if text and (Path(text).suffix in (".yaml", ".yml") or Path(text).exists() or "/" in str(text)):
        return Path(text)
    return builtin_scenario(str(text) if text else default)


def builtin_scenario(name: str) -> Path:
    """Path of a shipped scenario by name (``beta_sweep`` → sim/scenarios/beta_sweep.yaml)."""
    p = SCENARIO_DIR / f"{name}.yaml"
    if not p.is_file():
        known = sorted(q.stem for q in SCENARIO_DIR.glob("*.yaml"))
        raise ConfigError(
            f"no shipped scenario {name!r}; known: {', '.join(known)}", field="scenario"
        )
    return p


def finite(v: float) -> bool:
    return math.isfinite(v)
