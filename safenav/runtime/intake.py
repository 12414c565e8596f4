"""How a node takes its inputs and does slow work, in one place for every node.

- :class:`Inbox` — the latest accepted message of one input with its receive
  time: the sequence and staleness rules.
- :class:`Intake` — decode, validate, offer to an Inbox; every rejection
  counted and logged at most once per input per period.
- :class:`Offloader` — slow work (field decode, blocking queries) off the
  clock thread on a WallClock, inline (deterministic) on a SimClock.
"""

from __future__ import annotations

import concurrent.futures
import logging
import math
from collections import Counter
from collections.abc import Callable
from typing import Generic, Literal, TypeVar

from safenav.clock import Clock, SimClock
from safenav.errors import MessageError
from safenav.messages import Message, Pose2D, decode
from safenav.ratelog import RateLimitedLog

log = logging.getLogger(__name__)

M = TypeVar("M", bound=Message)
T = TypeVar("T")


Accept = Literal["accepted", "old"]


class Inbox(Generic[M]):
    """The latest accepted message of one input and its receive time (bus clock, s).

    Sequence rule: a message whose ``seq`` is not above the last accepted one
    is *old* and ignored (duplicates, reordering) — unless the last accepted
    message is already stale (older than ``timeout_s``), which is taken as a
    restarted sender whose counter began again.

    Age: ``now − receive time``; with ``check_stamps`` also the sender's
    ``stamp_s`` is trusted as the data's time (only meaningful when sender
    and receiver share a clock: a SimClock, or one host's monotonic clock),
    and the age is ``now − min(receive time, stamp_s)``.
    """

    __slots__ = ("check_stamps", "msg", "rx_s", "timeout_s")

    def __init__(self, timeout_s: float, *, check_stamps: bool = False) -> None:
        self.timeout_s = timeout_s
        self.check_stamps = check_stamps
        self.msg: M | None = None
        self.rx_s = -math.inf

    def age_s(self, now_s: float) -> float | None:
        """Age of the last accepted message (s), or None if none was accepted."""
        if self.msg is None:
            return None
        t = min(self.rx_s, self.msg.stamp_s) if self.check_stamps else self.rx_s
        return max(0.0, now_s - t)

    def fresh(self, now_s: float) -> bool:
        """True when a message was accepted and its age is at most ``timeout_s``."""
        age = self.age_s(now_s)
        return age is not None and age <= self.timeout_s

    def offer(self, msg: M, now_s: float) -> Accept:
        """Accept ``msg`` (received at ``now_s``) unless it is old."""
        last = self.msg
        if last is not None and msg.seq <= last.seq and self.fresh(now_s):
            return "old"
        self.msg = msg
        self.rx_s = now_s
        return "accepted"


class Offloader:
    """Run ``work()`` away from the clock thread, then ``done(result)`` on the clock.

    ``inline`` (default: True exactly when the clock is a :class:`SimClock`)
    runs both synchronously inside :meth:`submit` — deterministic for tests.
    Otherwise ``work`` runs on one worker thread (in submission order) and
    ``done`` is handed to the clock with ``call_later(0, …)``, so it runs
    serially with the node's timers and bus callbacks. ``work`` must not
    raise (return a status instead); an exception is logged and dropped.
    """

    def __init__(self, clock: Clock, *, inline: bool | None = None, name: str = "offload") -> None:
        self.clock = clock
        self.inline = isinstance(clock, SimClock) if inline is None else inline
        self._pool: concurrent.futures.ThreadPoolExecutor | None = None
        self._name = name
        self._closed = False

    def submit(self, work: Callable[[], T], done: Callable[[T], None]) -> None:
        """Run ``work`` then ``done(result)`` (see the class docstring)."""
        if self._closed:
            return
        if self.inline:
            done(work())
            return
        if self._pool is None:
            self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix=self._name)

        def run() -> None:
            try:
                result = work()
            except Exception:
                log.exception("%s: offloaded work raised", self._name)
                return
            if not self._closed:
                self.clock.call_later(0.0, lambda: None if self._closed else done(result))

        try:
            self._pool.submit(run)
        except RuntimeError:  # pool shut down concurrently
            log.debug("%s: work submitted after close dropped", self._name)

    def close(self) -> None:
        """Stop accepting work; pending results are dropped. Idempotent."""
        self._closed = True
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)


class Intake:
    """How a node takes its inputs: decode, validate, offer to an :class:`Inbox`.

    Every rejection is counted in ``counts["rejected"]`` and logged at most once
    per input per period (:class:`safenav.ratelog.RateLimitedLog`); a message
    that is not newer than the held one is counted in ``counts["old"]``. A
    rejected message changes nothing.
    """

    def __init__(self, counts: Counter[str], logger: logging.Logger) -> None:
        self.counts = counts
        self._ratelog = RateLimitedLog(logger)

    def reject(self, what: str, why: Exception | str) -> None:
        self.counts["rejected"] += 1
        self._ratelog.warning(what, "rejected %s: %s", what, why)

    def decode(self, payload: bytes, cls: type[M], what: str) -> M | None:
        """The decoded message, or None (rejected)."""
        try:
            return decode(payload, cls)
        except MessageError as exc:
            self.reject(what, exc)
            return None

    def offer(self, inbox: Inbox[M], msg: M, now_s: float) -> bool:
        """Offer ``msg`` to ``inbox``; True if accepted (an old one is counted)."""
        if inbox.offer(msg, now_s) == "old":
            self.counts["old"] += 1
            return False
        return True

    def pose(self, payload: bytes, inbox: Inbox[Pose2D], now_s: float) -> None:
        """A pose estimate: decoded, in the map frame, newer than the held one."""
        msg = self.decode(payload, Pose2D, "pose")
        if msg is None:
            return
        if msg.frame != "map":
            self.reject("pose", f"frame {msg.frame!r} is not 'map'")
            return
        self.offer(inbox, msg, now_s)
