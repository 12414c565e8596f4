from __future__ import annotations

import itertools
import json

import pytest

from safenav.bus import FaultSpec, FaultyBus, MemoryNetwork, parse_fault_arg
from safenav.errors import ConfigError

KEY = "safenav/r1/cmd_vel/ref"


def _run(
    spec: FaultSpec, seed: int, n: int = 2000, period_s: float = 0.01
) -> tuple[list[tuple[float, int]], FaultyBus]:
    """Publish n numbered samples through a FaultyBus at period_s; return (time, index) received."""
    net = MemoryNetwork()
    fb = FaultyBus(net.bus("pub"), spec, seed)
    got: list[tuple[float, int]] = []
    net.bus("sub").subscribe(KEY, lambda _k, p: got.append((net.clock.now(), int(p))))
    for i in range(n):
        net.clock.call_later(i * period_s, lambda i=i: fb.publish(KEY, str(i).encode()))
    net.clock.run_until(n * period_s + 10.0)
    return got, fb


def _spec(**rule: object) -> FaultSpec:
    return FaultSpec.from_dict({"rules": [{"key_expr": "safenav/*/cmd_vel/**", **rule}]})


def test_independent_drop_rate_is_close_to_p_and_reproducible_per_seed() -> None:
    spec = _spec(drop_p=0.2)
    got, fb = _run(spec, seed=1, n=5000)
    assert fb.stats.dropped + len(got) == 5000
    assert abs(fb.stats.dropped / 5000 - 0.2) < 0.03
    again, _ = _run(spec, seed=1, n=5000)
    other, _ = _run(spec, seed=2, n=5000)
    assert again == got
    assert other != got


def _mean_run_length(lost: list[bool]) -> float:
    runs, cur = [], 0
    for x in lost:
        if x:
            cur += 1
        elif cur:
            runs.append(cur)
            cur = 0
    return sum(runs) / len(runs)


def test_bursts_are_longer_than_independent_drops_at_the_same_rate() -> None:
    n = 5000
    # stationary bad fraction p_gb / (p_gb + p_bg) = 0.05 / 0.25 = 0.2
    burst, fb = _run(_spec(burst={"p_good_to_bad": 0.05, "p_bad_to_good": 0.2}), seed=3, n=n)
    indep, _ = _run(_spec(drop_p=0.2), seed=3, n=n)
    lost_b = [True] * n
    for _, i in burst:
        lost_b[i] = False
    lost_i = [True] * n
    for _, i in indep:
        lost_i[i] = False
    assert abs(sum(lost_b) / n - 0.2) < 0.06
    assert _mean_run_length(lost_b) > 2.5 * _mean_run_length(lost_i)
    assert fb.stats.dropped == sum(lost_b)


def test_partition_drops_exactly_inside_the_window() -> None:
    got, fb = _run(_spec(partitions=[[5.0, 7.0]]), seed=0, n=1000, period_s=0.01)
    times = [t for t, _ in got]
    assert not any(5.0 <= t < 7.0 for t in times)
    assert fb.stats.partitioned == 200
    assert len(got) == 800
    assert max(t for t in times if t < 5.0) == pytest.approx(4.99)
    assert min(t for t in times if t >= 7.0) == pytest.approx(7.0)


def test_active_windows_time_the_other_faults() -> None:
    # loss only in [2, 3) and delay only in [5, 6): a timed episode, then the link heals
    got, fb = _run(
        FaultSpec.from_cli(
            [
                "safenav/*/cmd_vel/**:drop=1.0,active=2-3",
                "safenav/*/cmd_vel/**:delay=0.5,active=5-6",
            ]
        ),
        seed=0,
        n=1000,
        period_s=0.01,
    )
    sent = {i: i * 0.01 for i in range(1000)}
    received = {i: t for t, i in got}
    assert set(sent) - set(received) == {i for i in sent if 2.0 <= sent[i] < 3.0 - 1e-9}
    assert fb.stats.dropped == 100
    late = {i for i, t in received.items() if t - sent[i] > 1e-9}
    assert late == {i for i in received if 5.0 - 1e-9 <= sent[i] < 6.0 - 1e-9}
    assert all(received[i] - sent[i] == pytest.approx(0.5) for i in late)
    with pytest.raises(ConfigError, match="active window"):
        parse_fault_arg("**:drop=0.5,active=3-2")


def test_delay_and_jitter_are_scheduled_on_the_clock() -> None:
    got, fb = _run(_spec(delay_s=0.2), seed=0, n=50)
    assert [i for _, i in got] == list(range(50))
    assert all(t == pytest.approx(i * 0.01 + 0.2) for t, i in got)
    assert fb.stats.delayed == 50
    jit, _ = _run(_spec(delay_s=0.1, jitter_s=0.05), seed=0, n=500)
    lat = [t - i * 0.01 for t, i in jit]
    assert all(0.05 - 1e-9 <= d <= 0.15 + 1e-9 for d in lat)
    assert [t for t, _ in jit] == sorted(t for t, _ in jit)  # delivered in clock order
    assert [i for _, i in jit] != sorted(i for _, i in jit)  # jitter reorders samples


def test_duplicates_and_reordering_happen() -> None:
    got, fb = _run(_spec(duplicate_p=0.1), seed=4, n=1000)
    assert len(got) == 1000 + fb.stats.duplicated
    assert 60 < fb.stats.duplicated < 140
    got, fb = _run(_spec(reorder_p=0.1), seed=4, n=1000)
    order = [i for _, i in got]
    assert sorted(order) == list(range(1000))  # nothing lost
    swaps = sum(1 for a, b in itertools.pairwise(order) if a > b)
    assert swaps == fb.stats.reordered > 50


def test_held_sample_is_released_after_hold_time_when_no_next_sample() -> None:
    got, _ = _run(_spec(reorder_p=1.0, reorder_hold_s=0.5), seed=0, n=1)
    assert got == [(pytest.approx(0.5), 0)]


def test_incoming_rules_affect_only_the_wrapped_node() -> None:
    net = MemoryNetwork()
    pub = net.bus("pub")
    spec = FaultSpec.from_cli([f"{KEY}:dir=in,drop=1.0"])
    faulty_sub = FaultyBus(net.bus("robot"), spec, seed=0)
    a: list[bytes] = []
    b: list[bytes] = []
    faulty_sub.subscribe(KEY, lambda _k, p: a.append(p))
    net.bus("other").subscribe(KEY, lambda _k, p: b.append(p))
    faulty_sub.publish(KEY, b"own")  # outgoing is unaffected by an 'in' rule
    pub.publish(KEY, b"x")
    net.clock.advance(0.0)
    assert a == []
    assert b == [b"own", b"x"]


def test_unmatched_keys_pass_untouched_and_queries_obey_partitions() -> None:
    net = MemoryNetwork()
    spec = FaultSpec.from_cli(["safenav/r1/field/**:drop=1.0,partition=0-1"])
    fb = FaultyBus(net.bus("robot"), spec, seed=0)
    net.bus("edf").declare_queryable("safenav/r1/field/query", lambda _k, _p: b"F")
    got: list[bytes] = []
    net.bus("x").subscribe(KEY, lambda _k, p: got.append(p))
    fb.publish(KEY, b"ok")
    net.clock.advance(0.0)
    assert got == [b"ok"]
    assert fb.query("safenav/r1/field/query") == []
    assert fb.stats.partitioned == 1


def test_cli_syntax_parses_every_option() -> None:
    rule = parse_fault_arg(
        "safenav/*/path:delay=0.2,jitter=0.05,dist=normal,drop=0.2,dup=0.01,reorder=0.02,"
        "burst=0.05/0.3/0.9,partition=10-12+20-25,dir=out,hold=0.3"
    )
    assert rule.key_expr == "safenav/*/path"
    assert rule.delay_s == 0.2
    assert rule.jitter_dist == "normal"
    assert rule.burst is not None
    assert rule.burst.drop_in_bad == 0.9
    assert rule.partitions == ((10.0, 12.0), (20.0, 25.0))
    assert rule.direction == "out"
    assert parse_fault_arg("drop=0.1").key_expr == "**"


@pytest.mark.parametrize(
    ("arg", "field"),
    [("k:drop=1.5", "drop_p"), ("k:bogus=1", "bogus"), ("k:delay=abc", "delay"),
     ("k:partition=5-2", "partitions"), ("a//b:drop=0.1", "key_expr")],
)  # fmt: skip
def test_bad_cli_values_raise_config_error_naming_the_field(arg: str, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        parse_fault_arg(arg)


def test_env_and_dict_forms() -> None:
    env = {"SAFENAV_FAULTS": json.dumps([{"key_expr": "safenav/**", "drop_p": 0.5}])}
    spec = FaultSpec.from_env(env)
    assert spec.rules[0].drop_p == 0.5
    assert FaultSpec.from_env({}).rules == ()
    with pytest.raises(ConfigError, match=r"rules\[0\]\.duplicate_p"):
        FaultSpec.from_dict({"rules": [{"duplicate_p": -1}]})
    with pytest.raises(ConfigError, match="SAFENAV_FAULTS"):
        FaultSpec.from_env({"SAFENAV_FAULTS": "{not json"})
