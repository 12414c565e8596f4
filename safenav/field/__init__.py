"""Signed Euclidean distance fields: build, union, serialize, query ``d`` and ``∇d``.

Frame and units: the map frame, metres. A field lives on a grid of ``shape =
(ny, nx)`` square cells of edge ``r = resolution`` (m); ``origin = (x0, y0)``
is the lower-left corner of cell ``[0, 0]``; row ``i`` is the y index, row 0
at the bottom (as ``nav_msgs/OccupancyGrid``, see :mod:`safenav.maps`).

The obstacle geometry ``O`` is the occupied cell squares (``from_occupancy``)
or the exact polygons (``from_polygons``), **plus everything outside the grid
box** ``B = bounds``: the box edge is an obstacle boundary, so the field is
conservative near and beyond the edge of the map. With ``F = B \\ O`` the free
space, the signed distance is

    d(p) = +dist(p, O)   for p in F,      d(p) = −dist(p, F)   for p in O,

and ``∇d`` has unit length (``‖∇d‖ = 1``) wherever ``d ≠ 0``. The gradient is
computed from the nearest obstacle point ``q``: ``∇d = (p − q)/‖p − q‖``
outside, ``(q − p)/‖p − q‖`` inside — never by finite differences — so it
switches exactly on ridges (the medial axis), as the true field does.

Points outside ``B`` are answered with ``d(p) = d(p') − ‖p − p'‖`` where ``p'``
is the nearest point of ``B`` (``d(p') ≤ 0`` there), gradient ``(p' − p)/‖p' − p‖``
(pointing into the box). Since ``d`` is 1-Lipschitz this never exceeds the
true signed distance.

``margin`` (m) bounds the overestimate ``d(p) − d_true(p)`` for every ``p``:

- ``from_polygons``: distances are exact (each cell stores every boundary
  segment that can be nearest to a point of the cell, see
  :meth:`DistanceField.from_polygons`), so ``margin`` is a floating-point
  tolerance, ``1e-9`` m.
- ``from_occupancy``: ``margin = 0.54·r`` (2.7 cm at 5 cm cells), a rigorous
  worst-case bound (derivation in :meth:`DistanceField.from_occupancy`; it
  was ``√2·r`` before); on random geometry the measured overestimate is
  at most ``0.49·r`` (see the tests). Inside obstacles the occupancy field
  only underestimates.

``query`` is the 100 Hz hot path: pure Python, no numpy temporaries, never
raises; NaN or infinite input returns ``(nan, (0.0, 0.0))``.

The package, one module per idea: :mod:`~safenav.field.codec` (the wire format: header,
limits, table codecs), :mod:`~safenav.field.base` (:class:`DistanceField`: the grid,
the generic query rules, the zone-part API, serialization, the kernel tables, and the
registry of kinds), and one module per kind, each registering itself with the base:
:mod:`~safenav.field.occupancy`, :mod:`~safenav.field.polygons`,
:mod:`~safenav.field.zone_parts` (zone parts, :func:`zone_part_key`),
:mod:`~safenav.field.union`. Importing this package imports every kind.
"""

from __future__ import annotations

# Every kind, imported for its registration with the base (see safenav.field.base).
from safenav.field import occupancy as occupancy
from safenav.field import polygons as polygons
from safenav.field import union as union
from safenav.field import zone_parts as zone_parts
from safenav.field.base import DistanceField as DistanceField
from safenav.field.base import KernelTables as KernelTables
from safenav.field.base import to_bytes_v1 as to_bytes_v1
from safenav.field.codec import _HEADER as _HEADER
from safenav.field.codec import FORMAT_VERSION as FORMAT_VERSION
from safenav.field.codec import MAGIC as MAGIC
from safenav.field.zone_parts import zone_part_key as zone_part_key

__all__ = ["FORMAT_VERSION", "MAGIC", "DistanceField", "KernelTables"]
