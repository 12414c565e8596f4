"""Planar TF as Nav2 composes the robot's pose: ``map→odom`` (localization) ∘ ``odom→base_link``.

Pure: no ROS. :class:`PlanarTf` keeps, per ``(parent, child)`` edge, the
time-sorted samples ``(t_s, x_m, y_m, yaw_rad)`` read from ``/tf`` and
``/tf_static`` (``tf2_msgs/TFMessage``); :meth:`PlanarTf.lookup` gives one edge
at time ``t`` the way tf2 does — linear interpolation of the translation and
the shortest-way interpolation of the yaw between the two samples around
``t`` — with two differences a recording needs:

- after the edge's last sample the last value is held for ``hold_s`` (AMCL
  publishes ``map→odom`` only when it updates, at ≈ 1–10 Hz, and future-dates it
  by its ``transform_tolerance``);
- two samples further apart than ``max_gap_s`` are not interpolated across
  (the edge is missing there: odometry dropped out).

:meth:`PlanarTf.pose` composes ``map→odom→base`` at ``t``: the pose of the
base in the map frame, ``(x, y, ψ)`` with ``p = p₁ + R(ψ₁) p₂``, ``ψ = ψ₁ + ψ₂``.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from safenav.ros2 import convert

Planar = tuple[float, float, float]
"""``(x_m, y_m, yaw_rad)``."""


def compose(a: Planar, b: Planar) -> Planar:
    """``a ∘ b``: ``b`` expressed in ``a``'s parent frame."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], _wrap(a[2] + b[2]))


def inverse(a: Planar) -> Planar:
    """``a⁻¹``: ``compose(a, inverse(a))`` is the identity."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-(c * a[0] + s * a[1]), s * a[0] - c * a[1], -a[2])


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def interpolate(a: Planar, b: Planar, w: float) -> Planar:
    """``(1 − w) a + w b`` with the yaw interpolated the short way round."""
    d = _wrap(b[2] - a[2])
    return (a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1]), _wrap(a[2] + w * d))


def _frame(name: str) -> str:
    return name.lstrip("/")


def planar_transforms(msg: Any) -> Iterator[tuple[str, str, float, Planar]]:
    """``(parent, child, stamp_s, (x, y, yaw))`` of each transform of a ``tf2_msgs/TFMessage``.

    Frame names lose a leading ``/``; the translation's z and roll/pitch are dropped.
    """
    for tr in msg.transforms:
        t = tr.transform
        q = t.rotation
        yaw = convert.yaw_from_quaternion(q.x, q.y, q.z, q.w)
        value = (float(t.translation.x), float(t.translation.y), yaw)
        yield (
            _frame(tr.header.frame_id),
            _frame(tr.child_frame_id),
            convert.stamp_s(tr.header),
            value,
        )


@dataclass
class _Edge:
    t_s: list[float] = field(default_factory=list)
    values: list[Planar] = field(default_factory=list)
    static: bool = False

    def add(self, t_s: float, v: Planar) -> None:
        if not self.t_s or t_s >= self.t_s[-1]:
            if self.t_s and t_s == self.t_s[-1]:
                self.values[-1] = v  # a re-sent transform at the same time replaces it
                return
            self.t_s.append(t_s)
            self.values.append(v)
            return
        i = bisect.bisect_left(self.t_s, t_s)
        self.t_s.insert(i, t_s)
        self.values.insert(i, v)


@dataclass
class PlanarTf:
    """Planar transforms per edge (see the module docstring)."""

    edges: dict[tuple[str, str], _Edge] = field(default_factory=dict)

    def add(
        self, parent: str, child: str, t_s: float, value: Planar, *, static: bool = False
    ) -> None:
        """Add one sample of ``parent→child`` (frame names without a leading ``/``)."""
        if not all(math.isfinite(v) for v in (t_s, *value)):
            return
        e = self.edges.setdefault((_frame(parent), _frame(child)), _Edge())
        e.static = e.static or static
        e.add(t_s, value)

    def add_message(self, msg: Any, *, static: bool = False, t_s: float | None = None) -> int:
        """Add every transform of a ``tf2_msgs/TFMessage`` (at their stamps, or all at
        ``t_s``: a replay on the bag's log times); returns how many were added."""
        n = 0
        for parent, child, stamp_s, value in planar_transforms(msg):
            self.add(parent, child, stamp_s if t_s is None else t_s, value, static=static)
            n += 1
        return n

    def has(self, parent: str, child: str) -> bool:
        return (_frame(parent), _frame(child)) in self.edges

    def lookup(
        self, parent: str, child: str, t_s: float, *, max_gap_s: float, hold_s: float
    ) -> Planar | None:
        """``parent→child`` at ``t_s``, or None where it is not known (see the module docstring)."""
        e = self.edges.get((_frame(parent), _frame(child)))
        if e is None or not e.t_s:
            return None
        if e.static:
            return e.values[-1]
        i = bisect.bisect_right(e.t_s, t_s)
        if i == 0:
            return None  # before the first sample: tf2 refuses to extrapolate into the past
        t0, v0 = e.t_s[i - 1], e.values[i - 1]
        if i == len(e.t_s):
            return v0 if t_s - t0 <= hold_s else None
        t1, v1 = e.t_s[i], e.values[i]
        if t1 - t0 > max_gap_s:
            return v0 if t_s - t0 <= hold_s else None
        return interpolate(v0, v1, (t_s - t0) / (t1 - t0))

    def pose(
        self,
        t_s: float,
        *,
        map_frame: str = "map",
        odom_frame: str = "odom",
        base_frame: str = "base_link",
        localization_hold_s: float,
        odom_gap_s: float,
    ) -> Planar | None:
        """The base's map-frame pose at ``t_s`` from ``map→odom`` ∘ ``odom→base``, or None."""
        m_o = self.lookup(
            map_frame, odom_frame, t_s, max_gap_s=math.inf, hold_s=localization_hold_s
        )
        if m_o is None:
            return None
        o_b = self.lookup(odom_frame, base_frame, t_s, max_gap_s=odom_gap_s, hold_s=odom_gap_s)
        if o_b is None:
            return None
        return compose(m_o, o_b)

    def static_between(self, parent: str, child: str) -> Planar | None:
        """``parent→child`` through static edges only (a sensor's mount: ``base_link`` →
        ``rplidar_link``, possibly via other frames, an edge walked either way); the identity
        for one frame; None where the static tree does not join them."""
        start, goal = _frame(parent), _frame(child)
        seen: dict[str, Planar] = {start: (0.0, 0.0, 0.0)}
        todo = [start]
        while todo:
            a = todo.pop()
            if a == goal:
                return seen[a]
            for (p, c), e in self.edges.items():
                if not e.static:
                    continue
                step = e.values[-1] if p == a else inverse(e.values[-1]) if c == a else None
                nxt = c if p == a else p
                if step is not None and nxt not in seen:
                    seen[nxt] = compose(seen[a], step)
                    todo.append(nxt)
        return None

    def extend(self, messages: Iterable[tuple[Any, bool]]) -> int:
        """Add ``(TFMessage, static)`` pairs; returns the number of transforms added."""
        return sum(self.add_message(m, static=s) for m, s in messages)
