"""Planner node on the in-memory bus and a simulated clock."""

from __future__ import annotations

import numpy as np
import pytest

from safenav.bus import MemoryNetwork
from safenav.messages import Goal, MapMsg, Path, Pose2D, Zone, ZoneList, decode, encode
from safenav.topics import Topics
from services.planner.config import PlannerConfig
from services.planner.node import PlannerNode

T = Topics("r1")
GATE = Zone(zone_id="gate", polygon=[(2.8, 2.5), (3.2, 2.5), (3.2, 4.0), (2.8, 4.0)])
CRATE = Zone(zone_id="crate", polygon=[(4.0, 2.0), (4.6, 2.0), (4.6, 2.8), (4.0, 2.8)])


@pytest.fixture
def net() -> MemoryNetwork:
    return MemoryNetwork()


def _paths(received: list[bytes]) -> list[Path]:
    return [decode(p, Path) for p in received]


def _recorder(net: MemoryNetwork) -> list[bytes]:
    got: list[bytes] = []
    net.bus("follower").subscribe(T.path, lambda _k, p: got.append(p), history=True)
    return got


def test_plans_the_fixed_task_and_replans_on_zone_and_goal_changes(
    net: MemoryNetwork, room_map: dict[str, object]
) -> None:
    config = PlannerConfig.from_dict(
        {"map": room_map, "start": [1.0, 1.0], "goal": [5.0, 1.0], "use_pose": False}
    )
    node = PlannerNode(net.bus("planner"), config, robot="r1")
    node.start()
    got = _recorder(net)
    net.clock.advance(0.0)
    assert [p.plan_id for p in _paths(got)] == [1]
    assert net.bus("x").liveliness_get(T.site_alive_any) == [T.site_alive("planner")]

    sensor = net.bus("sensor")
    sensor.publish_latched(T.zones, encode(ZoneList(zones=[CRATE])))
    net.clock.advance(0.0)
    assert [p.plan_id for p in _paths(got)] == [1, 2]
    assert _paths(got)[1].poses != _paths(got)[0].poses

    sensor.publish_latched(T.zones, encode(ZoneList(zones=[CRATE, GATE])))
    net.clock.advance(0.0)
    assert len(got) == 2  # no path: nothing new, the last one stays latched
    assert node.failures == 1

    net.bus("ui").publish(T.goal, encode(Goal(x_m=1.0, y_m=3.0)))
    net.clock.advance(0.0)
    last = _paths(got)[-1]
    assert last.plan_id == 3
    assert last.poses[-1] == (1.0, 3.0)
    node.close()


def test_waits_for_a_pose_then_plans_from_it(
    net: MemoryNetwork, room_map: dict[str, object]
) -> None:
    config = PlannerConfig.from_dict({"map": room_map, "goal": [5.0, 1.0]})
    PlannerNode(net.bus("planner"), config).start()
    got = _recorder(net)
    net.clock.advance(0.0)
    assert got == []
    net.bus("loc").publish(T.pose_estimate, encode(Pose2D(x_m=0.8, y_m=3.0)))
    net.clock.advance(0.0)
    assert [p.poses[0] for p in _paths(got)] == [(0.8, 3.0)]


def test_takes_the_map_from_a_map_message(net: MemoryNetwork) -> None:
    grid = np.zeros((40, 60), dtype=np.int8)
    grid[:, 0] = grid[:, -1] = grid[0, :] = grid[-1, :] = 100  # walls
    grid[0:26, 29:31] = 100  # the divider, open above y = 2.6
    msg = MapMsg(width=60, height=40, resolution_m=0.1, data=grid.tobytes())
    net.bus("map_server").publish_latched(T.map, encode(msg))
    config = PlannerConfig.from_dict({"start": [1.0, 1.0], "goal": [5.0, 1.0]})
    node = PlannerNode(net.bus("planner"), config)
    node.start()
    got = _recorder(net)
    net.clock.advance(0.0)
    path = _paths(got)[0]
    assert max(y for _, y in path.poses) > 2.6
    assert node.rejected == 0
