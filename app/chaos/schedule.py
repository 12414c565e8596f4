"""A chaos run's fault schedule: timed events as data, drawn from the run's seed.

A :class:`Schedule` is a frozen, validated list of events, each ``(t_s, kind,
target, parameters)`` with ``t_s`` in seconds since the stack's t0 (the run's
t = 0, the origin of the zone timeline and of every fault window). Each kind is
one class that registers itself (:attr:`Event.KINDS`): its fields and their
bounds, how it is drawn, what it does to the running stack
(:meth:`Event.run`, through :class:`Actions`) or to a service's bus
(:meth:`Event.bus_rules`, FaultyBus rules given to that service at start):

- ``pause`` — SIGSTOP one onboard or edge process, SIGCONT after at most 2 s;
- ``restart`` — kill an edge service, start it again after a gap;
- ``partition`` — a window in which a service's bus passes nothing (it heals);
- ``netem`` — delay, jitter and loss on one key expression of one service, for a window;
- ``cpu_hog`` — a spinning process pinned to one core, for a bounded time;
- ``clock_step`` — restart the EDF server with its wall clock stepped back
  (``SAFENAV_WALL_CLOCK_OFFSET_S`` in its environment).

Rules checked on every schedule, drawn or read from a file: events on one
process do not overlap (a restart keeps its process busy for its gap plus
:data:`RESTART_ALLOWANCE_S`), and at most one CPU hog runs at a time (at most
one core). :func:`draw` is the one function that makes a schedule from a
seed; a schedule file (:func:`load_schedule`) may also repeat an event.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal, Protocol, Self

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from app.stack import EDGE, SERVICES
from safenav.bus.base import validate_key_expr
from safenav.clock import WALL_CLOCK_OFFSET_ENV
from safenav.errors import ConfigError, RuleError
from safenav.io import yaml_problem
from safenav.runtime.config import model_from_dict
from safenav.topics import DEFAULT_ROBOT, Topics

#: The environment variable a process's wall clock offset comes from (s; safenav.clock).
OFFSET_ENV = WALL_CLOCK_OFFSET_ENV
#: Longest pause (s).
PAUSE_MAX_S = 2.0
#: How long a restarted service may take to be alive again (s; measured 2–7 s, design § 6):
#: no other event acts on its process meanwhile.
RESTART_ALLOWANCE_S = 10.0
#: Events are drawn to start no earlier than this (s since t0): the robot is moving.
FIRST_EVENT_S = 0.5

Seconds = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Rng = np.random.Generator


class Actions(Protocol):
    """What an event may do to the running stack (the driver implements it on a Stack)."""

    def pause(self, name: str, seconds: float) -> float:
        """SIGSTOP ``name``, SIGCONT after ``seconds``; returns how long it was stopped."""
        ...

    def kill(self, name: str) -> None:
        """Kill ``name`` (SIGKILL: a crash)."""
        ...

    def sleep(self, seconds: float) -> bool:
        """Wait; False when the run ended meanwhile."""
        ...

    def restart(self, name: str, env: Mapping[str, str] | None = None) -> float:
        """Start ``name`` again (``env`` added to its environment); seconds until alive."""
        ...

    def hog(self, core: int, seconds: float) -> dict[str, Any]:
        """Spin on one core (``core`` an index into the cores this process may use)."""
        ...


class Event(BaseModel):
    """One timed fault: ``kind`` (the registered class), ``t_s`` (s since the stack's t0)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    #: Every kind by name, in definition order (each subclass registers itself).
    KINDS: ClassVar[dict[str, type[Event]]] = {}

    kind: str
    t_s: Seconds

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        kind = cls.model_fields["kind"].default
        if isinstance(kind, str):  # a kind (the shared bases below have none)
            Event.KINDS[kind] = cls

    @property
    def process(self) -> str | None:
        """The process this event acts on (None: a bus or the host)."""
        return None

    @property
    def end_s(self) -> float:
        """When the event is planned to be over (s since t0)."""
        return self.t_s

    @property
    def busy_until_s(self) -> float:
        """Until when no other event may act on :attr:`process` (s since t0)."""
        return self.end_s

    def bus_rules(self) -> dict[str, list[dict[str, Any]]]:
        """FaultyBus rules per service that carry this event (a bus-level event)."""
        return {}

    def run(self, act: Actions) -> dict[str, Any]:
        """Do the event on the running stack; what happened (a process-level event)."""
        del act
        return {}

    @property
    def on_bus(self) -> bool:
        """True when the services' buses carry the event (no action at run time)."""
        return bool(self.bus_rules())

    def label(self) -> str:
        """A short description, e.g. ``pause safety_filter 0.45 s``."""
        return self.kind

    @classmethod
    def draw(cls, rng: Rng, horizon_s: float) -> Event:
        """A random event of this kind starting in [FIRST_EVENT_S, horizon_s)."""
        raise NotImplementedError


def _t(rng: Rng, horizon_s: float) -> float:
    return _r(rng.uniform(FIRST_EVENT_S, max(horizon_s, FIRST_EVENT_S + 1e-3)))


def _r(v: float) -> float:
    """Parameters are kept to the millisecond (readable records; exact round trips)."""
    return round(float(v), 3)


def _pick(rng: Rng, options: tuple[str, ...] | list[str]) -> str:
    return str(options[int(rng.integers(len(options)))])


class _Targeted(Event):
    """An event on one service: ``target``, one of :attr:`TARGETS`."""

    #: The services the kind may act on, and what the target is called in a message.
    TARGETS: ClassVar[tuple[str, ...]] = tuple(SERVICES)
    ROLE: ClassVar[str] = "a target"
    target: str

    @field_validator("target")
    @classmethod
    def _known(cls, v: str) -> str:
        if v not in cls.TARGETS:
            raise ValueError(f"{cls.ROLE} must be one of {', '.join(cls.TARGETS)}")
        return v

    @classmethod
    def draw_target(cls, rng: Rng) -> str:
        return _pick(rng, cls.TARGETS)


class _OnProcess(_Targeted):
    """An event on the target's process (no other event acts on it meanwhile)."""

    @property
    def process(self) -> str:
        return self.target


class _Lasting(Event):
    """An event that lasts ``duration_s`` from ``t_s``."""

    duration_s: Annotated[float, Field(gt=0.0, le=60.0, allow_inf_nan=False)]

    @property
    def end_s(self) -> float:
        return self.t_s + self.duration_s


class PauseEvent(_OnProcess, _Lasting):
    """SIGSTOP ``target`` (any onboard or edge process), SIGCONT ``duration_s`` later."""

    ROLE = "a paused process"
    kind: Literal["pause"] = "pause"
    duration_s: Annotated[float, Field(gt=0.0, le=PAUSE_MAX_S, allow_inf_nan=False)]

    def run(self, act: Actions) -> dict[str, Any]:
        return {"paused_s": _r(act.pause(self.target, self.duration_s))}

    def label(self) -> str:
        return f"pause {self.target} {self.duration_s:g} s"

    @classmethod
    def draw(cls, rng: Rng, horizon_s: float) -> PauseEvent:
        t = _t(rng, horizon_s)
        return cls(t_s=t, target=cls.draw_target(rng), duration_s=_r(rng.uniform(0.1, 2.0)))


class RestartEvent(_OnProcess):
    """Kill edge service ``target`` (SIGKILL), start it again ``down_s`` later."""

    TARGETS = tuple(EDGE)
    ROLE = "a restarted service"
    kind: Literal["restart"] = "restart"
    down_s: Annotated[float, Field(ge=0.0, le=30.0, allow_inf_nan=False)] = 0.0

    @property
    def end_s(self) -> float:
        return self.t_s + self.down_s

    @property
    def busy_until_s(self) -> float:
        return self.end_s + RESTART_ALLOWANCE_S

    def run(self, act: Actions) -> dict[str, Any]:
        act.kill(self.target)
        if not act.sleep(self.down_s):
            return {"restarted": False}
        return {"restarted": True, "alive_after_s": _r(act.restart(self.target))}

    def label(self) -> str:
        return f"restart {self.target} after {self.down_s:g} s"

    @classmethod
    def draw(cls, rng: Rng, horizon_s: float) -> RestartEvent:
        t = _t(rng, horizon_s)
        return cls(t_s=t, target=cls.draw_target(rng), down_s=_r(rng.uniform(0.0, 3.0)))


class _OnBus(_Targeted, _Lasting):
    """An event on ``target``'s bus: the traffic on ``key_expr`` in ``direction``."""

    key_expr: str = "safenav/**"
    direction: Literal["in", "out", "both"] = "both"

    @field_validator("key_expr")
    @classmethod
    def _key(cls, v: str) -> str:
        try:
            validate_key_expr(v)
        except ConfigError as exc:
            raise ValueError(exc.problem) from None
        return v


class PartitionEvent(_OnBus):
    """``target``'s bus passes nothing on ``key_expr`` for ``duration_s``, then heals."""

    ROLE = "a partitioned service"
    kind: Literal["partition"] = "partition"

    def bus_rules(self) -> dict[str, list[dict[str, Any]]]:
        window = [self.t_s, self.end_s]
        rule = {"key_expr": self.key_expr, "direction": self.direction, "partitions": [window]}
        return {self.target: [rule]}

    def label(self) -> str:
        return f"partition {self.target} {self.duration_s:g} s"

    @classmethod
    def draw(cls, rng: Rng, horizon_s: float) -> PartitionEvent:
        t = _t(rng, horizon_s)
        return cls(t_s=t, target=cls.draw_target(rng), duration_s=_r(rng.uniform(0.5, 8.0)))


def netem_links() -> list[tuple[str, str, Literal["in", "out"]]]:
    """Every ``(service, key, direction)`` a netem event may degrade: each topic of
    :class:`safenav.topics.Topics` at each service that publishes it (``out``) or
    subscribes to it (``in``), for the default robot (queries and the launcher aside)."""
    keys = Topics(DEFAULT_ROBOT)
    out: list[tuple[str, str, Literal["in", "out"]]] = []
    for topic in Topics.declared():
        if topic.kind == "queryable":
            continue
        key = str(getattr(keys, topic.name))
        out += [(s, key, "out") for s in topic.publishers if s in SERVICES]
        out += [(s, key, "in") for s in topic.subscribers if s in SERVICES]
    return out


class NetemEvent(_OnBus):
    """Delay (+ jitter, uniform) and loss on ``key_expr`` at ``target``'s bus, for
    ``duration_s`` (a FaultyBus rule with an ``active`` window)."""

    ROLE = "a degraded service"
    kind: Literal["netem"] = "netem"
    key_expr: str
    delay_s: Annotated[float, Field(ge=0.0, le=2.0, allow_inf_nan=False)] = 0.0
    jitter_s: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)] = 0.0
    drop_p: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)] = 0.0

    @model_validator(mode="after")
    def _does_something(self) -> Self:
        if self.delay_s == 0.0 and self.jitter_s == 0.0 and self.drop_p == 0.0:
            raise RuleError("delay_s", "a netem event needs delay_s, jitter_s or drop_p > 0", 0.0)
        return self

    def bus_rules(self) -> dict[str, list[dict[str, Any]]]:
        rule = {
            "key_expr": self.key_expr,
            "direction": self.direction,
            "delay_s": self.delay_s,
            "jitter_s": self.jitter_s,
            "drop_p": self.drop_p,
            "active": [[self.t_s, self.end_s]],
        }
        return {self.target: [rule]}

    def label(self) -> str:
        key = self.key_expr.removeprefix("safenav/")
        return f"netem {self.target} {key} ({self.direction})"

    @classmethod
    def draw(cls, rng: Rng, horizon_s: float) -> NetemEvent:
        t = _t(rng, horizon_s)
        links = netem_links()
        service, key, direction = links[int(rng.integers(len(links)))]
        return cls(
            t_s=t,
            target=service,
            key_expr=key,
            direction=direction,
            delay_s=_r(rng.uniform(0.0, 0.3)),
            jitter_s=_r(rng.uniform(0.0, 0.1)),
            drop_p=_r(rng.uniform(0.0, 0.4)) or 0.001,
            duration_s=_r(rng.uniform(1.0, 10.0)),
        )


class CpuHogEvent(_Lasting):
    """A process spinning on one core for ``duration_s`` beside the stack (``core``: an
    index into the cores the campaign may use, taken modulo their number)."""

    kind: Literal["cpu_hog"] = "cpu_hog"
    core: Annotated[int, Field(ge=0, le=1023)] = 0

    def run(self, act: Actions) -> dict[str, Any]:
        return act.hog(self.core, self.duration_s)

    def label(self) -> str:
        return f"cpu_hog {self.duration_s:g} s"

    @classmethod
    def draw(cls, rng: Rng, horizon_s: float) -> CpuHogEvent:
        t = _t(rng, horizon_s)
        return cls(t_s=t, core=int(rng.integers(2)), duration_s=_r(rng.uniform(1.0, 10.0)))


class ClockStepEvent(_OnProcess):
    """Restart the EDF server with its wall clock offset by ``offset_s`` (< 0: stepped
    back), through :data:`OFFSET_ENV` in its environment (kept for later restarts)."""

    TARGETS = ("edf_server",)
    ROLE = "the clock-stepped service"
    kind: Literal["clock_step"] = "clock_step"
    target: str = "edf_server"
    offset_s: Annotated[float, Field(ge=-86400.0, le=86400.0, allow_inf_nan=False)]

    @field_validator("offset_s")
    @classmethod
    def _steps(cls, v: float) -> float:
        if v == 0.0:
            raise ValueError("a clock step needs offset_s != 0")
        return v

    @property
    def busy_until_s(self) -> float:
        return self.t_s + RESTART_ALLOWANCE_S

    def run(self, act: Actions) -> dict[str, Any]:
        act.kill(self.target)
        alive = act.restart(self.target, {OFFSET_ENV: repr(self.offset_s)})
        return {"restarted": True, "alive_after_s": _r(alive)}

    def label(self) -> str:
        return f"clock_step {self.target} {self.offset_s:+g} s"

    @classmethod
    def draw(cls, rng: Rng, horizon_s: float) -> ClockStepEvent:
        return cls(t_s=_t(rng, horizon_s), offset_s=-_r(rng.uniform(1.0, 600.0)))


#: The kinds' names, in definition order.
KINDS: tuple[str, ...] = tuple(Event.KINDS)

if TYPE_CHECKING:
    AnyEvent = Event
else:  # one tagged union of the registered kinds: a file's event validates as its kind
    from typing import Union

    AnyEvent = Annotated[Union[tuple(Event.KINDS.values())], Field(discriminator="kind")]  # noqa: UP007


class Schedule(BaseModel):
    """A run's events (any order; see the module docstring for the rules)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    events: tuple[AnyEvent, ...] = ()

    @model_validator(mode="after")
    def _rules(self) -> Self:
        evs = self.events
        for j, b in enumerate(evs):
            for i, a in enumerate(evs[:j]):
                same = a.process is not None and a.process == b.process
                if same and a.t_s < b.busy_until_s and b.t_s < a.busy_until_s:
                    raise RuleError(
                        f"events[{j}]",
                        f"{b.label()} at {b.t_s:g} s overlaps events[{i}] ({a.label()} at"
                        f" {a.t_s:g} s, {a.process} busy until {a.busy_until_s:g} s)",
                        b.t_s,
                    )
                hogs = isinstance(a, CpuHogEvent) and isinstance(b, CpuHogEvent)
                if hogs and a.t_s < b.end_s and b.t_s < a.end_s:
                    raise RuleError(
                        f"events[{j}]",
                        f"a second CPU hog at {b.t_s:g} s while events[{i}] runs"
                        f" ({a.t_s:g}-{a.end_s:g} s): at most one core is hogged",
                        b.t_s,
                    )
        return self

    def in_order(self) -> list[tuple[int, Event]]:
        """``(index, event)`` by start time (ties in list order)."""
        return sorted(enumerate(self.events), key=lambda ie: (ie[1].t_s, ie[0]))

    def kinds(self) -> list[str]:
        """The kinds present, in :data:`KINDS` order."""
        have = {e.kind for e in self.events}
        return [k for k in KINDS if k in have]

    def bus_rules(self) -> dict[str, list[dict[str, Any]]]:
        """Every bus-level event's FaultyBus rules, per service (a scenario's ``faults:``)."""
        out: dict[str, list[dict[str, Any]]] = {}
        for e in self.events:
            for service, rules in e.bus_rules().items():
                out.setdefault(service, []).extend(rules)
        return out

    def end_s(self) -> float:
        """When the last event is planned to be over (s since t0; 0 without events)."""
        return max((e.end_s for e in self.events), default=0.0)


class DrawSpace(BaseModel):
    """What :func:`draw` may use: events start in ``[FIRST_EVENT_S, horizon_s)``, between
    ``events[0]`` and ``events[1]`` of them, of the ``kinds`` given."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    horizon_s: Annotated[float, Field(gt=FIRST_EVENT_S, allow_inf_nan=False)]
    kinds: tuple[str, ...] = KINDS
    events: tuple[Annotated[int, Field(ge=1, le=50)], Annotated[int, Field(ge=1, le=50)]] = (2, 4)

    @field_validator("kinds")
    @classmethod
    def _known(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        bad = [k for k in v if k not in KINDS]
        if bad or not v:
            raise ValueError(
                f"kinds must be among {', '.join(KINDS)}; got {', '.join(bad) or '[]'}"
            )
        return v

    @model_validator(mode="after")
    def _range(self) -> Self:
        if self.events[1] < self.events[0]:
            raise RuleError("events", "needs (min, max) with min <= max", self.events)
        return self


#: Tries per event before :func:`draw` gives up placing it (a crowded schedule).
_TRIES = 50


def draw(seed: int, space: DrawSpace) -> Schedule:
    """The schedule of seed ``seed``: the one function that draws one (deterministic: the
    same seed and space give the same schedule on any machine). Events that would break
    a rule of :class:`Schedule` are drawn again; the result is sorted by time."""
    rng = np.random.default_rng([int(seed), 0xC4A05])
    lo, hi = space.events
    n = int(rng.integers(lo, hi + 1))
    events: list[Event] = []
    for _ in range(n):
        for _try in range(_TRIES):
            ev = Event.KINDS[_pick(rng, space.kinds)].draw(rng, space.horizon_s)
            if _fits(events, ev):
                events.append(ev)
                break
    return Schedule(events=tuple(sorted(events, key=lambda e: e.t_s)))


def _fits(events: list[Event], ev: Event) -> bool:
    try:
        Schedule(events=(*events, ev))
    except ValueError:  # pydantic's ValidationError is a ValueError
        return False
    return True


class Repeat(BaseModel):
    """``event`` at its ``t_s``, then every ``every_s`` while ``t_s <= until_s``."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    every_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
    until_s: Seconds
    event: AnyEvent

    def events(self) -> list[Event]:
        n = math.floor((self.until_s - self.event.t_s) / self.every_s + 1e-9) + 1
        return [
            self.event.model_copy(update={"t_s": _r(self.event.t_s + k * self.every_s)})
            for k in range(max(0, n))
        ]


class ScheduleFile(BaseModel):
    """A fixed schedule as written in a file: ``events`` and ``repeat`` (expanded)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    description: str = ""
    events: tuple[AnyEvent, ...] = ()
    repeat: tuple[Repeat, ...] = ()

    def schedule(self, *, source: str | Path) -> Schedule:
        evs = [*self.events, *(e for r in self.repeat for e in r.events())]
        evs.sort(key=lambda e: e.t_s)
        return model_from_dict(Schedule, {"events": [e.model_dump() for e in evs]}, source=source)


#: The schedules shipped with the campaign (``--schedule NAME``).
SCHEDULE_DIR = Path(__file__).parent / "schedules"


def schedule_path(text: str) -> Path:
    """A schedule file's path, or a shipped schedule's name (``filter_pauses``)."""
    p = Path(text)
    if p.suffix in (".yaml", ".yml", ".json") or "/" in text:
        if not p.is_file():
            raise ConfigError("no such file", field="--schedule", value=text)
        return p
    shipped = SCHEDULE_DIR / f"{text}.yaml"
    if not shipped.is_file():
        known = ", ".join(sorted(q.stem for q in SCHEDULE_DIR.glob("*.yaml")))
        raise ConfigError(f"no shipped schedule {text!r}; known: {known}", field="--schedule")
    return shipped


def load_schedule(text: str | Path) -> Schedule:
    """A fixed schedule from a YAML/JSON file (or a shipped one by name); ConfigError
    names the file, the field and the value."""
    path = schedule_path(str(text))
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ConfigError(f"not YAML/JSON at {yaml_problem(exc)}", source=path) from None
    if not isinstance(data, dict):
        raise ConfigError("must be a mapping with events: and/or repeat:", source=path)
    return model_from_dict(ScheduleFile, data, source=path).schedule(source=path)


def schedule_of(data: Any, *, source: str) -> Schedule:
    """A schedule from its record (``Schedule.model_dump(mode="json")``), validated."""
    return model_from_dict(Schedule, data, source=source)
