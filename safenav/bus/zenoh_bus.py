"""The Bus protocol over a real Zenoh session (eclipse-zenoh 1.x).

``ZenohBus.open(ZenohBusConfig(...))`` opens one session: mode
peer | client | router, explicit listen/connect endpoints, multicast scouting
off by default, timestamping on (needed by the advanced publisher/subscriber
that back latched topics), connect retry 100 → 400 ms (docs/design.md §6: resumes
≈ 0.1 s after a router restart instead of up to 7 s).

QoS per publish: ``reliable=True`` (and every latched publish) uses
``Reliability.RELIABLE`` + ``CongestionControl.BLOCK`` — required for large
samples such as fields through a router, which DROP loses (docs/design.md §6). Other
samples use ``CongestionControl.DROP`` so a slow link never blocks a control
loop. ``publish_latched`` goes through a ``zenoh.ext`` advanced publisher
with a cache of ``latched_history`` samples and publisher detection; a
``subscribe(..., history=True)`` is an advanced subscriber that detects late
publishers and fetches their cache.

Threads: Zenoh calls back on its own threads. With ``dispatch="clock"``
(default) every sample and liveliness callback is handed to the bus's clock
(``clock.call_later(0, ...)``), so with a :class:`~safenav.clock.WallClock`
all callbacks *and* timers of a node run serially on the clock's one
scheduler thread, and ``run_node`` starts the node there too — nodes need no
locks. With ``dispatch="direct"`` callbacks run on Zenoh threads. Queryable
handlers always run on a Zenoh thread (a reply must be produced before the
callback returns) and must be thread-safe;
``query`` and ``liveliness_get`` block the caller for up to ``timeout_s``.
Every method may be called from any thread.

A client waits for its router: ``open()`` retries the connect endpoints for up to
``connect_timeout_s`` (30 s; Zenoh's own default for a client is to fail at once),
so a node started beside its router (docker-compose starts containers in order,
not when the router listens) does not die of the race. A peer connects in the
background and never waits.

Errors: a session that cannot be opened raises ConfigError naming the
endpoints; transport errors on publish are logged, never raised.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable, Sequence
from typing import Annotated, Any, Literal

import zenoh
import zenoh.ext
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from safenav.bus.base import (
    DEFAULT_QUERY_TIMEOUT_S,
    LivelinessCallback,
    QueryHandler,
    SampleCallback,
    validate_key_expr,
)
from safenav.clock import Clock, WallClock
from safenav.errors import ConfigError

log = logging.getLogger(__name__)

_ENDPOINT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")
#: How long a client's ``open()`` waits for a router at its connect endpoints (s).
CONNECT_TIMEOUT_S = 30.0


def connect_entries(retry_period_init_ms: int, retry_period_max_ms: int) -> dict[str, Any]:
    """Zenoh's connect retry entries: every ``init`` ms, doubling up to ``max`` ms."""
    return {
        "connect/retry": {
            "period_init_ms": retry_period_init_ms,
            "period_max_ms": retry_period_max_ms,
            "period_increase_factor": 2,
        }
    }


def client_wait_entries(timeout_s: float) -> dict[str, Any]:
    """A client's ``open()`` retries its connect endpoints for ``timeout_s`` (0: fail at once)."""
    return {"connect/timeout_ms": round(timeout_s * 1000.0)}


class ZenohBusConfig(BaseModel):
    """How to open a Zenoh session (frozen, validated).

    ``extra`` holds raw Zenoh config entries (``{"json/path": value}``)
    applied last, e.g. access control or TLS settings. ``connect_timeout_s``: how
    long a client's ``open()`` waits for a router (0: fail at once).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")
    mode: Literal["peer", "client", "router"] = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    timestamping: bool = True
    retry_period_init_ms: Annotated[int, Field(ge=1)] = 100
    retry_period_max_ms: Annotated[int, Field(ge=1)] = 400
    connect_timeout_s: Annotated[float, Field(ge=0.0, le=3600.0)] = CONNECT_TIMEOUT_S
    dispatch: Literal["clock", "direct"] = "clock"
    latched_history: Annotated[int, Field(ge=1, le=1000)] = 1
    extra: dict[str, Any] = Field(default_factory=dict)

    @field_validator("listen", "connect")
    @classmethod
    def _check_endpoints(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        for ep in v:
            proto, sep, addr = ep.partition("/")
            if not sep or proto not in _ENDPOINT_PROTOCOLS or not addr:
                msg = f"endpoint {ep!r} must look like tcp/127.0.0.1:7447"
                raise ValueError(msg)
        return v

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "zenoh") -> ZenohBusConfig:
        """Validate a mapping (e.g. from YAML); ConfigError names the bad field."""
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            err = exc.errors(include_url=False)[0]
            field = ".".join(str(p) for p in err["loc"]) or None
            raise ConfigError(
                err["msg"], source=source, field=field, value=err.get("input"), has_value=True
            ) from exc

    def to_zenoh(self) -> zenoh.Config:
        """The equivalent ``zenoh.Config``."""
        conf = zenoh.Config()
        entries: dict[str, Any] = {
            "mode": self.mode,
            "scouting/multicast/enabled": self.multicast_scouting,
            "timestamping/enabled": self.timestamping,
            **connect_entries(self.retry_period_init_ms, self.retry_period_max_ms),
        }
        if self.mode == "client":
            entries.update(client_wait_entries(self.connect_timeout_s))
        if self.listen:
            entries["listen/endpoints"] = list(self.listen)
        if self.connect:
            entries["connect/endpoints"] = list(self.connect)
        entries.update(self.extra)
        for key, value in entries.items():
            try:
                conf.insert_json5(key, json.dumps(value))
            except Exception as exc:
                raise ConfigError(
                    f"rejected by zenoh: {exc}", source="zenoh", field=key, value=value
                ) from exc
        return conf


class _Handle:
    """Wraps a Zenoh entity; ``close()`` undeclares it once."""

    def __init__(self, owner: ZenohBus, undeclare: Callable[[], None]) -> None:
        self._owner = owner
        self._undeclare: Callable[[], None] | None = undeclare

    def close(self) -> None:
        fn, self._undeclare = self._undeclare, None
        if fn is None:
            return
        self._owner._forget(self)
        try:
            fn()
        except Exception as exc:  # already gone with the session
            log.debug("undeclare failed: %s", exc)


class ZenohBus:
    """The Bus protocol on a Zenoh session; see the module docstring."""

    def __init__(
        self, session: zenoh.Session, config: ZenohBusConfig, clock: Clock, *, owns_clock: bool
    ) -> None:
        self.session = session
        self.config = config
        self._clock = clock
        self._owns_clock = owns_clock
        self._lock = threading.Lock()
        self._publishers: dict[tuple[str, bool], Any] = {}
        self._latched: dict[str, Any] = {}
        self._handles: list[_Handle] = []
        self._closed = False

    @classmethod
    def open(cls, config: ZenohBusConfig | None = None, *, clock: Clock | None = None) -> ZenohBus:
        """Open a session; a new WallClock (closed with the bus) unless ``clock`` is given."""
        config = config if config is not None else ZenohBusConfig()
        zconf = config.to_zenoh()
        try:
            session = zenoh.open(zconf)
        except Exception as exc:
            raise ConfigError(
                f"cannot open Zenoh session ({config.mode}): {exc}",
                source="zenoh",
                field="listen/connect",
                value={"listen": list(config.listen), "connect": list(config.connect)},
            ) from exc
        own = clock is None
        return cls(session, config, clock if clock is not None else WallClock(), owns_clock=own)

    @property
    def clock(self) -> Clock:
        """The clock callbacks are dispatched to."""
        return self._clock

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._closed

    def zid(self) -> str:
        """This session's Zenoh id."""
        return str(self.session.zid())

    # --- helpers ------------------------------------------------------------------------

    def _track(self, handle: _Handle) -> _Handle:
        with self._lock:
            self._handles.append(handle)
        return handle

    def _forget(self, handle: _Handle) -> None:
        with self._lock:
            if handle in self._handles:
                self._handles.remove(handle)

    def _dispatch(self, fn: Callable[[], None]) -> None:
        if self.config.dispatch == "clock":
            self._clock.call_later(0.0, fn)
            return
        try:
            fn()
        except Exception:
            log.exception("bus callback raised")

    def _declare_error(self, what: str, key: str, exc: Exception) -> ConfigError:
        return ConfigError(f"cannot declare {what}: {exc}", source="zenoh", field="key", value=key)

    # --- Bus protocol -------------------------------------------------------------------

    def publish(self, key: str, payload: bytes, *, reliable: bool = False) -> None:
        """Put ``payload`` on ``key`` (BLOCK + RELIABLE if ``reliable``); never raises."""
        if self._closed:
            log.debug("publish on closed ZenohBus dropped (%s)", key)
            return
        pub = self._publishers.get((key, reliable))
        try:
            if pub is None:
                validate_key_expr(key, concrete=True)
                with self._lock:
                    pub = self._publishers.get((key, reliable))
                    if pub is None:
                        pub = self.session.declare_publisher(
                            key,
                            congestion_control=zenoh.CongestionControl.BLOCK
                            if reliable
                            else zenoh.CongestionControl.DROP,
                            reliability=zenoh.Reliability.RELIABLE if reliable else None,
                        )
                        self._publishers[(key, reliable)] = pub
            pub.put(payload)
        except ConfigError:
            raise
        except Exception as exc:
            log.warning("publish on %s failed: %s", key, exc)

    def publish_latched(self, key: str, payload: bytes) -> None:
        """Reliable put through an advanced publisher whose cache serves late joiners."""
        if self._closed:
            return
        pub = self._latched.get(key)
        try:
            if pub is None:
                validate_key_expr(key, concrete=True)
                with self._lock:
                    pub = self._latched.get(key)
                    if pub is None:
                        pub = zenoh.ext.declare_advanced_publisher(
                            self.session,
                            key,
                            congestion_control=zenoh.CongestionControl.BLOCK,
                            reliability=zenoh.Reliability.RELIABLE,
                            cache=zenoh.ext.CacheConfig(max_samples=self.config.latched_history),
                            publisher_detection=True,
                        )
                        self._latched[key] = pub
            pub.put(payload)
        except ConfigError:
            raise
        except Exception as exc:
            log.warning("latched publish on %s failed: %s", key, exc)

    def subscribe(
        self, key_expr: str, callback: SampleCallback, *, history: bool = False
    ) -> _Handle:
        """Subscribe; ``history`` uses an advanced subscriber that fetches latched samples."""
        validate_key_expr(key_expr)

        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            payload = sample.payload.to_bytes()
            self._dispatch(lambda: callback(key, payload))

        sub: Any
        try:
            if history:
                sub = zenoh.ext.declare_advanced_subscriber(
                    self.session,
                    key_expr,
                    on_sample,
                    history=zenoh.ext.HistoryConfig(
                        detect_late_publishers=True, max_samples=self.config.latched_history
                    ),
                )
            else:
                sub = self.session.declare_subscriber(key_expr, on_sample)
        except Exception as exc:
            raise self._declare_error("subscriber", key_expr, exc) from exc
        return self._track(_Handle(self, sub.undeclare))

    def declare_queryable(self, key_expr: str, handler: QueryHandler) -> _Handle:
        """Answer queries on a Zenoh thread; ``handler`` must be thread-safe."""
        validate_key_expr(key_expr)
        concrete = "*" not in key_expr

        def on_query(query: zenoh.Query) -> None:
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                qkey = str(query.key_expr)
                reply = handler(qkey, payload)
                if reply is not None:
                    query.reply(key_expr if concrete else qkey, bytes(reply))
            except Exception:
                log.exception("queryable %s raised", key_expr)
            finally:
                query.drop()  # type: ignore[no-untyped-call]

        try:
            q = self.session.declare_queryable(key_expr, on_query)
        except Exception as exc:
            raise self._declare_error("queryable", key_expr, exc) from exc
        return self._track(_Handle(self, q.undeclare))

    def query(
        self, key_expr: str, payload: bytes = b"", *, timeout_s: float = DEFAULT_QUERY_TIMEOUT_S
    ) -> list[bytes]:
        """Replies of every matching queryable within ``timeout_s``; [] on failure."""
        validate_key_expr(key_expr)
        if self._closed:
            return []
        out: list[bytes] = []
        try:
            replies = self.session.get(key_expr, payload=payload or None, timeout=timeout_s)
            for reply in replies:
                ok = reply.ok
                if ok is not None:
                    out.append(ok.payload.to_bytes())
                else:
                    log.debug("query %s: error reply", key_expr)
        except Exception as exc:
            log.warning("query on %s failed: %s", key_expr, exc)
        return out

    def declare_liveliness(self, key: str) -> _Handle:
        """A liveliness token, alive until closed or until the session ends."""
        validate_key_expr(key, concrete=True)
        try:
            token = self.session.liveliness().declare_token(key)
        except Exception as exc:
            raise self._declare_error("liveliness token", key, exc) from exc
        return self._track(_Handle(self, token.undeclare))

    def liveliness_get(
        self, key_expr: str, *, timeout_s: float = DEFAULT_QUERY_TIMEOUT_S
    ) -> list[str]:
        """Sorted keys of live tokens matching ``key_expr``; [] on failure."""
        validate_key_expr(key_expr)
        if self._closed:
            return []
        keys: set[str] = set()
        try:
            for reply in self.session.liveliness().get(key_expr, timeout=timeout_s):
                ok = reply.ok
                if ok is not None:
                    keys.add(str(ok.key_expr))
        except Exception as exc:
            log.warning("liveliness get on %s failed: %s", key_expr, exc)
        return sorted(keys)

    def subscribe_liveliness(
        self, key_expr: str, callback: LivelinessCallback, *, history: bool = True
    ) -> _Handle:
        """``callback(key, alive)`` when matching tokens appear/disappear."""
        validate_key_expr(key_expr)

        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            alive = sample.kind == zenoh.SampleKind.PUT
            self._dispatch(lambda: callback(key, alive))

        try:
            sub = self.session.liveliness().declare_subscriber(key_expr, on_sample, history=history)
        except Exception as exc:
            raise self._declare_error("liveliness subscriber", key_expr, exc) from exc
        return self._track(_Handle(self, sub.undeclare))

    def close(self) -> None:
        """Undeclare everything, close the session (and an owned clock). Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            handles = list(self._handles)
            pubs = [*self._publishers.values(), *self._latched.values()]
            self._publishers.clear()
            self._latched.clear()
        for h in handles:
            h.close()
        for p in pubs:
            try:
                p.undeclare()
            except Exception as exc:
                log.debug("publisher undeclare failed: %s", exc)
        try:
            self.session.close()  # type: ignore[no-untyped-call]
        except Exception as exc:
            log.debug("session close failed: %s", exc)
        if self._owns_clock and isinstance(self._clock, WallClock):
            self._clock.close()

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_router(
    listen_endpoints: Sequence[str],
    *,
    connect: Sequence[str] = (),
    extra: dict[str, Any] | None = None,
    clock: Clock | None = None,
) -> ZenohBus:
    """Start a Zenoh router in this process (there is no zenohd binary) and return it.

    The router is a :class:`ZenohBus` in router mode; ``close()`` stops it.
    Non-blocking: the caller keeps the process alive.
    """
    try:
        config = ZenohBusConfig(
            mode="router",
            listen=tuple(listen_endpoints),
            connect=tuple(connect),
            extra=dict(extra or {}),
        )
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        raise ConfigError(
            err["msg"],
            source="router",
            field=str(err["loc"][0]),
            value=err.get("input"),
            has_value=True,
        ) from exc
    return ZenohBus.open(config, clock=clock)
