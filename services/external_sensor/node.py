"""The external sensor node: publishes the active forbidden zones of its timeline.

On start, at every appear/expire time (a one-shot timer to the next change)
and every ``republish_period_s``, it publishes the active set as an encoded
``ZoneList`` on ``Topics.zones`` (latched, reliable); ``seq`` counts
publications. Declares its liveliness token, the site's
``Topics.site_alive("external_sensor")``, after the first.
"""

from __future__ import annotations

import logging
import math

from safenav.bus import Bus
from safenav.messages import encode
from safenav.roster import Roster
from safenav.runtime.node import NodeBase
from safenav.topics import DEFAULT_ROBOT
from services.external_sensor.config import ExternalSensorConfig
from services.external_sensor.core import SensorCore, zone_list

log = logging.getLogger(__name__)

SERVICE = Roster.external_sensor.name
#: Timers fire this much after a change time so that ``t ≥ appear_s`` holds despite rounding.
_EPS_S = 1e-6


class ExternalSensorNode(NodeBase):
    """External sensor on ``bus`` for ``robot``; ``t0_s`` is time 0 on the bus clock
    (default: the clock's now at construction; +inf: the run's start, from the launcher's
    RunStart — no zone is active before it)."""

    SERVICE = SERVICE

    def __init__(
        self,
        bus: Bus,
        config: ExternalSensorConfig,
        *,
        robot: str = DEFAULT_ROBOT,
        t0_s: float | None = None,
    ) -> None:
        super().__init__(bus, robot=robot)
        self.config = config
        self.t0_s = self.clock.now() if t0_s is None else float(t0_s)
        self.core = SensorCore(config.zones)
        self.seq = 0

    def t_s(self) -> float:
        """Seconds since ``t0_s``."""
        return self.clock.now() - self.t0_s

    def on_start(self) -> None:
        """Publish the current set, arm the timers, declare liveliness."""
        if math.isinf(self.t0_s):
            self.on_run_start(self._started_at)
        self._tick()
        self.every(self.config.republish_period_s, self._publish)
        self.declare_alive()

    def _started_at(self, t0_s: float) -> None:
        self.t0_s = t0_s
        self._tick()

    def _tick(self) -> None:
        if self._closed:
            return
        t = self.t_s()
        if not math.isfinite(t):  # the run has not started: nothing is active yet
            self._publish()
            return
        if self.core.update(t):
            log.info("t=%.3f s: active zones %s", t, [z.zone_id for z in self.core.active])
            self._publish()
        nxt = self.core.next_change_s(t)
        if nxt is not None:
            self.later("zone_change", max(0.0, nxt - t) + _EPS_S, self._tick)

    def _publish(self) -> None:
        if self._closed:
            return
        self.seq += 1
        msg = zone_list(self.core.active, seq=self.seq, stamp_s=self.clock.now())
        self.bus.publish_latched(self.topics.zones, encode(msg))
