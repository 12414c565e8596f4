"""The safety filter's configuration: one validated model, from the scenario to the node.

:class:`FilterConfig` is the filter — the paper's parameters and every option
beyond the paper, each declared once: its field here (name, type, range, default)
with an :class:`~robot.safety_filter.options.Option` (what it means, what it needs,
its kernel slots and inputs). It is the ``filter:`` section of a scenario, the body
of the node's config (:class:`SafetyFilterConfig` adds the node's rates, timeouts
and the plant), and what replay and the benchmarks take; the flags of the node and
of replay, the kernels' layouts and their packing are derived from the declarations
(:mod:`robot.safety_filter.options`). :func:`robot.safety_filter.build.build_filter`
is the one function that turns it (with the :data:`~safenav.plantspec.PlantSpec` of
the base, for the options that model it) into the running filter. A value that
cannot take effect fails here, before anything runs, naming the field.

YAML: every key optional, as the fields below (``python -m robot.safety_filter --help``
lists them with their defaults); the node's config
(``python -m robot.safety_filter --config FILE``) adds the :class:`SafetyFilterConfig`
settings and its ``plant:`` section (:mod:`safenav.plantspec`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Annotated, Any, Literal, Self

from pydantic import BeforeValidator, Field, model_validator

from robot.safety_filter import braking
from robot.safety_filter.neighbours import NEIGHBOUR_WIDTH
from robot.safety_filter.options import (
    CONSTANTS,
    NOT_AN_OPTION,
    REACH_ROUNDING_M,
    Ball,
    Declared,
    Input,
    Needs,
    Option,
    PackContext,
    Reach,
    ReachContext,
    Rows,
    Stage,
)
from safenav.errors import ConfigError, RuleError
from safenav.footprint import Footprint, FootprintValue, footprint_of, parse_footprint
from safenav.plantspec import SINGLE_INTEGRATOR, FirstOrderLagSpec, PlantSpec, SingleIntegratorSpec
from safenav.runtime.config import NodeConfig, Setting, model_from_dict
from safenav.runtime.stack import StackSpec
from safenav.sources import AnySourceSpec

PosFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


def _period_s(c: PackContext) -> float:
    """The filter period (s): with ``command_jitter_s`` the kernels' horizon H."""
    return 1.0 / float(c.config.rate_hz)


def _inertia(c: PackContext) -> float:
    """1 where sampled_data has a lag to margin for (a plant with inertia)."""
    return float(bool(c.config.sampled_data and c.plant.has_inertia))


def _switch_m(cfg: Any, lag: braking.LagModel, velocity_age_s: float) -> float:
    """What a command begun up to ``command_latency_s`` late, from a velocity measured
    ``velocity_age_s`` before, can add to the true path (m; § 5c, Lemma 6): 0 unless an
    option models holding (sampled_data, braking)."""
    if not (cfg.sampled_data or cfg.braking) or cfg.v_max_mps is None:
        return 0.0
    return braking.switch_margin_m(cfg.v_max_mps, lag, cfg.command_latency_s, velocity_age_s)


def _gamma_in(c: PackContext) -> float:
    """γ of the inner filter (m): γ, plus what the braking check asks beyond it (with a
    command begun late from a fresh velocity)."""
    cfg = c.config
    if cfg.braking and cfg.v_max_mps is not None:
        lag = c.lag_model()
        extra = braking.inner_gamma_extra_m(cfg.v_max_mps, lag) + _switch_m(cfg, lag, 0.0)
        return float(cfg.gamma_m + extra)
    return float(cfg.gamma_m)


# --- Each option's part in the filter's reach (docs/robust_constraint.md §9, the proof).


def _sampling_radius_m(c: ReachContext, ball: Ball) -> float:
    """ρ = ε'/cos(π/n), the radius of the circle the field is sampled on (m)."""
    return ball.eps_m / math.cos(math.pi / c.config.ball_samples)


def _constraint_stage(
    c: ReachContext, ball: Ball, *, gamma_m: float, margin_mps: float, polygonal: bool
) -> Stage:
    """The constraint's rows with γ = ``gamma_m`` and the margin μ = ``margin_mps`` all implied
    by ‖u‖ ≤ V: beta ``m_f + γ + ε' + (1 + β)V/a`` (its polygonal form: ``1 + β/cos(π/16)``),
    local_beta the same with β ≤ 2, ball ``m_f + γ + ε' + 2ρ + L + (√2·V + μ)/a``."""
    cfg = c.config
    v, a, m = c.v_mps, c.alpha_per_s, c.field_margin_m
    if cfg.constraint == "ball":
        rho = _sampling_radius_m(c, ball)
        slope = math.sqrt(2.0) * v + margin_mps
        return Stage(m + gamma_m + ball.eps_m + 2.0 * rho + c.lipschitz_defect_m + slope / a, rho)
    beta = 2.0 if cfg.constraint == "local_beta" else float(cfg.beta)
    k = 1.0 + (beta / math.cos(math.pi / CONSTANTS.norm_sides) if polygonal else beta)
    read = _sampling_radius_m(c, ball) if cfg.constraint == "local_beta" else 0.0
    return Stage(m + gamma_m + ball.eps_m + (k * v + margin_mps) / a, read)


def _first_pass_stage(c: ReachContext, ball: Ball) -> Stage:
    """The constraint's first pass (the inner γ, no margin)."""
    return _constraint_stage(c, ball, gamma_m=ball.gamma_in_m, margin_mps=0.0, polygonal=False)


def _backend_stage(c: ReachContext, _ball: Ball) -> Stage | None:
    """OSQP's answer depends on every row, active or not: no finite reach."""
    return Stage(math.inf, 0.0) if c.config.backend != "exact" else None


def _inertia_stage(c: ReachContext, ball: Ball, extra_margin_mps: float = 0.0) -> Stage | None:
    """The inertia pass: the constraint with γ + E and μ, E and μ at their largest (the
    trust region W ≤ ‖v_now‖ + V ≤ 2V); ``extra_margin_mps`` added to μ (a turning polygon)."""
    cfg = c.config
    if not (cfg.sampled_data and c.plant.has_inertia):
        return None
    lag, a = c.lag_model(), c.alpha_per_s
    drift = braking.inertia_drift_m(2.0 * c.v_mps, lag.dt_s, lag.tau_s, lag.accel_max_mps2)
    e = drift * (1.0 + CONSTANTS.drift_rel) + CONSTANTS.drift_abs_m
    mu = a * e / (-math.expm1(-a * lag.dt_s))
    base = ball.gamma_in_m if cfg.constraint == "ball" else float(cfg.gamma_m)
    gamma = base + (0.0 if cfg.constraint == "ball" else _footprint_gamma_m(c)) + e
    margin = mu + extra_margin_mps
    return _constraint_stage(c, ball, gamma_m=gamma, margin_mps=margin, polygonal=True)


def _gate_stage(c: ReachContext, _ball: Ball) -> Stage | None:
    """The braking gate: every sample of every path within ℓ = V·dt + s_stop(V) of x̂ passes
    where the field is at least its largest required distance + ℓ + L."""
    cfg = c.config
    if not cfg.braking:
        return None
    v, lag = c.v_mps, c.lag_model()
    path = v * lag.dt_s + braking.stopping_m(v, lag.tau_s, lag.accel_max_mps2)
    eps = float(cfg.epsilon_m) + v * c.max_pose_age_s + _switch_m(cfg, lag, c.max_velocity_age_s)
    gamma = float(cfg.gamma_m) + _gate_gamma_extra_m(cfg)
    need = braking.required_m(eps, gamma, c.field_margin_m, CONSTANTS.spacing_m, path)
    return Stage(need + path + c.lipschitz_defect_m, path)


def _latency_eps_m(c: ReachContext) -> float:
    """ε' += V·age, the oldest pose a step is given."""
    return c.v_mps * c.max_pose_age_s if c.config.latency_aware else 0.0


def _sampled_eps_m(c: ReachContext) -> float:
    """ε' += V·H (the horizon), and the late begin's margin at the oldest velocity."""
    if not c.config.sampled_data:
        return 0.0
    lag = c.lag_model()
    return c.v_mps * float(c.config.horizon_s) + _switch_m(c.config, lag, c.max_velocity_age_s)


def _neighbour_stage(c: ReachContext, ball: Ball) -> Stage | None:
    """With neighbour rows the paper's constraint runs in its polygonal form (16 directions,
    docs/robust_constraint.md §5) whenever a neighbour is near: its threshold, 1 +
    β/cos(π/16) in place of 1 + β. The neighbour rows read no field."""
    cfg = c.config
    if not cfg.neighbours or cfg.constraint == "ball":
        return None
    return _constraint_stage(c, ball, gamma_m=ball.gamma_in_m, margin_mps=0.0, polygonal=True)


def _braking_gamma_m(c: ReachContext) -> float:
    """The inner filter's γ grows by what the braking check asks beyond γ + ε' + m_f."""
    return braking.inner_gamma_extra_m(c.v_mps, c.lag_model()) if c.config.braking else 0.0


# --- The footprint and the obstacle sources (docs/robust_constraint.md § 11).


def _footprint(cfg: Any) -> Footprint:
    """The footprint of a config (the paper's point without one)."""
    return footprint_of(cfg.footprint)


def _arm_m(cfg: Any) -> float:
    """How far a point of the footprint that matters is from the origin under rotation (m):
    the polygon's r_max (its distances change as it turns), 0 for a point or a circle."""
    fp = _footprint(cfg)
    return fp.r_max_m if fp.is_polygon else 0.0


def _map_samples(cfg: Any) -> bool:
    """Whether the map is read at a polygon's samples: with the paper's constraint (one
    query per sample). ``ball`` and ``local_beta`` read it at x̂ for the polygon's
    circumscribed disc (a ball per sample would be hundreds of rows)."""
    return _footprint(cfg).is_polygon and cfg.constraint == "beta"


def _gate_gamma_extra_m(cfg: Any) -> float:
    """What the braking check adds to γ for the footprint (m): the circle's radius, the
    polygon's circumscribed radius about the origin (its disc holds it at every yaw)."""
    return _footprint(cfg).r_max_m


def _map_gamma_extra_m(cfg: Any) -> float:
    """What the map constraint adds to γ at each footprint sample (m): a circle's radius, half
    a polygon's largest sample gap; ball and local_beta: the polygon's circumscribed disc."""
    fp = _footprint(cfg)
    if fp.is_polygon and not _map_samples(cfg):
        return fp.r_max_m
    return fp.radius_m + 0.5 * fp.gap_m


def _footprint_turn_rad(cfg: Any, age_s: float) -> float:
    """How far the footprint may be turned from the estimate's yaw (rad): the yaw error, and
    the yaw rate over the pose's age (latency_aware) and the hold (sampled_data)."""
    t = (age_s if cfg.latency_aware else 0.0) + (cfg.horizon_s if cfg.sampled_data else 0.0)
    return min(math.pi, float(cfg.yaw_epsilon_rad) + float(cfg.yaw_rate_max_rps) * t)


def _footprint_eps_m(c: ReachContext) -> float:
    """ε' grows by the chord a polygon's farthest sample moves when the footprint turns."""
    fp = _footprint(c.config)
    if not _map_samples(c.config):
        return 0.0
    return fp.r_max_m * 2.0 * math.sin(0.5 * _footprint_turn_rad(c.config, c.max_pose_age_s))


def _footprint_gamma_m(c: ReachContext) -> float:
    """γ grows by the circle's radius, or (at most) the polygon's r_max."""
    fp = _footprint(c.config)
    return fp.r_max_m if fp.is_polygon else fp.radius_m


def _shape_stage(c: ReachContext, ball: Ball) -> Stage | None:
    """A polygon footprint reads the map at samples up to r_max from x̂, with the rotation's
    margin ω·r_max; sources turn beta's first pass into its polygonal form."""
    cfg = c.config
    arm = _arm_m(cfg) if _map_samples(cfg) else 0.0
    if arm == 0.0 and not cfg.sources:
        return None
    margin = float(cfg.yaw_rate_max_rps) * arm
    polygonal = bool(cfg.sources) and cfg.constraint == "beta"
    stages = [
        _constraint_stage(c, ball, gamma_m=ball.gamma_in_m, margin_mps=margin, polygonal=polygonal)
    ]
    inertia = _inertia_stage(c, ball, extra_margin_mps=margin)
    if inertia is not None:
        stages.append(inertia)
    return Stage(max(s.threshold_m for s in stages) + arm, max(s.read_m for s in stages) + arm)


#: What a first pass run outside the kernel gives it (``backend: osqp``), one input each.
_FIRST_PASS = ("given", "status", "u_x", "u_y", "slack", "h", "multiplier", "residual")


class FilterConfig(NodeConfig):
    """The onboard RCBF and its options: each field's Option says what it means.

    Cross-field rules (checked here, so they fail at load): an option whose
    :class:`~robot.safety_filter.options.Needs` has ``v_max`` needs ``v_max_mps``;
    ``backend: osqp`` solves the β constraints only, not ``constraint: ball``.
    Rules that involve the plant are in :meth:`plant_problem`.
    """

    kind: Literal["rcbf"] = "rcbf"
    rate_hz: Annotated[
        PosFloat,
        Option(
            "filter rate, Hz; its period 1/rate_hz, plus command_jitter_s, is the horizon H"
            " a command is certified for (sampled_data, braking)",
            slots={"period_s": _period_s},
        ),
    ] = 100.0
    epsilon_m: Annotated[NonNegFloat, Option("localization error bound ε, m")] = 0.25
    beta: Annotated[
        float,
        Field(ge=0.0, le=2.0, allow_inf_nan=False),
        Option("robustness gain β, dimensionless, [0, 2]"),
    ] = 0.95
    gamma_m: Annotated[NonNegFloat, Option("safety distance γ, m")] = 0.29
    alpha_per_s: Annotated[PosFloat, Option("linear class-K gain a, 1/s")] = 1.0
    v_max_mps: Annotated[
        PosFloat | None, Option("speed bound ‖u‖ ≤ V, m/s (the timed options need it)")
    ] = None
    backend: Annotated[
        Literal["exact", "osqp"],
        Option(
            "solver of the first pass: exact (closed form) | osqp (the beta constraints only;"
            " it runs in Python and gives its result to the kernel)",
            slots={},
            inputs=tuple(Input(f"first_pass_{x}") for x in _FIRST_PASS),
            reach=Reach(stage=_backend_stage),
        ),
    ] = "exact"
    slack_weight: Annotated[PosFloat, Option("linear slack penalty ρ, m/s")] = 1e4
    constraint: Annotated[
        Literal["beta", "ball", "local_beta"],
        Option(
            "the robust constraint: beta (the paper) | ball | local_beta",
            off="beta",
            reach=Reach(stage=_first_pass_stage),
        ),
    ] = "beta"
    ball_samples: Annotated[
        int,
        Field(ge=4, le=256),
        Option("field samples on the ε-circle (ball, local_beta), 4..256"),
    ] = 16
    latency_aware: Annotated[
        bool,
        Option(
            "ε' = ε + V·(age of the pose)",
            off=False,
            needs=Needs(v_max=True),
            reach=Reach(eps_m=_latency_eps_m),
        ),
    ] = False
    sampled_data: Annotated[
        bool,
        Option(
            "ε' += V·dt, and the margins of the plant's lag",
            off=False,
            needs=Needs(v_max=True, plant=True, velocity="with_inertia"),
            slots={"sampled_data": lambda c: float(c.config.sampled_data), "inertia": _inertia},
            reach=Reach(eps_m=_sampled_eps_m, stage=_inertia_stage),
        ),
    ] = False
    braking: Annotated[
        bool,
        Option(
            "apply only commands the base can still stop safely after",
            off=False,
            needs=Needs(v_max=True, plant=True, velocity="always"),
            slots={"braking": lambda c: float(c.config.braking), "gamma_in": _gamma_in},
            inputs=(Input("brake_certified"),),
            reach=Reach(gamma_m=_braking_gamma_m, stage=_gate_stage),
        ),
    ] = False
    command_jitter_s: Annotated[
        NonNegFloat,
        Option(
            "the horizon's extra over the period: every u_safe is certified for, and the base"
            " applies it until, 1/rate_hz + this, s",
        ),
    ] = 0.05
    command_latency_s: Annotated[
        NonNegFloat,
        Option(
            "how late after its stamp the base may begin a command (later: dropped, the"
            " previous one runs out); sampled_data and braking cover a begin that late, s",
        ),
    ] = 0.02
    radius_m: Annotated[
        PosFloat | None,
        Option(
            "the robot's footprint radius, m (None: gamma_m); announced, and kept from every"
            " other robot's (the pair constraint: r_i + r_j)",
        ),
    ] = None
    neighbours: Annotated[
        bool,
        Option(
            "the other robots (their announcements) as obstacles under both robots' error"
            " and the announcement's age; a cooperative pair shares the constraint",
            off=False,
            needs=Needs(v_max=True),
            inputs=(Rows("neighbour", NEIGHBOUR_WIDTH, "max_neighbours"),),
            reach=Reach(stage=_neighbour_stage),
        ),
    ] = False
    max_neighbours: Annotated[
        int,
        Field(ge=1, le=64),
        Option("most neighbours a step takes (the nearest), 1..64"),
    ] = 16
    side_preference_rad: Annotated[
        float,
        Field(ge=0.0, le=math.pi, allow_inf_nan=False),
        Option(
            "turn u_ref to the right, by up to this, onto the right tangent of a near"
            " neighbour it heads at (breaks the symmetry of head-on encounters; the"
            " constraint is unchanged), rad",
        ),
    ] = 2.0
    side_distance_m: Annotated[
        PosFloat,
        Option("the side preference acts on neighbours whose danger disc is nearer, m"),
    ] = 1.0

    footprint: Annotated[
        FootprintValue | None,
        BeforeValidator(parse_footprint),
        Option(
            "the robot's footprint kept γ clear: a radius, m, or Nav2's polygon [[x, y], ...]"
            " (robot frame, m); none: the paper's point robot, γ its whole size",
            off=None,
            slots={
                "footprint_map_gamma_m": lambda c: _map_gamma_extra_m(c.config),
                "footprint_gate_gamma_m": lambda c: _gate_gamma_extra_m(c.config),
                "footprint_arm_m": lambda c: _arm_m(c.config),
            },
            inputs=(Rows("footprint_point", 2, "footprint_capacity"),),
            reach=Reach(eps_m=_footprint_eps_m, gamma_m=_footprint_gamma_m, stage=_shape_stage),
        ),
    ] = None
    yaw_epsilon_rad: Annotated[
        float,
        Field(ge=0.0, le=math.pi, allow_inf_nan=False),
        Option("bound on the estimate's yaw error, rad (a polygon footprint, the sources)"),
    ] = 0.05
    yaw_rate_max_rps: Annotated[
        NonNegFloat,
        Option(
            "bound on the base's yaw rate |ω| while a command is held and since a reading,"
            " rad/s (the filter does not command ω: replay and the ROS 2 adapter clip it)"
        ),
    ] = 0.0
    sources: Annotated[
        list[AnySourceSpec],
        Option(
            "obstacle sources onboard, robot frame: [{name, kind: laser_scan | point_cloud |"
            " costmap | occupancy_grid, timeout_s, noise_m, ...}]",
            off=[],
            needs=Needs(v_max=True),
            slots={},
            inputs=(Rows("obstacle", 5, "obstacle_capacity"),),
        ),
    ] = Field(default_factory=list)
    obstacle_sectors: Annotated[
        int,
        Field(ge=8, le=1024),
        Option(
            "sectors of directions a source's local field keeps its nearest reading in, 8..1024",
            slots={"sector_half_rad": lambda c: math.pi / float(c.config.obstacle_sectors)},
        ),
    ] = 64

    @property
    def footprint_shape(self) -> Footprint:
        """The footprint (:mod:`safenav.footprint`; the paper's point without one)."""
        return _footprint(self)

    @property
    def footprint_capacity(self) -> int:
        """How many footprint samples the step is given (the origin alone for a point or a
        circle)."""
        return len(self.footprint_shape.samples)

    @property
    def obstacle_capacity(self) -> int:
        """Most obstacle rows a step is given: a row per sector of every source."""
        return self.obstacle_sectors * len(self.sources)

    @property
    def horizon_s(self) -> float:
        """How long every u_safe may be applied (s): the period plus the jitter. The options
        that model holding (sampled_data, braking) certify exactly this horizon; the
        command carries it as its deadline and the base brakes when it passes."""
        return 1.0 / self.rate_hz + self.command_jitter_s

    @model_validator(mode="after")
    def _rules(self) -> Self:
        timed = [name for name in V_MAX_OPTIONS if self.is_on(name)]
        if timed and self.v_max_mps is None:
            msg = f"must be set (the speed bound V) when {' / '.join(timed)} is on"
            raise RuleError("v_max_mps", msg, None)
        if self.command_latency_s > self.horizon_s:
            msg = f"must be at most the horizon 1/rate_hz + command_jitter_s = {self.horizon_s:g} s"
            raise RuleError("command_latency_s", msg, self.command_latency_s)
        if self.backend == "osqp" and self.constraint == "ball":
            msg = "osqp solves the beta constraints only; constraint ball needs backend exact"
            raise RuleError("backend", msg, self.backend)
        if self.backend == "osqp" and (self.sources or self.footprint_shape.is_polygon):
            msg = "osqp solves one beta constraint; sources and a polygon need backend exact"
            raise RuleError("backend", msg, self.backend)
        names = [src.name for src in self.sources]
        for i, name in enumerate(names):
            if name in names[:i]:
                raise RuleError(f"sources[{i}].name", "appears twice", name)
        if (
            self.braking
            and self.sources
            and self.footprint_shape.is_polygon
            and self.yaw_rate_max_rps > 0.0
        ):
            msg = (
                "the braking check against the sources' readings needs a polygon footprint"
                " that does not turn (0): its braking path has no time bound"
            )
            raise RuleError("yaw_rate_max_rps", msg, self.yaw_rate_max_rps)
        if self.backend == "osqp" and self.neighbours:
            msg = "osqp solves the beta constraints only; neighbours needs backend exact"
            raise RuleError("backend", msg, self.backend)
        fp = self.footprint_shape
        if self.radius_m is not None and self.footprint is not None and self.radius_m < fp.r_max_m:
            msg = f"smaller than the footprint's circumscribed radius {fp.r_max_m:g} m"
            raise RuleError("radius_m", msg, self.radius_m)
        return self

    def source_reach_m(
        self,
        plant: SingleIntegratorSpec | FirstOrderLagSpec,
        *,
        noise_m: float,
        timeout_s: float,
    ) -> float:
        """The footprint distance (m) beyond which no reading of a source whose error is at
        most ``noise_m`` and whose age at most ``timeout_s`` can change a step
        (docs/robust_constraint.md § 11): its row is implied by ‖u‖ ≤ V and every braking
        path keeps clear of it. Readings farther than this are left out of the local field.
        ``math.inf`` without V."""
        if self.v_max_mps is None:
            return math.inf
        v, a = float(self.v_max_mps), float(self.alpha_per_s)
        lag = PackContext(self, plant, 0.0).lag_model()
        t = timeout_s + (self.horizon_s if self.sampled_data else 0.0)
        delta = noise_m + v * t + _arm_m(self) * float(self.yaw_rate_max_rps) * t
        e = mu = 0.0
        if self.sampled_data and plant.has_inertia:
            drift = braking.inertia_drift_m(2.0 * v, lag.dt_s, lag.tau_s, lag.accel_max_mps2)
            e = drift * (1.0 + CONSTANTS.drift_rel) + CONSTANTS.drift_abs_m
            mu = a * e / (-math.expm1(-a * lag.dt_s))
        gamma_in = float(_gamma_in(PackContext(self, plant, 0.0)))
        spin = float(self.yaw_rate_max_rps) * _arm_m(self)
        rows = gamma_in + e + (3.0 * v + spin + mu) / a
        gate = 0.0
        if self.braking:
            path = v * lag.dt_s + braking.stopping_m(v, lag.tau_s, lag.accel_max_mps2)
            need = braking.required_m(0.0, float(self.gamma_m), 0.0, CONSTANTS.spacing_m, path)
            gate = need + 3.0 * path
        return delta + max(rows, gate) + REACH_ROUNDING_M

    @property
    def radius(self) -> float:
        """The robot's radius against the other robots (m): ``radius_m``; else, with a
        ``footprint``, its circumscribed radius about the pose (a polygon's r_max: its disc
        holds it at every yaw, docs/robust_constraint.md § 11) plus γ; else γ (the paper's
        radius + margin)."""
        if self.radius_m is not None:
            return float(self.radius_m)
        if self.footprint is None:
            return float(self.gamma_m)
        return float(self.gamma_m) + self.footprint_shape.r_max_m

    def path_bound_m(self, plant: SingleIntegratorSpec | FirstOrderLagSpec) -> float:
        """The farthest the robot may travel under one command (m): held for the horizon at
        most V, then braked by the base (its deadline) over the plant's stopping distance;
        ``math.inf`` without V. What it announces as ``path_m``."""
        if self.v_max_mps is None:
            return math.inf
        v = float(self.v_max_mps)
        tau = plant.tau_s if isinstance(plant, FirstOrderLagSpec) else 0.0
        amax = plant.accel_max_mps2 if isinstance(plant, FirstOrderLagSpec) else None
        return v * self.horizon_s + braking.stopping_m(v, tau, amax)

    @staticmethod
    def scenario_values(data: Mapping[str, Any], source: str | None = None) -> dict[str, Any]:
        """A scenario's ``filter`` section (checked as such: errors name ``filter.<key>``)."""
        section = data.get("filter") or {}
        FilterConfig.from_dict(section, source=source, prefix="filter")
        return dict(section)

    def replace(self, **changes: Any) -> Self:
        """A validated copy with ``changes`` (ConfigError names the field)."""
        return model_from_dict(type(self), {**self.model_dump(), **changes}, source=None)

    def is_on(self, name: str) -> bool:
        """Whether the option ``name`` changes the paper's filter (its value is not its off)."""
        off = DECLARED.options[name].off
        return off is not NOT_AN_OPTION and getattr(self, name) != off

    @property
    def is_paper(self) -> bool:
        """The paper's filter: every option off."""
        return not any(self.is_on(n) for n in DECLARED.options)

    def needs_velocity(self, plant: SingleIntegratorSpec | FirstOrderLagSpec) -> bool:
        """Whether the running filter reads the base's measured velocity with ``plant``."""
        return any(
            self.is_on(n) and o.needs.velocity_on(plant) for n, o in DECLARED.options.items()
        )

    def plant_options(self) -> list[str]:
        """The options on that model the base's dynamics (their Needs has ``plant``): without
        a plant they run on the paper's single integrator."""
        return [n for n, o in DECLARED.options.items() if self.is_on(n) and o.needs.plant]

    def plant_problem(
        self, plant: SingleIntegratorSpec | FirstOrderLagSpec
    ) -> tuple[str, str] | None:
        """``(field, problem)`` if an option cannot take effect with ``plant``, else None."""
        if self.backend == "osqp" and self.sampled_data and plant.has_inertia:
            return (
                "backend",
                "osqp cannot solve the inertia margins of sampled_data on a lagging plant;"
                " use backend exact",
            )
        return None

    def filter_values(self) -> dict[str, Any]:
        """This model's own keys and values (what the node reports it runs), as scalars: the
        footprint and the sources in words (``polygon of 4 vertices``, ``scan:laser_scan``)."""
        own = FilterConfig.model_validate(self.model_dump(include=_FILTER_KEYS))
        values = own.model_dump()
        values["footprint"] = None if own.footprint is None else own.footprint_shape.describe()
        values["sources"] = ",".join(f"{s.name}:{s.kind}" for s in own.sources)[:64] or None
        return values

    def option_names(self) -> list[str]:
        """The options on, in words (``ball``, ``latency_aware``, ``braking``, …): a switch by
        its name, a choice by its value."""
        return [
            str(getattr(self, n)) if isinstance(getattr(self, n), str) else n
            for n in DECLARED.options
            if self.is_on(n)
        ]

    def label(self) -> str:
        """A short description for status lines: ``ball+latency_aware+braking ε 0.25 …``."""
        opts = "+".join(self.option_names()) or "paper beta"
        return f"{opts} (eps {self.epsilon_m:g} m, beta {self.beta:g}, gamma {self.gamma_m:g} m)"

    def reach_m(
        self,
        plant: SingleIntegratorSpec | FirstOrderLagSpec,
        *,
        max_pose_age_s: float,
        field_margin_m: float,
        lipschitz_defect_m: float,
        max_velocity_age_s: float | None = None,
    ) -> float:
        """The filter's reach (m; docs/robust_constraint.md §9): on two fields that agree, bit
        for bit, wherever either is at most this distance (and are both beyond it
        elsewhere), its command, status, slack and certificate are the same at every
        estimate, for poses at most ``max_pose_age_s`` old, measured velocities at most
        ``max_velocity_age_s`` old (default: as the pose) and ‖v_now‖ ≤ V, on a field with
        this margin and Lipschitz defect. ``math.inf`` without ``v_max_mps``."""
        vel_age = max_pose_age_s if max_velocity_age_s is None else max_velocity_age_s
        ctx = ReachContext(self, plant, max_pose_age_s, field_margin_m, lipschitz_defect_m, vel_age)
        return DECLARED.reach_m(ctx)

    def kernel_values(
        self, plant: SingleIntegratorSpec | FirstOrderLagSpec, field_margin_m: float
    ) -> list[tuple[str, float | tuple[float, ...]]]:
        """Every slot of the kernels' ``cfg`` by name, for ``plant`` and a field whose
        distances overestimate by ≤ ``field_margin_m``."""
        return list(DECLARED.cfg_values(PackContext(self, plant, field_margin_m)))


#: The options of :class:`FilterConfig`, read once from its fields.
DECLARED = Declared.of(FilterConfig)
#: The options that need the speed bound V (``v_max_mps``).
V_MAX_OPTIONS = tuple(n for n, o in DECLARED.options.items() if o.needs.v_max)
_FILTER_KEYS: set[str] = set(FilterConfig.model_fields)


class _PlantSection(NodeConfig):
    """A scenario's ``plant`` section, on its own."""

    plant: PlantSpec = SINGLE_INTEGRATOR


#: The stack's timeouts (their one default: :class:`~safenav.runtime.stack.StackSpec`).
_STACK = StackSpec()


class SafetyFilterConfig(FilterConfig):
    """The filter node's settings: :class:`FilterConfig` plus rates, timeouts and the plant.

    The pose, reference and velocity timeouts default to the stack section's
    (:class:`~safenav.runtime.stack.StackSpec`): one default for each."""

    status_rate_hz: Annotated[PosFloat, Setting("FilterStatus rate, Hz")] = 10.0
    pose_timeout_s: Annotated[PosFloat, Setting("stop when the pose is older, s")] = (
        _STACK.pose_timeout_s
    )
    ref_timeout_s: Annotated[PosFloat, Setting("filtered stop when u_ref is older, s")] = (
        _STACK.ref_timeout_s
    )
    velocity_timeout_s: Annotated[
        PosFloat, Setting("stop when the measured velocity an option needs is older, s")
    ] = _STACK.velocity_timeout_s
    refilter_max_hz: Annotated[
        PosFloat | None,
        Setting("re-filter the held u_ref on a newer pose at most this often, Hz (None: rate)"),
    ] = None
    field_query_period_s: Annotated[
        PosFloat, Setting("while no field: ask the EDF queryable this often, s")
    ] = 0.5
    field_query_timeout_s: Annotated[PosFloat, Setting("the field query's timeout, s")] = 0.5
    field_origin_timeout_s: Annotated[
        PosFloat,
        Setting(
            "take another producer's field, even of a lower version, once the one held has"
            " been silent this long, s"
        ),
    ] = 3.0
    check_stamps: Annotated[
        bool, Setting("also age inputs by their sender stamps (same host / shared clock only)")
    ] = False
    neighbour_timeout_s: Annotated[
        PosFloat, Setting("stop when another robot's announcement is older, s (neighbours)")
    ] = _STACK.neighbour_timeout_s
    announce_rate_hz: Annotated[
        PosFloat, Setting("announce the robot to the fleet this often, Hz")
    ] = 20.0
    plant: PlantSpec = SINGLE_INTEGRATOR
    #: The robots of the fleet (a scenario's ``robots:`` names): with ``neighbours`` each other
    #: one is a stop until heard.
    fleet: tuple[str, ...] = ()

    @model_validator(mode="after")
    def _plant(self) -> Self:
        problem = self.plant_problem(self.plant)
        if problem is not None:
            raise RuleError(problem[0], problem[1], getattr(self, problem[0]))
        return self

    @property
    def filter(self) -> FilterConfig:
        """The filter part (the model a scenario's ``filter:`` section holds)."""
        return FilterConfig.model_validate(self.model_dump(include=_FILTER_KEYS))

    @staticmethod
    def scenario_values(data: Mapping[str, Any], source: str | None = None) -> dict[str, Any]:
        """The config keys a scenario sets: its filter section, the stack's timeouts, the plant
        (each checked as its section, errors naming ``filter.…``, ``plant.…``, ``stack.…``)."""
        filt = FilterConfig.from_dict(data.get("filter") or {}, source=source, prefix="filter")
        section = {"plant": data.get("plant") or SINGLE_INTEGRATOR.model_dump()}
        plant = _PlantSection.from_dict(section, source=source).plant
        problem = filt.plant_problem(plant)
        if problem is not None:
            name, text = problem
            raise ConfigError(
                text, source=source, field=f"filter.{name}", value=getattr(filt, name)
            )
        stack = StackSpec.of(data, source)
        return {
            **(data.get("filter") or {}),
            "pose_timeout_s": stack.pose_timeout_s,
            "ref_timeout_s": stack.ref_timeout_s,
            "velocity_timeout_s": stack.velocity_timeout_s,
            "neighbour_timeout_s": stack.neighbour_timeout_s,
            "plant": plant.model_dump(),
            "fleet": [str(r.get("name")) for r in data.get("robots") or [] if isinstance(r, dict)],
        }
