"""The static map a service loads: the ``map`` section (:class:`safenav.mapspec.MapSpec`,
the same shape as a scenario's, so a scenario file can be given as the config) turned
into one distance field. Unknown cells of a map file count as occupied.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from safenav.field import DistanceField
from safenav.maps import OccupancyMap, load_map_yaml
from safenav.mapspec import MapSpec, spec_shapes


@dataclass(frozen=True)
class StaticMap:
    """The loaded map: its field, box and obstacle polygons (map frame, m)."""

    field: DistanceField
    bounds: tuple[float, float, float, float]
    resolution_m: float
    occupancy: OccupancyMap | None


def load_static_map(spec: MapSpec, *, base_dir: Path | None = None) -> StaticMap:
    """Load ``spec``: map file (``file`` relative to ``base_dir``) ∪ polygons, one grid.

    Raises:
        MapError: the map file is missing or invalid.
    """
    occ: OccupancyMap | None = None
    if spec.file is not None:
        path = Path(spec.file)
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        occ = load_map_yaml(path)
        bounds, res = occ.bounds, occ.resolution_m
        field = DistanceField.from_map(occ)
        polys = spec_shapes(spec, bounds)
        if polys:
            field = field.union(DistanceField.from_polygons(polys, bounds=bounds, resolution=res))
        return StaticMap(field, bounds, res, occ)
    assert spec.bounds is not None  # validated
    bounds = spec.bounds
    polys = spec_shapes(spec, bounds)
    field = DistanceField.from_polygons(polys, bounds=bounds, resolution=spec.resolution_m)
    return StaticMap(field, field.bounds, spec.resolution_m, None)


def map_section(data: dict[str, Any]) -> Any:
    """The ``map`` section of a config or scenario mapping (None if absent)."""
    return data.get("map")
