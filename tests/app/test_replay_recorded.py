"""safenav's own recordings replay as they are: the recorded commands, filtered again, give the
recorded u_safe (issue 24, item 4).

The stack runs in-process on the memory bus and a simulated clock (the same node code as
``safenav up``: EDF server, external sensor, follower, filter, world, and the MCAP
recorder), on robot_fig7 (a base with inertia, the spill reported at 14.5 s: a zone delta
mid-run) with every option that reads a step's inputs (ball + latency-aware + sampled-data
+ braking: the braking check carries a certificate from step to step, the latency term
reads the pose's age, the inertia terms the measured velocity, the switch margin its age).
The network test of ``safenav up --record`` is in tests/network/test_up_record_replay.py.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from app.replay import cli, recorded
from robot.path_follower.config import PathFollowerConfig
from robot.path_follower.node import PathFollowerNode
from robot.safety_filter.config import SafetyFilterConfig
from robot.safety_filter.node import SafetyFilterNode
from safenav.bus import MemoryNetwork
from safenav.messages import Path as PathMsg
from safenav.messages import encode
from safenav.ros2 import channels
from safenav.runtime.main import Node
from safenav.topics import Topics
from services.edf_server.config import EdfServerConfig
from services.edf_server.node import EdfServerNode
from services.external_sensor.config import ExternalSensorConfig
from services.external_sensor.node import ExternalSensorNode
from services.recorder.core import McapRecorder
from services.recorder.node import RecorderNode
from sim.run import prepare
from sim.scenario import builtin_scenario, load_scenario
from sim.world_node import WorldNode

T = Topics("r1")
CERTIFIED = {
    "constraint": "ball", "beta": 0.0, "latency_aware": True, "sampled_data": True, "braking": True,
}  # fmt: skip


def run_recorded(mcap: Path, filter_over: dict[str, Any], until_s: float = 24.0) -> Any:
    """robot_fig7 on the memory bus, recorded to ``mcap``; returns the filter node."""
    scn = load_scenario(builtin_scenario("robot_fig7"))
    prep = prepare(scn)  # the path planned from the map
    net = MemoryNetwork(latency_s=0.003)  # every input arrives a little old: ages ≠ 0
    recorder = RecorderNode(net.bus("recorder"), McapRecorder(mcap), robot="r1")
    zones = {"zones": [z.model_dump() for z in scn.zones]}
    filt = SafetyFilterNode(
        net.bus("filter"), SafetyFilterConfig.from_scenario(scn, filter_over), robot="r1"
    )
    nodes: list[Node] = [
        recorder,
        EdfServerNode(net.bus("edf"), EdfServerConfig.from_dict({"map": scn.map.model_dump()})),
        ExternalSensorNode(net.bus("sensor"), ExternalSensorConfig.from_dict(zones)),
        WorldNode.from_scenario(net.bus("sim"), scn, robot="r1"),
        PathFollowerNode(net.bus("follower"), PathFollowerConfig.from_scenario(scn), robot="r1"),
        filt,
    ]
    for n in nodes:
        n.start()
        net.clock.advance(1e-4)
    path = PathMsg(poses=[(float(x), float(y)) for x, y in prep.path], plan_id=1)
    net.bus("planner").publish_latched(T.path, encode(path))  # the planner's plan
    net.clock.run_until(until_s)
    for n in reversed(nodes):
        n.close()
    return filt


@pytest.fixture(scope="module")
def certified(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    mcap = tmp_path_factory.mktemp("rec") / "run.mcap"
    return mcap, run_recorded(mcap, CERTIFIED)


def test_the_recorded_commands_filtered_again_give_the_recorded_u_safe(
    certified: tuple[Path, Any], tmp_path: Path
) -> None:
    mcap, filt = certified
    doc = cli.run(mcap, tmp_path)
    r = doc["recorded"]
    assert r["robot"] == "r1"
    assert r["filter"] == "the recording's"
    assert r["filter_label"].startswith("ball+latency_aware+sampled_data+braking")
    assert r["steps"] == filt.counts["commands"] > 200
    assert r["paired"] == r["steps"]  # every step's command recorded and paired
    assert r["differ"] == 0
    assert r["max_abs_diff_mps"] <= recorded.MATCH_MPS  # measured: exactly 0
    assert r["stepped"] > 200
    assert r["field_swaps"] >= 2  # the map's field, then the spill's delta
    assert filt.counts["delta_swaps"] >= 1
    # the certificate chain matters: commands the braking check refused are replayed too
    assert filt.counts["uncertified"] > 0
    assert doc["counts"]["commands"] == r["steps"]
    assert (tmp_path / "replay.png").stat().st_size > 10_000


def test_a_recording_has_the_map_and_the_filters_config_latched(
    certified: tuple[Path, Any],
) -> None:
    mcap, filt = certified
    with mcap.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        chans = {c.topic: c for c in summary.channels.values()}
        configs = [
            json.loads(bytes(m.data[8:]).decode().rstrip("\x00"))
            for _s, c, m in reader.iter_messages(topics=[f"/{T.filter_status}/config"])
        ]
    assert summary.schemas[chans["/map"].schema_id].name == "nav_msgs/msg/OccupancyGrid"
    for topic in ("/map", f"/{T.filter_status}/config", f"/{T.field}", f"/{T.path}"):
        assert "durability: transient_local" in chans[topic].metadata["offered_qos_profiles"]
    assert "durability: volatile" in chans[f"/{T.cmd_safe}"].metadata["offered_qos_profiles"]
    assert len(configs) == 1  # written once: the node's configuration does not change
    assert configs[0] == filt.running_config
    assert summary.schemas[chans[f"/{T.filter_step}"].schema_id].name == channels.FILTER_STEP


def test_another_filter_on_the_recorded_inputs_is_a_what_if(
    certified: tuple[Path, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mcap, _ = certified
    assert cli.main([str(mcap), "--out", str(tmp_path), "--beta", "0.95", "--constraint", "beta",
                     "--no-braking", "--no-latency-aware"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "replayed with given (--config / --scenario / flags) filter (paper beta" in out
    doc = json.loads((tmp_path / "replay.json").read_text())
    assert doc["recorded"]["differ"] > 0  # another filter: other commands


def test_the_replay_of_a_recording_fails_when_a_step_is_tampered_with(
    certified: tuple[Path, Any], tmp_path: Path
) -> None:
    """The comparison can fail: a recording whose commands were changed after the fact."""
    mcap, _ = certified
    from mcap.writer import Writer

    bad = tmp_path / "tampered.mcap"
    with mcap.open("rb") as fh, bad.open("wb") as out:
        reader = make_reader(fh)
        w = Writer(out)
        w.start(profile="ros2", library="test")
        ids: dict[int, int] = {}
        sids: dict[int, int] = {}
        k = 0
        for schema, ch, m in reader.iter_messages():
            assert schema is not None
            if schema.id not in sids:
                sids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if ch.id not in ids:
                ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sids[schema.id],
                                                ch.metadata)  # fmt: skip
            data = m.data
            if ch.topic == f"/{T.cmd_safe}":
                k += 1
                if k == 100:  # one command 1 mm/s off
                    msg = channels.typestore().deserialize_cdr(data, schema.name)
                    msg.twist.linear.x += 0.001
                    data = channels.serialize(msg, schema.name)
            w.add_message(ids[ch.id], m.log_time, data, m.publish_time)
        w.finish()  # type: ignore[no-untyped-call]
    r = cli.run(bad, tmp_path)["recorded"]
    assert r["differ"] == 1
    assert r["max_abs_diff_mps"] == pytest.approx(0.001, abs=1e-9)
