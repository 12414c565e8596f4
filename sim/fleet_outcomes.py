"""What a fleet's run is judged by: separations, collisions and deadlocks (true positions).

One definition for the in-process fleet (:func:`sim.run.run_fleet`) and the networked
one (:mod:`app.results`):

- **separation** of two robots: their true distance minus both radii (m); a robot's
  ``min_separation_m`` is the least over the run and over the others;
- a **collision**: a pair closer than the sum of its radii (separation < 0), reported
  with when it began, how deep it went and when; a run with a collision is a violation;
- a **deadlock**: a group of robots (connected by separations below ``link_m``, at least
  two, at least one of them not done) every one of which is either done (standing at its
  goal) or has got less than ``speed_mps`` × ``window_s`` from where it was
  ``window_s`` ago while away from its goal — nobody of the group gets anywhere (a robot
  trembling on the spot, as a filter does at a noisy estimate, counts as standing), and
  some have not arrived.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["Collision", "DeadlockRule", "DeadlockWatch", "separations"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Collision:
    """Robots ``a`` and ``b`` closer than their radii from ``t_s`` on (s), at worst
    ``depth_m`` (m, the most negative separation) at ``worst_t_s``."""

    a: str
    b: str
    t_s: float
    depth_m: float
    worst_t_s: float

    def record(self) -> dict[str, object]:
        return {
            "robots": [self.a, self.b],
            "t_s": round(self.t_s, 3),
            "min_separation_m": round(self.depth_m, 4),
            "worst_t_s": round(self.worst_t_s, 3),
        }


def separations(
    t_s: FloatArray, positions: Mapping[str, FloatArray], radii: Mapping[str, float]
) -> tuple[dict[str, float], list[Collision]]:
    """Per robot its least separation from any other (m; inf alone), and every colliding
    pair; ``positions[name]`` is (len(t_s), 2), the true positions on the time base
    ``t_s``."""
    names = list(positions)
    least = dict.fromkeys(names, math.inf)
    hits: list[Collision] = []
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            d = positions[a] - positions[b]
            sep = np.hypot(d[:, 0], d[:, 1]) - (radii[a] + radii[b])
            if not len(sep):
                continue
            k = int(np.argmin(sep))
            least[a] = min(least[a], float(sep[k]))
            least[b] = min(least[b], float(sep[k]))
            if sep[k] < 0.0:
                first = int(np.argmax(sep < 0.0))
                hits.append(Collision(a, b, float(t_s[first]), float(sep[k]), float(t_s[k])))
    return least, sorted(hits, key=lambda c: c.t_s)


@dataclass(frozen=True)
class DeadlockRule:
    """The deadlock outcome's parameters: less than ``speed_mps`` × ``window_s`` from where
    it was ``window_s`` (s) ago, robots within ``link_m`` (m, separation) of each other a
    group."""

    speed_mps: float = 0.03
    window_s: float = 8.0
    link_m: float = 1.0


class DeadlockWatch:
    """Fed the true positions as the run goes (:meth:`update`), it says when a group is
    deadlocked (module docstring)."""

    def __init__(
        self, names: Sequence[str], radii: Mapping[str, float], rule: DeadlockRule
    ) -> None:
        self.names = list(names)
        self.radii = dict(radii)
        self.rule = rule
        self._t: list[float] = []
        self._x: list[FloatArray] = []

    def update(self, t_s: float, xy: FloatArray, done: Sequence[bool]) -> list[str] | None:
        """Positions ``xy`` (n × 2, in ``names`` order) at ``t_s`` and which robots are done;
        the names of a deadlocked group, or None."""
        xy = np.asarray(xy, dtype=float)
        self._t.append(t_s)
        self._x.append(xy.copy())
        w = self.rule.window_s
        if t_s - self._t[0] < w:
            return None
        while len(self._t) > 2 and self._t[1] <= t_s - w:  # keep one sample at or before
            self._t.pop(0)
            self._x.pop(0)
        moved = np.hypot(*(xy - self._x[0]).T)
        still = [bool(done[i]) or moved[i] < self.rule.speed_mps * w for i in range(len(xy))]
        return self._group(xy, still, done)

    def _group(
        self, xy: FloatArray, still: Sequence[bool], done: Sequence[bool]
    ) -> list[str] | None:
        n = len(xy)
        r = np.array([self.radii[m] for m in self.names])
        d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
        near = (d - r[:, None] - r[None, :]) < self.rule.link_m
        seen: set[int] = set()
        for s in range(n):
            if s in seen:
                continue
            comp, todo = [], [s]
            seen.add(s)
            while todo:
                i = todo.pop()
                comp.append(i)
                for j in range(n):
                    if j not in seen and near[i, j]:
                        seen.add(j)
                        todo.append(j)
            if len(comp) >= 2 and all(still[i] for i in comp) and any(not done[i] for i in comp):
                return sorted(self.names[i] for i in comp)
        return None
