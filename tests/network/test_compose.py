"""The docker-compose stack with the real engine: one container per service plus the router.

Builds (cached) the debootstrap base image, the host wheelhouse and the
``safenav`` image, brings the stack up under a unique project name on the
default scenario (the Fig. 1 room), and checks the world's record: the robot
reached the goal and its true state never left the safe set. The stack is
always taken down (``down -v``). Skips when no Docker engine answers (CI runs
``scripts/ci_setup.sh`` first).

Two variants: plain TCP (docker-compose.yml) and secure (+ docker-compose.secure.yml:
a one-shot certs step, mutual TLS to ``tls/router:7447`` and the router's access
control; every service must open its session with its own certificate).
"""

from __future__ import annotations

import json
import logging
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.network.compose import BASE_TAG, ROOT, build_images, engine_reason, timed

log = logging.getLogger(__name__)
SCENARIO = "fig1_room"

pytestmark = [pytest.mark.docker, pytest.mark.slow, pytest.mark.timeout(900)]


@pytest.mark.parametrize("secure", [False, True], ids=["plain", "secure"])
def test_compose_stack_reaches_goal_safely(
    tmp_path: Path, record_property: object, secure: bool
) -> None:
    if reason := engine_reason():
        pytest.skip(reason)
    out = tmp_path / "compose"
    out.mkdir()
    project = f"sntest{random.getrandbits(32):08x}"
    env = {
        **os.environ,
        "SAFENAV_BASE": BASE_TAG,
        "SCENARIO": SCENARIO,
        "SAFENAV_OUT": str(out),
        "SAFENAV_UID": str(os.getuid()),
        "PYTHON": sys.executable,
    }
    times: dict[str, float] = {}
    compose = ["docker-compose", "-p", project, "-f", "docker-compose.yml"]
    if secure:
        compose += ["-f", "docker-compose.secure.yml"]
    times.update(build_images(compose, env, service="router"))
    try:
        # the zone timeline's shared origin (containers share the host's monotonic clock)
        env["SAFENAV_T0"] = repr(time.monotonic())
        if secure:
            times["certs_s"], _ = timed([*compose, "run", "--rm", "certs"], env, 120)
        up = [*compose, "up", "--abort-on-container-exit", "--exit-code-from", "sim"]
        times["run_s"], logs = timed(up, env, 300)
    finally:
        subprocess.run(
            [*compose, "down", "-v", "--remove-orphans"],
            cwd=ROOT,
            env=env,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            timeout=120,
            check=False,
        )
    log.info("compose times: %s", times)
    assert callable(record_property)
    for k, v in times.items():
        record_property(k, round(v, 2))
    rec_path = out / "trajectory.json"
    assert rec_path.is_file(), f"the world wrote no record; compose output:\n{logs[-3000:]}"
    rec = json.loads(rec_path.read_text())
    assert rec["outcome"] == "reached", rec["outcome"]
    assert not rec["violated"]
    assert min(rec["true_h_m"]) >= 0.0, "the true robot left the safe set"
    assert rec["counts"]["ticks"] > 0
    if secure:
        for name in ("edf_server", "planner", "external_sensor", "safety_filter", "path_follower"):
            assert f"mutual TLS as '{name}'" in logs, name
