"""``safenav up [SCENARIO]``: run the stack to the end of the scenario (``make demo``)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.monitor import status_line
from app.results import metres
from app.stack import Stack, write_results

log = logging.getLogger(__name__)

#: ``safenav up``'s exit status by outcome (README § exit codes); 2 is a bad scenario, file
#: or option, or a start-up that failed (nothing ran, or not to the end).
EXIT_CODES = {"reached": 0, "violated": 1, "stuck": 3, "deadlock": 3, "interrupted": 130}


#: What a fleet's output says when its robots do not see each other.
AWARENESS_OFF = "mutual awareness: off (--no-awareness): the robots do not see each other"


def fleet_lines(doc: dict[str, Any]) -> list[str]:
    """A fleet's results in words: each robot, every collision by its pair, a deadlock."""
    lines = [
        f"  {r['robot']}: {r['outcome']}, min true h {metres(r['min_true_h_m'])},"
        f" min separation {metres(r['min_separation_m'])}, {r['time_s']:.1f} s"
        for r in doc["robots"]
    ]
    fleet = doc["fleet"]
    lines += [
        f"  collision: {' & '.join(c['robots'])} from t = {c['t_s']:.1f} s (separation"
        f" {c['min_separation_m']:.3f} m at t = {c['worst_t_s']:.1f} s): a violation"
        for c in fleet["collisions"]
    ]
    if fleet["deadlock"] is not None:
        lines.append(f"  deadlock: {', '.join(fleet['deadlock']['robots'])} stopped for good")
    ca = fleet["closest_approach"]
    if ca is not None:
        lines.append(
            f"  closest approach of two robots: {ca['distance_m']:.2f} m"
            f" ({' & '.join(ca['robots'])} at t = {ca['t_s']:.1f} s)"
        )
    if not doc.get("awareness", True):
        lines.append("  " + AWARENESS_OFF)
    return lines


def exit_code(doc: dict[str, Any]) -> int:
    """The exit status of a run's results: a true-state violation is 1 whatever the outcome
    word (an interrupted run that violated is still 130: the user stopped it)."""
    if doc.get("interrupted"):
        return EXIT_CODES["interrupted"]
    if doc.get("true_violation"):
        return EXIT_CODES["violated"]
    return EXIT_CODES.get(str(doc["outcome"]), 3)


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
    robots: int | None = None,
    live: str | None = None,
    aware: bool = True,
) -> dict[str, Any]:
    """Run the stack to the end of the scenario; returns the results document.

    ``secure``: certificate directory (mTLS + access control, see :class:`Stack`);
    ``record``: MCAP file of every message of the run; ``robots``: a fleet of that
    many robots placed on free starts and goals (else the scenario's ``robots:`` or its
    one robot), one edge for all; ``live``: ``HOST:PORT`` of a Foxglove WebSocket server
    showing the run (the recording's channels); ``aware``: the robots of a fleet see each
    other (off for comparison: they do not, and the output says so).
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
        robots=robots,
        live=live,
        aware=aware,
    )
    if stack.is_fleet:
        for t in stack.tasks:
            coop = "" if t.cooperative else " (non-cooperative: it does not see the others)"
            say(
                f"{t.name}: {t.start[0]:.2f},{t.start[1]:.2f} → {t.goal[0]:.2f},{t.goal[1]:.2f}"
                + coop
            )
        if not stack.aware:
            say(AWARENESS_OFF)
    last = [0.0]

    def tick() -> None:
        now = time.monotonic()
        if echo and now - last[0] >= 1.0:
            last[0] = now
            for name, m in stack.monitors.items():
                head = f"{name}: " if stack.is_fleet else ""
                print("  " + head + status_line(m, stack.elapsed_s()), flush=True)

    interrupted = False
    with stack:
        try:
            if not stack.wait_done(on_tick=tick):
                say("time limit reached; stopping")
        except KeyboardInterrupt:
            interrupted = True
            say("interrupted; stopping the stack (results as far as the run went)")
        stack.stop_world()
        codes = stack.stop()
    say("stopped: " + ", ".join(f"{k} {v}" for k, v in codes.items()))
    doc = write_results(stack, codes, interrupted=interrupted)
    if stack.is_fleet:
        for line in fleet_lines(doc):
            say(line)
    say(
        f"outcome: {doc['outcome']}, min true h {metres(doc['min_true_h_m'])};"
        f" results in {stack.out / 'results.json'}, figure {stack.out / 'run.png'}"
        + (f", recording {stack.record_path}" if stack.record_path is not None else "")
    )
    return doc
