"""The ``safenav`` command line: argument parsing only; work happens in the packages.

Every option of ``safenav experiment`` belongs to the experiments :data:`OPTION_FOR` names: one
given to another experiment is refused (it would be ignored), and values the experiment
validates (``--betas``) are checked before anything runs or prints. An option that a
subcommand does not know is reported with that subcommand's usage.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from safenav.errors import SafenavError
from safenav.procs import sigterm_interrupts
from services.live import DEFAULT_ADDRESS as DEFAULT_LIVE

#: What the top-level help says the command is.
DESCRIPTION = (
    "Safe navigation of networked robots under localization uncertainty: run the networked"
    " stack (up, view), the paper's experiments and campaigns (experiment), replay ROS 2"
    " recordings through the filter (replay), measure the localization error and its bound ε"
    " (localization), make development certificates (certs)."
)
#: The experiments each option of ``safenav experiment`` is for (its attribute: its value).
OPTION_FOR: dict[str, tuple[str, ...]] = {
    "betas": ("beta-sweep",),
    "configs": ("robot", "monte-carlo", "chaos", "unmapped"),
    "runs": ("monte-carlo", "chaos", "unmapped"),
    "schedule": ("chaos",),
    "kinds": ("chaos",),
    "events": ("chaos",),
    "replay": ("chaos",),
    "reanalyse": ("chaos",),
}


def _only_for(args: argparse.Namespace) -> None:
    """Refuse an option given to an experiment that would ignore it."""
    wrong = [k for k, names in OPTION_FOR.items() if getattr(args, k) is not None
             and args.name not in names]  # fmt: skip
    for k in wrong:
        names = OPTION_FOR[k]
        what = "experiment" if len(names) == 1 else "experiments"
        raise SafenavError(
            f"--{k}: for the {' / '.join(names)} {what} only (not {args.name}, which would ignore"
            " it)"
        )


def _experiment(args: argparse.Namespace) -> int:
    if args.scheduler and (args.name != "monte-carlo" or args.networked):
        raise SafenavError("--scheduler is for the in-process monte-carlo campaign only")
    _only_for(args)
    if args.name == "chaos":
        from app.chaos import campaign

        campaign.main(
            args.scenario,
            Path(args.out),
            runs=args.runs,
            configs=args.configs,
            schedule=args.schedule,
            kinds=args.kinds,
            events=args.events,
            start_delay_s=args.start_delay,
            replay_run=args.replay,
            reanalyse_only=bool(args.reanalyse),
        )
        return 0
    if len(args.scenario) > 1:
        raise SafenavError(f"{args.name} takes one scenario (got {len(args.scenario)})")
    args.scenario = args.scenario[0] if args.scenario else None
    if args.runs is None:
        args.runs = 50 if args.name == "unmapped" else 200
    if args.name == "beta-sweep":
        from sim.experiments import beta_sweep

        beta_sweep.main(args.scenario, Path(args.out), beta_sweep.checked_betas(args.betas))
        return 0
    if args.name == "robot":
        from sim.experiments import robot

        doc = robot.main(args.scenario, Path(args.out), args.configs)
        del doc
        return 0
    if args.name == "monte-carlo" and args.networked:
        from app import networked

        networked.main(
            args.scenario,
            Path(args.out),
            runs=args.runs,
            configs=args.configs,
            start_delay_s=args.start_delay,
            workers=args.workers,
        )
        return 0
    if args.name == "unmapped":
        from sim.experiments import unmapped

        unmapped.main(
            args.scenario,
            Path(args.out),
            runs=args.runs,
            workers=args.workers,
            configs=args.configs,
        )
        return 0
    if args.name == "monte-carlo":
        from sim.experiments import monte_carlo

        monte_carlo.main(
            args.scenario,
            Path(args.out),
            runs=args.runs,
            workers=args.workers,
            configs=args.configs,
            scheduler=args.scheduler,
        )
        return 0
    raise SafenavError(f"unknown experiment {args.name!r}")


def _up(args: argparse.Namespace) -> int:
    from app.up import exit_code, up

    doc = up(
        args.scenario,
        Path(args.out),
        secure=args.secure,
        record=args.record,
        robots=args.robots,
        live=args.live,
        aware=args.awareness,
    )
    return exit_code(doc)


def _view(args: argparse.Namespace) -> int:
    from app.view import view

    return view(Path(args.stack), router=args.router, tls_dir=args.tls_dir, live=args.live)


def _localization(args: argparse.Namespace) -> int:
    from safenav.localization.cli import localization_main

    return localization_main(args.rest)


def _warmup(_args: argparse.Namespace) -> int:
    from robot.safety_filter.warmup import main as warmup_main

    return warmup_main()


def _replay(args: argparse.Namespace) -> int:
    from app.replay.cli import main as replay_main

    return replay_main(args.rest)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="safenav", description=DESCRIPTION)
    ap.add_argument("--log-level", default="WARNING", help="logging level (default WARNING)")
    sub = ap.add_subparsers(dest="command", required=True)

    ex = sub.add_parser("experiment", help="reproduce one of the paper's experiments")
    ex.add_argument(
        "name",
        choices=["beta-sweep", "robot", "monte-carlo", "chaos", "unmapped"],
        help="which experiment",
    )
    ex.add_argument(
        "scenario", nargs="*", default=[], help="scenario YAML or shipped name (chaos: several)"
    )
    ex.add_argument("--out", default="out/experiment", help="output folder (results.json, PNGs)")
    ex.add_argument("--betas", type=float, nargs="+", default=None, help="override the β list")
    ex.add_argument(
        "--configs",
        nargs="+",
        default=None,
        help="filter configurations (robot, monte-carlo, chaos, unmapped)",
    )
    ex.add_argument(
        "--runs",
        type=int,
        default=None,
        help="seeds per configuration (monte-carlo, default 200; unmapped, 50) or per scenario"
        " (chaos, 34)",
    )
    ex.add_argument("--workers", type=int, default=2, help="worker processes (monte-carlo)")
    ex.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="monte-carlo: run on the Dask cluster of this scheduler (tcp://HOST:PORT or a"
        " scheduler file .json) instead of --workers processes",
    )
    ex.add_argument(
        "--networked",
        action="store_true",
        help="monte-carlo: every run is the whole stack as processes over Zenoh (one at a time),"
        " beside the in-process runs of the same seeds",
    )
    ex.add_argument(
        "--start-delay",
        type=float,
        default=10.0,
        help="networked, chaos: the run starts this long after the processes are spawned, s",
    )
    ex.add_argument(
        "--schedule",
        default=None,
        metavar="FILE_OR_NAME",
        help="chaos: this fixed fault schedule (YAML/JSON, or a shipped one's name) for every"
        " run, instead of one drawn from each run's seed",
    )
    ex.add_argument(
        "--kinds",
        nargs="+",
        default=None,
        help="chaos: the fault kinds a drawn schedule may use (default all: pause restart"
        " partition netem cpu_hog clock_step)",
    )
    ex.add_argument(
        "--events",
        type=int,
        nargs=2,
        default=None,
        metavar=("MIN", "MAX"),
        help="chaos: events per drawn schedule (default 2 4)",
    )
    ex.add_argument(
        "--replay",
        default=None,
        metavar="RUN",
        help="chaos: run a recorded run again exactly (its folder, or its id"
        " SCENARIO/CONFIG/seedNNNN in --out)",
    )
    ex.add_argument(
        "--reanalyse",
        action="store_true",
        default=None,
        help="chaos: no run; recompute the records' (Z)-at-delivery analysis in --out from"
        " their folders and rewrite results.json and the figure",
    )
    ex.set_defaults(func=_experiment, parser=ex)

    up = sub.add_parser("up", help="run the networked stack, one process per service")
    up.add_argument("scenario", nargs="?", default=None, help="scenario YAML or shipped name")
    up.add_argument("--out", default="out/up", help="output folder (results.json, run.png, logs/)")
    up.add_argument(
        "--secure",
        nargs="?",
        const="out/certs",
        default=None,
        metavar="CERT_DIR",
        help="mutual TLS + access control with the certificates in CERT_DIR"
        " (default out/certs; created if missing)",
    )
    up.add_argument(
        "--record", default=None, metavar="FILE.mcap", help="record every message to MCAP"
    )
    up.add_argument(
        "--live",
        nargs="?",
        const=DEFAULT_LIVE,
        default=None,
        metavar="HOST:PORT",
        help=f"serve the run live to Foxglove on ws://HOST:PORT (default {DEFAULT_LIVE})",
    )
    up.add_argument(
        "--robots",
        type=int,
        default=None,
        metavar="N",
        help="a fleet of N robots on free starts and goals (deterministic from the seed),"
        " one edge for all",
    )
    up.add_argument(
        "--no-awareness",
        dest="awareness",
        action="store_false",
        help="a fleet's robots do not see each other (for comparison; the output says so)",
    )
    up.set_defaults(func=_up, parser=up)

    vw = sub.add_parser(
        "view", help="serve a running stack live to Foxglove, attached through its router"
    )
    vw.add_argument(
        "stack",
        nargs="?",
        default="out/up",
        help="the running stack's output folder or its stack.json (default out/up)",
    )
    vw.add_argument("--router", default=None, metavar="ENDPOINT", help="the router's endpoint")
    vw.add_argument(
        "--tls-dir", default=None, metavar="DIR", help="certificates of a --secure stack"
    )
    vw.add_argument(
        "--live",
        default=DEFAULT_LIVE,
        metavar="HOST:PORT",
        help=f"serve on ws://HOST:PORT (default {DEFAULT_LIVE})",
    )
    vw.set_defaults(func=_view, parser=vw)

    loc = sub.add_parser(
        "localization",
        help="measure localization error against ground truth and recommend ε",
        add_help=False,
    )
    loc.add_argument("rest", nargs=argparse.REMAINDER, help="analyze --estimate F --reference F …")
    loc.set_defaults(func=_localization, parser=loc)

    wu = sub.add_parser(
        "warmup",
        help="compile the filter's kernels into numba's cache (once after pip install)",
    )
    wu.set_defaults(func=_warmup, parser=wu)

    rp = sub.add_parser(
        "replay",
        help="run the filter offline on a ROS 2 bag and report its changes",
        add_help=False,
    )
    rp.add_argument("rest", nargs=argparse.REMAINDER, help="BAG [--map YAML] [--out DIR] …")
    rp.set_defaults(func=_replay, parser=rp)

    ce = sub.add_parser("certs", help="development CA and per-service certificates", add_help=False)
    ce.add_argument(
        "rest", nargs=argparse.REMAINDER, help="init DIR [--host H] [--days N] [--force]"
    )
    ce.set_defaults(func=_certs, parser=ce)
    return ap


def _certs(args: argparse.Namespace) -> int:
    from safenav.security.certs import main as certs_main

    return certs_main(args.rest)


#: Subcommands whose arguments belong to their own parser (``--help`` included).
PASSTHROUGH = {"localization": _localization, "replay": _replay, "certs": _certs}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in PASSTHROUGH:
        return PASSTHROUGH[argv[0]](argparse.Namespace(rest=argv[1:]))
    ap = build_parser()
    args, extra = ap.parse_known_args(argv)
    if extra:  # with the subcommand's usage, not the top level's
        args.parser.error(f"unrecognized arguments: {' '.join(extra)}")
    logging.basicConfig(
        level=getattr(logging, str(args.log_level).upper(), logging.WARNING),
        format="%(asctime)s %(name)s %(levelname)s: %(message)s",
    )
    try:
        # SIGTERM (kill, docker stop, systemd) ends a command as Ctrl-C does: the stacks it
        # started are stopped and the results written, never left running as orphans
        with sigterm_interrupts():
            return int(args.func(args))
    except SafenavError as exc:
        print(f"safenav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("safenav: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
