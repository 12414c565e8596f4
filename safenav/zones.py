"""Forbidden zones: the one model and the one activity rule (pure; map frame, m; times in s).

A zone is :class:`safenav.messages.Zone` everywhere — on the wire, in a
scenario's ``zones:`` section, in the external sensor's timeline, in the
simulator's truth. It is active for ``appear_s ≤ t < expire_s`` (a missing
bound is open), ``t`` in the consumer's time base (:func:`zone_active`, for a
time or an array of times).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from safenav.messages import Zone

log = logging.getLogger(__name__)

ZoneKey = tuple[tuple[str, tuple[tuple[float, float], ...]], ...]


def zone_active(zone: Zone, t_s: float) -> bool:
    """True when ``appear_s ≤ t_s < expire_s`` (a missing bound is open)."""
    if zone.appear_s is not None and t_s < zone.appear_s:
        return False
    return not (zone.expire_s is not None and t_s >= zone.expire_s)


def zone_active_at(zone: Zone, t_s: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
    """:func:`zone_active` at each of the times ``t_s`` (the same rule, on an array)."""
    t = np.asarray(t_s, dtype=float)
    on = np.ones(t.shape, dtype=bool) if zone.appear_s is None else t >= zone.appear_s
    return on if zone.expire_s is None else on & (t < zone.expire_s)


def active_zones(zones: Iterable[Zone], t_s: float) -> list[Zone]:
    """The zones active at ``t_s``, in input order."""
    return [z for z in zones if zone_active(z, t_s)]


def next_zone_change_s(zones: Iterable[Zone], t_s: float) -> float | None:
    """The earliest ``appear_s`` / ``expire_s`` strictly after ``t_s``, or None."""
    times = [t for z in zones for t in (z.appear_s, z.expire_s) if t is not None and t > t_s]
    return min(times) if times else None


def zone_key(zones: Iterable[Zone]) -> ZoneKey:
    """Order-independent identity of a zone set (ids and vertices)."""
    return tuple(sorted((z.zone_id, tuple(z.polygon)) for z in zones))


def zone_geometry(zones: Iterable[Zone]) -> list[BaseGeometry]:
    """Shapely polygons of ``zones``; self-intersecting ones are repaired, empty ones dropped."""
    out: list[BaseGeometry] = []
    for z in zones:
        poly: BaseGeometry = Polygon(z.polygon)
        if not poly.is_valid:
            poly = shapely.make_valid(poly)
        parts = [g for g in shapely.get_parts(poly) if isinstance(g, Polygon) and g.area > 0.0]
        if not parts:
            log.warning("zone %s has no area; ignored", z.zone_id)
        out.extend(parts)
    return out
