"""Monte Carlo runs on a Dask distributed cluster (``--scheduler ADDRESS``).

:func:`dask_executor` connects to a running scheduler (``tcp://HOST:PORT``, or
a scheduler file ``*.json`` as written by ``dask scheduler --scheduler-file``),
waits for a worker, checks every registered worker, and yields a
:class:`concurrent.futures.Executor` (``Client.get_executor``), so the campaign
drives the cluster with the same loop as its process pool.

A worker runs :func:`sim.experiments.monte_carlo.run_one` itself, so it must
import this project in the same version and read the scenario files: a
shipped scenario is sent by name (found in the worker's own install), any
other by its absolute path (the same path on the workers, e.g. a shared
file system). Before the first run :func:`worker_info` is run on every worker
and compared with the client's own (:func:`mismatches`): a worker whose
project files differ, or that lacks a scenario file or has another version
of it, stops the campaign with a :class:`ConfigError` naming the worker.
``distributed`` itself warns when the Python, dask or msgpack versions of the
client, scheduler and workers differ.
"""

from __future__ import annotations

import hashlib
import importlib
import logging
import sys
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import Executor
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from safenav.errors import ConfigError
from sim.scenario import SCENARIO_DIR, scenario_path

log = logging.getLogger(__name__)

#: The packages a run imports; their files make the code fingerprint.
PACKAGES = ("safenav", "robot", "services", "sim")
#: Runs in flight per worker thread (as the process pool keeps 4 per process).
IN_FLIGHT_PER_THREAD = 4
CONNECT_TIMEOUT_S = 20.0
WORKER_WAIT_S = 60.0
FLAG = "--scheduler"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def code_fingerprint() -> str:
    """SHA-256 over the relative paths and contents of the installed project's files
    (``PACKAGES``, without byte code): equal on two hosts iff they run the same code
    and the same shipped scenarios and data."""
    h = hashlib.sha256()
    for name in PACKAGES:
        root = Path(importlib.import_module(name).__file__ or "").parent
        for p in sorted(root.rglob("*")):
            if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc":
                h.update(f"{name}/{p.relative_to(root).as_posix()}\0".encode())
                h.update(_sha256(p).encode())
    return h.hexdigest()


def worker_info(scenarios: Sequence[str]) -> dict[str, Any]:
    """What a worker has: the code fingerprint, the SHA-256 of each scenario reference
    (a shipped name or a path; None where the file is missing), its Python."""
    shas: dict[str, str | None] = {}
    for ref in scenarios:
        try:
            p = scenario_path(ref)
            shas[ref] = _sha256(p) if p.is_file() else None
        except ConfigError:  # an unknown shipped name
            shas[ref] = None
    return {
        "fingerprint": code_fingerprint(),
        "scenarios": shas,
        "python": sys.version.split()[0],
    }


def mismatches(local: Mapping[str, Any], workers: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """One line per worker whose :func:`worker_info` differs from the client's ``local``."""
    out = []
    for addr, info in sorted(workers.items()):
        if info.get("fingerprint") != local["fingerprint"]:
            out.append(f"{addr}: its safenav install differs (code fingerprint)")
        for ref, sha in local["scenarios"].items():
            theirs = info.get("scenarios", {}).get(ref)
            if theirs is None:
                out.append(f"{addr}: scenario {ref} not found")
            elif theirs != sha:
                out.append(f"{addr}: scenario {ref} differs from the client's")
    return out


def _connect(address: str) -> Any:
    try:
        from distributed import Client  # noqa: PLC0415 (optional dependency)
    except ImportError:
        raise ConfigError(
            "needs the Dask 'distributed' package: pip install 'safenav[cluster]'",
            field=FLAG,
            value=address,
        ) from None
    try:
        where = {"scheduler_file": address} if address.endswith(".json") else {"address": address}
        return Client(**where, timeout=CONNECT_TIMEOUT_S, set_as_default=False)  # type: ignore[no-untyped-call]
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(
            f"cannot reach the Dask scheduler ({exc})", field=FLAG, value=address
        ) from None


def check_workers(client: Any, address: str, scenarios: Sequence[str]) -> dict[str, int]:
    """Wait for a worker, compare every worker with this host; returns threads per worker."""
    try:
        client.wait_for_workers(1, timeout=WORKER_WAIT_S)
    except TimeoutError:
        raise ConfigError(
            f"no worker registered with the scheduler within {WORKER_WAIT_S:.0f} s",
            field=FLAG,
            value=address,
        ) from None
    try:
        infos = client.run(worker_info, list(scenarios))
    except Exception as exc:  # e.g. a worker without the project: ModuleNotFoundError
        raise ConfigError(
            f"a worker could not check its install ({type(exc).__name__}: {exc});"
            " the workers need safenav installed",
            field=FLAG,
            value=address,
        ) from None
    bad = mismatches(worker_info(scenarios), infos)
    if bad:
        raise ConfigError(
            "workers differ from this host: " + "; ".join(bad), field=FLAG, value=address
        )
    nthreads: dict[str, int] = client.nthreads()
    if any(n > 1 for n in nthreads.values()):
        log.warning(
            "some Dask workers have several threads; runs are Python-bound (GIL):"
            " start workers with --nthreads 1 --nworkers N"
        )
    return nthreads


@contextmanager
def dask_executor(address: str, scenarios: Sequence[str]) -> Iterator[tuple[Executor, int, str]]:
    """(executor, runs to keep in flight, a description) for the cluster at ``address``.

    On leaving, pending runs are cancelled and the client is closed (the workers and
    the scheduler keep running: they are not this process's).
    """
    client = _connect(address)
    try:
        nthreads = check_workers(client, address, scenarios)
        ex: Executor = client.get_executor(pure=False)
        total = sum(nthreads.values())
        desc = f"the Dask cluster at {address} ({len(nthreads)} worker(s), {total} thread(s))"
        try:
            yield ex, IN_FLIGHT_PER_THREAD * max(total, 1), desc
        finally:
            ex.shutdown(wait=False)
    finally:
        client.close()


def scenario_ref(path: Path) -> str:
    """How a worker finds ``path``: a shipped scenario by name, any other by absolute path."""
    p = path.resolve()
    if p.parent == SCENARIO_DIR.resolve() and p.suffix == ".yaml":
        return p.stem
    return str(p)
