"""Seeded network-fault injection as a decorator on any Bus.

``FaultyBus(inner, spec, seed)`` behaves like ``inner`` but applies the
:class:`FaultSpec` rules to samples it sends (direction ``out``: at
``publish``) and/or receives (direction ``in``: before a subscription's
callback). Every random draw comes from one ``random.Random(seed)``, and every
delay is a ``clock.call_later`` on the inner bus's clock, so on a SimClock a
run is exactly reproducible per seed.

For each sample, all rules whose ``key_expr`` matches its key and whose
``direction`` covers the path are combined, in this order:

1. **partition** — if ``t`` (seconds since the time base: ``t0_s`` on the
   clock when given, e.g. a stack's shared monotonic epoch, else the time the
   FaultyBus was created) lies in any window ``[t0, t1)`` of any rule, the
   sample is dropped.
2. **drop** — independent loss with ``drop_p``; and **burst** loss from a
   Gilbert–Elliott chain per rule and key (state good/bad; each sample first
   moves good→bad with ``p_good_to_bad`` or bad→good with ``p_bad_to_good``,
   then is lost with ``drop_in_bad`` in the bad state, ``drop_in_good`` in
   the good one). Mean burst length ``1/p_bad_to_good`` samples; stationary
   bad fraction ``p_gb / (p_gb + p_bg)``.
3. **duplicate** — with ``duplicate_p`` the sample is delivered twice.
4. **delay** — ``Σ (delay_s + jitter)``, jitter ~ U(−jitter_s, jitter_s) or
   N(0, jitter_s²) (``jitter_dist``), clipped at 0. Zero delay delivers
   synchronously; a delay schedules delivery on the clock.
5. **reorder** — with ``reorder_p`` a sample is held back and released right
   after the next sample with the same key (or after ``reorder_hold_s``).

Queries: a query dropped or partitioned on ``out`` returns no reply; a
queryable's query dropped or partitioned on ``in`` is not answered. Delay,
duplication and reordering do not apply to queries. Liveliness passes
through untouched.

Counters in :attr:`FaultyBus.stats`: ``seen`` (samples a rule matched),
``passed``, ``dropped`` (random/burst loss), ``partitioned``, ``delayed``,
``duplicated``, ``reordered``.

Compact CLI syntax (one rule per ``--fault``; see :func:`parse_fault_arg`)::

    KEY_EXPR:opt=value,opt=value,...
    safenav/*/path:delay=0.2,jitter=0.05,drop=0.2
    safenav/r1/field:dir=in,partition=10-20+30-35
    safenav/**:burst=0.05/0.3/1.0,dup=0.01,reorder=0.02,dist=normal

Options: ``dir`` (in|out|both), ``delay``, ``jitter``, ``dist``
(uniform|normal), ``drop``, ``burst`` (``p_gb/p_bg[/drop_in_bad[/drop_in_good]]``),
``dup``, ``reorder``, ``hold`` (reorder_hold_s), ``partition``
(``t0-t1`` windows joined by ``+``). Without ``KEY:`` the rule matches ``**``.
``SAFENAV_FAULTS`` holds JSON: a list of rules or ``{"rules": [...]}``.
"""

from __future__ import annotations

import json
import logging
import os
import random
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Annotated, Any, Final, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from safenav.bus.base import (
    DEFAULT_QUERY_TIMEOUT_S,
    Bus,
    Closeable,
    LivelinessCallback,
    QueryHandler,
    SampleCallback,
    intersects,
    validate_key_expr,
)
from safenav.clock import Clock, TimerHandle
from safenav.errors import ConfigError

log = logging.getLogger(__name__)

ENV_VAR: Final = "SAFENAV_FAULTS"

_NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
_Prob = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]


class BurstSpec(BaseModel):
    """Gilbert–Elliott two-state loss parameters (probabilities per sample)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    p_good_to_bad: _Prob
    p_bad_to_good: _Prob
    drop_in_bad: _Prob = 1.0
    drop_in_good: _Prob = 0.0


class FaultRule(BaseModel):
    """Faults applied to keys matching ``key_expr`` in ``direction``."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    key_expr: str = "**"
    direction: Literal["in", "out", "both"] = "both"
    delay_s: _NonNeg = 0.0
    jitter_s: _NonNeg = 0.0
    jitter_dist: Literal["uniform", "normal"] = "uniform"
    drop_p: _Prob = 0.0
    burst: BurstSpec | None = None
    duplicate_p: _Prob = 0.0
    reorder_p: _Prob = 0.0
    reorder_hold_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 1.0
    partitions: tuple[tuple[_NonNeg, _NonNeg], ...] = ()

    @field_validator("key_expr")
    @classmethod
    def _check_key(cls, v: str) -> str:
        try:
            validate_key_expr(v)
        except ConfigError as exc:
            raise ValueError(str(exc)) from exc
        return v

    @model_validator(mode="after")
    def _check_partitions(self) -> Self:
        for t0, t1 in self.partitions:
            if not t1 > t0:
                msg = f"partition window [{t0}, {t1}) must have t1 > t0"
                raise ValueError(msg)
        return self

    def applies(self, key: str, direction: Literal["in", "out"]) -> bool:
        """True when this rule covers ``key`` travelling in ``direction``."""
        return self.direction in (direction, "both") and intersects(self.key_expr, key)


class FaultSpec(BaseModel):
    """A validated list of fault rules (empty: no faults)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    rules: tuple[FaultRule, ...] = ()

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "faults") -> FaultSpec:
        """Parse ``{"rules": [...]}`` or a bare list of rule maps; ConfigError names the field."""
        if data is None:
            return cls()
        if isinstance(data, Sequence) and not isinstance(data, str | bytes):
            data = {"rules": list(data)}
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise _config_error(exc, source) from exc

    @classmethod
    def from_cli(cls, args: Sequence[str]) -> FaultSpec:
        """One rule per compact string (see module docstring)."""
        return cls(rules=tuple(parse_fault_arg(a) for a in args))

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> FaultSpec:
        """Parse ``$SAFENAV_FAULTS`` (JSON); empty spec when unset or blank."""
        env = os.environ if environ is None else environ
        text = env.get(ENV_VAR, "").strip()
        if not text:
            return cls()
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"not valid JSON: {exc.msg}", source=ENV_VAR, value=text) from exc
        return cls.from_dict(data, source=ENV_VAR)

    def merged(self, other: FaultSpec) -> FaultSpec:
        """This spec's rules followed by ``other``'s."""
        return FaultSpec(rules=self.rules + other.rules)


def _config_error(exc: ValidationError, source: str) -> ConfigError:
    err = exc.errors(include_url=False)[0]
    parts: list[str] = []
    for p in err["loc"]:
        if isinstance(p, int):
            parts[-1:] = [f"{parts[-1] if parts else ''}[{p}]"]
        else:
            parts.append(str(p))
    return ConfigError(
        err["msg"],
        source=source,
        field=".".join(parts) or None,
        value=err.get("input"),
        has_value=True,
    )


_CLI_KEYS: Final = {
    "dir": "direction",
    "direction": "direction",
    "delay": "delay_s",
    "jitter": "jitter_s",
    "dist": "jitter_dist",
    "drop": "drop_p",
    "dup": "duplicate_p",
    "duplicate": "duplicate_p",
    "reorder": "reorder_p",
    "hold": "reorder_hold_s",
    "burst": "burst",
    "partition": "partitions",
}


def parse_fault_arg(text: str) -> FaultRule:
    """Parse ``[KEY_EXPR:]opt=value,...`` into a rule; ConfigError names the option."""
    source = "--fault"
    key, sep, opts = text.rpartition(":")
    if not sep:
        key, opts = "**", text
    raw: dict[str, Any] = {"key_expr": key.strip() or "**"}
    for item in filter(None, (s.strip() for s in opts.split(","))):
        name, eq, value = item.partition("=")
        name = name.strip()
        field = _CLI_KEYS.get(name)
        if not eq or field is None:
            raise ConfigError(
                f"unknown option (known: {', '.join(sorted(_CLI_KEYS))})",
                source=source,
                field=name,
                value=item,
            )
        try:
            raw[field] = _cli_value(field, value.strip())
        except ValueError as exc:
            raise ConfigError(str(exc), source=source, field=name, value=value) from exc
    try:
        return FaultRule.model_validate(raw)
    except ValidationError as exc:
        raise _config_error(exc, f"{source} {text!r}") from exc


def _cli_value(field: str, value: str) -> Any:
    if field in ("direction", "jitter_dist"):
        return value
    if field == "burst":
        nums = [float(x) for x in value.split("/")]
        if not 2 <= len(nums) <= 4:
            msg = "burst is p_gb/p_bg[/drop_in_bad[/drop_in_good]]"
            raise ValueError(msg)
        names = ("p_good_to_bad", "p_bad_to_good", "drop_in_bad", "drop_in_good")
        return dict(zip(names, nums, strict=False))
    if field == "partitions":
        windows = []
        for w in value.split("+"):
            t0, dash, t1 = w.partition("-")
            if not dash:
                msg = "partition is t0-t1[+t0-t1...]"
                raise ValueError(msg)
            windows.append((float(t0), float(t1)))
        return windows
    return float(value)


@dataclass
class FaultStats:
    """What a FaultyBus did, cumulative counts."""

    seen: int = 0
    passed: int = 0
    dropped: int = 0
    partitioned: int = 0
    delayed: int = 0
    duplicated: int = 0
    reordered: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict (for FilterStatus.counts and logs)."""
        return asdict(self)


Direction = Literal["in", "out"]
_Send = Callable[[str, bytes], None]


class _Held:
    __slots__ = ("copies", "delay_s", "payload", "send", "timer")

    def __init__(self, payload: bytes, delay_s: float, copies: int, send: _Send) -> None:
        self.payload = payload
        self.delay_s = delay_s
        self.copies = copies
        self.send = send
        self.timer: TimerHandle | None = None


class _Channel:
    """Per-path state: Gilbert–Elliott states and held-back samples, by (rule, key)."""

    def __init__(self, direction: Direction) -> None:
        self.direction: Direction = direction
        self.bad: dict[tuple[int, str], bool] = {}
        self.held: dict[tuple[int, str], _Held] = {}


class _WrappedSub:
    def __init__(self, inner: Closeable, channel: _Channel, owner: FaultyBus) -> None:
        self._inner = inner
        self._channel = channel
        self._owner = owner

    def close(self) -> None:
        self._owner._drop_held(self._channel)
        self._inner.close()


class FaultyBus:
    """A Bus that injects the faults of ``spec`` into ``inner``'s traffic (seeded)."""

    def __init__(
        self, inner: Bus, spec: FaultSpec, seed: int, *, t0_s: float | None = None
    ) -> None:
        self.inner = inner
        self.spec = spec
        self.seed = seed
        self.stats = FaultStats()
        self._rng = random.Random(seed)
        self._lock = threading.RLock()
        #: Time base of the partition windows (clock s): ``t0_s`` or the creation time.
        self.t0_s = inner.clock.now() if t0_s is None else float(t0_s)
        self._t0 = self.t0_s
        self._out = _Channel("out")
        self._match: dict[tuple[str, Direction], tuple[int, ...]] = {}

    @property
    def clock(self) -> Clock:
        """The inner bus's clock."""
        return self.inner.clock

    def elapsed_s(self) -> float:
        """Seconds since the time base :attr:`t0_s` (the time partitions refer to)."""
        return self.clock.now() - self._t0

    def set_time_base(self, t0_s: float) -> None:
        """Move the time base of the partition windows to ``t0_s`` (clock s): the run's start,
        once it is known (a time base of +inf opens no window until then)."""
        with self._lock:
            self.t0_s = self._t0 = float(t0_s)

    # --- the fault pipeline -------------------------------------------------------------

    def _rules_for(self, key: str, direction: Direction) -> tuple[int, ...]:
        k = (key, direction)
        found = self._match.get(k)
        if found is None:
            found = tuple(i for i, r in enumerate(self.spec.rules) if r.applies(key, direction))
            if len(self._match) < 10_000:
                self._match[k] = found
        return found

    def _partitioned(self, idx: tuple[int, ...]) -> bool:
        t = self.elapsed_s()
        for i in idx:
            for t0, t1 in self.spec.rules[i].partitions:
                if t0 <= t < t1:
                    return True
        return False

    def _lost(self, idx: tuple[int, ...], channel: _Channel, key: str) -> bool:
        rng = self._rng
        lost = False
        for i in idx:
            rule = self.spec.rules[i]
            if rule.burst is not None:
                b = rule.burst
                bad = channel.bad.get((i, key), False)
                if bad:
                    if rng.random() < b.p_bad_to_good:
                        bad = False
                elif rng.random() < b.p_good_to_bad:
                    bad = True
                channel.bad[(i, key)] = bad
                p = b.drop_in_bad if bad else b.drop_in_good
                if p > 0.0 and rng.random() < p:
                    lost = True
            if rule.drop_p > 0.0 and rng.random() < rule.drop_p:
                lost = True
        return lost

    def _process(self, key: str, payload: bytes, channel: _Channel, send: _Send) -> None:
        """Apply the matching rules to one sample and deliver what survives."""
        idx = self._rules_for(key, channel.direction)
        if not idx:
            send(key, payload)
            return
        emits: list[_Held] = []
        with self._lock:
            stats = self.stats
            stats.seen += 1
            if self._partitioned(idx):
                stats.partitioned += 1
                return
            if self._lost(idx, channel, key):
                stats.dropped += 1
                return
            rng = self._rng
            copies = 1
            delay = 0.0
            reorder_rule: int | None = None
            for i in idx:
                rule = self.spec.rules[i]
                if rule.duplicate_p > 0.0 and rng.random() < rule.duplicate_p:
                    copies = 2
                delay += rule.delay_s
                if rule.jitter_s > 0.0:
                    if rule.jitter_dist == "normal":
                        delay += rng.gauss(0.0, rule.jitter_s)
                    else:
                        delay += rng.uniform(-rule.jitter_s, rule.jitter_s)
                if reorder_rule is None and rule.reorder_p > 0.0:
                    reorder_rule = i
            delay = max(0.0, delay)
            if copies == 2:
                stats.duplicated += 1
            stats.passed += 1
            sample = _Held(payload, delay, copies, send)
            if reorder_rule is None:
                emits.append(sample)
            else:
                slot = (reorder_rule, key)
                held = channel.held.pop(slot, None)
                if held is not None:
                    if held.timer is not None:
                        held.timer.cancel()
                    emits.extend([sample, held])
                elif rng.random() < self.spec.rules[reorder_rule].reorder_p:
                    stats.reordered += 1
                    channel.held[slot] = sample
                    hold_s = self.spec.rules[reorder_rule].reorder_hold_s
                    sample.timer = self.clock.call_later(
                        hold_s, lambda: self._release(channel, slot, sample, key)
                    )
                else:
                    emits.append(sample)
        for s in emits:
            self._emit(key, s)

    def _release(self, channel: _Channel, slot: tuple[int, str], sample: _Held, key: str) -> None:
        with self._lock:
            if channel.held.get(slot) is not sample:
                return
            del channel.held[slot]
        self._emit(key, sample)

    def _drop_held(self, channel: _Channel) -> None:
        with self._lock:
            for held in channel.held.values():
                if held.timer is not None:
                    held.timer.cancel()
            channel.held.clear()

    def _emit(self, key: str, sample: _Held) -> None:
        for _ in range(sample.copies):
            if sample.delay_s > 0.0:
                with self._lock:
                    self.stats.delayed += 1
                self.clock.call_later(sample.delay_s, _bind(sample.send, key, sample.payload))
            else:
                sample.send(key, sample.payload)

    def _blocked(self, key_expr: str, direction: Direction) -> bool:
        """Whether a query/queryable exchange is partitioned or lost (one draw per rule)."""
        idx = tuple(
            i
            for i, r in enumerate(self.spec.rules)
            if r.direction in (direction, "both") and intersects(r.key_expr, key_expr)
        )
        if not idx:
            return False
        with self._lock:
            if self._partitioned(idx):
                self.stats.partitioned += 1
                return True
            for i in idx:
                if (
                    self.spec.rules[i].drop_p > 0.0
                    and self._rng.random() < self.spec.rules[i].drop_p
                ):
                    self.stats.dropped += 1
                    return True
        return False

    # --- Bus protocol -----------------------------------------------------------------

    def publish(self, key: str, payload: bytes, *, reliable: bool = False) -> None:
        """Publish through the outgoing faults."""
        inner = self.inner

        def send(k: str, p: bytes) -> None:
            inner.publish(k, p, reliable=reliable)

        self._process(key, payload, self._out, send)

    def publish_latched(self, key: str, payload: bytes) -> None:
        """Latched publish through the outgoing faults (a dropped sample is not latched)."""
        self._process(key, payload, self._out, self.inner.publish_latched)

    def subscribe(
        self, key_expr: str, callback: SampleCallback, *, history: bool = False
    ) -> Closeable:
        """Subscribe with incoming faults (independent state per subscription)."""
        channel = _Channel("in")

        def on_sample(key: str, payload: bytes) -> None:
            self._process(key, payload, channel, callback)

        inner = self.inner.subscribe(key_expr, on_sample, history=history)
        return _WrappedSub(inner, channel, self)

    def declare_queryable(self, key_expr: str, handler: QueryHandler) -> Closeable:
        """A queryable whose incoming queries may be lost (``in`` rules)."""

        def on_query(key: str, payload: bytes) -> bytes | None:
            if self._blocked(key, "in"):
                return None
            return handler(key, payload)

        return self.inner.declare_queryable(key_expr, on_query)

    def query(
        self, key_expr: str, payload: bytes = b"", *, timeout_s: float = DEFAULT_QUERY_TIMEOUT_S
    ) -> list[bytes]:
        """Query unless lost or partitioned (``out`` rules)."""
        if self._blocked(key_expr, "out"):
            return []
        return self.inner.query(key_expr, payload, timeout_s=timeout_s)

    def declare_liveliness(self, key: str) -> Closeable:
        """Pass-through."""
        return self.inner.declare_liveliness(key)

    def liveliness_get(
        self, key_expr: str, *, timeout_s: float = DEFAULT_QUERY_TIMEOUT_S
    ) -> list[str]:
        """Pass-through."""
        return self.inner.liveliness_get(key_expr, timeout_s=timeout_s)

    def subscribe_liveliness(
        self, key_expr: str, callback: LivelinessCallback, *, history: bool = True
    ) -> Closeable:
        """Pass-through."""
        return self.inner.subscribe_liveliness(key_expr, callback, history=history)

    def close(self) -> None:
        """Drop held samples and close the inner bus."""
        self._drop_held(self._out)
        self.inner.close()


def _bind(send: _Send, key: str, payload: bytes) -> Callable[[], None]:
    return lambda: send(key, payload)


def wrap(bus: Bus, spec: FaultSpec | None, seed: int, *, t0_s: float | None = None) -> Bus:
    """``FaultyBus(bus, spec, seed, t0_s=t0_s)`` if ``spec`` has rules, else ``bus`` itself."""
    if spec is None or not spec.rules:
        return bus
    return FaultyBus(bus, spec, seed, t0_s=t0_s)


__all__ = [
    "ENV_VAR",
    "BurstSpec",
    "FaultRule",
    "FaultSpec",
    "FaultStats",
    "FaultyBus",
    "parse_fault_arg",
    "wrap",
]
