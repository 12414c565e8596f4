"""The adapter carries the robot's own obstacle topics to the filter: each configured source's
ROS 2 messages (LaserScan, nav2_msgs/Costmap) become that source's safenav message on its
kind's key, placed on the base by the static TF; a reading in a frame it cannot place is
dropped, not guessed."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from safenav.bus.memory import MemoryNetwork
from safenav.errors import ConfigError
from safenav.messages import CostmapMsg, LaserScanMsg, decode
from safenav.ros2 import channels, convert, wire
from safenav.sources import source_of
from safenav.topics import Topics
from services.ros2_adapter.config import load_config
from services.ros2_adapter.node import AdapterConfig, Ros2AdapterNode
from tests.services.ros2_adapter.test_node import StandinGraph, _tf

SOURCES = [
    {"name": "scan", "kind": "laser_scan", "ros_topic": "/scan"},
    {"name": "local", "kind": "costmap", "ros_topic": "/local_costmap/costmap"},
]


def _scan(frame: str) -> Any:
    ts = wire.typestore("jazzy").types
    r = np.full(8, np.inf, np.float32)
    r[0] = 1.0  # beam 0 straight ahead: 1 m from the scanner
    return ts["sensor_msgs/msg/LaserScan"](
        header=convert.header(5_000_000_000, frame), angle_min=0.0,
        angle_max=2 * math.pi * 7 / 8, angle_increment=2 * math.pi / 8, time_increment=0.0,
        scan_time=0.1, range_min=0.05, range_max=8.0, ranges=r,
        intensities=np.zeros(0, np.float32),
    )  # fmt: skip


def _costmap() -> Any:
    ts = channels.typestore("jazzy").types  # nav2_msgs registered
    cells = np.zeros(400, np.uint8)
    cells[210] = 254
    meta = ts["nav2_msgs/msg/CostmapMetaData"](
        map_load_time=convert.header(0, "").stamp, update_time=convert.header(0, "").stamp,
        layer="master", resolution=0.05, size_x=20, size_y=20,
        origin=convert.pose_msg(-0.5, -0.5, 0.0),
    )  # fmt: skip
    return ts["nav2_msgs/msg/Costmap"](
        header=convert.header(0, "base_footprint"), metadata=meta, data=cells
    )


@pytest.fixture
def adapter() -> tuple[Ros2AdapterNode, StandinGraph, list[Any], Any]:
    net = MemoryNetwork()
    graph = StandinGraph()
    config = AdapterConfig.model_validate({"sources": SOURCES})
    node = Ros2AdapterNode(net.bus("adapter"), graph, config, robot="r1")  # type: ignore[arg-type]
    node.start()
    t = Topics("r1")
    got: list[Any] = []
    obs = net.bus("filter")
    obs.subscribe(t.scan, lambda _k, p: got.append(decode(p, LaserScanMsg)))
    obs.subscribe(t.costmap, lambda _k, p: got.append(decode(p, CostmapMsg)))
    return node, graph, got, net.clock


def test_the_robots_scan_and_costmap_reach_the_filter_placed_on_the_base(adapter: Any) -> None:
    node, graph, got, clock = adapter
    assert graph.subs["/scan"][0] == "sensor_msgs/msg/LaserScan"
    assert graph.subs["/local_costmap/costmap"][0] == "nav2_msgs/msg/Costmap"
    assert graph.subs["/tf_static"][2].transient_local  # the mounts are latched
    graph.deliver("/scan", _scan("base_scan"))
    clock.advance(0.01)
    assert got == []  # base_scan is not placed yet: dropped
    assert node.counts["unplaced_frame:scan"] == 1
    graph.deliver("/tf_static", _tf("base_link", "base_scan", 0.1, 0.0, 0.0))
    graph.deliver("/scan", _scan("base_scan"))
    graph.deliver("/local_costmap/costmap", _costmap())
    clock.advance(0.01)
    scan, cm = got
    assert isinstance(scan, LaserScanMsg)
    assert scan.source == "scan"
    assert scan.mount == pytest.approx((0.1, 0.0, 0.0))
    spec = node.config.sources[0]
    pts = source_of(spec).reading(scan, spec).points
    assert pts.ravel().tolist() == pytest.approx([1.1, 0.0])  # 1 m from the scanner: 1.1 m ahead
    assert isinstance(cm, CostmapMsg)
    assert (cm.source, cm.width, cm.height) == ("local", 20, 20)
    cells = source_of(node.config.sources[1]).reading(cm, node.config.sources[1]).points
    assert len(cells) == 1  # the lethal cell
    assert float(np.hypot(*cells[0])) < 0.05  # under the robot


def test_a_source_without_its_topic_or_named_twice_is_refused() -> None:
    with pytest.raises(ConfigError, match="ros_topic"):
        load_config(overrides={"sources": [{"name": "scan", "kind": "laser_scan"}]})
    with pytest.raises(ConfigError, match="twice"):
        load_config(overrides={"sources": [SOURCES[0], {**SOURCES[0], "ros_topic": "/b"}]})
