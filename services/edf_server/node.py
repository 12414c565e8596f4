"""The EDF server node: binds :class:`EdfCore` to a Bus and a Clock.

- Loads the static map once (:func:`services.static_map.load_static_map`).
- Subscribes to ``Topics.zones`` (``ZoneList``, with history) and rebuilds
  only the zone part of the field when the active set changes.
- **Start-up waits for the zones.** The first field is published only once
  the external sensor's (latched) zone list has arrived, or
  ``zone_wait_s`` after start if none did (0: at once). So a restarted
  server never publishes a map-only field, with a higher version, while a
  zone is active: the filter would swap it in and lose the zone until the
  list arrived. Without an external sensor the first field (map only) comes
  ``zone_wait_s`` late; a zone list arriving later gives a new version, as
  always. Until then the server answers no field query and publishes nothing
  (the filter keeps its last field, or stops with ``no_field``).
- Publishes the first field whole (``FieldMsg`` on ``Topics.field``) and every
  later one as its zone delta (``FieldDeltaMsg`` on ``Topics.field_delta``:
  the zone parts on the map field, which every whole field carries), both
  latched and reliable, versions strictly increasing across the two; re-sends
  the current delta (or, before the first, the whole field) every
  ``republish_period_s`` (default 1 s; the filter ignores a version it has,
  and one lacking the delta's base asks the queryable for the whole field).
- Answers queries on ``Topics.field_query`` with the current field whole, as
  an encoded ``FieldMsg`` (what a filter missing the base asks for; the
  handler may run on a transport thread: it only reads one attribute holding
  immutable bytes, encoded on the clock thread after the delta went out).
- Re-evaluates zone times (``appear_s`` / ``expire_s``, s since ``t0_s`` on
  the bus clock) at the next boundary.
- Declares its liveliness token, the site's ``Topics.site_alive("edf_server")``
  (an edge service serves every robot), once the first field is published.
"""

from __future__ import annotations

import logging

from safenav import versions
from safenav.bus import Bus
from safenav.errors import MessageError
from safenav.messages import Zone, ZoneList, decode, encode
from safenav.roster import Roster
from safenav.runtime.node import NodeBase
from safenav.topics import DEFAULT_ROBOT
from services.edf_server.config import EdfServerConfig
from services.edf_server.core import EdfCore, FieldUpdate, next_zone_change_s
from services.static_map import StaticMap, load_static_map

log = logging.getLogger(__name__)

SERVICE = Roster.edf_server.name


class EdfServerNode(NodeBase):
    """EDF server on ``bus`` for ``robot``.

    ``t0_s``: clock time (s) at which zone time 0 is; default the clock's now at
    construction. ``first_version``: version of the first (map-only) field (default
    :func:`safenav.versions.first_version` of the clock: the host's monotonic ms
    networked, so a restart starts above its predecessor whatever the wall clock did);
    ``origin``: this run's name on every field (default a new random one).
    ``static_map``: the already loaded map (default: load ``config.map``).
    """

    SERVICE = SERVICE

    def __init__(
        self,
        bus: Bus,
        config: EdfServerConfig,
        *,
        robot: str = DEFAULT_ROBOT,
        t0_s: float | None = None,
        first_version: int | None = None,
        origin: str | None = None,
        static_map: StaticMap | None = None,
    ) -> None:
        super().__init__(bus, robot=robot)
        self.config = config
        self.t0_s = self.clock.now() if t0_s is None else float(t0_s)
        self.static_map = static_map if static_map is not None else load_static_map(config.map)
        self.core = EdfCore(
            self.static_map.field,
            first_version=(
                versions.first_version(self.clock.now()) if first_version is None else first_version
            ),
            stamp_s=self.clock.now(),
            origin=versions.new_origin() if origin is None else origin,
        )
        self._zones: tuple[Zone, ...] = ()
        self._payload: bytes = encode(self.core.current.msg)  # the current field, whole
        self._base_payload = self._payload  # the whole field published first
        self._delta_payload: bytes | None = None
        self._ready = False
        #: How the first field was released: "zones" (list arrived), "timeout" or "no_wait".
        self.ready_reason: str | None = None
        self.rejected = 0
        self.published = 0

    @property
    def payload(self) -> bytes:
        """The current encoded FieldMsg (what the queryable answers)."""
        return self._payload

    @property
    def ready(self) -> bool:
        """Whether the first field was published (queries are answered from then on)."""
        return self._ready

    @property
    def version(self) -> int:
        """Version of the current field."""
        return self.core.version

    def t_s(self) -> float:
        """Zone time: seconds since ``t0_s``."""
        return self.clock.now() - self.t0_s

    def on_start(self) -> None:
        """Declare the queryable and subscription; publish the first field once the zone
        list arrived or ``zone_wait_s`` passed; then declare liveliness."""
        self.queryable(self.topics.field_query, self._on_query)
        self.subscribe(self.topics.zones, self._on_zones, history=True)
        period = self.config.republish_period_s
        if period is not None:
            self.every(period, self._republish)
        wait = self.config.zone_wait_s
        if not self._ready:
            if wait <= 0.0:
                self._become_ready("no_wait")
            else:
                log.info("edf_server: waiting up to %g s for the zone list", wait)
                self.later("zone_wait", wait, self._on_wait_timeout)

    def _on_wait_timeout(self) -> None:
        if self._closed or self._ready:
            return
        log.warning(
            "edf_server: no zone list within %g s (is the external sensor running?);"
            " publishing the map-only field",
            self.config.zone_wait_s,
        )
        self._become_ready("timeout")

    def _become_ready(self, reason: str) -> None:
        """Publish the current field (the first one) and declare liveliness."""
        if self._closed or self._ready:
            return
        self._ready = True
        self.ready_reason = reason
        self.cancel("zone_wait")
        self._base_payload = self._payload = encode(self.core.current.msg)
        self.bus.publish_latched(self.topics.field, self._base_payload)
        self.published += 1
        self._publish_delta(self.core.current)
        self.declare_alive()
        log.info(
            "edf_server up (%s): field v%d %s with zones %s, map bounds %s",
            reason,
            self.version,
            self.static_map.field.shape,
            list(self.core.current.zone_ids),
            self.static_map.bounds,
        )

    # --- callbacks ------------------------------------------------------------------

    def _on_query(self, _key: str, _payload: bytes) -> bytes | None:
        return self._payload if self._ready else None

    def _on_zones(self, _key: str, payload: bytes) -> None:
        if self._closed:
            return
        try:
            msg = decode(payload, ZoneList)
        except MessageError as exc:
            self.rejected += 1
            log.warning("rejected zone list: %s", exc)
            return
        self._zones = tuple(msg.zones)
        self._refresh()
        if not self._ready:
            self._become_ready("zones")

    def _refresh(self) -> None:
        t = self.t_s()
        update = self.core.set_zones(self._zones, t, stamp_s=self.clock.now())
        if update is None:
            pass
        elif self._ready:
            self._publish_delta(update)
            self._payload = encode(update.msg)
        else:
            self._payload = encode(update.msg)
        self._schedule_zone_timer(t)

    def _schedule_zone_timer(self, t: float) -> None:
        self.cancel("zone_change")
        nxt = next_zone_change_s(self._zones, t)
        if nxt is not None:
            self.later("zone_change", max(0.0, nxt - t) + 1e-6, self._refresh)

    def _publish_delta(self, update: FieldUpdate) -> None:
        if update.delta is None:
            return
        self._delta_payload = encode(update.delta)
        self.bus.publish_latched(self.topics.field_delta, self._delta_payload)
        self.published += 1
        log.debug(
            "published field v%d as a delta (%d bytes)", update.version, len(self._delta_payload)
        )

    def _republish(self) -> None:
        """Re-send the current field in its smallest form: the delta once there is one
        (a filter that lacks its base asks for the whole field), else the whole field."""
        if self._closed or not self._ready:
            return
        if self._delta_payload is None:
            self.bus.publish_latched(self.topics.field, self._base_payload)
        else:
            self.bus.publish_latched(self.topics.field_delta, self._delta_payload)
