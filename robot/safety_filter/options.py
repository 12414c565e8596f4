"""How a filter option is declared: once, as the ``Annotated`` metadata of its config field.

A filter option is one field of :class:`robot.safety_filter.config.FilterConfig`; its
type, range and default are the field's (pydantic validates them), and an
:class:`Option` says the rest::

    braking: Annotated[bool, Option(
        "apply only commands the base can still stop safely after",
        off=False,                                        # the paper's filter has it off
        needs=Needs(v_max=True, plant=True, velocity="always"),
        slots={"braking": on, "gamma_in": inner_gamma},   # kernel slot → its value
        inputs=(Input("brake_certified"),),               # what each step gives the kernel
    )] = False

Everything else follows from the declarations (:mod:`robot.safety_filter.config` derives
it once): the rule that an option needing V needs ``v_max_mps``; whether the filter is
the paper's (:attr:`Option.off`), which options are on, whether it reads the measured
velocity; the kernels' vectors — the configuration ``cfg`` (every option's slots, the
plant's and the field's :data:`STEP_SLOTS`, then the :class:`KernelConstants`) and the
per-step input ``inp`` (:data:`STEP_INPUTS`, then every option's inputs) — whose offsets
:mod:`robot.safety_filter.fast` generates by name; the packing of ``cfg`` and ``inp`` by
name (:mod:`robot.safety_filter.variants`); the command-line flags of the filter node and
of replay (:func:`safenav.runtime.config.model_flags`).

A slot's value is a function of a :class:`PackContext` (the config, the plant, the
field's margin); without ``slots`` an option has one slot of its own name holding its
value (a number as it is, a switch as 0 / 1, a choice as its position among the
choices, None as NaN). An input is ``width`` numbers given at every step; a
:class:`Rows` input is a variable number of rows (k neighbours, the cells of a local
field), at most the value of a config field, placed after the fixed inputs with its
count and offset in two slots of its own.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

from robot.safety_filter import braking
from safenav.plantspec import FirstOrderLagSpec, SingleIntegratorSpec
from safenav.runtime.config import Setting

__all__ = [
    "CONSTANTS",
    "REACH_ROUNDING_M",
    "STEP_INPUTS",
    "STEP_SLOTS",
    "Input",
    "KernelConstants",
    "Needs",
    "Option",
    "PackContext",
    "Reach",
    "ReachContext",
    "Rows",
    "Stage",
]


class PackContext(NamedTuple):
    """What a slot's value is made from: the filter's config (a ``FilterConfig``), the base's
    dynamics and the field's overestimate bound ``field_margin_m`` (m)."""

    config: Any
    plant: SingleIntegratorSpec | FirstOrderLagSpec
    field_margin_m: float

    @property
    def lag_tau_s(self) -> float:
        """The plant's velocity lag τ (s; 0 without one)."""
        return self.plant.tau_s if isinstance(self.plant, FirstOrderLagSpec) else 0.0

    @property
    def accel_max_mps2(self) -> float | None:
        """The plant's acceleration limit (m/s²) or None."""
        return self.plant.accel_max_mps2 if isinstance(self.plant, FirstOrderLagSpec) else None

    def lag_model(self) -> braking.LagModel:
        """The plant as the braking check sees it, holding a command for the horizon H
        (``FilterConfig.horizon_s``: the period and the jitter)."""
        return braking.LagModel(self.config.horizon_s, self.lag_tau_s, self.accel_max_mps2)


#: A slot's value from the context.
Pack = Callable[[PackContext], float]


@dataclass(frozen=True)
class Needs:
    """What an option needs when it is on: the speed bound V (``v_max``), the base's dynamics
    (``plant``: it models them), the base's measured velocity (``velocity``: never, always,
    or only on a plant with inertia)."""

    v_max: bool = False
    plant: bool = False
    velocity: Literal["never", "always", "with_inertia"] = "never"

    def velocity_on(self, plant: SingleIntegratorSpec | FirstOrderLagSpec) -> bool:
        """Whether the option reads the measured velocity with ``plant``."""
        return self.velocity == "always" or (self.velocity == "with_inertia" and plant.has_inertia)


@dataclass(frozen=True)
class Input:
    """``width`` numbers the step gives the kernel (``inp[I.name]`` …)."""

    name: str
    width: int = 1


@dataclass(frozen=True)
class Rows:
    """A variable number of rows of ``width`` numbers given at every step, at most the value
    of the config field ``capacity``: ``inp[I.<name>_count]`` rows from ``inp[I.<name>_at]``."""

    name: str
    width: int
    capacity: str


#: An option that is not one: a setting of the paper's filter itself (ε, β, …).
NOT_AN_OPTION: Any = object()


class ReachContext(NamedTuple):
    """What a filter's reach is computed for (docs/robust_constraint.md §9): its config (a
    ``FilterConfig`` with ``v_max_mps`` set), the plant, the oldest pose a step is given
    (s), and the field's margin m_f and Lipschitz defect L (m)."""

    config: Any
    plant: SingleIntegratorSpec | FirstOrderLagSpec
    max_pose_age_s: float
    field_margin_m: float
    lipschitz_defect_m: float
    #: The oldest measured velocity a step is given (s).
    max_velocity_age_s: float = 0.0

    @property
    def v_mps(self) -> float:
        """The speed bound V (m/s)."""
        return float(self.config.v_max_mps)

    @property
    def alpha_per_s(self) -> float:
        return float(self.config.alpha_per_s)

    def lag_model(self) -> braking.LagModel:
        """The plant as the braking check sees it."""
        return PackContext(self.config, self.plant, self.field_margin_m).lag_model()


class Ball(NamedTuple):
    """The ball every option's ε and γ terms make: its radius ε' and the inner filter's γ (m)."""

    eps_m: float
    gamma_in_m: float


class Stage(NamedTuple):
    """A stage of the step, for the reach: at an x̂ whose field distance is at least
    ``threshold_m`` its outcome does not depend on the field (every row it builds is implied
    by ‖u‖ ≤ V, every path it checks passes), and it reads the field no farther than
    ``read_m`` from x̂."""

    threshold_m: float
    read_m: float


@dataclass(frozen=True)
class Reach:
    """An option's part in the filter's reach: what it adds to the ball radius ε' and to the
    inner γ (m), and the stage it runs (None where it runs none)."""

    eps_m: Callable[[ReachContext], float] | None = None
    gamma_m: Callable[[ReachContext], float] | None = None
    stage: Callable[[ReachContext, Ball], Stage | None] | None = None


#: What the reach adds for the rounding of the comparisons it rests on (m).
REACH_ROUNDING_M = 1e-6


@dataclass(frozen=True)
class Option(Setting):
    """A filter setting's declaration (module docstring): ``doc`` (its meaning and unit, the
    flag's help), ``off`` (the value at which it leaves the paper's filter as it is;
    :data:`NOT_AN_OPTION` for the paper's own parameters), ``needs``, ``slots`` (None: one
    slot of its name holding its value), ``inputs``, and its part in the filter's ``reach``
    (:meth:`Declared.reach_m`)."""

    off: Any = NOT_AN_OPTION
    needs: Needs = Needs()
    slots: Mapping[str, Pack] | None = None
    inputs: tuple[Input | Rows, ...] = ()
    reach: Reach | None = None

    def slot_values(
        self, name: str, annotation: Any, ctx: PackContext
    ) -> Iterator[tuple[str, float]]:
        """``(slot, value)`` of this option (the field ``name`` of type ``annotation``)."""
        if self.slots is not None:
            for slot, pack in self.slots.items():
                yield slot, float(pack(ctx))
            return
        value = getattr(ctx.config, name)
        if value is None:
            yield name, math.nan
        elif typing.get_origin(annotation) is Literal:
            yield name, float(typing.get_args(annotation).index(value))
        else:
            yield name, float(value)

    def slot_names(self, name: str) -> tuple[str, ...]:
        """The kernel slots of this option (the field ``name``)."""
        return (name,) if self.slots is None else tuple(self.slots)


#: Kernel slots that are no option's: the plant's dynamics (the options that need a plant
#: model them) and the field's overestimate bound (set with each field).
STEP_SLOTS: dict[str, Pack] = {
    "lag_tau_s": lambda c: c.lag_tau_s,
    "accel_max_mps2": lambda c: math.nan if c.accel_max_mps2 is None else c.accel_max_mps2,
    "field_margin_m": lambda c: c.field_margin_m,
}


class KernelConstants(NamedTuple):
    """Constants of the step (docs/robust_constraint.md), in ``cfg`` by name: the kernels and
    the oracle (``oracle.safety_filter``) read the same values."""

    #: Same-normal / same-point tolerances for feature classification (dimensionless / m).
    tol_g: float = 1e-6
    tol_p_m: float = 1e-6
    #: Half-plane normals this close (each component) are one normal (the largest b kept):
    #: the optima of two nearly parallel rows differ by less than the rounding of the
    #: objective (ρ·ulp(ρ) ≈ 2e-8 at ρ = 1e4), so keeping both leaves the choice between
    #: them to rounding. Dropping the second moves its constraint by ≤ 1e-10·|u| m/s.
    same_normal: float = 1e-10
    #: Sub-arcs per vertex cone (M), fewer when many vertices are found.
    arcs: int = 4
    arcs_many: int = 2
    #: Sides of the polygonal bound of ‖u‖ in the inertia pass of "beta"/"local_beta", and
    #: of the trust region around the plant velocity.
    norm_sides: int = 16
    trust_sides: int = 8
    #: Allowance on E for a plant simulated with a step h ≤ dt/10 (trapezoid, per-step clip):
    #: the discretisation error is ≤ h²/(12τ²)·E + a_max·h²/8 (docs/robust_constraint.md).
    drift_rel: float = 0.05
    drift_abs_m: float = 1e-5
    #: The braking check's sample spacing σ and integration allowance (braking.py).
    spacing_m: float = braking.SPACING_M
    allow_rel: float = braking.ALLOW_REL
    allow_abs_m: float = braking.ALLOW_ABS_M
    #: The braking gate's candidate fractions of the command, and how many there are.
    scales: tuple[float, ...] = braking.SCALES
    nscales: int = len(braking.SCALES)
    #: A cooperative pair's split of its constraint: each robot enforces this part of α·h
    #: (Wang, Ames & Egerstedt 2017), dimensionless.
    neighbour_share: float = 0.5
    #: The side preference's margin beyond a neighbour's ball: its danger disc (m).
    side_pad_m: float = 0.1


CONSTANTS = KernelConstants()

#: The inputs of every step (filled by ``variants.filter_step``); then each option's own.
STEP_INPUTS: tuple[Input | Rows, ...] = (
    Input("x_m"),
    Input("y_m"),
    Input("yaw_rad"),
    Input("u_ref_x"),
    Input("u_ref_y"),
    Input("pose_age_s"),
    Input("v_now_x"),
    Input("v_now_y"),
    Input("has_v_now"),
    Input("v_now_age_s"),
    Input("lipschitz_defect_m"),
)


@dataclass(frozen=True)
class Declared:
    """The options of a config model, read once from its fields (what the rest derives from)."""

    options: dict[str, Option]
    annotations: dict[str, Any]
    inputs: tuple[Input | Rows, ...] = field(default=())

    @classmethod
    def of(cls, model: Any) -> Declared:
        """The fields of the pydantic ``model`` that carry an :class:`Option`, in order."""
        options: dict[str, Option] = {}
        annotations: dict[str, Any] = {}
        for name, info in model.model_fields.items():
            opt = next((m for m in info.metadata if isinstance(m, Option)), None)
            if opt is not None:
                options[name] = opt
                annotations[name] = info.annotation
        inputs = STEP_INPUTS + tuple(i for o in options.values() for i in o.inputs)
        return cls(options, annotations, inputs)

    def choices(self, name: str) -> tuple[str, ...]:
        """The values of the choice option ``name`` (a Literal), in order: its slot holds the
        position of its value among them."""
        assert typing.get_origin(self.annotations[name]) is Literal, name
        return tuple(str(v) for v in typing.get_args(self.annotations[name]))

    def cfg_entries(self) -> tuple[tuple[str, int], ...]:
        """``(slot, width)`` of ``cfg``: the options' slots, :data:`STEP_SLOTS`, the constants."""
        slots = [s for n, o in self.options.items() for s in o.slot_names(n)]
        widths = [len(v) if isinstance(v, tuple) else 1 for v in CONSTANTS]
        return (
            *((s, 1) for s in slots),
            *((s, 1) for s in STEP_SLOTS),
            *zip(KernelConstants._fields, widths, strict=True),
        )

    def input_entries(self) -> tuple[tuple[str, int], ...]:
        """``(name, width)`` of the fixed part of ``inp`` (a :class:`Rows` input: its count and
        offset)."""
        out: list[tuple[str, int]] = []
        for i in self.inputs:
            if isinstance(i, Rows):
                out += [(f"{i.name}_count", 1), (f"{i.name}_at", 1)]
            else:
                out.append((i.name, i.width))
        return tuple(out)

    def rows_layout(self, config: Any, fixed: int) -> tuple[int, dict[str, int]]:
        """``inp``'s length for ``config`` and where each :class:`Rows` input starts: after the
        ``fixed`` numbers, in order, each ``width`` × its capacity (the config's value)."""
        at = fixed
        offsets: dict[str, int] = {}
        for i in self.inputs:
            if isinstance(i, Rows):
                offsets[f"{i.name}_at"] = at
                at += i.width * int(getattr(config, i.capacity))
        return at, offsets

    def cfg_values(self, ctx: PackContext) -> Iterator[tuple[str, float | tuple[float, ...]]]:
        """``(slot, value)`` of every slot of ``cfg`` for ``ctx``."""
        for name, opt in self.options.items():
            yield from opt.slot_values(name, self.annotations[name], ctx)
        for slot, pack in STEP_SLOTS.items():
            yield slot, float(pack(ctx))
        for slot in KernelConstants._fields:
            value: float | tuple[float, ...] = getattr(CONSTANTS, slot)
            yield slot, tuple(map(float, value)) if isinstance(value, tuple) else float(value)

    def reach_m(self, ctx: ReachContext) -> float:
        """The filter's reach R (m; docs/robust_constraint.md §9): at no estimate does the
        command depend on the field where the field is more than R, for |u| ≤ V.

        ``ε' = ε + Σ eps_m``, ``γ_in = γ + Σ gamma_m`` over the options' :class:`Reach`;
        with T the largest threshold and ℓ the largest read distance of their stages,
        ``R = T + ℓ + L`` (+ :data:`REACH_ROUNDING_M`). Unbounded without V."""
        if ctx.config.v_max_mps is None:
            return math.inf
        reaches = [o.reach for o in self.options.values() if o.reach is not None]
        ball = Ball(
            float(ctx.config.epsilon_m) + sum(r.eps_m(ctx) for r in reaches if r.eps_m),
            float(ctx.config.gamma_m) + sum(r.gamma_m(ctx) for r in reaches if r.gamma_m),
        )
        stages = [s for r in reaches if r.stage and (s := r.stage(ctx, ball)) is not None]
        threshold = max((s.threshold_m for s in stages), default=0.0)
        read = max((s.read_m for s in stages), default=0.0)
        return threshold + read + ctx.lipschitz_defect_m + REACH_ROUNDING_M
