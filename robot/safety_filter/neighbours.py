"""The other robots of a fleet as the filter sees them: the last announcement of each.

A robot announces itself (:class:`safenav.messages.Announcement`): its estimate x̂ⱼ, true
within εⱼ when taken, its speed bound Vⱼ, its footprint (any kind: the filter uses the
disc about the pose that holds it), whether it cooperates (runs this filter with its
neighbours: it takes its part of every pair's constraint) and ``path_m``, the farthest it
may still travel under the command it holds. :class:`NeighbourTable` keeps the newest
announcement of every robot heard and gives the step its rows (:data:`NEIGHBOUR_COLUMNS`,
one row per neighbour, nearest first): the announced numbers with the announcement's
**age** — the pose's age when it was sent plus the time since it arrived on this
robot's clock (and, with shared clocks, at least the age its stamp says): the robot may
have moved Vⱼ × age since x̂ⱼ was true within εⱼ (docs/robust_constraint.md §10).

The rules of the node (:mod:`robot.safety_filter.node`) and of the in-process fleet
(:func:`sim.run.run_fleet`), in :meth:`NeighbourTable.missing`: a robot of the fleet that
has not been heard yet, or whose last announcement is older than the timeout, is a stop
(mode ``stale_neighbour``), as a stale pose is — safety first: what is not heard may be
anywhere. A robot heard but not listed in the fleet counts the same once heard.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from safenav.messages import NEIGHBOUR_COLUMNS, NEIGHBOUR_ROW, Announcement

__all__ = ["NEIGHBOUR_COLUMNS", "NEIGHBOUR_WIDTH", "Heard", "NeighbourTable"]

FloatArray = npt.NDArray[np.float64]

#: A neighbour's row as the step reads it (``fast.NB`` by name): the columns of
#: :data:`safenav.messages.NEIGHBOUR_COLUMNS` (one declaration: a FilterStep carries them).
NEIGHBOUR_WIDTH = NEIGHBOUR_ROW


@dataclass(frozen=True)
class Heard:
    """One robot's announcement as received: its numbers and when it arrived (``rx_s``, this
    robot's clock) and was sent (``stamp_s``, the sender's)."""

    x_m: float
    y_m: float
    epsilon_m: float
    pose_age_s: float
    v_max_mps: float
    radius_m: float
    cooperative: bool
    path_m: float
    rx_s: float
    stamp_s: float = math.nan

    @classmethod
    def of(cls, msg: Announcement, rx_s: float) -> Heard:
        """What an announcement says, received at ``rx_s``."""
        return cls(
            msg.x_m,
            msg.y_m,
            msg.epsilon_m,
            msg.pose_age_s,
            msg.v_max_mps,
            msg.footprint.bounding_radius_m(),
            msg.cooperative,
            msg.path_m,
            rx_s,
            msg.stamp_s,
        )

    def age_s(self, now_s: float, *, check_stamps: bool = False) -> float:
        """How old the announced pose is at ``now_s`` (s): its age when sent plus the time
        since it arrived; with shared clocks (``check_stamps``) at least what its stamp says."""
        age = self.pose_age_s + max(0.0, now_s - self.rx_s)
        if check_stamps and math.isfinite(self.stamp_s):
            age = max(age, self.pose_age_s + max(0.0, now_s - self.stamp_s))
        return age


class NeighbourTable:
    """The newest announcement of every other robot (see the module docstring).

    ``me``: this robot (its own announcements are ignored); ``fleet``: the robots expected
    (each is a stop until heard); ``timeout_s``: an announcement older than this is a
    stop; ``capacity``: most rows a step is given (the nearest).
    """

    def __init__(
        self,
        me: str,
        fleet: Iterable[str],
        *,
        timeout_s: float,
        capacity: int,
        check_stamps: bool = False,
    ) -> None:
        self.me = me
        self.fleet = tuple(r for r in dict.fromkeys(fleet) if r != me)
        self.timeout_s = float(timeout_s)
        self.capacity = int(capacity)
        self.check_stamps = check_stamps
        self.heard: dict[str, Heard] = {}
        #: Rows of the last :meth:`fill` (capacity × NEIGHBOUR_WIDTH), the step's input.
        self.rows = np.zeros((self.capacity, NEIGHBOUR_WIDTH))

    def hear(self, robot: str, heard: Heard) -> bool:
        """Take ``robot``'s announcement (newer replaces); True if ``robot`` is new."""
        if robot == self.me:
            return False
        new = robot not in self.heard
        self.heard[robot] = heard
        return new

    def missing(self, now_s: float) -> list[str]:
        """The robots that make this one stop: of the fleet not heard yet, or heard last more
        than ``timeout_s`` ago (by arrival), sorted."""
        late = {
            r
            for r, h in self.heard.items()
            if now_s - h.rx_s > self.timeout_s or not math.isfinite(h.rx_s)
        }
        return sorted(late | {r for r in self.fleet if r not in self.heard})

    def fill(self, now_s: float, x_m: float, y_m: float) -> int:
        """Put the rows of the nearest ``capacity`` robots heard (to the estimate
        ``(x_m, y_m)``) into :attr:`rows`, ages at ``now_s``; returns how many."""
        near = sorted(self.heard.values(), key=lambda h: math.hypot(h.x_m - x_m, h.y_m - y_m))[
            : self.capacity
        ]
        for i, h in enumerate(near):
            self.rows[i] = (
                h.x_m,
                h.y_m,
                h.epsilon_m,
                h.age_s(now_s, check_stamps=self.check_stamps),
                h.v_max_mps,
                h.radius_m,
                1.0 if h.cooperative else 0.0,
                h.path_m,
            )
        return len(near)
