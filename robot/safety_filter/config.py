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

from collections.abc import Mapping
from typing import Annotated, Any, Literal, Self

from pydantic import Field, model_validator

from robot.safety_filter import braking
from robot.safety_filter.options import NOT_AN_OPTION, Declared, Input, Needs, Option, PackContext
from safenav.errors import ConfigError, RuleError
from safenav.plantspec import SINGLE_INTEGRATOR, FirstOrderLagSpec, PlantSpec, SingleIntegratorSpec
from safenav.runtime.config import NodeConfig, Setting, model_from_dict
from safenav.runtime.stack import StackSpec

PosFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


def _dt_s(c: PackContext) -> float:
    """The filter period (s)."""
    return 1.0 / float(c.config.rate_hz)


def _inertia(c: PackContext) -> float:
    """1 where sampled_data has a lag to margin for (a plant with inertia)."""
    return float(bool(c.config.sampled_data and c.plant.has_inertia))


def _gamma_in(c: PackContext) -> float:
    """γ of the inner filter (m): γ, plus what the braking check asks beyond it."""
    cfg = c.config
    if cfg.braking and cfg.v_max_mps is not None:
        return float(cfg.gamma_m + braking.inner_gamma_extra_m(cfg.v_max_mps, c.lag_model()))
    return float(cfg.gamma_m)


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
            "filter rate, Hz; its period dt = 1/rate_hz (sampled_data, braking)",
            slots={"dt_s": _dt_s},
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
        ),
    ] = "exact"
    slack_weight: Annotated[PosFloat, Option("linear slack penalty ρ, m/s")] = 1e4
    constraint: Annotated[
        Literal["beta", "ball", "local_beta"],
        Option("the robust constraint: beta (the paper) | ball | local_beta", off="beta"),
    ] = "beta"
    ball_samples: Annotated[
        int,
        Field(ge=4, le=256),
        Option("field samples on the ε-circle (ball, local_beta), 4..256"),
    ] = 16
    latency_aware: Annotated[
        bool, Option("ε' = ε + V·(age of the pose)", off=False, needs=Needs(v_max=True))
    ] = False
    sampled_data: Annotated[
        bool,
        Option(
            "ε' += V·dt, and the margins of the plant's lag",
            off=False,
            needs=Needs(v_max=True, plant=True, velocity="with_inertia"),
            slots={"sampled_data": lambda c: float(c.config.sampled_data), "inertia": _inertia},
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
        ),
    ] = False

    @model_validator(mode="after")
    def _rules(self) -> Self:
        timed = [name for name in V_MAX_OPTIONS if self.is_on(name)]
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
        """The options on, in words (``ball``, ``latency_aware``, ``braking``, …): a switch by
        its name, a choice by its value."""
        return [
            n if isinstance(getattr(self, n), bool) else str(getattr(self, n))
            for n in DECLARED.options
            if self.is_on(n)
        ]

    def label(self) -> str:
        """A short description for status lines: ``ball+latency_aware+braking ε 0.25 …``."""
        opts = "+".join(self.option_names()) or "paper beta"
        return f"{opts} (eps {self.epsilon_m:g} m, beta {self.beta:g}, gamma {self.gamma_m:g} m)"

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
    check_stamps: Annotated[
        bool, Setting("also age inputs by their sender stamps (same host / shared clock only)")
    ] = False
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
