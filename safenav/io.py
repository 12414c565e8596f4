"""Atomic file output: results are written to a temp file and renamed into place.

A reader never sees a half-written file, and an interrupted run leaves the
previous file intact. Files get the mode a plain ``open`` gives (0666 less the umask).
"""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path
from typing import Any

import yaml


def _temp_beside(p: Path) -> tuple[int, str]:
    """A new temp file next to ``p``, open for writing, created with the mode ``open`` gives
    (0666 less the umask, like every other file the project writes; ``mkstemp``'s 0600
    made results.json and the figures unreadable to others)."""
    for _ in range(100):
        tmp = p.parent / f".{p.name}.{secrets.token_hex(6)}.tmp"
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), str(tmp)
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temp name beside {p}")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temp file in the same folder + ``os.replace``."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _temp_beside(p)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any) -> None:
    """Pretty JSON (sorted keys off: callers order their records), atomically."""
    atomic_write_text(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


def atomic_savefig(fig: Any, path: str | Path, **kwargs: Any) -> None:
    """Save a matplotlib figure atomically (PNG unless ``format`` says otherwise)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _temp_beside(p)
    os.close(fd)
    try:
        fig.savefig(tmp, format=kwargs.pop("format", p.suffix.lstrip(".") or "png"), **kwargs)
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def yaml_problem(exc: yaml.YAMLError) -> str:
    """A YAML parse error as ``line L, column C: what`` — its place in the file (PyYAML's own
    text names ``"<unicode string>"`` for text read before parsing)."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    what = ", ".join(
        str(part) for part in (getattr(exc, "context", None), getattr(exc, "problem", None)) if part
    )
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return where + (what or str(exc).replace("\n", " "))
