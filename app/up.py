"""``safenav up [SCENARIO]``: run the stack to the end of the scenario (``make demo``)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.monitor import status_line
from app.results import results
from app.stack import Stack
from safenav.io import atomic_write_json

log = logging.getLogger(__name__)


def up(
    scenario: str | None,
    out: Path,
    *,
    extra_args: dict[str, list[str]] | None = None,
    env: dict[str, str] | None = None,
    ready_timeout_s: float = 60.0,
    echo: bool = True,
    secure: str | Path | None = None,
    record: str | Path | None = None,
) -> dict[str, Any]:
    """Run the stack to the end of the scenario; returns the results document.

    ``secure``: certificate directory (mTLS + access control, see :class:`Stack`);
    ``record``: MCAP file of every message of the run.
    """
    say: Callable[[str], None] = (lambda s: print(s, flush=True)) if echo else (lambda _s: None)
    stack = Stack(
        scenario,
        out,
        extra_args=extra_args,
        env=env,
        ready_timeout_s=ready_timeout_s,
        say=say,
        secure=secure,
        record=record,
    )
    last = [0.0]

    def tick() -> None:
        now = time.monotonic()
        if echo and now - last[0] >= 1.0:
            last[0] = now
            print("  " + status_line(stack.monitor, stack.elapsed_s()), flush=True)

    with stack:
        try:
            if not stack.wait_done(on_tick=tick):
                say("time limit reached; stopping")
        except KeyboardInterrupt:
            say("interrupted; stopping the stack")
        stack.stop_world()
        codes = stack.stop()
    say("stopped: " + ", ".join(f"{k} {v}" for k, v in codes.items()))
    doc = results(stack.scn, stack.path, stack.out, stack.monitor, codes)
    atomic_write_json(stack.out / "results.json", doc)
    say(
        f"outcome: {doc['outcome']}, min true h {doc['min_true_h_m']:.3f} m;"
        f" results in {stack.out / 'results.json'}, figure {stack.out / 'run.png'}"
        + (f", recording {stack.record_path}" if stack.record_path is not None else "")
    )
    return doc
