"""Robots that see each other, side by side with ORCA (issue 20).

Cases: the antipodal circle (N = 4, 8, 16 robots on a circle of radius 3 m, each to the
point opposite, an open 10 m hall), the corridor swap (``fleet_swap``: two robots swap the
ends of a 12 m × 4 m corridor), and ``fleet_warehouse`` with N = 10 robots on crossing
goals (the starts placed from the seed, each robot sent to another one's start).

Compared, in the same process and the same loop (:func:`sim.run.run_fleet`: the same
starts, goals, path-following references, speeds, time step, localization error and
bodies): safenav's filter with the robots seeing each other at ε = 0 (no localization
error) and at ε = 0.15 m (a random walk bounded by ε, the filter's ε the same), against
ORCA (``pyrvo``, RVO2's ORCA) fed the same estimates and references every filter period,
with the robots' radius, their speed bound and the map's obstacles. Measured on the true
positions: collisions (pairs closer than their radii), the least separation, the
makespan (the last robot at its goal), deadlocks (sim.fleet_outcomes). And the step's
cost with k neighbours (``SafetyFilterCore.step`` with k neighbour rows, the paper's
filter, random states with the neighbours 0.3–2.5 m away, median over passes per state)
beside ORCA's ``do_step`` for the same k + 1 agents divided by k + 1 (its cost per
agent).

Goals: 0 collisions where the assumptions hold, 0 deadlocks on these cases, makespan ≤
1.3 × ORCA's at ε = 0, the step with 20 neighbours at p99 ≤ 100 µs.

Usage: ``python -m benchmarks.bench_fleet_interaction --out F.json [--quick]``
(``--quick``: the circles of 4 and 8 and the swap only, fewer step states). Writes the
JSON atomically after every case (a second run with the same settings skips the cases
already there) and a figure ``<out stem>.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from shapely.geometry import Polygon

from robot.safety_filter import warmup
from robot.safety_filter.build import build_filter
from robot.safety_filter.config import FilterConfig
from robot.safety_filter.neighbours import NEIGHBOUR_COLUMNS
from safenav.field import DistanceField
from safenav.io import atomic_write_json
from sim.fleet import place_robots
from sim.run import FleetResult, Prepared, prepare, run_fleet
from sim.scenario import RobotSpec, Scenario, builtin_scenario, scenario_from_dict

FloatArray = npt.NDArray[np.float64]

#: The goals (issue 20).
MAKESPAN_RATIO = 1.3
STEP_P99_US = 100.0
STEP_K = (0, 5, 10, 20)
EPSILONS = (0.0, 0.15)
#: The robots of every case: radius, speed bound, filter period (and ORCA's step).
RADIUS_M = 0.2
V_MAX = 0.5
PERIOD_S = 0.1


def _with_fleet_filter(data: dict[str, Any], eps: float) -> dict[str, Any]:
    """A scenario mapping with the benchmark's robots: ε, radius, V, 10 Hz, a random walk."""
    data = dict(data)
    data["filter"] = {
        **(data.get("filter") or {}),
        "rate_hz": 1.0 / PERIOD_S,
        "epsilon_m": eps,
        "beta": 0.0 if eps == 0.0 else 0.95,
        "gamma_m": RADIUS_M,
        "radius_m": RADIUS_M,
        "alpha_per_s": 1.0,
        "v_max_mps": V_MAX,
    }
    data["follower"] = {
        **(data.get("follower") or {}),
        "rate_hz": 10,
        "speed_mps": V_MAX,
        "goal_tolerance_m": 0.15,
    }
    data["localization"] = (
        {"model": "random_walk", "epsilon_m": eps, "sigma_m_per_sqrt_s": 0.05}
        if eps > 0.0
        else {"model": "none"}
    )
    data["run"] = {**(data.get("run") or {}), "rate_hz": 20, "max_time_s": 120}
    data["stack"] = {**(data.get("stack") or {}), "planner_inflation_m": RADIUS_M + 0.1}
    return data


def circle_case(n: int, eps: float) -> tuple[Scenario, list[RobotSpec]]:
    """n robots on a circle of radius 3 m to the antipodes, an open 10 m hall."""
    data = {
        "name": f"circle{n}",
        "map": {"bounds": [-5.0, -5.0, 5.0, 5.0], "resolution_m": 0.1, "walls": False},
        "start": [0.0, 0.0],
        "goal": [1.0, 1.0],
        "run": {"seed": 1},
    }
    robots = []
    for i in range(n):
        a = 2.0 * math.pi * i / n
        s = (3.0 * math.cos(a), 3.0 * math.sin(a))
        robots.append(RobotSpec(name=f"r{i + 1}", start=s, goal=(-s[0], -s[1])))
    return scenario_from_dict(_with_fleet_filter(data, eps), source="circle.yaml"), robots


def shipped_case(name: str, eps: float, n: int | None = None) -> tuple[Scenario, list[RobotSpec]]:
    """A shipped scenario with the benchmark's robots; ``n`` placed on crossing goals (each
    to another one's start, half way round the list)."""
    import yaml

    path = builtin_scenario(name)
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    data.pop("zones", None)  # the robots' interaction only
    scn = scenario_from_dict(_with_fleet_filter(data, eps), source=path)
    if n is None:
        return scn, list(scn.robots)
    placed = place_robots(prepare(scn), n, scn.run.seed)
    robots = [
        RobotSpec(name=r.name, start=r.start, goal=placed[(i + n // 2) % n].start)
        for i, r in enumerate(placed)
    ]
    return scn, robots


CASES: dict[str, Any] = {
    "circle N=4": lambda eps: circle_case(4, eps),
    "circle N=8": lambda eps: circle_case(8, eps),
    "circle N=16": lambda eps: circle_case(16, eps),
    "corridor swap": lambda eps: shipped_case("fleet_swap", eps),
    "warehouse N=10": lambda eps: shipped_case("fleet_warehouse", eps, 10),
}
QUICK = ("circle N=4", "circle N=8", "corridor swap")


# --- ORCA ----------------------------------------------------------------------------------


def _obstacles(prep: Prepared) -> list[list[tuple[float, float]]]:
    """The map's obstacles as RVO2 polygons (counter-clockwise vertices)."""
    geom = prep.world.obstacles
    polys = [geom] if isinstance(geom, Polygon) else list(getattr(geom, "geoms", []))
    out = []
    for p in polys:
        if not isinstance(p, Polygon) or p.area <= 0.0:
            continue
        ring = p.exterior
        pts = list(ring.coords)[:-1]
        if not ring.is_ccw:
            pts = pts[::-1]
        out.append([(float(x), float(y)) for x, y in pts])
        for hole in p.interiors:  # a room's inside: its walls seen from within
            hp = list(hole.coords)[:-1]
            if hole.is_ccw:
                hp = hp[::-1]
            out.append([(float(x), float(y)) for x, y in hp])
    return out


class Orca:
    """RVO2's ORCA (pyrvo) as a :class:`sim.run.FleetController`: every period each agent is
    put where its robot believes it is, with its velocity, and asked for the velocity
    nearest its reference; the robots' radius and speed bound, the map's polygons."""

    def __init__(self, prep: Prepared, n: int, radius: float, v_max: float) -> None:
        import pyrvo

        self.sim = pyrvo.RVOSimulator(PERIOD_S, 5.0, 20, 2.0, 1.0, radius, v_max)
        for _ in range(n):
            self.sim.add_agent((0.0, 0.0))
        for poly in _obstacles(prep):
            self.sim.add_obstacle(poly)
        self.sim.process_obstacles()

    def commands(
        self, t_s: float, estimates: FloatArray, references: FloatArray, velocities: FloatArray
    ) -> FloatArray:
        del t_s
        for i, (p, r, v) in enumerate(zip(estimates, references, velocities, strict=True)):
            self.sim.set_agent_position(i, (float(p[0]), float(p[1])))
            self.sim.set_agent_velocity(i, (float(v[0]), float(v[1])))
            self.sim.set_agent_pref_velocity(i, (float(r[0]), float(r[1])))
        self.sim.do_step()
        out = np.zeros((len(estimates), 2))
        for i in range(len(estimates)):
            v = self.sim.get_agent_velocity(i)
            out[i] = (v.x, v.y)
        return out


# --- runs -----------------------------------------------------------------------------------


def _record(res: FleetResult, wall_s: float) -> dict[str, Any]:
    s = res.summary()
    return {
        "outcome": s["outcome"],
        "collisions": len(res.collisions),
        "collision_pairs": [c["robots"] for c in s["collisions"]],
        "min_separation_m": s["min_separation_m"],
        "makespan_s": s["makespan_s"],
        "deadlock": res.deadlock is not None,
        "reached": sum(r.outcome == "reached" for r in res.robots.values()),
        "robots": len(res.robots),
        "max_slack": max(float(np.max(r.slack, initial=0.0)) for r in res.robots.values()),
        "wall_s": round(wall_s, 2),
    }


def run_case(name: str, eps: float, method: str) -> tuple[dict[str, Any], FleetResult]:
    scn, robots = CASES[name](eps)
    prep = prepare(scn)
    t = time.perf_counter()
    if method == "safenav":
        res = run_fleet(prep, robots)
    else:
        res = run_fleet(prep, robots, controller=Orca(prep, len(robots), RADIUS_M, V_MAX))
    return _record(res, time.perf_counter() - t), res


# --- the step's cost ------------------------------------------------------------------------


def _states(rng: np.random.Generator, k: int, n: int) -> list[tuple[Any, ...]]:
    out = []
    for _ in range(n):
        x, y = rng.uniform(-3.0, 3.0, 2)
        th = rng.uniform(0.0, 2.0 * math.pi)
        u = (V_MAX * math.cos(th), V_MAX * math.sin(th))
        rows = np.zeros((k, len(NEIGHBOUR_COLUMNS)))
        for j in range(k):
            a = rng.uniform(0.0, 2.0 * math.pi)
            d = rng.uniform(0.3, 2.5) + 2 * RADIUS_M
            rows[j] = (
                x + d * math.cos(a),
                y + d * math.sin(a),
                0.15,
                rng.uniform(0.0, 0.2),
                V_MAX,
                RADIUS_M,
                float(rng.random() < 0.8),
                0.075,
            )
        out.append((float(x), float(y), u, rows))
    return out


def step_cost(k: int, n: int, passes: int) -> dict[str, Any]:
    """Ours: the filter's step with k neighbour rows (µs; the median over passes of each
    state, and every sample); ORCA: ``do_step`` of k + 1 agents at the same places, over
    k + 1."""
    import pyrvo

    field = DistanceField.from_polygons(
        [Polygon([(9, 9), (9.5, 9), (9.5, 9.5)])],
        bounds=(-10.0, -10.0, 10.0, 10.0),
        resolution=0.25,
    )
    cfg = FilterConfig(
        epsilon_m=0.15,
        beta=0.95,
        gamma_m=RADIUS_M,
        radius_m=RADIUS_M,
        v_max_mps=V_MAX,
        rate_hz=10.0,
        neighbours=True,
        max_neighbours=20,
    )
    core = build_filter(cfg, field=field)
    states = _states(np.random.default_rng(k + 1), k, n)
    samples = np.zeros((passes, n))
    for p in range(passes):
        for i, (x, y, u, rows) in enumerate(states):
            t0 = time.perf_counter_ns()
            core.step(x, y, u, 0.05, None, neighbours=rows)
            samples[p, i] = (time.perf_counter_ns() - t0) / 1e3
    med = np.median(samples, axis=0)
    orca = np.zeros(n)
    for i, (x, y, u, rows) in enumerate(states):
        sim = pyrvo.RVOSimulator(PERIOD_S, 5.0, 20, 2.0, 1.0, RADIUS_M, V_MAX)
        sim.add_agent((x, y))
        sim.set_agent_pref_velocity(0, u)
        for r in rows:
            sim.add_agent((float(r[0]), float(r[1])))
        t0 = time.perf_counter_ns()
        sim.do_step()
        orca[i] = (time.perf_counter_ns() - t0) / 1e3 / (k + 1)
    return {
        "k": k,
        "states": n,
        "passes": passes,
        "ours_p50_us": round(float(np.percentile(med, 50)), 2),
        "ours_p99_us": round(float(np.percentile(med, 99)), 2),
        "ours_every_sample_p99_us": round(float(np.percentile(samples, 99)), 2),
        "orca_per_agent_p50_us": round(float(np.percentile(orca, 50)), 2),
        "orca_per_agent_p99_us": round(float(np.percentile(orca, 99)), 2),
    }


# --- report ---------------------------------------------------------------------------------


def _label(method: str, eps: float) -> str:
    return f"{method} ε={eps:g}"


def _table(doc: dict[str, Any]) -> str:
    lines = [
        "| case | method | outcome | collisions | min separation (m) | makespan (s) |"
        " makespan / ORCA ε=0 | deadlock |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for case, rows in doc["cases"].items():
        ref = rows.get(_label("orca", 0.0), {}).get("makespan_s")
        for label, r in rows.items():
            ratio = "—" if not (ref and r["makespan_s"]) else f"{r['makespan_s'] / ref:.2f}"
            ms = "—" if r["makespan_s"] is None else f"{r['makespan_s']:.1f}"
            lines.append(
                f"| {case} | {label} | {r['outcome']} | {r['collisions']} |"
                f" {r['min_separation_m']:.3f} | {ms} | {ratio} |"
                f" {'yes' if r['deadlock'] else 'no'} |"
            )
    lines += [
        "",
        "| k neighbours | ours p50 / p99 (µs, median of passes) | ours p99, every sample |"
        " ORCA per agent p50 / p99 (µs) | ratio p50 |",
        "|---|---|---|---|---|",
    ]
    for s in doc["step"]:
        ratio = s["ours_p50_us"] / max(s["orca_per_agent_p50_us"], 1e-9)
        lines.append(
            f"| {s['k']} | {s['ours_p50_us']:.1f} / {s['ours_p99_us']:.1f} |"
            f" {s['ours_every_sample_p99_us']:.1f} | {s['orca_per_agent_p50_us']:.1f} /"
            f" {s['orca_per_agent_p99_us']:.1f} | {ratio:.1f} |"
        )
    return "\n".join(lines)


def _figure(doc: dict[str, Any], trajs: dict[str, FleetResult], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(doc["cases"])
    labels = [_label(m, e) for m in ("safenav", "orca") for e in EPSILONS]
    colors = dict(zip(labels, ("tab:blue", "tab:cyan", "tab:red", "tab:orange"), strict=True))
    fig = plt.figure(figsize=(15, 9))
    gs = fig.add_gridspec(2, 4)
    x = np.arange(len(cases))
    w = 0.8 / len(labels)
    metrics = (
        ("collisions", "collisions (true positions)"),
        ("min_separation_m", "least separation (m): distance − both radii"),
        ("makespan_s", "makespan (s; none: not every robot reached)"),
    )
    for i, (key, title) in enumerate(metrics):
        ax = fig.add_subplot(gs[0, i])
        for j, lab in enumerate(labels):
            vals = [doc["cases"][c].get(lab, {}).get(key) for c in cases]
            ys = [np.nan if v is None else float(v) for v in vals]
            ax.bar(x + (j - 1.5) * w, ys, w, label=lab, color=colors[lab])
            for xi, (v, r) in enumerate(
                zip(vals, [doc["cases"][c].get(lab, {}) for c in cases], strict=True)
            ):
                if r.get("deadlock"):
                    ax.text(
                        xi + (j - 1.5) * w,
                        0.0,
                        "D",
                        ha="center",
                        va="bottom",
                        fontsize=8,
                        color="k",
                    )
                if key == "makespan_s" and v is None and r:
                    ax.text(xi + (j - 1.5) * w, 0.0, "×", ha="center", va="bottom", fontsize=9)
        if key == "min_separation_m":
            ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xticks(x, [c.replace(" ", "\n", 1) for c in cases], fontsize=7)
        ax.set_title(title, fontsize=9)
        if i == 0:
            ax.legend(fontsize=7)
    ax = fig.add_subplot(gs[0, 3])
    ks = [s["k"] for s in doc["step"]]
    for key, style, color, label in (
        ("ours_p50_us", "o-", "tab:blue", "safenav step p50"),
        ("ours_p99_us", "o--", "tab:blue", "safenav step p99"),
        ("orca_per_agent_p50_us", "s-", "tab:red", "ORCA per agent p50"),
        ("orca_per_agent_p99_us", "s--", "tab:red", "ORCA per agent p99"),
    ):
        ax.plot(ks, [s[key] for s in doc["step"]], style, color=color, label=label)
    ax.axhline(STEP_P99_US, color="0.5", ls=":", label="goal p99 100 µs (k = 20)")
    ax.set_xlabel("neighbours k")
    ax.set_ylabel("µs")
    ax.set_title("the step's cost", fontsize=9)
    ax.legend(fontsize=7)
    for i, (lab, res) in enumerate(trajs.items()):
        ax = fig.add_subplot(gs[1, i])
        for r in res.robots.values():
            ax.plot(r.x_m[:, 0], r.x_m[:, 1], lw=1.0)
            ax.plot(*r.x_m[0], "ks", ms=3)
        for c in res.collisions:
            for name in (c.a, c.b):
                r = res.robots[name]
                kk = int(np.argmin(np.abs(r.t_s - c.worst_t_s)))
                ax.plot(*r.x_m[kk], "rx", ms=7, mew=1.5)
        ax.set_aspect("equal")
        ax.set_title(f"{lab}: {res.outcome}, {len(res.collisions)} collisions", fontsize=9)
        if i >= 3:
            break
    fig.suptitle(
        "Robots that see each other (safenav) against ORCA (pyrvo), same starts, goals,"
        " references, errors, bodies and step; true positions",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("out/benchmarks/fleet_interaction.json"))
    ap.add_argument("--quick", action="store_true", help="fewer cases and step states")
    ap.add_argument("--states", type=int, default=2000, help="step states per k")
    ap.add_argument("--passes", type=int, default=5)
    args = ap.parse_args(argv)
    print(f"filter kernels ready in {warmup.warm_up():.1f} s", file=sys.stderr)
    cases = QUICK if args.quick else tuple(CASES)
    n_states = 300 if args.quick else args.states
    settings = {"cases": list(cases), "states": n_states, "passes": args.passes}
    doc: dict[str, Any] = {
        "benchmark": "fleet_interaction",
        "settings": settings,
        "cases": {},
        "step": [],
    }
    if args.out.is_file():
        old = json.loads(args.out.read_text())
        if old.get("settings") == settings:  # resume: the cases done are kept
            doc["cases"] = old.get("cases", {})
    trajs: dict[str, FleetResult] = {}
    total = len(cases) * len(EPSILONS) * 2
    done = 0
    for case in cases:
        rows = doc["cases"].setdefault(case, {})
        for method in ("safenav", "orca"):
            for eps in EPSILONS:
                done += 1
                lab = _label(method, eps)
                keep_traj = case == "circle N=8" and eps == 0.15
                if lab in rows and not keep_traj:
                    print(f"[{done}/{total}] {case}, {lab}: kept", file=sys.stderr)
                    continue
                rec, res = run_case(case, eps, method)
                rows[lab] = rec
                if keep_traj:
                    trajs[f"{case}, {lab}"] = res
                print(
                    f"[{done}/{total}] {case}, {lab}: {rec['outcome']}, {rec['collisions']}"
                    f" collisions, makespan {rec['makespan_s']} s ({rec['wall_s']} s)",
                    file=sys.stderr,
                    flush=True,
                )
                atomic_write_json(args.out, doc)
    for k in STEP_K:
        doc["step"].append(step_cost(k, n_states, args.passes))
        print(f"step k = {k}: {doc['step'][-1]}", file=sys.stderr, flush=True)
    judge = _goals(doc)
    doc["goals"] = judge
    atomic_write_json(args.out, doc)
    print(_table(doc))
    print()
    for g, v in judge.items():
        print(f"goal {g}: {v}")
    fig = args.out.with_suffix(".png")
    _figure(doc, trajs, fig)
    print(f"wrote {args.out} and {fig}")
    return 0


def _goals(doc: dict[str, Any]) -> dict[str, Any]:
    ours = {
        (c, lab): r
        for c, rows in doc["cases"].items()
        for lab, r in rows.items()
        if lab.startswith("safenav")
    }
    ratios = {}
    for c, rows in doc["cases"].items():
        a, b = rows.get(_label("safenav", 0.0)), rows.get(_label("orca", 0.0))
        if a and b and a["makespan_s"] and b["makespan_s"]:
            ratios[c] = round(a["makespan_s"] / b["makespan_s"], 3)
    k20 = next((s for s in doc["step"] if s["k"] == 20), None)
    return {
        "collisions (safenav)": sum(r["collisions"] for r in ours.values()),
        "deadlocks (safenav)": sum(bool(r["deadlock"]) for r in ours.values()),
        "makespan / ORCA at ε = 0 (goal ≤ 1.3)": ratios,
        "step p99 with 20 neighbours, µs (goal ≤ 100)": None if k20 is None else k20["ours_p99_us"],
    }


if __name__ == "__main__":
    raise SystemExit(main())
