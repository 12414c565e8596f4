"""Occupancy maps: ROS ``map_server`` YAML + PGM files, and polygon rasterization.

Conventions (map frame, metres):

- ``grid[i, j]`` is the cell of row ``i`` (y index) and column ``j`` (x index).
  Row 0 is at the **bottom** (minimum y), as in ``nav_msgs/OccupancyGrid``.
  Cell ``[i, j]`` covers ``[x0 + j·r, x0 + (j+1)·r] × [y0 + i·r, y0 + (i+1)·r]``
  where ``(x0, y0) = origin_xy_m`` and ``r = resolution_m``.
- A PGM image stores its top row first, i.e. at **maximum** y, so loading
  flips the rows (``grid = image[::-1]``).
- Unknown cells are treated as **occupied** in ``grid`` (conservative for a
  safety filter); the ``unknown`` mask keeps them apart for plotting/planning.

ROS thresholds (modes ``trinary`` and ``scale``): for a pixel value ``v`` of an
image with maximum value ``M``, the occupancy probability is
``p = (M − v) / M`` (``negate: 0``) or ``p = v / M`` (``negate: 1``);
``p > occupied_thresh`` → occupied, ``p < free_thresh`` → free, else unknown.
Mode ``raw`` uses ``p = v / 100`` for ``v ≤ 100`` and unknown for ``v > 100``.
For a boolean grid ``scale`` and ``trinary`` are the same.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import yaml
from PIL import Image, UnidentifiedImageError

from safenav.errors import MapError
from safenav.io import atomic_write_bytes, yaml_problem

__all__ = [
    "OccupancyMap",
    "load_map_yaml",
    "occupancy_from_polygons",
    "save_map_yaml",
]

_MODES = ("trinary", "scale", "raw")
# Pixel values written by save_map_yaml (the values ROS map_saver writes).
_PGM_OCCUPIED = 0
_PGM_FREE = 254
_PGM_UNKNOWN = 205
_RASTER_CHUNK_CELLS = 250_000


@dataclass(frozen=True)
class OccupancyMap:
    """A boolean occupancy grid in the map frame.

    Attributes:
        grid: ``(ny, nx)`` bool, True = occupied (unknown included). Row 0 at min y.
        resolution_m: cell edge length r (m).
        origin_xy_m: world position (m) of the lower-left corner of cell ``[0, 0]``.
        unknown: ``(ny, nx)`` bool mask of unknown cells, or None.
        source: the file it came from, if any.
    """

    grid: np.ndarray
    resolution_m: float
    origin_xy_m: tuple[float, float]
    unknown: np.ndarray | None = None
    source: str | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)`` in cells."""
        ny, nx = self.grid.shape
        return int(ny), int(nx)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the grid box (m)."""
        ny, nx = self.grid.shape
        x0, y0 = self.origin_xy_m
        r = self.resolution_m
        return (x0, y0, x0 + nx * r, y0 + ny * r)


def _err(path: str | Path, field: str, problem: str, value: object) -> MapError:
    return MapError(f"{path}: {field}: {problem} (got {value!r})")


def _number(meta: dict[str, Any], key: str, path: Path) -> float:
    if key not in meta:
        raise _err(path, key, "missing required key", None)
    val = meta[key]
    if isinstance(val, bool) or not isinstance(val, int | float):
        raise _err(path, key, "must be a number", val)
    fval = float(val)
    if not math.isfinite(fval):
        raise _err(path, key, "must be finite", val)
    return fval


def load_map_yaml(path: str | Path) -> OccupancyMap:
    """Load a ROS ``map_server`` map (YAML + PGM/PNG image).

    Raises:
        MapError: on any bad input; the message names the file, the field and
            the value. A non-zero origin yaw is unsupported and raises too.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise _err(path, "file", f"cannot read map YAML: {exc.strerror or exc}", str(path)) from exc
    try:
        meta = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise _err(path, "file", f"invalid YAML at {yaml_problem(exc)}", None) from exc
    if not isinstance(meta, dict):
        raise _err(path, "file", "top level must be a mapping", type(meta).__name__)

    image = meta.get("image")
    if image is None:
        raise _err(path, "image", "missing required key", None)
    if not isinstance(image, str) or not image:
        raise _err(path, "image", "must be a non-empty string", image)
    resolution = _number(meta, "resolution", path)
    if resolution <= 0.0:
        raise _err(path, "resolution", "must be > 0", meta["resolution"])

    origin = meta.get("origin")
    if origin is None:
        raise _err(path, "origin", "missing required key", None)
    if (
        not isinstance(origin, list)
        or len(origin) != 3
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in origin)
        or not all(math.isfinite(float(v)) for v in origin)
    ):
        raise _err(path, "origin", "must be a list of 3 finite numbers [x, y, yaw]", origin)
    if float(origin[2]) != 0.0:
        raise _err(path, "origin", "non-zero yaw is unsupported", origin)

    negate = meta.get("negate", 0)
    if isinstance(negate, bool) or negate not in (0, 1):
        raise _err(path, "negate", "must be 0 or 1", negate)
    occ_t = _number(meta, "occupied_thresh", path)
    free_t = _number(meta, "free_thresh", path)
    if not 0.0 <= occ_t <= 1.0:
        raise _err(path, "occupied_thresh", "must be in [0, 1]", meta["occupied_thresh"])
    if not 0.0 <= free_t <= 1.0:
        raise _err(path, "free_thresh", "must be in [0, 1]", meta["free_thresh"])
    if free_t > occ_t:
        raise _err(path, "free_thresh", f"must be <= occupied_thresh ({occ_t})", free_t)
    mode = meta.get("mode", "trinary")
    if mode not in _MODES:
        raise _err(path, "mode", f"must be one of {', '.join(_MODES)}", mode)

    img_path = path.parent / image
    values, maxval = _read_image(img_path, path)
    v = values.astype(np.float64)
    if mode == "raw":
        p = v / 100.0
        unknown_raw = v > 100.0
    else:
        p = v / maxval if negate else (maxval - v) / maxval
        unknown_raw = np.zeros(v.shape, dtype=bool)
    occupied = (p > occ_t) & ~unknown_raw
    free = (p < free_t) & ~unknown_raw
    unknown = ~(occupied | free)
    # Image row 0 is max y: flip so that row 0 is min y.
    grid = np.ascontiguousarray((occupied | unknown)[::-1])
    unk = np.ascontiguousarray(unknown[::-1])
    return OccupancyMap(
        grid=grid,
        resolution_m=resolution,
        origin_xy_m=(float(origin[0]), float(origin[1])),
        unknown=unk,
        source=str(path),
    )


def _read_image(img_path: Path, yaml_path: Path) -> tuple[np.ndarray, float]:
    """Read a grayscale image as ``(values (h, w), maxval)``."""
    try:
        data = img_path.read_bytes()
    except OSError as exc:
        raise _err(
            yaml_path, "image", f"cannot read image file: {exc.strerror or exc}", str(img_path)
        ) from exc
    if not data:
        raise _err(yaml_path, "image", "empty file", str(img_path))
    if data[:2] in (b"P5", b"P2"):
        try:
            return _parse_pgm(data)
        except ValueError as exc:
            raise _err(yaml_path, "image", f"unreadable PGM: {exc}", str(img_path)) from exc
    try:
        with Image.open(io.BytesIO(data)) as im:
            gray = im.convert("L")
            arr = np.asarray(gray, dtype=np.uint8)
    except Exception as exc:  # Pillow raises many types for bad files
        what = (  # Pillow's own words name its in-memory buffer, not the file
            f"not a PGM or an image format Pillow reads (first bytes {data[:8]!r})"
            if isinstance(exc, UnidentifiedImageError)
            else f"unreadable image: {type(exc).__name__}: {exc}"
        )
        raise _err(yaml_path, "image", what, str(img_path)) from exc
    return arr, 255.0


def _parse_pgm(data: bytes) -> tuple[np.ndarray, float]:
    """Parse a binary (P5) or ASCII (P2) PGM; raises ValueError when malformed."""
    magic = data[:2]
    pos = 2
    tokens: list[int] = []
    n = len(data)
    while len(tokens) < 3:
        while pos < n and data[pos : pos + 1].isspace():
            pos += 1
        if pos < n and data[pos : pos + 1] == b"#":
            while pos < n and data[pos : pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < n and not data[pos : pos + 1].isspace() and data[pos : pos + 1] != b"#":
            pos += 1
        if start == pos:
            raise ValueError("truncated header")
        tok = data[start:pos]
        if not tok.isdigit():
            raise ValueError(f"bad header token {tok!r}")
        tokens.append(int(tok))
    width, height, maxval = tokens
    if width <= 0 or height <= 0:
        raise ValueError(f"bad size {width}x{height}")
    if not 0 < maxval < 65536:
        raise ValueError(f"bad maxval {maxval}")
    count = width * height
    if magic == b"P5":
        pos += 1  # exactly one whitespace byte after maxval
        dtype = np.dtype(np.uint8) if maxval < 256 else np.dtype(">u2")
        nbytes = count * dtype.itemsize
        if n - pos < nbytes:
            raise ValueError(f"truncated pixel data ({n - pos} of {nbytes} bytes)")
        arr = np.frombuffer(data, dtype=dtype, count=count, offset=pos)
    else:
        body = data[pos:].split()
        if len(body) < count:
            raise ValueError(f"truncated pixel data ({len(body)} of {count} values)")
        try:
            arr = np.array([int(t) for t in body[:count]], dtype=np.int64)
        except ValueError as exc:
            raise ValueError("non-integer pixel value") from exc
    if int(arr.max(initial=0)) > maxval:
        raise ValueError(f"pixel value above maxval {maxval}")
    return arr.reshape(height, width).astype(np.int64), float(maxval)


def save_map_yaml(path_yaml: str | Path, occ: OccupancyMap) -> None:
    """Write ``occ`` as a ROS map: ``path_yaml`` + a P5 PGM next to it (same stem).

    Occupied cells are written as 0, free as 254, unknown as 205 with
    ``negate: 0, occupied_thresh: 0.65, free_thresh: 0.196`` (map_saver's
    values), so :func:`load_map_yaml` reads back the same grid and mask.
    Both files are written atomically (temp file + ``os.replace``).
    """
    path_yaml = Path(path_yaml)
    pgm_path = path_yaml.with_suffix(".pgm")
    grid = np.asarray(occ.grid, dtype=bool)
    if grid.ndim != 2:
        raise ValueError(f"occ.grid must be 2-D (got shape {grid.shape})")
    img = np.full(grid.shape, _PGM_FREE, dtype=np.uint8)
    img[grid] = _PGM_OCCUPIED
    if occ.unknown is not None:
        img[np.asarray(occ.unknown, dtype=bool)] = _PGM_UNKNOWN
    img = np.ascontiguousarray(img[::-1])  # top row = max y
    h, w = int(grid.shape[0]), int(grid.shape[1])
    atomic_write_bytes(pgm_path, f"P5\n{w} {h}\n255\n".encode("ascii") + img.tobytes())
    meta = {
        "image": pgm_path.name,
        "mode": "trinary",
        "resolution": float(occ.resolution_m),
        "origin": [float(occ.origin_xy_m[0]), float(occ.origin_xy_m[1]), 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    text = yaml.safe_dump(meta, sort_keys=False)
    atomic_write_bytes(path_yaml, text.encode("utf-8"))


def grid_shape_for_bounds(
    bounds: tuple[float, float, float, float], resolution_m: float
) -> tuple[int, int]:
    """``(ny, nx)`` of the grid covering ``bounds`` at ``resolution_m`` (rounded up).

    Raises ValueError for empty bounds or a non-positive resolution.
    """
    xmin, ymin, xmax, ymax = (
        float(bounds[0]),
        float(bounds[1]),
        float(bounds[2]),
        float(bounds[3]),
    )
    r = float(resolution_m)
    if not (math.isfinite(r) and r > 0.0):
        raise ValueError(f"resolution must be finite and > 0 (got {resolution_m!r})")
    if not all(math.isfinite(b) for b in (xmin, ymin, xmax, ymax)):
        raise ValueError(f"bounds must be finite (got {bounds!r})")
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f"bounds must satisfy xmin < xmax and ymin < ymax (got {bounds!r})")
    nx = max(1, math.ceil((xmax - xmin) / r - 1e-9))
    ny = max(1, math.ceil((ymax - ymin) / r - 1e-9))
    return ny, nx


def occupancy_from_polygons(
    polygons: Iterable[Any],
    *,
    bounds: tuple[float, float, float, float],
    resolution_m: float,
) -> OccupancyMap:
    """Rasterize shapely polygons: a cell is occupied iff its closed square
    intersects a polygon (conservative: every point of every polygon lies in an
    occupied cell).

    The grid starts at ``(xmin, ymin)`` and covers ``bounds`` (rounded up to whole
    cells). Vectorised with shapely: cell boxes of each polygon's bounding
    window, tested with a prepared ``intersects``, in bounded-memory chunks.
    """
    ny, nx = grid_shape_for_bounds(bounds, resolution_m)
    r = float(resolution_m)
    x0, y0 = float(bounds[0]), float(bounds[1])
    grid = np.zeros((ny, nx), dtype=bool)
    geoms = [g for g in polygons if g is not None and not g.is_empty]
    if geoms:
        merged = shapely.union_all(geoms)
        parts = shapely.get_parts(merged)
        for part in parts:
            shapely.prepare(part)
            bx0, by0, bx1, by1 = part.bounds
            j0 = max(0, math.floor((bx0 - x0) / r) - 1)
            j1 = min(nx, math.floor((bx1 - x0) / r) + 2)
            i0 = max(0, math.floor((by0 - y0) / r) - 1)
            i1 = min(ny, math.floor((by1 - y0) / r) + 2)
            if j0 >= j1 or i0 >= i1:
                continue
            cols = np.arange(j0, j1)
            rows_per_chunk = max(1, _RASTER_CHUNK_CELLS // (j1 - j0))
            for ia in range(i0, i1, rows_per_chunk):
                ib = min(i1, ia + rows_per_chunk)
                ii, jj = np.meshgrid(np.arange(ia, ib), cols, indexing="ij")
                xa = x0 + jj * r
                ya = y0 + ii * r
                boxes = shapely.box(xa, ya, xa + r, ya + r)
                hit = shapely.intersects(part, boxes)
                grid[ia:ib, j0:j1] |= hit
    return OccupancyMap(grid=grid, resolution_m=r, origin_xy_m=(x0, y0), unknown=None)
