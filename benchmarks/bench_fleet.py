"""A fleet on one edge as N grows: N robots, one EDF server, planner and external sensor.

For each N in ``--robots`` (default 1 5 10 20) the benchmark runs the networked
stack (:class:`app.stack.Stack`: one router, the three edge services, and per
robot a safety filter, a path follower and a simulated world, every one its own
process) on ``sim/scenarios/fleet_warehouse.yaml`` with N robots placed from the
scenario's seed. The robots start together at t0 (the launcher's start delay
holds them at their starts until every process is up); at t = 8 s the external
sensor reports a spill. The benchmark is one more client of the router and
hears, with arrival times on ``time.monotonic()`` (one clock for every process
of the host, so the services' stamps compare):

- **filter rate**: each filter's own count of commands (``FilterStatus.counts``)
  over its stamps while its robot drives, against its configured rate; and the
  largest gap between two ``cmd_vel/safe`` arrivals here (the heartbeat's bound);
- **u_ref → u_safe**: from a ``cmd_vel/ref``'s publish stamp (the follower's) to
  the first ``cmd_vel/safe`` of that robot computed after it that arrives here
  after the reference did (the filter filters on arrival);
- **zone → field in use**: from the ZoneList stamp that first carries the spill
  to the moment each robot's filter swapped the new field in (``stamp_s −
  field_age_s`` of its first status with the new version), p50 / max over the
  robots; and the field's versions published on the site key (one per change);
- **CPU and memory** from ``/proc`` (sampled every 0.5 s, so processes that
  exit are counted): CPU seconds during the run per robot (filter + follower,
  the onboard stack; the simulated world apart) and for the edge services and
  the router, and peak resident memory (``VmHWM``);
- **edge bytes/s**: what the edge publishes (payload bytes of the site's field
  and zones and of every robot's path heard here) and what the edge processes
  and the router write to their sockets and logs (``/proc/<pid>/io`` ``wchar``).

The reference is the same stack with one robot (N = 1): the table prints each
figure at every N and its growth, the slope of log(figure) against log(N)
(0: flat, 1: linear in N). Goals at N = 20: every filter ≥ 99 % of its rate,
zone → field in use ≤ 100 ms on every robot, one field per change.

Results are written atomically after every N (``--out``, default
``out/benchmarks/fleet.json``); a rerun with ``--resume`` skips the N already
measured. A figure of the figures against N goes beside the JSON.

Usage::

    python -m benchmarks.bench_fleet [--robots 1 5 10 20] [--out PATH] [--resume] [--quick]
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import os
import platform
import re
import tempfile
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.stack import EDGE, ROUTER, Stack
from safenav.bus import Closeable, ZenohBus, ZenohBusConfig
from safenav.errors import MessageError
from safenav.io import atomic_write_json
from safenav.messages import FieldDeltaMsg, FieldMsg, VelocityCommand, ZoneList, decode
from safenav.procs import interrupt_on_sigterm
from safenav.topics import Topics

SCENARIO = "fleet_warehouse"
#: The zone the scenario reports mid-run.
ZONE_ID = "spill"
CLK_TCK = os.sysconf("SC_CLK_TCK")
GOALS = {"rate_fraction_min": 0.99, "zone_to_field_max_ms": 100.0, "fields_per_change": 1}


# --- what the benchmark hears -------------------------------------------------------


@dataclass
class Heard:
    """Arrivals heard on the bus (monotonic s), per robot where robot-scoped."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    refs: dict[str, list[tuple[float, float]]] = field(default_factory=lambda: defaultdict(list))
    safes: dict[str, list[tuple[float, float]]] = field(default_factory=lambda: defaultdict(list))
    zones: list[tuple[float, float, tuple[str, ...]]] = field(default_factory=list)
    fields: list[tuple[float, int, float]] = field(default_factory=list)
    edge_bytes: list[tuple[float, int]] = field(default_factory=list)


def listen(bus: ZenohBus, topics: Topics, heard: Heard) -> list[Closeable]:
    """Subscribe to the commands of every robot and to everything the edge publishes."""

    def commands(into: dict[str, list[tuple[float, float]]]) -> Any:
        def on(key: str, payload: bytes) -> None:
            now = time.monotonic()
            robot = topics.robot_of(key)
            try:
                msg = decode(payload, VelocityCommand)
            except MessageError:
                return
            if robot is not None:
                with heard.lock:
                    into[robot].append((now, msg.stamp_s))

        return on

    def on_zones(_key: str, payload: bytes) -> None:
        now = time.monotonic()
        msg = decode(payload, ZoneList)
        with heard.lock:
            heard.zones.append((now, msg.stamp_s, tuple(z.zone_id for z in msg.zones)))
            heard.edge_bytes.append((now, len(payload)))

    def on_field(_key: str, payload: bytes) -> None:
        now = time.monotonic()
        msg = decode(payload)
        assert isinstance(msg, FieldMsg | FieldDeltaMsg)
        with heard.lock:
            heard.fields.append((now, msg.version, msg.stamp_s))
            heard.edge_bytes.append((now, len(payload)))

    def on_path(_key: str, payload: bytes) -> None:
        with heard.lock:
            heard.edge_bytes.append((time.monotonic(), len(payload)))

    return [
        bus.subscribe(topics.every_robot(Topics.cmd_ref), commands(heard.refs)),
        bus.subscribe(topics.every_robot(Topics.cmd_safe), commands(heard.safes)),
        bus.subscribe(topics.zones, on_zones),
        bus.subscribe(topics.field, on_field),
        bus.subscribe(topics.field_delta, on_field),
        bus.subscribe(topics.every_robot(Topics.path), on_path),
    ]


# --- /proc ----------------------------------------------------------------------------


@dataclass
class ProcSample:
    cpu_s: float
    hwm_kib: int
    wchar: int


def read_proc(pid: int) -> ProcSample | None:
    """CPU time (user + system), peak RSS and bytes written of a running process."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        status = Path(f"/proc/{pid}/status").read_text()
        io = Path(f"/proc/{pid}/io").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()
    cpu = (int(fields[11]) + int(fields[12])) / CLK_TCK
    hwm = re.search(r"^VmHWM:\s+(\d+)", status, re.M)
    wchar = re.search(r"^wchar:\s+(\d+)", io, re.M)
    return ProcSample(cpu, int(hwm.group(1)) if hwm else 0, int(wchar.group(1)) if wchar else 0)


class Sampler:
    """Samples ``/proc`` of every process of a stack every ``period_s`` on a thread; keeps
    each process's last sample (a world that exits keeps its last one) and a baseline."""

    def __init__(self, st: Stack, period_s: float = 0.5) -> None:
        self.st = st
        self.period_s = period_s
        self.last: dict[str, ProcSample] = {}
        self.base: dict[str, ProcSample] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-sampler", daemon=True)

    def sample(self) -> None:
        for c in self.st.group.children:
            s = read_proc(c.proc.pid)
            if s is None:
                continue
            prev = self.last.get(c.name)
            if prev is not None and s.hwm_kib < prev.hwm_kib:
                # A process that exited and is not reaped yet (a zombie) has no VmHWM:
                # keep the peak seen while it ran.
                s = ProcSample(s.cpu_s, prev.hwm_kib, max(s.wchar, prev.wchar))
            self.last[c.name] = s

    def mark_base(self) -> None:
        self.sample()
        self.base = dict(self.last)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.sample()

    def __enter__(self) -> Sampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def cpu_s(self, name: str) -> float:
        last, base = self.last.get(name), self.base.get(name)
        if last is None:
            return math.nan
        return last.cpu_s - (base.cpu_s if base is not None else 0.0)

    def wchar(self, name: str) -> int:
        last, base = self.last.get(name), self.base.get(name)
        if last is None:
            return 0
        return last.wchar - (base.wchar if base is not None else 0)

    def hwm_mib(self, name: str) -> float:
        last = self.last.get(name)
        return math.nan if last is None else last.hwm_kib / 1024.0


# --- one run ----------------------------------------------------------------------------


def _pct(xs: list[float], q: float) -> float | None:
    return float(np.percentile(np.asarray(xs), q)) if xs else None


def _start_delay_s(n: int) -> float:
    """How long to hold the robots at their starts: the start-up of 3 + 3 N processes on
    2 cores (measured: about 1 s per process under load, 6 s of it the first imports)."""
    return 10.0 + 1.6 * n


def run_fleet(n: int, work: Path, *, say: Any = print) -> dict[str, Any]:
    """Run the fleet stack with ``n`` robots once and return its measured figures."""
    out = work / f"n{n}"
    heard = Heard()
    delay = _start_delay_s(n)
    st = Stack(
        SCENARIO,
        out,
        robots=n,
        start_delay_s=delay,
        say=lambda _m: None,
        ready_timeout_s=120.0 + 5.0 * n,
    )
    topics = Topics(st.robot)
    t_spawn = time.monotonic()
    with st, Sampler(st) as sampler:
        startup_s = st.alive_at - t_spawn
        say(
            f"  N = {n}: {len(st.group.children)} processes alive after {startup_s:.1f} s"
            f" (robots start at t0, {st.t0 - st.alive_at:+.1f} s from now)"
        )
        bus = ZenohBus.open(ZenohBusConfig(mode="client", connect=(st.endpoint,)))
        try:
            subs = listen(bus, topics, heard)
            while time.monotonic() < st.t0:
                time.sleep(0.05)
            sampler.mark_base()
            last_say = time.monotonic()

            def tick() -> None:
                nonlocal last_say
                if time.monotonic() - last_say >= 10.0:
                    last_say = time.monotonic()
                    done = sum(st.world_finished(t.name) for t in st.tasks)
                    say(f"    t = {st.elapsed_s():5.1f} s: {done}/{n} robots done")

            finished = st.wait_done(on_tick=tick)
            sampler.sample()
            t_end = time.monotonic()
            for s in subs:
                s.close()
        finally:
            bus.close()
        doc = st.results()
    if not finished:
        say(f"  N = {n}: not every robot finished in time")
    return summarize(n, st, sampler, heard, doc, t_end=t_end, startup_s=startup_s, delay_s=delay)


def summarize(
    n: int,
    st: Stack,
    sampler: Sampler,
    heard: Heard,
    doc: dict[str, Any],
    *,
    t_end: float,
    startup_s: float,
    delay_s: float,
) -> dict[str, Any]:
    """The figures of one run (per robot, then over the fleet)."""
    t0 = st.t0
    run_s = t_end - t0
    rate_hz = st.scn.filter.rate_hz
    robots = [t.name for t in st.tasks]
    rates, gaps, lat, swap_ms = [], [], [], []
    zone_rx = [(rx, stamp) for rx, stamp, ids in heard.zones if ZONE_ID in ids]
    zone_stamp = zone_rx[0][1] if zone_rx else math.nan
    versions_before = {v for rx, v, _ in heard.fields if zone_rx and rx < zone_rx[0][0]}
    # Versions newer than any heard before the zone (re-sends of the base do not count).
    last_before = max(versions_before, default=-1)
    new_versions = sorted(
        {v for rx, v, _ in heard.fields if zone_rx and rx >= zone_rx[0][0] and v > last_before}
    )
    new_version = new_versions[0] if new_versions else None
    #: The edge's part: zone stamp → the new field heard here (build + publish + one hop).
    edge_ms = next(((rx - zone_stamp) * 1e3 for rx, v, _ in heard.fields if v == new_version), None)
    for r in robots:
        m = st.monitors[r]
        end = m.done_at if m.done_at is not None else t_end
        statuses = [s for t, s in m.since(m.filter_history, t0) if t <= end]
        driving = [s for s in statuses if s.mode.value == "filtering"]
        if len(driving) >= 2:
            a, b = driving[0], driving[-1]
            dt = b.stamp_s - a.stamp_s
            if dt > 0.5:
                rates.append((b.counts.get("commands", 0) - a.counts.get("commands", 0)) / dt)
        with heard.lock:
            safes = [(rx, stamp) for rx, stamp in heard.safes[r] if t0 <= rx <= end]
            refs = [(rx, stamp) for rx, stamp in heard.refs[r] if t0 <= rx <= end]
        rx_s = [rx for rx, _ in safes]
        if len(rx_s) >= 2:
            gaps.append(float(np.max(np.diff(rx_s))))
        for ref_rx, ref_stamp in refs:
            i = bisect.bisect_right(rx_s, ref_rx)
            while i < len(safes) and safes[i][1] < ref_stamp:
                i += 1
            if i < len(safes) and safes[i][0] - ref_rx < 1.0:
                lat.append(safes[i][0] - ref_stamp)
        if new_version is not None:
            first = next((s for s in statuses if (s.field_version or 0) >= new_version), None)
            if first is not None and first.field_age_s is not None:
                swap_ms.append((first.stamp_s - first.field_age_s - zone_stamp) * 1e3)
    onboard = [f"{r}/{s}" for r in robots for s in ("safety_filter", "path_follower")]
    worlds = [f"{r}/sim" for r in robots]
    edge = list(EDGE)
    cpu_onboard = sum(sampler.cpu_s(p) for p in onboard)
    cpu_world = sum(sampler.cpu_s(p) for p in worlds)
    cpu_edge = sum(sampler.cpu_s(p) for p in edge)
    cpu_router = sampler.cpu_s(ROUTER)
    with heard.lock:
        edge_payload = sum(b for rx, b in heard.edge_bytes if t0 <= rx <= t_end)
    field_builds = _count_builds(st.out / "logs" / "edf_server.log")
    fleet = doc.get("fleet", {})
    return {
        "robots": n,
        "processes": len(sampler.last),
        "startup_s": startup_s,
        "start_delay_s": delay_s,
        "late_start_s": max(0.0, st.alive_at - t0),
        "run_s": run_s,
        "reached": fleet.get("reached"),
        "violations": sum(bool(r["true_violation"]) for r in doc.get("robots", [])),
        "per_robot": doc.get("robots", []),
        "configured_rate_hz": rate_hz,
        "rate_hz": {"min": min(rates, default=None), "p50": _pct(rates, 50), "n": len(rates)},
        "rate_fraction_min": (min(rates) / rate_hz) if rates else None,
        "max_gap_ms": {
            "p50": _pct(gaps, 50) and _pct(gaps, 50) * 1e3,  # type: ignore[operator]
            "max": max(gaps) * 1e3 if gaps else None,
        },
        "u_ref_to_u_safe_ms": {
            "p50": _ms(_pct(lat, 50)),
            "p99": _ms(_pct(lat, 99)),
            "n": len(lat),
        },
        "zone_to_field_in_use_ms": {
            "p50": _pct(swap_ms, 50),
            "max": max(swap_ms, default=None),
            "robots": len(swap_ms),
        },
        "zone_to_field_heard_ms": edge_ms,
        "field_versions_before_zone": sorted(versions_before),
        "field_versions_after_zone": new_versions,
        "fields_per_change": len(new_versions),
        "field_builds_logged": field_builds,
        "per_process": {
            name: {
                "cpu_s": sampler.cpu_s(name),
                "rss_peak_mib": sampler.hwm_mib(name),
                "written_bytes": sampler.wchar(name),
            }
            for name in sorted(sampler.last)
        },
        "cpu_s": {
            "per_robot_onboard": cpu_onboard / n,
            "per_robot_world": cpu_world / n,
            "edge": cpu_edge,
            "router": cpu_router,
            "cores_busy": (cpu_onboard + cpu_world + cpu_edge + cpu_router) / run_s,
        },
        "rss_mib": {
            "per_robot_onboard": sum(sampler.hwm_mib(p) for p in onboard) / n,
            "per_robot_world": sum(sampler.hwm_mib(p) for p in worlds) / n,
            "edge": sum(sampler.hwm_mib(p) for p in edge),
            "router": sampler.hwm_mib(ROUTER),
        },
        "edge_bytes_per_s": {
            "published": edge_payload / run_s,
            "edge_written": sum(sampler.wchar(p) for p in edge) / run_s,
            "router_written": sampler.wchar(ROUTER) / run_s,
        },
    }


def _ms(x: float | None) -> float | None:
    return None if x is None else x * 1e3


def _count_builds(log_path: Path) -> int:
    """How many fields the EDF server built (its ``field version N`` log lines)."""
    try:
        return sum("field version" in line for line in log_path.read_text().splitlines())
    except OSError:
        return 0


# --- the table -----------------------------------------------------------------------


ROWS: list[tuple[str, tuple[str, ...], str]] = [
    ("processes", ("processes",), "{:.0f}"),
    ("start-up (s)", ("startup_s",), "{:.1f}"),
    ("robots reached / violations", ("reached",), "{}"),
    ("filter rate min (Hz)", ("rate_hz", "min"), "{:.2f}"),
    ("filter rate min / configured", ("rate_fraction_min",), "{:.3f}"),
    ("largest cmd gap max (ms)", ("max_gap_ms", "max"), "{:.0f}"),
    ("u_ref→u_safe p50 (ms)", ("u_ref_to_u_safe_ms", "p50"), "{:.2f}"),
    ("u_ref→u_safe p99 (ms)", ("u_ref_to_u_safe_ms", "p99"), "{:.2f}"),
    ("zone→field in use p50 (ms)", ("zone_to_field_in_use_ms", "p50"), "{:.0f}"),
    ("zone→field in use max (ms)", ("zone_to_field_in_use_ms", "max"), "{:.0f}"),
    ("zone→new field heard here (ms)", ("zone_to_field_heard_ms",), "{:.0f}"),
    ("fields published / built per change", ("fields_per_change",), "{}"),
    ("CPU s / robot, onboard", ("cpu_s", "per_robot_onboard"), "{:.1f}"),
    ("CPU s / robot, world", ("cpu_s", "per_robot_world"), "{:.1f}"),
    ("CPU s, edge", ("cpu_s", "edge"), "{:.1f}"),
    ("CPU s, router", ("cpu_s", "router"), "{:.1f}"),
    ("cores busy", ("cpu_s", "cores_busy"), "{:.2f}"),
    ("RSS MiB / robot, onboard", ("rss_mib", "per_robot_onboard"), "{:.0f}"),
    ("RSS MiB, edge", ("rss_mib", "edge"), "{:.0f}"),
    ("RSS MiB, router", ("rss_mib", "router"), "{:.0f}"),
    ("edge published (kB/s)", ("edge_bytes_per_s", "published"), "{:.1f}"),
    ("edge written (kB/s)", ("edge_bytes_per_s", "edge_written"), "{:.1f}"),
    ("router written (kB/s)", ("edge_bytes_per_s", "router_written"), "{:.1f}"),
]


def _get(run: dict[str, Any], path: tuple[str, ...]) -> Any:
    v: Any = run
    for p in path:
        v = v.get(p) if isinstance(v, dict) else None
    return v


def _value(run: dict[str, Any], label: str, path: tuple[str, ...]) -> Any:
    if path == ("reached",):
        return f"{run.get('reached')}/{run['robots']} / {run.get('violations')}"
    if path == ("fields_per_change",):
        return f"{run['fields_per_change']} / {run['field_builds_logged']}"
    v = _get(run, path)
    if isinstance(v, float) and "kB/s" in label:
        return v / 1e3
    return v


def growth(ns: list[int], values: list[Any]) -> float | None:
    """Slope of log(value) against log(N) (0: flat, 1: linear); None if not computable."""
    pts = [
        (math.log(n), math.log(v))
        for n, v in zip(ns, values, strict=True)
        if isinstance(v, int | float) and not isinstance(v, bool) and v > 0 and math.isfinite(v)
    ]
    if len(pts) < 2 or len({x for x, _ in pts}) < 2:
        return None
    x, y = np.array(pts).T
    return float(np.polyfit(x, y, 1)[0])


def table(runs: list[dict[str, Any]]) -> str:
    ns = [r["robots"] for r in runs]
    head = ["figure", *[f"N={n}" for n in ns], "growth"]
    rows = [head]
    for label, path, fmt in ROWS:
        vals = [_value(r, label, path) for r in runs]
        cells = [
            "-"
            if v is None or (isinstance(v, float) and not math.isfinite(v))
            else (fmt.format(v) if not isinstance(v, str) else v)
            for v in vals
        ]
        g = growth(ns, vals) if len(ns) > 1 else None
        rows.append([label, *cells, "-" if g is None else f"N^{g:.2f}"])
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = [
        "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        )
        for r in rows
    ]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)


def goals(run: dict[str, Any]) -> dict[str, bool | None]:
    """Whether a run meets the goals (None: not measured)."""
    frac = run.get("rate_fraction_min")
    zmax = _get(run, ("zone_to_field_in_use_ms", "max"))
    builds = run.get("field_builds_logged", 0)
    published = run.get("fields_per_change", 0)
    return {
        "rate": None if frac is None else frac >= GOALS["rate_fraction_min"],
        "zone_to_field": None if zmax is None else zmax <= GOALS["zone_to_field_max_ms"],
        "one_field_per_change": builds == published == GOALS["fields_per_change"],
    }


def figure(runs: list[dict[str, Any]], path: Path) -> None:
    """Four panels against N: filter rate, latencies, CPU, bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ns = [r["robots"] for r in runs]

    def col(*p: str) -> list[float]:
        return [float(v) if isinstance(v := _get(r, p), int | float) else math.nan for r in runs]

    fig, ax = plt.subplots(2, 2, figsize=(10, 7))
    a = ax[0, 0]
    a.plot(ns, col("rate_hz", "min"), "o-", label="min over robots")
    a.plot(ns, col("rate_hz", "p50"), "s--", label="median")
    a.axhline(
        runs[0]["configured_rate_hz"] * GOALS["rate_fraction_min"],
        color="r",
        lw=0.8,
        label="99 % of configured",
    )
    a.set(xlabel="robots N", ylabel="filter rate (Hz)", title="filter rate")
    a.legend()
    a = ax[0, 1]
    a.plot(ns, col("u_ref_to_u_safe_ms", "p50"), "o-", label="u_ref→u_safe p50")
    a.plot(ns, col("u_ref_to_u_safe_ms", "p99"), "o--", label="u_ref→u_safe p99")
    a.plot(ns, col("zone_to_field_in_use_ms", "p50"), "s-", label="zone→field p50")
    a.plot(ns, col("zone_to_field_in_use_ms", "max"), "s--", label="zone→field max")
    a.axhline(GOALS["zone_to_field_max_ms"], color="r", lw=0.8)
    a.set(xlabel="robots N", ylabel="ms", yscale="log", title="latencies")
    a.legend()
    a = ax[1, 0]
    a.plot(ns, col("cpu_s", "per_robot_onboard"), "o-", label="per robot, onboard")
    a.plot(ns, col("cpu_s", "per_robot_world"), "o--", label="per robot, world")
    a.plot(ns, col("cpu_s", "edge"), "s-", label="edge")
    a.plot(ns, col("cpu_s", "router"), "^-", label="router")
    a.set(xlabel="robots N", ylabel="CPU s during the run", title="CPU")
    a.legend()
    a = ax[1, 1]
    a.plot(
        ns, [v / 1e3 for v in col("edge_bytes_per_s", "published")], "o-", label="edge published"
    )
    a.plot(
        ns,
        [v / 1e3 for v in col("edge_bytes_per_s", "router_written")],
        "^-",
        label="router written",
    )
    a.set(xlabel="robots N", ylabel="kB/s", title="bytes")
    a.legend()
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 5, 10, 20])
    ap.add_argument("--out", type=Path, default=Path("out/benchmarks/fleet.json"))
    ap.add_argument("--work", type=Path, default=None, help="run folders (default: a temp dir)")
    ap.add_argument("--resume", action="store_true", help="skip the N already in --out")
    ap.add_argument("--quick", action="store_true", help="N = 1 and 3 only")
    args = ap.parse_args(argv)
    interrupt_on_sigterm()
    if any(n < 1 for n in args.robots):
        ap.error(f"--robots: every N must be >= 1, got {args.robots}")
    ns = [1, 3] if args.quick else sorted(set(args.robots))
    doc: dict[str, Any] = {"benchmark": "fleet", "runs": []}
    if args.resume and args.out.is_file():
        doc = json.loads(args.out.read_text())
    done = {r["robots"] for r in doc["runs"]}
    doc.update(
        scenario=SCENARIO,
        host={
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "load_1min_at_start": os.getloadavg()[0],
        },
        goals=GOALS,
    )
    work_ctx = tempfile.TemporaryDirectory(prefix="bench_fleet_") if args.work is None else None
    work = Path(work_ctx.name) if work_ctx is not None else args.work
    try:
        for n in ns:
            if n in done:
                print(f"N = {n}: measured before (--resume), skipped", flush=True)
                continue
            print(f"N = {n}: {3 + 3 * n + 1} processes", flush=True)
            run = run_fleet(n, work, say=lambda m: print(m, flush=True))
            run["goals_met"] = goals(run)
            doc["runs"] = sorted([*doc["runs"], run], key=lambda r: r["robots"])
            args.out.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_json(args.out, doc)
    finally:
        if work_ctx is not None:
            work_ctx.cleanup()
    runs = doc["runs"]
    print()
    print(table(runs))
    for r in runs:
        print(f"N = {r['robots']}: goals {r['goals_met']}")
    png = args.out.with_suffix(".png")
    figure(runs, png)
    print(f"\nwrote {args.out} and {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
