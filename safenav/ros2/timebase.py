"""One time base per replay: the bag's log times, or the messages' header stamps.

A ROS 2 bag holds two clocks. Every message has a **log time**, when the recorder
received it (the recorder's wall clock, unless it ran with ``use_sim_time``); most
have a **header stamp** too, set by their publisher on *its* clock — the wall clock,
or the simulator's (``use_sim_time``: the time on ``/clock``, which starts near 0
when the simulation starts). In a recording made in simulation the stamps read
≈ 924 s while the log times read ≈ 1.78e9 s: comparing a pose's stamp with a Twist
command's log time (a Twist has no header) makes every pose 1.78e9 s old.

:func:`choose` takes, per topic used, the log times and header stamps
(:class:`TopicTimes`) and, when the bag has it, ``/clock`` (log time → sim time), and
picks one base for everything:

- **header stamps** when every topic used has them (a header, a non-zero stamp on
  every message) and they are on one clock: each topic's stamps agree with ``/clock``
  (within :data:`AGREE_S`) when the bag has ``/clock``; without it, the topics' offsets
  from the log times agree with one another;
- otherwise **log times**, for every topic (TF's transforms included).

It also detects and reports a mismatch between header stamps and log times (a
topic whose stamps are further than :data:`AGREE_S` from its log times: typical
``/clock`` time against the recorder's wall clock), and the caller can force a base
(``--time header|log``); forcing header stamps on a topic without them is refused.
:meth:`TimeBase.describe` says which base was chosen and why.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from safenav.errors import ConfigError

Kind = Literal["header", "log"]
Choice = Literal["auto", "header", "log"]
FloatArray = npt.NDArray[np.float64]
#: Two clocks agree when they differ by at most this, s: message delays are milliseconds,
#: and AMCL future-dates its map→odom by its transform tolerance (Nav2: 1 s).
AGREE_S = 2.0
CLOCK_TOPIC = "/clock"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"


def header_stamp_s(msg: Any) -> float | None:
    """A message's header stamp (s), or None: no header, or a zero stamp (never set)."""
    header = getattr(msg, "header", None)
    if header is None:
        return None
    st = header.stamp
    if not (st.sec or st.nanosec):
        return None
    return float(st.sec) + float(st.nanosec) * 1e-9


@dataclass
class TopicTimes:
    """One topic's times: the log time of each message and its header stamp (NaN where it
    has none)."""

    topic: str
    msgtype: str
    log_s: list[float] = field(default_factory=list)
    header_s: list[float] = field(default_factory=list)
    #: Whether its messages have a header at all (a Twist has none).
    has_header: bool = True

    def add(self, log_time_ns: int, msg: Any) -> None:
        stamp = header_stamp_s(msg)
        self.has_header = self.has_header and getattr(msg, "header", None) is not None
        self.log_s.append(log_time_ns * 1e-9)
        self.header_s.append(math.nan if stamp is None else stamp)

    def lacks(self) -> str:
        """Why it cannot be on header stamps: ``/cmd_vel (geometry_msgs/msg/Twist) has no
        header``, or messages with a zero stamp."""
        if not self.has_header:
            return f"{self.topic} ({self.msgtype}) has no header"
        n = sum(not math.isfinite(h) for h in self.header_s)
        return f"{self.topic} has {n} message(s) with a zero header stamp"

    @property
    def stamped(self) -> bool:
        """Every message has a header stamp."""
        return bool(self.header_s) and all(math.isfinite(h) for h in self.header_s)

    def offset_s(self) -> float:
        """The median of log time − header stamp over the stamped messages, s (NaN: none)."""
        d = np.asarray(self.log_s) - np.asarray(self.header_s)
        d = d[np.isfinite(d)]
        return float(np.median(d)) if d.size else math.nan


@dataclass(frozen=True)
class Clock:
    """``/clock``: sim time at log times (both s, log times increasing)."""

    log_s: FloatArray
    sim_s: FloatArray

    @classmethod
    def from_samples(cls, samples: Sequence[tuple[int, Any]]) -> Clock | None:
        """From ``(log_time_ns, rosgraph_msgs/Clock)`` pairs; None without any."""
        pts = sorted(
            (t * 1e-9, float(m.clock.sec) + float(m.clock.nanosec) * 1e-9) for t, m in samples
        )
        if not pts:
            return None
        a = np.asarray(pts, dtype=np.float64)
        return cls(a[:, 0], a[:, 1])

    def sim_at(self, log_s: FloatArray) -> FloatArray:
        """The sim time at each log time (linear between /clock samples, held beyond)."""
        return np.interp(log_s, self.log_s, self.sim_s)


@dataclass(frozen=True)
class TimeBase:
    """The base chosen: ``kind``, why (``reason``), the topics without header stamps, and
    per stamped topic the median of log time − header stamp (s)."""

    kind: Kind
    reason: str
    forced: bool = False
    unstamped: tuple[str, ...] = ()
    offsets_s: dict[str, float] = field(default_factory=dict)
    #: Per stamped topic, whether its stamps agree with /clock (absent without /clock).
    on_clock: dict[str, bool] = field(default_factory=dict)

    def time(self, log_time_ns: int, msg: Any) -> float:
        """A message's time on this base, s (a header base never sees a message without a
        stamp: :func:`choose` refuses it)."""
        if self.kind == "header":
            stamp = header_stamp_s(msg)
            if stamp is not None:
                return stamp
        return log_time_ns * 1e-9

    @property
    def mismatch(self) -> dict[str, float]:
        """The stamped topics whose header stamps are more than AGREE_S from their log
        times: their offsets (log − header, s)."""
        return {t: o for t, o in self.offsets_s.items() if abs(o) > AGREE_S}

    def describe(self) -> str:
        """One line: the base, and why."""
        name = "header stamps" if self.kind == "header" else "log times (the recorder's)"
        return f"time base: {name}{' (--time)' if self.forced else ''}: {self.reason}"

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "reason": self.reason,
            "forced": self.forced,
            "topics_without_stamps": list(self.unstamped),
            "log_minus_header_s": self.offsets_s,
            "stamps_on_clock": self.on_clock,
        }


def _gap(offset_s: float) -> str:
    sign = "behind" if offset_s > 0 else "ahead of"
    return f"{abs(offset_s):.4g} s {sign}"


def choose(topics: Sequence[TopicTimes], clock: Clock | None, choice: Choice = "auto") -> TimeBase:
    """The time base for a replay of ``topics`` (see the module docstring).

    Raises ConfigError (``--time``) when header stamps are forced on a topic without them.
    """
    used = [t for t in topics if t.log_s]
    unstamped = tuple(t.topic for t in used if not t.stamped)
    lacking = ", ".join(t.lacks() for t in used if not t.stamped)
    stamped = [t for t in used if t.stamped]
    offsets = {t.topic: round(t.offset_s(), 6) for t in stamped}
    on_clock: dict[str, bool] = {}
    if clock is not None:
        for t in stamped:
            sim = clock.sim_at(np.asarray(t.log_s))
            on_clock[t.topic] = bool(np.median(np.abs(sim - np.asarray(t.header_s))) <= AGREE_S)

    def make(kind: Kind, why: str, *, forced: bool = False) -> TimeBase:
        return TimeBase(kind, why, forced, unstamped, offsets, on_clock)

    mismatch = [t for t in stamped if abs(offsets[t.topic]) > AGREE_S]
    said = ""
    if mismatch:
        t0 = mismatch[0]
        on = ", on /clock's time (simulation time)" if on_clock.get(t0.topic) else ""
        said = (
            f"; the header stamps ({', '.join(t.topic for t in mismatch)}: from"
            f" {t0.header_s[0]:.6g} s{on}) are {_gap(offsets[t0.topic])} the log times (from"
            f" {t0.log_s[0]:.6g} s)"
        )
    if choice == "log":
        return make("log", f"forced{said}", forced=True)
    if choice == "header":
        if unstamped:
            raise ConfigError(
                f"header stamps cannot be the time base: {lacking}; use --time log",
                field="--time",
                value="header",
            )
        return make("header", f"forced{said}", forced=True)
    if unstamped:
        return make("log", lacking + said)
    if clock is not None:
        off = [t for t, ok in on_clock.items() if not ok]
        if off:
            why = f"the header stamps of {', '.join(off)} do not agree with /clock"
            return make("log", why + said)
        why = "every topic used has header stamps and they agree with /clock"
        return make("header", why + said)
    vals = list(offsets.values())
    if vals and max(vals) - min(vals) > AGREE_S:
        spread = ", ".join(f"{t} {_gap(o)}" for t, o in offsets.items())
        why = f"the topics' header stamps are on different clocks (log − header: {spread})"
        return make("log", why)
    why = "every topic used has header stamps on one clock (no /clock in the bag)"
    return make("header", why + said)
