"""``safenav view [STACK]``: serve a running stack live to Foxglove, attached through its router.

A running ``safenav up`` writes ``stack.json`` in its output folder (the router's
endpoint, the certificate directory of a ``--secure`` stack, the robots) and
removes it when it stops. ``safenav view`` reads it (or takes ``--router
ENDPOINT`` [``--tls-dir DIR``] for a stack elsewhere), starts the live view
(``python -m services.live``, the process ``safenav up --live`` starts, so the
channels are the same) as a process of its own, says where it serves, and runs
until Ctrl-C or until the stack stops. Its log is ``logs/view.log`` in the
stack's folder (``out/view/logs/`` with ``--router``).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.stack import RECORDER, STACK_FILE, listens, live_banner
from safenav.errors import ConfigError, SafenavError
from safenav.procs import ProcessGroup
from services.live.config import parse_address

log = logging.getLogger(__name__)

#: How long the live view may take to listen, s (a Python process importing the SDK).
READY_TIMEOUT_S = 60.0


def read_stack_file(stack: Path) -> tuple[Path, dict[str, Any]]:
    """``(path, contents)`` of a running stack's ``stack.json`` (``stack``: it or its folder)."""
    path = stack / STACK_FILE if stack.is_dir() or not stack.suffix else stack
    if not path.is_file():
        raise SafenavError(
            f"no running stack at {stack} (no {path.name}: is 'safenav up' running with"
            f" --out {stack}?); or give the router with --router ENDPOINT"
        )
    try:
        doc: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
        str(doc["router"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SafenavError(f"{path}: not a stack file ({exc})") from None
    return path, doc


def view_argv(endpoint: str, live: str, *, tls_dir: str | None, robots: list[str]) -> list[str]:
    """The live view's command line for a stack at ``endpoint``."""
    argv = ["--mode", "client", "--connect", endpoint, "--live", live]
    argv += [a for r in robots for a in ("--watch", r)]
    if tls_dir is not None:
        argv += ["--tls-dir", tls_dir, "--identity", RECORDER]  # a read-only observer
    return argv


def view(
    stack: Path,
    *,
    router: str | None = None,
    tls_dir: str | None = None,
    live: str,
    say: Callable[[str], None] = print,
) -> int:
    """Serve the stack until Ctrl-C, SIGTERM or until it stops; 0 then, SafenavError on
    failure. The live view's process is stopped in every case."""
    host, port = parse_address(live)
    if listens(host, port):
        raise ConfigError("something listens there already", field="--live", value=live)
    stack_file: Path | None = None
    robots: list[str] = []
    if router is None:
        stack_file, doc = read_stack_file(stack)
        router = str(doc["router"])
        tls_dir = tls_dir if tls_dir is not None else doc.get("tls_dir")
        robots = [str(r) for r in doc.get("robots") or []]
        logs = stack_file.parent / "logs"
    else:
        logs = Path("out/view/logs")
    argv = view_argv(router, f"{host}:{port}", tls_dir=tls_dir, robots=robots)
    with ProcessGroup(logs) as group:
        child = group.start("view", "services.live", argv)
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not listens(host, port):
            if child.proc.poll() is not None or time.monotonic() > deadline:
                raise SafenavError(
                    f"the live view did not start (exit {child.proc.poll()}); see {child.log_path}"
                )
            time.sleep(0.05)
        say(f"attached to the stack at {router}")
        say(live_banner(host, port))
        try:
            while child.proc.poll() is None:
                if stack_file is not None and not stack_file.exists():
                    say("the stack stopped; stopping the live view")
                    return 0  # leaving the group stops it (its router is gone: how it
                    # ends does not matter)
                time.sleep(0.2)
        except KeyboardInterrupt:
            say("interrupted; stopping the live view")
            return 0
        raise SafenavError(
            f"the live view exited (code {child.proc.returncode}); see {child.log_path}"
        )
