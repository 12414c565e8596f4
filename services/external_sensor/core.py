"""The external sensor's pure logic: which zones of a timeline are active at ``t``.

A timeline zone (:class:`safenav.messages.Zone`) is active for ``appear_s ≤ t <
expire_s`` (:func:`safenav.zones.zone_active`; a missing bound is open), ``t``
in seconds since the stack's time origin. The published
:class:`ZoneList` holds only the active zones, **without** times
(``appear_s = expire_s = None``): the sensor has already applied them, and
consumers on other clocks must not apply them again.
"""

from __future__ import annotations

from collections.abc import Sequence

from safenav.messages import Zone, ZoneList
from safenav.zones import active_zones, next_zone_change_s


def zone_list(active: Sequence[Zone], *, seq: int = 0, stamp_s: float = 0.0) -> ZoneList:
    """The wire message for the ``active`` zones (times stripped)."""
    zones = [Zone(zone_id=z.zone_id, polygon=list(z.polygon)) for z in active]
    return ZoneList(zones=zones, seq=seq, stamp_s=stamp_s)


class SensorCore:
    """Tracks the active set of a timeline; :meth:`update` reports changes."""

    def __init__(self, timeline: Sequence[Zone]) -> None:
        self.timeline = tuple(timeline)
        self._active: tuple[Zone, ...] | None = None

    @property
    def active(self) -> tuple[Zone, ...]:
        """The active set at the last :meth:`update` (empty before)."""
        return self._active or ()

    def update(self, t_s: float) -> bool:
        """Re-evaluate at ``t_s``; True when the active set changed (or on the first call)."""
        now = tuple(active_zones(self.timeline, t_s))
        changed = self._active is None or now != self._active
        self._active = now
        return changed

    def next_change_s(self, t_s: float) -> float | None:
        """The earliest appear/expire time strictly after ``t_s``, or None."""
        return next_zone_change_s(self.timeline, t_s)
