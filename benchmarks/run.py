"""Run every benchmark; each prints its table and writes ``<out>/<name>.json``."""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarks import (
    bench_field,
    bench_filter,
    bench_fleet,
    bench_fleet_interaction,
    bench_sources,
    bench_stack,
    bench_step,
    bench_zones,
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("out/benchmarks"))
    args = ap.parse_args(argv)
    for name, mod in (
        ("field", bench_field),
        ("filter", bench_filter),
        ("step", bench_step),
        ("stack", bench_stack),
        ("zones", bench_zones),
        ("fleet", bench_fleet),
        ("fleet_interaction", bench_fleet_interaction),
        ("sources", bench_sources),
    ):
        print(f"\n=== {name} ===", flush=True)
        mod.main(["--out", str(args.out / f"{name}.json")])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
