"""Configuration at the edges: YAML files, pydantic models, layers, numeric flags.

Every node's config is a frozen pydantic model; a bad value raises
:class:`~safenav.errors.ConfigError` naming the source (file or ``command
line``), the dotted field and the value, before anything runs:

- :func:`load_yaml_mapping` — a YAML file whose top level is a mapping.
- :func:`model_from_dict` / :func:`config_error` — the one conversion of a
  pydantic ValidationError into a ConfigError (union tags left out of the
  field, :class:`~safenav.errors.RuleError` for cross-field rules).
- :func:`read_scenario` — a scenario file as a mapping: each node reads its
  own sections of it (its config class's ``scenario_values(data)``).
- :func:`layered_config` / :func:`config_from_args` — scenario sections →
  ``--config`` file → flags, each layer validated in turn.
- :class:`Setting` / :func:`model_flags` — a field documented once (its ``Annotated``
  metadata) has a flag derived from it: name, kind (number, whole number, switch,
  choice) and help.
- :func:`parse_float` / :func:`parse_int` / :func:`parse_point` — command-line numbers.
"""

from __future__ import annotations

import argparse
import math
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple, Protocol, Self, TypeVar, cast

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from safenav.errors import ConfigError, RuleError
from safenav.io import yaml_problem

ModelT = TypeVar("ModelT", bound=BaseModel)


def load_yaml_mapping(path: str | Path) -> dict[str, Any]:
    """Read a YAML file whose top level is a mapping; ConfigError names the file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError("file not found", source=p)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror or exc}", source=p) from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"not valid YAML at {yaml_problem(exc)}", source=p) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError("top level must be a mapping", source=p, value=type(data).__name__)
    return data


def model_from_dict(
    cls: type[ModelT], data: object, *, source: str | Path | None, prefix: str | None = None
) -> ModelT:
    """Validate ``data`` as ``cls``; the first problem becomes a ConfigError naming the field
    (under ``prefix``: the section ``data`` is, e.g. ``stack``)."""
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        raise config_error(exc, data, source=source, prefix=prefix) from None


def config_error(
    exc: ValidationError, data: object, *, source: str | Path | None, prefix: str | None = None
) -> ConfigError:
    """The first problem of a pydantic ValidationError (of ``data``) as a ConfigError.

    The field is the dotted location (list indices as ``name[i]``) as the user
    wrote it: the tags pydantic adds for the members of a union (the
    discriminator's value, a ``...Spec`` class name) are left out; a
    :class:`RuleError` raised by a model's cross-field rule adds the field it
    names.
    """
    err = exc.errors(include_url=False)[0]
    parts: list[str] = [prefix] if prefix else []
    node: object = data
    for p in err["loc"]:
        if isinstance(node, dict) and p not in node:
            continue  # a union member's tag, not a key of the input
        if isinstance(p, int) and parts:
            parts[-1] = f"{parts[-1]}[{p}]"
        else:
            parts.append(str(p))
        node = _child(node, p)
    problem = err["msg"]
    value = err.get("input")
    shown = not isinstance(value, dict) and "input" in err
    rule = (err.get("ctx") or {}).get("error")
    if isinstance(rule, RuleError):
        parts.append(rule.field)
        problem, value, shown = rule.problem, rule.value, True
    return ConfigError(
        problem,
        source=source,
        field=".".join(parts) or None,
        value=value if shown else None,
        has_value=shown,
    )


def _child(node: object, key: int | str) -> object:
    """``node[key]`` for a mapping or a list, or None when there is no such item."""
    if isinstance(node, dict):
        return node.get(key)
    if isinstance(node, list) and isinstance(key, int) and -len(node) <= key < len(node):
        return node[key]
    return None


def read_scenario(path: str | Path) -> tuple[dict[str, Any], str]:
    """A scenario file as a mapping and its name (for messages); ConfigError names the file.

    Nodes read only their own sections (``cls.scenario_values(data)``); the
    whole file is validated by the simulator and the launcher
    (``sim.scenario.load_scenario``). A shipped scenario is given by its path
    (e.g. ``sim/scenarios/fig1_room.yaml``); ``safenav up NAME`` resolves names.
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError(
            "scenario file not found (give its path, e.g. sim/scenarios/fig1_room.yaml)",
            source=p,
        )
    data = load_yaml_mapping(p)
    return data, str(p)


def scenario_mapping(
    scenario: Mapping[str, Any] | BaseModel, source: str | Path | None = None
) -> tuple[dict[str, Any], str | None]:
    """A scenario as a mapping of its sections and its source (for messages): a mapping as it
    is, or a validated scenario model (its ``source``/``name`` attributes name it)."""
    if isinstance(scenario, BaseModel):
        name = getattr(scenario, "source", None) or getattr(scenario, "name", None)
        return scenario.model_dump(), str(source or name) if (source or name) else None
    return dict(scenario), str(source) if source else None


class NodeConfig(BaseModel):
    """Base of every node's config: frozen, no unknown keys, validated with ConfigErrors.

    A node reads its own sections of a scenario: :meth:`scenario_values` maps
    the scenario's sections to the config's keys (subclasses override it).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    @classmethod
    def from_dict(
        cls, data: Any, *, source: str | Path | None = None, prefix: str | None = None
    ) -> Self:
        """Validate a mapping; ConfigError names the source and the field (under ``prefix``,
        the scenario section the mapping is)."""
        return model_from_dict(cls, data, source=source, prefix=prefix)

    @staticmethod
    def scenario_values(data: Mapping[str, Any], source: str | None = None) -> dict[str, Any]:
        """The config keys a scenario's sections set (none by default); a bad section value
        raises ConfigError naming ``source`` and the section's field (``filter.beta``)."""
        del data, source
        return {}

    @classmethod
    def from_scenario(
        cls,
        scenario: Mapping[str, Any] | BaseModel,
        overrides: Mapping[str, Any] | None = None,
        *,
        source: str | Path | None = None,
    ) -> Self:
        """The scenario's settings for this node, then ``overrides``."""
        data, src = scenario_mapping(scenario, source)
        values = cls.scenario_values(data, src)
        return cls.from_dict({**values, **(overrides or {})}, source=src)


def layered_config(
    cls: type[ModelT], layers: Sequence[tuple[Mapping[str, Any], str | None]]
) -> ModelT:
    """Merge mappings left to right (later keys win) and validate after each layer.

    A bad value raises ConfigError naming the source of the first layer that
    made the merged mapping invalid, and the field.
    """
    data: dict[str, Any] = {}
    result: ModelT | None = None
    for layer, source in layers:
        data = {**data, **layer}
        result = model_from_dict(cls, data, source=source)
    return result if result is not None else model_from_dict(cls, data, source=None)


@dataclass(frozen=True)
class Setting:
    """A config field's documentation, given as its ``Annotated`` metadata: what it means,
    with its unit. Every field that carries one has a command-line flag (:func:`model_flags`).
    """

    doc: str


#: How a flag's text is read (``yaml``: a list or a mapping, in YAML's flow form).
FlagKind = Literal["float", "int", "bool", "choice", "yaml"]


class Flag(NamedTuple):
    """A command-line flag of a config field: the flag, its argparse dest, the field, the help
    text, and how its text is read (``float``, ``int``, ``bool``: ``--x`` / ``--no-x``, or
    ``choice`` among ``choices``)."""

    flag: str
    dest: str
    field: str
    help: str
    kind: FlagKind = "float"
    choices: tuple[str, ...] = ()


#: Unit suffixes a field name loses in its flag (``alpha_per_s`` → ``--alpha``).
_UNITS = ("_per_s", "_mps2", "_mps", "_hz", "_m", "_s")


def model_flags(cls: type[BaseModel]) -> tuple[Flag, ...]:
    """The flags of every field of ``cls`` documented with a :class:`Setting`, in field order:
    ``--`` and the name without its unit suffix, ``_`` as ``-`` (``v_max_mps`` → ``--v-max``);
    booleans as ``--x`` / ``--no-x``, a Literal as a choice, the help from the Setting and the
    default."""
    out: list[Flag] = []
    for name, info in cls.model_fields.items():
        setting = next((m for m in info.metadata if isinstance(m, Setting)), None)
        if setting is None:
            continue
        stem = next((name[: -len(u)] for u in _UNITS if name.endswith(u)), name)
        flag = "--" + stem.replace("_", "-")
        kind, choices = _flag_kind(info.annotation)
        text = f"{setting.doc} (default {info.default})"
        out.append(Flag(flag, stem, name, text, kind, choices))
    return tuple(out)


def _flag_kind(annotation: Any) -> tuple[FlagKind, tuple[str, ...]]:
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    union = typing.get_origin(annotation) in (typing.Union, types.UnionType)
    members = args if union else [annotation]
    if any(m in _COLLECTIONS or typing.get_origin(m) in _COLLECTIONS for m in members):
        return "yaml", ()
    base = args[0] if union else None
    t = annotation if base is None else base
    if typing.get_origin(t) is Literal:
        return "choice", tuple(str(a) for a in typing.get_args(t))
    if t is bool:
        return "bool", ()
    if t is int:
        return "int", ()
    return "float", ()


_COLLECTIONS = (list, tuple, dict)


def _as_flag(f: Flag | tuple[str, str, str, str]) -> Flag:
    return f if isinstance(f, Flag) else Flag(*f)


class FromScenario(Protocol):
    @staticmethod
    def scenario_values(data: Mapping[str, Any], source: str | None = None) -> dict[str, Any]: ...


def add_layer_args(
    parser: argparse.ArgumentParser,
    flags: Sequence[Flag | tuple[str, str, str, str]],
    *,
    section: str,
    config_help: str,
    scenario_required: bool = False,
) -> None:
    """``--scenario``, ``--config`` and the ``flags`` of one node's CLI."""
    parser.add_argument(
        "--scenario",
        required=scenario_required,
        help=f"scenario YAML file; its {section} section is used",
    )
    parser.add_argument("--config", help=config_help)
    add_flags(parser, flags)


def add_flags(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    flags: Sequence[Flag | tuple[str, str, str, str]],
) -> None:
    """The ``flags``' arguments (read by :func:`flag_values`)."""
    for f in map(_as_flag, flags):
        if f.kind == "bool":
            parser.add_argument(
                f.flag, dest=f.dest, action=argparse.BooleanOptionalAction, help=f.help
            )
        elif f.kind == "choice":
            parser.add_argument(f.flag, dest=f.dest, metavar="|".join(f.choices), help=f.help)
        else:
            parser.add_argument(f.flag, dest=f.dest, help=f.help)


def flag_values(
    args: argparse.Namespace, flags: Sequence[Flag | tuple[str, str, str, str]]
) -> dict[str, Any]:
    """The config values given as flags (ConfigError names a bad flag)."""
    out: dict[str, Any] = {}
    for f in map(_as_flag, flags):
        text = getattr(args, f.dest, None)
        if text is None:
            continue
        if f.kind == "bool":
            out[f.field] = bool(text)
        elif f.kind == "choice":
            if text not in f.choices:
                known = ", ".join(f.choices)
                raise ConfigError(f"must be one of {known}", field=f.flag, value=text)
            out[f.field] = text
        elif f.kind == "int":
            out[f.field] = parse_int(text, f.flag)
        elif f.kind == "yaml":
            out[f.field] = parse_yaml(text, f.flag)
        else:
            out[f.field] = parse_float(text, f.flag)
    return out


def config_from_args(
    cls: type[ModelT],
    args: argparse.Namespace,
    flags: Sequence[Flag | tuple[str, str, str, str]],
    *,
    extra: Mapping[str, Any] | None = None,
) -> ModelT:
    """Layers, later wins: defaults, the scenario's sections (``--scenario FILE``),
    ``--config``, the flags."""
    layers: list[tuple[Mapping[str, Any], str | None]] = []
    if getattr(args, "scenario", None):
        data, source = read_scenario(args.scenario)
        layers.append((cast("FromScenario", cls).scenario_values(data, source), source))
    if args.config:
        layers.append((load_yaml_mapping(args.config), args.config))
    layers.append(({**flag_values(args, flags), **(extra or {})}, "command line"))
    return layered_config(cls, layers)


def parse_float(text: str | None, name: str) -> float | None:
    """A CLI number as a finite float (None stays None); ConfigError names the option."""
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        raise ConfigError("must be a number", field=name, value=text) from None
    if not math.isfinite(value):
        raise ConfigError("must be finite", field=name, value=text)
    return value


def parse_yaml(text: str, name: str) -> Any:
    """A CLI value in YAML's flow form (``0.2``, ``[[0.2, 0.1], ...]``, ``[{name: scan}]``);
    ConfigError names the option."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        msg = f"must be YAML (a number, [a, list] or {{a: mapping}}): {exc}".replace("\n", " ")
        raise ConfigError(msg, field=name, value=text) from None


def parse_int(text: str, name: str) -> int:
    """A CLI whole number; ConfigError names the option."""
    try:
        return int(text)
    except ValueError:
        raise ConfigError("must be a whole number", field=name, value=text) from None


#: ``--t0 run`` / ``--fault-t0 run``: the time origin is the run's start, which the
#: launcher tells every node (RunStart on the bus) once all are alive; until then it is
#: +inf (nothing has started: every ``now − t0`` is −inf).
T0_RUN = "run"


def parse_t0(text: str | None, name: str) -> float | None:
    """A time origin on the monotonic clock (None stays None); ``run`` gives +inf, to be
    set when the run's start arrives (:data:`T0_RUN`)."""
    if text is not None and text.strip() == T0_RUN:
        return math.inf
    return parse_float(text, name)


def parse_point(text: str | None, name: str) -> tuple[float, float] | None:
    """A CLI point ``X,Y`` (m) as floats (None stays None); ConfigError names the option."""
    if text is None:
        return None
    parts = text.split(",")
    if len(parts) != 2:
        raise ConfigError("must be X,Y (metres)", field=name, value=text)
    x = parse_float(parts[0], name)
    y = parse_float(parts[1], name)
    assert x is not None
    assert y is not None
    return (x, y)
