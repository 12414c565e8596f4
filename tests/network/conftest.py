"""Fixtures of the network tests: the real stack (router + six services) over loopback Zenoh.

``start_stack(scenario, **kwargs)`` starts a :class:`app.stack.Stack` (every
service a client of a router on a free port, logs in the test's tmp dir) and
returns it once every service is alive; every stack a test started is
stopped at teardown, also when the test failed. ``net`` holds helpers that
read the monitor and the world's record.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from app.monitor import Monitor
from app.stack import Stack
from robot.safety_filter.config import FirstOrderLagSpec
from safenav.messages import FilterMode, FilterStatus
from sim.scenario import SCENARIO_DIR

#: Short runs made for these tests (sim/scenarios/): the paper's filter on an ideal base, and
#: the certified filter (ball + latency-aware + braking) on a base with inertia (``_certified``).
CORRIDOR = SCENARIO_DIR / "net_corridor.yaml"
ZONE_ON_ROUTE = SCENARIO_DIR / "net_zone_on_route.yaml"
FILTERS = ("paper", "certified")
#: Generous bound on every wait: these tests must pass on a loaded 2-core machine.
WAIT_S = 60.0
#: Follower speed (m/s) of the tests that kill and restart a service mid-run. A restart
#: (the Python process starting, its imports, the service's own start-up) took up to
#: 7 s on a loaded 2-core machine and the stack's start-up eats into the world's time,
#: so at the corridor's 0.7 m/s the robot could reach the goal — and the world stop, and
#: the filter go stale_pose, as designed — before the restarted service was heard.
#: At 0.35 m/s the 8 m path takes ≈ 25 s of driving.
SLOW = ("--speed", "0.35")

StartStack = Callable[..., Stack]


@pytest.fixture
def start_stack(tmp_path: Path) -> Iterator[StartStack]:
    """A factory of started stacks, all stopped at teardown."""
    with contextlib.ExitStack() as stacks:
        n = 0

        def start(scenario: Path = CORRIDOR, **kwargs: Any) -> Stack:
            nonlocal n
            n += 1
            stack = Stack(scenario, tmp_path / f"stack{n}", ready_timeout_s=WAIT_S, **kwargs)
            return stacks.enter_context(stack)

        yield start


class Net:
    """Helpers over a stack's monitor and record."""

    corridor = CORRIDOR
    zone_on_route = ZONE_ON_ROUTE
    wait_s = WAIT_S
    slow = SLOW

    @staticmethod
    def moved_m(stack: Stack) -> float:
        """Distance (m) of the latest true position from the scenario's start."""
        p = stack.monitor.true_pose
        if p is None:
            return 0.0
        return math.hypot(p.x_m - stack.scn.start[0], p.y_m - stack.scn.start[1])

    @staticmethod
    def wait_moving(stack: Stack, distance_m: float = 0.5) -> None:
        """Wait until the true robot has moved ``distance_m`` from the start."""
        ok = stack.wait_until(lambda _m: Net.moved_m(stack) >= distance_m, WAIT_S)
        assert ok, f"the robot did not move {distance_m} m; logs in {stack.out / 'logs'}"

    @staticmethod
    def wait_for_s(stack: Stack, seconds: float) -> None:
        """Let the stack run for ``seconds`` (checking that no process died)."""
        until = stack.elapsed_s() + seconds
        stack.wait_until(lambda _m: stack.elapsed_s() >= until, seconds + 1.0)

    @staticmethod
    def statuses(stack: Stack, t0: float, t1: float = math.inf) -> list[FilterStatus]:
        """Filter statuses that arrived in ``[t0, t1)`` (monotonic s)."""
        m: Monitor = stack.monitor
        return [s for t, s in m.since(m.filter_history, t0) if t < t1]

    @staticmethod
    def driving_statuses(stack: Stack, t0: float) -> list[FilterStatus]:
        """Filter statuses from ``t0`` until the world's run ended (monotonic s).

        When the run ends the world exits, the estimates stop and the filter stops
        with ``stale_pose`` (its rule 2): statuses after that say nothing about a fault.
        """
        end = stack.monitor.done_at
        return Net.statuses(stack, t0, math.inf if end is None else end)

    @staticmethod
    def assert_driving_at(stack: Stack, t: float, what: str) -> None:
        """The world's run had not ended at monotonic time ``t`` (else the test proves nothing)."""
        end = stack.monitor.done_at
        assert end is None or t < end, (
            f"{what} came {t - end:.2f} s after the run ended; logs in {stack.out / 'logs'}"
        )

    @staticmethod
    def field_version(stack: Stack) -> int | None:
        f = stack.monitor.filter
        return None if f is None else f.field_version

    @staticmethod
    def held_versions(stack: Stack, t0: float, t1: float = math.inf) -> set[int | None]:
        """The field versions of the filter statuses that arrived in ``[t0, t1)``."""
        return {s.field_version for s in Net.statuses(stack, t0, t1)}

    @staticmethod
    def settle_s(stack: Stack, speed_mps: float) -> float:
        """How long the true robot may still move after its first zero command (s): 0.3 s of
        delivery and a tick, plus braking from ``speed_mps`` on a base with inertia."""
        plant = stack.scn.plant
        if not isinstance(plant, FirstOrderLagSpec):
            return 0.3
        brake = speed_mps / plant.accel_max_mps2 if plant.accel_max_mps2 else 0.0
        return 0.3 + brake + 5.0 * plant.tau_s

    @staticmethod
    def assert_safe(rec: dict[str, Any]) -> None:
        """The world's record shows no true-state violation (h = d(x) − γ, zones included)."""
        assert rec["true_h_m"], "the world recorded no samples"
        assert rec["violated"] is False
        assert rec["outcome"] != "violated"
        assert min(rec["true_h_m"]) >= 0.0

    @staticmethod
    def filtering(s: FilterStatus) -> bool:
        return s.mode is FilterMode.FILTERING


class CertifiedNet(Net):
    """The same helpers on the certified-filter scenarios (the base has inertia)."""

    corridor = SCENARIO_DIR / "net_corridor_certified.yaml"
    zone_on_route = SCENARIO_DIR / "net_zone_on_route_certified.yaml"


@pytest.fixture(params=FILTERS)
def net(request: pytest.FixtureRequest) -> type[Net]:
    """The helpers (a class: ``net.moved_m(stack)``), once per filter the stack runs: every
    fault test runs with the paper's filter and with the certified one on a lagging base."""
    return CertifiedNet if request.param == "certified" else Net
