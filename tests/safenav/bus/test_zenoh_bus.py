"""Real Zenoh sessions on loopback (multicast scouting off, free ports)."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from safenav.bus import FaultSpec, FaultyBus
from safenav.bus.zenoh_bus import ZenohBus, ZenohBusConfig, run_router
from safenav.errors import ConfigError
from safenav.messages import Pose2D, decode, encode
from safenav.runtime.main import start_node

pytestmark = pytest.mark.timeout(60)


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _wait_for(cond: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


class _Recorder:
    def __init__(self) -> None:
        self.samples: list[tuple[str, bytes]] = []
        self.threads: set[str] = set()
        self._lock = threading.Lock()

    def __call__(self, key: str, payload: bytes) -> None:
        with self._lock:
            self.samples.append((key, payload))
            self.threads.add(threading.current_thread().name)

    def payloads(self) -> list[bytes]:
        with self._lock:
            return [p for _, p in self.samples]


@pytest.fixture
def open_bus() -> Iterator[Callable[[ZenohBusConfig], ZenohBus]]:
    """Open buses; every one is closed at the end, even when the test fails."""
    opened: list[ZenohBus] = []

    def opener(config: ZenohBusConfig) -> ZenohBus:
        bus = run_router(config.listen) if config.mode == "router" else ZenohBus.open(config)
        opened.append(bus)
        return bus

    try:
        yield opener
    finally:
        for bus in reversed(opened):
            bus.close()


@pytest.fixture
def peers(
    open_bus: Callable[[ZenohBusConfig], ZenohBus],
) -> tuple[ZenohBus, ZenohBus]:
    ep = _free_endpoint()
    a = open_bus(ZenohBusConfig(mode="peer", listen=(ep,)))
    b = open_bus(ZenohBusConfig(mode="peer", connect=(ep,)))
    return a, b


def _publish_until(bus: ZenohBus, key: str, payload: bytes, rec: _Recorder) -> None:
    """Publish repeatedly until the subscriber saw it (discovery takes a moment)."""

    def sent_and_seen() -> bool:
        bus.publish(key, payload)
        return payload in rec.payloads()

    assert _wait_for(sent_and_seen)


def test_pub_sub_between_peers_dispatches_on_the_clock_thread(
    peers: tuple[ZenohBus, ZenohBus],
) -> None:
    a, b = peers
    rec = _Recorder()
    b.subscribe("safenav/*/pose/**", rec)
    data = encode(Pose2D(x_m=1.0, y_m=2.0, seq=1))
    _publish_until(a, "safenav/r1/pose/estimate", data, rec)
    key, payload = rec.samples[-1]
    assert key == "safenav/r1/pose/estimate"
    assert decode(payload, Pose2D).x_m == 1.0
    assert rec.threads == {"safenav-clock"}


def test_query_and_liveliness(peers: tuple[ZenohBus, ZenohBus]) -> None:
    a, b = peers
    b.declare_queryable("safenav/r1/field/query", lambda _k, p: b"field:" + p)
    assert _wait_for(lambda: a.query("safenav/r1/field/query", b"v", timeout_s=0.5) == [b"field:v"])
    tok = b.declare_liveliness("safenav/r1/alive/edf_server")
    events: list[tuple[str, bool]] = []
    a.subscribe_liveliness("safenav/r1/alive/*", lambda k, alive: events.append((k, alive)))
    assert _wait_for(
        lambda: a.liveliness_get("safenav/r1/alive/*") == ["safenav/r1/alive/edf_server"]
    )
    tok.close()
    assert _wait_for(lambda: ("safenav/r1/alive/edf_server", False) in events)
    assert ("safenav/r1/alive/edf_server", True) in events


def test_router_with_two_clients_large_reliable_and_latched_late_joiner(
    open_bus: Callable[[ZenohBusConfig], ZenohBus],
) -> None:
    ep = _free_endpoint()
    open_bus(ZenohBusConfig(mode="router", listen=(ep,)))
    edf = open_bus(ZenohBusConfig(mode="client", connect=(ep,)))
    edf.publish_latched("safenav/r1/field", b"F" * 700_000)  # before anyone listens
    robot = open_bus(ZenohBusConfig(mode="client", connect=(ep,)))
    late = _Recorder()
    robot.subscribe("safenav/r1/field", late, history=True)
    assert _wait_for(lambda: len(late.samples) >= 1)
    assert late.payloads()[0] == b"F" * 700_000

    rec = _Recorder()
    robot.subscribe("safenav/r1/map", rec)
    _publish_until(edf, "safenav/r1/map", b"warmup", rec)
    for i in range(20):
        edf.publish("safenav/r1/map", bytes([i]) * 200_000, reliable=True)

    def big() -> list[int]:
        return [p[0] for p in rec.payloads() if len(p) == 200_000]

    assert _wait_for(lambda: len(big()) >= 20)
    assert big() == list(range(20))  # reliable + BLOCK: none lost, in order


def test_faulty_bus_wraps_a_zenoh_bus(peers: tuple[ZenohBus, ZenohBus]) -> None:
    a, b = peers
    rec = _Recorder()
    b.subscribe("safenav/r1/cmd_vel/ref", rec)
    _publish_until(a, "safenav/r1/cmd_vel/ref", b"warm", rec)
    faulty = FaultyBus(a, FaultSpec.from_cli(["safenav/r1/cmd_vel/ref:drop=1.0"]), seed=0)
    for _ in range(5):
        faulty.publish("safenav/r1/cmd_vel/ref", b"lost")
    a.publish("safenav/r1/cmd_vel/ref", b"after")
    assert _wait_for(lambda: b"after" in rec.payloads())
    assert b"lost" not in rec.payloads()
    assert faulty.stats.dropped == 5


def test_bad_config_raises_config_error() -> None:
    with pytest.raises(ConfigError, match="listen"):
        ZenohBusConfig.from_dict({"listen": ["127.0.0.1:7447"]})
    with pytest.raises(ConfigError, match="mode"):
        ZenohBusConfig.from_dict({"mode": "server"})


def test_listening_on_a_busy_port_raises_config_error(
    open_bus: Callable[[ZenohBusConfig], ZenohBus],
) -> None:
    ep = _free_endpoint()
    open_bus(ZenohBusConfig(mode="peer", listen=(ep,)))
    with pytest.raises(ConfigError, match="cannot open Zenoh session"):
        open_bus(ZenohBusConfig(mode="peer", listen=(ep,)))


def _accept_and_close(port: int, until: threading.Event) -> None:
    """What a container's published port does before its router listens (docker-proxy):
    accept each connection and close it at once."""
    with socket.socket() as srv:
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind(("127.0.0.1", port))
        srv.listen(16)
        srv.settimeout(0.05)
        while not until.is_set():
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                continue
            conn.close()


def test_a_client_opened_before_its_router_listens_waits_for_it(
    open_bus: Callable[[ZenohBusConfig], ZenohBus],
) -> None:
    """A compose container's client starts before the router in the next container listens:
    its open() retries (through a port that accepts and drops, then refuses) until the
    router is up, instead of failing at once as a Zenoh client does by default."""
    ep = _free_endpoint()
    port = int(ep.rsplit(":", 1)[1])
    router_up, proxy_done = threading.Event(), threading.Event()
    proxy = threading.Thread(target=_accept_and_close, args=(port, proxy_done))
    proxy.start()

    def router_late() -> None:
        time.sleep(1.0)
        proxy_done.set()
        proxy.join()
        time.sleep(0.3)  # a moment of "connection refused" too
        router_up.set()  # from here on a client may get in
        open_bus(ZenohBusConfig(mode="router", listen=(ep,)))

    late = threading.Thread(target=router_late)
    late.start()
    try:
        client = open_bus(ZenohBusConfig(mode="client", connect=(ep,)))
        assert router_up.is_set(), "open() returned before any router listened"
        other = open_bus(ZenohBusConfig(mode="client", connect=(ep,)))
        rec = _Recorder()
        other.subscribe("safenav/test/late", rec)
        _publish_until(client, "safenav/test/late", b"through the late router", rec)
    finally:
        proxy_done.set()
        late.join(10.0)


def test_a_client_with_no_router_fails_after_its_wait_naming_the_endpoint() -> None:
    ep = _free_endpoint()
    with pytest.raises(ConfigError, match="cannot open Zenoh session") as err:
        ZenohBus.open(ZenohBusConfig(mode="client", connect=(ep,), connect_timeout_s=0.5))
    assert ep in str(err.value)
    with pytest.raises(ConfigError, match="connect_timeout_s"):
        ZenohBusConfig.from_dict({"mode": "client", "connect_timeout_s": -1})


def test_closed_bus_drops_publishes_silently(peers: tuple[ZenohBus, ZenohBus]) -> None:
    a, _ = peers
    a.close()
    a.publish("safenav/r1/cmd_vel/ref", b"x")  # hot path: no exception
    assert a.query("safenav/r1/field/query") == []
    assert a.closed


def test_a_node_started_by_run_node_never_runs_its_start_beside_its_callbacks(
    peers: tuple[ZenohBus, ZenohBus],
) -> None:
    """The start subscribes to a topic a peer keeps publishing on, then stays in its start for
    a while: no callback may run before the start has returned (seen before the fix: the
    planner's first-pose callback planned while its start was planning)."""
    a, b = peers
    key = "safenav/r1/pose/estimate"
    stop = threading.Event()

    def publish() -> None:
        while not stop.is_set():
            a.publish(key, encode(Pose2D(x_m=1.0, y_m=2.0, seq=1)))
            time.sleep(0.02)

    class Node:
        def __init__(self) -> None:
            self.starting = False
            self.during_start: list[str] = []
            self.after_start: list[str] = []

        def on_sample(self, _key: str, _payload: bytes) -> None:
            (self.during_start if self.starting else self.after_start).append(
                threading.current_thread().name
            )

        def start(self) -> None:
            self.starting = True
            b.subscribe(key, self.on_sample, history=True)
            _wait_for(lambda: bool(self.during_start), timeout_s=3.0)  # a start's own work
            self.starting = False

        def close(self) -> None:
            pass

    publisher = threading.Thread(target=publish, daemon=True)
    publisher.start()
    try:
        node = Node()
        start_node(node, b, "clock")
        assert node.during_start == []
        assert _wait_for(lambda: bool(node.after_start))
        assert set(node.after_start) == {"safenav-clock"}
    finally:
        stop.set()
        publisher.join(2.0)
