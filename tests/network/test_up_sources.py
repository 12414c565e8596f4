"""``safenav up`` with a scan source, every node a process: the world node's lidar scans the
true world (the pallet the map does not have), the filter node reads the scans on
``safenav/r1/obstacles/scan`` and keeps the robot's true footprint off the pallet."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from sim.scenario import SCENARIO_DIR

pytestmark = [pytest.mark.network, pytest.mark.timeout(200)]


def test_the_filter_node_reads_the_world_nodes_scans_and_stops_short_of_the_pallet(
    tmp_path: Path,
) -> None:
    scn = yaml.safe_load((SCENARIO_DIR / "aisle_pallet.yaml").read_text())
    # a short run: the robot starts 1.3 m before the pallet, which the map does not have
    scn.update(name="aisle_pallet_short", start=[5.1, 2.4])
    scn["run"].update(max_time_s=8.0, stuck_window_s=30.0)
    path = tmp_path / "aisle_pallet_short.yaml"
    path.write_text(yaml.safe_dump(scn))
    out = tmp_path / "up"
    proc = subprocess.run(
        [sys.executable, "-m", "app.cli", "up", str(path), "--out", str(out)],
        capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL, check=False,
    )  # fmt: skip
    text = proc.stdout + proc.stderr
    doc = json.loads((out / "results.json").read_text())
    assert doc["samples"] > 0, text[-3000:]
    h_obst = doc["min_obstacle_h_m"]
    assert h_obst is not None, text[-3000:]
    # it drove on (more than a few cm), yet its true footprint kept γ clear of the pallet
    assert h_obst > 0.0, text[-3000:]
    assert h_obst < 0.9, text[-3000:]  # it came closer than it started (1.3 m − r − γ)
    assert doc["outcome"] != "violated", text[-3000:]
