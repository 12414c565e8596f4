"""Replaying safenav's own recordings as they are: every filter step again, on its inputs.

A recording of the stack (``safenav up --record FILE.mcap``: :mod:`services.recorder`)
holds, besides the messages' ROS forms, what the filter used at every step:

- ``/safenav/<r>/filter/step`` (:class:`~safenav.messages.FilterStep`): the estimate and
  its age, the reference, the measured velocity and its age, the field version and how many fields
  the node had swapped in, and the rule that applied;
- ``/safenav/<r>/filter/status/config``: the configuration the filter reports it runs
  (FilterConfig's keys and the plant), JSON, latched;
- ``/safenav/<site>/field`` and ``…/field/delta``: the fields' bytes (recording only);
- ``/map``: the map (the field's base as an OccupancyGrid, transient local).

:func:`replay_recording` rebuilds the filter from the recorded configuration (the one
builder, ``build_filter``; ``--config``, ``--scenario`` or the filter flags replace it:
then the replay shows what *another* filter would have done with the same inputs),
swaps in the recorded field wherever the node did (where ``field_swaps`` changes: each
swap is a ``set_field``, which also resets the braking check's certificate), runs
every step that ran with its recorded arguments, in order, applies the node's rules
(no step: u = 0; an invalid result: u = 0), and compares each command with the
recorded u_safe (paired by stamp: a step's stamp is its command's).

**How exact, and why.** The step's arguments travel as float64 end to end (msgpack on
the bus, CDR float64 in the recording), the fields as their checksummed bytes, the
configuration as JSON (Python writes a float's shortest repr, which reads back as the
same float), and the filter's state between steps is the field and the braking
certificate, both reproduced: the same code gives the same command, bit for bit
(measured: a difference of 0 at every step, tests/app/test_replay_recorded.py). The
1e-9 m/s the tests allow is for another machine's compiled kernel (numba may fuse
operations differently). A step the recording lacks (a recorder started late) breaks
the chain of certificates: the steps after it are still compared and the report says
how many differ.
"""

from __future__ import annotations

import json
import math
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.replay.core import ReplayReport
from robot.safety_filter.build import build_filter
from robot.safety_filter.config import FilterConfig, SafetyFilterConfig
from robot.safety_filter.rcbf import SolveStatus
from safenav.errors import ConfigError, TrajectoryError
from safenav.field import DistanceField
from safenav.maps import OccupancyMap
from safenav.messages import NEIGHBOUR_ROW
from safenav.plantspec import FirstOrderLagSpec, SingleIntegratorSpec
from safenav.ros2 import channels, convert
from safenav.ros2.bag import Bag, BagMessage, open_bag
from safenav.topics import PREFIX, Topics

_BAD = (SolveStatus.INVALID_INPUT, SolveStatus.SOLVER_ERROR, SolveStatus.INFEASIBLE)
_STEP = re.compile(rf"^/{PREFIX}/([^/]+)/{Topics.filter_step.suffix}$")
#: A replayed command matches the recorded one within this, m/s.
MATCH_MPS = 1e-9


def robots(bag: Bag) -> list[str]:
    """The robots whose filter steps the bag holds (a recording of the stack), sorted."""
    return sorted(
        m.group(1)
        for t, ty in bag.topics.items()
        if (m := _STEP.match(t)) and ty == channels.FILTER_STEP
    )


def is_recording(path: str | Path) -> bool:
    """Whether ``path`` is a recording of the stack (it holds the filter's steps)."""
    return bool(robots(open_bag(path)))


@dataclass
class _Recorded:
    """What the replay reads from a recording of one robot."""

    steps: list[tuple[int, Any]] = field(default_factory=list)
    commands: dict[int, list[tuple[float, float]]] = field(default_factory=dict)
    configs: list[dict[str, Any]] = field(default_factory=list)
    fields: dict[int, Any] = field(default_factory=dict)
    deltas: dict[int, Any] = field(default_factory=dict)
    grid: Any | None = None
    _decoded: dict[int, DistanceField] = field(default_factory=dict)

    def field(self, version: int) -> DistanceField:
        """The whole field of ``version``, decoded once (its checksums verified)."""
        if version not in self._decoded:
            self._decoded[version] = DistanceField.from_bytes(bytes(self.fields[version].data))
        return self._decoded[version]


def _read(bag: Bag, robot: str) -> _Recorded:
    t, site = Topics(robot), "/" + Topics(robot).site_base
    names = {
        "step": "/" + t.filter_step,
        "cmd": "/" + t.cmd_safe,
        "config": f"/{t.filter_status}/config",
        "field": f"{site}/{Topics.field.suffix}",
        "delta": f"{site}/{Topics.field_delta.suffix}",
        "map": channels.MAP_TOPIC,
    }
    rec = _Recorded()
    cmds: dict[int, list[tuple[float, float]]] = defaultdict(list)
    msgs: list[BagMessage] = list(bag.messages([n for n in names.values() if n in bag.topics]))
    for m in msgs:
        if m.topic == names["step"]:
            rec.steps.append((_stamp_ns(m.msg), m.msg))
        elif m.topic == names["cmd"]:
            cmds[_stamp_ns(m.msg)].append(
                (float(m.msg.twist.linear.x), float(m.msg.twist.linear.y))
            )
        elif m.topic == names["config"]:
            rec.configs.append(json.loads(m.msg.data))
        elif m.topic == names["field"]:
            rec.fields.setdefault(int(m.msg.version), m.msg)
        elif m.topic == names["delta"]:
            rec.deltas.setdefault(int(m.msg.version), m.msg)
        elif m.topic == names["map"] and m.msgtype == channels.GRID and rec.grid is None:
            rec.grid = m.msg
    rec.commands = dict(cmds)
    rec.steps.sort(key=lambda s: (s[0], int(s[1].command_seq)))
    return rec


def _stamp_ns(msg: Any) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def recorded_filter(
    configs: list[dict[str, Any]], source: str
) -> tuple[FilterConfig, SingleIntegratorSpec | FirstOrderLagSpec]:
    """The filter and plant a recorded configuration describes (the last one recorded:
    the node reports one for its whole run); ConfigError naming the recording."""
    if not configs:
        raise ConfigError(
            "the recording has no filter configuration (…/filter/status/config): give the"
            " filter with --config or --scenario",
            source=source,
        )
    cfg = configs[-1]
    plant = {k.removeprefix("plant_"): v for k, v in cfg.items() if k.startswith("plant_")}
    data = {k: v for k, v in cfg.items() if not k.startswith("plant_")}
    # the footprint and the sources are reported in words (FilterConfig.filter_values): a
    # filter that had them is not rebuilt from its status (nor are the readings recorded)
    words = {k: data.pop(k) for k in ("footprint", "sources") if k in data}
    shaped = {k: v for k, v in words.items() if v is not None}
    if shaped:
        said = ", ".join(f"{k} {v}" for k, v in shaped.items())
        raise ConfigError(
            f"the recorded filter had {said}, which its status reports only in words: give"
            " the filter with --config or --scenario",
            source=source,
        )
    node = SafetyFilterConfig.from_dict({**data, "plant": plant}, source=f"{source} (recorded)")
    return node.filter, node.plant


def _field_of(rec: _Recorded, version: int, source: str) -> DistanceField:
    """The field the node used at ``version``: a whole field, or a zone delta on the base
    it names (by content: ``DistanceField.checksum``, as the node matches it)."""
    if version in rec.fields:
        return rec.field(version)
    d = rec.deltas.get(version)
    if d is None:
        raise TrajectoryError(f"{source}: the steps used field v{version}, not in the recording")
    for v in rec.fields:
        base = rec.field(v).base_field
        if base.checksum == d.base_checksum:
            return base.with_zone_delta(bytes(d.data))
    raise TrajectoryError(f"{source}: field v{version} is a zone delta on a base not recorded")


def _map(rec: _Recorded, field_: DistanceField | None) -> OccupancyMap:
    """For the figure: the obstacles of the last field the filter used (map ∪ zones), else
    the recorded /map."""
    if field_ is not None:
        occupied = np.asarray(field_.distance_grid <= 0.0)
        return OccupancyMap(occupied, field_.resolution, field_.origin)
    if rec.grid is not None:
        m = convert.map_from_ros(rec.grid)
        return OccupancyMap(convert.occupancy_grid(m), m.resolution_m, (m.origin[0], m.origin[1]))
    return OccupancyMap(np.zeros((1, 1), dtype=bool), 1.0, (0.0, 0.0))


def replay_recording(
    path: str | Path,
    *,
    robot: str | None = None,
    filter_: tuple[FilterConfig, SingleIntegratorSpec | FirstOrderLagSpec] | None = None,
    threshold_mps: float = 0.01,
) -> tuple[ReplayReport, OccupancyMap]:
    """Every step of ``robot``'s filter again (see the module docstring); ``filter_``
    replaces the recorded filter (a what-if). Raises TrajectoryError / ConfigError naming
    the recording."""
    bag = open_bag(path)
    src = str(bag.path)
    found = robots(bag)
    if not found:
        raise TrajectoryError(f"{src}: not a recording of the stack (no …/filter/step)")
    if robot is None and len(found) > 1:
        raise ConfigError(f"robots in the recording: {', '.join(found)}", field="--robot")
    robot = robot or found[0]
    if robot not in found:
        raise ConfigError(
            f"no filter steps of this robot; robots in the recording: {', '.join(found)}",
            source=src, field="--robot", value=robot,
        )  # fmt: skip
    rec = _read(bag, robot)
    recorded = filter_ is None
    cfg, plant = recorded_filter(rec.configs, src) if filter_ is None else filter_
    ages = [float(s.pose_age_s) for _, s in rec.steps if s.stepped]
    core = build_filter(cfg, plant, max_pose_age_s=max(ages, default=0.0))
    t, ref = Topics(robot), "/" + Topics(robot).cmd_ref
    rep = ReplayReport(
        src, "/" + t.pose_estimate, ref, "the recorded fields", threshold_mps=threshold_mps,
        pose_source=f"the filter's own inputs (/{t.filter_step})",
        cmd_source="the references the filter was given",
    )  # fmt: skip
    counts = {"steps": len(rec.steps), "stepped": 0, "no_step": 0, "invalid": 0,
              "stale_velocity": 0, "paired": 0, "differ": 0, "field_swaps": 0}  # fmt: skip
    swaps, field_in_use = -1, None
    diffs: list[float] = []
    taken: dict[int, int] = defaultdict(int)
    for ts, s in rec.steps:
        if int(s.field_swaps) != swaps and int(s.field_version) >= 0:
            field_in_use = _field_of(rec, int(s.field_version), src)
            core.set_field(field_in_use)
            swaps = int(s.field_swaps)
            counts["field_swaps"] += 1
        u, h = _step(core, s, counts)
        k = taken[ts]
        taken[ts] += 1
        got = rec.commands.get(ts, [])
        if k < len(got):
            counts["paired"] += 1
            d = math.hypot(u[0] - got[k][0], u[1] - got[k][1])
            diffs.append(d)
            counts["differ"] += d > MATCH_MPS
        if s.stepped:
            rep.t_s.append(ts * 1e-9)
            rep.xy_m.append((float(s.x_m), float(s.y_m)))
            rep.u_ref.append((float(s.ref_vx_mps), float(s.ref_vy_mps)))
            rep.u_safe.append(u)
            rep.h_m.append(h)
    rep.poses_xy_m = list(rep.xy_m)
    rep.counts = {
        "commands": counts["steps"], "poses": counts["stepped"], "no_pose": counts["no_step"],
        "stale_pose": 0, "invalid": counts["invalid"], "stale_velocity": counts["stale_velocity"],
    }  # fmt: skip
    rep.recorded = {
        "robot": robot,
        "filter": "the recording's" if recorded else "given (--config / --scenario / flags)",
        "filter_label": cfg.label(),
        **counts,
        "commands_recorded": sum(len(v) for v in rec.commands.values()),
        "max_abs_diff_mps": max(diffs, default=0.0),
        "match_mps": MATCH_MPS,
    }
    rep.map_check = {"poses": len(rep.xy_m), "checked": False, "checked_with": "recorded fields"}
    rep.notes = [*bag.notes(), _summary(rep.recorded)]
    return rep, _map(rec, field_in_use)


def _step(core: Any, s: Any, counts: dict[str, int]) -> tuple[tuple[float, float], float]:
    """One recorded step's command again (the node's rules), and h."""
    if not s.stepped:
        counts["no_step"] += 1
        return (0.0, 0.0), math.nan
    counts["stepped"] += 1
    v_now = (float(s.v_now_vx_mps), float(s.v_now_vy_mps)) if s.has_v_now else None
    if core.needs_velocity and v_now is None:  # another filter than the recorded one
        counts["stale_velocity"] += 1
        return (0.0, 0.0), math.nan
    rows = np.asarray(getattr(s, "neighbours", ()), dtype=float).reshape(-1, NEIGHBOUR_ROW)
    res = core.step(
        float(s.x_m), float(s.y_m), (float(s.ref_vx_mps), float(s.ref_vy_mps)),
        pose_age_s=float(s.pose_age_s), v_now=v_now,
        v_now_age_s=float(s.v_now_age_s) if s.has_v_now else 0.0,
        neighbours=rows if len(rows) else None,
    )  # fmt: skip
    ux, uy = float(res.u[0]), float(res.u[1])
    h = float(res.h) if math.isfinite(res.h) else math.nan
    if res.status in _BAD or not (math.isfinite(ux) and math.isfinite(uy)):
        counts["invalid"] += 1
        return (0.0, 0.0), h
    return (ux, uy), h


def _summary(r: dict[str, Any]) -> str:
    """One line: what was replayed and how it compares with the recorded u_safe."""
    head = (
        f"a recording of the stack (robot {r['robot']}): {r['steps']} filter steps replayed with"
        f" {r['filter']} filter ({r['filter_label']}) on the recorded fields"
        f" ({r['field_swaps']} swap(s))"
    )
    if not r["paired"]:
        return head + "; no recorded u_safe to compare with"
    same = r["paired"] - r["differ"]
    return (
        f"{head}; {same} of {r['paired']} commands as recorded within {r['match_mps']:g} m/s"
        f" (max |Δu| {r['max_abs_diff_mps']:.3g} m/s)"
    )


__all__ = ["MATCH_MPS", "is_recording", "recorded_filter", "replay_recording", "robots"]
