"""``safenav up`` as a user runs it: Ctrl-C, or a SIGTERM (``kill``, ``docker stop``), ends
the run ``interrupted`` with exit 130, the results written as far as the run went and
every process it started stopped."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sim.scenario import SCENARIO_DIR

pytestmark = [pytest.mark.network, pytest.mark.timeout(260)]

# The launcher with SIGINT as a terminal's foreground job has it. A harness started in the
# background of a script (``cmd &``, ``nohup``) ignores SIGINT, an ignored signal stays
# ignored across exec, and Python then installs no Ctrl-C handler: the launcher would not
# hear this test's SIGINT (a fresh-clone run under such a harness failed so).
AS_IN_A_TERMINAL = (
    "import runpy, signal; "
    "signal.signal(signal.SIGINT, signal.default_int_handler); "
    "signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT}); "
    "runpy.run_module('app.cli', run_name='__main__', alter_sys=True)"
)


def _started_by(router: str) -> list[int]:
    """The processes whose command line names the stack's router endpoint (host:port):
    its router and every service it started."""
    address = router.split("/", 1)[-1]
    pids = []
    for proc_dir in Path("/proc").iterdir():
        if proc_dir.name.isdigit():
            try:
                argv = (proc_dir / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue  # gone meanwhile
            if any(address.encode() in a for a in argv):
                pids.append(int(proc_dir.name))
    return pids


@pytest.mark.parametrize(
    "sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl_c", "sigterm"]
)  # fmt: skip
def test_an_interrupt_reports_interrupted_exits_130_writes_the_results_and_leaves_nothing(
    tmp_path: Path, sig: signal.Signals
) -> None:
    out = tmp_path / "up"
    router = ""
    log = (tmp_path / "up.log").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-c", AS_IN_A_TERMINAL, "up", str(SCENARIO_DIR / "net_corridor.yaml"),
         "--out", str(out)],
        stdout=log,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 150.0
        text = ""
        while time.monotonic() < deadline and proc.poll() is None:
            text = (tmp_path / "up.log").read_text(errors="replace")
            world_t = [float(v) for v in re.findall(r"world +([0-9.]+) s", text)]
            if world_t and max(world_t) > 1.0:  # the world has run (and recorded) a while
                break
            time.sleep(0.2)
        assert proc.poll() is None, text
        router = str(json.loads((out / "stack.json").read_text())["router"])
        started = _started_by(router)
        assert len(started) >= 7, started  # the router and the six services
        # SIGINT: what Ctrl-C in the terminal sends the launcher; SIGTERM: kill's default
        proc.send_signal(sig)
        code = proc.wait(timeout=60.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        log.close()
        left = _started_by(router) if router else []
        for pid in left:  # what the launcher left behind, so that a failure leaves nothing
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
    text = (tmp_path / "up.log").read_text(errors="replace")
    assert code == 130, text[-2000:]
    doc = json.loads((out / "results.json").read_text())
    assert doc["outcome"] == "interrupted"
    assert doc["interrupted"] is True
    assert doc["samples"] > 0  # the run as far as it went
    assert doc["world_outcome"] is None  # the world had not finished: stopped early
    assert (out / "run.png").is_file()
    assert "outcome: interrupted" in text
    assert left == [], f"left running after the launcher exited: {left}"
