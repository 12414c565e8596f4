"""The three edge services together on one in-memory network (deterministic)."""

from __future__ import annotations

from safenav.bus import FaultSpec, FaultyBus, MemoryNetwork
from safenav.field import DistanceField
from safenav.messages import FieldDeltaMsg, FieldMsg, Path, decode
from safenav.runtime.main import Node
from safenav.topics import Topics
from services.edf_server.config import EdfServerConfig
from services.edf_server.node import EdfServerNode
from services.external_sensor.config import ExternalSensorConfig
from services.external_sensor.node import ExternalSensorNode
from services.planner.config import PlannerConfig
from services.planner.node import PlannerNode

T = Topics("r1")
CRATE = [[4.0, 2.0], [4.6, 2.0], [4.6, 2.8], [4.0, 2.8]]


def test_a_zone_from_the_sensor_reaches_the_field_and_the_path(
    room_map: dict[str, object],
) -> None:
    net = MemoryNetwork(latency_s=0.01)
    sensor_cfg = ExternalSensorConfig.from_dict(
        {"zones": [{"zone_id": "crate", "polygon": CRATE, "appear_s": 2.0}]}
    )
    # The sensor's link drops every other sample at random: the periodic republish recovers.
    lossy = FaultyBus(net.bus("sensor"), FaultSpec.from_cli(["drop=0.5"]), seed=3)
    nodes: list[Node] = [
        ExternalSensorNode(lossy, sensor_cfg),
        EdfServerNode(net.bus("edf"), EdfServerConfig.from_dict({"map": room_map})),
        PlannerNode(
            net.bus("planner"),
            PlannerConfig.from_dict(
                {"map": room_map, "start": [1.0, 1.0], "goal": [5.0, 1.0], "use_pose": False}
            ),
        ),
    ]
    for n in nodes:
        n.start()
    fields: list[FieldMsg] = []
    paths: list[Path] = []
    robot = net.bus("robot")
    deltas: list[FieldDeltaMsg] = []
    robot.subscribe(T.field, lambda _k, p: fields.append(decode(p, FieldMsg)), history=True)
    robot.subscribe(T.field_delta, lambda _k, p: deltas.append(decode(p, FieldDeltaMsg)))
    robot.subscribe(T.path, lambda _k, p: paths.append(decode(p, Path)), history=True)
    net.clock.run_until(1.5)
    # Re-sends (every 1 s) repeat the same version / plan.
    assert list(dict.fromkeys(f.version for f in fields)) == [1]
    assert list(dict.fromkeys(p.plan_id for p in paths)) == [1]
    net.clock.run_until(10.0)
    assert {f.version for f in fields} == {1}  # the base; the zone comes as a delta
    assert deltas[-1].version == 2
    base = DistanceField.from_bytes(fields[-1].data)
    assert base.with_zone_delta(deltas[-1].data).query(4.3, 3.0)[0] < 0.21
    assert paths[-1].plan_id == 2
    assert sorted(Topics.service_of(k) for k in robot.liveliness_get(T.site_alive_any)) == [
        "edf_server",
        "external_sensor",
        "planner",
    ]
    for n in nodes:
        n.close()
