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


def test_a_yaml_error_names_the_file_and_its_line_not_a_unicode_string(tmp_path: Path) -> None:
    from safenav.errors import ConfigError, MapError
    from safenav.maps import load_map_yaml
    from safenav.runtime.config import load_yaml_mapping
    from sim.scenario import load_scenario

    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nfilter:\n  beta: 0.9\n   gamma_m: 0.3\n")
    for load, error in ((load_yaml_mapping, ConfigError), (load_scenario, ConfigError),
                        (load_map_yaml, MapError)):  # fmt: skip
        with pytest.raises(error) as exc:
            load(bad)
        text = str(exc.value)
        assert str(bad) in text, load
        assert "line 4, column 11" in text, (load, text)
        assert "unicode string" not in text
