"""``results.json`` of a run stopped before its world recorded a sample (Ctrl-C during the
start-up): no NaN in the file, the minima unknown (None), the console says n/a."""

from __future__ import annotations

import json
from pathlib import Path

from app.monitor import Monitor
from app.results import finite_min, least_known, metres, robot_results
from safenav.io import atomic_write_json
from sim.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[2] / "sim" / "scenarios" / "net_corridor.yaml"


def test_a_run_without_samples_has_unknown_minima_and_writes_valid_json(tmp_path: Path) -> None:
    rec_path = tmp_path / "trajectory.json"
    rec_path.write_text(json.dumps({"t_s": [], "x_m": [], "xhat_m": [], "true_h_m": []}))
    doc, _rec, _world = robot_results(
        load_scenario(SCENARIO), rec_path, Monitor(), tmp_path, unfinished="interrupted"
    )
    assert doc["outcome"] == "interrupted"
    assert doc["min_true_h_m"] is None
    assert doc["min_estimate_h_m"] is None
    assert doc["true_violation"] is False
    atomic_write_json(tmp_path / "results.json", doc)  # raises on a NaN
    assert json.loads((tmp_path / "results.json").read_text())["min_true_h_m"] is None


def test_minima_ignore_what_was_not_measured() -> None:
    assert finite_min([float("nan"), 0.3, -0.1]) == -0.1
    assert finite_min([float("nan")]) is None
    assert least_known([None, 0.2, 0.1]) == 0.1
    assert least_known([None]) is None
    assert metres(None) == "n/a"
    assert metres(0.1234) == "0.123 m"
