"""The filter's reach (docs/robust_constraint.md §9): a field exact only within it changes
no command, and a field built for less is refused.

On a sparse map (zones are then the nearest obstacle over large regions, as in an empty
hall) the same sequences of steps run on the whole rebuild (every zone's field on the
whole grid) and on the base with zone parts built for the filter's reach: the command,
the status, the slack, the multiplier and the certificate must be the same at every
step, for every option, with estimates near and far from every obstacle.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from robot.safety_filter.build import build_filter
from robot.safety_filter.config import FilterConfig
from robot.safety_filter.core import SafetyFilterCore
from safenav.errors import FieldReachError
from safenav.field import DistanceField
from safenav.plantspec import SINGLE_INTEGRATOR, FirstOrderLagSpec

pytestmark = pytest.mark.slow

V_MAX = 0.6
AGE_S = 0.2
#: The oldest measured velocity a step is given (s; odometry at 50 Hz): the switch margin's
#: age (§ 5c).
VEL_AGE_S = 0.02
LAG = FirstOrderLagSpec(model="first_order_lag", tau_s=0.6, accel_max_mps2=0.3)
CONFIGS: dict[str, tuple[dict[str, Any], Any]] = {
    "paper": ({}, SINGLE_INTEGRATOR),
    "ball": ({"constraint": "ball", "beta": 0.0}, SINGLE_INTEGRATOR),
    "ball+braking": (
        {"constraint": "ball", "beta": 0.0, "latency_aware": True, "braking": True, "rate_hz": 10},
        LAG,
    ),
    "local_beta": ({"constraint": "local_beta"}, SINGLE_INTEGRATOR),
    "sampled_data": ({"sampled_data": True, "rate_hz": 10, "alpha_per_s": 2.0}, LAG),
    "ball+latency+sampled": (
        {"constraint": "ball", "latency_aware": True, "sampled_data": True, "rate_hz": 10},
        LAG,
    ),
    "local_beta+all": (
        {"constraint": "local_beta", "latency_aware": True, "sampled_data": True, "braking": True},
        SINGLE_INTEGRATOR,
    ),
}


def _config(name: str) -> tuple[FilterConfig, Any]:
    changes, plant = CONFIGS[name]
    return FilterConfig(v_max_mps=V_MAX, **changes), plant


@pytest.fixture(scope="module")
def site() -> tuple[DistanceField, list[tuple[str, Polygon]]]:
    """A sparse 30 m × 24 m site: an occupancy map with a few blocks, a polygon pillar,
    and five zones (one across the map's edge) far from them."""
    r = 0.05
    grid = np.zeros((480, 600), dtype=bool)
    grid[:2, :] = grid[-2:, :] = grid[:, :2] = grid[:, -2:] = True
    grid[40:60, 400:430] = True
    grid[300:380, 60:75] = True
    occ = DistanceField.from_occupancy(grid, resolution=r, origin=(0.0, 0.0))
    pillar = DistanceField.from_polygons(
        [Polygon([(20.0, 16.0), (20.6, 16.3), (20.2, 17.1)])],
        bounds=(0.0, 0.0, 30.0, 24.0),
        resolution=r,
    )
    zones = [
        ("spill", box(8.0, 8.0, 9.5, 8.8)),
        ("pallet", box(14.0, 18.0, 14.6, 18.9)),
        ("wet", Polygon([(23.0, 6.0), (24.5, 6.4), (23.8, 8.0), (23.4, 6.9)])),
        ("cart", box(12.0, 12.0, 12.3, 12.3)),
        ("edge", box(29.6, 12.0, 30.6, 13.0)),
    ]
    return occ.union(pillar), zones


ZONE_CENTRES = ((8.7, 8.4), (14.3, 18.4), (23.7, 7.0), (12.1, 12.1), (29.8, 12.5))


def _fields(
    base: DistanceField, zones: list[tuple[str, Polygon]], reach_m: float
) -> tuple[DistanceField, DistanceField]:
    """(the whole rebuild, the base with the zones' parts built for ``reach_m``)."""
    whole = [base.zone_part(k, z, everywhere=True) for k, z in zones]
    near = [base.zone_part(k, z, reach_m=reach_m) for k, z in zones]
    return (
        base.with_zone_parts([p for p in whole if p is not None]),
        base.with_zone_parts([p for p in near if p is not None]),
    )


def _differing(a: DistanceField, b: DistanceField) -> np.ndarray:
    """The points of a 10 cm grid where the two fields answer differently (k × 2)."""
    x0, y0, x1, y1 = a.bounds
    xx, yy = np.meshgrid(np.arange(x0 + 0.05, x1, 0.1), np.arange(y0 + 0.05, y1, 0.1))
    xs, ys = xx.ravel(), yy.ravel()
    mask = a.query_many(xs, ys)[0] != b.query_many(xs, ys)[0]
    return np.column_stack((xs[mask], ys[mask]))


def _run(
    cores: tuple[SafetyFilterCore, SafetyFilterCore],
    seed: int,
    n_steps: int,
) -> tuple[int, int, list[str]]:
    """Sequences of steps on both cores (each robot moved by the first core's command): a
    third start where the two fields differ (beyond the reach of the bounded parts), a
    third near a zone (within 5 m), a third anywhere: (steps, steps where the two fields
    differ at x̂, differences of the command)."""
    rng = np.random.default_rng(seed)
    a, b = cores
    assert a.field is not None
    assert b.field is not None
    beyond = _differing(a.field, b.field)
    x0, y0, x1, y1 = a.field.bounds
    dt = 1.0 / a.config.rate_hz
    steps = differ = 0
    diffs: list[str] = []
    while steps < n_steps:
        cx, cy = ZONE_CENTRES[int(rng.integers(len(ZONE_CENTRES)))]
        near = rng.uniform((cx - 5.0, cy - 5.0), (cx + 5.0, cy + 5.0))
        anywhere = rng.uniform((x0 + 0.1, y0 + 0.1), (x1 - 0.1, y1 - 0.1))
        pick = rng.random()
        if pick < 1 / 3 and len(beyond):
            start = beyond[int(rng.integers(len(beyond)))]
        else:
            start = near if pick < 2 / 3 else anywhere
        p = np.clip(start, (x0 + 0.1, y0 + 0.1), (x1 - 0.1, y1 - 0.1))
        x, y = float(p[0]), float(p[1])
        v = rng.normal(size=2) * 0.2
        v *= min(1.0, V_MAX / max(1e-9, float(np.hypot(*v))))
        th = float(rng.uniform(0.0, 2.0 * math.pi))
        speed = float(rng.uniform(0.0, 1.5 * V_MAX))
        for c in (a, b):
            c.brake_certified = False
        for _ in range(int(rng.integers(1, 25))):
            th += float(rng.normal(0.0, 0.4))
            u_ref = (speed * math.cos(th), speed * math.sin(th))
            age = float(rng.uniform(0.0, AGE_S))
            v_now = (float(v[0]), float(v[1]))
            v_age = float(rng.uniform(0.0, VEL_AGE_S))  # as old as the reach allows
            ra = a.step(x, y, u_ref, pose_age_s=age, v_now=v_now, v_now_age_s=v_age)
            rb = b.step(x, y, u_ref, pose_age_s=age, v_now=v_now, v_now_age_s=v_age)
            steps += 1
            differ += a.field.query(x, y) != b.field.query(x, y)
            same = (
                ra.u.tolist() == rb.u.tolist()
                and (ra.status, ra.slack, ra.multiplier, ra.certified)
                == (rb.status, rb.slack, rb.multiplier, rb.certified)
                and a.brake_certified == b.brake_certified
            )
            if not same:
                diffs.append(f"x̂=({x!r}, {y!r}) u_ref={u_ref} age={age} v_now={v_now}: {ra} / {rb}")
                b.brake_certified = a.brake_certified
            v = v + (ra.u - v) * (1.0 - math.exp(-dt / 0.6))
            x = min(max(x + float(ra.u[0]) * dt, x0 + 0.1), x1 - 0.1)
            y = min(max(y + float(ra.u[1]) * dt, y0 + 0.1), y1 - 0.1)
    return steps, differ, diffs


@pytest.mark.parametrize("name", list(CONFIGS))
def test_a_field_exact_within_the_filters_reach_changes_no_command(
    name: str, site: tuple[DistanceField, list[tuple[str, Polygon]]]
) -> None:
    base, zones = site
    cfg, plant = _config(name)
    reach = cfg.reach_m(
        plant,
        max_pose_age_s=AGE_S,
        field_margin_m=base.margin,
        lipschitz_defect_m=base.lipschitz_defect_m,
        max_velocity_age_s=VEL_AGE_S,
    )
    assert math.isfinite(reach)
    whole, near = _fields(base, zones, reach)
    assert near.reach_m == reach
    cores = (
        build_filter(cfg, plant, whole, max_pose_age_s=AGE_S, max_velocity_age_s=VEL_AGE_S),
        build_filter(cfg, plant, near, max_pose_age_s=AGE_S, max_velocity_age_s=VEL_AGE_S),
    )
    steps, differ, diffs = _run(cores, seed=sum(map(ord, name)), n_steps=800)
    print(f"\n{name}: reach {reach:.3f} m, {steps} steps, the fields differ at x̂ in {differ}")
    assert differ > 20  # the bounded parts do answer differently beyond the reach
    assert not diffs, "\n".join(diffs[:5])


def test_parts_built_for_less_than_the_reach_do_change_commands(
    site: tuple[DistanceField, list[tuple[str, Polygon]]],
) -> None:
    """The comparison above can fail: with parts built for a third of the paper filter's
    reach, some commands differ (the field is set past the refusal, as no node would)."""
    base, zones = site
    cfg, plant = _config("paper")
    reach = cfg.reach_m(
        plant, max_pose_age_s=AGE_S, field_margin_m=base.margin, lipschitz_defect_m=base.margin
    )
    whole, short = _fields(base, zones, reach / 3.0)
    a = build_filter(cfg, plant, whole)
    b = build_filter(cfg, plant, whole)
    b.field = short
    _, _, diffs = _run((a, b), seed=1, n_steps=800)
    assert diffs


def test_a_field_built_for_a_smaller_reach_is_refused_and_the_old_one_kept(
    site: tuple[DistanceField, list[tuple[str, Polygon]]],
) -> None:
    base, zones = site
    cfg, plant = _config("ball+braking")
    core = build_filter(cfg, plant, base, max_pose_age_s=AGE_S)
    own = core.reach_m(base)
    _, short = _fields(base, zones, 0.9 * own)
    with pytest.raises(FieldReachError, match="reach"):
        core.set_field(short)
    assert core.field is base
    _, enough = _fields(base, zones, own)
    core.set_field(enough)
    assert core.field is enough
    # a field without bounded parts is exact everywhere: always accepted
    unbounded = build_filter(FilterConfig(), field=base)  # no V: an unbounded reach
    assert math.isinf(unbounded.reach_m(base))
    unbounded.set_field(_fields(base, zones, math.inf)[1])
    with pytest.raises(FieldReachError):
        unbounded.set_field(enough)


def test_the_reach_grows_with_what_the_filter_reads() -> None:
    kw = {"field_margin_m": 0.027, "lipschitz_defect_m": 0.05}
    paper = FilterConfig(v_max_mps=V_MAX)
    r0 = paper.reach_m(SINGLE_INTEGRATOR, max_pose_age_s=0.5, **kw)
    # the paper's: m_f + γ + ε + (1 + β)V/a, plus the field's Lipschitz defect (and 1 µm)
    assert r0 == pytest.approx(0.027 + 0.29 + 0.25 + 1.95 * V_MAX + 0.05, abs=2e-6)
    assert math.isinf(FilterConfig().reach_m(SINGLE_INTEGRATOR, max_pose_age_s=0.5, **kw))
    osqp = paper.replace(backend="osqp")
    assert math.isinf(osqp.reach_m(SINGLE_INTEGRATOR, max_pose_age_s=0.5, **kw))
    late = paper.replace(latency_aware=True)
    assert late.reach_m(SINGLE_INTEGRATOR, max_pose_age_s=0.5, **kw) == pytest.approx(
        r0 + V_MAX * 0.5
    )
    assert math.isinf(late.reach_m(SINGLE_INTEGRATOR, max_pose_age_s=math.inf, **kw))
    ball = paper.replace(constraint="ball").reach_m(SINGLE_INTEGRATOR, max_pose_age_s=0.5, **kw)
    braking = paper.replace(braking=True, rate_hz=10.0).reach_m(LAG, max_pose_age_s=0.5, **kw)
    assert ball > r0
    assert braking > r0 + 0.47  # the base's stopping distance from 0.6 m/s
