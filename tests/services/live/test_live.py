"""The live view: bounded hand-off, and a real Foxglove SDK server read by our own client.

The node runs on the in-memory bus (a feeder thread publishes a robot's traffic
and advances the simulated clock); the server is the SDK's, on a free loopback
port; the client (:mod:`services.live.client`) speaks the WebSocket protocol
itself: it subscribes to every advertised channel by id and decodes each message
from the advertised schema alone.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest
from shapely.geometry import Polygon

from safenav.bus.memory import MemoryBus, MemoryNetwork
from safenav.errors import ConfigError
from safenav.field import DistanceField
from safenav.messages import (
    FieldDeltaMsg,
    FieldMsg,
    FilterMode,
    FilterStatus,
    MapMsg,
    Message,
    Path,
    Pose2D,
    TruePose,
    VelocityCommand,
    Zone,
    ZoneList,
    encode,
)
from safenav.procs import free_port
from safenav.ros2 import channels
from safenav.topics import Topics
from services.live import client
from services.live.config import LiveConfig, parse_address
from services.live.core import Handoff
from services.live.node import LiveNode

T = Topics("r1")
SPILL = [(4.0, 2.0), (5.0, 2.0), (5.0, 3.0), (4.0, 3.0)]


# --- the hand-off -----------------------------------------------------------------------


def test_the_handoff_keeps_the_newest_sample_per_key_in_arrival_order() -> None:
    h = Handoff(max_keys=2)
    h.put("a", b"1", 1)
    h.put("b", b"1", 2)
    h.put("a", b"2", 3)  # replaces a's waiting sample, keeps a's place
    h.put("c", b"1", 4)  # a third key while two wait: refused
    assert h.waiting() == 2
    first, second = h.get(0.0), h.get(0.0)
    assert first is not None
    assert second is not None
    assert (first.key, first.payload, second.key) == ("a", b"2", "b")
    assert h.get(0.0) is None
    assert dict(h.counts) == {"put": 3, "replaced": 1, "refused": 1}
    h.close()
    h.put("a", b"3", 5)
    assert h.get(0.0) is None


def test_the_handoff_wakes_a_waiting_worker_and_closes() -> None:
    h = Handoff(max_keys=4)
    got: list[object] = []
    t = threading.Thread(target=lambda: got.append(h.get(10.0)), daemon=True)
    t.start()
    h.put("k", b"x", 1)
    t.join(5.0)
    assert got
    assert got[0] is not None
    t2 = threading.Thread(target=lambda: got.append(h.get(10.0)), daemon=True)
    t2.start()
    h.close()
    t2.join(5.0)
    assert got[-1] is None
    assert not t2.is_alive()


def test_addresses_and_config_are_checked() -> None:
    assert parse_address("127.0.0.1:8765") == ("127.0.0.1", 8765)
    assert parse_address("[::1]:9000") == ("::1", 9000)
    for bad in ("8765", "host:", "host:0", "host:70000", ":80", "host:port"):
        with pytest.raises(ConfigError, match="--live"):
            parse_address(bad)
    with pytest.raises(ConfigError, match="backlog"):
        LiveConfig.from_dict({"backlog": 1})
    with pytest.raises(ConfigError, match="robots"):
        LiveConfig.from_dict({"robots": ["a/b"]})


# --- the node and a real server -----------------------------------------------------------


def _room() -> DistanceField:
    g = np.zeros((120, 200), dtype=bool)
    g[:2, :] = g[-2:, :] = True
    g[:, :2] = g[:, -2:] = True
    return DistanceField.from_occupancy(g, resolution=0.05, origin=(0.0, 0.0))


@dataclass
class Live:
    """A live node on a memory network, its server's URL and a feeder of traffic."""

    net: MemoryNetwork
    bus: MemoryBus
    node: LiveNode
    url: str
    lock: threading.Lock

    def publish(self, key: str, msg: Message, *, latched: bool = False) -> None:
        with self.lock:
            if latched:
                self.bus.publish_latched(key, encode(msg))
            else:
                self.bus.publish(key, encode(msg))
            self.net.clock.advance(0.001)

    def latched_world(self) -> None:
        """The site's field (base, then a zone delta), its zones and the robot's path."""
        base = _room()
        zoned = base.with_zone_parts([base.zone_part("spill", Polygon(SPILL))])
        self.publish(T.field, FieldMsg.from_data(1, base.to_bytes()), latched=True)
        delta = FieldDeltaMsg.from_data(2, 1, base.checksum, zoned.zone_delta_bytes())
        self.publish(T.field_delta, delta, latched=True)
        self.publish(T.zones, ZoneList(zones=[Zone(zone_id="spill", polygon=SPILL)]), latched=True)
        self.publish(T.path, Path(poses=[(1.0, 1.0), (3.0, 1.0), (8.0, 4.0)]), latched=True)

    def robot_step(self, k: int) -> None:
        """One period of a robot: status, estimate, truth, u_ref, u_safe."""
        cfg = {"epsilon_m": 0.25, "gamma_m": 0.29}
        self.publish(T.filter_status, FilterStatus(mode=FilterMode.FILTERING, h_m=0.5, config=cfg))
        x = 1.0 + 0.01 * k
        self.publish(T.pose_estimate, Pose2D(x_m=x, y_m=1.0, seq=k + 1))
        self.publish(T.pose_true, TruePose(x_m=x + 0.05, y_m=1.0, seq=k + 1))
        self.publish(T.cmd_ref, VelocityCommand(vx_mps=0.4, vy_mps=0.0, seq=k + 1))
        self.publish(T.cmd_safe, VelocityCommand(vx_mps=0.3, vy_mps=0.05, seq=k + 1))


@contextlib.contextmanager
def live_node(backlog: int = 256, max_hz: float = 0.0) -> Iterator[Live]:
    net = MemoryNetwork()
    bus = net.bus("live")
    port = free_port()
    cfg = LiveConfig(port=port, backlog=backlog, max_hz=max_hz, robots=("r1",))
    node = LiveNode(bus, cfg)
    node.start()
    try:
        yield Live(net, net.bus("stack"), node, f"ws://127.0.0.1:{node.port}", threading.Lock())
    finally:
        node.close()


@contextlib.contextmanager
def feeding(live: Live, period_s: float = 0.01) -> Iterator[None]:
    stop = threading.Event()

    def run() -> None:
        k = 0
        while not stop.wait(period_s):
            live.robot_step(k)
            k += 1

    t = threading.Thread(target=run, daemon=True)
    t.start()
    try:
        yield
    finally:
        stop.set()
        t.join(5.0)


def _wait(pred: object, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():  # type: ignore[operator]
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


#: Every channel a robot's traffic and the site's latched world feed (see channels' views).
EXPECTED = {
    f"/{T.pose_estimate}": "geometry_msgs/msg/PoseWithCovarianceStamped",
    f"/{T.pose_estimate}/epsilon": channels.MARKER,
    f"/{T.pose_estimate}/footprint": channels.MARKER,
    f"/{T.pose_true}": "geometry_msgs/msg/PoseStamped",
    f"/{T.pose_true}/footprint": channels.MARKER,
    f"/{T.cmd_ref}": "geometry_msgs/msg/TwistStamped",
    f"/{T.cmd_ref}/arrow": channels.MARKER,
    f"/{T.cmd_safe}": "geometry_msgs/msg/TwistStamped",
    f"/{T.cmd_safe}/arrow": channels.MARKER,
    f"/{T.filter_status}": "diagnostic_msgs/msg/DiagnosticArray",
    f"/{T.filter_status}/state": channels.FILTER_STATE,
    f"/{T.filter_status}/config": channels.STRING,
    f"/{T.path}": "nav_msgs/msg/Path",
    f"/{T.zones}": "geometry_msgs/msg/PolygonStamped",
    f"/{T.zones}/markers": channels.MARKER_ARRAY,
    f"/{T.field}/grid": channels.GRID,
    channels.MAP_TOPIC: channels.GRID,
}


def _each_decoded(n: int, topics: Iterable[str]) -> Callable[[client.Report], bool]:
    """Whether every one of ``topics`` has delivered at least ``n`` decodable messages (the
    watch stops then; a loaded machine takes longer, never fewer)."""
    want = set(topics)

    def done(rep: client.Report) -> bool:
        got = rep.by_topic()
        return want <= set(got) and all(got[t][1].decoded >= n for t in want)

    return done


def test_every_advertised_channel_delivers_decodable_messages_of_its_schema() -> None:
    with live_node() as live, feeding(live, period_s=0.02):  # a robot's rates: 50 Hz
        live.latched_world()
        rep = client.watch(live.url, 60.0, until=_each_decoded(2, EXPECTED))
    assert rep.subprotocol == "foxglove.sdk.v1"
    assert rep.server_info.get("op") == "serverInfo"
    got = rep.by_topic()
    assert {t: ch.schema_name for t, (ch, _) in got.items()} == EXPECTED
    for topic, (ch, rec) in got.items():
        assert (ch.encoding, ch.schema_encoding) == ("cdr", "ros2msg"), topic
        assert rec.count > 0, topic
        assert rec.errors == [], topic
        assert rec.decoded == rec.count, topic
    grid = got[f"/{T.field}/grid"][1].last  # the field in use: the zone delta applied
    cells = np.asarray(grid.data).reshape(grid.info.height, grid.info.width)
    assert cells[50, 90] == 100  # (4.5, 2.5): inside the spill
    state = got[f"/{T.filter_status}/state"][1].last
    assert (state.mode, state.h_m, state.epsilon_m) == ("filtering", 0.5, 0.25)
    arrow = got[f"/{T.cmd_safe}/arrow"][1].last
    assert arrow.points[1].y - arrow.points[0].y == pytest.approx(0.05)


def test_a_fast_channel_is_thinned_to_max_hz_and_a_latched_one_is_not() -> None:
    reports: list[client.Report] = []
    fast = (f"/{T.pose_true}", f"/{T.pose_estimate}/epsilon", f"/{T.cmd_safe}/arrow")
    with live_node(max_hz=10.0) as live, feeding(live, period_s=0.01):  # a robot at 100 Hz
        # until each fast channel gave 20 (≥ 2 s of a 10 Hz cap) and the last path version
        done = _each_decoded(20, fast)

        def last_path(r: client.Report) -> bool:
            rec = r.by_topic().get(f"/{T.path}")
            return (
                rec is not None
                and rec[1].last is not None
                and (rec[1].last.poses[-1].pose.position.y == 9.0)
            )

        watcher = threading.Thread(
            target=lambda: reports.append(
                client.watch(live.url, 60.0, until=lambda r: done(r) and last_path(r))
            ),
            daemon=True,
        )
        watcher.start()
        time.sleep(1.0)
        for k in range(10):  # 10 path versions in 0.5 s, latched: every one is served
            live.publish(T.path, Path(poses=[(0.0, 0.0), (1.0, float(k))]), latched=True)
            time.sleep(0.05)
        watcher.join(70.0)
    got = reports[0].by_topic()
    for topic in fast:
        rec = got[topic][1]
        span = (rec.log_times_ns[-1] - rec.log_times_ns[0]) * 1e-9  # when the server logged
        # at most 10 a second of the 100 fed, whatever the load (a frame each 0.1 s: one
        # more than the span allows, at either end)
        assert rec.count >= 20, (topic, rec.count)
        assert rec.count <= 10.0 * span + 2, (topic, rec.count, span)
    # the latched path, published at 20 Hz, is not held to the cap: its last version came
    # (with an idle worker every one; a lagging worker may hand only the newest over — the
    # thinning's own exemption is tests/safenav/ros2/test_channels.py's)
    path = got[f"/{T.path}"][1]
    assert path.last.poses[-1].pose.position.y == 9.0


def test_a_client_joining_later_gets_the_latched_channels_at_once() -> None:
    with live_node() as live:
        live.latched_world()
        _wait(lambda: live.node.counts["logged"] >= 6)  # grid, base, grid, zones ×2, path
        rep = client.watch(live.url, 1.5)  # no new traffic while it watches
    got = rep.by_topic()
    for topic in (f"/{T.field}/grid", channels.MAP_TOPIC, f"/{T.zones}/markers", f"/{T.path}"):
        assert got[topic][1].decoded >= 1, topic
    assert live.node.counts["resent"] >= 4


def test_a_stalled_client_loses_frames_while_a_reading_client_gets_them() -> None:
    """A client that stops reading costs nobody anything: the server keeps at most its
    backlog for it and drops the oldest, while a client that reads gets every frame.

    A 1000 × 1000 map (1 MB a message) is published 10 times a second, each stamped with
    its number; the stalled client stops reading for 3 s (≈ 30 MB, more than the socket
    buffers between it and the server hold), then reads again."""
    cells = bytes(1000 * 1000)
    topic = "/" + T.map
    stalled: list[client.Report] = []
    with live_node(backlog=8) as live:
        stop = threading.Event()

        def maps() -> None:
            k = 0
            while not stop.wait(0.1):
                msg = MapMsg(width=1000, height=1000, resolution_m=0.05, data=cells, stamp_s=k)
                live.publish(T.map, msg, latched=True)
                k += 1

        feeder = threading.Thread(target=maps, daemon=True)
        feeder.start()
        slow = threading.Thread(
            target=lambda: stalled.append(client.watch(live.url, 2.0, stall_s=3.0, topics=[topic])),
            daemon=True,
        )
        slow.start()
        time.sleep(0.3)
        # the reader stops at ≈ 3.8 s; the stalled client reads again from ≈ 4 s to 5 s
        reader = client.watch(live.url, 3.5, topics=[topic])
        slow.join(30.0)
        stop.set()
        feeder.join(5.0)
    assert stalled

    def versions(rep: client.Report) -> list[int]:
        """The maps' numbers a client received (their stamps)."""
        (rec,) = rep.received.values()
        assert rec.errors == []
        assert rec.decoded == rec.count
        return sorted({t // 1_000_000_000 for t in rec.stamps_ns})

    def largest_gap(v: list[int]) -> int:
        return int(np.diff(np.asarray(v)).max())

    read_v, slow_v = versions(reader), versions(stalled[0])
    assert len(read_v) > 20  # ≈ 10 a second for 3.5 s (a lagging worker merges a few)
    assert max(slow_v) > max(read_v)  # it read again after its stall: the newest maps
    # the reader's versions follow one another (the worker may merge a few when it lags);
    # the stalled client's skip the ones dropped for it while it did not read
    assert largest_gap(slow_v) >= largest_gap(read_v) + 10


def test_a_bad_address_exits_2_naming_it(capsys: pytest.CaptureFixture[str]) -> None:
    from services.live.__main__ import main

    assert main(["--live", "localhost", "--connect", "tcp/127.0.0.1:9"]) == 2
    assert "--live" in capsys.readouterr().err


def test_a_port_in_use_is_a_config_error_naming_it() -> None:
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        node = LiveNode(MemoryNetwork().bus("live"), LiveConfig(port=port))
        with pytest.raises(ConfigError, match=f"cannot serve on 127.0.0.1:{port}"):
            node.start()
        node.close()
