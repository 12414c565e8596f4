"""The filter's obstacle sources: their messages to local fields, their ages, the stop rules.

One :class:`SourceInputs` per filter (node, simulator loop, replay) holds, for each source
of the config's ``sources`` (:mod:`safenav.sources`), its last reading as a local field
(:class:`~robot.safety_filter.local_field.LocalField`, built at arrival for the config's
footprint and sectors, readings beyond the source reach left out) and when it arrived.
The rules every user applies before a step, in order (collision_monitor's ``source_timeout``
and its stop on contact):

1. a source with no reading yet, or whose reading is older than its ``timeout_s``
   → stop, mode ``stale_source`` (:meth:`SourceInputs.stale`);
2. a reading inside the footprint, or within its error of it → the step stops
   (``FilterResult.contact``), mode ``in_contact``.

Ages are the receiver's (now − arrival) and, with ``check_stamps``, at least the sender's
(now − stamp), as the node ages its other inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from robot.safety_filter.config import FilterConfig
from robot.safety_filter.local_field import LocalField
from safenav.messages import Message
from safenav.plantspec import SINGLE_INTEGRATOR, FirstOrderLagSpec, SingleIntegratorSpec
from safenav.sources import BY_MESSAGE, SourceSpec, source_of


@dataclass
class _Held:
    """One source's last local field, when it arrived (receiver clock) and its stamp."""

    field: LocalField
    rx_s: float
    seq: int


class SourceInputs:
    """The sources of ``config`` (module docstring), for a base with ``plant``."""

    def __init__(
        self,
        config: FilterConfig,
        plant: SingleIntegratorSpec | FirstOrderLagSpec = SINGLE_INTEGRATOR,
        *,
        check_stamps: bool = False,
    ) -> None:
        self.config = config
        self.specs: tuple[SourceSpec, ...] = tuple(config.sources)
        self.plant = plant
        self.check_stamps = check_stamps
        self._index = {s.name: i for i, s in enumerate(self.specs)}
        self._held: list[_Held | None] = [None] * len(self.specs)
        self.footprint = config.footprint_shape

    def __bool__(self) -> bool:
        return bool(self.specs)

    def spec(self, name: str) -> SourceSpec | None:
        """The spec of the source ``name`` (None: not one of this filter's)."""
        i = self._index.get(name)
        return None if i is None else self.specs[i]

    def local_field(self, msg: Message) -> LocalField:
        """The local field of a source's message (KeyError: not one of this filter's sources;
        TypeError: a message of another kind than the source's)."""
        name = str(getattr(msg, "source", ""))
        spec = self.specs[self._index[name]]
        kind = BY_MESSAGE.get(type(msg))
        if kind is None or kind is not source_of(spec):
            raise TypeError(f"source {name} is a {spec.kind}; got {type(msg).__name__}")
        reading = kind.reading(msg, spec)
        reach = self.config.source_reach_m(
            self.plant, noise_m=reading.noise_m, timeout_s=spec.timeout_s
        )
        return LocalField.build(
            name, reading, self.footprint, sectors=self.config.obstacle_sectors, reach_m=reach
        )

    def offer(self, msg: Message, rx_s: float) -> LocalField | None:
        """Take a source's message received at ``rx_s``: its local field, or None when it is
        not newer than the one held (its ``seq``, or its stamp going back)."""
        lf = self.local_field(msg)
        i = self._index[lf.source]
        held = self._held[i]
        if held is not None and (msg.seq <= held.seq and msg.stamp_s <= held.field.stamp_s):
            return None
        self._held[i] = _Held(lf, rx_s, msg.seq)
        return lf

    def take(self, field: LocalField, rx_s: float, seq: int = 0) -> None:
        """Hold a local field made elsewhere (the simulator's lidar), received at ``rx_s``."""
        self._held[self._index[field.source]] = _Held(field, rx_s, seq)

    def fields(self) -> list[LocalField | None]:
        """Each source's held local field (None: none yet), in config order."""
        return [None if h is None else h.field for h in self._held]

    def age_s(self, i: int, now_s: float) -> float | None:
        """The age of source i's held reading at ``now_s`` (None: none yet)."""
        h = self._held[i]
        if h is None:
            return None
        age = now_s - h.rx_s
        if self.check_stamps:
            age = max(age, now_s - h.field.stamp_s)
        return max(0.0, age)

    def ages(self, now_s: float) -> tuple[float, ...]:
        """Every source's age at ``now_s`` (s; inf where there is none)."""
        return tuple(
            math.inf if (a := self.age_s(i, now_s)) is None else a for i in range(len(self.specs))
        )

    def stale(self, now_s: float) -> str | None:
        """The first source with no reading, or one older than its timeout, at ``now_s``
        (its name), or None when every source is fresh."""
        for i, spec in enumerate(self.specs):
            if not source_of(spec).fresh(spec, self.age_s(i, now_s)):
                return spec.name
        return None

    def ages_by_name(self, now_s: float) -> dict[str, float]:
        """The age of each source's reading that has one (s), for the filter's status."""
        out: dict[str, float] = {}
        for i, spec in enumerate(self.specs):
            a = self.age_s(i, now_s)
            if a is not None and math.isfinite(a):
                out[spec.name] = a
        return out

    def in_contact(self) -> list[str]:
        """The sources whose held reading lies inside the footprint."""
        return [h.field.source for h in self._held if h is not None and h.field.contact]
