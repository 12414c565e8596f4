"""``safenav localization analyze``: argument parsing and output only.

Prints a warning for every reason not to trust the recommended ε
(:mod:`safenav.localization.trust`: too few pairs, too few of the poses paired, identical
inputs, a rotation the data do not determine or a rotation / offset beyond the bounds
given), each with what would make the figure trustworthy; ``--strict`` then exits 1.
Writes to ``--out DIR``: ``results.json`` (statistics, ε, ``warnings``, ``trusted``),
``error_series.csv`` (columns ``t_s, ex_m, ey_m``; the input of the simulator's ``replay`` and
``fitted_ou`` error models) and ``localization.png`` (the figure).
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from safenav.errors import SafenavError, TrajectoryError
from safenav.io import atomic_write_json, atomic_write_text
from safenav.localization.analysis import (
    DEFAULT_LEVELS_M,
    DUPLICATE_RULE,
    Analysis,
    analyze,
    duplicate_stamps,
)
from safenav.localization.plot import plot_analysis
from safenav.localization.readers import read_trajectory
from safenav.localization.stats import EpsilonRule
from safenav.localization.trust import Limits, TrustWarning, check

log = logging.getLogger(__name__)


def _levels(text: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"levels must be numbers in m, e.g. 0.1,0.15: {text!r}"
        ) from None
    if any(not v >= 0 for v in vals):
        raise argparse.ArgumentTypeError(f"levels must be ≥ 0 m: {text!r}")
    return vals


def build_parser(prog: str = "safenav localization") -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description="Measure localization error and bound ε.")
    sub = ap.add_subparsers(dest="action", required=True)
    an = sub.add_parser("analyze", help="estimate vs reference: error statistics and ε")
    an.add_argument("--estimate", required=True, help="the localization estimate (file or bag)")
    an.add_argument("--reference", required=True, help="ground truth (file or bag)")
    an.add_argument(
        "--format",
        choices=["tum", "csv", "bag"],
        default=None,
        help="input format of both files (default: from the file name)",
    )
    an.add_argument("--topic", default=None, help="bag topic of the estimate")
    an.add_argument(
        "--reference-topic", default=None, help="bag topic of the reference (default: --topic)"
    )
    an.add_argument(
        "--max-diff",
        type=float,
        default=0.01,
        metavar="S",
        help="max time difference for association, s (default 0.01)",
    )
    an.add_argument(
        "--align",
        choices=["se2", "se3", "none"],
        default="se2",
        help="Umeyama alignment of the estimate onto the reference (default se2)",
    )
    an.add_argument("--scale", action="store_true", help="also correct the scale (Sim(2)/Sim(3))")
    g = an.add_mutually_exclusive_group()
    g.add_argument(
        "--quantile",
        type=float,
        default=None,
        metavar="Q",
        help="ε from this quantile of ‖e‖, 0 < Q ≤ 1",
    )
    g.add_argument("--max", action="store_true", help="ε from the maximum of ‖e‖ (default)")
    an.add_argument("--margin-m", type=float, default=0.0, metavar="M", help="added to ε, m")
    an.add_argument(
        "--vmax-mps", type=float, default=0.0, metavar="V", help="max speed, m/s: adds V·L to ε"
    )
    an.add_argument(
        "--latency-s", type=float, default=0.0, metavar="L", help="age of the estimate when used, s"
    )
    an.add_argument(
        "--round-m",
        type=float,
        default=0.01,
        help="round ε up to a multiple of this, m (0: no rounding; default 0.01)",
    )
    an.add_argument(
        "--levels",
        type=_levels,
        default=DEFAULT_LEVELS_M,
        help="report the fraction above these errors, m (default 0.1,0.15,0.25)",
    )
    an.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="write results.json, error_series.csv, localization.png here",
    )
    tr = an.add_argument_group(
        "when not to trust ε (safenav.localization.trust): each failed check is a warning"
    )
    tr.add_argument(
        "--strict", action="store_true", help="exit 1 when a check warns (default: exit 0)"
    )
    d = Limits()
    tr.add_argument(
        "--min-pairs",
        type=int,
        default=d.min_pairs,
        help=f"warn below this many associated pairs (default {d.min_pairs})",
    )
    tr.add_argument(
        "--min-paired-fraction",
        type=float,
        default=d.min_paired_fraction,
        help="warn when a smaller fraction of the shorter trajectory's poses pair up"
        f" (default {d.min_paired_fraction})",
    )
    tr.add_argument(
        "--max-rotation-se-deg",
        type=float,
        default=d.max_rotation_se_deg,
        help="warn when the fitted rotation's standard error exceeds this, deg"
        f" (default {d.max_rotation_se_deg})",
    )
    tr.add_argument(
        "--max-rotation-deg",
        type=float,
        default=None,
        help="warn when the fitted rotation exceeds this, deg (both in one frame;"
        " default: no bound)",
    )
    tr.add_argument(
        "--max-offset-m",
        type=float,
        default=None,
        help="warn when the fitted translation exceeds this, m (both in one frame;"
        " default: no bound)",
    )
    return ap


def report(a: Analysis) -> str:
    """The text the command prints."""
    s, e = a.stats, a.epsilon
    lines = [
        f"reference: {a.reference.source} ({len(a.reference)} poses)",
        f"estimate:  {a.estimate.source} ({len(a.estimate)} poses)",
        *(f"note: {n}" for n in dict.fromkeys((*a.reference.notes, *a.estimate.notes))),
    ]
    met = False
    for name, tr in (("reference", a.reference), ("estimate", a.estimate)):
        d = duplicate_stamps(tr)
        if d["count"]:
            met = True
            at = ", ".join(f"{f['where']} (t = {f['t_s']:.6f})" for f in d["first"])
            rest = d["count"] - len(d["first"])
            more = f" and {rest} more" if rest else ""
            lines.append(f"{name}: {d['count']} repeated timestamp(s) at {at}{more}")
    if met:
        lines.append(f"  each repeated pose is {DUPLICATE_RULE}")
    lines += [
        f"associated pairs: {s.n} (max time difference {a.association.max_diff_s:g} s)",
        f"alignment: {a.alignment.describe()}",
        f"position error ({'planar x, y' if a.planar else 'x, y, z'}) [m]:",
        f"  rmse {s.rmse_m:.4f}  mean {s.mean_m:.4f}  median {s.median_m:.4f}  std {s.std_m:.4f}",
        f"  p95  {s.p95_m:.4f}  p99  {s.p99_m:.4f}  max {s.max_m:.4f} "
        f"(at t = {s.t_max_s - a.t_s[0]:.2f} s)",
    ]
    for lv, f in s.fraction_above.items():
        lines.append(f"  above {lv:g} m: {100 * f:.1f} % of the time")
    lines.append(f"recommended epsilon: {e.epsilon_m:g} m  ({e.rule}; raw {e.raw_m:.4f} m)")
    return "\n".join(lines)


def write_outputs(
    a: Analysis,
    out: Path,
    levels_m: tuple[float, ...],
    warnings: Sequence[TrustWarning] = (),
) -> None:
    """``results.json`` (with the ``warnings`` and whether the figure is ``trusted``),
    ``error_series.csv`` and ``localization.png`` in ``out``."""
    doc = {**a.results(), "warnings": [w.as_dict() for w in warnings], "trusted": not warnings}
    atomic_write_json(out / "results.json", doc)
    t = a.t_s - a.t_s[0]
    # The series feeds the simulator, which needs strictly increasing times: of pairs at
    # one time (repeated timestamps) the last is written.
    last = np.append(np.diff(t) > 0, True)
    rows = "\n".join(
        f"{ti:.6f},{ex:.6f},{ey:.6f}"
        for ti, ex, ey in zip(t[last], a.error_m[last, 0], a.error_m[last, 1], strict=True)
    )
    atomic_write_text(out / "error_series.csv", "t_s,ex_m,ey_m\n" + rows + "\n")
    plot_analysis(a, out / "localization.png", levels_m=levels_m)


def localization_main(argv: list[str] | None = None) -> int:
    """Run ``safenav localization <action> …``; ``argv`` starts at the action.

    Returns 0 on success, 2 on a user-fixable error (printed as one line).
    """
    args = build_parser().parse_args(argv)
    try:
        if args.max_diff < 0 or not np.isfinite(args.max_diff):
            raise TrajectoryError(f"--max-diff must be a finite time ≥ 0 s (got {args.max_diff})")
        limits = Limits(
            min_pairs=args.min_pairs,
            min_paired_fraction=args.min_paired_fraction,
            max_rotation_se_deg=args.max_rotation_se_deg,
            max_rotation_deg=args.max_rotation_deg,
            max_offset_m=args.max_offset_m,
        )
        rule = EpsilonRule(
            quantile=args.quantile,
            margin_m=args.margin_m,
            v_max_mps=args.vmax_mps,
            latency_s=args.latency_s,
            round_to_m=args.round_m,
        )
        est = read_trajectory(args.estimate, args.format, args.topic)
        ref = read_trajectory(args.reference, args.format, args.reference_topic or args.topic)
        a = analyze(
            ref,
            est,
            max_diff_s=args.max_diff,
            align_mode=args.align,
            with_scale=args.scale,
            rule=rule,
            levels_m=args.levels,
        )
        print(report(a))
        warnings = check(a, limits)
        for w in warnings:
            print(f"warning: do not trust this epsilon: {w.text()}")
        if args.out is not None:
            out = Path(args.out)
            write_outputs(a, out, tuple(args.levels), warnings)
            print(
                f"wrote {out / 'results.json'}, {out / 'error_series.csv'}, "
                f"{out / 'localization.png'}"
            )
    except SafenavError as exc:
        print(f"safenav: error: {exc}", file=sys.stderr)
        return 2
    if warnings and args.strict:
        print(f"safenav: {len(warnings)} warning(s) with --strict", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(localization_main())
