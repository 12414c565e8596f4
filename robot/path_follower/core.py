"""Look-ahead path following: the path and the estimate ``x̂`` give ``u_ref``.

The follower projects ``x̂`` onto the path (a polyline in the map frame),
keeps the arc-length progress monotone (it never jumps back to an earlier
segment that happens to be closer), and steers towards the *carrot*, the path
point ``lookahead_m`` further along. The speed is ``speed_mps``, reduced near
the goal as ``min(v, k·dist)`` so the robot settles. Pure: plain values in,
plain values out; no bus, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from safenav.errors import ConfigError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FollowerParams:
    """``lookahead_m`` carrot distance, ``speed_mps`` cruise speed,
    ``goal_tolerance_m`` arrival radius, ``slowdown_gain_per_s`` the ``k`` in
    ``min(v, k·dist_to_goal)``, ``search_window_m`` how far ahead of the last
    progress the projection may jump.

    Progress check (off when ``blocked_time_s`` is None): if the estimate has
    stayed within ``blocked_distance_m`` of one point for ``blocked_time_s``
    while the follower commanded motion, the part of the path that the safety
    filter does not let the robot follow is skipped: the progress advances by
    one look-ahead (and again after every further ``blocked_time_s``). This is
    what frees a look-ahead follower whose carrot lies in a corner the filter
    certifies as closed (docs/robust_constraint.md §8)."""

    lookahead_m: float = 0.5
    speed_mps: float = 0.5
    goal_tolerance_m: float = 0.1
    slowdown_gain_per_s: float = 1.0
    search_window_m: float = 2.0
    blocked_time_s: float | None = None
    blocked_distance_m: float = 0.05

    def __post_init__(self) -> None:
        for name in ("lookahead_m", "speed_mps", "goal_tolerance_m", "slowdown_gain_per_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError("must be a positive number", field=f"follower.{name}", value=v)
        for name in ("search_window_m", "blocked_distance_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError("must be a positive number", field=f"follower.{name}", value=v)
        b = self.blocked_time_s
        if b is not None and not (math.isfinite(b) and b > 0):
            raise ConfigError(
                "must be a positive number or null", field="follower.blocked_time_s", value=b
            )


class PathFollower:
    """Turns the last path and ``x̂`` into a reference velocity (m/s, map frame)."""

    def __init__(self, path_xy_m: FloatArray, params: FollowerParams) -> None:
        self.params = params
        self.progress_m = 0.0
        #: How often the progress check skipped ahead (counted over the follower's life).
        self.skips = 0
        self._anchor: tuple[float, float, float] | None = None  # x, y (m), since t (s)
        self.set_path(path_xy_m)

    def set_path(self, path_xy_m: FloatArray, *, keep_progress: bool = False) -> None:
        """Swap in a new path (e.g. after a replan); progress restarts unless kept."""
        p = np.asarray(path_xy_m, dtype=float)
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 1 or not np.all(np.isfinite(p)):
            raise ConfigError("path must be a finite (N, 2) array with N ≥ 1", field="path")
        if p.shape[0] == 1:
            p = np.vstack([p, p])
        seg = np.diff(p, axis=0)
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
        keep = np.concatenate([[True], seg_len > 1e-12])
        p = p[keep]
        if p.shape[0] == 1:
            p = np.vstack([p, p])
        self._pts = p
        self._seg = np.diff(p, axis=0)
        self._len = np.hypot(self._seg[:, 0], self._seg[:, 1])
        self._cum = np.concatenate([[0.0], np.cumsum(self._len)])
        self.length_m = float(self._cum[-1])
        if not keep_progress:
            self.progress_m = 0.0
        self._anchor = None

    @property
    def goal(self) -> tuple[float, float]:
        return float(self._pts[-1, 0]), float(self._pts[-1, 1])

    def point_at(self, s_m: float) -> tuple[float, float]:
        """The path point at arc length ``s_m`` (clamped to the path)."""
        s = min(max(s_m, 0.0), self.length_m)
        i = int(np.searchsorted(self._cum, s, side="right")) - 1
        i = min(max(i, 0), len(self._len) - 1)
        L = self._len[i]
        t = 0.0 if L <= 0 else (s - self._cum[i]) / L
        return (
            float(self._pts[i, 0] + t * self._seg[i, 0]),
            float(self._pts[i, 1] + t * self._seg[i, 1]),
        )

    def project(self, x: float, y: float) -> float:
        """Arc length of the closest path point within the forward search window."""
        lo = self.progress_m
        hi = lo + self.params.search_window_m
        last = len(self._len) - 1
        i0 = min(max(int(np.searchsorted(self._cum, lo, side="right")) - 1, 0), last)
        i1 = min(int(np.searchsorted(self._cum, hi, side="right")), len(self._len))
        best_s, best_d2 = lo, math.inf
        for i in range(i0, max(i1, i0 + 1)):
            L = float(self._len[i])
            ax, ay = float(self._pts[i, 0]), float(self._pts[i, 1])
            dx, dy = float(self._seg[i, 0]), float(self._seg[i, 1])
            t = 0.0 if L <= 0 else ((x - ax) * dx + (y - ay) * dy) / (L * L)
            t = min(max(t, 0.0), 1.0)
            px, py = ax + t * dx, ay + t * dy
            d2 = (x - px) ** 2 + (y - py) ** 2
            s = float(self._cum[i]) + t * L
            if d2 < best_d2 and lo - 1e-9 <= s <= hi + 1e-9:
                best_s, best_d2 = s, d2
        return max(best_s, lo)

    def distance_to_goal(self, x: float, y: float) -> float:
        gx, gy = self.goal
        return math.hypot(gx - x, gy - y)

    def reached(self, x: float, y: float) -> bool:
        return self.distance_to_goal(x, y) <= self.params.goal_tolerance_m

    def _check_progress(self, x: float, y: float, t_s: float) -> None:
        limit = self.params.blocked_time_s
        a = self._anchor
        if limit is None or not math.isfinite(t_s):
            return
        if a is None or math.hypot(x - a[0], y - a[1]) > self.params.blocked_distance_m:
            self._anchor = (x, y, t_s)
        elif t_s - a[2] >= limit:
            self.progress_m = min(self.length_m, self.progress_m + self.params.lookahead_m)
            self.skips += 1
            self._anchor = (x, y, t_s)

    def command(self, x: float, y: float, t_s: float | None = None) -> tuple[float, float]:
        """``u_ref`` (m/s) for the estimate ``(x, y)`` at time ``t_s`` (s; needed by the
        progress check only); zero once the goal is reached."""
        if not (math.isfinite(x) and math.isfinite(y)) or self.reached(x, y):
            return 0.0, 0.0
        if t_s is not None:
            self._check_progress(x, y, t_s)
        self.progress_m = self.project(x, y)
        cx, cy = self.point_at(self.progress_m + self.params.lookahead_m)
        dx, dy = cx - x, cy - y
        n = math.hypot(dx, dy)
        if n < 1e-9:
            return 0.0, 0.0
        v = min(
            self.params.speed_mps,
            self.params.slowdown_gain_per_s * self.distance_to_goal(x, y),
        )
        return dx / n * v, dy / n * v
