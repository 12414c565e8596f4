"""The obstacle sources' constraint keeps the true footprint clear (docs/robust_constraint.md
§ 11), and the rules around it: the source timeout, contact, footprint against radius.

The numerical check: random unmapped obstacles, the robot's true pose anywhere in its
error bounds (the estimate ε away, its yaw ε_θ away), the reading taken ``age`` ago from
the true pose of then (the robot has moved ≤ V·age and turned ≤ ω·age since), every
reading off by up to its noise. The filter's command, held for the period, must keep the
true barrier ``h(t) = d_K(true readings in the true body frame) − γ`` from decreasing
faster than the CBF allows (``h(t) ≥ e^{−at}·h(0)``, so never below 0 from h(0) ≥ 0):
checked on the whole held path whenever the step has no slack. Each check is also run on
a filter that is told the readings are fresh (age 0) and the base does not turn: it must
fail, so the test can.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from robot.safety_filter import warmup
from robot.safety_filter.build import build_filter
from robot.safety_filter.config import FilterConfig
from robot.safety_filter.local_field import LocalField
from robot.safety_filter.node import announced_footprint
from robot.safety_filter.rcbf import SolveStatus
from robot.safety_filter.sources import SourceInputs
from safenav.field import DistanceField
from safenav.footprint import footprint_of, hull_distance, parse_footprint
from safenav.messages import Announcement, LaserScanMsg, PolygonFootprint, decode, encode
from safenav.plantspec import SINGLE_INTEGRATOR
from safenav.sources import Reading

TB4 = [[0.165, 0.15], [0.165, -0.15], [-0.165, -0.15], [-0.165, 0.15]]
HEX = [[0.3, 0.0], [0.12, 0.22], [-0.2, 0.18], [-0.25, -0.05], [-0.1, -0.24], [0.15, -0.2]]
V = 0.5
SCAN = {"name": "scan", "kind": "laser_scan", "noise_m": 0.02, "timeout_s": 0.4}


@pytest.fixture(scope="module", autouse=True)
def _compiled() -> None:
    warmup.warm_up()


def _obstacles(rng: np.random.Generator) -> np.ndarray[Any, Any]:
    """Points on the boundaries of 2–4 random polygons within 1.5 m of the origin (map
    frame), 1 cm apart: the true obstacle points."""
    pts = []
    for _ in range(int(rng.integers(2, 5))):
        c = rng.uniform(-1.2, 1.2, 2)
        k = int(rng.integers(3, 7))
        ang = np.sort(rng.uniform(0, 2 * math.pi, k))
        r = rng.uniform(0.05, 0.4, k)
        poly = Polygon(np.stack((c[0] + r * np.cos(ang), c[1] + r * np.sin(ang)), axis=1))
        poly = poly.convex_hull
        ring = np.asarray(poly.exterior.coords)
        for a, b in itertools.pairwise(ring):
            n = max(2, int(np.hypot(*(b - a)) / 0.01))
            t = np.linspace(0.0, 1.0, n, endpoint=False)
            pts.append(a + t[:, None] * (b - a))
    return np.concatenate(pts)


def _rot(yaw: float) -> np.ndarray[Any, Any]:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _true_h(fp: Any, q: np.ndarray[Any, Any], xy: np.ndarray[Any, Any], yaw: float,
            gamma: float) -> float:  # fmt: skip
    """The true barrier: the footprint's distance to the true obstacle points, minus γ."""
    body = (q - xy) @ _rot(yaw)  # R(−ψ)(q − x), row vectors
    return float(np.min(hull_distance(fp.hull, body[:, 0], body[:, 1])) - fp.radius_m - gamma)


def _case(
    rng: np.random.Generator, cfg: FilterConfig, *, lie_about_age: bool
) -> tuple[str, float, float] | None:
    """One random state: (status, the worst h(t) − e^{−at}h(0) on the held path, h(0)), or
    None when the true footprint already overlaps the true obstacles."""
    fp = cfg.footprint_shape
    q = _obstacles(rng)
    for _ in range(50):  # a true pose near the obstacles, clear of them
        x = rng.uniform(-1.0, 1.0, 2)
        yaw = float(rng.uniform(-math.pi, math.pi))
        h0 = _true_h(fp, q, x, yaw, cfg.gamma_m)
        if 0.0 <= h0 <= 0.5:
            break
    else:
        return None
    age = float(rng.uniform(0.0, SCAN["timeout_s"]))
    # the reading: from the true pose of ``age`` ago — mostly from farther away, the robot
    # having come nearer since (the worst case) — off by up to its noise
    nearest = q[int(np.argmin(np.hypot(*(q - x).T)))]
    away = (x - nearest) / max(1e-9, float(np.linalg.norm(x - nearest)))
    worst = rng.random() < 0.7  # at the edge of every bound: the robot came V·age nearer
    step = away if worst else rng.normal(size=2)
    x_s = x + step / np.linalg.norm(step) * (1.0 if worst else rng.uniform(0.0, 1.0)) * V * age
    yaw_s = yaw - float(rng.uniform(-1.0, 1.0)) * cfg.yaw_rate_max_rps * age
    seen = (q - x_s) @ _rot(yaw_s)
    if worst:  # every reading σ farther than the truth
        noise = seen / np.hypot(seen[:, 0], seen[:, 1])[:, None] * SCAN["noise_m"]
    else:
        noise = rng.normal(size=seen.shape)
        size = rng.uniform(0.0, SCAN["noise_m"], len(seen))
        noise *= (size / np.linalg.norm(noise, axis=1))[:, None]
    seen += noise
    seen = seen[np.hypot(seen[:, 0], seen[:, 1]) < 4.0]
    reach = cfg.source_reach_m(_SI, noise_m=SCAN["noise_m"], timeout_s=SCAN["timeout_s"])
    lf = LocalField.build(
        "scan", Reading(seen, SCAN["noise_m"], 0.0), fp, sectors=cfg.obstacle_sectors,
        reach_m=reach,
    )  # fmt: skip
    # the mutant: told the reading is fresh and the base does not turn
    core = build_filter(cfg.replace(yaw_rate_max_rps=0.0) if lie_about_age else cfg)
    core.set_local_field(lf)
    # the estimate: ε and ε_θ from the truth
    e = rng.normal(size=2)
    xh = x + e / np.linalg.norm(e) * rng.uniform(0.0, cfg.epsilon_m)
    yh = yaw + float(rng.uniform(-1.0, 1.0)) * cfg.yaw_epsilon_rad
    ang = math.atan2(*(nearest - x)[::-1]) + float(rng.normal(0.0, 0.6))
    u_ref = V * float(rng.uniform(0.3, 1.0)) * np.array([math.cos(ang), math.sin(ang)])
    res = core.step(
        float(xh[0]), float(xh[1]), (float(u_ref[0]), float(u_ref[1])), yaw_rad=yh,
        source_ages_s=(0.0 if lie_about_age else age,),
    )  # fmt: skip
    if res.contact:
        return "contact", 0.0, h0
    # the true motion over the held period: u held, the base turning at ≤ ω
    hold = cfg.horizon_s if cfg.sampled_data else 1e-3
    w = float(rng.uniform(-1.0, 1.0)) * cfg.yaw_rate_max_rps
    worst = math.inf
    for t in np.linspace(0.0, hold, 25)[1:]:
        ht = _true_h(fp, q, x + res.u * t, yaw + w * t, cfg.gamma_m)
        worst = min(worst, ht - math.exp(-cfg.alpha_per_s * t) * h0)
    return res.status.name, worst, h0


_SI = SINGLE_INTEGRATOR

CASES = {
    "point": {},
    "circle": {"footprint": 0.2},
    "tb4": {"footprint": TB4},
    "hexagon turning": {"footprint": HEX, "yaw_rate_max_rps": 0.3},
    "tb4 ball": {"footprint": TB4, "constraint": "ball", "beta": 0.0},
}


@pytest.mark.parametrize("name", list(CASES))
def test_the_sources_constraint_keeps_the_true_footprint_clear_over_the_held_period(
    name: str,
) -> None:
    base = {"v_max_mps": V, "alpha_per_s": 1.5, "epsilon_m": 0.2, "gamma_m": 0.05,
            "rate_hz": 10.0, "sources": [SCAN], "sampled_data": True, **CASES[name]}  # fmt: skip
    cfg = FilterConfig(**base)
    rng = np.random.default_rng(sum(map(ord, name)))
    checked = bound = 0
    worst = math.inf
    statuses: dict[str, int] = {}
    for _ in range(300):
        out = _case(rng, cfg, lie_about_age=False)
        if out is None:
            continue
        status, margin, _h0 = out
        statuses[status] = statuses.get(status, 0) + 1
        if status in ("OK", "ACTIVE"):
            checked += 1
            bound += status == "ACTIVE"
            worst = min(worst, margin)
    print(f"\n{name}: {statuses}, worst h(t) − e^(−at)h(0) = {worst:.2e} m")
    assert checked > 100, statuses
    assert bound > 30, statuses
    assert worst >= -1e-9
    if cfg.yaw_rate_max_rps > 0.0:
        return  # turning, the other margins hide the lie in random states
    # the same states with the readings' age hidden from the filter: the margin breaks
    rng = np.random.default_rng(sum(map(ord, name)))
    broken = 0
    for _ in range(300):
        out = _case(rng, cfg, lie_about_age=True)
        if out is not None and out[0] in ("OK", "ACTIVE"):
            broken += out[1] < -1e-9
    print(f"{name}: the mutant broke {broken}")
    assert broken > 0


def test_a_radius_is_the_papers_disc_grown_by_it_and_a_polygon_is_narrower_than_its_disc() -> None:
    """γ = 0.29 on the point robot, a circle of 0.2 m with γ = 0.09 and the TB4 polygon with
    γ = 0.09: at a wall 0.45 m to the side the first two are the same filter; the polygon,
    0.15 m half-wide, keeps more speed towards the wall than its 0.223 m circumscribed disc."""
    field = DistanceField.from_polygons(
        [box(-5.0, 0.45, 5.0, 1.0)], bounds=(-6.0, -2.0, 6.0, 2.0), resolution=0.02
    )
    u_ref = (0.0, 0.4)
    point = build_filter(FilterConfig(gamma_m=0.29, epsilon_m=0.05), field=field)
    circle = build_filter(FilterConfig(gamma_m=0.09, epsilon_m=0.05, footprint=0.2), field=field)
    a = point.step(0.0, 0.0, u_ref)
    b = circle.step(0.0, 0.0, u_ref)
    assert a.u.tolist() == pytest.approx(b.u.tolist(), abs=1e-12)
    assert a.h == pytest.approx(b.h, abs=1e-12)
    poly = build_filter(FilterConfig(gamma_m=0.09, epsilon_m=0.05, footprint=TB4), field=field)
    disc = build_filter(
        FilterConfig(gamma_m=0.09, epsilon_m=0.05, footprint=footprint_of(
            parse_footprint(TB4)).r_max_m),
        field=field,
    )  # fmt: skip
    c = poly.step(0.0, 0.0, u_ref, yaw_rad=0.0)
    d = disc.step(0.0, 0.0, u_ref, yaw_rad=0.0)
    assert c.u[1] > d.u[1] > 0.0
    assert c.h == pytest.approx(0.45 - 0.15 - 0.09 - 0.025, abs=0.021)  # half a sample gap
    # turned by 90°, the polygon is 0.165 m half-wide towards the wall: a little slower
    e = poly.step(0.0, 0.0, u_ref, yaw_rad=math.pi / 2)
    assert d.u[1] < e.u[1] < c.u[1]


def _scan_msg(ranges: list[float], stamp: float, seq: int) -> LaserScanMsg:
    n = len(ranges)
    return LaserScanMsg(
        source="scan", angle_min_rad=-math.pi, angle_increment_rad=2 * math.pi / n,
        range_max_m=8.0, ranges=np.asarray(ranges, dtype="<f4").tobytes(), stamp_s=stamp,
        seq=seq,
    )  # fmt: skip


def test_a_source_older_than_its_timeout_and_one_never_heard_are_stale() -> None:
    cfg = FilterConfig(v_max_mps=V, sources=[SCAN])
    src = SourceInputs(cfg)
    assert src.stale(0.0) == "scan"  # nothing yet: stop
    src.offer(_scan_msg([3.0] * 360, 1.0, 1), rx_s=1.0)
    assert src.stale(1.0 + SCAN["timeout_s"]) is None
    assert src.stale(1.0 + SCAN["timeout_s"] + 1e-6) == "scan"
    assert src.offer(_scan_msg([3.0] * 360, 0.5, 1), rx_s=2.0) is None  # an older one: ignored
    assert src.ages(1.25) == (0.25,)


def test_a_reading_inside_the_footprint_is_contact_and_stops() -> None:
    cfg = FilterConfig(v_max_mps=V, sources=[SCAN], footprint=TB4, gamma_m=0.02)
    src = SourceInputs(cfg)
    core = build_filter(cfg)
    ranges = [4.0] * 360
    ranges[180] = 0.1  # straight ahead, 10 cm: inside the 16.5 cm nose
    lf = src.offer(_scan_msg(ranges, 0.0, 1), rx_s=0.0)
    assert lf is not None
    assert lf.contact
    assert src.in_contact() == ["scan"]
    core.set_local_field(lf)
    res = core.step(0.0, 0.0, (-0.3, 0.0), source_ages_s=(0.05,))  # even backing away
    assert res.contact
    assert res.u.tolist() == [0.0, 0.0]
    ranges[180] = 0.25  # 8.5 cm clear: not contact, and it may still back away
    lf = src.offer(_scan_msg(ranges, 0.1, 2), rx_s=0.1)
    assert lf is not None
    assert not lf.contact
    core.set_local_field(lf)
    res = core.step(0.0, 0.0, (-0.3, 0.0), source_ages_s=(0.05,))
    assert not res.contact
    assert res.u[0] <= -0.3  # as asked, or faster: it is near
    toward = core.step(0.0, 0.0, (0.3, 0.0), source_ages_s=(0.05,))
    assert toward.u[0] < 0.3 * 0.5  # the constraint brakes it


def test_a_source_without_its_local_field_is_never_ignored() -> None:
    cfg = FilterConfig(v_max_mps=V, sources=[SCAN])
    core = build_filter(cfg)
    assert core.step(0.0, 0.0, (0.3, 0.0), source_ages_s=(0.05,)).status is (
        SolveStatus.INVALID_INPUT
    )
    assert core.step(0.0, 0.0, (0.3, 0.0)).status is SolveStatus.INVALID_INPUT  # no age


def test_readings_beyond_the_reach_are_left_out_and_change_nothing() -> None:
    cfg = FilterConfig(v_max_mps=V, sources=[SCAN], footprint=TB4, constraint="ball", beta=0.0)
    reach = cfg.source_reach_m(_SI, noise_m=0.02, timeout_s=0.4)
    fp = cfg.footprint_shape
    rng = np.random.default_rng(4)
    near = rng.uniform(-1.0, 1.0, (200, 2)) + np.array([1.2, 0.0])
    far = rng.uniform(-1.0, 1.0, (200, 2)) * 0.3 + np.array([reach + 0.6, 0.0])
    both = LocalField.build("scan", Reading(np.concatenate((near, far)), 0.02, 0.0), fp,
                            sectors=64, reach_m=reach)  # fmt: skip
    alone = LocalField.build("scan", Reading(near, 0.02, 0.0), fp, sectors=64, reach_m=math.inf)
    assert both.readings < len(near) + len(far)  # some far readings left out
    core_a, core_b = build_filter(cfg), build_filter(cfg)
    core_a.set_local_field(both)
    core_b.set_local_field(alone)
    for ang in np.linspace(0.0, 2 * math.pi, 24, endpoint=False):
        u = (0.5 * math.cos(ang), 0.5 * math.sin(ang))
        a = core_a.step(0.0, 0.0, u, source_ages_s=(0.3,))
        b = core_b.step(0.0, 0.0, u, source_ages_s=(0.3,))
        assert a.u.tolist() == b.u.tolist()


def test_a_polygon_robot_announces_the_disc_that_holds_it_at_every_yaw() -> None:
    """Against the other robots a polygon counts as its circumscribed disc grown by γ
    (docs/robust_constraint.md § 11.6): what it announces, what its own rows use."""
    cfg = FilterConfig(footprint=TB4, gamma_m=0.05)
    r = math.hypot(0.165, 0.15) + 0.05
    assert cfg.radius == pytest.approx(r)
    fp = announced_footprint(cfg)
    assert isinstance(fp, PolygonFootprint)
    assert fp.bounding_radius_m() == pytest.approx(r)
    ann = Announcement(x_m=1.0, y_m=2.0, epsilon_m=0.1, v_max_mps=0.5, footprint=fp)
    assert decode(encode(ann), Announcement).footprint == fp  # the kind travels
    for yaw in np.linspace(-math.pi, math.pi, 37):
        c, s = math.cos(yaw), math.sin(yaw)
        turned = Polygon([(c * x - s * y, s * x + c * y) for x, y in fp.points])
        grown = np.asarray(turned.buffer(fp.padding_m).exterior.coords)
        assert float(np.max(np.hypot(grown[:, 0], grown[:, 1]))) <= r + 1e-9
    assert FilterConfig(footprint=0.2, gamma_m=0.05).radius == pytest.approx(0.25)
    with pytest.raises(ValueError, match="circumscribed"):
        FilterConfig(footprint=TB4, radius_m=0.15)  # its disc would not hold the polygon
