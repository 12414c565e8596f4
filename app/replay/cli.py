"""``safenav replay BAG [--out DIR] [...]``: the command line of the replay.

:func:`run` replays (:func:`app.replay.core.replay`) and writes ``DIR/replay.json``
(:meth:`~app.replay.core.ReplayReport.to_json`) and ``DIR/replay.png``
(:func:`app.replay.figure.figure`). Every default of a flag is the one of
:class:`~app.replay.core.ReplayOptions` or :class:`FilterConfig`, read from there.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from app.replay import recorded
from app.replay.core import DEFAULT_FILTER, DEFAULT_POSE_TOPICS, ReplayOptions, replay
from app.replay.figure import figure
from app.replay.score import score
from app.replay.score import table as score_table
from app.replay.source_figure import figure as source_figure
from app.replay.sources import replay_sources
from robot.safety_filter.config import FilterConfig, SafetyFilterConfig
from safenav.errors import SafenavError
from safenav.io import atomic_write_json, atomic_write_text
from safenav.plantspec import SINGLE_INTEGRATOR, FirstOrderLagSpec, SingleIntegratorSpec
from safenav.runtime.config import add_flags, flag_values, load_yaml_mapping, model_flags


def run_sources(
    bag: str | Path,
    out: str | Path,
    opts: ReplayOptions,
    topics: list[str],
    window_s: tuple[float, float] | None,
) -> dict[str, Any]:
    """Replay against the bag's obstacle topics (:mod:`app.replay.sources`), score it when the
    obstacle window is known (``window_s``, or the bag folder's ``expected.yaml``), write
    ``out/replay.json``, ``out/replay.csv`` and ``out/replay.png``; return the JSON document."""
    rep, _occ = replay_sources(bag, opts, topics)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    doc = rep.to_json()
    if window_s is None:
        window_s = expected_window(Path(bag))
    if window_s is not None:
        doc["score"] = score(rep.rows, window_s)
    atomic_write_json(out / "replay.json", doc)
    atomic_write_text(out / "replay.csv", rep.csv_text())
    source_figure(rep, out / "replay.png", window_s)
    return doc


def expected_window(bag: Path) -> tuple[float, float] | None:
    """The obstacle window a bag folder's ``expected.yaml`` gives (the synthetic one's)."""
    p = (bag if bag.is_dir() else bag.parent) / "expected.yaml"
    if not p.is_file():
        return None
    w = load_yaml_mapping(p).get("obstacle_window_s")
    if not (isinstance(w, list) and len(w) == 2):
        raise SafenavError(f"{p}: obstacle_window_s must be [t_on, t_off]")
    return float(w[0]), float(w[1])


def run(
    bag: str | Path,
    out: str | Path,
    opts: ReplayOptions | None = None,
    *,
    robot: str | None = None,
    recorded_filter: bool = True,
) -> dict[str, Any]:
    """Replay, write ``out/replay.json`` and ``out/replay.png``; return the JSON document.

    A recording of the stack (:func:`app.replay.recorded.is_recording`) is replayed from its
    own filter steps, with its recorded filter unless ``recorded_filter`` is False (then
    ``opts``' filter: a what-if); ``robot`` picks one robot of a fleet's recording."""
    opts = opts if opts is not None else ReplayOptions()
    if recorded.is_recording(bag):
        own = None if recorded_filter else (opts.filter, opts.plant)
        rep, occ = recorded.replay_recording(
            bag, robot=robot, filter_=own, threshold_mps=opts.threshold_mps
        )
    else:
        rep, occ = replay(bag, opts)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    doc = rep.to_json()
    atomic_write_json(out / "replay.json", doc)
    figure(rep, occ, out / "replay.png")
    return doc


#: The default of every replay option: :class:`ReplayOptions`' own.
_DEFAULT = {f.name: f.default for f in dataclasses.fields(ReplayOptions)}
#: Filter flags of the replay: one per filter option (derived from its declaration; its help
#: names FilterConfig's default).
_FILTER_FLAGS = model_flags(FilterConfig)
#: Option flags: (flag, ReplayOptions field, help; ``{}`` is the field's default).
_OPTION_FLAGS = (
    ("--cmd-topic", "cmd_topic", "Twist/TwistStamped commands, or an Odometry topic: its "
     "measured velocity (default {})"),
    ("--map-frame", "map_frame", "default {}"),
    ("--odom-frame", "odom_frame", "default {}"),
    ("--base-frame", "base_frame", "default {}"),
    ("--pose-timeout", "pose_timeout_s", "max age of the localization (map→odom or the pose "
     "topic) at a command, s (default {})"),
    ("--odom-timeout", "odom_timeout_s", "max gap between odom→base samples interpolated "
     "across, s (default {})"),
    ("--min-map-coverage", "min_map_coverage", "refuse a map whose extent holds fewer of the "
     "poses than this fraction (default {})"),
    ("--max-in-obstacles", "max_in_obstacles", "refuse a map with more of the poses inside "
     "obstacles than this fraction (default {})"),
    ("--min-scan-fit", "min_scan_fit", "refuse a map that fewer of the LaserScan endpoints lie "
     "near (within --scan-tolerance of its obstacles), a fraction (default {})"),
    ("--scan-tolerance", "scan_tolerance_m", "a scan endpoint fits within this distance of the "
     "map's obstacles, m (default {})"),
)  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    """The argument parser; a flag not given leaves :class:`ReplayOptions`' default."""
    p = argparse.ArgumentParser(
        prog="safenav replay", description="Run the filter offline on a ROS 2 bag."
    )
    p.add_argument("bag", help="a bare .mcap file, or a rosbag2 folder (or its .db3)")
    p.add_argument("--out", default="out/replay", help="output folder (replay.json, replay.png)")
    p.add_argument("--map", dest="map_yaml", help="map_server YAML (default: /map in the bag)")
    p.add_argument(
        "--pose-topic",
        help="pose where TF has none (default: the first present of "
        f"{', '.join(DEFAULT_POSE_TOPICS)})",
    )
    p.add_argument("--no-tf", action="store_true", help="ignore /tf: poses from --pose-topic only")
    p.add_argument(
        "--time",
        dest="time_base",
        choices=("header", "log"),
        help="the one time base of the replay: the messages' header stamps or the bag's log"
        " times (default: header stamps where every topic used has them on one clock, else"
        " log times)",
    )
    for flag, name, what in _OPTION_FLAGS:
        kind = type(_DEFAULT[name])
        metavar = flag[2:].upper().replace("-", "_")
        p.add_argument(
            flag, dest=name, type=kind, metavar=metavar, help=what.format(_DEFAULT[name])
        )
    p.add_argument("--no-map-check", action="store_true", help="replay even on a map that fails")
    p.add_argument(
        "--obstacle-topic",
        action="append",
        default=[],
        metavar="TOPIC",
        help="a LaserScan, PointCloud2, nav2_msgs/Costmap or OccupancyGrid topic of the bag:"
        " one of the filter's obstacle sources (repeat for several); without a map or a pose"
        " the filter runs against them alone, in the robot's frame; writes replay.csv too",
    )
    p.add_argument(
        "--expect-stop",
        nargs=2,
        type=float,
        default=None,
        metavar=("T_ON", "T_OFF"),
        help="with --obstacle-topic: score the replay as collision_monitor's tests do, the"
        " obstacle present from T_ON to T_OFF (s since the bag's first message; default the"
        " bag folder's expected.yaml, if any)",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--config", help="the filter node's config YAML (robot.safety_filter.config): its filter"
    )
    src.add_argument("--scenario", help="a scenario (file or shipped name): its filter and plant")
    p.add_argument(
        "--robot",
        help="a recording of a fleet (safenav up --record): the robot whose filter to replay",
    )
    p.add_argument(
        "--scan-topic",
        help="LaserScan topic of the map check (default: /scan, else the first LaserScan)",
    )
    p.add_argument(
        "--odom-topic",
        help="Odometry topic of the base's velocity, when an option reads it (default: the first)",
    )
    add_flags(p.add_argument_group("filter (each overrides the config)"), _FILTER_FLAGS)
    return p


def filter_from_args(
    args: argparse.Namespace,
) -> tuple[FilterConfig, SingleIntegratorSpec | FirstOrderLagSpec]:
    """The filter and plant the replay runs: ``--config`` or ``--scenario``, then the flags."""
    from sim.scenario import load_scenario, scenario_path  # noqa: PLC0415

    flags = flag_values(args, _FILTER_FLAGS)
    if args.config:
        base = SafetyFilterConfig.from_dict(load_yaml_mapping(args.config), source=args.config)
        data, plant = base.filter.model_dump(), base.plant
    elif args.scenario:
        scn = load_scenario(scenario_path(args.scenario))
        data, plant = scn.filter.model_dump(), scn.plant
    else:
        data, plant = DEFAULT_FILTER.model_dump(), SINGLE_INTEGRATOR
    cfg = FilterConfig.from_dict({**data, **flags}, source="command line" if flags else None)
    return cfg, plant


def _is_recording(bag: str) -> bool:
    """Whether ``bag`` is a recording of the stack; False for a bag that cannot be read (the
    replay then says what is wrong with it)."""
    try:
        return recorded.is_recording(bag)
    except SafenavError:
        return False


def _map_line(doc: dict[str, Any]) -> str:
    """``map: SOURCE — checked …: the figures``."""
    mc = doc["map_check"]
    if not mc.get("poses"):
        return f"map: {doc['map']}"
    head = "checked" if mc["checked"] else "not checked (--no-map-check)"
    figs = [
        f"{100 * mc['in_map_fraction']:.1f} % of the poses within its extent",
        f"{100 * mc['in_obstacles_fraction']:.1f} % inside obstacles",
    ]
    if mc["scan"] is not None:
        sc = mc["scan"]
        figs.append(
            f"scan fit {100 * sc['fit']:.1f} % ({sc['topic']}: {sc['endpoints']} endpoints of"
            f" {sc['scans']} scans within {sc['tolerance_m']:g} m of its obstacles)"
        )
    return f"map: {doc['map']}, {head} ({mc['checked_with']}): {', '.join(figs)}"


def main(argv: Sequence[str] | None = None) -> int:
    """``safenav replay BAG [--out DIR] [...]``; prints a summary, returns 0 (2 on error)."""
    args = build_parser().parse_args(list(argv) if argv is not None else None)
    given: dict[str, Any] = {name: getattr(args, name) for _f, name, _h in _OPTION_FLAGS}
    given |= {
        "pose_topic": args.pose_topic,
        "odom_topic": args.odom_topic,
        "scan_topic": args.scan_topic,
        "map_yaml": Path(args.map_yaml) if args.map_yaml else None,
        "use_tf": False if args.no_tf else None,
        "check_map": False if args.no_map_check else None,
        "time_base": args.time_base,
    }
    try:
        cfg, plant = filter_from_args(args)
        given_filter = bool(args.config or args.scenario or flag_values(args, _FILTER_FLAGS))
        own = _is_recording(args.bag)
        if cfg.plant_options() and not (args.config or args.scenario) and not own:
            print(
                f"safenav replay: note: {' / '.join(cfg.plant_options())} model the base's"
                " dynamics; without --config or --scenario the base is the single integrator"
            )
        opts = ReplayOptions(
            filter=cfg, plant=plant, **{k: v for k, v in given.items() if v is not None}
        )
        if args.obstacle_topic:
            window = (
                None if args.expect_stop is None else (args.expect_stop[0], args.expect_stop[1])
            )
            doc = run_sources(args.bag, args.out, opts, args.obstacle_topic, window)
            return _print_sources(doc, Path(args.out))
        doc = run(args.bag, args.out, opts, robot=args.robot, recorded_filter=not given_filter)
    except SafenavError as exc:
        print(f"safenav replay: error: {' '.join(str(exc).split())}")
        return 2
    c = doc["counts"]
    for note in doc["notes"]:
        print(f"note: {note}")
    print(f"poses: {doc['pose_source']}; replayed: {doc['cmd_topic']} ({doc['cmd_source']})")
    if own:
        head = (
            f"{c['commands']} filter steps, {c['filtered']} ran the filter, {c['no_pose']} stopped"
            " before it (no field, a stale pose or velocity)"
        )
    else:
        print(_map_line(doc))
        head = (
            f"{c['commands']} messages, {c['filtered']} filtered, {c['stale_pose']} with a stale"
            f" pose, {c['no_pose']} without a pose"
        )
    print(
        f"{head}; {c['changed']} changed ({100 * doc['changed_fraction']:.1f} %), max change"
        f" {doc['max_change_mps']:.3f} m/s, min h(x̂)"
        f" {doc['min_h_m'] if doc['min_h_m'] is None else round(doc['min_h_m'], 3)} m"
        f" -> {Path(args.out) / 'replay.json'}"
    )
    return 0


def _print_sources(doc: dict[str, Any], out: Path) -> int:
    srcs = ", ".join(f"{s['topic']} ({s['kind']}, {s['messages']})" for s in doc["sources"])
    print(
        f"replayed {doc['cmd_topic']} against {srcs} in the {doc['frame']} frame; V {doc['v_max']}"
    )
    modes = ", ".join(f"{k} {v}" for k, v in sorted(doc["modes"].items()))
    print(f"{doc['counts']['filtered']} commands: {modes} -> {out / 'replay.csv'}")
    if "score" in doc:
        print(score_table(doc["score"]))
        print("passed" if doc["score"]["passed"] else "FAILED")
        return 0 if doc["score"]["passed"] else 1
    return 0
