"""EDF server CLI: bad configuration → exit 2 with one line naming the field."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from services.edf_server.__main__ import main


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    return err


def test_negative_resolution_in_the_config_names_the_field(
    write_yaml: Callable[[str, object], Path],
    room_map: dict[str, object],
    capsys: pytest.CaptureFixture[str],
) -> None:
    cfg = write_yaml("edf.yaml", {"map": {**room_map, "resolution_m": -0.05}})
    assert main(["--config", str(cfg)]) == 2
    err = _one_line_error(capsys)
    assert "map.resolution_m" in err
    assert str(cfg) in err


def test_a_missing_map_file_is_a_config_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--map", str(tmp_path / "nope.yaml")]) == 2
    assert "nope.yaml" in _one_line_error(capsys)


def test_a_bad_bus_option_names_the_option(
    write_yaml: Callable[[str, object], Path],
    room_map: dict[str, object],
    capsys: pytest.CaptureFixture[str],
) -> None:
    cfg = write_yaml("edf.yaml", {"map": room_map})
    assert main(["--config", str(cfg), "--mode", "router"]) == 2
    assert "--mode" in _one_line_error(capsys)


def test_a_bad_fault_in_the_environment_names_the_variable(
    write_yaml: Callable[[str, object], Path],
    room_map: dict[str, object],
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    cfg = write_yaml("edf.yaml", {"map": room_map})
    monkeypatch.setenv("SAFENAV_FAULTS", '[{"drop_p": 2}]')
    assert main(["--config", str(cfg)]) == 2
    assert "SAFENAV_FAULTS" in _one_line_error(capsys)


def test_two_map_sources_are_refused(
    write_yaml: Callable[[str, object], Path],
    room_map: dict[str, object],
    capsys: pytest.CaptureFixture[str],
) -> None:
    cfg = write_yaml("edf.yaml", {"map": room_map})
    assert main(["--config", str(cfg), "--scenario", str(cfg)]) == 2
    assert "map" in _one_line_error(capsys)


def test_a_bad_zone_reach_names_the_field(
    write_yaml: Callable[[str, object], Path],
    room_map: dict[str, object],
    capsys: pytest.CaptureFixture[str],
) -> None:
    cfg = write_yaml("edf.yaml", {"map": room_map})
    assert main(["--config", str(cfg), "--zone-reach", "-1"]) == 2
    assert "zone_reach_m" in _one_line_error(capsys)
    assert main(["--config", str(cfg), "--zone-reach", "far"]) == 2
    assert "--zone-reach" in _one_line_error(capsys)
