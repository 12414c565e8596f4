"""Shared by the tests that run the stack under the real Docker engine."""

from __future__ import annotations

import shutil
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BASE_TAG = "safenav-base:bookworm"


def engine_reason() -> str | None:
    for tool in ("docker", "docker-compose"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (run scripts/ci_setup.sh as root)"
    try:
        r = subprocess.run(
            ["docker", "info"], capture_output=True, text=True, timeout=20, check=False
        )
    except subprocess.TimeoutExpired:
        return "`docker info` did not answer within 20 s"
    if r.returncode != 0:
        return f"no Docker engine answers (`docker info`: {r.stderr.strip()[:200]})"
    return None


def timed(argv: Sequence[str], env: dict[str, str], timeout_s: float) -> tuple[float, str]:
    """Run a command from the repository root; returns (seconds, output); fails on error."""
    t = time.monotonic()
    r = subprocess.run(
        list(argv),
        cwd=ROOT,
        env=env,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )
    dt = time.monotonic() - t
    out = r.stdout + r.stderr
    assert r.returncode == 0, f"{' '.join(argv)} exited {r.returncode}:\n{out[-3000:]}"
    return dt, out


def build_images(compose: Sequence[str], env: dict[str, str], *, service: str) -> dict[str, float]:
    """The debootstrap base image, the wheelhouse and the safenav image (all cached); the
    seconds each took."""
    times: dict[str, float] = {}
    times["base_image_s"], _ = timed(["scripts/build_base_image.sh", BASE_TAG], env, 600)
    times["wheelhouse_s"], _ = timed(["scripts/build_wheelhouse.sh"], env, 600)
    times["image_s"], _ = timed([*compose, "build", service], env, 900)
    return times
