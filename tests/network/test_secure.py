"""The secure stack over real processes: mutual TLS to the router and per-service access control.

Router (``--tls-dir --acl``) plus edf_server, external_sensor, safety_filter
and sim, each with its own certificate. Measured, with real subscribers:

- a process without a certificate cannot open a session;
- a process with a valid certificate of the wrong identity cannot publish
  the safe velocity or a zone list: nothing it sends reaches a subscriber,
  the field is not rebuilt, and the stack keeps running meanwhile.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from safenav.bus.zenoh_bus import CONNECT_TIMEOUT_S, ZenohBus, ZenohBusConfig
from safenav.errors import ConfigError
from safenav.field import DistanceField
from safenav.messages import (
    FieldDeltaMsg,
    FieldMsg,
    FilterStatus,
    VelocityCommand,
    Zone,
    ZoneList,
    decode,
    encode,
)
from safenav.procs import ProcessGroup, free_port, wait_port
from safenav.security.certs import init_certs, load_identity
from safenav.security.zenoh_config import tls_entries
from safenav.topics import ALIVE_ALL, Topics
from sim.scenario import builtin_scenario

pytestmark = [pytest.mark.network, pytest.mark.slow, pytest.mark.timeout(180)]

T = Topics("r1")
SCENARIO = str(builtin_scenario("net_zone_on_route"))
SERVICES = {
    "edf_server": ("services.edf_server", ["--scenario", SCENARIO]),
    "external_sensor": ("services.external_sensor", ["--scenario", SCENARIO]),
    "safety_filter": ("robot.safety_filter", ["--scenario", SCENARIO]),
    "sim": ("sim", ["--scenario", SCENARIO]),
}


def _wait(cond: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


#: How long a refused client keeps trying (s): retries do not get it in either.
REFUSED_WAIT_S = 2.0


def _client(
    endpoint: str, certs: Path, identity: str, *, wait_s: float = CONNECT_TIMEOUT_S
) -> ZenohBus:
    return ZenohBus.open(
        ZenohBusConfig(
            mode="client",
            connect=(endpoint,),
            dispatch="direct",
            retry_period_init_ms=100,
            connect_timeout_s=wait_s,
            extra=tls_entries(load_identity(certs, identity)),
        )
    )


@dataclass
class Heard:
    """What the monitor (identity ``launcher``) receives."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    cmds: list[VelocityCommand] = field(default_factory=list)
    zones: list[ZoneList] = field(default_factory=list)
    fields: list[FieldMsg] = field(default_factory=list)
    deltas: list[FieldDeltaMsg] = field(default_factory=list)
    status: list[FilterStatus] = field(default_factory=list)
    undecodable: int = 0

    def add(self, cls: type, into: list) -> Callable[[str, bytes], None]:  # type: ignore[type-arg]
        def cb(_key: str, payload: bytes) -> None:
            try:
                msg = decode(payload, cls)
            except Exception:
                with self.lock:
                    self.undecodable += 1
                return
            with self.lock:
                into.append(msg)

        return cb


@dataclass
class SecureStack:
    endpoint: str
    certs: Path
    group: ProcessGroup
    monitor: ZenohBus
    heard: Heard


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SecureStack]:
    tmp = tmp_path_factory.mktemp("secure")
    certs = tmp / "certs"
    init_certs(certs)
    port = free_port()
    endpoint = f"tls/127.0.0.1:{port}"
    group = ProcessGroup(tmp / "logs")
    monitor: ZenohBus | None = None
    try:
        group.start(
            "router",
            "safenav.router",
            ["--listen", endpoint, "--tls-dir", str(certs), "--acl", "--log-level", "WARNING"],
        )
        wait_port(port, 20.0)
        bus_args = ["--robot", "r1", "--mode", "client", "--connect", endpoint]
        for name, (module, args) in SERVICES.items():
            group.start(name, module, [*bus_args, "--tls-dir", str(certs), *args])
        monitor = _client(endpoint, certs, "launcher")
        heard = Heard()
        monitor.subscribe(T.cmd_safe, heard.add(VelocityCommand, heard.cmds))
        monitor.subscribe(T.zones, heard.add(ZoneList, heard.zones), history=True)
        monitor.subscribe(T.field, heard.add(FieldMsg, heard.fields), history=True)
        monitor.subscribe(T.field_delta, heard.add(FieldDeltaMsg, heard.deltas), history=True)
        monitor.subscribe(T.filter_status, heard.add(FilterStatus, heard.status))

        def all_alive() -> bool:
            keys = monitor.liveliness_get(ALIVE_ALL, timeout_s=1.0) if monitor else []
            return {Topics.service_of(k) for k in keys} >= set(SERVICES)

        if not _wait(all_alive, 60.0):
            logs = {c.name: c.log_path.read_text()[-800:] for c in group.children}
            raise AssertionError(f"secure stack did not come up: {logs}")
        yield SecureStack(endpoint, certs, group, monitor, heard)
    finally:
        if monitor is not None:
            monitor.close()
        group.stop()


def _free_point(f: DistanceField) -> tuple[float, float]:
    """A point at least 0.8 m from every obstacle of ``f``."""
    xmin, ymin, xmax, ymax = f.bounds
    for i in range(1, 20):
        for j in range(1, 20):
            x, y = xmin + (xmax - xmin) * i / 20, ymin + (ymax - ymin) * j / 20
            if f.query(x, y)[0] > 0.8:
                return x, y
    raise AssertionError("no free point in the field")


def _filtering(heard: Heard) -> bool:
    with heard.lock:
        return any(s.mode.value == "filtering" or s.field_version for s in heard.status[-5:])


def test_every_service_runs_over_mtls_with_its_own_certificate(stack: SecureStack) -> None:
    h = stack.heard
    assert _wait(lambda: len(h.cmds) > 10 and len(h.fields) >= 1, 20.0)
    assert _wait(lambda: _filtering(h), 20.0)
    with h.lock:
        assert {c.source for c in h.cmds} == {"safety_filter"}
        assert h.status[-1].field_version is not None


def test_a_process_without_a_certificate_cannot_connect(stack: SecureStack) -> None:
    no_cert = ZenohBusConfig(
        mode="client",
        connect=(stack.endpoint,),
        connect_timeout_s=REFUSED_WAIT_S,
        extra={"transport/link/tls/root_ca_certificate": str(stack.certs / "ca.pem")},
    )
    with pytest.raises(ConfigError, match="cannot open Zenoh session"):
        ZenohBus.open(no_cert)
    # Plain TCP to the TLS port does not give a session either.
    plain = ZenohBusConfig(
        mode="client",
        connect=(stack.endpoint.replace("tls/", "tcp/"),),
        connect_timeout_s=REFUSED_WAIT_S,
    )
    with pytest.raises(ConfigError, match="cannot open Zenoh session"):
        ZenohBus.open(plain)


def test_a_certificate_from_another_ca_is_refused(stack: SecureStack, tmp_path: Path) -> None:
    other = tmp_path / "rogue-ca"
    init_certs(other, identities=("safety_filter",))
    with pytest.raises(ConfigError, match="cannot open Zenoh session"):
        _client(stack.endpoint, other, "safety_filter", wait_s=REFUSED_WAIT_S)


def test_a_valid_certificate_of_the_wrong_identity_cannot_drive_the_robot(
    stack: SecureStack,
) -> None:
    h = stack.heard
    assert _wait(lambda: len(h.fields) >= 1 and len(h.cmds) > 0, 20.0)
    rogue = _client(stack.endpoint, stack.certs, "planner")  # valid CA, wrong identity
    try:
        with h.lock:
            n_fields, n_deltas, n_zone_lists = len(h.fields), len(h.deltas), len(h.zones)
            first = DistanceField.from_bytes(h.fields[-1].data)
        # A rogue zone on free space: if the EDF server took it, d there would drop below 0.
        cx, cy = _free_point(first)
        evil_cmd = VelocityCommand(vx_mps=5.0, vy_mps=0.0, source="rogue", seq=2**40)
        square = [
            (cx - 0.2, cy - 0.2),
            (cx + 0.2, cy - 0.2),
            (cx + 0.2, cy + 0.2),
            (cx - 0.2, cy + 0.2),
        ]
        crate = Zone(zone_id="rogue", polygon=square)
        evil_zones = ZoneList(zones=[crate], seq=2**40)
        t_end = time.monotonic() + 3.0
        sent = 0
        while time.monotonic() < t_end:
            rogue.publish(T.cmd_safe, encode(evil_cmd))
            rogue.publish(T.zones, encode(evil_zones), reliable=True)
            rogue.publish_latched(T.zones, encode(evil_zones))
            sent += 1
            time.sleep(0.01)
        time.sleep(1.0)
        with h.lock:
            sources = {c.source for c in h.cmds}
            zone_ids = {z.zone_id for zl in h.zones for z in zl.zones}
            new_fields = [DistanceField.from_bytes(f.data) for f in h.fields[n_fields:]]
            # a zone change goes out as a delta on the base: every one heard since, applied
            new_fields += [first.with_zone_delta(d.data) for d in h.deltas[n_deltas:]]
            n_zone_lists_after = len(h.zones)
            recent = list(h.cmds[-20:])
        assert sent > 100
        assert sources == {"safety_filter"}  # no rogue command reached the subscriber
        assert "rogue" not in zone_ids
        # The EDF server never saw the rogue zones: no field it sent since (whole or as a
        # delta) contains them, nor the current field it answers a query with.
        assert new_fields, "no field re-send heard in 4 s"
        current = [decode(r, FieldMsg) for r in stack.monitor.query(T.field_query, timeout_s=2.0)]
        assert current, "the EDF server answered no field query"
        for f in [*new_fields, *(DistanceField.from_bytes(c.data) for c in current)]:
            assert f.query(cx, cy)[0] > 0.3
        assert n_zone_lists_after >= n_zone_lists
        # The stack kept running meanwhile: fresh filter output at its own rate.
        assert recent
        assert all(math.hypot(c.vx_mps, c.vy_mps) < 5.0 for c in recent)
        assert not stack.group.dead()
        alive = stack.monitor.liveliness_get(ALIVE_ALL, timeout_s=1.0)
        assert {Topics.service_of(k) for k in alive} >= set(SERVICES)
    finally:
        rogue.close()


def test_a_wrong_identity_cannot_impersonate_a_service_liveliness(stack: SecureStack) -> None:
    rogue = _client(stack.endpoint, stack.certs, "planner")
    try:
        rogue.declare_liveliness(T.alive("path_follower"))
        time.sleep(0.5)
        alive = stack.monitor.liveliness_get(ALIVE_ALL, timeout_s=1.0)
        assert "path_follower" not in {Topics.service_of(k) for k in alive}
    finally:
        rogue.close()
