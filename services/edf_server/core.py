"""The EDF server's pure logic: map field ∪ active-zone field, versioned.

With ``d_map`` the static map's field (built once) and ``d_zones`` the exact
field of the active zone polygons on the **same grid**, the published field is

    d(p) = min(d_map(p), d_zones(p))

(:meth:`DistanceField.union`). Each change of the active zone set (compared by
zone id and vertices, order-independent) rebuilds only ``d_zones`` and bumps
the version by one; an unchanged set gives no new field.

Zone times: a zone with ``appear_s`` / ``expire_s`` is active for
``appear_s ≤ t < expire_s``, ``t`` in the server's time base (s since its
``t0``). The external sensor sends only active zones without times, so this
only matters for other producers.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

from safenav.field import DistanceField
from safenav.messages import FieldMsg, Zone
from safenav.zones import (
    ZoneKey,
    active_zones,
    next_zone_change_s,
    zone_active,
    zone_geometry,
    zone_key,
)

__all__ = [
    "EdfCore",
    "FieldUpdate",
    "active_zones",
    "next_zone_change_s",
    "zone_active",
    "zone_field",
    "zone_key",
]

log = logging.getLogger(__name__)


def zone_field(zones: Sequence[Zone], like: DistanceField) -> DistanceField | None:
    """Exact field of ``zones`` on the grid of ``like`` (None when there are none)."""
    geoms = zone_geometry(zones)
    if not geoms:
        return None
    xmin, ymin, _, _ = like.bounds
    ny, nx = like.shape
    r = like.resolution
    bounds = (xmin, ymin, xmin + nx * r, ymin + ny * r)
    return DistanceField.from_polygons(geoms, bounds=bounds, resolution=r)


@dataclass(frozen=True)
class FieldUpdate:
    """A new field: its version, the field, and the FieldMsg to publish."""

    version: int
    field: DistanceField
    msg: FieldMsg
    zone_ids: tuple[str, ...]


class EdfCore:
    """Keeps the map field and the current zone set; builds versioned fields.

    ``first_version`` is the version of the map-only field made at construction;
    each later change adds 1.
    """

    def __init__(
        self, map_field: DistanceField, *, first_version: int = 1, stamp_s: float = 0.0
    ) -> None:
        if first_version < 0:
            raise ValueError(f"first_version must be >= 0 (got {first_version})")
        self.map_field = map_field
        self._key: ZoneKey = ()
        self._current = self._make(first_version, map_field, (), stamp_s)

    @property
    def current(self) -> FieldUpdate:
        """The latest field (the map-only one until zones arrive)."""
        return self._current

    @property
    def version(self) -> int:
        """Version of :attr:`current`."""
        return self._current.version

    def _make(
        self, version: int, field: DistanceField, ids: tuple[str, ...], stamp_s: float
    ) -> FieldUpdate:
        msg = FieldMsg.from_data(version, field.to_bytes(), seq=version, stamp_s=stamp_s)
        return FieldUpdate(version, field, msg, ids)

    def set_zones(
        self, zones: Sequence[Zone], t_s: float, *, stamp_s: float | None = None
    ) -> FieldUpdate | None:
        """Use the zones of ``zones`` active at ``t_s``; a new field if the active set changed.

        ``stamp_s`` (default ``t_s``) is the new FieldMsg's ``stamp_s``.
        """
        active = active_zones(zones, t_s)
        key = zone_key(active)
        if key == self._key:
            return None
        zf = zone_field(active, self.map_field)
        field = self.map_field if zf is None else self.map_field.union(zf)
        ids = tuple(sorted(z.zone_id for z in active))
        self._key = key
        stamp = t_s if stamp_s is None else stamp_s
        self._current = self._make(self._current.version + 1, field, ids, stamp)
        log.info("field version %d with %d zone(s) %s", self.version, len(ids), list(ids))
        return self._current
