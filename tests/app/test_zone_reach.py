"""The launcher passes the EDF server the filters' reach, and the filter takes those fields.

If the reach the launcher computes were below the one the filter computes on the field
it receives, the filter would refuse every zone delta and drive on without the zone:
here each shipped scenario's edge and filter, on the memory bus with the launcher's
reach, swap the zone in and refuse nothing.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from app import preflight
from app.stack import Stack, zone_reach_m
from robot.safety_filter.config import SafetyFilterConfig
from robot.safety_filter.node import SafetyFilterNode
from safenav.bus import MemoryNetwork
from services.edf_server.config import load_config
from services.edf_server.node import EdfServerNode
from services.external_sensor.config import ExternalSensorConfig
from services.external_sensor.node import ExternalSensorNode
from sim.scenario import SCENARIO_DIR, load_scenario
from sim.world import zones_of


@pytest.mark.parametrize(
    "name", ["fig1_room", "net_corridor_certified", "net_spill_ahead_weak_brakes", "robot_fig7"]
)
def test_the_filter_takes_the_zone_parts_built_for_the_reach_the_launcher_passes(
    name: str, tmp_path: Path
) -> None:
    path = SCENARIO_DIR / f"{name}.yaml"
    stack = Stack(path, tmp_path)
    reach = stack.zone_reach_m
    if math.isfinite(reach):  # the launcher passes it (a scenario without V: unbounded parts)
        assert stack.command("edf_server")[1][-2:] == ["--zone-reach", repr(reach)]
    scn = load_scenario(path)
    net = MemoryNetwork(latency_s=0.002)
    zones = [z.model_dump() | {"appear_s": 0.0} for z in scn.zones]
    sensor = ExternalSensorNode(net.bus("sensor"), ExternalSensorConfig.from_dict({"zones": zones}))
    # the two services as their command lines make them: --scenario, and the launcher's reach
    edf_config = load_config(
        scenario=str(path),
        overrides={"zone_reach_m": reach if math.isfinite(reach) else None},
    )
    edf = EdfServerNode(net.bus("edf"), edf_config)
    filt = SafetyFilterNode(
        net.bus("robot"),
        SafetyFilterConfig.from_scenario(_raw(path), source=path),
        offload=False,
    )
    for node in (sensor, edf, filt):
        node.start()
    net.clock.run_until(3.0)
    assert zones_of(scn), name
    assert filt.counts["rejected"] == 0, name
    assert filt.counts["field_swaps"] + filt.counts["delta_swaps"] >= 1
    assert filt.field is not None
    x, y = scn.zones[0].polygon[0]
    assert filt.field.query(x, y)[0] < 0.05  # the zone is in the field it holds
    for node in (sensor, edf, filt):
        node.close()


def _raw(path: Path) -> dict[str, object]:
    import yaml

    data = yaml.safe_load(path.read_text())
    assert isinstance(data, dict)
    return data


@pytest.mark.parametrize("aware", [True, False])
def test_a_fleets_reach_is_that_of_the_filters_its_robots_run(aware: bool, tmp_path: Path) -> None:
    """Robots that see each other run their filter with ``neighbours`` (the launcher passes
    --neighbours), whose reach is larger (the paper's constraint in its polygonal form near
    a neighbour): the EDF server's parts must be built for it, or every filter refuses the
    zone and stops (a fleet run of net_corridor deadlocked so)."""
    path = SCENARIO_DIR / "net_corridor.yaml"
    stack = Stack(path, tmp_path, robots=3, aware=aware)
    scn = load_scenario(path)
    for task in stack.tasks:
        args = stack.command(f"{task.name}/safety_filter")[1]
        assert ("--neighbours" if aware else "--no-neighbours") in args
        assert stack.filter_of(task).neighbours is aware
    edf = stack.command("edf_server")[1]
    reach = float(edf[edf.index("--zone-reach") + 1])
    assert reach == stack.zone_reach_m
    field = preflight.check(scn, []).field
    seeing = zone_reach_m(scn, field, scn.filter.replace(neighbours=True))
    alone = zone_reach_m(scn, field)
    assert seeing > alone
    assert reach == (seeing if aware else alone)
