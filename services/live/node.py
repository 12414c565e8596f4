"""The live view node: the bus → :class:`~safenav.ros2.channels.Scene` → a Foxglove server.

Threads and bounds (nothing here can hold back the bus or the stack):

- The bus callback (:meth:`LiveNode._on_sample`; on Zenoh's own thread, the
  process's bus dispatching directly) only puts the sample in the
  :class:`~services.live.core.Handoff` (newest per key, bounded) and returns.
- One worker thread decodes, converts (:class:`Scene`: only the channels someone
  subscribes to, at most ``max_hz`` a channel, the latched ones, and each channel
  once, to advertise it) and logs to the SDK.
- The SDK's server (Rust, its own threads) keeps at most ``backlog`` messages
  per client and drops the oldest data message of a client that does not keep
  up; a slow client loses frames, the others and the stack do not notice.

Latched channels (map, field, zones, path: their source topic is latched) keep
their last message; a client subscribing to one gets it at once (the SDK server
does not latch), and every :data:`LATCHED_REFRESH_S` again while someone
subscribes (a slow client may have lost it to the backlog's drops). A robot
first heard on a wildcard subscription gets history subscriptions of its latched
topics, so a view attached late (``safenav view``) still shows the path, the
field and the zones.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from typing import Any, ClassVar

import foxglove
from foxglove.websocket import ChannelView, Client, ServerListener

from safenav.bus import Bus
from safenav.errors import ConfigError, MessageError
from safenav.messages import decode
from safenav.ros2 import channels
from safenav.ros2.channels import Out, Scene, serialize
from safenav.runtime.node import NodeBase
from safenav.topics import ALL, DEFAULT_ROBOT, DEFAULT_SITE, PREFIX, Topics
from services.live.config import LiveConfig
from services.live.core import Handoff, Sample

log = logging.getLogger(__name__)

SERVICE = "live"
#: The worker's wait for a sample before it looks at its stop flag again, s.
_POLL_S = 0.2
#: Latched channels' last messages are sent again this often while subscribed, s.
LATCHED_REFRESH_S = 5.0


class _Listener(ServerListener):
    """Calls the node back when a client subscribes (the SDK's listener protocol)."""

    def __init__(self, node: LiveNode) -> None:
        self.node = node

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.node.on_subscribe(client.id, channel.topic)


class LiveNode(NodeBase):
    """Serves the channels of the bus's samples on a Foxglove WebSocket server.

    ``counts``: ``samples`` taken from the hand-off, ``undecodable``, ``logged``
    messages, latched ones ``resent`` to a new subscriber and ``refreshed``; the
    hand-off's own counts (``replaced``, ``refused``) are in ``handoff.counts``, the
    conversion failures in ``scene.failed``. :attr:`port` is the port listened on.
    """

    SERVICE: ClassVar[str] = SERVICE

    def __init__(self, bus: Bus, config: LiveConfig, *, robot: str = DEFAULT_ROBOT) -> None:
        super().__init__(bus, robot=robot)
        self.config = config
        self.scene = Scene()
        self.handoff = Handoff(config.max_keys)
        self.counts: Counter[str] = Counter()
        self.context = foxglove.Context()
        self.server: Any = None
        self._channels: dict[str, foxglove.Channel] = {}
        self._latched: dict[str, bytes] = {}
        self._sent: dict[str, float] = {}  # when each channel last logged (monotonic s)
        self._history: set[str] = set()
        self._robots: set[str] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._work, name="live-worker", daemon=True)

    @property
    def port(self) -> int:
        """The port the server listens on (0 before start)."""
        return int(self.server.port) if self.server is not None else 0

    # --- lifecycle --------------------------------------------------------------------

    def on_start(self) -> None:
        cfg = self.config
        try:
            self.server = foxglove.start_server(
                name="safenav",
                host=cfg.host,
                port=cfg.port,
                context=self.context,
                server_listener=_Listener(self),
                message_backlog_size=cfg.backlog,
            )
        except Exception as exc:  # the SDK's error (address in use, bad host): the user's to fix
            raise ConfigError(
                f"cannot serve on {cfg.host}:{cfg.port}: {exc}",
                field="--live",
                value=f"{cfg.host}:{cfg.port}",
            ) from None
        self._worker.start()
        site = Topics(site=DEFAULT_SITE)
        if cfg.robots:
            for r in cfg.robots:
                self.subscribe(site.of_robot(r).all, self._on_sample)
                self._watch(r)
            self.subscribe(site.site_all, self._on_sample)
        else:  # every robot: each one's latched topics once it is heard (_discover)
            self.subscribe(ALL, self._on_sample)
        self._watch_site()
        log.info(
            "live view on ws://%s:%d (backlog %d per client)", cfg.host, self.port, cfg.backlog
        )

    def close(self) -> None:
        """Stop the worker first (it may declare subscriptions), then the node and server."""
        self._stop.set()
        self.handoff.close()
        if self._worker.is_alive() and threading.current_thread() is not self._worker:
            self._worker.join(5.0)
        super().close()

    def on_close(self) -> None:
        if self.server is not None:
            self.server.stop()
        log.info(
            "live view stopped: %s; hand-off %s; not converted %s",
            dict(self.counts),
            dict(self.handoff.counts),
            self.scene.failed,
        )

    # --- the bus side: never waits ------------------------------------------------------

    def _on_sample(self, key: str, payload: bytes) -> None:
        if key in self._history:
            return  # a latched topic: its own history subscription brings it
        self.handoff.put(key, payload, self.clock_ns())

    def _on_latched(self, key: str, payload: bytes) -> None:
        self.handoff.put(key, payload, self.clock_ns())

    @staticmethod
    def clock_ns() -> int:
        """Arrival time of a sample: wall clock, ns since the epoch (Foxglove's log time)."""
        return time.time_ns()

    def _watch(self, robot: str) -> None:
        """History subscriptions of ``robot``'s latched topics (once per robot)."""
        with self._lock:
            if robot in self._robots or self.closed:
                return
            self._robots.add(robot)
        t = Topics(robot)
        for decl in Topics.declared():
            if decl.latched and decl.scope == "robot":
                self._latch(getattr(t, decl.name))

    def _watch_site(self) -> None:
        t = Topics()
        for decl in Topics.declared():
            if decl.latched and decl.scope == "site":
                self._latch(getattr(t, decl.name))

    def _latch(self, key: str) -> None:
        self._history.add(key)
        self.subscribe(key, self._on_latched, history=True)

    def _discover(self, key: str) -> None:
        parts = key.split("/")
        if len(parts) > 2 and parts[0] == PREFIX and parts[1] != DEFAULT_SITE:
            robot = parts[1]
            if robot not in self._robots and Topics.topic_of(key) is not None:
                self._watch(robot)

    # --- the worker ---------------------------------------------------------------------

    def _work(self) -> None:
        refresh_at = time.monotonic() + LATCHED_REFRESH_S
        while not self._stop.is_set():
            if time.monotonic() >= refresh_at:
                refresh_at = time.monotonic() + LATCHED_REFRESH_S
                self._refresh()
            sample = self.handoff.get(_POLL_S)
            if sample is None:
                continue
            try:
                self._serve(sample)
            except Exception:  # one bad sample must not end the view
                log.exception("live view: cannot serve a sample on %s", sample.key)

    def _refresh(self) -> None:
        """Send every latched channel's last message again to its subscribers."""
        with self._lock:
            latched = [(self._channels[t], data) for t, data in self._latched.items()]
        for ch, data in latched:
            if ch.has_sinks():
                ch.log(data, log_time=self.clock_ns())
                self.counts["refreshed"] += 1

    def _serve(self, sample: Sample) -> None:
        self.counts["samples"] += 1
        try:
            msg = decode(sample.payload)
        except MessageError:
            self.counts["undecodable"] += 1
            return
        if not self.config.robots:
            self._discover(sample.key)
        for out in self.scene.convert(sample.key, msg, self._wanted):
            self._log(out, sample.t_ns)

    def _wanted(self, topic: str) -> bool:
        """A channel is built while it has no channel yet (to advertise it), or when it has a
        subscriber and its last message is at least 1/max_hz old."""
        ch = self._channels.get(topic)
        if ch is None:
            return True
        if not ch.has_sinks():
            return False
        hz = self.config.max_hz
        return hz <= 0.0 or time.monotonic() - self._sent.get(topic, -math.inf) >= 1.0 / hz

    def _channel(self, out: Out) -> foxglove.Channel:
        ch = self._channels.get(out.topic)
        if ch is None:
            schema = foxglove.Schema(
                name=out.ros_type,
                encoding=channels.SCHEMA_ENCODING,
                data=channels.schema(out.ros_type),
            )
            ch = foxglove.Channel(
                out.topic,
                schema=schema,
                message_encoding=channels.MESSAGE_ENCODING,
                context=self.context,
            )
            self._channels[out.topic] = ch
        return ch

    def _log(self, out: Out, t_ns: int) -> None:
        ch = self._channel(out)
        if not (out.latched or ch.has_sinks()):
            return  # nobody looks: no serialization
        data = serialize(out.obj, out.ros_type)
        if out.latched:
            with self._lock:
                self._latched[out.topic] = data
        ch.log(data, log_time=t_ns)
        self._sent[out.topic] = time.monotonic()
        self.counts["logged"] += 1

    def on_subscribe(self, client_id: int, topic: str) -> None:
        """A client subscribed to ``topic``: give it the channel's last message if latched."""
        with self._lock:
            data = self._latched.get(topic)
            ch = self._channels.get(topic)
        if data is not None and ch is not None:
            ch.log(data, log_time=self.clock_ns())
            self.counts["resent"] += 1
            log.debug("client %d subscribed to %s: latched message re-sent", client_id, topic)
