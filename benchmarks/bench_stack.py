"""Benchmark of the networked stack across processes, through one Zenoh router.

Every measured path crosses real OS processes on loopback: this process (the
benchmark) ↔ ``python -m safenav.router`` ↔ a child process. Times are
``time.monotonic()``, which on Linux is one clock for every process of the
host, so one-way times from a child's stamp to this process are meaningful.

1. **u_ref → u_safe latency.** The benchmark publishes a Pose2D x̂ and a
   VelocityCommand u_ref (unique ``vx`` per sample, free space so u_safe =
   u_ref) to a real ``python -m robot.safety_filter`` process and times the
   first VelocityCommand on ``cmd_safe`` that carries that ``vx``, for filter
   rates 10 and 100 Hz (samples at random phases of the filter's period). The
   filter filters on arrival, so no timer wait is in it; the filter's command
   stamp splits it into *to publish* (delivery + decode + filter) and
   *publish → rx* (the return leg). Reference: raw Zenoh round trip of a
   message of the same size through the same router, via an echo process
   (raw zenoh subscriber that re-puts every sample). Ratio = cost of
   decode + filter + encode. Goal: p99 ≤ 2 ms and ≤ 3 × the raw round trip's
   p99, at any filter rate.
2. **field delivery.** A child process publishes a FieldMsg (latched,
   reliable, BLOCK: exactly as the EDF server does) for a 20 m and a 100 m
   square map at 5 cm cells (structured building and 5 % random occupancy);
   the benchmark subscribes with history (as the filter does) and reports
   delivery (put → callback), decode (``decode(FieldMsg)``: checksum and
   validation) and build (``DistanceField.from_bytes``) separately, and their
   total. Reference: raw Zenoh (reliable, BLOCK) delivery of a bytes payload
   of the same size through the same router.
4. **u_ref → u_safe with the live view** (``safenav up --live``): the same
   latency (filter at 100 Hz) without the live view; with the live view process
   (``python -m services.live``, a client of the same router watching this robot)
   and no client; with a Foxglove WebSocket client process reading and decoding
   every channel (``python -m services.live.client``); with a client that
   subscribed to everything and stopped reading (a stalled client); and, for the
   design not taken, with the live view as a thread of the measuring process (as
   it would be in the launcher) and a reading client. Reference: a bare Zenoh
   subscriber process of the same keys (one more subscriber, no work). Cases
   interleaved in ``--live-rounds`` rounds; ratio = case / no live view; CPU of
   each process from ``/proc`` (the bare subscriber's in the live column).
3. **filter rate (the heartbeat).** Arrivals of ``cmd_safe`` over ``--rate-s``
   seconds at the configured rate (100 Hz and 10 Hz) when only poses arrive
   (50 Hz, no new reference: every command comes from the heartbeat, which
   publishes one period after the last command): achieved rate, per-second
   counts, and the jitter ``|Δt − T|`` of inter-arrival times (receiver) and
   of the filter's own stamps (sender). Reference: a bare raw-Zenoh periodic publisher process at
   the same rate (absolute deadlines, ``time.sleep``).

Usage::

    python -m benchmarks.bench_stack --out bench_stack.json [--quick] [--live-only]

The same module is the helper child processes (``--role echo|periodic|field-pub``).
All processes are owned by one :class:`safenav.procs.ProcessGroup` and stopped
at the end, also on error.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import queue
import random
import shutil
import signal
import socket
import struct
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from benchmarks.bench_field import _grid
from benchmarks.bench_fleet import read_proc
from safenav.bus import ZenohBus, ZenohBusConfig
from safenav.field import DistanceField
from safenav.io import atomic_write_json
from safenav.messages import (
    FieldMsg,
    FilterMode,
    FilterStatus,
    Pose2D,
    VelocityCommand,
    decode,
    encode,
)
from safenav.procs import ProcessGroup, free_port
from safenav.topics import Topics

RES_M = 0.05
ROBOT = "bench"
ECHO_ROBOT = "bench-echo"
PERIODIC_ROBOT = "bench-periodic"
#: Goal of the u_ref → u_safe latency: p99 at most this (ms) and this multiple of the raw RTT p99.
GOAL_P99_MS = 2.0
GOAL_RATIO = 3.0
_SEQ = struct.Struct("<qd")  # seq, sender monotonic time (s): head of raw payloads
#: Field samples sent first and not counted (the first ones through a new route are slow).
WARMUP = 3
_REPO = Path(__file__).resolve().parents[1]


# --- small helpers ----------------------------------------------------------------------


def _pct(xs: list[float], q: float, scale: float = 1e3) -> float | None:
    """Percentile ``q`` of ``xs`` times ``scale`` (default s → ms); None when empty."""
    if not xs:
        return None
    return float(np.percentile(np.asarray(xs), q)) * scale


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b <= 0.0 else a / b


def _stop_event() -> threading.Event:
    """An event set by SIGTERM/SIGINT (children stop cleanly when the group stops them)."""
    ev = threading.Event()

    def on_signal(_signum: int, _frame: FrameType | None) -> None:
        ev.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return ev


def _raw_session(endpoint: str) -> Any:
    """A plain zenoh client session with the stack's transport settings (no safenav layer)."""
    import zenoh

    return zenoh.open(ZenohBusConfig(mode="client", connect=(endpoint,)).to_zenoh())


def _raw_payload(seq: int, size: int, t_s: float) -> bytes:
    head = _SEQ.pack(seq, t_s)
    return head + bytes(max(0, size - len(head)))


def _port_open(port: int, host: str = "127.0.0.1") -> bool:
    """True when something accepts TCP connections on ``host:port``."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.settimeout(0.2)
        return sock.connect_ex((host, port)) == 0


def _wait_until(pred: Callable[[], bool], timeout_s: float, step_s: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step_s)
    return pred()


# --- child roles ------------------------------------------------------------------------


def _role_echo(args: argparse.Namespace) -> int:
    """Re-put every sample of ``pose_estimate`` on ``cmd_safe`` (echo robot namespace)."""
    import zenoh

    stop = _stop_event()
    t = Topics(ECHO_ROBOT)
    s = _raw_session(args.connect)
    pub = s.declare_publisher(t.cmd_safe, congestion_control=zenoh.CongestionControl.DROP)

    def on_sample(sample: Any) -> None:
        pub.put(sample.payload.to_bytes())

    sub = s.declare_subscriber(t.pose_estimate, on_sample)
    while not stop.wait(0.2):
        pass
    sub.undeclare()
    pub.undeclare()
    s.close()
    return 0


def _role_sub(args: argparse.Namespace) -> int:
    """Subscribe to every key of the benchmark's robot and its site, and do nothing with the
    samples (what one more subscriber costs the router and the stack, without a live view)."""
    stop = _stop_event()
    t = Topics(ROBOT)
    s = _raw_session(args.connect)
    subs = [s.declare_subscriber(k, lambda _sample: None) for k in (t.all, t.site_all)]
    while not stop.wait(0.2):
        pass
    for sub in subs:
        sub.undeclare()
    s.close()
    return 0


def _role_periodic(args: argparse.Namespace) -> int:
    """Put a ``--size``-byte payload on ``cmd_safe`` every 1/``--rate`` s (absolute deadlines)."""
    import zenoh

    stop = _stop_event()
    t = Topics(PERIODIC_ROBOT)
    s = _raw_session(args.connect)
    pub = s.declare_publisher(t.cmd_safe, congestion_control=zenoh.CongestionControl.DROP)
    period = 1.0 / float(args.rate)
    t0 = time.monotonic() + period
    k = 0
    while not stop.is_set():
        deadline = t0 + k * period
        now = time.monotonic()
        if deadline > now:
            time.sleep(deadline - now)
        elif now - deadline > period:  # fell behind: skip missed ticks, like WallClock
            k = int((now - t0) / period) + 1
            continue
        pub.put(_raw_payload(k, int(args.size), time.monotonic()))
        k += 1
    pub.undeclare()
    s.close()
    return 0


def _case_topics(robot: str) -> Topics:
    """A field case's keys: a site of its own (the field key is the site's, so cases on one
    site would hear each other's latched fields)."""
    return Topics(robot, site=f"{robot}-site")


def _role_field_pub(args: argparse.Namespace) -> int:
    """Publish the planned field cases; write every sample's put time to ``--result``."""
    import zenoh

    plan = json.loads(Path(args.plan).read_text(encoding="utf-8"))
    raw = args.impl == "raw"
    time.sleep(float(plan["settle_s"]))
    out: dict[str, list[list[float]]] = {}
    if raw:
        s = _raw_session(args.connect)
    else:
        bus = ZenohBus.open(ZenohBusConfig(mode="client", connect=(args.connect,)))
    for case in plan["cases"]:
        key = _case_topics(case["robot"]).field
        data = Path(case["file"]).read_bytes()
        size = int(case["size"])
        rows: list[list[float]] = []
        if raw:
            pub = s.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
            )
            time.sleep(0.3)
        for k in range(int(case["count"])):
            t_enc = time.monotonic()
            if raw:
                payload = _raw_payload(k, size, t_enc)
                t_put = time.monotonic()
                pub.put(payload)
            else:
                msg = FieldMsg.from_data(k + 1, data, seq=k, stamp_s=t_enc)
                payload = encode(msg)
                t_put = time.monotonic()
                bus.publish_latched(key, payload)
            rows.append([float(k), t_enc, t_put, time.monotonic()])
            time.sleep(float(case["gap_s"]))
        if raw:
            pub.undeclare()
        out[case["robot"]] = rows
    time.sleep(0.5)
    if raw:
        s.close()
    else:
        bus.close()
    atomic_write_json(args.result, out)
    return 0


# --- the benchmark process ---------------------------------------------------------------


class _Stack:
    """This process's bus (client, callbacks on Zenoh threads) and a raw session."""

    def __init__(self, endpoint: str) -> None:
        self.endpoint = endpoint
        self.bus = ZenohBus.open(
            ZenohBusConfig(mode="client", connect=(endpoint,), dispatch="direct")
        )
        self.raw = self.bus.session  # the same zenoh session, used without the safenav layer
        self.seq = 0
        self._lock = threading.Lock()

    def next_seq(self) -> int:
        with self._lock:
            self.seq += 1
            return self.seq

    def close(self) -> None:
        self.bus.close()


def _room(size_m: float) -> np.ndarray:
    """An empty square room with 10 cm walls (the filter's field for latency and rate)."""
    n = round(size_m / RES_M)
    g = np.zeros((n, n), dtype=bool)
    g[:2, :] = g[-2:, :] = True
    g[:, :2] = g[:, -2:] = True
    return g


class _Feeder:
    """Publishes x̂ at the room centre and (``refs``) a constant u_ref at ``rate_hz`` in a thread."""

    def __init__(self, st: _Stack, rate_hz: float, *, centre_m: float, refs: bool = True) -> None:
        self.st = st
        self.period = 1.0 / rate_hz
        self.centre = centre_m
        self.refs = refs
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="feeder", daemon=True)

    def __enter__(self) -> _Feeder:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)

    def _run(self) -> None:
        t = Topics(ROBOT)
        while not self._stop.wait(self.period):
            s = self.st.next_seq()
            now = time.monotonic()
            self.st.bus.publish(
                t.pose_estimate,
                encode(Pose2D(x_m=self.centre, y_m=self.centre, seq=s, stamp_s=now)),
            )
            if not self.refs:
                continue
            self.st.bus.publish(
                t.cmd_ref,
                encode(VelocityCommand(vx_mps=0.1, vy_mps=0.0, source="bench", seq=s, stamp_s=now)),
            )


def _start_filter(
    group: ProcessGroup,
    st: _Stack,
    rate_hz: float,
    centre_m: float,
    name: str,
    *,
    extra: Sequence[str] = (),
) -> dict[str, Any]:
    """Start a filter process (``extra``: more of its flags), wait for its token and for
    mode ``filtering``."""
    t = Topics(ROBOT)
    group.start(
        name,
        "robot.safety_filter",
        [
            "--mode",
            "client",
            "--connect",
            st.endpoint,
            "--robot",
            ROBOT,
            "--rate",
            f"{rate_hz:g}",
            "--log-level",
            "WARNING",
            *extra,
        ],
    )
    t_start = time.monotonic()
    alive = _wait_until(lambda: bool(st.bus.liveliness_get(t.alive("safety_filter"))), 30.0, 0.1)
    t_alive = time.monotonic()
    last: list[FilterStatus] = []

    def on_status(_key: str, payload: bytes) -> None:
        last.append(decode(payload, FilterStatus))

    sub = st.bus.subscribe(t.filter_status, on_status)
    with _Feeder(st, 50.0, centre_m=centre_m):
        ok = _wait_until(lambda: bool(last) and last[-1].mode is FilterMode.FILTERING, 15.0)
    sub.close()
    if not (alive and ok):
        mode = last[-1].mode.value if last else None
        msg = f"{name} not filtering (alive {alive}, mode {mode}); see {group.log_dir}/{name}.log"
        raise RuntimeError(msg)
    return {
        "start_to_alive_s": t_alive - t_start,
        "alive_to_filtering_s": time.monotonic() - t_alive,
    }


def _latency_filter(st: _Stack, n: int, period_s: float, centre_m: float) -> dict[str, list[float]]:
    """Pose + u_ref → first u_safe carrying that u_ref; raw, to-publish and publish→rx (s)."""
    t = Topics(ROBOT)
    expect = [float("nan")]
    got: list[tuple[float, float]] = []
    ev = threading.Event()

    def on_cmd(_key: str, payload: bytes) -> None:
        t_rx = time.monotonic()
        if ev.is_set():
            return
        try:
            cmd = decode(payload, VelocityCommand)
        except Exception:
            return
        if abs(cmd.vx_mps - expect[0]) < 1e-7:
            got.append((t_rx, cmd.stamp_s))
            ev.set()

    sub = st.bus.subscribe(t.cmd_safe, on_cmd)
    raw: list[float] = []
    to_tick: list[float] = []
    back: list[float] = []
    missed = 0
    rng = random.Random(0)
    for i in range(n):
        vx = 0.2 + 1e-4 * (i % 2000)
        s = st.next_seq()
        pose = encode(Pose2D(x_m=centre_m, y_m=centre_m, seq=s, stamp_s=time.monotonic()))
        ref = encode(VelocityCommand(vx_mps=vx, vy_mps=0.0, source="bench", seq=s, stamp_s=0.0))
        got.clear()
        expect[0] = vx
        ev.clear()
        t0 = time.monotonic()
        st.bus.publish(t.pose_estimate, pose)
        st.bus.publish(t.cmd_ref, ref)
        if ev.wait(max(0.5, 5 * period_s)) and got:
            t_rx, stamp = got[0]
            raw.append(t_rx - t0)
            to_tick.append(stamp - t0)
            back.append(t_rx - stamp)
        else:
            missed += 1
        time.sleep(rng.uniform(0.0, period_s))  # next sample at a random timer phase
    ev.set()
    sub.close()
    return {"raw": raw, "to_tick": to_tick, "tick_to_rx": back, "missed": [float(missed)]}


def _latency_echo(st: _Stack, n: int, size: int, period_s: float) -> dict[str, list[float]]:
    """Raw zenoh round trip of a ``size``-byte payload through the router and the echo child."""
    t = Topics(ECHO_ROBOT)
    want = [-1]
    got: list[float] = []
    ev = threading.Event()

    def on_sample(sample: Any) -> None:
        t_rx = time.monotonic()
        seq, _ = _SEQ.unpack_from(sample.payload.to_bytes(), 0)
        if seq == want[0] and not ev.is_set():
            got.append(t_rx)
            ev.set()

    sub = st.raw.declare_subscriber(t.cmd_safe, on_sample)
    pub = st.raw.declare_publisher(t.pose_estimate)
    # warm-up until the echo answers
    for k in range(200):
        want[0] = -1 - k
        ev.clear()
        pub.put(_raw_payload(-1 - k, size, 0.0))
        if ev.wait(0.05):
            break
    rtt: list[float] = []
    missed = 0
    rng = random.Random(1)
    for i in range(n):
        payload = _raw_payload(i, size, 0.0)
        got.clear()
        want[0] = i
        ev.clear()
        t0 = time.monotonic()
        pub.put(payload)
        if ev.wait(0.5) and got:
            rtt.append(got[0] - t0)
        else:
            missed += 1
        time.sleep(rng.uniform(0.0, period_s))
    sub.undeclare()  # type: ignore[no-untyped-call]
    pub.undeclare()  # type: ignore[no-untyped-call]
    return {"raw": rtt, "missed": [float(missed)]}


def _rate_stats(rx: list[float], stamps: list[float], rate_hz: float) -> dict[str, Any]:
    period = 1.0 / rate_hz
    n = len(rx)
    out: dict[str, Any] = {"configured_hz": rate_hz, "samples": n}
    if n < 3:
        return {**out, "achieved_hz": None}
    span = rx[-1] - rx[0]
    dt = np.diff(np.asarray(rx))
    ds = np.diff(np.asarray(stamps))
    per_s = np.bincount(((np.asarray(rx) - rx[0]) // 1.0).astype(int))[:-1]  # whole seconds
    jit_rx = np.abs(dt - period).tolist()
    jit_tx = np.abs(ds - period).tolist()
    return {
        **out,
        "achieved_hz": (n - 1) / span if span > 0 else None,
        "per_second_min": int(per_s.min()) if per_s.size else None,
        "per_second_max": int(per_s.max()) if per_s.size else None,
        "interarrival_p50_ms": _pct(dt.tolist(), 50),
        "interarrival_p99_ms": _pct(dt.tolist(), 99),
        "interarrival_max_ms": float(dt.max()) * 1e3,
        "jitter_rx_p50_ms": _pct(jit_rx, 50),
        "jitter_rx_p99_ms": _pct(jit_rx, 99),
        "jitter_tx_p50_ms": _pct(jit_tx, 50),
        "jitter_tx_p99_ms": _pct(jit_tx, 99),
        "gaps_over_1_5T": int(np.sum(dt > 1.5 * period)),
    }


def _rate_filter(st: _Stack, rate_hz: float, dur_s: float, centre_m: float) -> dict[str, Any]:
    t = Topics(ROBOT)
    rx: list[float] = []
    stamps: list[float] = []
    rec = threading.Event()

    def on_cmd(_key: str, payload: bytes) -> None:
        t_rx = time.monotonic()
        if rec.is_set():
            rx.append(t_rx)
            stamps.append(decode(payload, VelocityCommand).stamp_s)

    sub = st.bus.subscribe(t.cmd_safe, on_cmd)
    with _Feeder(st, 50.0, centre_m=centre_m, refs=False):
        time.sleep(0.5)
        rec.set()
        time.sleep(dur_s)
        rec.clear()
    sub.close()
    return _rate_stats(rx, stamps, rate_hz)


def _rate_periodic(
    group: ProcessGroup, st: _Stack, rate_hz: float, dur_s: float, *, size: int, centre_m: float
) -> dict[str, Any]:
    t = Topics(PERIODIC_ROBOT)
    rx: list[float] = []
    stamps: list[float] = []
    rec = threading.Event()
    first = threading.Event()

    def on_sample(sample: Any) -> None:
        t_rx = time.monotonic()
        first.set()
        if rec.is_set():
            _, t_tx = _SEQ.unpack_from(sample.payload.to_bytes(), 0)
            rx.append(t_rx)
            stamps.append(t_tx)

    sub = st.raw.declare_subscriber(t.cmd_safe, on_sample)
    name = f"periodic{rate_hz:g}"
    group.start(
        name,
        "benchmarks.bench_stack",
        [
            "--role",
            "periodic",
            "--connect",
            st.endpoint,
            "--rate",
            f"{rate_hz:g}",
            "--size",
            str(size),
        ],
    )
    with _Feeder(st, 50.0, centre_m=centre_m):  # same load on this process as for the filter
        first.wait(30.0)
        time.sleep(0.5)
        rec.set()
        time.sleep(dur_s)
        rec.clear()
    group.stop_one(name)
    sub.undeclare()  # type: ignore[no-untyped-call]
    return _rate_stats(rx, stamps, rate_hz)


class _FieldSink:
    """Subscribes to one case's field key; the callback stamps, a worker decodes and builds."""

    def __init__(self, st: _Stack, robot: str, *, raw: bool) -> None:
        self.rows: dict[int, dict[str, float]] = {}
        self._q: queue.Queue[tuple[float, bytes] | None] = queue.Queue()
        self._raw = raw
        key = _case_topics(robot).field
        self._worker = threading.Thread(target=self._work, name=f"sink-{robot}", daemon=True)
        self._worker.start()
        if raw:
            self._sub: Any = st.raw.declare_subscriber(key, self._on_raw)
        else:
            self._sub = st.bus.subscribe(key, self._on_msg, history=True)

    def _on_raw(self, sample: Any) -> None:
        t_rx = time.monotonic()
        self._q.put((t_rx, sample.payload.to_bytes()))

    def _on_msg(self, _key: str, payload: bytes) -> None:
        self._q.put((time.monotonic(), payload))

    def _work(self) -> None:
        while (item := self._q.get()) is not None:
            t_rx, payload = item
            t_w = time.monotonic()
            if self._raw:
                seq, _ = _SEQ.unpack_from(payload, 0)
                row = {"rx": t_rx, "worker": t_w, "decoded": t_w, "built": t_w}
            else:
                msg = decode(payload, FieldMsg)
                t_dec = time.monotonic()
                DistanceField.from_bytes(msg.data)
                t_built = time.monotonic()
                seq = msg.seq
                row = {"rx": t_rx, "worker": t_w, "decoded": t_dec, "built": t_built}
            self.rows.setdefault(int(seq), row)  # history may deliver a sample twice

    def close(self) -> None:
        if self._raw:
            self._sub.undeclare()
        else:
            self._sub.close()
        self._q.put(None)
        self._worker.join(30.0)


def _field_cases(tmp: Path, quick: bool) -> list[dict[str, Any]]:
    """Encode each map's field once; the gap between sends is 3× the local build time."""
    cases = []
    for size_m in (20.0, 100.0):
        for kind in ("structured", "random"):
            g = _grid(size_m, kind)
            data = DistanceField.from_occupancy(g, resolution=RES_M, origin=(0.0, 0.0)).to_bytes()
            t0 = time.perf_counter()
            DistanceField.from_bytes(data)
            build_s = time.perf_counter() - t0
            robot = f"bench-field-{size_m:g}-{kind}"
            f = tmp / f"{robot}.bin"
            f.write_bytes(data)
            size = len(encode(FieldMsg.from_data(1, data)))
            small = size_m < 50
            count = (8 if quick else 25) if small else (3 if quick else 8)
            cases.append(
                {
                    "robot": robot,
                    "label": f"{size_m:g} m {kind} {g.shape[0]}x{g.shape[1]}",
                    "file": str(f),
                    "size": size,
                    "field_bytes": len(data),
                    "count": count + WARMUP,  # the first WARMUP are not counted
                    "gap_s": max(0.05, 3.0 * build_s + 0.02),
                    "local_build_ms": build_s * 1e3,
                }
            )
    return cases


def _field_delivery(
    group: ProcessGroup, st: _Stack, cases: list[dict[str, Any]], impl: str, tmp: Path
) -> dict[str, dict[str, list[float]]]:
    raw = impl == "raw"
    plan_cases = [
        {**c, "gap_s": 0.05 if raw else c["gap_s"]} for c in cases
    ]  # raw has no build: no need to wait for one
    plan = tmp / f"plan-{impl}.json"
    result = tmp / f"result-{impl}.json"
    plan.write_text(json.dumps({"settle_s": 1.0, "cases": plan_cases}), encoding="utf-8")
    sinks = {c["robot"]: _FieldSink(st, c["robot"], raw=raw) for c in cases}
    name = f"field-pub-{impl}"
    child = group.start(
        name,
        "benchmarks.bench_stack",
        [
            "--role",
            "field-pub",
            "--impl",
            impl,
            "--connect",
            st.endpoint,
            "--plan",
            str(plan),
            "--result",
            str(result),
        ],
    )
    budget = 60.0 + sum(c["count"] * (c["gap_s"] + 1.0) for c in plan_cases)
    child.proc.wait(timeout=budget)
    group.stop_one(name)
    out: dict[str, dict[str, list[float]]] = {}
    puts = json.loads(result.read_text(encoding="utf-8"))
    for c in cases:
        sink = sinks[c["robot"]]
        sink.close()
        d: dict[str, list[float]] = {
            k: [] for k in ("delivery", "decode", "build", "total", "queue", "encode")
        }
        lost = 0
        for seq_f, t_enc, t_put, _t_ret in puts[c["robot"]][WARMUP:]:
            row = sink.rows.get(int(seq_f))
            if row is None:
                lost += 1
                continue
            d["encode"].append(t_put - t_enc)
            d["delivery"].append(row["rx"] - t_put)
            d["queue"].append(row["worker"] - row["rx"])
            d["decode"].append(row["decoded"] - row["worker"])
            d["build"].append(row["built"] - row["decoded"])
            d["total"].append(row["built"] - t_put)
        d["lost"] = [float(lost)]
        out[c["robot"]] = d
    return out


#: The live-view cases of part 4, in the order measured in each round.
LIVE_CASES = {
    "none": "no live view",
    "bare": "reference: a bare Zenoh subscriber process of the same keys",
    "process": "live view process, no client",
    "client": "live view process + a client reading every channel",
    "stalled": "live view process + a stalled client (subscribed, not reading)",
    "thread": "live view as a thread of the measuring process + a reading client",
}
#: The processes whose CPU each live-view case reports.
_CPU_OF = ("filter", "router", "live", "client", "bench")
#: Time for a client process to start, connect and subscribe before a case is measured, s.
_CLIENT_SETTLE_S = 3.0


def _live_argv(endpoint: str, port: int) -> list[str]:
    return [
        "--mode", "client", "--connect", endpoint, "--live", f"127.0.0.1:{port}",
        "--watch", ROBOT, "--log-level", "WARNING",
    ]  # fmt: skip


def _client(group: ProcessGroup, name: str, url: str, *, stall: bool = False) -> None:
    """A Foxglove client process (ours) on ``url``: reading every channel, or stalled."""
    from services.live import client

    client.connect_when_up(url, 60.0)
    args = [url, "--seconds", "1", "--stall", "100000"] if stall else [url, "--seconds", "100000"]
    group.start(name, "services.live.client", args)
    time.sleep(_CLIENT_SETTLE_S)


def _live_latency(
    group: ProcessGroup, st: _Stack, n: int, centre_m: float, rounds: int
) -> dict[str, dict[str, list[float]]]:
    """Part 4: u_ref → u_safe (the filter at 100 Hz runs) per :data:`LIVE_CASES`, in rounds."""
    from services.live import client
    from services.live.config import LiveConfig
    from services.live.node import LiveNode

    out: dict[str, dict[str, list[float]]] = {
        k: {"raw": [], "missed": [0.0], "wall_s": [0.0]} | {f"cpu_{w}": [0.0] for w in _CPU_OF}
        for k in LIVE_CASES
    }

    def pids() -> dict[str, int]:
        names = {"filter": "filter100", "router": "router"}
        names |= {"live": "live", "client": "client", "stalled": "stalled", "client-t": "client-t"}
        names |= {"bare": "bare"}
        got = {"bench": os.getpid()}
        for who, name in names.items():
            with contextlib.suppress(KeyError):
                got[who] = group.get(name).proc.pid
        return got

    def measure(case: str) -> None:
        who = pids()
        before = {w: read_proc(pid) for w, pid in who.items()}
        t0 = time.monotonic()
        lat = _latency_filter(st, n, 0.01, centre_m)
        out[case]["wall_s"][0] += time.monotonic() - t0
        for w, pid in who.items():
            a, b = before[w], read_proc(pid)
            if a is not None and b is not None:
                key = {"stalled": "client", "client-t": "client", "bare": "live"}.get(w, w)
                out[case][f"cpu_{key}"][0] += b.cpu_s - a.cpu_s
        out[case]["raw"] += lat["raw"]
        out[case]["missed"][0] += lat["missed"][0]

    for r in range(rounds):
        print(f"stack: live view, round {r + 1}/{rounds} ...", flush=True)
        measure("none")
        group.start("bare", "benchmarks.bench_stack", ["--role", "sub", "--connect", st.endpoint])
        time.sleep(_CLIENT_SETTLE_S)
        measure("bare")
        group.stop_one("bare")
        port = free_port()
        url = f"ws://127.0.0.1:{port}"
        group.start("live", "services.live", _live_argv(st.endpoint, port))
        client.connect_when_up(url, 60.0)
        time.sleep(_CLIENT_SETTLE_S)  # its subscriptions up, the field converted
        measure("process")
        _client(group, "client", url)
        measure("client")
        group.stop_one("client")
        _client(group, "stalled", url, stall=True)
        measure("stalled")
        group.stop_one("stalled")
        group.stop_one("live")
        port = free_port()
        node = LiveNode(st.bus, LiveConfig(port=port, robots=(ROBOT,)))
        node.start()
        try:
            _client(group, "client-t", f"ws://127.0.0.1:{port}")
            measure("thread")
            group.stop_one("client-t")
        finally:
            node.close()
    return out


def _live_rows(live: dict[str, dict[str, list[float]]]) -> list[dict[str, Any]]:
    b50, b99 = _pct(live["none"]["raw"], 50), _pct(live["none"]["raw"], 99)
    rows = []
    for key, label in LIVE_CASES.items():
        xs = live[key]["raw"]
        o50, o99 = _pct(xs, 50), _pct(xs, 99)
        wall = live[key]["wall_s"][0]
        cpu = {
            f"cpu_{w}_pct": 100.0 * live[key][f"cpu_{w}"][0] / wall if wall > 0 else None
            for w in _CPU_OF
        }
        rows.append(
            {
                "case": label,
                "key": key,
                "p50_ms": o50,
                "p99_ms": o99,
                "ratio_p50": _ratio(o50, b50),
                "ratio_p99": _ratio(o99, b99),
                "samples": len(xs),
                "missed": int(live[key]["missed"][0]),
                **cpu,
            }
        )
    return rows


def _print_live(rows: list[dict[str, Any]]) -> None:
    cpu_head = " ".join(f"{w:>7}" for w in _CPU_OF)
    print(
        f"\n{'u_ref → u_safe with the live view (ms), filter 100 Hz':<68} {'p50':>7} {'p99':>7}"
        f" {'ratio50':>8} {'ratio99':>8} {'n':>5} {'miss':>4}  CPU % of a core: {cpu_head}"
    )
    for row in rows:
        cpu = " ".join(_fmt(row[f"cpu_{w}_pct"], 7, 1) for w in _CPU_OF)
        print(
            f"{row['case']:<68} {_fmt(row['p50_ms'], 7)} {_fmt(row['p99_ms'], 7)}"
            f" {_fmt(row['ratio_p50'], 8)} {_fmt(row['ratio_p99'], 8)}"
            f" {row['samples']:>5d} {row['missed']:>4d}                   {cpu}"
        )
    print(
        "ratio = case / no live view, same filter process, cases interleaved in rounds; CPU from"
        " /proc over the measurement (bench: this process, which publishes u_ref and hears u_safe)"
    )


def _header(quick: bool, wall_s: float, load_start: tuple[float, float, float]) -> dict[str, Any]:
    return {
        "benchmark": "stack",
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "loadavg_1_5_15_start": list(load_start),
        "loadavg_1_5_15_end": list(os.getloadavg()),
        "quick": quick,
        "wall_s": wall_s,
    }


def _live_only(
    args: argparse.Namespace,
    live: dict[str, dict[str, list[float]]],
    t_all: float,
    load_start: tuple[float, float, float],
    tmp: Path,
) -> int:
    """``--live-only``: part 4's table and JSON."""
    rows = _live_rows(live)
    _print_live(rows)
    wall = time.monotonic() - t_all
    print(f"({wall:.0f} s, load average {load_start[0]:.1f} → {os.getloadavg()[0]:.1f})")
    atomic_write_json(args.out, {**_header(bool(args.quick), wall, load_start), "live": rows})
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


def _summ(xs: list[float]) -> dict[str, float | None]:
    return {"p50_ms": _pct(xs, 50), "p99_ms": _pct(xs, 99), "n": float(len(xs))}


def _fmt(v: float | None, w: int = 9, nd: int = 2) -> str:
    return f"{v:>{w}.{nd}f}" if v is not None else f"{'—':>{w}}"


def _bench(args: argparse.Namespace) -> int:
    quick = bool(args.quick)
    n_lat = 80 if quick else 300
    n_lat10 = n_lat
    dur = 3.0 if quick else float(args.rate_s)
    room_m = 20.0
    centre = room_m / 2.0
    t_all = time.monotonic()
    load_start = os.getloadavg()
    tmp = Path(tempfile.mkdtemp(prefix="bench_stack."))
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = {"PYTHONPATH": os.pathsep.join(filter(None, [str(_REPO), os.environ.get("PYTHONPATH")]))}
    results: dict[str, Any] = {}
    with ProcessGroup(log_dir=tmp / "logs", env=env) as group:
        group.start("router", "safenav.router", ["--listen", endpoint, "--log-level", "WARNING"])
        if not _wait_until(lambda: _port_open(port), 30.0, 0.05):
            msg = f"router did not listen on {endpoint}; see {group.log_dir}/router.log"
            raise RuntimeError(msg)
        st = _Stack(endpoint)
        try:
            # the filter's field: an empty 20 m room, latched and queryable (like the EDF server)
            t = Topics(ROBOT)
            fdata = DistanceField.from_occupancy(
                _room(room_m), resolution=RES_M, origin=(0.0, 0.0)
            ).to_bytes()
            fpayload = encode(FieldMsg.from_data(1, fdata, stamp_s=time.monotonic()))
            st.bus.publish_latched(t.field, fpayload)
            qh = st.bus.declare_queryable(t.field_query, lambda _k, _p: fpayload)
            pose_size = len(encode(Pose2D(x_m=centre, y_m=centre, seq=10**6, stamp_s=1e5)))
            cmd_size = len(
                encode(
                    VelocityCommand(
                        vx_mps=0.1234, vy_mps=0.0, source="safety_filter", seq=10**6, stamp_s=1e5
                    )
                )
            )
            group.start("echo", "benchmarks.bench_stack", ["--role", "echo", "--connect", endpoint])

            print("stack: filter at 100 Hz ...", flush=True)
            startup = {"100": _start_filter(group, st, 100.0, centre, "filter100")}
            if args.live_only:
                live = _live_latency(group, st, n_lat, centre, int(args.live_rounds))
                return _live_only(args, live, t_all, load_start, tmp)
            lat100 = _latency_filter(st, n_lat, 0.01, centre)
            echo100 = _latency_echo(st, n_lat, pose_size, 0.01)
            rate100 = _rate_filter(st, 100.0, dur, centre)
            live = _live_latency(group, st, n_lat, centre, int(args.live_rounds))
            group.stop_one("filter100")
            ref_rate100 = _rate_periodic(group, st, 100.0, dur, size=cmd_size, centre_m=centre)

            print("stack: filter at 10 Hz ...", flush=True)
            startup["10"] = _start_filter(group, st, 10.0, centre, "filter10")
            lat10 = _latency_filter(st, n_lat10, 0.1, centre)
            echo10 = _latency_echo(st, n_lat10, pose_size, 0.1)
            rate10 = _rate_filter(st, 10.0, dur, centre)
            group.stop_one("filter10")
            ref_rate10 = _rate_periodic(group, st, 10.0, dur, size=cmd_size, centre_m=centre)
            group.stop_one("echo")
            qh.close()

            print("stack: field delivery ...", flush=True)
            cases = _field_cases(tmp, quick)
            f_ours = _field_delivery(group, st, cases, "safenav", tmp)
            f_ref = _field_delivery(group, st, cases, "raw", tmp)
        finally:
            st.close()

    # --- tables --------------------------------------------------------------------------
    lat_rows: list[dict[str, Any]] = []
    for hz, lat, echo in ((100.0, lat100, echo100), (10.0, lat10, echo10)):
        o50, o99 = _pct(lat["raw"], 50), _pct(lat["raw"], 99)
        r50, r99 = _pct(echo["raw"], 50), _pct(echo["raw"], 99)
        lat_rows.append(
            {
                "case": f"u_ref→u_safe, filter {hz:g} Hz (T = {1e3 / hz:g} ms)",
                "rate_hz": hz,
                "timer_period_ms": 1e3 / hz,
                "ours_p50_ms": o50,
                "ours_p99_ms": o99,
                "to_tick_p50_ms": _pct(lat["to_tick"], 50),
                "to_tick_p99_ms": _pct(lat["to_tick"], 99),
                "tick_to_rx_p50_ms": _pct(lat["tick_to_rx"], 50),
                "tick_to_rx_p99_ms": _pct(lat["tick_to_rx"], 99),
                "ref_p50_ms": r50,
                "ref_p99_ms": r99,
                "ratio_p50": _ratio(o50, r50),
                "ratio_p99": _ratio(o99, r99),
                "goal": "p99 <= 2 ms and <= 3 x raw round trip p99",
                "goal_met": o99 is not None
                and r99 is not None
                and o99 <= GOAL_P99_MS
                and o99 <= GOAL_RATIO * r99,
                "samples": len(lat["raw"]),
                "missed": int(lat["missed"][0]),
                "ref_missed": int(echo["missed"][0]),
                "message_bytes": pose_size,
            }
        )
    field_rows = []
    for c in cases:
        o, r = f_ours[c["robot"]], f_ref[c["robot"]]
        row: dict[str, Any] = {
            "case": f"field {c['label']}",
            "message_bytes": c["size"],
            "field_bytes": c["field_bytes"],
            "samples": len(o["total"]),
            "lost": int(o["lost"][0]),
            "ref_lost": int(r["lost"][0]),
        }
        for part in ("delivery", "decode", "build", "total", "queue", "encode"):
            row[f"{part}_p50_ms"] = _pct(o[part], 50)
            row[f"{part}_p99_ms"] = _pct(o[part], 99)
        row["ref_p50_ms"] = _pct(r["delivery"], 50)
        row["ref_p99_ms"] = _pct(r["delivery"], 99)
        row["ratio_delivery_p50"] = _ratio(row["delivery_p50_ms"], row["ref_p50_ms"])
        row["ratio_total_p50"] = _ratio(row["total_p50_ms"], row["ref_p50_ms"])
        field_rows.append(row)
    rate_rows: list[dict[str, Any]] = []
    for ours, ref in ((rate100, ref_rate100), (rate10, ref_rate10)):
        rate_rows.append(
            {
                "case": f"rate {ours['configured_hz']:g} Hz",
                "ours": ours,
                "ref": ref,
                "ratio_achieved": _ratio(ours.get("achieved_hz"), ref.get("achieved_hz")),
                "ratio_jitter_p99": _ratio(
                    ours.get("jitter_rx_p99_ms"), ref.get("jitter_rx_p99_ms")
                ),
            }
        )

    print(
        f"\n{'u_ref → u_safe latency (ms)':<40} {'ours p50':>9} {'ours p99':>9} {'ref p50':>9}"
        f" {'ref p99':>9} {'ratio50':>8} {'ratio99':>8}  goal p99 <= {GOAL_P99_MS:g} ms"
        f" and <= {GOAL_RATIO:g} x ref"
    )
    for row in lat_rows:
        print(
            f"{row['case']:<40} {_fmt(row['ours_p50_ms'])} {_fmt(row['ours_p99_ms'])}"
            f" {_fmt(row['ref_p50_ms'])} {_fmt(row['ref_p99_ms'])}"
            f" {_fmt(row['ratio_p50'], 8)} {_fmt(row['ratio_p99'], 8)}"
            f"  {'met' if row['goal_met'] else 'MISSED'}"
        )
        print(
            f"{'  of which to publish / publish→rx':<40} {_fmt(row['to_tick_p50_ms'])}"
            f" {_fmt(row['to_tick_p99_ms'])}  /  p50 {_fmt(row['tick_to_rx_p50_ms'], 6)}"
            f"  p99 {_fmt(row['tick_to_rx_p99_ms'], 6)}   (n={row['samples']},"
            f" missed {row['missed']})"
        )
    print(
        f"\n{'field delivery (ms)':<32} {'bytes':>8} {'deliv p50':>9} {'p99':>7} {'decode':>7}"
        f" {'build':>7} {'total p50':>9} {'p99':>7} {'ref p50':>8} {'p99':>7} {'ratio':>6}"
    )
    for row in field_rows:
        print(
            f"{row['case']:<32} {row['message_bytes']:>8d} {_fmt(row['delivery_p50_ms'])}"
            f" {_fmt(row['delivery_p99_ms'], 7)} {_fmt(row['decode_p50_ms'], 7)}"
            f" {_fmt(row['build_p50_ms'], 7)} {_fmt(row['total_p50_ms'])}"
            f" {_fmt(row['total_p99_ms'], 7)} {_fmt(row['ref_p50_ms'], 8)}"
            f" {_fmt(row['ref_p99_ms'], 7)} {_fmt(row['ratio_total_p50'], 6)}"
        )
    print(
        f"\n{'filter rate':<14} {'achieved Hz':>11} {'ref Hz':>8} {'per-s min/max':>13}"
        f" {'jit rx p50':>10} {'p99':>7} {'ref p50':>8} {'p99':>7} {'tick jit p99':>12}"
        f" {'ref':>6} {'gaps>1.5T':>9}"
    )
    for row in rate_rows:
        ro, rr = row["ours"], row["ref"]
        mm = f"{ro.get('per_second_min')}/{ro.get('per_second_max')}"
        print(
            f"{row['case']:<14} {_fmt(ro.get('achieved_hz'), 11)} {_fmt(rr.get('achieved_hz'), 8)}"
            f" {mm:>13} {_fmt(ro.get('jitter_rx_p50_ms'), 10, 3)}"
            f" {_fmt(ro.get('jitter_rx_p99_ms'), 7, 3)} {_fmt(rr.get('jitter_rx_p50_ms'), 8, 3)}"
            f" {_fmt(rr.get('jitter_rx_p99_ms'), 7, 3)} {_fmt(ro.get('jitter_tx_p99_ms'), 12, 3)}"
            f" {_fmt(rr.get('jitter_tx_p99_ms'), 6, 3)} {ro.get('gaps_over_1_5T', 0):>9d}"
        )
    wall = time.monotonic() - t_all
    print(
        "reference: latency = raw zenoh round trip of a same-size payload via an echo process;"
        " field = raw zenoh reliable+BLOCK delivery of a same-size payload; rate = bare zenoh"
        f" periodic publisher process. ratio = ours / ref. All through one router. ({wall:.0f} s,"
        f" load average {load_start[0]:.1f} → {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)"
    )
    live_rows = _live_rows(live)
    _print_live(live_rows)
    results = {
        **_header(quick, wall, load_start),
        "filter_startup": startup,
        "latency": lat_rows,
        "field": field_rows,
        "rate": rate_rows,
        "live": live_rows,
    }
    atomic_write_json(args.out, results)
    shutil.rmtree(tmp, ignore_errors=True)  # kept (with the children's logs) on error
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, help="JSON output file (required for the benchmark)")
    ap.add_argument("--quick", action="store_true", help="fewer samples, 3 s rate windows")
    ap.add_argument("--rate-s", type=float, default=10.0, help="rate window per case, s")
    ap.add_argument("--live-rounds", type=int, default=3, help="rounds of the live-view cases")
    ap.add_argument(
        "--live-only", action="store_true", help="only part 4 (u_ref → u_safe with the live view)"
    )
    ap.add_argument(
        "--role", choices=("echo", "periodic", "field-pub", "sub"), help=argparse.SUPPRESS
    )
    ap.add_argument("--connect", help=argparse.SUPPRESS)
    ap.add_argument("--rate", help=argparse.SUPPRESS)
    ap.add_argument("--size", help=argparse.SUPPRESS)
    ap.add_argument("--impl", choices=("safenav", "raw"), help=argparse.SUPPRESS)
    ap.add_argument("--plan", help=argparse.SUPPRESS)
    ap.add_argument("--result", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.role == "echo":
        return _role_echo(args)
    if args.role == "periodic":
        return _role_periodic(args)
    if args.role == "field-pub":
        return _role_field_pub(args)
    if args.role == "sub":
        return _role_sub(args)
    if args.out is None:
        ap.error("--out is required")
    return _bench(args)


if __name__ == "__main__":
    sys.exit(main())
