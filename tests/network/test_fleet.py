"""A fleet on one edge: ``safenav up SCENARIO --robots N`` with real processes over Zenoh."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.stack import Stack
from app.up import up
from safenav.bus.zenoh_bus import ZenohBus, ZenohBusConfig
from safenav.messages import FieldMsg, decode

pytestmark = [pytest.mark.network, pytest.mark.slow, pytest.mark.timeout(400)]


def test_up_with_three_robots_runs_them_all_on_one_edge(tmp_path: Path) -> None:
    out = tmp_path / "fleet"
    doc = up("fig1_room", out, robots=3, echo=False, ready_timeout_s=90.0)
    robots = doc["robots"]
    assert [r["robot"] for r in robots] == ["r1", "r2", "r3"]
    assert all(r["outcome"] in ("reached", "stuck") for r in robots)
    assert not any(r["true_violation"] for r in robots)
    assert all(r["min_true_h_m"] >= 0.0 for r in robots)
    assert sum(r["outcome"] == "reached" for r in robots) >= 2
    assert len({tuple(r["start_xy_m"]) for r in robots}) == 3  # each its own start
    fleet = doc["fleet"]
    assert fleet["robots"] == 3
    assert fleet["true_violation"] is False
    ca = fleet["closest_approach"]
    assert ca is not None
    assert ca["distance_m"] > 0.0
    assert sorted(ca["robots"]) == sorted(set(ca["robots"]))
    assert (out / "run.png").is_file()
    assert json.loads((out / "results.json").read_text())["fleet"]["robots"] == 3
    for r in ("r1", "r2", "r3"):
        assert (out / "robots" / r / "trajectory.json").is_file()
        assert (out / "logs" / r / "safety_filter.log").is_file()
    # every robot ran the same filter on the same (one) field
    assert len({json.dumps(r["filter_config"], sort_keys=True) for r in robots}) == 1


def test_the_edge_publishes_one_field_for_the_whole_fleet(tmp_path: Path) -> None:
    with Stack("net_corridor", tmp_path / "st", robots=2, ready_timeout_s=90.0) as st:
        fields: list[FieldMsg] = []
        probe = ZenohBus.open(ZenohBusConfig(mode="client", connect=(st.endpoint,)))
        try:
            probe.subscribe(st.topics.field, lambda _k, p: fields.append(decode(p, FieldMsg)))
            ok = st.wait_until(
                lambda _m: all(
                    m.filter is not None and m.filter.field_version is not None
                    for m in st.monitors.values()
                ),
                60.0,
            )
            assert ok
            versions = {m.filter.field_version for m in st.monitors.values() if m.filter}
            assert len(versions) == 1  # both robots use the one field of the site
            n0, t0 = len(fields), st.elapsed_s()
            st.wait_until(lambda _m: st.elapsed_s() > t0 + 4.0, 10.0)
            sent = len(fields) - n0
        finally:
            probe.close()
        assert {p.name for p in st.procs.values() if p.service == "edf_server"} == {"edf_server"}
        assert st.procs["edf_server"].robot is None  # one EDF server, for no robot in particular
        # the re-send (every 1 s) goes out once for the site, not once per robot: 4 s → ~4
        assert 2 <= sent <= 6, sent
        assert st.topics.field == "safenav/site/field"
