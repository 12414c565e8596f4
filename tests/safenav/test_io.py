"""Atomic output: the file appears whole, with the mode a plain ``open`` gives (issue 24: results
and most figures were 0600, the others 0644)."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from safenav.io import atomic_savefig, atomic_write_json, atomic_write_text


@pytest.fixture
def umask_022() -> object:
    old = os.umask(0o022)
    yield
    os.umask(old)


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_results_and_figures_get_the_mode_open_gives(tmp_path: Path, umask_022: object) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    atomic_write_json(tmp_path / "results.json", {"a": 1})
    atomic_write_text(tmp_path / "series.csv", "t\n")
    fig = plt.figure()
    atomic_savefig(fig, tmp_path / "run.png")
    plt.close(fig)
    assert _mode(plain) == 0o644
    for name in ("results.json", "series.csv", "run.png"):
        assert _mode(tmp_path / name) == _mode(plain), name
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "plain.txt",
        "results.json",
        "run.png",
        "series.csv",
    ]  # fmt: skip  (no temp file left behind)


def test_a_stricter_umask_is_honoured(tmp_path: Path) -> None:
    old = os.umask(0o077)
    try:
        atomic_write_json(tmp_path / "r.json", {})
    finally:
        os.umask(old)
    assert _mode(tmp_path / "r.json") == 0o600
