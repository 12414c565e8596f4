"""The shipped Foxglove layout: what its generator makes, a well-formed layout file, and
every topic it names a channel the recorder writes and the live view serves."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon

from safenav.field import DistanceField
from safenav.messages import (
    FieldDeltaMsg,
    FieldMsg,
    FilterMode,
    FilterStatus,
    Message,
    Pose2D,
    TruePose,
    VelocityCommand,
    Zone,
    ZoneList,
)
from safenav.messages import Path as PathMsg
from safenav.ros2 import channels
from safenav.ros2.channels import Scene
from safenav.topics import Topics
from tests.scripts.generator import load_script

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "docs" / "foxglove" / "safenav_layout.json"
T = Topics("r1")


def test_generator_reproduces_the_shipped_layout(tmp_path: Path) -> None:
    mod = load_script("make_foxglove_layout")
    out = tmp_path / "layout.json"
    assert mod.main(["--out", str(out)]) == 0
    assert json.loads(out.read_text()) == json.loads(SHIPPED.read_text())


def test_the_layout_is_a_well_formed_layout_file() -> None:
    mod = load_script("make_foxglove_layout")
    doc = json.loads(SHIPPED.read_text())
    assert mod.problems(doc) == []
    three_d = doc["configById"]["3D!safenav"]
    assert three_d["followTf"] == "map"
    assert three_d["cameraState"]["perspective"] is False  # top-down
    # the checker sees what the app would refuse
    broken = json.loads(SHIPPED.read_text())
    del broken["configById"]["Plot!safenav_h"]
    broken["layout"]["first"] = "Gauge"
    del broken["userNodes"]
    assert sorted(mod.problems(broken)) == [
        "config 3D!safenav is in no panel of the layout tree",
        "no userNodes",
        "panel Gauge of the layout tree has no config",
        "panel Plot!safenav_h of the layout tree has no config",
        "panel id Gauge is not <type>!<name> of a known type",
    ]


def _one_run() -> dict[str, str]:
    """Every channel (topic → ROS type) of a robot's run: the site's field, a zone delta,
    the zones, the path, and the robot's status, estimate, truth and commands."""
    g = np.zeros((80, 200), dtype=bool)
    g[:2, :] = True
    base = DistanceField.from_occupancy(g, resolution=0.05, origin=(0.0, 0.0))
    spill = [(4.0, 2.0), (5.0, 2.0), (5.0, 3.0), (4.0, 3.0)]
    zoned = base.with_zone_parts([base.zone_part("spill", Polygon(spill))])
    samples: list[tuple[str, Message]] = [
        (T.field, FieldMsg.from_data(1, base.to_bytes())),
        (T.field_delta, FieldDeltaMsg.from_data(2, 1, base.checksum, zoned.zone_delta_bytes())),
        (T.zones, ZoneList(zones=[Zone(zone_id="spill", polygon=spill)])),
        (T.path, PathMsg(poses=[(1.0, 1.0), (9.0, 1.0)])),
        (T.filter_status, FilterStatus(mode=FilterMode.FILTERING, config={"epsilon_m": 0.25})),
        (T.filter_status, FilterStatus(mode=FilterMode.FILTERING, config={"gamma_m": 0.3})),
        (T.pose_estimate, Pose2D(x_m=1.0, y_m=1.0)),
        (T.pose_true, TruePose(x_m=1.0, y_m=1.1)),
        (T.cmd_ref, VelocityCommand(vx_mps=0.4, vy_mps=0.0)),
        (T.cmd_safe, VelocityCommand(vx_mps=0.3, vy_mps=0.0)),
    ]
    sc = Scene()
    out: dict[str, str] = {}
    for key, msg in samples:
        for o in sc.convert(key, msg):
            out[o.topic] = o.ros_type
    return out


def test_every_topic_of_the_layout_is_a_channel_of_the_mapping_with_a_fitting_type() -> None:
    mod = load_script("make_foxglove_layout")
    doc = json.loads(SHIPPED.read_text())
    produced = _one_run()
    named = mod.topics_of(doc)
    assert named
    assert named <= set(produced), sorted(named - set(produced))
    for topic, settings in doc["configById"]["3D!safenav"]["topics"].items():
        if "colorMode" in settings:  # occupancy-grid settings
            assert produced[topic] == channels.GRID, topic
    state = f"/{T.filter_status}/state"
    assert produced[state] == channels.FILTER_STATE
    fields = channels.FILTER_STATE_MSG
    for p in doc["configById"]["Plot!safenav_h"]["paths"]:
        topic, field = p["value"].split(".", 1)
        assert topic == state
        assert f" {field}\n" in fields  # a field of the message the plot reads
