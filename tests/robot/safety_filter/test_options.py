"""Every declared filter option reaches the kernel, the packing and the flags.

The declarations are the fields of FilterConfig with an Option
(robot/safety_filter/options.py); nothing else lists them. These tests walk the
declarations and fail for an option that does not get to where it must: a kernel slot
or input no kernel reads, an input the step does not fill, a value that does not change
what the kernel is given, a flag missing from the filter node or from replay.
"""

from __future__ import annotations

import dis
import itertools
import math
import typing
from collections.abc import Iterator
from typing import Annotated, Any, Literal

import numpy as np
import pytest
from pydantic import BaseModel

from app.replay import cli as replay
from robot.safety_filter import __main__ as node_cli
from robot.safety_filter import fast, variants
from robot.safety_filter.config import DECLARED, FilterConfig
from robot.safety_filter.options import Declared, Input, Option, Rows
from safenav.errors import ConfigError
from safenav.plantspec import FirstOrderLagSpec

LAG = FirstOrderLagSpec(model="first_order_lag", tau_s=0.6, accel_max_mps2=0.3)
#: Every option's effect visible: V set (the timed options need it), a lagging plant.
BASE = FilterConfig(v_max_mps=0.5)


def _reads(code: Any, layout: str) -> Iterator[str]:
    """The names read as ``<layout>.<name>`` in ``code`` (and the code it nests)."""
    ops = list(dis.get_instructions(code))
    for a, b in itertools.pairwise(ops):
        if (
            a.opname in ("LOAD_GLOBAL", "LOAD_ATTR")
            and a.argval == layout
            and b.opname == "LOAD_ATTR"
        ):
            yield b.argval
    for const in code.co_consts:
        if hasattr(const, "co_code"):
            yield from _reads(const, layout)


def _kernel_reads(layout: str) -> set[str]:
    kernels = [f for f in vars(fast).values() if hasattr(f, "py_func")]
    assert len(kernels) > 20
    return {n for k in kernels for n in _reads(k.py_func.__code__, layout)}


def _another(name: str) -> Any:
    """A valid value of option ``name`` other than BASE's."""
    info = FilterConfig.model_fields[name]
    value = getattr(BASE, name)
    if name == "sources":
        return [{"name": "scan", "kind": "laser_scan"}]
    if name == "footprint":
        return 0.2  # a radius (m)
    ann = info.annotation
    if typing.get_origin(ann) is Literal:
        choices = typing.get_args(ann)
        return choices[(choices.index(value) + 1) % len(choices)]
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 1
    return 0.5 if value is None else value * 1.5 + 0.01


def test_every_option_has_kernel_slots_or_inputs_and_a_kernel_reads_each() -> None:
    assert len(DECLARED.options) >= 13
    slots_read = _kernel_reads("C")
    inputs_read = _kernel_reads("IN")
    for name, opt in DECLARED.options.items():
        slots = opt.slot_names(name)
        inputs = [  # a variable-count input is read through its count and offset
            n
            for i in opt.inputs
            for n in ((f"{i.name}_count", f"{i.name}_at") if isinstance(i, Rows) else (i.name,))
        ]
        assert slots or inputs, f"{name} reaches no kernel: no slot, no input"
        for slot in slots:
            assert slot in fast.C._fields, (name, slot)
            assert slot in slots_read, f"{name}: no kernel reads cfg[C.{slot}]"
        for i in opt.inputs:
            # a variable count of rows is read through its count and its offset
            names = (f"{i.name}_count", f"{i.name}_at") if isinstance(i, Rows) else (i.name,)
            for inp in names:
                assert inp in fast.IN._fields, (name, inp)
                assert inp in inputs_read, f"{name}: no kernel reads inp[IN.{inp}]"
    # the slots that are no option's, the constants and every step input are read too
    assert set(fast.C._fields) <= slots_read
    assert set(fast.IN._fields) <= inputs_read


def test_the_step_fills_every_input_by_name() -> None:
    fillers = (
        variants.filter_step,
        variants._first_pass_python,
        variants._fill_obstacles,
        variants._KernelPlan.__init__,
    )
    filled = {n for f in fillers for n in _reads(f.__code__, "_IN")}
    assert set(fast.IN._fields) <= filled


@pytest.mark.parametrize("name", list(DECLARED.options))
def test_an_options_value_changes_what_the_kernel_is_given(name: str) -> None:
    other = BASE.replace(**{name: _another(name)})
    a = dict(BASE.kernel_values(LAG, 0.027))
    b = dict(other.kernel_values(LAG, 0.027))
    assert set(a) == set(fast.C._fields)
    opt = DECLARED.options[name]
    changed = [s for s in opt.slot_names(name) if not _same(a[s], b[s])]
    if opt.slots == {}:  # read outside the kernel's cfg: the step's plan differs
        plans = [variants._KernelPlan(c, LAG, variants.rcbf_params(c)) for c in (BASE, other)]
        first = plans[0].python_first_pass != plans[1].python_first_pass
        rows = len(plans[0].inp) != len(plans[1].inp)  # room for a variable count of rows
        assert first or rows, name
    else:
        assert changed, f"{name}: {getattr(BASE, name)!r} → {_another(name)!r} changes no slot"


def _same(a: float | tuple[float, ...], b: float | tuple[float, ...]) -> bool:
    return bool(np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True))


def test_the_kernel_vector_is_packed_by_name() -> None:
    cfg = FilterConfig(v_max_mps=0.6, constraint="ball", braking=True, rate_hz=10.0)
    plan = variants._KernelPlan(cfg, LAG, variants.rcbf_params(cfg, 0.027))
    c = fast.C
    assert plan.cfg[c.v_max_mps] == 0.6
    assert plan.cfg[c.constraint] == 1.0  # "ball", the second choice
    assert (plan.cfg[c.period_s], plan.cfg[c.command_jitter_s]) == (0.1, 0.05)
    assert (plan.cfg[c.lag_tau_s], plan.cfg[c.accel_max_mps2]) == (0.6, 0.3)
    assert plan.cfg[c.field_margin_m] == 0.027
    assert plan.cfg[c.gamma_in] > plan.cfg[c.gamma_m] == 0.29  # braking's inner γ
    n = int(plan.cfg[c.nscales])
    assert plan.cfg[c.scales : c.scales + n].tolist() == [1.0, 0.75, 0.5, 0.3, 0.15]
    unbounded = dict(FilterConfig().kernel_values(LAG, 0.0))
    assert math.isnan(unbounded["v_max_mps"])  # None → NaN


def _flag(name: str) -> tuple[str, list[str], Any]:
    """The flag of option ``name``, its command line and the value it sets."""
    (flag,) = [f for f in node_cli.FLAGS if f.field == name]
    value = _another(name)
    if flag.kind == "bool":
        return flag.flag, [flag.flag if value else f"--no-{flag.flag[2:]}"], value
    return flag.flag, [flag.flag, str(value)], value


@pytest.mark.parametrize("name", list(DECLARED.options))
def test_every_option_has_a_flag_of_the_node_and_of_replay_that_sets_it(name: str) -> None:
    flag, argv, value = _flag(name)
    value = getattr(BASE.replace(**{name: value}), name)  # as the config holds it
    base = ["--v-max", "0.5"] if name != "v_max_mps" else []
    node = node_cli.load_config(node_cli.build_parser().parse_args([*base, *argv]))
    assert getattr(node, name) == value, flag
    args = replay.build_parser().parse_args(["bag.mcap", *base, *argv])
    filt, _ = replay.filter_from_args(args)
    assert getattr(filt, name) == value, flag


def test_a_bad_flag_value_names_the_flag() -> None:
    for argv, flag in (
        (["--constraint", "wedge"], "--constraint"),
        (["--ball-samples", "many"], "--ball-samples"),
        (["--epsilon", "x"], "--epsilon"),
    ):
        with pytest.raises(ConfigError, match=flag):
            node_cli.load_config(node_cli.build_parser().parse_args(argv))


class _WithNeighbours(BaseModel):
    """A config of the shape a neighbour option would have: rows of a variable count."""

    rate_hz: Annotated[float, Option("rate, Hz")] = 10.0
    max_neighbours: Annotated[int, Option("most neighbours a step is given")] = 3
    neighbours: Annotated[
        bool,
        Option(
            "neighbour robots as obstacles",
            off=False,
            inputs=(Input("neighbours_stamp_s"), Rows("neighbour", 5, "max_neighbours")),
        ),
    ] = False


def test_a_variable_length_input_gets_a_count_an_offset_and_room_after_the_fixed_ones() -> None:
    decl = Declared.of(_WithNeighbours)
    entries = dict(decl.input_entries())
    fixed = sum(entries.values())
    assert {"neighbours_stamp_s", "neighbour_count", "neighbour_at"} <= set(entries)
    assert "neighbour" not in entries  # its rows are not in the fixed part
    length, at = decl.rows_layout(_WithNeighbours(max_neighbours=4), fixed)
    assert at == {"neighbour_at": fixed}
    assert length == fixed + 5 * 4
    assert {s for s, _ in decl.cfg_entries()} >= {"rate_hz", "max_neighbours", "neighbours"}


def test_replay_says_when_options_that_model_the_plant_run_without_one(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert replay.main(["missing.mcap", "--braking", "--v-max", "0.5"]) == 2  # no such bag
    out = capsys.readouterr().out
    assert "braking model the base's dynamics" in out
    assert replay.main(["missing.mcap", "--latency-aware", "--v-max", "0.5"]) == 2
    assert "dynamics" not in capsys.readouterr().out  # latency_aware does not model it
