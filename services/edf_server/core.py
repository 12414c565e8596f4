"""The EDF server's pure logic: map field ∪ active-zone field, versioned.

With ``d_map`` the static map's field (built once) and ``d_zones`` the exact
field of the active zone polygons on the **same grid**, the published field is

    d(p) = min(d_map(p), d_zones(p))

where ``d_zones`` is kept as one *zone part* per zone: the zone's exact
distance on the cells where it can be below ``d_map``
(:meth:`DistanceField.zone_part`; equal, bit for bit, to the union with the
zone's field on the whole grid). Each change of the active zone set (compared
by zone id and vertices, order-independent) builds the parts of the new zones
only, bumps the version by one, and gives the zone delta (every part, on the
map field as base) that filters holding the map field apply; an unchanged set
gives no new field.

Zone times: a zone with ``appear_s`` / ``expire_s`` is active for
``appear_s ≤ t < expire_s``, ``t`` in the server's time base (s since its
``t0``). The external sensor sends only active zones without times, so this
only matters for other producers.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import shapely

from safenav.field import DistanceField, zone_part_key
from safenav.messages import FieldDeltaMsg, FieldMsg, Zone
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
    """Exact field of ``zones`` on the whole grid of ``like`` (None when there are none):
    the reference a field with zone parts is tested against."""
    geoms = zone_geometry(zones)
    if not geoms:
        return None
    xmin, ymin, _, _ = like.bounds
    ny, nx = like.shape
    r = like.resolution
    bounds = (xmin, ymin, xmin + nx * r, ymin + ny * r)
    return DistanceField.from_polygons(geoms, bounds=bounds, resolution=r)


class FieldUpdate:
    """A new field: its version, the field, its zone delta and (built on first use)
    the whole FieldMsg."""

    def __init__(
        self,
        version: int,
        field: DistanceField,
        zone_ids: tuple[str, ...],
        delta: FieldDeltaMsg | None,
        stamp_s: float,
        *,
        origin: str = "",
    ) -> None:
        self.version = version
        self.origin = origin
        self.field = field
        self.zone_ids = zone_ids
        #: The zone parts on the map field (None for the first, map-only field).
        self.delta = delta
        self.stamp_s = stamp_s
        self._msg: FieldMsg | None = None

    @property
    def msg(self) -> FieldMsg:
        """The whole field as a FieldMsg (encoded once, on first use)."""
        if self._msg is None:
            data = self.field.to_bytes()
            self._msg = FieldMsg.from_data(
                self.version, data, origin=self.origin, seq=self.version, stamp_s=self.stamp_s
            )
        return self._msg


class EdfCore:
    """Keeps the map field and the current zone set; builds versioned fields.

    ``first_version`` is the version of the map-only field made at construction;
    each later change adds 1. ``origin`` names this server's run on every field
    (:mod:`safenav.versions`). A change builds the part of each new zone
    (:meth:`DistanceField.zone_part`: only the cells the zone can affect; the
    parts of zones still active are kept) and the field map ∪ parts, with its
    zone delta on the map field (``base_version`` = ``first_version``,
    ``base_checksum`` = the map field's checksum).
    """

    def __init__(
        self,
        map_field: DistanceField,
        *,
        first_version: int = 1,
        stamp_s: float = 0.0,
        origin: str = "",
    ) -> None:
        if first_version < 0:
            raise ValueError(f"first_version must be >= 0 (got {first_version})")
        self.origin = origin
        self.map_field = map_field
        map_field.prepare_zone_parts()
        self.base_version = first_version
        self.base_checksum = map_field.checksum
        self._key: ZoneKey = ()
        self._parts: dict[str, DistanceField | None] = {}
        self._current = FieldUpdate(first_version, map_field, (), None, stamp_s, origin=origin)

    @property
    def current(self) -> FieldUpdate:
        """The latest field (the map-only one until zones arrive)."""
        return self._current

    @property
    def version(self) -> int:
        """Version of :attr:`current`."""
        return self._current.version

    def _zone_parts(self, zones: Sequence[Zone]) -> list[DistanceField]:
        """The part of each zone of ``zones`` (cached by zone id and polygon)."""
        parts: dict[str, DistanceField | None] = {}
        for z in zones:
            key = zone_part_key(z.zone_id, z.polygon)
            if key in parts:
                continue
            if key in self._parts:
                parts[key] = self._parts[key]
                continue
            geoms = zone_geometry([z])
            geom = geoms[0] if len(geoms) == 1 else shapely.union_all(geoms) if geoms else None
            parts[key] = None if geom is None else self.map_field.zone_part(key, geom)
        self._parts = parts
        return [p for p in parts.values() if p is not None]

    def set_zones(
        self, zones: Sequence[Zone], t_s: float, *, stamp_s: float | None = None
    ) -> FieldUpdate | None:
        """Use the zones of ``zones`` active at ``t_s``; a new field if the active set changed.

        ``stamp_s`` (default ``t_s``) is the new field's stamp.
        """
        active = active_zones(zones, t_s)
        key = zone_key(active)
        if key == self._key:
            return None
        field = self.map_field.with_zone_parts(self._zone_parts(active))
        ids = tuple(sorted(z.zone_id for z in active))
        self._key = key
        stamp = t_s if stamp_s is None else stamp_s
        version = self._current.version + 1
        delta = FieldDeltaMsg.from_data(
            version,
            self.base_version,
            self.base_checksum,
            field.zone_delta_bytes(),
            origin=self.origin,
            seq=version,
            stamp_s=stamp,
        )
        self._current = FieldUpdate(version, field, ids, delta, stamp, origin=self.origin)
        log.info("field version %d with %d zone(s) %s", self.version, len(ids), list(ids))
        return self._current
