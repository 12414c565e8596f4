"""The chaos campaign: whole stacks under a fault schedule drawn from each run's seed.

``safenav experiment chaos [SCENARIO...] --runs N`` makes, per scenario, filter
configuration (default the certified one, ``ball+braking``: constraint ball,
latency-aware, the braking check) and seed, one networked run
(:func:`app.networked.run_one`: the router and every service as its own
process, the seed's variation of the scenario) under the seed's fault schedule
(:func:`app.chaos.schedule.draw`, or one fixed schedule for every run with
``--schedule``): the bus-level events go into the run's scenario as FaultyBus
rules, the process-level ones are fired by :class:`app.chaos.driver.Driver`.

Files in ``--out``:

- ``campaign.json`` — the campaign's settings (configurations, the schedule's
  source, kinds and events per run); a later invocation with other settings is
  refused (its seeds would mean other schedules);
- ``runs/<scenario>/<config>/seed<NNNN>/`` — one folder per run: ``plan.json``
  (scenario, configuration, seed and schedule: written *before* the run
  starts), the run's ``scenario.yaml``, the world's ``trajectory.json``,
  ``results.json``, ``run.png``, ``logs/`` (a restarted service's earlier logs
  kept), and ``record.json``;
- ``runs.jsonl`` — one record per run, appended (flush + fsync) as it finishes;
  a later invocation skips the runs it holds (a run whose stack failed to
  *start* is not recorded: it is made again; one that failed during the run is
  recorded as ``outcome: error``, a finding);
- ``results.json`` (after every run, atomically) — the table per fault kind, per
  (kind, target), per scenario; ``chaos.png`` — the figure.

``--replay RUN`` (a run's folder or its id ``<scenario>/<config>/seed<NNNN>``)
runs that plan again — same scenario file, configuration, seed (so the same
variation) and schedule — into ``out/replays/<id>/<n>/`` and prints it beside
the original.
"""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from pydantic import BaseModel, ConfigDict

from app import networked
from app.chaos import analysis, report
from app.chaos.driver import Driver
from app.chaos.schedule import KINDS, DrawSpace, Schedule, draw, load_schedule
from app.stack import SERVICES
from safenav.errors import ConfigError, SafenavError
from safenav.io import atomic_write_json, atomic_write_text
from safenav.runtime.config import model_from_dict
from sim.experiments import monte_carlo
from sim.experiments.robot import CONFIGS
from sim.run import Prepared
from sim.scenario import load_scenario, scenario_path
from sim.world import zones_of

log = logging.getLogger(__name__)

#: The certified filter (constraint ball, latency-aware, the braking check).
CERTIFIED = "ball+braking"
#: The shipped scenarios with inertia and the certified filter.
DEFAULT_SCENARIOS = (
    "net_corridor_certified",
    "net_zone_on_route_certified",
    "net_spill_ahead_weak_brakes",
)
#: Seeds per scenario by default (3 scenarios: 102 runs).
DEFAULT_RUNS = 34
#: Events per drawn schedule by default (min, max).
DEFAULT_EVENTS = (2, 4)
#: Drawn events start before this multiple of the nominal driving time (path / speed).
HORIZON_FACTOR = 1.2


class RunPlan(BaseModel):
    """Everything a run is made of: replaying it is running the same plan again."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    scenario: str
    scenario_path: str
    config: str
    seed: int
    schedule: Schedule
    #: ``drawn`` (from the seed), or the schedule file every run uses.
    schedule_source: str = "drawn"

    @property
    def run_id(self) -> str:
        """``<scenario>/<config>/seed<NNNN>``: the run's folder under ``runs/``."""
        return f"{self.scenario}/{self.config}/seed{self.seed:04d}"


def horizon_s(prep: Prepared) -> float:
    """Until when drawn events may start (s since t0): the nominal driving time along the
    scenario's path, times :data:`HORIZON_FACTOR`, within its ``max_time_s``."""
    scn = prep.scenario
    path = np.asarray(prep.path, dtype=float)
    length = float(np.sum(np.hypot(*np.diff(path, axis=0).T))) if len(path) > 1 else 0.0
    drive = length / scn.follower.speed_mps
    return max(2.0, min(scn.run.max_time_s - 1.0, HORIZON_FACTOR * drive))


def space_for(prep: Prepared, kinds: Sequence[str] | None, events: tuple[int, int]) -> DrawSpace:
    """The draw space of a scenario (ConfigError names a bad ``--kinds`` / ``--events``)."""
    data = {"horizon_s": horizon_s(prep), "kinds": list(kinds or KINDS), "events": list(events)}
    return model_from_dict(DrawSpace, data, source="chaos")


def plan_run(
    path: Path,
    config: str,
    seed: int,
    *,
    kinds: Sequence[str] | None = None,
    events: tuple[int, int] = DEFAULT_EVENTS,
    fixed: Schedule | None = None,
    fixed_source: str = "drawn",
) -> RunPlan:
    """The plan of one run: the seed's schedule (or ``fixed``)."""
    prep = monte_carlo.prepared_scenario(str(path))
    schedule = fixed if fixed is not None else draw(seed, space_for(prep, kinds, events))
    return RunPlan(
        scenario=prep.scenario.name,
        scenario_path=str(path),
        config=config,
        seed=seed,
        schedule=schedule,
        schedule_source=fixed_source if fixed is not None else "drawn",
    )


def run_one(
    plan: RunPlan, folder: Path, *, start_delay_s: float = networked.START_DELAY_S
) -> dict[str, Any] | None:
    """One run of ``plan`` in ``folder``: its record, also written to ``record.json``.
    None when the stack failed to start (nothing fired: the run is to be made again)."""
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_json(folder / "plan.json", plan.model_dump(mode="json"))
    (folder / "record.json").unlink(missing_ok=True)
    driver = Driver(plan.schedule)
    t_wall = time.monotonic()
    error: str | None = None
    try:
        rec = networked.run_one(
            plan.scenario_path,
            plan.config,
            plan.seed,
            folder,
            start_delay_s=start_delay_s,
            extra_faults=plan.schedule.bus_rules(),
            extra_args={s: ["--fault-seed", str(plan.seed)] for s in SERVICES},
            during=driver.attach,
        )
    except SafenavError as exc:
        if driver.stack is None or math.isnan(driver.stack.alive_at):
            log.error("chaos run %s did not start: %s", plan.run_id, exc)
            return None
        error = str(exc)
        log.error("chaos run %s failed: %s", plan.run_id, exc)
        rec = _error_record(plan, folder, error)
    rec = {**rec, **_chaos_fields(plan, folder, driver, rec)}
    rec["wall_s"] = round(time.monotonic() - t_wall, 3)
    atomic_write_json(folder / "record.json", rec)
    return rec


def _world(folder: Path) -> dict[str, Any]:
    path = folder / "trajectory.json"
    if not path.is_file():
        return {}
    doc: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    return doc


def _error_record(plan: RunPlan, folder: Path, error: str) -> dict[str, Any]:
    """The record of a run whose stack failed during the run (what the world recorded)."""
    world = _world(folder)
    h = world.get("true_h_m") or []
    return {
        "scenario": plan.scenario,
        "config": plan.config,
        "seed": plan.seed,
        "networked": True,
        "outcome": "error",
        "error": error,
        "reached": False,
        "true_violation": bool(world.get("violated")) or bool(h and min(h) < 0.0),
        "min_true_h_m": round(float(min(h)), 6) if h else None,
        "time_s": float(world.get("time_s") or 0.0),
    }


def _chaos_fields(
    plan: RunPlan, folder: Path, driver: Driver, rec: dict[str, Any]
) -> dict[str, Any]:
    """What the campaign adds to the networked record: the plan, what each event did,
    command gaps, filter modes, and assumption (Z) also when the zone reached the filter."""
    world = _world(folder)
    st = driver.stack
    statuses: list[tuple[float, Any]] = []
    if st is not None:
        done = st.monitor.done_at
        statuses = [
            (t - st.t0, s)
            for t, s in st.monitor.since(st.monitor.filter_history)
            if done is None or t <= done
        ]
    events = [
        {**o, **analysis.event_effects(o, world, statuses)}
        for _i, o in sorted(driver.outcomes.items())
    ]
    scn = load_scenario(folder / "scenario.yaml")
    out: dict[str, Any] = {
        "experiment": "chaos",
        "run_id": plan.run_id,
        "folder": str(folder),
        "scenario_path": plan.scenario_path,
        "schedule_source": plan.schedule_source,
        "schedule": plan.schedule.model_dump(mode="json"),
        "events": events,
        "kinds_fired": sorted({e["kind"] for e in events if e.get("fired")}),
        "stops": (rec.get("filter_counts") or {}).get("stops"),
        **analysis.run_effects(world, statuses, scn.stack.watchdog_s),
    }
    appear = rec.get("zone_appear_s") or []
    if appear and world.get("t_s"):
        out.update(zone_delivery_fields(folder, appear, analysis.zone_delivery_s(statuses, appear)))
    return out


def zone_delivery_fields(
    folder: Path, appear_s: Sequence[float], delivered_s: Sequence[float | None]
) -> dict[str, Any]:
    """Assumption (Z) when each zone reached the filter (``delivered_s``, s since t0; None:
    never): the margin to it then against the stopping distance, and whether the robot was
    already within γ of it before (a fault delayed the report), from the run's folder."""
    world = _world(folder)
    scn = load_scenario(folder / "scenario.yaml")
    prep = monte_carlo.prepared_scenario(str(folder / "scenario.yaml"))
    t = np.asarray(world["t_s"], dtype=float)
    x = np.asarray(world["x_m"], dtype=float).reshape(-1, 2)
    at = [math.inf if d is None else d for d in delivered_s]
    z = monte_carlo.zone_report(prep, t, x, zones_of(scn), at)
    never = any(d is None and a < t[-1] for d, a in zip(delivered_s, appear_s, strict=True))
    # inside before it was told: the margin at the delivery says nothing (it may have
    # crossed the zone by then)
    inside = analysis.inside_before_delivery(
        t, x, zones=zones_of(scn), appear_s=appear_s, delivered_s=delivered_s,
        gamma_m=scn.filter.gamma_m,
    )  # fmt: skip
    out: dict[str, Any] = {
        "zone_delivered_s": list(delivered_s),
        "zone_entered_before_delivery": inside,
        "zone_assumption_ok_delivered": bool(z["zone_assumption_ok"]) and not never and not inside,
    }
    if "zone_margin_minus_stop_m" in z:
        out["zone_margin_minus_stop_delivered_m"] = z["zone_margin_minus_stop_m"]
    return out


def reanalyse(out: Path) -> int:
    """Recompute every record's (Z)-at-delivery fields from its run's folder (after a change
    of that analysis), rewrite ``runs.jsonl`` atomically; how many records changed."""
    path = out / "runs.jsonl"
    recs = monte_carlo.read_runs(path)
    changed = 0
    for r in recs:
        appear, delivered = r.get("zone_appear_s"), r.get("zone_delivered_s")
        folder = Path(str(r.get("folder") or out / "runs" / str(r.get("run_id"))))
        if not appear or delivered is None or not (folder / "trajectory.json").is_file():
            continue
        fields = zone_delivery_fields(folder, appear, delivered)
        if any(r.get(k) != v for k, v in fields.items()):
            r.update(fields)
            changed += 1
    atomic_write_text(path, "".join(json.dumps(r) + "\n" for r in recs))
    return changed


# --- the campaign -------------------------------------------------------------------


def _settings(
    configs: list[str], schedule: str | None, kinds: Sequence[str] | None, events: tuple[int, int]
) -> dict[str, Any]:
    return {
        "experiment": "chaos",
        "configs": configs,
        "schedule": schedule or "drawn",
        "kinds": list(kinds or KINDS) if schedule is None else None,
        "events": list(events) if schedule is None else None,
    }


def _check_settings(out: Path, settings: dict[str, Any]) -> None:
    """Refuse to add runs to a folder holding a campaign with other settings."""
    path = out / "campaign.json"
    if path.is_file():
        before = json.loads(path.read_text(encoding="utf-8"))
        diff = [k for k in settings if before.get(k) != settings[k]]
        if diff:
            raise ConfigError(
                f"{out} holds a chaos campaign with other settings"
                f" ({', '.join(f'{k}: {before.get(k)!r}' for k in diff)}); use another --out",
                field="--out",
            )
    else:
        atomic_write_json(path, settings)


class _Progress:
    """One line per run: k/N, elapsed, ETA, violations so far."""

    def __init__(self, total: int, stream: TextIO) -> None:
        self.total, self.done, self.stream = total, 0, stream
        self.t0 = time.monotonic()
        self.violations = self.z_ok = 0

    def line(self, rec: dict[str, Any] | None, run_id: str) -> None:
        self.done += 1
        el = time.monotonic() - self.t0
        eta = el / self.done * (self.total - self.done)
        if rec is None:
            what = "did not start (made again next time)"
        else:
            self.violations += report.violated(rec)
            self.z_ok += report.unexcused(rec)
            h = rec.get("min_true_h_m")
            hs = "—" if h is None else f"{h * 1e3:.0f} mm"
            kinds = ",".join(report.fired_kinds(rec)) or "nothing fired"
            what = f"{rec['outcome']}, min h {hs}, {kinds}"
        self.stream.write(
            f"[{self.done}/{self.total}] {run_id}: {what} | elapsed {_hms(el)},"
            f" ETA {_hms(eta)}, violations so far {self.violations} ((Z) held: {self.z_ok})\n"
        )
        self.stream.flush()


def _hms(s: float) -> str:
    s = int(s)
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def campaign(
    scenarios: Sequence[Path],
    out: Path,
    *,
    runs: int = DEFAULT_RUNS,
    configs: Sequence[str] | None = None,
    seed0: int = 0,
    schedule: str | None = None,
    kinds: Sequence[str] | None = None,
    events: tuple[int, int] = DEFAULT_EVENTS,
    start_delay_s: float = networked.START_DELAY_S,
    max_new: int | None = None,
    echo: bool = True,
) -> dict[str, Any]:
    """Run (or resume) the chaos campaign, one stack at a time; returns ``results.json``.

    Every input is checked before anything runs: the scenarios, ``runs`` ≥ 1, the
    configurations, the schedule file, the kinds and events of the draw.
    """
    names = list(configs or [CERTIFIED])
    for n in names:
        if n not in CONFIGS:
            raise ConfigError(f"unknown configuration; known: {', '.join(CONFIGS)}", value=n)
    if runs < 1:
        raise ConfigError("must be >= 1", field="--runs", value=runs)
    if not (math.isfinite(start_delay_s) and start_delay_s >= 0.0):
        raise ConfigError("must be >= 0 s", field="--start-delay", value=start_delay_s)
    fixed = load_schedule(schedule) if schedule is not None else None
    paths = [Path(p) for p in scenarios]
    for p in paths:
        space_for(monte_carlo.prepared_scenario(str(p)), kinds, events)  # fails before a run
    out.mkdir(parents=True, exist_ok=True)
    _check_settings(out, _settings(names, schedule, kinds, events))
    jl = out / "runs.jsonl"
    done, scn_names, todo = monte_carlo.pending_runs(
        paths, names, jl, runs=runs, seed0=seed0, max_new=max_new
    )
    stream = sys.stderr
    if echo:
        print(
            f"chaos campaign: {len(paths)} scenario(s) × {len(names)} configuration(s) ×"
            f" {runs} seeds ({seed0}…{seed0 + runs - 1}), schedule {schedule or 'drawn per seed'};"
            f" {len(done)} runs already in {jl}, {len(todo)} to go, one stack at a time",
            flush=True,
        )
    prog = _Progress(len(todo), stream)
    for path, c, s in todo:
        plan = plan_run(
            Path(path), c, s, kinds=kinds, events=events, fixed=fixed,
            fixed_source=str(schedule),
        )  # fmt: skip
        rec = run_one(plan, out / "runs" / plan.run_id, start_delay_s=start_delay_s)
        if rec is not None:
            with jl.open("a", encoding="utf-8") as fh:
                monte_carlo.append_record(fh, rec)
        if echo:
            prog.line(rec, plan.run_id)
        write_results(out, scn_names=set(scn_names.values()), configs=names)
    doc = write_results(out, scn_names=set(scn_names.values()), configs=names, figure=True)
    if echo:
        print(report.table(doc["per_kind"]))
        print()
        print(report.table(doc["per_target"], first="fault kind and target"))
        print(
            f"wrote {out / 'results.json'} and {out / 'chaos.png'}"
            f" ({doc['runs_total']} runs in {jl})"
        )
    return doc


def write_results(
    out: Path, *, scn_names: set[str], configs: list[str], figure: bool = False
) -> dict[str, Any]:
    """``results.json`` (and with ``figure`` the figure ``chaos.png``) from ``runs.jsonl``."""
    recs = [
        r
        for r in monte_carlo.read_runs(out / "runs.jsonl")
        if r.get("scenario") in scn_names and r.get("config") in configs
    ]
    ok = [r for r in recs if r.get("outcome") != "error"]
    doc: dict[str, Any] = {
        "experiment": "chaos",
        "scenarios": sorted(scn_names),
        "configs": configs,
        "runs_total": len(recs),
        "violations": sum(report.violated(r) for r in recs),
        "violations_z_ok": sum(report.unexcused(r) for r in recs),
        "z_excused": sum(report.excused(r) for r in recs),
        "errors": len(recs) - len(ok),
        "per_kind": report.per_kind(recs),
        "per_target": report.per_target(recs),
        "per_scenario": monte_carlo.summarize(ok),
        "violated_runs": [
            {"run_id": r.get("run_id"), "z_excused": report.excused(r), "folder": r.get("folder")}
            for r in recs
            if report.violated(r)
        ],
    }
    if figure and recs:
        first = out / "runs" / str(recs[0]["run_id"]) / "scenario.yaml"
        watchdog = load_scenario(first).stack.watchdog_s
        report.figure(recs, out / "chaos.png", watchdog_s=watchdog)
        doc["figure"] = "chaos.png"
    atomic_write_json(out / "results.json", doc)
    return doc


# --- replay -------------------------------------------------------------------------


def find_run(target: str, out: Path) -> tuple[RunPlan, dict[str, Any] | None]:
    """The plan (and the record, if the run finished) of a run folder or a run id in
    ``out``; ConfigError when there is none."""
    folder = Path(target)
    if not (folder / "plan.json").is_file():
        folder = out / "runs" / target
    plan_file = folder / "plan.json"
    if not plan_file.is_file():
        for r in monte_carlo.read_runs(out / "runs.jsonl"):
            if r.get("run_id") == target:
                return _plan_of_record(r, source=str(out / "runs.jsonl")), r
        raise ConfigError(
            f"no run folder with a plan.json, and no run {target!r} in {out / 'runs.jsonl'}",
            field="--replay",
            value=target,
        )
    data = json.loads(plan_file.read_text(encoding="utf-8"))
    plan = model_from_dict(RunPlan, data, source=plan_file)
    rec_file = folder / "record.json"
    rec = json.loads(rec_file.read_text(encoding="utf-8")) if rec_file.is_file() else None
    return plan, rec


def _plan_of_record(rec: dict[str, Any], *, source: str) -> RunPlan:
    data = {k: rec.get(k) for k in ("scenario", "scenario_path", "config", "seed", "schedule")}
    data["schedule_source"] = rec.get("schedule_source", "drawn")
    return model_from_dict(RunPlan, data, source=source)


def replay(
    target: str, out: Path, *, start_delay_s: float = networked.START_DELAY_S, echo: bool = True
) -> dict[str, Any]:
    """Run a recorded run's plan again (same scenario, configuration, seed, schedule) into
    ``out/replays/<id>/<n>/``; returns ``{"plan", "original", "replay"}`` (also written
    there as ``replay.json``)."""
    plan, original = find_run(target, out)
    if not Path(plan.scenario_path).is_file():
        raise ConfigError("the run's scenario file is gone", value=plan.scenario_path)
    base = out / "replays" / plan.run_id
    n = 1
    while (base / str(n)).exists():
        n += 1
    folder = base / str(n)
    if echo:
        print(f"replaying {plan.run_id} ({len(plan.schedule.events)} events) into {folder}")
    rec = run_one(plan, folder, start_delay_s=start_delay_s)
    if rec is None:
        raise SafenavError(f"the replay's stack did not start; see {folder / 'logs'}")
    doc = {"plan": plan.model_dump(mode="json"), "original": original, "replay": rec}
    atomic_write_json(folder / "replay.json", doc)
    if echo:
        for what, r in (("original", original), ("replay", rec)):
            if r is None:
                print(f"  {what:8}: (not finished)")
                continue
            h = r.get("min_true_h_m")
            print(
                f"  {what:8}: {r['outcome']}, min true h"
                f" {'—' if h is None else f'{h * 1e3:.0f} mm'},"
                f" violation {'yes' if r.get('true_violation') else 'no'},"
                f" max command gap {r.get('max_cmd_gap_s', 0):.2f} s"
            )
    return doc


def main(
    scenarios: Sequence[str],
    out: Path,
    *,
    runs: int | None = None,
    configs: Sequence[str] | None = None,
    schedule: str | None = None,
    kinds: Sequence[str] | None = None,
    events: Sequence[int] | None = None,
    start_delay_s: float = networked.START_DELAY_S,
    replay_run: str | None = None,
    reanalyse_only: bool = False,
) -> dict[str, Any]:
    """``safenav experiment chaos``: default the three certified scenarios. A Ctrl-C, or a
    SIGTERM (which the CLI takes as one), stops the run under way (its processes stopped,
    what it paused continued); the campaign resumes where it stopped. ``reanalyse_only``: no run;
    the records in ``out`` get their (Z)-at-delivery analysis again and the tables and
    the figure are rewritten."""
    if reanalyse_only:
        changed = reanalyse(out)
        recs = monte_carlo.read_runs(out / "runs.jsonl")
        names = {str(r.get("scenario")) for r in recs}
        configs_seen = sorted({str(r.get("config")) for r in recs})
        sys.stdout.write(f"chaos: {changed} of {len(recs)} records reanalysed in {out}\n")
        return write_results(out, scn_names=names, configs=configs_seen, figure=True)
    if replay_run is not None:
        if scenarios or runs is not None or schedule is not None:
            raise ConfigError(
                "takes no scenario, --runs or --schedule: the run's own are used",
                field="--replay",
            )
        return replay(replay_run, out, start_delay_s=start_delay_s)
    paths = [scenario_path(s) for s in (scenarios or DEFAULT_SCENARIOS)]
    ev = tuple(events) if events is not None else DEFAULT_EVENTS
    if len(ev) != 2:
        raise ConfigError("needs MIN MAX", field="--events", value=list(ev))
    return campaign(
        paths,
        out,
        runs=DEFAULT_RUNS if runs is None else runs,
        configs=configs,
        schedule=schedule,
        kinds=kinds,
        events=(int(ev[0]), int(ev[1])),
        start_delay_s=start_delay_s,
    )
