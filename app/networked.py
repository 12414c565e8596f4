"""The Monte Carlo campaign over the network: every run is the whole stack as processes.

``safenav experiment monte-carlo [SCENARIO] --networked`` runs, per scenario,
configuration and seed, the networked stack (:class:`app.stack.Stack`: the
Zenoh router and every service as its own process — EDF server, planner,
external sensor, the filter node, the follower, the simulated world with the
scenario's plant) on a scenario file written for that run:

- the same variation as the in-process campaign (:func:`monte_carlo.vary`):
  start and goal, the zone report times, the bias direction; the error model
  seeded with the seed;
- the filter section of the configuration (:func:`robot.filter_for`), which
  the node runs as it is (:func:`robot.safety_filter.build.build_filter`);
- the planner's replanning delay of the in-process model
  (``run.replan_delay_s``) as a delay fault on the planner's path output —
  the edge's delay, injected where it happens;
- the scenario's own ``faults:``;
- a start delay (``start_delay_s``, default 10 s): the world's clock and the
  zone timeline start that long after the processes are spawned, and the
  robot is held at its start until then, so the run begins at t = 0 with
  every service up, as in-process.

Each record has the in-process record's keys (outcome, min true h, violation,
time, assumption (Z) at each zone report from the world's true trajectory,
runs with slack and uncertified braking steps from the filter's counters), so
:func:`monte_carlo.summarize` and :func:`monte_carlo.table` read both, plus
``networked: true`` and the start-up times. ``runs.jsonl`` in ``out`` is
appended as runs finish and a restart skips what is done, as in-process;
each run's folder (``out/runs/<scenario>/<config>/seed<N>/``) keeps its logs,
trajectory and results. With ``compare`` the in-process campaign runs for the
same seeds (``out/in_process``) and the two tables are printed side by side
with every seed whose outcome differs.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from app.stack import Stack
from safenav.errors import ConfigError, SafenavError
from safenav.io import atomic_write_json
from sim.experiments import monte_carlo
from sim.experiments.robot import CONFIGS, filter_for
from sim.run import Prepared, Variation
from sim.scenario import (
    ConstantBiasSpec,
    absolute_paths,
    load_scenario,
    scenario_from_dict,
    scenario_path,
)
from sim.world import zones_of

log = logging.getLogger(__name__)

#: Default start delay (s): longer than the stack's start-up on a loaded 2-core machine.
START_DELAY_S = 10.0
#: Beyond the scenario's max_time_s, how long a run may take before it is abandoned (s).
RUN_SLACK_S = 60.0


def run_scenario(
    prep: Prepared,
    config: str,
    seed: int,
    *,
    extra_faults: Mapping[str, Sequence[Mapping[str, Any]]] | None = None,
) -> tuple[dict[str, Any], Variation]:
    """The scenario mapping of one networked run (validated) and its variation;
    ``extra_faults`` (FaultyBus rules per service) are added to its ``faults:`` section."""
    scn = prep.scenario
    assert scn.source is not None
    var = monte_carlo.vary(prep, seed)
    data: dict[str, Any] = yaml.safe_load(Path(scn.source).read_text(encoding="utf-8"))
    absolute_paths(scn, data)
    data["name"] = scn.name
    data["start"] = [float(v) for v in var.start]
    data["goal"] = [float(v) for v in var.path[-1]]
    if scn.path is not None:
        data["path"] = [[float(x), float(y)] for x, y in var.path]
    for z, a in zip(data.get("zones") or [], var.zone_appear_s or (), strict=False):
        z["appear_s"] = float(a)
    data["filter"] = filter_for(scn, config).model_dump()
    if var.bias_m is not None and isinstance(scn.localization, ConstantBiasSpec):
        data["localization"]["bias_m"] = [float(v) for v in var.bias_m]
    data.setdefault("run", {})["seed"] = int(seed)
    faults = dict(data.get("faults") or {})
    if scn.run.replan_on_zones and scn.run.replan_delay_s > 0.0:
        delay = {
            "key_expr": "safenav/*/path",
            "direction": "out",
            "delay_s": scn.run.replan_delay_s,
        }
        faults["planner"] = [*faults.get("planner", []), delay]
    for service, rules in (extra_faults or {}).items():
        faults[service] = [*faults.get(service, []), *(dict(r) for r in rules)]
    data["faults"] = faults
    scenario_from_dict(data, source=f"{scn.name} seed {seed} ({config})")  # fails before a run
    return data, var


def run_one(
    scenario_path: str,
    config: str,
    seed: int,
    folder: Path,
    *,
    start_delay_s: float = START_DELAY_S,
    extra_faults: Mapping[str, Sequence[Mapping[str, Any]]] | None = None,
    extra_args: Mapping[str, Sequence[str]] | None = None,
    during: Callable[[Stack], AbstractContextManager[Any]] | None = None,
) -> dict[str, Any]:
    """One networked run: the JSON record (keys as :func:`monte_carlo.run_one`'s).

    ``extra_faults`` (FaultyBus rules per service) go into the run's scenario, ``extra_args``
    onto the services' command lines; ``during(stack)`` is entered once every service
    is alive and left when the run is done (before the results), also on an error.
    """
    prep = monte_carlo.prepared_scenario(scenario_path)
    data, var = run_scenario(prep, config, seed, extra_faults=extra_faults)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "scenario.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    scn = load_scenario(path)
    t_wall = time.monotonic()
    stack = Stack(path, folder, start_delay_s=start_delay_s, say=log.info, extra_args=extra_args)
    with stack as st:
        startup_s = st.alive_at - min(st.started_at[n] for n in st.procs)
        with during(st) if during is not None else contextlib.nullcontext():
            finished = st.wait_done(scn.run.max_time_s + start_delay_s + RUN_SLACK_S)
        statuses = [s for _t, s in st.monitor.since(st.monitor.filter_history)]
        doc = st.results()
    rec_world = json.loads((folder / "trajectory.json").read_text(encoding="utf-8"))
    t = np.asarray(rec_world["t_s"], dtype=float)
    x = np.asarray(rec_world["x_m"], dtype=float).reshape(-1, 2)
    counts = dict(statuses[-1].counts) if statuses else {}
    cfg = filter_for(prep.scenario, config)
    if doc["min_true_h_m"] is None or doc["min_estimate_h_m"] is None:
        raise SafenavError(f"{scn.name} {config} seed {seed}: the world recorded no sample")
    rec: dict[str, Any] = {
        "scenario": scn.name,
        "config": config,
        "seed": seed,
        "networked": True,
        "outcome": doc["outcome"],
        "reached": doc["outcome"] == "reached",
        "violated": bool(doc["true_violation"]),
        "true_violation": bool(doc["true_violation"]),
        "estimate_violation": bool(doc["min_estimate_h_m"] < 0.0),
        "min_true_h_m": round(float(doc["min_true_h_m"]), 6),
        "min_estimate_h_m": round(float(doc["min_estimate_h_m"]), 6),
        "time_s": round(float(doc["time_s"]), 4),
        "max_slack": round(max((s.slack for s in statuses), default=0.0), 6),
        "relaxed_steps": counts.get("relaxed"),
        "uncertified_steps": counts.get("uncertified") if cfg.braking else None,
        "uncertified_span_s": None,
        "filter_counts": counts,
        "filter_config": doc.get("filter_config"),
        "plant": doc.get("plant"),
        "start_xy_m": [round(v, 4) for v in var.start],
        "goal_xy_m": [round(float(v), 4) for v in var.path[-1]],
        "zone_appear_s": [round(v, 3) for v in var.zone_appear_s or ()],
        "startup_s": round(startup_s, 3),
        "late_start": startup_s > start_delay_s,
        "finished": finished,
        "wall_s": round(time.monotonic() - t_wall, 3),
    }
    if var.zone_appear_s and t.size:
        rec.update(monte_carlo.zone_report(prep, t, x, zones_of(scn), var.zone_appear_s))
    return rec


def campaign(
    scenarios: list[Path],
    out: Path,
    *,
    runs: int = 20,
    configs: list[str] | None = None,
    seed0: int = 0,
    max_new: int | None = None,
    start_delay_s: float = START_DELAY_S,
    compare: bool = True,
    workers: int = 2,
    echo: bool = True,
) -> dict[str, Any]:
    """Run (or resume) the networked campaign, one stack at a time; returns the summary.

    ``compare`` also runs (or resumes) the in-process campaign of the same seeds in
    ``out/in_process`` on ``workers`` processes and puts both in the summary.
    """
    names = list(configs or CONFIGS)
    for n in names:
        if n not in CONFIGS:
            raise ConfigError(f"unknown configuration; known: {', '.join(CONFIGS)}", value=n)
    if runs < 1:
        raise ConfigError("must be >= 1", field="--runs", value=runs)
    out.mkdir(parents=True, exist_ok=True)
    jl = out / "runs.jsonl"
    done, scn_names, todo = monte_carlo.pending_runs(
        scenarios, names, jl, runs=runs, seed0=seed0, max_new=max_new
    )
    stream = sys.stderr if echo else open(os.devnull, "w")  # noqa: SIM115
    if echo:
        print(
            f"Monte Carlo over the network: {len(scenarios)} scenario(s) × {len(names)}"
            f" configuration(s) × {runs} seeds ({seed0}…{seed0 + runs - 1}); {len(done)} runs"
            f" already in {jl}, {len(todo)} to go, one stack at a time",
            flush=True,
        )
    prog = monte_carlo.Progress(len(todo), stream=stream)
    failures = 0
    with jl.open("a", encoding="utf-8") as fh:
        for path, c, s in todo:
            folder = out / "runs" / scn_names[path] / c / f"seed{s:04d}"
            try:
                rec = run_one(path, c, s, folder, start_delay_s=start_delay_s)
            except SafenavError as exc:  # a failed run is logged and retried on resume
                log.error("networked run %s %s seed %d failed: %s", scn_names[path], c, s, exc)
                failures += 1
            else:
                monte_carlo.append_record(fh, rec)
                if echo:
                    stream.write(
                        f"\r{scn_names[path]} {c} seed {s}: {rec['outcome']}, min h(x)"
                        f" {rec['min_true_h_m'] * 1e3:.0f} mm, {rec['time_s']:.1f} s"
                        f" (start-up {rec['startup_s']:.1f} s)\n"
                    )
            prog.update(force=True)
    records = [r for r in monte_carlo.read_runs(jl) if r["config"] in names]
    rows = monte_carlo.summarize(records)
    doc: dict[str, Any] = {
        "experiment": "monte-carlo-networked",
        "scenarios": [str(p) for p in scenarios],
        "configs": names,
        "seeds": [seed0, seed0 + runs - 1],
        "start_delay_s": start_delay_s,
        "runs_total": sum(r["runs"] for r in rows),
        "failed_this_session": failures,
        "late_starts": sum(bool(r.get("late_start")) for r in records),
        "summary": rows,
    }
    if compare:
        ip = monte_carlo.campaign(
            scenarios, out / "in_process", runs=runs, workers=workers, configs=names,
            seed0=seed0, echo=False,
        )  # fmt: skip
        doc["in_process"] = ip["summary"]
        ip_records = monte_carlo.read_runs(out / "in_process" / "runs.jsonl")
        doc["differences"] = differences(records, ip_records)
    atomic_write_json(out / "summary.json", doc)
    if echo:
        print("networked:")
        print(monte_carlo.table(rows))
        if compare:
            print("in-process, same seeds:")
            print(monte_carlo.table(doc["in_process"]))
            for d in doc["differences"]:
                print(
                    f"  {d['scenario']} {d['config']} seed {d['seed']}: networked {d['networked']}"
                    f" ({d['networked_min_h_mm']:.0f} mm), in-process {d['in_process']}"
                    f" ({d['in_process_min_h_mm']:.0f} mm)"
                )
        print(f"wrote {out / 'summary.json'} ({doc['runs_total']} networked runs in {jl})")
    return doc


def differences(
    networked: list[dict[str, Any]], in_process: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """The seeds whose outcome differs between the networked and the in-process run."""
    ip = {monte_carlo.run_key(r): r for r in in_process}
    out = []
    for r in networked:
        q = ip.get(monte_carlo.run_key(r))
        if q is None or q["outcome"] == r["outcome"]:
            continue
        out.append(
            {
                "scenario": r["scenario"],
                "config": r["config"],
                "seed": r["seed"],
                "networked": r["outcome"],
                "in_process": q["outcome"],
                "networked_min_h_mm": round(r["min_true_h_m"] * 1e3, 1),
                "in_process_min_h_mm": round(q["min_true_h_m"] * 1e3, 1),
                "networked_time_s": r["time_s"],
                "in_process_time_s": q["time_s"],
                "zone_assumption_ok": [r.get("zone_assumption_ok"), q.get("zone_assumption_ok")],
            }
        )
    return out


def main(
    scenario: str | None,
    out: Path,
    *,
    runs: int = 20,
    configs: list[str] | None = None,
    start_delay_s: float = START_DELAY_S,
    workers: int = 2,
) -> dict[str, Any]:
    """``safenav experiment monte-carlo [SCENARIO] --networked``: default robot_fig7."""
    path = scenario_path(scenario, "robot_fig7")
    if not math.isfinite(start_delay_s) or start_delay_s < 0.0:
        raise ConfigError("must be >= 0 s", field="--start-delay", value=start_delay_s)
    return campaign(
        [path], out, runs=runs, configs=configs, start_delay_s=start_delay_s, workers=workers
    )
