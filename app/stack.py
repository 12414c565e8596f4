"""The networked stack as owned processes: the router and every service, one process each.

:class:`Stack` (a context manager) starts the Zenoh router and every service
as its own process (all owned by a :class:`safenav.procs.ProcessGroup`),
waits until each has declared its liveliness token, listens to the stack
(:class:`Monitor`: latest WorldStatus, FilterStatus, u_safe, true pose and
path, with arrival times), can kill and restart single services with the
same command line, pause one (SIGSTOP, then SIGCONT: a hung process), and
stops every process on exit, also when the body raised (continuing what it
paused first); :meth:`Stack.results` (or :func:`write_results`) writes the run's
results to the output folder (``results.json``: outcome, minimum true h
against map ∪ forbidden zones, filter status counts; the figure ``run.png``:
:mod:`app.results`), beside each world's ``trajectory.json`` (t, x, x̂, u).
``safenav up`` (:func:`app.up.up`) drives it to the end of the scenario with
progress and the filter's live status; the network tests
(``tests/network/``) drive the same class. Which processes there are, and
their command lines, is :class:`safenav.roster.Roster`'s.

Times in the monitor are ``time.monotonic()`` seconds, which on Linux is the
same clock the services' WallClock uses (so message stamps compare).

The run's clock: every node is started with ``--t0 run`` / ``--fault-t0 run``
and the launcher publishes the run's start (RunStart, latched) once every node
is alive, so a slow start (a cold kernel cache, a loaded machine) delays the
run and never shortens it: the world holds the robot at its start, the zone
timeline and the fault windows wait. Partition windows (from ``--fault`` in
``extra_args``, ``$SAFENAV_FAULTS`` or the scenario's ``faults:`` section) are
seconds since that t0, the zone timeline's origin. The scenario section maps
a service name to a list of rule maps (:meth:`safenav.bus.FaultSpec.from_dict`),
e.g.::

    faults:
      planner:
        - {key_expr: "safenav/**", partitions: [[10.0, 15.0]]}

``secure`` (a ``safenav certs init`` directory, created with
:func:`safenav.security.certs.init_certs` if it has no CA): the router
listens on ``tls/127.0.0.1:PORT`` with mutual TLS and the access-control
policy, every service and the monitor (identity ``launcher``) use their own
certificate. ``record`` (an MCAP path): ``python -m services.recorder``
runs as a client of the router from before the services start, and finishes
the file when the stack stops. ``live`` (``HOST:PORT``): ``python -m
services.live`` serves the run to Foxglove on ``ws://HOST:PORT`` from before the
services start (the recording's channels; with ``secure``, as the read-only
identity ``recorder``); it is an observer: if it exits, the run goes on.

While it runs the stack says where to find it in ``out/stack.json`` (the
router's endpoint, the certificate directory, the robots, the live address:
what ``safenav view`` attaches with), removed when it stops.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from app import preflight
from app.monitor import Monitor
from app.results import fleet_results, results
from robot.safety_filter.config import FilterConfig
from safenav.bus import Closeable, FaultSpec, ZenohBus, ZenohBusConfig
from safenav.bus.faults import ENV_VAR as FAULTS_ENV
from safenav.errors import ConfigError, SafenavError
from safenav.field import DistanceField
from safenav.io import atomic_write_json, atomic_write_text
from safenav.messages import RunStart, encode
from safenav.procs import Child, ProcessGroup, free_port, wait_port
from safenav.roster import Roster, launched
from safenav.runtime.config import T0_RUN
from safenav.topics import ALIVE_ALL, DEFAULT_ROBOT, Topics, identity
from services.live.config import parse_address
from sim.fleet import fleet
from sim.fleet_outcomes import DeadlockRule, DeadlockWatch
from sim.scenario import (
    DEFAULT_SCENARIO,
    RobotSpec,
    Scenario,
    absolute_paths,
    load_scenario,
    scenario_path,
)

log = logging.getLogger(__name__)

#: The router's name in the process group (it is not a liveliness-declaring service).
ROUTER = Roster.router.name
#: The MCAP recorder's name in the process group (started with ``record=``).
RECORDER = Roster.recorder.name
#: The live view's name in the process group (started with ``live=``).
LIVE = Roster.live.name
#: The file in the output folder that says how to reach a running stack.
STACK_FILE = "stack.json"
#: What a process's log says while it compiles its kernels (robot.safety_filter.warmup).
START_NOTICE = "compiling the filter"
#: How much longer the launcher waits for a process that says it is compiling (s): twice
#: the cold compile measured on a loaded 2-core machine (95 s).
COMPILE_GRACE_S = 200.0
#: How long after every service is alive the run starts (s): time for RunStart to reach
#: every node before its t0 (a latched sample, a few ms on loopback).
RUN_START_MARGIN_S = 0.5
#: Default certificate directory of ``safenav up --secure``.
DEFAULT_CERT_DIR = Path("out/certs")

#: The edge services (one each for the site) and the onboard nodes (one each per robot)
#: that every run starts, name → declaration, in start order (from :class:`Roster`).
EDGE = launched("edge")
ONBOARD = launched("onboard")
SERVICES = {**EDGE, **ONBOARD}


@dataclass(frozen=True)
class Proc:
    """One process of the stack: its name (``planner``; ``safety_filter`` for a single
    robot, ``r2/safety_filter`` in a fleet), its service and its robot (None: the edge)."""

    name: str
    service: str
    robot: str | None = None


class Stack:
    """The networked stack as owned processes: router + :data:`SERVICES`, over loopback Zenoh
    (command lines from :class:`safenav.roster.Roster`).

    ``extra_args`` (per service name) are appended to that service's command
    line, e.g. ``{"planner": ["--fault", "safenav/**:delay=0.2,drop=0.2"]}``;
    ``env`` applies to every process, ``service_env`` to one (e.g.
    ``SAFENAV_FAULTS``). Every service is a client of the router on a free
    port. ``with Stack(...) as st:`` starts and waits until every service is
    alive; leaving the block stops every process (SIGTERM, then SIGKILL).
    Logs go to ``out/logs/<name>.log`` (a restarted service's earlier log is
    kept as ``<name>.<n>.log``).

    Times (monotonic s): ``t0`` (the world's and the zone timeline's origin: once
    every service is alive, :data:`RUN_START_MARGIN_S` later, and at least
    ``start_delay_s`` after the spawn; told to every node by RunStart, so the run
    begins at t = 0 with every service up, as in :mod:`sim.run`; NaN until then),
    ``alive_at`` (all alive),
    ``started_at[name]`` (last spawn of each process). ``restarts`` counts
    :meth:`restart` calls per service; ``codes`` holds exit codes of stopped
    processes. :meth:`pause` stops a process (SIGSTOP) for a while; :meth:`stop`
    continues every paused process before it stops them, and once stopping the
    stack starts no process any more (a restart under way is cancelled). Fault
    windows (``--fault ...partition=t0-t1``, the scenario's ``faults:``) are
    seconds since ``t0``: every service gets ``--fault-t0 run``.
    """

    def __init__(
        self,
        scenario: str | Path | None,
        out: Path,
        *,
        extra_args: Mapping[str, Sequence[str]] | None = None,
        env: Mapping[str, str] | None = None,
        service_env: Mapping[str, Mapping[str, str]] | None = None,
        robot: str = DEFAULT_ROBOT,
        robots: int | None = None,
        ready_timeout_s: float = 60.0,
        say: Callable[[str], None] | None = None,
        secure: str | Path | None = None,
        record: str | Path | None = None,
        live: str | None = None,
        start_delay_s: float = 0.0,
        aware: bool = True,
    ) -> None:
        self.path = scenario_path(scenario, DEFAULT_SCENARIO)
        if not (math.isfinite(start_delay_s) and start_delay_s >= 0.0):
            raise ConfigError("must be >= 0 s", field="start_delay_s", value=start_delay_s)
        self.start_delay_s = float(start_delay_s)
        self.scn = load_scenario(self.path)  # fails before anything runs
        #: The robots the stack drives (one, the scenario's ``robots:`` or ``robots`` placed).
        self.tasks = fleet(self.scn, robots, robot=robot)
        static = preflight.check(self.scn, self.tasks)  # files and tasks, before anything runs
        self.is_fleet = robots is not None or bool(self.scn.robots)
        #: Whether the robots of a fleet see each other (every cooperative robot's filter
        #: runs with ``neighbours``); off for comparison: they do not.
        self.aware = aware and self.is_fleet
        if self.aware and self.scn.filter.v_max_mps is None:
            raise ConfigError(
                "must be set for robots that see each other (their speed bound);"
                " or run with --no-awareness",
                source=self.path,
                field="filter.v_max_mps",
            )
        #: The filters' reach on this map (m; inf without a speed bound): the EDF server
        #: builds zone parts only within it (docs/design.md § 2), every filter checks it —
        #: the largest over the filters the robots run (seeing each other or not).
        self.zone_reach_m = max(
            zone_reach_m(self.scn, static.field, self.filter_of(t)) for t in self.tasks
        )
        #: The group the launcher saw stall (sim.fleet_outcomes), if it ended the run for it.
        self.deadlock: list[str] | None = None
        self.procs: dict[str, Proc] = {n: Proc(n, n) for n in EDGE}
        for task in self.tasks:
            for service in ONBOARD:
                name = f"{task.name}/{service}" if self.is_fleet else service
                self.procs[name] = Proc(name, service, task.name)
        unknown = set(extra_args or {}) | set(service_env or {})
        unknown -= {*SERVICES, *self.procs, ROUTER, LIVE}
        if unknown:
            raise SafenavError(
                f"unknown service(s) {', '.join(sorted(unknown))}; known: {', '.join(SERVICES)}"
            )
        self.scenario_faults = scenario_faults(self.scn, self.path)
        self.cert_dir = Path(secure) if secure is not None else None
        self.record_path = Path(record) if record is not None else None
        #: ``(host, port)`` of the live view, or None.
        self.live = parse_address(live) if live is not None else None
        if self.live is not None and listens(*self.live):  # refused before anything runs
            raise ConfigError("something listens there already", field="--live", value=live)
        self.out = Path(out)
        #: The scenario file the processes read (a fleet's copy holds its robots: list).
        self.run_path = self.out / "scenario.yaml" if self.is_fleet else self.path
        self.extra_args = {k: list(v) for k, v in (extra_args or {}).items()}
        if math.isfinite(self.zone_reach_m):
            reach = ["--zone-reach", repr(self.zone_reach_m)]
            self.extra_args["edf_server"] = reach + self.extra_args.get("edf_server", [])
        self.env = dict(env or {})
        self.service_env = {k: dict(v) for k, v in (service_env or {}).items()}
        self.robot = self.tasks[0].name
        self.topics = Topics(self.robot)
        self.ready_timeout_s = ready_timeout_s
        self.say = say if say is not None else log.info
        #: What the launcher hears, per robot; ``monitor`` is the first robot's.
        self.monitors = {t.name: Monitor(goal=t.goal) for t in self.tasks}
        self.monitor = self.monitors[self.robot]
        self.port = 0
        self.endpoint = ""
        self.t0 = math.nan
        self.alive_at = math.nan
        self.group = ProcessGroup(self.out / "logs", env=self.env)
        self.codes: dict[str, int] = {}
        self.started_at: dict[str, float] = {}
        self.restarts: dict[str, int] = {}
        self._bus: ZenohBus | None = None
        self._subs: list[Closeable] = []
        self._stopped = False
        #: Set when :meth:`stop` begins: pauses end, waits for liveliness give up.
        self._stopping = threading.Event()
        #: Guards spawning against stopping, the paused children (by pid), the killed ones.
        self._lock = threading.Lock()
        self._paused: dict[int, Child] = {}
        #: Processes :meth:`kill` is stopping right now (their exit is not a failure).
        self._killing: set[str] = set()
        self._live_gone = False

    # --- lifecycle ------------------------------------------------------------------

    def __enter__(self) -> Stack:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _write_run_scenario(self) -> None:
        """For a fleet, the copy of the scenario with its ``robots:`` list (the planner reads
        the goals there, the worlds get theirs on their command lines)."""
        if not self.is_fleet:
            return
        data = yaml.safe_load(self.path.read_text(encoding="utf-8"))
        absolute_paths(self.scn, data)
        data["robots"] = [t.model_dump() for t in self.tasks]
        atomic_write_text(self.run_path, yaml.safe_dump(data, sort_keys=False))

    def filter_of(self, task: RobotSpec) -> FilterConfig:
        """The filter ``task``'s robot runs: the scenario's, in a fleet seeing the others
        when the robots see each other and it cooperates (its command line says so)."""
        if not self.is_fleet:
            return self.scn.filter
        return self.scn.filter.replace(neighbours=self.aware and task.cooperative)

    def task(self, robot: str) -> RobotSpec:
        """The start and goal of ``robot``."""
        return next(t for t in self.tasks if t.name == robot)

    def record_path_of(self, robot: str) -> Path:
        """Where ``robot``'s world writes its record."""
        return (
            self.out / "robots" / robot / "trajectory.json"
            if self.is_fleet
            else (self.out / "trajectory.json")
        )

    def command(self, name: str) -> tuple[str, list[str]]:
        """``(module, args)`` of one process: the only place command lines are made."""
        tls = ["--tls-dir", str(self.cert_dir)] if self.cert_dir is not None else []
        if name == ROUTER:
            robots = [a for t in self.tasks for a in ("--robot", t.name)]
            acl = [*tls, "--acl", *robots] if tls else []
            return Roster.router.module, [
                "--listen",
                self.endpoint,
                *acl,
                *self.extra_args.get(name, []),
            ]
        if name == LIVE:
            assert self.live is not None
            host, port = self.live
            watch = [a for t in self.tasks for a in ("--watch", t.name)]
            as_recorder = ["--identity", RECORDER] if tls else []  # a read-only observer
            return Roster.live.module, [
                "--mode",
                "client",
                "--connect",
                self.endpoint,
                *Roster.live.command({"live": f"{host}:{port}"}),
                *watch,
                *tls,
                *as_recorder,
                *self.extra_args.get(name, []),
            ]
        if name == RECORDER:
            assert self.record_path is not None
            return Roster.recorder.module, [
                "--robot",
                self.robot,
                "--mode",
                "client",
                "--connect",
                self.endpoint,
                *Roster.recorder.command({"mcap": str(self.record_path)}),
                *tls,
            ]
        proc = self.procs[name]
        robot = proc.robot or self.robot
        common = ["--robot", robot, "--mode", "client", "--connect", self.endpoint]
        common += ["--fault-t0", T0_RUN, *tls]
        ident = identity(proc.service, robot)
        if tls and ident != proc.service:
            common += ["--identity", ident]
        service = SERVICES[proc.service]
        args = service.command(
            {
                "scenario": str(self.run_path),
                "t0": T0_RUN,  # the run's start: RunStart, once every node is alive
                "record": str(self.record_path_of(robot)),
            }
        )
        extra = [*self.extra_args.get(proc.service, []), *self.extra_args.get(name, [])]
        if name == proc.service:
            extra = self.extra_args.get(name, [])
        if self.is_fleet and proc.service == Roster.safety_filter.name:
            sees = self.filter_of(self.task(robot)).neighbours
            args = [*args, "--neighbours" if sees else "--no-neighbours"]
        return service.module, [*common, *args, *extra]

    def process_env(self, name: str) -> dict[str, str]:
        """The environment of one process: ``env``, then ``service_env`` of its service and
        of its name, with the scenario's fault rules for its service put before any
        ``$SAFENAV_FAULTS`` rules."""
        service = self.procs[name].service if name in self.procs else name
        env = {**self.env, **self.service_env.get(service, {}), **self.service_env.get(name, {})}
        rules = self.scenario_faults.get(service)
        if rules:
            given = FaultSpec.from_env(env)
            merged = FaultSpec.from_dict(rules).merged(given)
            env[FAULTS_ENV] = json.dumps([r.model_dump(mode="json") for r in merged.rules])
        return env

    def _spawn(self, name: str) -> Child:
        module, args = self.command(name)
        with self._lock:  # once stopping, nothing new starts (it would outlive the stack)
            if self._stopping.is_set():
                raise SafenavError(f"the stack is stopping; {name} not started")
            self.group.env = self.process_env(name)
            try:
                child = self.group.start(name, module, args)
            finally:
                self.group.env = self.env
        self.started_at[name] = time.monotonic()
        return child

    def start(self) -> None:
        """Start the router and every service; return once all are alive."""
        self.out.mkdir(parents=True, exist_ok=True)
        self._write_run_scenario()
        self.port = free_port()
        monitor_extra: dict[str, Any] = {}
        if self.cert_dir is not None:
            from safenav.security.certs import (  # noqa: PLC0415
                fleet_identities,
                init_certs,
                load_identity,
            )
            from safenav.security.zenoh_config import tls_entries  # noqa: PLC0415

            if not (self.cert_dir / "ca.pem").is_file():  # every robot's nodes their own
                ids = fleet_identities([t.name for t in self.tasks])
                init_certs(self.cert_dir, identities=ids, hosts=("router",))
                self.say(f"created development certificates in {self.cert_dir}")
            monitor_extra = tls_entries(load_identity(self.cert_dir, Roster.launcher.name))
            self.endpoint = f"tls/127.0.0.1:{self.port}"
        else:
            self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self._spawn(ROUTER)
        wait_port(self.port, 20.0)
        self.say(
            f"router on {self.endpoint}" + (" (mTLS + access control)" if monitor_extra else "")
        )
        if self.record_path is not None:
            self.record_path.parent.mkdir(parents=True, exist_ok=True)
            self._spawn(RECORDER)
            self.say(f"recording to {self.record_path}")
        if self.live is not None:
            self._start_live()
        self._write_stack_file()
        self._bus = bus = ZenohBus.open(
            ZenohBusConfig(mode="client", connect=(self.endpoint,), extra=monitor_extra)
        )
        self._subs = []
        for robot, m in self.monitors.items():
            t = self.topics.of_robot(robot)
            self._subs += [
                bus.subscribe(t.world_status, m.on_world),
                bus.subscribe(t.filter_status, m.on_filter),
                bus.subscribe(t.cmd_safe, m.on_cmd),
                bus.subscribe(t.pose_true, m.on_true_pose),
                bus.subscribe(t.path, m.on_path, history=True),
            ]
        spawned = time.monotonic()
        for name in self.procs:
            self._spawn(name)
        self.wait_alive(list(self.procs), self.ready_timeout_s)
        self.alive_at = time.monotonic()
        self.t0 = max(self.alive_at + RUN_START_MARGIN_S, spawned + self.start_delay_s)
        bus.publish_latched(self.topics.run_start, encode(RunStart(t0_s=self.t0)))
        n = len(self.procs)
        self.say(
            f"all {n} services alive after {self.alive_at - spawned:.1f} s;"
            f" the run starts {self.t0 - self.alive_at:.1f} s later"
        )

    def _start_live(self) -> None:
        """Start the live view and wait until its WebSocket server listens."""
        assert self.live is not None
        host, port = self.live
        child = self._spawn(LIVE)
        deadline = time.monotonic() + self.ready_timeout_s
        while not listens(host, port):
            if child.proc.poll() is not None:
                raise SafenavError(
                    f"the live view exited (code {child.proc.returncode}) during start-up;"
                    f" see {child.log_path}"
                )
            if time.monotonic() > deadline:
                raise SafenavError(f"the live view does not listen on {host}:{port}")
            time.sleep(0.05)
        self.say(live_banner(host, port))

    @property
    def stack_file(self) -> Path:
        """Where the running stack says how to reach it (:data:`STACK_FILE`)."""
        return self.out / STACK_FILE

    def _write_stack_file(self) -> None:
        atomic_write_json(
            self.stack_file,
            {
                "router": self.endpoint,
                "tls_dir": str(self.cert_dir.resolve()) if self.cert_dir is not None else None,
                "robots": [t.name for t in self.tasks],
                "live": f"{self.live[0]}:{self.live[1]}" if self.live is not None else None,
                "pid": os.getpid(),
            },
        )

    def stop(self) -> dict[str, int]:
        """Stop every process (idempotent); returns the exit codes (killed ones included)."""
        if self._stopped:
            return self.codes
        self._stopped = True
        with self._lock:
            self._stopping.set()
        self.resume_all()  # a stopped process acts on SIGTERM only once continued
        self.stack_file.unlink(missing_ok=True)
        for s in self._subs:
            with contextlib.suppress(Exception):
                s.close()
        self._subs.clear()
        try:
            if self._bus is not None:
                self._bus.close()
        finally:
            self._terminate_all()
            self.codes.update(self.group.stop(timeout_s=2.0))
        return self.codes

    def _terminate_all(self, timeout_s: float = 10.0) -> None:
        """SIGTERM every service at once, then the recorder and the live view (they hear the
        last messages), then the router; wait for each batch (not one by one)."""
        observers = (RECORDER, LIVE)
        services = [c for c in self.group.children if c.name not in (ROUTER, *observers)]
        recorders = [c for c in self.group.children if c.name in observers]
        routers = [c for c in self.group.children if c.name == ROUTER]
        for batch in (services, recorders, routers):
            for c in batch:
                if c.proc.poll() is None:
                    with contextlib.suppress(ProcessLookupError):
                        c.proc.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + timeout_s
            while any(c.proc.poll() is None for c in batch) and time.monotonic() < deadline:
                time.sleep(0.05)

    # --- liveliness -----------------------------------------------------------------

    def alive(self) -> set[str]:
        """The processes whose liveliness token is declared right now (by name)."""
        if self._bus is None:
            return set()
        keys = self._bus.liveliness_get(ALIVE_ALL, timeout_s=1.0)
        out = set()
        for k in keys:
            service = Topics.service_of(k)
            robot = self.topics.robot_of(k)
            if robot is None:
                out.add(service)
            else:
                out.add(f"{robot}/{service}" if self.is_fleet else service)
        return out

    def wait_alive(
        self,
        names: Sequence[str] | Mapping[str, str],
        timeout_s: float,
        *,
        cancel: threading.Event | None = None,
    ) -> None:
        """Wait until every service in ``names`` is alive; SafenavError on timeout or exit,
        when the stack stops meanwhile, or when ``cancel`` is set. A process that says it is
        compiling its kernels (:data:`START_NOTICE`) gets :data:`COMPILE_GRACE_S` more."""
        want = set(names)
        deadline = time.monotonic() + timeout_s
        seen: set[str] = set()
        told: set[str] = set()
        while time.monotonic() < deadline:
            self._check_cancelled(cancel, f"waiting for {', '.join(sorted(want))}")
            now_seen = self.alive()
            for name in sorted(now_seen - seen):
                self.say(f"  alive: {name}")
            seen = now_seen
            if want <= seen:
                return
            if self._relay_start_notices(want - seen, told):
                deadline += COMPILE_GRACE_S
                timeout_s += COMPILE_GRACE_S
            for c in self.group.dead():
                if c.name in want or c.name == ROUTER:
                    raise SafenavError(
                        f"{c.name} exited (code {c.proc.returncode}) "
                        f"during start-up; see {c.log_path}"
                    )
            time.sleep(0.2)
        raise SafenavError(f"not alive after {timeout_s:g} s: {', '.join(sorted(want - seen))}")

    def _relay_start_notices(self, waiting: set[str], told: set[str]) -> int:
        """Say once what a process still starting up says it is doing (the filter compiling
        its kernels on a first run), so a long start-up is not a silent one; how many new
        notices there were."""
        before = len(told)
        for c in self.group.children:
            if c.name not in waiting or c.name in told:
                continue
            try:
                text = c.log_path.read_text(encoding="utf-8", errors="replace")[-20_000:]
            except OSError:
                continue
            for line in text.splitlines():
                if START_NOTICE in line:
                    told.add(c.name)
                    self.say(f"  {c.name}: {line[line.index(START_NOTICE) :]}")
                    break
        return len(told) - before

    # --- faults: kill and restart -------------------------------------------------

    def kill(self, name: str, *, sig: int = signal.SIGKILL, timeout_s: float = 5.0) -> int:
        """Stop one process (default SIGKILL: a crash); returns its exit code. Meanwhile
        :meth:`failed` does not count it (it may be called from another thread)."""
        with self._lock:
            self._killing.add(name)
        try:
            code = self.group.stop_one(name, sig=sig, timeout_s=timeout_s)
        finally:
            with self._lock:
                self._killing.discard(name)
        self.codes[name] = code
        self.say(f"stopped {name} ({signal.Signals(sig).name}, exit {code})")
        return code

    def running(self, name: str) -> bool:
        """Whether ``name`` was started and has not exited."""
        try:
            return self.group.get(name).proc.poll() is None
        except KeyError:
            return False

    def restart(
        self,
        name: str,
        *,
        extra_args: Sequence[str] | None = None,
        env: Mapping[str, str] | None = None,
        cancel: threading.Event | None = None,
    ) -> float:
        """Start ``name`` again with the same command line (``extra_args`` replaces its
        extra arguments; ``env`` is added to its environment, for this and later starts);
        kills it first if it runs. Returns once it is alive, with the monotonic time it
        was started; SafenavError if ``cancel`` is set or the stack stops meanwhile (a
        process started by then is the stack's and stopped with it)."""
        if self.running(name):
            self.kill(name)
        if name != ROUTER:
            gone = time.monotonic() + 5.0  # a killed session's token goes with its TCP link
            while name in self.alive() and time.monotonic() < gone:
                self._check_cancelled(cancel, f"restarting {name}")
                time.sleep(0.1)
        if env:
            self.service_env[name] = {**self.service_env.get(name, {}), **env}
        n = self.restarts.get(name, 0) + 1
        self.restarts[name] = n
        old_log = self.out / "logs" / f"{name}.log"
        if old_log.exists():
            old_log.rename(old_log.with_name(f"{name}.{n}.log"))
        if extra_args is not None:
            self.extra_args[name] = list(extra_args)
        self._spawn(name)
        started = self.started_at[name]
        if name == ROUTER:
            wait_port(self.port, 20.0)
        else:
            self.wait_alive([name], self.ready_timeout_s, cancel=cancel)
        self.say(f"restarted {name}; alive after {time.monotonic() - started:.1f} s")
        return started

    def _check_cancelled(self, cancel: threading.Event | None, what: str) -> None:
        if self._stopping.is_set() or (cancel is not None and cancel.is_set()):
            raise SafenavError(f"cancelled while {what}")

    # --- faults: pause ------------------------------------------------------------

    def pause(self, name: str, seconds: float, *, cancel: threading.Event | None = None) -> float:
        """Stop ``name`` (SIGSTOP: it neither runs nor answers, its sockets stay open, as a
        hung process) for ``seconds``, then continue it (SIGCONT); returns how long it was
        stopped (s). Blocks; ends early when ``cancel`` is set or the stack stops. The
        process is continued also when this thread is interrupted, and :meth:`stop`
        continues every paused process before stopping it."""
        if not (math.isfinite(seconds) and seconds >= 0.0):
            raise ConfigError("must be >= 0 s", field="seconds", value=seconds)
        child = self.group.get(name)
        with self._lock:
            cancelled = cancel is not None and cancel.is_set()
            if self._stopping.is_set() or cancelled or child.proc.poll() is not None:
                return 0.0
            child.proc.send_signal(signal.SIGSTOP)
            self._paused[child.proc.pid] = child
        t = time.monotonic()
        try:
            deadline = t + seconds
            while (left := deadline - time.monotonic()) > 0.0:
                if self._stopping.wait(min(left, 0.05)) or (cancel is not None and cancel.is_set()):
                    break
        finally:
            self._resume(child)
        return time.monotonic() - t

    def paused(self) -> list[str]:
        """The names of the processes stopped by :meth:`pause` right now."""
        with self._lock:
            return [c.name for c in self._paused.values()]

    def _resume(self, child: Child) -> None:
        with self._lock:
            if self._paused.pop(child.proc.pid, None) is None:
                return
            child.proc.send_signal(signal.SIGCONT)  # a no-op once the child was reaped
        log.debug("continued %s (pid %d)", child.name, child.proc.pid)

    def resume_all(self) -> None:
        """Continue every process stopped by :meth:`pause`."""
        with self._lock:
            children = list(self._paused.values())
        for c in children:
            self._resume(c)

    # --- waiting ------------------------------------------------------------------

    def _is_world(self, name: str) -> bool:
        return name in self.procs and self.procs[name].service == "sim"

    def failed(self) -> list[Child]:
        """Processes that exited on their own, other than a world finishing its run, one being
        killed, and the live view (an observer: the run goes on without it; its log says why)."""
        with self._lock:
            killing = set(self._killing)
        out = []
        for c in self.group.dead():
            if c.name in killing:
                continue
            if c.name == LIVE:
                if not self._live_gone:
                    self._live_gone = True
                    self.say(f"the live view exited (code {c.proc.returncode}); see {c.log_path}")
                continue
            if not (self._is_world(c.name) and c.proc.returncode == 0):
                out.append(c)
        return out

    def check(self) -> None:
        """SafenavError if a process exited unexpectedly."""
        if dead := self.failed():
            names = ", ".join(f"{c.name} (exit {c.proc.returncode})" for c in dead)
            raise SafenavError(f"a service exited: {names}; see {self.out / 'logs'}")

    def wait_until(
        self,
        predicate: Callable[[Monitor], bool],
        timeout_s: float,
        *,
        poll_s: float = 0.05,
    ) -> bool:
        """Poll ``predicate(monitor)`` until true (True) or ``timeout_s`` passed (False).

        Raises SafenavError if a process exits unexpectedly meanwhile.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            if predicate(self.monitor):
                return True
            self.check()
            if time.monotonic() >= deadline:
                return False
            time.sleep(poll_s)

    def _world(self, robot: str) -> str:
        return f"{robot}/sim" if self.is_fleet else "sim"

    def world_finished(self, robot: str | None = None) -> bool:
        """``robot``'s world (default: every robot's) reported done or exited cleanly (it
        does so when done)."""
        if robot is None:
            return all(self.world_finished(t.name) for t in self.tasks)
        if self.monitors[robot].done.is_set():
            return True
        try:
            c = self.group.get(self._world(robot))
        except KeyError:
            return False
        return c.proc.poll() == 0

    def wait_done(
        self,
        timeout_s: float | None = None,
        *,
        on_tick: Callable[[], None] | None = None,
    ) -> bool:
        """Wait until every robot's run is done (True) or ``timeout_s`` (default: the
        scenario's ``max_time_s`` plus the ready timeout) passed (False)."""
        timeout = self.scn.run.max_time_s + self.ready_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        watch = self._deadlock_watch()
        while not self.world_finished():
            self.check()
            if time.monotonic() > deadline:
                return False
            if watch is not None and self._deadlocked(watch):
                return True
            if on_tick is not None:
                on_tick()
            time.sleep(0.2)
        return True

    def _deadlock_watch(self) -> DeadlockWatch | None:
        """A watch of the fleet's true poses for the deadlock outcome (None: one robot)."""
        if not self.is_fleet or len(self.tasks) < 2:
            return None
        rs = self.scn.run
        rule = DeadlockRule(rs.deadlock_speed_mps, rs.deadlock_window_s, rs.deadlock_link_m)
        radii = {t.name: self.scn.filter.radius for t in self.tasks}
        return DeadlockWatch([t.name for t in self.tasks], radii, rule)

    def _deadlocked(self, watch: DeadlockWatch) -> bool:
        """Feed ``watch`` the newest true poses; True (and :attr:`deadlock` set) when a group
        has stalled."""
        poses = [self.monitors[t.name].true_pose for t in self.tasks]
        if any(p is None for p in poses) or not math.isfinite(self.t0):
            return False
        xy = np.array([(p.x_m, p.y_m) for p in poses if p is not None])
        done = [self.monitors[t.name].done.is_set() for t in self.tasks]
        group = watch.update(self.elapsed_s(), xy, done)
        if group is None:
            return False
        self.deadlock = group
        self.say(f"deadlock: {', '.join(group)} have not moved for {watch.rule.window_s:g} s")
        return True

    def elapsed_s(self) -> float:
        """Seconds since the services were started (the world's and zones' time origin)."""
        return time.monotonic() - self.t0

    # --- results ------------------------------------------------------------------

    def record(self, robot: str | None = None) -> dict[str, Any]:
        """``robot``'s world record (default: the first robot's; written when it stops)."""
        self.stop_world()
        return read_record(self.record_path_of(robot or self.robot), self.out)

    def stop_world(self) -> None:
        """Stop every world (SIGTERM: it writes its record) that still runs."""
        for t in self.tasks:
            if self.running(self._world(t.name)):
                self.kill(self._world(t.name), sig=signal.SIGTERM, timeout_s=10.0)

    def results(self) -> dict[str, Any]:
        """Stop everything, then the run's results document (also written to results.json)."""
        self.stop_world()
        codes = self.stop()
        return write_results(self, codes)


#: Where the README tells how to open the live view and a recording in Foxglove.
LAYOUT = "docs/foxglove/safenav_layout.json"


def live_banner(host: str, port: int) -> str:
    """What ``safenav up --live`` and ``safenav view`` say about the live view."""
    return (
        f"live view on ws://{host}:{port} (Foxglove: Open connection → Foxglove WebSocket →"
        f" ws://{host}:{port}; layout {LAYOUT})"
    )


def listens(host: str, port: int) -> bool:
    """Whether something accepts TCP connections on ``host:port`` right now."""
    with contextlib.suppress(OSError), socket.create_connection((host, port), timeout=0.2):
        return True
    return False


def zone_reach_m(scn: Scenario, field: DistanceField, filt: FilterConfig | None = None) -> float:
    """The reach (m) of the filter ``filt`` (default the scenario's, which every robot of
    ``scn`` runs alone), on ``field`` (the static map's), with the node's timeouts: what the
    EDF server builds zone parts for. The filter's own check
    (:meth:`SafetyFilterCore.set_field`) refuses a field built for less."""
    return (filt or scn.filter).reach_m(
        scn.plant,
        max_pose_age_s=scn.stack.pose_timeout_s,
        field_margin_m=field.margin,
        lipschitz_defect_m=field.lipschitz_defect_m,
        max_velocity_age_s=scn.stack.velocity_timeout_s,
    )


def read_record(path: Path, out: Path) -> dict[str, Any]:
    """A world's record (``trajectory.json``); SafenavError naming the logs if it is missing."""
    if not path.is_file():
        raise SafenavError(f"the world wrote no trajectory ({path}); see {out / 'logs'}")
    doc: dict[str, Any] = json.loads(path.read_text())
    return doc


def write_results(
    stack: Stack, codes: dict[str, int], *, interrupted: bool = False
) -> dict[str, Any]:
    """The run's results document (one robot, or the fleet's), written to results.json;
    with ``interrupted`` a world that had not finished gives the outcome ``interrupted``."""
    unfinished = "interrupted" if interrupted else "stuck"
    if stack.is_fleet:
        doc = fleet_results(
            stack.scn,
            stack.out,
            stack.tasks,
            stack.monitors,
            codes,
            unfinished=unfinished,
            aware=stack.aware,
            deadlock=stack.deadlock,
        )
    else:
        doc = results(stack.scn, stack.path, stack.out, stack.monitor, codes, unfinished=unfinished)
    doc["interrupted"] = interrupted
    atomic_write_json(stack.out / "results.json", doc)
    return doc


def scenario_faults(scn: Scenario, path: Path) -> dict[str, list[dict[str, Any]]]:
    """The scenario's ``faults:`` section, checked: known service names, valid rules."""
    faults: dict[str, list[dict[str, Any]]] = dict(getattr(scn, "faults", None) or {})
    for name, rules in faults.items():
        if name not in SERVICES:
            raise ConfigError(
                f"unknown service; known: {', '.join(SERVICES)}",
                source=path,
                field=f"faults.{name}",
            )
        FaultSpec.from_dict(rules, source=f"{path}: faults.{name}")
    return faults
