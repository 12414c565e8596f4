"""``safenav up --record`` then ``safenav replay`` of that file, with real processes (issue 24).

It failed with "no /map in the bag", even with ``--scenario``. Now the recording holds the
map (/map, transient local), the filter's config and every step's inputs, and its replay
gives the recorded u_safe. The scenario: the certified filter (ball + latency-aware +
braking) on a base with inertia, a zone reported across the route at 1.5 s (a zone delta
mid-run: the field swapped).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.replay import cli
from sim.scenario import SCENARIO_DIR
from tests.network.conftest import StartStack

pytestmark = [pytest.mark.network, pytest.mark.slow, pytest.mark.timeout(300)]

SCENARIO = SCENARIO_DIR / "net_zone_on_route_certified.yaml"


def test_a_recording_of_up_replays_to_the_recorded_u_safe(
    start_stack: StartStack, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mcap = tmp_path / "run.mcap"
    stack = start_stack(SCENARIO, record=mcap)
    stack.wait_done()
    stack.results()  # stops every process: the recording is finished
    assert cli.main([str(mcap), "--out", str(tmp_path / "replay")]) == 0
    out = capsys.readouterr().out
    assert "a recording of the stack (robot r1)" in out
    doc = json.loads((tmp_path / "replay" / "replay.json").read_text())
    r = doc["recorded"]
    assert r["filter"] == "the recording's"
    assert r["filter_label"].startswith("ball+latency_aware+braking")
    assert r["stepped"] > 100
    assert r["field_swaps"] >= 2  # the map's field and the zone's delta
    assert r["paired"] >= r["steps"] - 1  # (the last command may have been cut by the stop)
    assert r["differ"] == 0, r
    assert r["max_abs_diff_mps"] <= 1e-9
    # with --scenario (the second try): the same filter, the same commands
    assert cli.main([str(mcap), "--scenario", str(SCENARIO), "--out", str(tmp_path / "s")]) == 0
    again = json.loads((tmp_path / "s" / "replay.json").read_text())["recorded"]
    assert again["differ"] == 0
    assert again["filter"].startswith("given")
