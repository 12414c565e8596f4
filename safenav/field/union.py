"""The union of fields on one grid: a map's field with polygons, and with zone parts
(``d = min`` of the children, the first child's gradient on a tie)."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from safenav.errors import FieldFormatError
from safenav.field.base import (
    DistanceField,
    _check_on_lattice,
    _from_obj,
    _from_obj_v1,
    _same_grid,
)
from safenav.field.codec import FloatArray, _check_union_depth, _get
from safenav.field.zone_parts import _ZoneField


class _UnionField(DistanceField, kind="union"):
    def __init__(self, children: list[DistanceField]) -> None:
        first = children[0]
        if isinstance(first, _ZoneField):
            raise ValueError("a union's first child is a base field, not a zone part")
        self._init_grid(first.resolution, first.origin, first.shape)
        self._children = children
        self.margin = max(c.margin for c in children)
        self._base: DistanceField | None = None

    @classmethod
    def _new_union(cls, children: list[DistanceField]) -> DistanceField:
        return _UnionField(children)

    def _parts(self) -> list[DistanceField]:
        return self._children

    @property
    def zone_parts(self) -> dict[str, DistanceField]:
        return {c.key: c for c in self._children if isinstance(c, _ZoneField)}

    @property
    def base_field(self) -> DistanceField:
        if self._base is None:
            kids = [c for c in self._children if not isinstance(c, _ZoneField)]
            same = len(kids) == len(self._children)
            self._base = self if same else kids[0] if len(kids) == 1 else _UnionField(kids)
        return self._base

    def _upper_bounds(self) -> FloatArray:
        kids = [c for c in self._children if not isinstance(c, _ZoneField)]
        out = kids[0].cell_upper_bounds().copy()
        for c in kids[1:]:
            np.minimum(out, c.cell_upper_bounds(), out=out)
        return out

    def query(self, x: float, y: float) -> tuple[float, tuple[float, float]]:
        best = self._children[0].query(x, y)
        if best[0] != best[0]:
            return best
        for child in self._children[1:]:
            if isinstance(child, _ZoneField):
                res = child._in_box(x, y, self.bounds)
            else:
                res = child.query(x, y)
            if res[0] < best[0]:
                best = res
        return best

    def _inside_many(
        self, xc: FloatArray, yc: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        d, gx, gy = self._children[0]._inside_many(xc, yc)
        for child in self._children[1:]:
            d2, gx2, gy2 = child._inside_many(xc, yc)
            upd = d2 < d
            d = np.where(upd, d2, d)
            gx = np.where(upd, gx2, gx)
            gy = np.where(upd, gy2, gy)
        return d, gx, gy

    def query_many(
        self, xs: npt.ArrayLike, ys: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        # The outside-box rule is applied per child, as query() does.
        d, gx, gy = self._children[0].query_many(xs, ys)
        for child in self._children[1:]:
            if isinstance(child, _ZoneField):
                d2, gx2, gy2 = child._many_in_box(xs, ys, self.bounds)
            else:
                d2, gx2, gy2 = child.query_many(xs, ys)
            upd = d2 < d
            d = np.where(upd, d2, d)
            gx = np.where(upd, gx2, gx)
            gy = np.where(upd, gy2, gy)
        return d, gx, gy

    def _to_obj(self) -> dict[str, Any]:
        return {"kind": self.wire_kind, "children": [c._wire_obj() for c in self._children]}

    def _to_obj_v1(self) -> dict[str, Any]:
        return {"kind": self.wire_kind, "children": [c._to_obj_v1() for c in self._children]}

    @classmethod
    def _decode(cls, obj: dict[str, Any], depth: int) -> DistanceField:
        fields = [_from_obj(c, depth + 1) for c in _children_objs(obj, depth)]
        f0 = fields[0]
        if isinstance(f0, _ZoneField):
            raise FieldFormatError("distance field: a union's first child is a zone part")
        keys = [f.key for f in fields if isinstance(f, _ZoneField)]
        if keys != sorted(set(keys)):
            raise FieldFormatError(
                f"distance field: a union's zone parts must have distinct keys in order ({keys})"
            )
        for f in fields[1:]:
            if isinstance(f, _ZoneField):
                try:
                    _check_on_lattice(f, f0)
                except ValueError as exc:
                    raise FieldFormatError(f"distance field: {exc}") from exc
                continue
            if not _same_grid(f0, f):
                raise FieldFormatError(
                    f"distance field: shape mismatch in union ({f.shape} vs {f0.shape}, "
                    f"resolution {f.resolution} vs {f0.resolution}, origin {f.origin} vs "
                    f"{f0.origin})"
                )
        return _UnionField(fields)

    @classmethod
    def _decode_v1(cls, obj: dict[str, Any], depth: int) -> DistanceField:
        fields = [_from_obj_v1(c, depth + 1) for c in _children_objs(obj, depth)]
        for f in fields[1:]:
            if f.shape != fields[0].shape:
                raise FieldFormatError(
                    f"distance field: shape mismatch in union ({f.shape} vs {fields[0].shape})"
                )
        return _UnionField(fields)


def _children_objs(obj: dict[str, Any], depth: int) -> list[Any]:
    """The bodies of the children of the union body ``obj`` at ``depth`` (checked: not too
    deep, at least one)."""
    _check_union_depth(depth)
    children: list[Any] = _get(obj, "children", list)
    if not children:
        raise FieldFormatError("distance field: union with no children")
    return children
