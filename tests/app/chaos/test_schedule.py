"""The chaos schedule: drawn from the seed alone, data that round-trips, rules that hold."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.chaos.schedule import (
    KINDS,
    OFFSET_ENV,
    PAUSE_MAX_S,
    ClockStepEvent,
    DrawSpace,
    PauseEvent,
    RestartEvent,
    Schedule,
    draw,
    load_schedule,
    netem_links,
    schedule_of,
)
from app.stack import EDGE, SERVICES
from safenav.bus import FaultSpec
from safenav.errors import ConfigError

SPACE = DrawSpace(horizon_s=15.0)


def test_the_draw_is_deterministic_from_the_seed() -> None:
    assert draw(7, SPACE) == draw(7, SPACE)
    drawn = {draw(s, SPACE).model_dump_json() for s in range(20)}
    assert len(drawn) == 20  # every seed its own schedule


def test_a_schedule_round_trips_through_its_json_record() -> None:
    for seed in range(30):
        sched = draw(seed, SPACE)
        text = json.dumps(sched.model_dump(mode="json"))
        back = schedule_of(json.loads(text), source="runs.jsonl")
        assert back == sched
        assert [type(e) for e in back.events] == [type(e) for e in sched.events]


def test_draws_cover_every_kind_within_their_bounds() -> None:
    events = [e for s in range(200) for e in draw(s, SPACE).events]
    assert {e.kind for e in events} == set(KINDS)
    for e in events:
        assert 0.5 <= e.t_s < SPACE.horizon_s
        if isinstance(e, PauseEvent):
            assert 0.0 < e.duration_s <= PAUSE_MAX_S
            assert e.target in SERVICES
        if isinstance(e, RestartEvent):
            assert e.target in EDGE
        if isinstance(e, ClockStepEvent):
            assert e.offset_s < 0.0  # stepped back
    counts = [len(draw(s, SPACE).events) for s in range(200)]
    assert min(counts) >= 2
    assert max(counts) <= 4
    only = DrawSpace(horizon_s=10.0, kinds=("pause",), events=(1, 1))
    assert all([e.kind for e in draw(s, only).events] == ["pause"] for s in range(20))


def test_bus_events_become_fault_rules_in_their_windows() -> None:
    sched = schedule_of(
        {
            "events": [
                {"kind": "partition", "t_s": 2.0, "target": "planner", "duration_s": 3.0},
                {
                    "kind": "netem", "t_s": 4.0, "target": "safety_filter",
                    "key_expr": "safenav/r1/pose/estimate", "direction": "in",
                    "delay_s": 0.2, "drop_p": 0.1, "duration_s": 5.0,
                },
                {"kind": "pause", "t_s": 1.0, "target": "sim", "duration_s": 0.5},
            ]
        },
        source="t",
    )  # fmt: skip
    rules = sched.bus_rules()
    assert set(rules) == {"planner", "safety_filter"}  # a pause is no bus rule
    part = FaultSpec.from_dict(rules["planner"]).rules[0]
    assert part.partitions == ((2.0, 5.0),)
    net = FaultSpec.from_dict(rules["safety_filter"]).rules[0]
    assert (net.delay_s, net.drop_p, net.active, net.direction) == (0.2, 0.1, ((4.0, 9.0),), "in")
    assert [e.on_bus for e in sched.events] == [True, True, False]


def test_netem_links_come_from_the_topic_table() -> None:
    links = netem_links()
    assert ("safety_filter", "safenav/r1/cmd_vel/safe", "out") in links
    assert ("sim", "safenav/r1/cmd_vel/safe", "in") in links
    assert ("safety_filter", "safenav/site/field", "in") in links
    assert all(s in SERVICES for s, _k, _d in links)


@pytest.mark.parametrize(
    ("events", "message"),
    [
        ([{"kind": "pause", "t_s": 1, "target": "safety_filter", "duration_s": 2.5}],
         "events[0].duration_s: Input should be less than or equal to 2"),
        ([{"kind": "pauze", "t_s": 1}], "events[0]: Input tag 'pauze'"),
        ([{"kind": "pause", "t_s": 1, "target": "router", "duration_s": 1}],
         "events[0].target: Value error, a paused process must be one of"),
        ([{"kind": "restart", "t_s": 1, "target": "safety_filter"}],
         "a restarted service must be one of edf_server, planner, external_sensor"),
        ([{"kind": "pause", "t_s": -1, "target": "sim", "duration_s": 1}], "events[0].t_s"),
        ([{"kind": "pause", "t_s": 1, "target": "planner", "duration_s": 1},
          {"kind": "restart", "t_s": 0.5, "target": "planner"}],
         "events[1]: restart planner after 0 s at 0.5 s overlaps events[0]"),
        ([{"kind": "cpu_hog", "t_s": 1, "duration_s": 5},
          {"kind": "cpu_hog", "t_s": 3, "duration_s": 1}],
         "events[1]: a second CPU hog at 3 s while events[0] runs (1-6 s)"),
        ([{"kind": "netem", "t_s": 1, "target": "sim", "key_expr": "safenav/**",
           "duration_s": 3}], "events[0].delay_s: a netem event needs delay_s, jitter_s or drop_p"),
        ([{"kind": "clock_step", "t_s": 1, "offset_s": 0}], "a clock step needs offset_s != 0"),
    ],
)  # fmt: skip
def test_an_invalid_schedule_fails_naming_the_event_and_the_rule(
    events: list[dict[str, object]], message: str
) -> None:
    with pytest.raises(ConfigError) as err:
        schedule_of({"events": events}, source="plan.json")
    assert str(err.value).startswith("plan.json: ")
    assert message in str(err.value)


def test_a_schedule_file_repeats_an_event(tmp_path: Path) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(
        "repeat:\n  - {every_s: 0.8, until_s: 4.0,"
        " event: {kind: pause, t_s: 1.0, target: safety_filter, duration_s: 0.45}}\n"
        "events:\n  - {kind: cpu_hog, t_s: 0.5, duration_s: 2}\n"
    )
    sched = load_schedule(f)
    assert [e.t_s for e in sched.events] == [0.5, 1.0, 1.8, 2.6, 3.4]
    assert sched.kinds() == ["pause", "cpu_hog"]
    shipped = load_schedule("filter_pauses")  # issue 21's reproduction
    pauses = [e for e in shipped.events if isinstance(e, PauseEvent)]
    assert len(pauses) == len(shipped.events) == 24
    assert {(e.target, e.duration_s) for e in pauses} == {("safety_filter", 0.45)}
    f.write_text("repeat:\n  - {every_s: 0.3, until_s: 4.0, event: {kind: pause, t_s: 1.0,"
                 " target: safety_filter, duration_s: 0.45}}\n")  # fmt: skip
    with pytest.raises(ConfigError, match=r"s.yaml: events\[1\]: pause safety_filter .* overlaps"):
        load_schedule(f)
    with pytest.raises(ConfigError, match="no shipped schedule 'nope'; known: filter_pauses"):
        load_schedule("nope")


def test_a_clock_step_restarts_the_edf_server_with_the_offset_in_its_environment() -> None:
    calls: list[tuple[str, object]] = []

    class Act:
        def pause(self, name: str, seconds: float) -> float:
            raise AssertionError((name, seconds))

        def kill(self, name: str) -> None:
            calls.append(("kill", name))

        def sleep(self, seconds: float) -> bool:
            calls.append(("sleep", seconds))
            return True

        def restart(self, name: str, env: dict[str, str] | None = None) -> float:
            calls.append(("restart", (name, env)))
            return 3.0

        def hog(self, core: int, seconds: float) -> dict[str, object]:
            raise AssertionError((core, seconds))

    got = ClockStepEvent(t_s=2.0, offset_s=-120.0).run(Act())
    assert calls == [("kill", "edf_server"), ("restart", ("edf_server", {OFFSET_ENV: "-120.0"}))]
    assert got == {"restarted": True, "alive_after_s": 3.0}
    calls.clear()
    RestartEvent(t_s=1.0, target="planner", down_s=1.5).run(Act())
    assert calls == [("kill", "planner"), ("sleep", 1.5), ("restart", ("planner", None))]
    assert Schedule().end_s() == 0.0
