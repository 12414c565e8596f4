"""A fleet across two networks under the real Docker engine, and the link between them cut.

``docker-compose.fleet.yml``: the edge (router + EDF server, planner, external
sensor) on one network, two robots (filter, follower, world each) on another
behind their own router, the routers meshed over a third network — the only
link. The test brings it up under a unique project name, watches both robots
through the robot router's port on the host's loopback, and mid-run takes the
robot router off the link (``docker network disconnect``) for several seconds:
every robot keeps its last field and keeps filtering (its pose and reference
are onboard) while the edge is gone; then the link heals (``docker network
connect``), the edge is heard again (a field re-send or a new version), and
both robots finish without a true-state violation. The stack is always taken
down (``down -v``).
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from app.monitor import Monitor
from app.results import common_grid
from safenav.bus.zenoh_bus import ZenohBus, ZenohBusConfig
from safenav.messages import FilterMode
from safenav.procs import free_port
from safenav.topics import ALIVE_ALL, Topics
from sim.scenario import builtin_scenario, load_scenario
from tests.network.compose import BASE_TAG, ROOT, build_images, engine_reason, timed

log = logging.getLogger(__name__)
pytestmark = [pytest.mark.docker, pytest.mark.slow, pytest.mark.timeout(900)]

ROBOTS = ("r1", "r2")
#: The scenario the compose fleet runs.
SCENARIO = builtin_scenario("fleet_corridor")
#: How long the link is cut (s): longer than the 2.5 s the cut router takes to notice.
CUT_S = 6.0
#: Longest wait for the robots' side to notice the cut (Zenoh's lease, 10 s, and a margin).
DROP_S = 16.0


def _docker(*argv: str) -> str:
    r = subprocess.run(
        ["docker", *argv], capture_output=True, text=True, timeout=60, check=False, cwd=ROOT
    )
    assert r.returncode == 0, f"docker {' '.join(argv)}: {r.stderr.strip()}"
    return r.stdout.strip()


def _container(project: str, service: str) -> str:
    """The id of a compose service's container (compose 1.x names it project_service_1)."""
    out = _docker("ps", "-aq", "--filter", f"label=com.docker.compose.project={project}",
                  "--filter", f"label=com.docker.compose.service={service}")  # fmt: skip
    assert out, f"no container of {service}"
    return out.splitlines()[0]


def _exited(project: str, service: str) -> bool:
    state = _docker("inspect", "-f", "{{.State.Status}} {{.State.ExitCode}}",
                    _container(project, service))  # fmt: skip
    return state.startswith("exited")


def _wait(cond: object, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():  # type: ignore[operator]
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


def test_fleet_across_two_networks_keeps_filtering_through_a_cut_link(tmp_path: Path) -> None:
    if reason := engine_reason():
        pytest.skip(reason)
    out = tmp_path / "fleet"
    out.mkdir()
    project = f"snfleet{random.getrandbits(32):08x}"
    port = free_port()
    env = {
        **os.environ,
        "SAFENAV_BASE": BASE_TAG,
        "SAFENAV_OUT": str(out),
        "SAFENAV_UID": str(os.getuid()),
        "SAFENAV_FLEET_PORT": str(port),
        "PYTHON": sys.executable,
    }
    compose = ["docker-compose", "-p", project, "-f", "docker-compose.fleet.yml"]
    times = build_images(compose, env, service="edge-router")
    t_origin = math.nan
    monitors = {r: Monitor() for r in ROBOTS}
    bus: ZenohBus | None = None
    try:
        t_origin = time.monotonic()
        env["SAFENAV_T0"] = repr(t_origin)
        times["up_s"], _ = timed([*compose, "up", "-d"], env, 300)
        bus = ZenohBus.open(ZenohBusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",)))
        for r, m in monitors.items():
            t = Topics(r)
            bus.subscribe(t.filter_status, m.on_filter)
            bus.subscribe(t.world_status, m.on_world)
            bus.subscribe(t.pose_true, m.on_true_pose)

        def filtering() -> bool:
            return all(
                m.filter is not None
                and m.filter.mode is FilterMode.FILTERING
                and m.filter.field_version is not None
                for m in monitors.values()
            )

        _wait(filtering, 180.0, "both robots filtering with a field")

        def edge_heard() -> bool:
            assert bus is not None
            keys = bus.liveliness_get(ALIVE_ALL, timeout_s=1.0)
            return {"edf_server", "planner"} <= {Topics.service_of(k) for k in keys}

        assert edge_heard()  # the edge's tokens reach the robots' side across the mesh
        # cut the only link between the robots' network and the edge's
        router = _container(project, "robot-router")
        link = f"{project}_link"
        _docker("network", "disconnect", link, router)
        t_cut = time.monotonic()
        # A cut link is noticed when Zenoh's lease runs out (10 s by default), unless the
        # disconnect also resets the TCP connection: wait for either.
        _wait(lambda: not edge_heard(), DROP_S, "the edge to drop out of the robots' side")
        time.sleep(max(0.0, t_cut + CUT_S - time.monotonic()))
        settled = t_cut + 0.5  # what was in flight at the cut has arrived
        during = {r: m.since(m.filter_history, settled) for r, m in monitors.items()}
        # the version each robot held once the cut settled (a zone delta may have come just
        # before the cut: the version is taken then, not when the robots first filtered)
        held = {
            r: [st.field_version for t, st in m.since(m.filter_history) if t < settled][-1]
            for r, m in monitors.items()
        }
        _docker("network", "connect", link, router)
        for r, statuses in during.items():
            end = monitors[r].done_at
            driving = [st for t, st in statuses if end is None or t < end]
            assert len(driving) >= 10, (r, len(driving))
            # the robot kept its last field and kept filtering: its pose and reference are
            # onboard, the edge's part (plans, zones, the field) waits for the link
            assert {st.field_version for st in driving} == {held[r]}, r
            assert all(st.mode is FilterMode.FILTERING for st in driving), [
                st.mode for st in driving
            ]  # also: never stale_neighbour, the other robot heard all along
            assert driving[-1].counts.get("announcements", 0) > 0, r
        _wait(edge_heard, 60.0, "the edge to be heard again after the heal")
        _wait(lambda: all(_exited(project, f"{r}-sim") for r in ROBOTS), 240.0, "both runs")
    finally:
        if bus is not None:
            bus.close()
        subprocess.run(
            [*compose, "down", "-v", "--remove-orphans"],
            cwd=ROOT,
            env=env,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            timeout=120,
            check=False,
        )
    log.info("fleet compose times: %s", times)
    recs = {}
    for r in ROBOTS:
        rec = json.loads((out / r / "trajectory.json").read_text())
        assert rec["robot"] == r
        assert rec["outcome"] == "reached", (r, rec["outcome"])
        assert not rec["violated"], r
        assert min(rec["true_h_m"]) >= 0.0, r
        recs[r] = rec
    # the two robots kept apart: over the whole run and during the cut (the record's clock
    # is t since SAFENAV_T0)
    grid, pos = common_grid(recs)
    radii = 2 * load_scenario(SCENARIO).filter.radius
    sep = np.hypot(*(pos["r1"] - pos["r2"]).T) - radii
    assert float(sep.min()) >= 0.0, float(sep.min())
    cut = (grid >= t_cut - t_origin) & (grid <= t_cut - t_origin + CUT_S)
    assert cut.any()
    assert float(sep[cut].min()) >= 0.0
