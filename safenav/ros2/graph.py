"""A raw Zenoh session that joins an rmw_zenoh graph as one ROS 2 node.

:class:`RosGraph` owns a ``zenoh.Session`` (a client of ``rmw_zenohd`` at
``tcp/localhost:7447`` by default: rmw_zenohd does not forward between peers),
declares the node's ``NN`` token, and makes publishers and subscriptions that
speak :mod:`safenav.ros2.wire`: exact data keys, one liveliness token each,
the 33-byte attachment on every sample, CDR payloads. Transient-local topics
use an advanced publisher with a cache of ``depth`` samples (and publisher
detection) and an advanced subscriber that fetches late publishers' caches,
as rmw_zenoh does.

Threads: Zenoh calls back on its own threads; every decoded message is handed
to ``dispatch`` (default: called inline) — the adapter passes its bus clock's
``call_later(0, …)`` so its node logic runs on one thread. Malformed samples
are counted (``counts``), never raised.
"""

from __future__ import annotations

import json
import logging
import threading
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import zenoh
import zenoh.ext

from safenav.bus.zenoh_bus import CONNECT_TIMEOUT_S, client_wait_entries, connect_entries
from safenav.clock import wall_time_ns
from safenav.errors import ConfigError
from safenav.ros2 import wire

log = logging.getLogger(__name__)

RosCallback = Callable[[Any, wire.Attachment | None], None]
"""``callback(message, attachment)`` for every decoded sample."""
Dispatch = Callable[[Callable[[], None]], None]


def _inline(fn: Callable[[], None]) -> None:
    fn()


def open_session(
    connect: Sequence[str] = ("tcp/localhost:7447",), *, mode: str = "client"
) -> zenoh.Session:
    """A Zenoh session for the ROS side (multicast scouting off, timestamping on); a client
    waits for its router as a :class:`~safenav.bus.zenoh_bus.ZenohBus` does."""
    conf = zenoh.Config()
    entries: dict[str, Any] = {
        "mode": mode,
        "connect/endpoints": list(connect),
        "scouting/multicast/enabled": False,
        "timestamping/enabled": True,
        **connect_entries(100, 400),
        **(client_wait_entries(CONNECT_TIMEOUT_S) if mode == "client" else {}),
    }
    try:
        for key, value in entries.items():
            conf.insert_json5(key, json.dumps(value))
        return zenoh.open(conf)
    except Exception as exc:
        raise ConfigError(
            f"cannot open the ROS-side Zenoh session ({mode}): {exc}",
            field="ros_connect",
            value=list(connect),
        ) from exc


@dataclass
class RosPublisher:
    """One ROS 2 publisher; :meth:`publish` never raises on transport trouble."""

    graph: RosGraph
    topic: str
    ros_type: str
    key: str
    token_key: str
    gid: bytes
    pub: Any
    token: Any
    seq: int = 0

    def publish(self, msg: Any) -> None:
        """Serialize ``msg`` (a rosbags object) and put it with its attachment."""
        try:
            payload = wire.serialize(msg, self.ros_type, self.graph.distro)
        except Exception as exc:
            self.graph.counts["unserializable"] += 1
            log.warning("cannot serialize %s on %s: %s", self.ros_type, self.topic, exc)
            return
        self.seq += 1
        att = wire.Attachment(self.seq, wall_time_ns(), self.gid).encode()
        try:
            self.pub.put(payload, attachment=att)
            self.graph.counts[f"sent:{self.topic}"] += 1
        except Exception as exc:
            log.warning("publish on %s failed: %s", self.key, exc)

    def close(self) -> None:
        for ent in (self.token, self.pub):
            try:
                ent.undeclare()
            except Exception as exc:  # gone with the session
                log.debug("undeclare failed: %s", exc)


class RosGraph:
    """One ROS 2 node on an rmw_zenoh graph (see the module docstring)."""

    def __init__(
        self,
        session: zenoh.Session,
        node: str,
        *,
        namespace: str = "/",
        domain_id: int = 0,
        distro: str = "jazzy",
        dispatch: Dispatch | None = None,
        owns_session: bool = True,
    ) -> None:
        self.session = session
        self.node = node
        self.namespace = namespace
        self.domain_id = domain_id
        self.distro = wire.check_distro(distro)
        self.zid = str(session.zid())
        self.dispatch = dispatch if dispatch is not None else _inline
        self.counts: Counter[str] = Counter()
        self._owns = owns_session
        self._lock = threading.Lock()
        self._next_id = 1
        self._entities: list[Any] = []
        self.node_token_key = wire.node_token(domain_id, self.zid, 0, node, namespace=namespace)
        self._node_token = session.liveliness().declare_token(self.node_token_key)
        self._closed = False

    def _entity(
        self, kind: wire.EntityKind, topic: str, ros_type: str, qos: wire.Qos
    ) -> tuple[str, str]:
        with self._lock:
            eid, self._next_id = self._next_id, self._next_id + 1
        h = wire.type_hash(ros_type, self.distro)
        fq = wire.fully_qualified(topic, self.namespace)
        key = wire.topic_key(self.domain_id, fq, ros_type, h)
        tok = wire.entity_token(
            kind, self.domain_id, self.zid, 0, eid, self.node, fq, ros_type, h, qos,
            namespace=self.namespace,
        )  # fmt: skip
        return key, tok

    def publisher(
        self, topic: str, ros_type: str, qos: wire.Qos = wire.QOS_DEFAULT_10
    ) -> RosPublisher:
        """Declare a publisher (advanced with a cache when ``qos`` is transient local)."""
        key, tok = self._entity("MP", topic, ros_type, qos)
        rel = (
            zenoh.Reliability.RELIABLE
            if qos.reliability == wire.RELIABILITY_RELIABLE
            else zenoh.Reliability.BEST_EFFORT
        )
        pub: Any
        if qos.transient_local:
            pub = zenoh.ext.declare_advanced_publisher(
                self.session,
                key,
                reliability=rel,
                congestion_control=zenoh.CongestionControl.BLOCK,
                cache=zenoh.ext.CacheConfig(max_samples=max(1, qos.depth)),
                publisher_detection=True,
            )
        else:
            pub = self.session.declare_publisher(
                key, reliability=rel, congestion_control=zenoh.CongestionControl.DROP
            )
        token = self.session.liveliness().declare_token(tok)
        p = RosPublisher(self, topic, ros_type, key, tok, wire.gid_for(tok), pub, token)
        self._entities.append(p)
        return p

    def subscribe(
        self,
        topic: str,
        ros_type: str,
        callback: RosCallback,
        qos: wire.Qos = wire.QOS_DEFAULT_10,
    ) -> str:
        """Declare a subscription; returns its data key. Undecodable samples are counted."""
        key, tok = self._entity("MS", topic, ros_type, qos)
        distro = self.distro

        def on_sample(sample: zenoh.Sample) -> None:
            att_z = sample.attachment
            att = wire.Attachment.decode(att_z.to_bytes() if att_z is not None else None)
            if att is None:
                self.counts[f"no_attachment:{topic}"] += 1
            msg = wire.deserialize(sample.payload.to_bytes(), ros_type, distro)
            if msg is None:
                self.counts[f"undecodable:{topic}"] += 1
                return
            self.counts[f"received:{topic}"] += 1
            self.dispatch(lambda: callback(msg, att))

        if qos.transient_local:
            sub: Any = zenoh.ext.declare_advanced_subscriber(
                self.session,
                key,
                on_sample,
                history=zenoh.ext.HistoryConfig(
                    detect_late_publishers=True, max_samples=max(1, qos.depth)
                ),
            )
        else:
            sub = self.session.declare_subscriber(key, on_sample)
        token = self.session.liveliness().declare_token(tok)
        self._entities.extend([token, sub])
        return key

    def close(self) -> None:
        """Undeclare every entity and the node token; close an owned session. Idempotent."""
        if self._closed:
            return
        self._closed = True
        for ent in reversed(self._entities):
            try:
                ent.close() if isinstance(ent, RosPublisher) else ent.undeclare()
            except Exception as exc:
                log.debug("undeclare failed: %s", exc)
        self._entities.clear()
        try:
            self._node_token.undeclare()  # type: ignore[no-untyped-call]
        except Exception as exc:
            log.debug("node token undeclare failed: %s", exc)
        if self._owns:
            try:
                self.session.close()  # type: ignore[no-untyped-call]
            except Exception as exc:
                log.debug("session close failed: %s", exc)
