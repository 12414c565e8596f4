"""Two robots head on, each its own world, follower and filter, on one in-memory network.

The networked nodes unchanged (the filter announces its robot, reads the other's on
``safenav/*/announce``), a simulated clock: both reach their goals and the true
positions never come closer than the sum of the two radii. Without mutual awareness the
same run drives them through each other (the test can fail).
"""

from __future__ import annotations

import math
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import pytest

from robot.path_follower.config import PathFollowerConfig
from robot.path_follower.node import PathFollowerNode
from robot.safety_filter.config import SafetyFilterConfig
from robot.safety_filter.node import SafetyFilterNode
from safenav.bus import MemoryNetwork
from safenav.messages import FieldMsg, FilterMode, Path, TruePose, decode, encode
from safenav.runtime.main import Node
from safenav.topics import Topics
from services.edf_server.config import EdfServerConfig
from services.edf_server.node import EdfServerNode
from services.recorder.core import McapRecorder
from services.recorder.node import RecorderNode
from sim.run import prepare
from sim.scenario import Scenario, scenario_from_dict
from sim.world_config import WorldConfig
from sim.world_node import WorldNode

RADIUS_M = 0.25
ROBOTS = {"r1": ((1.0, 2.0), (11.0, 2.0)), "r2": ((11.0, 2.0), (1.0, 2.0))}


def corridor(neighbours: bool) -> Scenario:
    """A 12 m × 4 m corridor, the two robots swapping its ends head on."""
    return scenario_from_dict(
        {
            "name": "swap",
            "map": {"bounds": [0.0, 0.0, 12.0, 4.0], "resolution_m": 0.05, "walls": True},
            "start": [1.0, 2.0],
            "goal": [11.0, 2.0],
            "robots": [
                {"name": r, "start": list(s), "goal": list(g)} for r, (s, g) in ROBOTS.items()
            ],
            "filter": {
                "rate_hz": 10,
                "epsilon_m": 0.15,
                "beta": 0.95,
                "gamma_m": 0.29,
                "alpha_per_s": 1.0,
                "v_max_mps": 0.5,
                "radius_m": RADIUS_M,
                "neighbours": neighbours,
            },
            "follower": {
                "rate_hz": 10,
                "lookahead_m": 0.6,
                "speed_mps": 0.45,
                "goal_tolerance_m": 0.2,
            },
            "localization": {"model": "random_walk", "epsilon_m": 0.15},
            "run": {"rate_hz": 50, "max_time_s": 60, "seed": 4},
        },
        source="swap.yaml",
    )


def _run(
    scn: Scenario, record: FsPath | None = None
) -> tuple[dict[str, WorldNode], dict[str, SafetyFilterNode], float]:
    """The swap on the memory bus (the EDF server's field, fixed straight paths); with
    ``record``, r1's keys and the site's recorded to that MCAP file as ``safenav up
    --record`` does."""
    net = MemoryNetwork()
    clock = net.clock
    edge: list[Node] = [
        EdfServerNode(net.bus("edf"), EdfServerConfig.from_dict({"map": scn.map.model_dump()}))
    ]
    if record is not None:
        edge.insert(0, RecorderNode(net.bus("recorder"), McapRecorder(record), robot="r1"))
    for n in edge:
        n.start()
    planner = net.bus("planner")
    worlds: dict[str, WorldNode] = {}
    filters: dict[str, SafetyFilterNode] = {}
    followers: dict[str, PathFollowerNode] = {}
    truth: dict[str, list[tuple[float, float, float]]] = {r: [] for r in ROBOTS}
    probe = net.bus("probe")
    for r, (start, goal) in ROBOTS.items():
        t = Topics(r)
        planner.publish_latched(t.path, encode(Path(poses=[start, goal], plan_id=1)))
        worlds[r] = WorldNode.from_scenario(
            net.bus(f"{r}/sim"),
            scn,
            WorldConfig.from_scenario(scn, {"start": start, "goal": goal, "seed": len(worlds)}),
            robot=r,
        )
        followers[r] = PathFollowerNode(
            net.bus(f"{r}/follower"), PathFollowerConfig.from_scenario(scn), robot=r
        )
        filters[r] = SafetyFilterNode(
            net.bus(f"{r}/filter"), SafetyFilterConfig.from_scenario(scn), robot=r
        )

        def on_true(_k: str, p: bytes, r: str = r) -> None:
            m = decode(p, TruePose)
            truth[r].append((clock.now(), m.x_m, m.y_m))

        probe.subscribe(t.pose_true, on_true)
    for nodes in (worlds, followers, filters):
        for n in nodes.values():
            n.start()
        clock.advance(1e-4)
    while not all(w.done for w in worlds.values()) and clock.now() < scn.run.max_time_s + 5.0:
        clock.advance(1.0)
    a, b = (np.asarray(truth[r]) for r in ROBOTS)
    k = min(len(a), len(b))
    closest = float(np.min(np.hypot(a[:k, 1] - b[:k, 1], a[:k, 2] - b[:k, 2])))
    for n in (*worlds.values(), *followers.values(), *filters.values(), *reversed(edge)):
        n.close()
    return worlds, filters, closest


@pytest.mark.timeout(300)
def test_two_robots_head_on_pass_each_other_apart_and_both_reach() -> None:
    worlds, filters, closest = _run(corridor(neighbours=True))
    assert closest >= 2 * RADIUS_M, closest
    for r, w in worlds.items():
        assert w.outcome == "reached", (r, w.outcome)
        assert not w.violated
    for f in filters.values():
        assert f.counts["announcements"] > 100
        assert f.counts["rejected"] == 0
        assert f.neighbours.heard.keys() == set(ROBOTS) - {f.topics.robot}
    # the world of a robot done first waited for the other (still standing, announced)
    assert all(w.fleet_done == set(ROBOTS) - {r} for r, w in worlds.items())


@pytest.mark.timeout(300)
def test_without_mutual_awareness_they_drive_through_each_other() -> None:
    _, filters, closest = _run(corridor(neighbours=False))
    assert closest < 2 * RADIUS_M, closest
    assert all(f.counts["stale_neighbour"] == 0 for f in filters.values())


@pytest.mark.timeout(120)
def test_a_robot_of_the_fleet_not_heard_is_a_stop() -> None:
    """Only r1's nodes run: its filter never hears r2 and holds it at its start."""
    scn = corridor(neighbours=True)
    prep = prepare(scn)
    net = MemoryNetwork()
    t = Topics("r1")
    field = encode(FieldMsg.from_data(1, prep.field.to_bytes(), seq=1))
    net.bus("edf").declare_queryable(t.field_query, lambda _k, _p: field)
    net.bus("planner").publish_latched(t.path, encode(Path(poses=list(ROBOTS["r1"]), plan_id=1)))
    nodes: list[Any] = [
        WorldNode.from_scenario(net.bus("sim"), scn, robot="r1"),
        PathFollowerNode(net.bus("fol"), PathFollowerConfig.from_scenario(scn), robot="r1"),
        SafetyFilterNode(net.bus("filt"), SafetyFilterConfig.from_scenario(scn), robot="r1"),
    ]
    for n in nodes:
        n.start()
        net.clock.advance(1e-4)
    net.clock.advance(5.0)
    world, filt = nodes[0], nodes[2]
    assert filt.mode is FilterMode.STALE_NEIGHBOUR
    assert filt.counts["stale_neighbour"] > 10
    x, y = world.position_m
    assert math.hypot(x - 1.0, y - 2.0) < 1e-9  # it never moved
    for n in nodes:
        n.close()


@pytest.mark.timeout(300)
def test_a_recorded_fleet_robots_steps_replay_with_the_neighbours_they_were_given(
    tmp_path: FsPath,
) -> None:
    """r1's recording (``safenav up --record``'s channels): every step's FilterStep carries
    the other robot's row as the step was given it, and the replay of the recording gives
    the recorded u_safe (issue 24's round trip, with neighbours: without the rows the
    commands near r2 differ: 94 of 599, measured)."""
    from app.replay import cli, recorded

    mcap = tmp_path / "swap.mcap"
    _, filters, _ = _run(corridor(neighbours=True), record=mcap)
    doc = cli.run(mcap, tmp_path / "replay")
    r = doc["recorded"]
    assert r["robot"] == "r1"
    assert r["steps"] == filters["r1"].counts["commands"] > 200
    assert r["paired"] == r["steps"]
    assert r["differ"] == 0, r
    assert r["max_abs_diff_mps"] <= recorded.MATCH_MPS
