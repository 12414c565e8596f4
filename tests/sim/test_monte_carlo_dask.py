"""Monte Carlo campaigns on a Dask cluster (``--scheduler``): a local scheduler and two
workers as processes give the process pool's records for the same seeds, and resume."""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app import cli
from safenav.errors import ConfigError
from safenav.procs import ProcessGroup, free_port
from sim.experiments import cluster, monte_carlo
from sim.scenario import builtin_scenario

CONFIGS = ["nominal", "robust"]
TIMING = ("wall_s",)  # the only field that may differ between executors
# one process, one thread each (runs are Python-bound); only loopback; no dashboard
WORKER_ARGS = ["--host", "127.0.0.1", "--nthreads", "1", "--no-nanny", "--no-dashboard"]


def _records(path: Path) -> list[dict[str, Any]]:
    recs = [json.loads(x) for x in path.read_text().splitlines()]
    for r in recs:
        for k in TIMING:
            r.pop(k)
    return sorted(recs, key=monte_carlo.run_key)


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """``tcp://127.0.0.1:PORT`` of a scheduler with 2 single-thread workers (processes of
    this test, stopped by pid when the module's tests are done, passed or not)."""
    from distributed import Client

    logs = tmp_path_factory.mktemp("dask")
    address = f"tcp://127.0.0.1:{free_port()}"
    group = ProcessGroup(logs)
    try:
        group.start(
            "scheduler",
            "distributed.cli.dask_scheduler",
            ["--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1], "--no-dashboard"],
        )
        for i in range(2):
            group.start(
                f"worker{i}",
                "distributed.cli.dask_worker",
                [address, *WORKER_ARGS, "--name", f"w{i}", "--local-directory", str(logs)],
            )
        deadline = time.monotonic() + 60.0
        while True:  # the scheduler first: the client's connect fails fast until it listens
            if group.dead():
                pytest.fail(f"dask process exited; logs in {logs}")
            try:
                with Client(address, timeout=5, set_as_default=False) as c:
                    c.wait_for_workers(2, timeout=max(1.0, deadline - time.monotonic()))
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        yield address
    finally:
        group.stop()


@pytest.mark.slow
def test_dask_cluster_gives_the_pool_records_and_resumes(scheduler: str, tmp_path: Path) -> None:
    scn = [builtin_scenario("robot_fig7")]
    kw: dict[str, Any] = {"runs": 3, "configs": CONFIGS, "echo": False}
    pool = monte_carlo.campaign(scn, tmp_path / "pool", workers=2, **kw)
    # interrupted on the cluster after 4 of 6 runs, then resumed through the command line
    part = tmp_path / "dask"
    monte_carlo.campaign(scn, part, scheduler=scheduler, max_new=4, **kw)
    assert len((part / "runs.jsonl").read_text().splitlines()) == 4
    argv = ["experiment", "monte-carlo", "robot_fig7", "--out", str(part), "--runs", "3"]
    assert cli.main([*argv, "--configs", *CONFIGS, "--scheduler", scheduler]) == 0
    assert _records(part / "runs.jsonl") == _records(tmp_path / "pool" / "runs.jsonl")
    resumed = json.loads((part / "summary.json").read_text())
    assert resumed["summary"] == pool["summary"]
    assert resumed["failed_this_session"] == 0


@pytest.mark.slow
def test_workers_are_checked_against_this_host(scheduler: str, tmp_path: Path) -> None:
    from distributed import Client

    ref = cluster.scenario_ref(builtin_scenario("robot_fig7"))
    assert ref == "robot_fig7"  # shipped: found by name in the worker's own install
    with Client(scheduler, timeout=10, set_as_default=False) as c:
        threads = cluster.check_workers(c, scheduler, [ref])
        assert threads == dict.fromkeys(c.scheduler_info()["workers"], 1)
        missing = str(tmp_path / "gone.yaml")
        with pytest.raises(ConfigError, match=r"--scheduler: workers differ.*gone\.yaml not found"):
            cluster.check_workers(c, scheduler, [ref, missing])


def test_mismatches_name_the_worker_and_what_differs() -> None:
    local = {"fingerprint": "a", "scenarios": {"s": "1", "t": "2"}}
    workers = {
        "tcp://w1": {"fingerprint": "a", "scenarios": {"s": "1", "t": "2"}},
        "tcp://w2": {"fingerprint": "b", "scenarios": {"s": "1", "t": "9"}},
        "tcp://w3": {"fingerprint": "a", "scenarios": {"s": None, "t": "2"}},
    }
    assert cluster.mismatches(local, workers) == [
        "tcp://w2: its safenav install differs (code fingerprint)",
        "tcp://w2: scenario t differs from the client's",
        "tcp://w3: scenario s not found",
    ]
    assert cluster.worker_info(["robot_fig7"])["fingerprint"] == cluster.code_fingerprint()


def _one_run_on(scheduler: str, out: Path) -> None:
    monte_carlo.campaign(
        [builtin_scenario("robot_fig7")],
        out,
        runs=1,
        configs=["nominal"],
        echo=False,
        scheduler=scheduler,
    )


def test_scheduler_without_distributed_is_a_config_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails as if not installed
    with pytest.raises(ConfigError, match=r"--scheduler: needs the Dask 'distributed' package"):
        _one_run_on("tcp://127.0.0.1:1", tmp_path)


def test_unreachable_scheduler_is_a_config_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 1.0)
    address = f"tcp://127.0.0.1:{free_port()}"  # nobody listens there
    with pytest.raises(ConfigError, match=r"--scheduler: cannot reach the Dask scheduler"):
        _one_run_on(address, tmp_path)
    assert not (tmp_path / "runs.jsonl").read_text()  # nothing run, nothing written


def test_bounded_submission_failures_and_interruption(monkeypatch: pytest.MonkeyPatch) -> None:
    """The loop the pool and the cluster share: at most ``in_flight`` runs pending, a
    failed run reaches ``done`` as its exception, an interruption cancels the rest."""
    import threading
    from concurrent.futures import ThreadPoolExecutor

    running, peak, lock = 0, 0, threading.Lock()

    def fake_run(scenario: str, config: str, seed: int) -> dict[str, Any]:
        nonlocal running, peak
        with lock:
            running += 1
            peak = max(peak, running)
        time.sleep(0.01)
        with lock:
            running -= 1
        if seed == 3:
            raise RuntimeError("boom")
        return {"seed": seed}

    monkeypatch.setattr(monte_carlo, "run_one", fake_run)
    todo = [("s", "c", i) for i in range(20)]
    got: dict[int, object] = {}

    def done(t: tuple[str, str, int], result: Any) -> None:
        try:
            got[t[2]] = result()["seed"]
        except RuntimeError as exc:
            got[t[2]] = exc

    with ThreadPoolExecutor(max_workers=8) as ex:  # unbounded, 8 would run at once
        monte_carlo.run_bounded(ex, todo, 3, done)
    assert sorted(got) == list(range(20))
    assert isinstance(got[3], RuntimeError)
    assert peak <= 3  # never more than in_flight pending

    def interrupt(t: tuple[str, str, int], result: Any) -> None:
        raise KeyboardInterrupt

    futures: list[Any] = []
    with ThreadPoolExecutor(max_workers=1) as ex:
        real = ex.submit

        def keep(*a: Any) -> Any:
            futures.append(real(*a))
            return futures[-1]

        monkeypatch.setattr(ex, "submit", keep)
        with pytest.raises(KeyboardInterrupt):
            monte_carlo.run_bounded(ex, todo, 4, interrupt)
    assert len(futures) == 5  # the first 4 and the one submitted before done() raised
    assert sum(f.cancelled() for f in futures) >= 3  # queued runs were not started


def test_scheduler_is_refused_where_it_does_nothing(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["robot"], ["monte-carlo", "--networked"]):
        assert cli.main(["experiment", *argv, "--scheduler", "tcp://127.0.0.1:1"]) == 2
        assert "--scheduler is for the in-process monte-carlo" in capsys.readouterr().err
