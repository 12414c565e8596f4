"""Monte Carlo campaign: many seeded runs per filter configuration, resumable, on all cores.

For each scenario, configuration and seed ``s`` one closed-loop run is made with
the variation drawn from ``s`` (:func:`vary`: start and goal jittered and the
path replanned, zone appear times jittered, a constant bias turned into a
random direction) and the error model seeded with ``s``. The same seed gives
the same variation and error realization for every configuration (paired
comparison). Runs execute in a ``ProcessPoolExecutor`` (``--workers``, one
prepared scenario per worker process), or on a Dask distributed cluster
(``--scheduler ADDRESS``, :mod:`sim.experiments.cluster`) through the same loop:
at most 4 runs per worker in flight, each record appended as its run finishes.

Files in ``--out``:

- ``runs.jsonl`` — one JSON record per run, appended with flush + fsync as
  each run finishes. On restart the (scenario, config, seed) triples already
  present are skipped; a truncated last line (an interrupted write) is cut off.
- ``summary.json`` — per scenario and configuration: runs, violation rate of
  the true state and of the estimate, distribution of the minimum true h
  (min / p5 / median), success rate (reached) and time to goal of the
  successful runs (median / p95); written atomically.

A scenario with a ``robots:`` list runs its fleet in one world (:func:`run_fleet_one`:
every robot's start and goal jittered, the robots seeing each other): a run is violated
by a robot's true h < 0 or by a collision, ``time_s`` is the makespan, and the summary
adds the runs with a collision, with a deadlock and the least separation.
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from functools import partial
from itertools import islice, product
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import Point

from safenav.errors import ConfigError, SafenavError
from safenav.io import atomic_savefig, atomic_write_json
from safenav.plantspec import FirstOrderLagSpec
from sim.experiments.cluster import dask_executor, scenario_ref
from sim.experiments.robot import CONFIGS, filter_for
from sim.run import Prepared, Variation, plan_path, prepare, run, run_fleet
from sim.scenario import ConstantBiasSpec, RobotSpec, load_scenario, scenario_path
from sim.world import TimedZone

log = logging.getLogger(__name__)
DEFAULT_SCENARIOS = ("robot_fig7", "beta_sweep")
DEFAULT_RUNS = 200
_MAX_DRAWS = 200

Key = tuple[str, str, int]


def _draw(
    prep: Prepared,
    rng: np.random.Generator,
    centre: tuple[float, float],
    half_m: float,
    ok: Callable[[tuple[float, float]], bool] = lambda _p: True,
) -> tuple[float, float]:
    """A point uniform in the square of half-width ``half_m`` about ``centre``, at least the
    scenario's ``min_clearance_m`` from every obstacle and ``ok`` (``centre`` after
    :data:`_MAX_DRAWS` draws)."""
    for _ in range(_MAX_DRAWS):
        p = (
            centre[0] + float(rng.uniform(-half_m, half_m)),
            centre[1] + float(rng.uniform(-half_m, half_m)),
        )
        d = float(prep.world.true_distance(np.array([p[0]]), np.array([p[1]]))[0])
        if d >= prep.scenario.monte_carlo.min_clearance_m and ok(p):
            return p
    return centre


def vary(prep: Prepared, seed: int) -> Variation:
    """The Monte Carlo variation of ``prep.scenario`` for ``seed`` (see MonteCarloSpec)."""
    scn = prep.scenario
    mc = scn.monte_carlo
    rng = np.random.default_rng([seed, 0x5AFE])

    def draw(centre: tuple[float, float], half_m: float) -> tuple[float, float]:
        return _draw(prep, rng, centre, half_m)

    path = prep.path
    start = draw(scn.start, mc.start_jitter_m)
    if scn.path is None:
        for _ in range(_MAX_DRAWS):
            goal = draw(scn.goal, mc.goal_jitter_m)
            try:
                path = plan_path(prep, start, goal)
                break
            except SafenavError:
                start = draw(scn.start, mc.start_jitter_m)
        else:
            start, path = scn.start, prep.path
    appear = tuple(
        max(0.0, (z.appear_s or 0.0) + float(rng.uniform(*mc.zone_time_jitter_s)))
        for z in scn.zones
    )
    bias = None
    if isinstance(scn.localization, ConstantBiasSpec):
        norm = math.hypot(*scn.localization.bias_m)
        a = float(rng.uniform(0.0, 2.0 * math.pi))
        bias = (norm * math.cos(a), norm * math.sin(a))
    return Variation(start, path, appear, bias)


_PREPARED: dict[str, Prepared] = {}


def prepared_scenario(scenario: str) -> Prepared:
    """The prepared scenario of a YAML path or a shipped scenario's name (cached)."""
    prep = _PREPARED.get(scenario)
    if prep is None:
        prep = prepare(load_scenario(scenario_path(scenario)))
        _PREPARED[scenario] = prep
    return prep


def vary_fleet(prep: Prepared, seed: int) -> list[RobotSpec]:
    """The Monte Carlo variation of a fleet scenario's ``robots:`` for ``seed``: each robot's
    start and goal jittered as one robot's are (MonteCarloSpec), a draw kept only if it stays
    apart from the other robots' (twice the radius plus the clearance) and the planner joins
    the two (else the scenario's)."""
    scn = prep.scenario
    mc = scn.monte_carlo
    rng = np.random.default_rng([seed, 0xF1EE7])
    apart = 2.0 * scn.filter.radius + mc.min_clearance_m
    taken: list[tuple[float, float]] = []

    def draw(centre: tuple[float, float], half_m: float) -> tuple[float, float]:
        p = _draw(prep, rng, centre, half_m, lambda p: all(math.dist(p, q) >= apart for q in taken))
        taken.append(p)
        return p

    out = []
    for r in scn.robots:
        for _ in range(20):  # a pair the planner can join, else the scenario's
            mark = len(taken)
            start, goal = draw(r.start, mc.start_jitter_m), draw(r.goal, mc.goal_jitter_m)
            try:
                plan_path(prep, start, goal)
                break
            except SafenavError:
                del taken[mark:]
        else:
            start, goal = r.start, r.goal
            taken.extend((start, goal))
        out.append(r.model_copy(update={"start": start, "goal": goal}))
    return out


def run_fleet_one(prep: Prepared, config: str, seed: int) -> dict[str, Any]:
    """One Monte Carlo run of a fleet scenario (its ``robots:``, the robots seeing each
    other): the fleet's record, in the shape of one robot's (the worst robot's h, any
    violation; ``time_s`` the makespan or the time run) plus ``collisions``,
    ``min_separation_m``, ``deadlock`` and the robots' records."""
    scn = prep.scenario
    robots = vary_fleet(prep, seed)
    t0 = time.perf_counter()
    res = run_fleet(
        prep,
        robots,
        filter_spec=filter_for(scn, config),
        seed=seed,
        labels={"scenario": scn.name, "config": config, "seed": seed},
    )
    doc = res.summary()
    rs = list(res.robots.values())
    return {
        "scenario": scn.name,
        "config": config,
        "seed": seed,
        "fleet": len(rs),
        "outcome": res.outcome,
        "true_violation": res.outcome == "violated",
        "estimate_violation": any(r.min_estimate_h_m < 0 for r in rs),
        "min_true_h_m": round(min(r.min_true_h_m for r in rs), 6),
        "time_s": doc["makespan_s"] if doc["makespan_s"] is not None else doc["time_s"],
        "max_slack": round(max(float(np.max(r.slack, initial=0.0)) for r in rs), 6),
        "uncertified_steps": None,
        "collisions": len(res.collisions),
        "min_separation_m": doc["min_separation_m"],
        "deadlock": res.deadlock is not None,
        "robots": doc["robots"],
        "wall_s": round(time.perf_counter() - t0, 3),
    }


def run_one(scenario: str, config: str, seed: int) -> dict[str, Any]:
    """One Monte Carlo run: the JSON record (worker entry point; ``scenario`` as
    :func:`sim.experiments.cluster.scenario_ref` gives it). A scenario with a ``robots:``
    list of two or more runs its fleet (:func:`run_fleet_one`)."""
    prep = prepared_scenario(scenario)
    scn = prep.scenario
    if len(scn.robots) >= 2:
        return run_fleet_one(prep, config, seed)
    var = vary(prep, seed)
    t0 = time.perf_counter()
    res = run(
        prep,
        filter_spec=filter_for(scn, config),
        seed=seed,
        variation=var,
        labels={"scenario": scn.name, "config": config, "seed": seed},
    )
    rec = res.summary()
    rec["start_xy_m"] = [round(v, 4) for v in var.start]
    rec["goal_xy_m"] = [round(float(v), 4) for v in var.path[-1]]
    rec["zone_appear_s"] = [round(v, 3) for v in var.zone_appear_s or ()]
    if var.zone_appear_s:
        k = int(np.searchsorted(res.t_s, min(var.zone_appear_s)))
        h_on = float(res.true_h_m[min(k, res.t_s.size - 1)])
        rec["true_h_at_zone_appear_m"] = round(h_on, 4)
        rec.update(zone_report(prep, res.t_s, res.x_m, res.zones, var.zone_appear_s))
    rec["wall_s"] = round(time.perf_counter() - t0, 3)
    return rec


def stopping_distance_m(prep: Prepared, speed_mps: float) -> float:
    r"""Distance (m) the true robot needs to stop from ``speed_mps`` once a zone is reported.

    One filter period plus the pose latency of travel at that speed (the zone reaches
    the filter at its next update, acting on a pose of age L), then the plant's
    braking: ``∫₀^∞ w``, ``ẇ = −min(w/τ, a_max)``, ``w(0) = ‖v‖``
    (:func:`robot.safety_filter.braking.stopping_m`); 0 for the single integrator.
    """
    from robot.safety_filter.braking import stopping_m  # noqa: PLC0415

    scn = prep.scenario
    plant = scn.plant
    react_s = 1.0 / scn.filter.rate_hz + scn.run.pose_latency_s
    brake = 0.0
    if isinstance(plant, FirstOrderLagSpec):
        brake = stopping_m(speed_mps, plant.tau_s, plant.accel_max_mps2)
    return speed_mps * react_s + brake


def zone_report(
    prep: Prepared,
    t_s: np.ndarray[Any, np.dtype[np.float64]],
    x_m: np.ndarray[Any, np.dtype[np.float64]],
    zones: Sequence[TimedZone],
    appear_s: Sequence[float],
) -> dict[str, Any]:
    """Assumption (Z) at each zone report: the true robot's margin to the zone
    ``dist(x, zone) − γ`` (m) against :func:`stopping_distance_m` at its true speed
    (the true trajectory ``x_m`` at times ``t_s``, s since the run's start).

    ``zone_assumption_ok`` is False when some zone was reported closer than the
    robot can stop: no causal filter can then keep the true position out of it.
    """
    gamma = prep.scenario.filter.gamma_m
    worst = math.inf
    ok = True
    speed = 0.0
    for tz, a in zip(zones, appear_s, strict=True):
        k = min(int(np.searchsorted(t_s, a)), t_s.size - 1)
        if t_s.size == 0 or t_s[k] < a - 1e-9:
            continue  # the run ended before the report
        x = x_m[k]
        v = x_m[min(k + 1, t_s.size - 1)] - x_m[max(k - 1, 0)]
        dt = t_s[min(k + 1, t_s.size - 1)] - t_s[max(k - 1, 0)]
        spd = float(math.hypot(*v) / dt) if dt > 0 else 0.0
        margin = float(Point(float(x[0]), float(x[1])).distance(tz.polygon)) - gamma
        need = stopping_distance_m(prep, spd)
        if margin - need < worst:
            worst, speed = margin - need, spd
        ok = ok and margin >= need
    if not math.isfinite(worst):
        return {"zone_assumption_ok": True}
    return {
        "zone_assumption_ok": ok,
        "zone_margin_minus_stop_m": round(worst, 4),
        "speed_at_zone_report_mps": round(speed, 4),
    }


def read_runs(path: Path) -> list[dict[str, Any]]:
    """The records of ``runs.jsonl``; cuts off a truncated last line (interrupted write)."""
    if not path.is_file():
        return []
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end < len(data):
        log.warning("%s: dropping a truncated last line (%d bytes)", path, len(data) - end)
        with path.open("r+b") as fh:
            fh.truncate(end)
            fh.flush()
            os.fsync(fh.fileno())
        data = data[:end]
    out = []
    for i, line in enumerate(data.decode("utf-8", errors="replace").splitlines()):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            log.warning("%s:%d: not JSON; ignored", path, i + 1)
            continue
        if isinstance(rec, dict):
            out.append(rec)
    return out


def run_key(rec: dict[str, Any]) -> Key:
    return (str(rec["scenario"]), str(rec["config"]), int(rec["seed"]))


def _pct(v: np.ndarray[Any, np.dtype[np.float64]], q: float) -> float | None:
    return None if v.size == 0 else round(float(np.percentile(v, q)), 4)


#: An uncertified braking step this soon after a zone report (s) is the report's doing.
ZONE_WINDOW_S = 1.0


def _explained(rec: dict[str, Any]) -> bool:
    """True if the run has no uncertified braking step, or its first one was at the
    start (no certificate yet: the start pose is inside the check's band) or right
    after a zone report (the certificate lapses with the new obstacle)."""
    span = rec.get("uncertified_span_s")
    if not span:
        return True
    first = float(span[0])
    if first <= 0.0:
        return True
    return any(0.0 <= first - float(z) <= ZONE_WINDOW_S for z in rec.get("zone_appear_s") or ())


def summarize(records: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (scenario, configuration), in first-seen order (one record per seed)."""
    groups: dict[tuple[str, str], dict[int, dict[str, Any]]] = {}
    for r in records:
        s, c, seed = run_key(r)
        groups.setdefault((s, c), {})[seed] = r
    rows = []
    for (s, c), by_seed in groups.items():
        rs = list(by_seed.values())
        n = len(rs)
        h = np.array([r["min_true_h_m"] for r in rs], dtype=float)
        tg = np.array([r["time_s"] for r in rs if r["outcome"] == "reached"], dtype=float)
        seeds = sorted(by_seed)
        bad = [r for r in rs if not r.get("zone_assumption_ok", True)]
        braked = any(r.get("uncertified_steps") is not None for r in rs)
        rows.append(
            {
                "scenario": s,
                "config": c,
                "runs": n,
                "seeds": [seeds[0], seeds[-1]] if seeds else [],
                "violation_rate_true": round(sum(r["true_violation"] for r in rs) / n, 4),
                "assumption_violated_runs": len(bad),
                "violations_assumption_violated": sum(r["true_violation"] for r in bad),
                "runs_assumption_ok": n - len(bad),
                "violations_assumption_ok": sum(r["true_violation"] for r in rs)
                - sum(r["true_violation"] for r in bad),
                "runs_with_slack": sum(
                    r.get("max_slack", 0.0) > 0 or (r.get("relaxed_steps") or 0) > 0 for r in rs
                ),
                "runs_uncertified": (
                    sum((r.get("uncertified_steps") or 0) > 0 for r in rs) if braked else None
                ),
                # uncertified steps that started neither at t = 0 nor at a zone report
                "runs_uncertified_other": (sum(not _explained(r) for r in rs) if braked else None),
                "violation_rate_estimate": round(sum(r["estimate_violation"] for r in rs) / n, 4),
                "min_true_h_m": {
                    "min": _pct(h, 0),
                    "p5": _pct(h, 5),
                    "median": _pct(h, 50),
                },
                **_obstacle_columns(rs),
                "success_rate": round(sum(r["outcome"] == "reached" for r in rs) / n, 4),
                "stuck_rate": round(sum(r["outcome"] == "stuck" for r in rs) / n, 4),
                "time_to_goal_s": {"median": _pct(tg, 50), "p95": _pct(tg, 95)},
                **_fleet_columns(rs),
            }
        )
    return rows


def _obstacle_columns(rs: list[dict[str, Any]]) -> dict[str, Any]:
    """Against the unmapped obstacles (a scenario's ``obstacles``), when the runs have them:
    runs that violated, and the distribution of the smallest true h against them."""
    h = np.array([r["min_obstacle_h_m"] for r in rs if r.get("min_obstacle_h_m") is not None])
    if h.size == 0:
        return {}
    return {
        "obstacle_violation_runs": sum(bool(r.get("obstacle_violation")) for r in rs),
        "min_obstacle_h_m": {"min": _pct(h, 0), "p5": _pct(h, 5), "median": _pct(h, 50)},
        "source_stop_runs": sum((r.get("source_stops") or 0) > 0 for r in rs),
        "contact_runs": sum((r.get("contact_stops") or 0) > 0 for r in rs),
    }


def _fleet_columns(rs: list[dict[str, Any]]) -> dict[str, Any]:
    """A fleet scenario's own columns: runs with a collision, with a deadlock, the least
    separation of two robots (min / p5 / median); nothing for one robot."""
    fleet = [r for r in rs if r.get("fleet")]
    if not fleet:
        return {}
    sep = np.array([r["min_separation_m"] for r in fleet], dtype=float)
    return {
        "robots": max(int(r["fleet"]) for r in fleet),
        "collision_runs": sum(r["collisions"] > 0 for r in fleet),
        "deadlock_runs": sum(bool(r["deadlock"]) for r in fleet),
        "min_separation_m": {"min": _pct(sep, 0), "p5": _pct(sep, 5), "median": _pct(sep, 50)},
    }


def _f(v: float | None, scale: float = 1.0, fmt: str = "8.1f") -> str:
    width = int(fmt.split(".", maxsplit=1)[0])
    return f"{'—':>{width}}" if v is None else format(v * scale, fmt)


def _uncert(row: dict[str, Any]) -> str:
    n = row.get("runs_uncertified")
    if n is None:
        return "—"
    return f"{n} ({row.get('runs_uncertified_other', 0)})"


def table(rows: list[dict[str, Any]]) -> str:
    head = (
        f"{'scenario':14} | {'config':21} | {'runs':>4} | {'viol x':>6} | {'viol x̂':>6} |"
        f" {'min h mm':>8} | {'p5 h mm':>8} | {'med h mm':>8} | {'success':>7} |"
        f" {'t med s':>7} | {'t p95 s':>7} | {'(Z) viol.':>9} | {'viol | (Z) ok':>13} |"
        f" {'slack':>5} | {'uncert. (other)':>15}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        h, tg = r["min_true_h_m"], r["time_to_goal_s"]
        lines.append(
            f"{r['scenario']:14} | {r['config']:21} | {r['runs']:4d} |"
            f" {r['violation_rate_true'] * 100:5.1f}% |"
            f" {r['violation_rate_estimate'] * 100:5.1f}% |"
            f" {_f(h['min'], 1e3)} | {_f(h['p5'], 1e3)} | {_f(h['median'], 1e3)} |"
            f" {r['success_rate'] * 100:6.1f}% | {_f(tg['median'], 1, '7.1f')} |"
            f" {_f(tg['p95'], 1, '7.1f')} |"
            f" {r.get('assumption_violated_runs', 0):9d} |"
            f" {r.get('violations_assumption_ok', 0):4d} / {r.get('runs_assumption_ok', 0):4d}  |"
            f" {r.get('runs_with_slack', 0):5d} |"
            f" {_uncert(r):>15}"
        )
        if "collision_runs" in r:  # a fleet: its collisions, deadlocks and separation
            sep = r["min_separation_m"]
            lines.append(
                f"{'':14} | {'':21} | fleet of {r['robots']}: {r['collision_runs']} runs with a"
                f" collision, {r['deadlock_runs']} deadlocked; least separation"
                f" {_f(sep['min'], 1e3, '4.0f')} / p5 {_f(sep['p5'], 1e3, '4.0f')} / median"
                f" {_f(sep['median'], 1e3, '4.0f')} mm"
            )
    return "\n".join(lines)


class Progress:
    """A plain-text progress bar on stderr: done/total, rate, ETA."""

    def __init__(self, total: int, *, stream: Any = None, width: int = 30) -> None:
        self.total, self.done, self.width = total, 0, width
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.monotonic()
        self._last = 0.0

    def update(self, n: int = 1, *, force: bool = False) -> None:
        self.done += n
        now = time.monotonic()
        if not force and now - self._last < 0.5 and self.done < self.total:
            return
        self._last = now
        el = max(now - self.t0, 1e-9)
        rate = self.done / el
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(frac * self.width)
        eta_s = "?" if not math.isfinite(eta) else f"{int(eta // 60)}m{int(eta % 60):02d}s"
        self.stream.write(
            f"\r[{bar:<{self.width}}] {self.done}/{self.total} {rate:5.2f} runs/s ETA {eta_s} "
        )
        if self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


def figure(records: list[dict[str, Any]], out: Path) -> Path:
    """``out/monte_carlo.png``: per scenario, the rates per configuration (violation of x,
    of x̂, of x in runs where (Z) holds, success) and the minimum true h as box plots."""
    import matplotlib.pyplot as plt  # noqa: PLC0415 (only the figure needs it)

    order = {c: i for i, c in enumerate(CONFIGS)}
    rows = sorted(summarize(records), key=lambda r: order.get(r["config"], len(order)))
    scns = list(dict.fromkeys(r["scenario"] for r in summarize(records)))
    fig, axes = plt.subplots(
        len(scns), 2, figsize=(14, 4.2 * len(scns)), constrained_layout=True, squeeze=False
    )
    for (ax1, ax2), sname in zip(axes, scns, strict=True):
        rs = [r for r in rows if r["scenario"] == sname]
        names = [r["config"] for r in rs]
        xs = np.arange(len(rs))
        w = 0.2
        ok_rate = [
            r["violations_assumption_ok"] / r["runs_assumption_ok"]
            if r["runs_assumption_ok"]
            else 0
            for r in rs
        ]
        series = [
            ("violation x", [r["violation_rate_true"] for r in rs], "tab:red"),
            ("violation x, (Z) holds", ok_rate, "darkred"),
            ("violation x̂", [r["violation_rate_estimate"] for r in rs], "gold"),
            ("reached goal", [r["success_rate"] for r in rs], "tab:green"),
        ]
        for i, (lab, vals, col) in enumerate(series):
            ax1.bar(xs + (i - 1.5) * w, np.array(vals) * 100, w, label=lab, color=col)
        ax1.set_xticks(xs, names, rotation=25, ha="right", fontsize=8)
        ax1.set_ylabel("% of runs")
        ax1.set_ylim(0, 125)
        ax1.set_title(
            f"{sname}: {min(r['runs'] for r in rs)}–{max(r['runs'] for r in rs)} seeded runs"
            " per configuration",
            fontsize=10,
        )
        ax1.legend(fontsize=7, loc="upper center", ncol=4)
        data = [
            [
                1e3 * x["min_true_h_m"]
                for x in records
                if x["scenario"] == sname and x["config"] == c
            ]
            for c in names
        ]
        ax2.boxplot(data, whis=(0, 100))
        ax2.set_xticks(xs + 1, names, rotation=25, ha="right", fontsize=8)
        ax2.axhline(0, color="r", lw=0.8)
        ax2.set_ylabel("min over the run of h(x) (mm)")
        ax2.set_title(f"{sname}: minimum true safety margin (whiskers: min/max)", fontsize=10)
    path = out / "monte_carlo.png"
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def append_record(fh: Any, rec: dict[str, Any]) -> None:
    fh.write(json.dumps(rec, allow_nan=False) + "\n")
    fh.flush()
    os.fsync(fh.fileno())


def pending_runs(
    scenarios: list[Path],
    names: list[str],
    jl: Path,
    *,
    runs: int,
    seed0: int,
    max_new: int | None,
) -> tuple[set[Key], dict[str, str], list[tuple[str, str, int]]]:
    """The runs already in ``jl``, the scenarios' names, and the runs to make (seed-major:
    an interrupted campaign has about as many runs in every row; at most ``max_new``)."""
    done = {run_key(r) for r in read_runs(jl)}
    scn_names = {str(p): load_scenario(p).name for p in scenarios}
    todo = [
        (str(p), c, s)
        for s in range(seed0, seed0 + runs)
        for p in scenarios
        for c in names
        if (scn_names[str(p)], c, s) not in done
    ]
    return done, scn_names, todo if max_new is None else todo[:max_new]


Task = tuple[str, str, int]  # (scenario_ref, config, seed): run_one's arguments


@contextmanager
def _executor(
    workers: int, scheduler: str | None, scenarios: Sequence[str]
) -> Iterator[tuple[Executor | None, int, str]]:
    """(executor or None to run here, runs to keep in flight, a description)."""
    if scheduler is not None:
        with dask_executor(scheduler, scenarios) as got:
            yield got
    elif workers == 1:
        yield None, 1, "1 worker (this process)"
    else:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            yield ex, 4 * workers, f"{workers} worker(s)"


def run_bounded(
    ex: Executor,
    todo: Iterable[Task],
    in_flight: int,
    done: Callable[[Task, Callable[[], dict[str, Any]]], None],
) -> None:
    """Submit :func:`run_one` for each task, at most ``in_flight`` pending, and call
    ``done(task, future.result)`` as each finishes; on an interruption the pending
    runs are cancelled."""
    it = iter(todo)
    pending: dict[Future[dict[str, Any]], Task] = {
        ex.submit(run_one, *t): t for t in islice(it, in_flight)
    }
    try:
        while pending:
            fin, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in fin:
                t = pending.pop(f)
                nxt = next(it, None)
                if nxt is not None:
                    pending[ex.submit(run_one, *nxt)] = nxt
                done(t, f.result)
    finally:
        for f in pending:
            f.cancel()


def campaign(
    scenarios: list[Path],
    out: Path,
    *,
    runs: int = DEFAULT_RUNS,
    workers: int = 2,
    configs: list[str] | None = None,
    seed0: int = 0,
    max_new: int | None = None,
    echo: bool = True,
    scheduler: str | None = None,
) -> dict[str, Any]:
    """Run (or resume) the campaign; returns the summary document.

    ``max_new`` stops after that many new runs (used to test resumption).
    ``scheduler``: run on the Dask cluster at that address instead of a process
    pool (``workers`` is then ignored: the cluster's workers decide).
    """
    names = list(configs or CONFIGS)
    for n in names:
        if n not in CONFIGS:
            raise ConfigError(f"unknown configuration; known: {', '.join(CONFIGS)}", value=n)
    if runs < 1 or workers < 1:
        raise ConfigError("--runs and --workers must be >= 1", value=(runs, workers))
    out.mkdir(parents=True, exist_ok=True)
    jl = out / "runs.jsonl"
    done, scn_names, pending = pending_runs(
        scenarios, names, jl, runs=runs, seed0=seed0, max_new=max_new
    )
    refs = {str(p): scenario_ref(p) for p in scenarios}
    todo = [(refs[p], c, seed) for p, c, seed in pending]
    failures = 0
    with (
        jl.open("a", encoding="utf-8") as fh,
        _executor(workers, scheduler, list(refs.values())) as (ex, in_flight, on),
    ):
        if echo:
            print(
                f"Monte Carlo: {len(scenarios)} scenario(s) × {len(names)} configuration(s) ×"
                f" {runs} seeds ({seed0}…{seed0 + runs - 1}); {len(done)} runs already in {jl},"
                f" {len(todo)} to go on {on}",
                flush=True,
            )
        prog = Progress(len(todo), stream=sys.stderr if echo else open(os.devnull, "w"))  # noqa: SIM115

        def record(t: Task, result: Callable[[], dict[str, Any]]) -> None:
            nonlocal failures
            try:
                append_record(fh, result())
            except Exception:  # a failed run is logged and retried on resume
                log.exception("Monte Carlo run %s failed; not recorded", t)
                failures += 1
            prog.update()

        if ex is None:
            for t in todo:
                record(t, partial(run_one, *t))
        else:
            run_bounded(ex, todo, in_flight, record)
    records = read_runs(jl)
    # in the order asked for, not in the order the runs finished: the same for every executor
    order = {(scn_names[str(p)], c): i for i, (p, c) in enumerate(product(scenarios, names))}
    rows = sorted(
        summarize(x for x in records if (x["scenario"], x["config"]) in order),
        key=lambda r: order[r["scenario"], r["config"]],
    )
    doc = {
        "experiment": "monte-carlo",
        "scenarios": [str(p) for p in scenarios],
        "configs": names,
        "seeds": [seed0, seed0 + runs - 1],
        "runs_total": sum(r["runs"] for r in rows),
        "failed_this_session": failures,
        "summary": rows,
    }
    atomic_write_json(out / "summary.json", doc)
    figure([x for x in records if (x["scenario"], x["config"]) in order], out)
    if echo:
        print(table(rows))
        print(f"wrote {out / 'summary.json'} ({doc['runs_total']} runs in {jl})")
    return doc


def main(
    scenario: str | None,
    out: Path,
    *,
    runs: int = DEFAULT_RUNS,
    workers: int = 2,
    configs: list[str] | None = None,
    scheduler: str | None = None,
) -> dict[str, Any]:
    paths = (
        [scenario_path(scenario)]
        if scenario
        else [scenario_path(None, s) for s in DEFAULT_SCENARIOS]
    )
    return campaign(paths, out, runs=runs, workers=workers, configs=configs, scheduler=scheduler)
