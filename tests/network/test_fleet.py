"""A fleet on one edge: ``safenav up SCENARIO --robots N`` with real processes over Zenoh."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Point, box

from app.stack import Stack
from app.up import up
from safenav.bus.zenoh_bus import ZenohBus, ZenohBusConfig
from safenav.messages import FieldDeltaMsg, FieldMsg, decode

pytestmark = [pytest.mark.network, pytest.mark.slow, pytest.mark.timeout(400)]


ZONE_APPEAR_S = 10.0  # fig1_room's oil spill, its polygon and the filter's γ
ZONE = box(4.0, 2.9, 5.0, 3.9)
GAMMA_M = 0.29
#: A robot this close (true margin dist − γ, m) when the zone appears cannot be kept out
#: of it: at 0.6 m/s the field reaches the filter some 10–100 ms later, and the base lags.
TOO_CLOSE_M = 0.15


def _zone_came_too_close(folder: Path) -> bool:
    """Whether this robot was reported the zone too close to keep out of it (assumption
    (Z) broken) and its true h went negative within 1 s after that."""
    rec = json.loads((folder / "trajectory.json").read_text())
    t = np.asarray(rec["t_s"])
    k = min(int(np.searchsorted(t, ZONE_APPEAR_S)), t.size - 1)
    x, y = rec["x_m"][k]
    margin = ZONE.distance(Point(x, y)) - GAMMA_M
    neg = [tt for tt, h in zip(rec["t_s"], rec["true_h_m"], strict=True) if h < 0.0]
    return margin < TOO_CLOSE_M and bool(neg) and ZONE_APPEAR_S <= neg[0] <= ZONE_APPEAR_S + 1.0


def test_up_with_three_robots_runs_them_all_on_one_edge(tmp_path: Path) -> None:
    out = tmp_path / "fleet"
    doc = up("fig1_room", out, robots=3, echo=False, ready_timeout_s=90.0)
    robots = doc["robots"]
    assert [r["robot"] for r in robots] == ["r1", "r2", "r3"]
    # Robots are placed clear of the zone, but the spill appears at t = 10 s wherever
    # the robots then are: one may be closer than γ to it at that instant (assumption
    # (Z) broken, no causal filter keeps it out). Only such a robot may violate, and
    # only from that instant on.
    broken = {r["robot"] for r in robots if _zone_came_too_close(out / "robots" / r["robot"])}
    for r in robots:
        if r["robot"] in broken:
            continue
        # deadlock: r1's route passes r2's goal; when r2 is parked there first, r1 may
        # find no passage wide enough for both uncertainties (README, "Left, measured"):
        # reported as such, never driven through
        assert r["outcome"] in ("reached", "stuck", "deadlock"), r
        assert not r["true_violation"], r
        assert r["min_true_h_m"] >= 0.0, r
    assert sum(r["outcome"] == "reached" for r in robots) >= 2 - len(broken)
    assert len(broken) <= 1
    assert len({tuple(r["start_xy_m"]) for r in robots}) == 3  # each its own start
    fleet = doc["fleet"]
    assert fleet["robots"] == 3
    assert fleet["true_violation"] is bool(broken)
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
        fields: list[FieldMsg | FieldDeltaMsg] = []
        probe = ZenohBus.open(ZenohBusConfig(mode="client", connect=(st.endpoint,)))
        try:
            # The re-send is the whole field until a zone comes, then the zone delta.
            for key, cls in ((st.topics.field, FieldMsg), (st.topics.field_delta, FieldDeltaMsg)):
                probe.subscribe(key, lambda _k, p, c=cls: fields.append(decode(p, c)))

            # Both robots come to hold the one field of the site. Their statuses are read
            # at one moment: a zone delta may have reached one robot and not yet the
            # other, so wait for them to agree rather than compare one sample.
            def agreed(_m: object) -> bool:
                held = [m.filter.field_version if m.filter else None for m in st.monitors.values()]
                return None not in held and len(set(held)) == 1

            assert st.wait_until(agreed, 60.0), "the robots never held the same field"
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


def test_two_robots_head_on_pass_apart_and_both_reach(tmp_path: Path) -> None:
    """fleet_swap with real processes: each filter reads the other robot's announcement
    over the router; the closest true approach stays above the two radii, both reach."""
    out = tmp_path / "swap"
    doc = up("fleet_swap", out, echo=False, ready_timeout_s=90.0)
    robots = {r["robot"]: r for r in doc["robots"]}
    radii = sum(r["radius_m"] for r in robots.values())
    assert radii == pytest.approx(2 * 0.29)  # γ: the scenario declares no radius_m
    assert doc["awareness"] is True
    assert doc["outcome"] == "reached", doc["fleet"]
    assert doc["fleet"]["collisions"] == []
    assert doc["fleet"]["closest_approach"]["distance_m"] >= radii
    for r in robots.values():
        assert r["outcome"] == "reached", r
        assert r["min_separation_m"] >= 0.0, r
        assert r["filter_config"]["neighbours"] is True
        # stopped for the other only until its first announcement came (start-up: the run
        # starts once every node is alive, the robots held at their starts till then)
        assert r["filter_counts"]["stale_neighbour"] <= 10, r["filter_counts"]
        assert r["filter_counts"]["announcements"] > 100
