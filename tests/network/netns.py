"""Real-network faults for tests: two network namespaces that the test owns, one veth link.

:class:`NetnsLab` creates namespaces ``sn<id>e`` ("edge") and ``sn<id>r``
("robot"), unique per run, joined by a veth pair with addresses from a /30
of TEST-NET-1 (192.0.2.0/24, RFC 5737). The addresses exist only inside those
namespaces, so traffic stays between them. Faults are applied by the OS on
the edge end of the link:

- ``tc … netem`` (loss, delay, rate) when the kernel has it (detected);
- else ``tbf`` rate limiting and ``iptables -m statistic --mode random
  --probability P -j DROP`` (both directions of the edge interface); delay
  is then unavailable (inject it at the bus layer instead).

Processes are started inside a namespace with ``ip netns exec`` (which execs,
so the recorded pid is the service's own) and owned by a
:class:`safenav.procs.ProcessGroup`. :meth:`NetnsLab.close` stops them by pid,
then deletes the namespaces (and with them the veth, qdiscs and rules).

Also runnable as a probe: ``python netns.py probe --connect EP --out FILE
[--x X --y Y --vx VX --vy VY --rate HZ]`` publishes a fixed pose estimate x̂
and reference u_ref at ``rate`` Hz and appends every FilterStatus and u_safe
it hears to FILE as JSON lines; it stops publishing the pose once
``FILE.stop_pose`` exists.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from safenav.procs import Child, ProcessGroup

log = logging.getLogger(__name__)

Side = Literal["edge", "robot"]
SIDES: tuple[Side, Side] = ("edge", "robot")


def unavailable_reason() -> str | None:
    """Why namespace tests cannot run here (None: they can)."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "iproute2 (ip) is not installed"
    probe = f"snprobe{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True, check=False)
    if r.returncode != 0:
        return f"`ip netns add` failed: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True, check=False)
    return None


def _run(argv: Sequence[str], *, check: bool = True) -> subprocess.CompletedProcess[str]:
    r = subprocess.run(list(argv), capture_output=True, text=True, check=False)
    if check and r.returncode != 0:
        msg = f"{' '.join(argv)} failed ({r.returncode}): {r.stderr.strip()}"
        raise RuntimeError(msg)
    return r


@dataclass
class NetnsLab:
    """Two owned namespaces and a veth link between them (see the module docstring)."""

    log_dir: Path
    #: A filter node config for the robot side's filter (None: the scenario's filter).
    filter_config: Path | None = None
    run_id: str = field(default_factory=lambda: f"{random.getrandbits(24):06x}")
    netem: bool = False
    group: ProcessGroup = field(init=False)
    _created: list[str] = field(default_factory=list, init=False)

    def __post_init__(self) -> None:
        self.group = ProcessGroup(self.log_dir)
        # one /30 of 192.0.2.0/24: .4k+1 (edge) and .4k+2 (robot)
        self._base = 4 * (int(self.run_id, 16) % 64)

    # names -----------------------------------------------------------------
    def ns(self, side: Side) -> str:
        """The namespace name of one side."""
        return f"sn{self.run_id}{side[0]}"

    def iface(self, side: Side) -> str:
        """The veth end inside one side (names ≤ 15 characters)."""
        return f"v{self.run_id}{side[0]}"

    def ip(self, side: Side) -> str:
        """The address of one side's veth end (TEST-NET-1, inside the namespaces only)."""
        return f"192.0.2.{self._base + (1 if side == 'edge' else 2)}"

    # life cycle --------------------------------------------------------------
    def setup(self) -> NetnsLab:
        """Create both namespaces, the veth pair, addresses; detect netem."""
        for side in SIDES:
            _run(["ip", "netns", "add", self.ns(side)])
            self._created.append(self.ns(side))
            _run(["ip", "-n", self.ns(side), "link", "set", "lo", "up"])
        e, r = self.iface("edge"), self.iface("robot")
        _run(["ip", "-n", self.ns("edge"), "link", "add", e, "type", "veth", "peer", "name", r])
        _run(["ip", "-n", self.ns("edge"), "link", "set", r, "netns", self.ns("robot")])
        for side in SIDES:
            _run(
                [
                    "ip",
                    "-n",
                    self.ns(side),
                    "addr",
                    "add",
                    f"{self.ip(side)}/30",
                    "dev",
                    self.iface(side),
                ]
            )
            _run(["ip", "-n", self.ns(side), "link", "set", self.iface(side), "up"])
        self.netem = self._detect_netem()
        log.info("netns lab %s: netem %s", self.run_id, "available" if self.netem else "absent")
        return self

    def _detect_netem(self) -> bool:
        cmd = ["tc", "qdisc", "add", "dev", "lo", "root", "netem", "delay", "1ms"]
        ok = self.exec("edge", cmd, check=False).returncode == 0
        if ok:
            self.exec("edge", ["tc", "qdisc", "del", "dev", "lo", "root"], check=False)
        return ok

    def close(self) -> None:
        """Stop every process (by pid), then delete the namespaces. Idempotent."""
        self.group.stop(timeout_s=3.0)
        for ns in reversed(self._created):
            pids = _run(["ip", "netns", "pids", ns], check=False).stdout.split()
            for pid in pids:  # only processes inside a namespace this lab created
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
            _run(["ip", "netns", "del", ns], check=False)
        self._created.clear()

    def __enter__(self) -> NetnsLab:
        try:
            return self.setup()
        except BaseException:
            self.close()
            raise

    def __exit__(self, *exc: object) -> None:
        self.close()

    # commands ----------------------------------------------------------------
    def exec(
        self, side: Side, argv: Sequence[str], *, check: bool = True
    ) -> subprocess.CompletedProcess[str]:
        """Run a short command inside one namespace and wait for it."""
        return _run(["ip", "netns", "exec", self.ns(side), *argv], check=check)

    def start(self, side: Side, name: str, argv: Sequence[str]) -> Child:
        """Start a long-running command inside one namespace, owned by the lab."""
        return self.group.start_argv(name, ["ip", "netns", "exec", self.ns(side), *argv])

    def start_module(self, side: Side, name: str, module: str, args: Sequence[str]) -> Child:
        """``python -m module *args`` inside one namespace (this interpreter)."""
        return self.start(side, name, [sys.executable, "-m", module, *args])

    # faults on the edge end of the link ----------------------------------------
    def drops_unavailable(self) -> str | None:
        """Why packet drops cannot be applied here (None: they can): without netem they are
        iptables rules, and iptables may not be installed (a test then skips, saying what to
        install, as the Docker tests do without an engine)."""
        if self.netem or shutil.which("iptables") is not None:
            return None
        return (
            "the kernel has no netem and iptables is not installed: OS-level packet drops"
            " cannot be applied (apt-get install iptables; scripts/ci_setup.sh installs it)"
        )

    def shape(self, *, loss: float = 0.0, rate_kbit: int | None = None) -> str:
        """Drop each packet with probability ``loss`` (both directions) and limit the
        edge → robot rate to ``rate_kbit`` kbit/s; replaces earlier faults.
        Returns what was applied."""
        self.clear_faults()
        dev = self.iface("edge")
        done: list[str] = []
        if self.netem:
            opts = []
            if loss > 0:
                opts += ["loss", f"{100 * loss:g}%"]
            if rate_kbit:
                opts += ["rate", f"{rate_kbit}kbit"]
            if opts:
                self.exec("edge", ["tc", "qdisc", "replace", "dev", dev, "root", "netem", *opts])
                done.append("netem " + " ".join(opts))
            return ", ".join(done) or "none"
        if rate_kbit:
            self.exec(
                "edge",
                ["tc", "qdisc", "replace", "dev", dev, "root", "tbf", "rate", f"{rate_kbit}kbit",
                 "burst", "32kbit", "latency", "400ms"],
            )  # fmt: skip
            done.append(f"tbf rate {rate_kbit} kbit/s")
        if loss > 0:
            match = (
                ["-m", "statistic", "--mode", "random", "--probability", f"{loss:g}"]
                if loss < 1
                else []
            )
            for chain, flag in (("INPUT", "-i"), ("OUTPUT", "-o")):
                self.exec("edge", ["iptables", "-A", chain, flag, dev, *match, "-j", "DROP"])
            done.append(f"iptables drop p={loss:g} (in and out)")
        return ", ".join(done) or "none"

    def partition(self) -> str:
        """Drop every packet on the link (an OS-level partition)."""
        return self.shape(loss=1.0)

    def clear_faults(self) -> None:
        """Remove qdiscs and drop rules on the edge end."""
        self.exec("edge", ["tc", "qdisc", "del", "dev", self.iface("edge"), "root"], check=False)
        if shutil.which("iptables"):
            for chain in ("INPUT", "OUTPUT"):
                self.exec("edge", ["iptables", "-F", chain], check=False)


# ---------------------------------------------------------------------------
# probe: a robot-side stand-in for the world and the follower
# ---------------------------------------------------------------------------
def read_probe(path: Path) -> list[dict[str, object]]:
    """The JSON lines a probe wrote so far."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            out.append(json.loads(line))
    return out


def _probe(argv: Sequence[str]) -> int:
    from safenav.bus import ZenohBus, ZenohBusConfig
    from safenav.messages import (
        FilterStatus,
        MeasuredVelocity,
        Pose2D,
        VelocityCommand,
        decode,
        encode,
    )
    from safenav.topics import Topics

    ap = argparse.ArgumentParser(prog="netns.py probe")
    ap.add_argument("--connect", required=True)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--x", type=float, default=1.0)
    ap.add_argument("--y", type=float, default=1.0)
    ap.add_argument("--vx", type=float, default=0.3)
    ap.add_argument("--vy", type=float, default=0.0)
    ap.add_argument("--rate", type=float, default=20.0)
    a = ap.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    topics = Topics("r1")
    lock = threading.Lock()
    fh = a.out.open("a", buffering=1)
    t0 = time.monotonic()

    def write(doc: dict[str, object]) -> None:
        with lock:
            fh.write(json.dumps({"t_s": time.monotonic() - t0, **doc}) + "\n")

    def on_status(_key: str, payload: bytes) -> None:
        with contextlib.suppress(Exception):
            write({"kind": "status", **decode(payload, FilterStatus).model_dump(mode="json")})

    def on_safe(_key: str, payload: bytes) -> None:
        with contextlib.suppress(Exception):
            m = decode(payload, VelocityCommand)
            write({"kind": "safe", "vx_mps": m.vx_mps, "vy_mps": m.vy_mps})

    bus = ZenohBus.open(ZenohBusConfig(mode="peer", connect=(a.connect,)))
    subs = [bus.subscribe(topics.filter_status, on_status), bus.subscribe(topics.cmd_safe, on_safe)]
    stop_pose = a.out.with_name(a.out.name + ".stop_pose")
    seq = 0
    try:
        while not stop.wait(1.0 / a.rate):
            seq += 1
            now = time.monotonic()
            if not stop_pose.exists():
                pose = Pose2D(seq=seq, stamp_s=now, x_m=a.x, y_m=a.y)
                bus.publish(topics.pose_estimate, encode(pose))
                # the probe's robot stands at its pose: its odometry says so
                odom = MeasuredVelocity(
                    seq=seq, stamp_s=now, vx_mps=0.0, vy_mps=0.0, source="probe"
                )
                bus.publish(topics.velocity, encode(odom))
            ref = VelocityCommand(seq=seq, stamp_s=now, vx_mps=a.vx, vy_mps=a.vy, source="probe")
            bus.publish(topics.cmd_ref, encode(ref))
    finally:
        for s in subs:
            s.close()
        bus.close()
        fh.close()
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "probe":
        logging.basicConfig(level=logging.INFO)
        sys.exit(_probe(sys.argv[2:]))
    sys.exit(f"usage: {sys.argv[0]} probe --connect EP --out FILE")
