"""Field versions that survive clock steps: who minted a field, and which one is newer.

A field (``FieldMsg``, ``FieldDeltaMsg``) carries ``version`` and ``origin``:

- ``origin`` names one run of one producer (an EDF server process, the ROS 2
  adapter's map source): random, fixed for the process's life
  (:func:`new_origin`).
- ``version`` rises by one per new content within an origin. Its first value
  is :func:`first_version`: milliseconds of the producer's node clock, which
  networked is the host's **monotonic** clock (``CLOCK_MONOTONIC``, what
  :class:`safenav.clock.WallClock` reads), and which no wall-clock step moves. So a producer
  restarted on the same host starts above its predecessor even when the
  wall clock stepped back in between (versions were wall-clock epoch
  milliseconds before: a step back made filters ignore the restarted
  server's fields until the numbers caught up).

A producer restarted on *another* host, or after a reboot (the monotonic
clock starts again near 0), may start below its predecessor. The receiver's
rule (:class:`VersionGate`) therefore orders versions within an origin, and
takes a field of another origin when its version is higher, or when the
origin it holds has been silent for ``origin_timeout_s`` (its producer is
gone: a live producer re-sends its current field every second). Two live
producers of one site (a split brain) do not make a receiver flip: it keeps
the origin it hears, unless the other one's versions are higher.
"""

from __future__ import annotations

import math
import secrets

__all__ = ["VersionGate", "first_version", "new_origin"]


def first_version(clock_s: float) -> int:
    """The first version of a producer started at ``clock_s`` on its node's clock (the
    host's monotonic clock when networked, a simulated one in tests): its ms, ≥ 1."""
    return max(1, int(clock_s * 1000.0))


def new_origin() -> str:
    """A new producer identity: 16 hex digits, random."""
    return secrets.token_hex(8)


class VersionGate:
    """Which field a receiver takes: the newer version of its origin, or another origin's.

    ``heard(origin, now)`` is called for every field message that arrives
    (re-sends included), ``accepts(origin, version, now)`` says whether to
    build and take it, and ``took(origin, version, now)`` records the one taken.
    Times are the receiver's clock, s. Not thread-safe (the filter calls it on
    its clock thread).
    """

    __slots__ = ("_heard_s", "origin", "origin_timeout_s", "version")

    def __init__(self, origin_timeout_s: float = 3.0) -> None:
        if not (math.isfinite(origin_timeout_s) and origin_timeout_s > 0.0):
            raise ValueError(f"origin_timeout_s must be > 0 (got {origin_timeout_s!r})")
        self.origin_timeout_s = float(origin_timeout_s)
        #: The origin and version of the field held (None: none yet).
        self.origin: str | None = None
        self.version: int | None = None
        self._heard_s = -math.inf

    def heard(self, origin: str, now_s: float) -> None:
        """A field message of ``origin`` arrived at ``now_s``."""
        if origin == self.origin:
            self._heard_s = now_s

    def silent(self, now_s: float) -> bool:
        """Whether the origin held has not been heard for ``origin_timeout_s``."""
        return now_s - self._heard_s >= self.origin_timeout_s

    def accepts(self, origin: str, version: int, now_s: float) -> bool:
        """Whether a field ``(origin, version)`` should replace the one held."""
        if self.version is None or version > self.version:
            return True
        return origin != self.origin and self.silent(now_s)

    def took(self, origin: str, version: int, now_s: float) -> None:
        """The field ``(origin, version)`` is now held."""
        self.origin, self.version, self._heard_s = origin, version, now_s
