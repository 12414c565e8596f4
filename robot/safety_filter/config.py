"""The safety filter's configuration: one validated model, from the scenario to the node.

:class:`FilterConfig` is the filter — the paper's parameters and every option
beyond the paper, with one set of ranges. It is the ``filter:`` section of a
scenario, the body of the node's config (:class:`SafetyFilterConfig` adds the
node's rates and timeouts), and what replay and the benchmarks take.
:func:`robot.safety_filter.build.build_filter` is the one function that turns
it (with the :data:`PlantSpec` of the base, for the options that model it)
into the running filter. A value that cannot take effect fails here, before
anything runs, naming the field.

YAML (every key optional)::

    rate_hz: 100              # filter period dt = 1 / rate_hz (sampled_data, braking), Hz
    epsilon_m: 0.25           # localization error bound ε, m
    beta: 0.95                # robustness gain β, dimensionless, [0, 2]
    gamma_m: 0.29             # safety distance γ, m
    alpha_per_s: 1.0          # linear class-K gain a, 1/s
    v_max_mps: null           # speed bound ‖u‖ ≤ V, m/s (needed by the timed options)
    backend: exact            # exact | osqp (osqp: the β constraints only)
    slack_weight: 10000       # linear slack penalty ρ, m/s
    constraint: beta          # beta (the paper) | ball | local_beta
    ball_samples: 16          # field samples on the ε-circle (ball, local_beta), 4..256
    latency_aware: false      # ε' = ε + V·(age of the pose)
    sampled_data: false       # ε' += V·dt, and the plant's lag margins
    braking: false            # apply only commands the base can still stop safely after
    command_jitter_s: 0.05    # how late a command may begin, and the horizon's extra over the
                              # period: every u_safe is certified for 1/rate_hz + this, s

The node's config (``python -m robot.safety_filter --config FILE``) adds::

    status_rate_hz: 10        # FilterStatus rate, Hz
    pose_timeout_s: 0.25      # pose older than this → stop (stale_pose)
    ref_timeout_s: 0.5        # u_ref older than this → filtered stop (stale_ref)
    velocity_timeout_s: 0.5   # measured velocity older than this → stop (stale_velocity),
                              # when an option needs it (sampled_data on a lagging plant, braking)
    refilter_max_hz: null     # re-filter the held u_ref on a newer pose at most this often,
                              # Hz (null: rate_hz)
    field_query_period_s: 0.5 # while no field: ask the EDF queryable this often
    field_query_timeout_s: 0.5
    field_origin_timeout_s: 3 # take another producer's field, even of a lower version,
                              # once the one held has been silent this long, s
    check_stamps: false       # also age inputs by their sender stamp (shared clock only)
    plant:                    # the base's dynamics, as the scenario's plant section
      model: first_order_lag
      tau_s: 0.6
      accel_max_mps2: 0.3
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, model_validator

from robot.safety_filter.rcbf import RcbfParams
from safenav.errors import ConfigError, RuleError
from safenav.runtime.config import NodeConfig, model_from_dict
from safenav.runtime.stack import StackSpec

PosFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]

#: The options that need a speed bound V (``v_max_mps``).
TIMED_OPTIONS = ("latency_aware", "sampled_data", "braking")


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class SingleIntegratorSpec(_Frozen):
    """The paper's model ``ẋ = u`` (no inertia)."""

    model: Literal["single_integrator"] = "single_integrator"

    @property
    def has_inertia(self) -> bool:
        return False


class FirstOrderLagSpec(_Frozen):
    """Inertia: the velocity tracks the command with lag ``tau_s`` (s) and
    ``‖v̇‖ ≤ accel_max_mps2`` (m/s², null: no limit)."""

    model: Literal["first_order_lag"]
    tau_s: NonNegFloat
    accel_max_mps2: PosFloat | None = None

    @property
    def has_inertia(self) -> bool:
        return self.tau_s > 0.0 or self.accel_max_mps2 is not None


#: The base's dynamics: what the simulator integrates and what the filter's options model.
PlantSpec = Annotated[SingleIntegratorSpec | FirstOrderLagSpec, Field(discriminator="model")]
SINGLE_INTEGRATOR = SingleIntegratorSpec()


class FilterConfig(NodeConfig):
    """The onboard RCBF and its options (module docstring for units and meaning).

    Cross-field rules (checked here, so they fail at load):
    ``latency_aware``, ``sampled_data`` and ``braking`` need ``v_max_mps``;
    ``backend: osqp`` solves the β constraints only, not ``constraint: ball``.
    Rules that involve the plant are in :meth:`check_plant`.
    """

    kind: Literal["rcbf"] = "rcbf"
    rate_hz: PosFloat = 100.0
    epsilon_m: NonNegFloat = 0.25
    beta: Annotated[float, Field(ge=0.0, le=2.0, allow_inf_nan=False)] = 0.95
    gamma_m: NonNegFloat = 0.29
    alpha_per_s: PosFloat = 1.0
    v_max_mps: PosFloat | None = None
    backend: Literal["exact", "osqp"] = "exact"
    slack_weight: PosFloat = 1e4
    constraint: Literal["beta", "ball", "local_beta"] = "beta"
    ball_samples: Annotated[int, Field(ge=4, le=256)] = 16
    latency_aware: bool = False
    sampled_data: bool = False
    braking: bool = False
    command_jitter_s: NonNegFloat = 0.05

    @property
    def horizon_s(self) -> float:
        """How long every u_safe may be applied (s): the period plus the jitter. The options
        that model holding (sampled_data, braking) certify exactly this horizon; the
        command carries it as its deadline and the base brakes when it passes."""
        return 1.0 / self.rate_hz + self.command_jitter_s

    @model_validator(mode="after")
    def _rules(self) -> Self:
        timed = [name for name in TIMED_OPTIONS if getattr(self, name)]
        if timed and self.v_max_mps is None:
            msg = f"must be set (the speed bound V) when {' / '.join(timed)} is on"
            raise RuleError("v_max_mps", msg, None)
        if self.backend == "osqp" and self.constraint == "ball":
            msg = "osqp solves the beta constraints only; constraint ball needs backend exact"
            raise RuleError("backend", msg, self.backend)
        return self

    @staticmethod
    def scenario_values(data: Mapping[str, Any], source: str | None = None) -> dict[str, Any]:
        """A scenario's ``filter`` section (checked as such: errors name ``filter.<key>``)."""
        section = data.get("filter") or {}
        FilterConfig.from_dict(section, source=source, prefix="filter")
        return dict(section)

    def replace(self, **changes: Any) -> Self:
        """A validated copy with ``changes`` (ConfigError names the field)."""
        return model_from_dict(type(self), {**self.model_dump(), **changes}, source=None)

    @property
    def is_paper(self) -> bool:
        """The paper's filter: the β constraint and none of the options."""
        return self.constraint == "beta" and not any(getattr(self, n) for n in TIMED_OPTIONS)

    def needs_velocity_on(self, plant: SingleIntegratorSpec | FirstOrderLagSpec) -> bool:
        """Whether the running filter reads the base's velocity with this plant."""
        return self.braking or (self.sampled_data and plant.has_inertia)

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
        """This model's own keys and values (what the node reports it runs)."""
        return FilterConfig.model_validate(self.model_dump(include=_FILTER_KEYS)).model_dump()

    def option_names(self) -> list[str]:
        """The options set, in words (``ball``, ``latency_aware``, ``braking``, …)."""
        names = [] if self.constraint == "beta" else [self.constraint]
        return names + [n for n in TIMED_OPTIONS if getattr(self, n)]

    def label(self) -> str:
        """A short description for status lines: ``ball+latency_aware+braking ε 0.25 …``."""
        opts = "+".join(self.option_names()) or "paper beta"
        return f"{opts} (eps {self.epsilon_m:g} m, beta {self.beta:g}, gamma {self.gamma_m:g} m)"

    def rcbf_params(self, field_margin_m: float = 0.0) -> RcbfParams:
        """Solver parameters for a field whose distances overestimate by ≤ ``field_margin_m``."""
        return RcbfParams(
            epsilon=self.epsilon_m,
            beta=self.beta,
            gamma=self.gamma_m,
            alpha=self.alpha_per_s,
            field_margin_m=field_margin_m,
            slack_weight=self.slack_weight,
            v_max_mps=self.v_max_mps,
            backend=self.backend,
        )


_FILTER_KEYS: set[str] = set(FilterConfig.model_fields)


class _PlantSection(NodeConfig):
    """A scenario's ``plant`` section, on its own."""

    plant: PlantSpec = SINGLE_INTEGRATOR


class SafetyFilterConfig(FilterConfig):
    """The filter node's settings: :class:`FilterConfig` plus rates, timeouts and the plant."""

    rate_hz: PosFloat = 100.0
    status_rate_hz: PosFloat = 10.0
    pose_timeout_s: PosFloat = 0.25
    ref_timeout_s: PosFloat = 0.5
    velocity_timeout_s: PosFloat = 0.5
    refilter_max_hz: PosFloat | None = None
    field_query_period_s: PosFloat = 0.5
    field_query_timeout_s: PosFloat = 0.5
    field_origin_timeout_s: PosFloat = 3.0
    check_stamps: bool = False
    plant: PlantSpec = SINGLE_INTEGRATOR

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
            "plant": plant.model_dump(),
        }
