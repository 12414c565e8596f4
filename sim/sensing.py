"""What the simulated robot senses beyond its pose: its lidar, fed to the filter's sources.

One :class:`Senses` per simulated robot (the in-process loop :mod:`sim.run`; the world node
publishes the same scans on the bus instead): the scenario's lidar (:mod:`sim.lidar`) scans
at its rate from the true pose, and a filter with a ``laser_scan`` source of that name
takes each scan as a local field (:class:`robot.safety_filter.sources.SourceInputs`, the
node's rules: a source older than its timeout, or never heard, is a stop). The base keeps
its yaw (``run.yaw_rad``); the estimate's yaw is off by ``run.yaw_error_rad``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from robot.safety_filter.sources import SourceInputs
from sim.lidar import Lidar
from sim.obstacles import Obstacle

if TYPE_CHECKING:
    from robot.safety_filter.core import SafetyFilterCore
    from sim.scenario import Scenario
    from sim.world import World


class Senses:
    """The lidar and the filter's sources of one simulated robot (module docstring)."""

    def __init__(
        self,
        scn: Scenario,
        world: World,
        obstacles: list[Obstacle],
        core: SafetyFilterCore,
        seed: int,
    ) -> None:
        self.lidar = (
            None if scn.lidar is None else Lidar(scn.lidar, world.obstacles, obstacles, seed)
        )
        self.core = core
        self.inputs = SourceInputs(core.config, core.plant)
        self.yaw_rad = scn.run.yaw_rad
        self.yaw_estimate_rad = scn.run.yaw_rad + scn.run.yaw_error_rad
        self._next_s = 0.0
        self.scans = 0

    def sense(self, t_s: float, x_m: float, y_m: float) -> None:
        """Scan at ``t_s`` from the true position, when one is due; the filter takes it."""
        if self.lidar is None or t_s < self._next_s - 1e-9:
            return
        self._next_s += self.lidar.period_s
        msg = self.lidar.scan(t_s, x_m, y_m, self.yaw_rad, stamp_s=t_s)
        self.scans += 1
        if self.inputs.spec(msg.source) is None:
            return  # this filter does not read the lidar (a comparison run)
        lf = self.inputs.offer(msg, t_s)
        if lf is not None:
            self.core.set_local_field(lf)

    def stale(self, t_s: float) -> bool:
        """Whether a source of the filter is silent or too old at ``t_s`` (a stop)."""
        return bool(self.inputs) and self.inputs.stale(t_s) is not None

    def ages(self, t_s: float) -> tuple[float, ...]:
        """The sources' ages at ``t_s`` (s), for the step."""
        return self.inputs.ages(t_s) if self.inputs else ()

    @property
    def period_s(self) -> float:
        return math.inf if self.lidar is None else self.lidar.period_s
