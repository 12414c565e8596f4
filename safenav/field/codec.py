"""The wire format of distance fields: header, limits, and the table codecs both ends use.

Knows nothing of the field kinds: each kind writes and reads its own tables
with these (``to_bytes`` / ``from_bytes`` in :mod:`safenav.field.base`).
"""

from __future__ import annotations

import math
import struct
import zlib
from typing import Any

import numpy as np
import numpy.typing as npt

from safenav.errors import FieldFormatError

FloatArray = npt.NDArray[np.float64]

MAGIC = b"SNDF"
FORMAT_VERSION = 2
#: Deepest nesting of unions :meth:`DistanceField.from_bytes` accepts (writers flatten
#: unions, so real fields have one level); deeper input is a FieldFormatError, never a
#: RecursionError.
_MAX_UNION_DEPTH = 8
_HEADER = struct.Struct("<4sHH32sQ")  # magic, version, reserved, sha256(body), len(payload)
# zlib level of every table: 1 keeps a 100 m random map's encode well under a
# second (level 6 took ~2 s for ~30 % less).
_ZLIB_LEVEL = 1
# Format 1 (zlib of the whole body): bound on the inflated body.
_MAX_V1_BODY_BYTES = 1 << 30
# Format 2: largest grid decoded (8192² cells, 410 m square at 5 cm).
_MAX_DECODE_CELLS = 1 << 26
#: Most zone parts one field (or one zone delta) may have.
_MAX_ZONE_PARTS = 4096
# Format 2: largest |coordinate| (m) or normal component in a segment table.
_MAX_SEG_ABS = 1.0e9
#: Columns of a segment table: the start a, the edge e = b − a, 1/|e|², the left normal n
#: (into free space) and the pseudo-normals at a and at b (what the kernels read, by name).
SEG_COLUMNS = ("ax", "ay", "ex", "ey", "inv_len2", "nx", "ny", "nax", "nay", "nbx", "nby")
_SEG_COLS = len(SEG_COLUMNS)


def _get(obj: dict[str, Any], key: str, typ: type | tuple[type, ...]) -> Any:
    if key not in obj:
        raise FieldFormatError(f"distance field: missing field {key!r}")
    val = obj[key]
    if not isinstance(val, typ) or isinstance(val, bool):
        raise FieldFormatError(f"distance field: field {key!r} has wrong type {type(val).__name__}")
    return val


def _grid_params(obj: dict[str, Any]) -> tuple[tuple[int, int], float, tuple[float, float]]:
    shape = _get(obj, "shape", list)
    origin = _get(obj, "origin", list)
    res = float(_get(obj, "resolution", (int, float)))
    if (
        len(shape) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in shape)
        or len(origin) != 2
        or not all(isinstance(v, int | float) and math.isfinite(v) for v in origin)
        or not (math.isfinite(res) and res > 0.0)
    ):
        raise FieldFormatError(
            f"distance field: bad grid (shape {shape!r}, origin {origin!r}, resolution {res!r})"
        )
    return (shape[0], shape[1]), res, (float(origin[0]), float(origin[1]))


def _read_grid(obj: dict[str, Any]) -> tuple[tuple[int, int], float, tuple[float, float]]:
    """The grid of a format-2 body (:func:`_grid_params`), no larger than ``_MAX_DECODE_CELLS``."""
    shape, res, origin = _grid_params(obj)
    if shape[0] * shape[1] > _MAX_DECODE_CELLS:
        raise FieldFormatError(
            f"distance field: grid too large: shape {shape}, at most {_MAX_DECODE_CELLS} cells"
        )
    return shape, res, origin


def _check_union_depth(depth: int) -> None:
    if depth >= _MAX_UNION_DEPTH:
        raise FieldFormatError(
            f"distance field: unions nested deeper than {_MAX_UNION_DEPTH} levels "
            "(a writer flattens unions: one level)"
        )


def _deflate(raw: bytes) -> bytes:
    return zlib.compress(raw, _ZLIB_LEVEL)


def _inflate(blob: bytes, limit: int, what: str) -> bytes:
    """zlib-inflate ``blob`` to at most ``limit`` bytes (a bomb or junk raises)."""
    dec = zlib.decompressobj()
    try:
        out = dec.decompress(blob, limit)
    except zlib.error as exc:
        raise FieldFormatError(f"distance field: corrupt payload in {what} ({exc})") from exc
    if dec.unconsumed_tail or not dec.eof:
        raise FieldFormatError(
            f"distance field: corrupt payload in {what} (incomplete, or more than {limit} bytes)"
        )
    return out


def _idx_dtype(nseg: int) -> str:
    return "<u2" if nseg <= 0x10000 else "<u4"


def _table(obj: dict[str, Any], key: str, dtype: str, count: int) -> npt.NDArray[Any]:
    """Array ``key`` of ``count`` items of ``dtype``, inflated and size-checked."""
    blob = _get(obj, key, bytes)
    need = count * np.dtype(dtype).itemsize
    raw = _inflate(blob, need, repr(key))
    if len(raw) != need:
        raise FieldFormatError(
            f"distance field: shape mismatch: {key!r} has {len(raw)} bytes, needs {need}"
        )
    return np.frombuffer(raw, dtype=dtype)


def _polygon_tables(
    obj: dict[str, Any], shape: tuple[int, int], *, empty_cells: bool
) -> tuple[FloatArray, npt.NDArray[np.int64], npt.NDArray[np.int32]]:
    """The segment table and candidate lists of a polygon field or zone part, checked
    (``empty_cells``: whether a cell may have no candidate, as a zone part's may)."""
    ny, nx = shape
    ncell = ny * nx
    nseg = _get(obj, "nseg", int)
    nidx = _get(obj, "nidx", int)
    cb = _get(obj, "count_bytes", int)
    if nseg < 0 or nidx < 0 or cb not in (1, 2, 4) or nseg >= 1 << 31:
        raise FieldFormatError(
            f"distance field: bad table sizes (nseg {nseg}, nidx {nidx}, count_bytes {cb})"
        )
    segs = _table(obj, "segs", "<f8", nseg * _SEG_COLS).reshape(nseg, _SEG_COLS)
    if nseg and not (
        np.isfinite(segs).all()
        and float(np.abs(segs[:, [0, 1, 2, 3, 5, 6, 7, 8, 9, 10]]).max()) <= _MAX_SEG_ABS
        and float(segs[:, 4].min()) > 0.0
    ):
        raise FieldFormatError(
            f"distance field: segment table out of range (|value| > {_MAX_SEG_ABS:g} m, "
            "non-finite, or 1/|e|² ≤ 0)"
        )
    counts = _table(obj, "counts", f"<u{cb}", ncell)
    idx = _table(obj, "idx", _idx_dtype(nseg), nidx).astype(np.int32)
    ptr = np.zeros(ncell + 1, dtype=np.int64)
    np.cumsum(counts, out=ptr[1:])
    if int(ptr[-1]) != nidx or (nidx and int(idx.max()) >= nseg):
        raise FieldFormatError(
            f"distance field: shape mismatch: {nidx} candidate indices, counts sum to "
            f"{int(ptr[-1])}, {nseg} segments"
        )
    if nseg and not empty_cells and int(counts.min()) == 0:
        raise FieldFormatError("distance field: shape mismatch: a cell has no candidate")
    return segs.astype(np.float64), ptr, idx
