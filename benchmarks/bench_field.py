"""Benchmark of safenav.field.DistanceField: build, single query, query_many, wire format.

References: ``scipy.ndimage.distance_transform_edt`` alone on the same grid
(build), ``scipy.interpolate.RegularGridInterpolator`` on the same field's
cell-centre distances (single query, linear, one point per call), and the
format-1 wire encoding (zlib 6 of the occupancy bits; decoding re-runs the
EDT) for ``to_bytes`` / ``from_bytes`` of the current format, with payload
sizes. Wire cases: 20 m and 100 m maps at 5 cm (structured and 5 % random
occupancy), the beta_sweep scenario's polygon field, and a 20 m map ∪
polygons union.

Transform comparison (``transforms`` in the JSON, printed first): on the
field's own input (the boundary vertices of the ``(ny+1)×(nx+1)`` lattice of
each 20 m / 100 m grid), scipy's feature transform (the reference), OpenCV's
``distanceTransform`` (exact mask: distances only) and
``distanceTransformWithLabels`` (5×5 mask, per-pixel labels), the ``edt``
package (distances only; 1 and 2 threads), and safenav's numba transform
(1 and 2 threads), all timed round-robin, each with its worst distance error
against scipy's and whether it gives the nearest feature; then the full
field build with the numba transform and with the scipy fallback. OpenCV and
``edt`` are optional (``pip install opencv-python-headless edt``): missing,
their columns are empty. Also the first build in a fresh process (numba
import and its cached kernels) and the polygon field of a few zones on the
100 m grid.

    python -m benchmarks.bench_field --out bench_field.json [--repeats N] [--quick]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.interpolate import RegularGridInterpolator

from safenav import field as field_mod
from safenav.field import DistanceField, _vertex_ft
from safenav.field import occupancy as field_occupancy
from safenav.io import atomic_write_json

RES_M = 0.05


def _grid(size_m: float, kind: str, seed: int = 0) -> np.ndarray:
    n = round(size_m / RES_M)
    rng = np.random.default_rng(seed)
    if kind == "random":
        return rng.random((n, n)) < 0.05
    # structured: walls every 2 m with doorways, plus boxes
    g = np.zeros((n, n), dtype=bool)
    step = round(2.0 / RES_M)
    for k in range(0, n, step):
        g[k : k + 2, :] = True
        g[:, k : k + 2] = True
        for m in range(step // 2, n, step):
            g[k : k + 2, m - 10 : m + 10] = False
            g[m - 10 : m + 10, k : k + 2] = False
    for _ in range(n // 20):
        i, j = rng.integers(0, n - 10, 2)
        g[i : i + 8, j : j + 6] = True
    return g


def _times(fn: Callable[[], object], repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q))


_GIVES = {
    "build": "full field build (numba transform)",
    "build_scipy": "full field build (scipy fallback, the previous build)",
    "scipy_edt_cells": "scipy EDT of the cell grid with indices (the README's reference)",
    "numba_column_pass": "numba pass 1: star bits, nearest seed per column",
    "numba_row_pass": "numba pass 2: nearest seed per row, codes",
}


def _lattice_seeds(g: np.ndarray) -> np.ndarray:
    """The field's seeds: vertices touching an occupied and a free (padded) cell."""
    pad = np.ones((g.shape[0] + 2, g.shape[1] + 2), dtype=bool)
    pad[1:-1, 1:-1] = g
    quad = (pad[:-1, :-1], pad[:-1, 1:], pad[1:, :-1], pad[1:, 1:])
    anyocc = quad[0] | quad[1] | quad[2] | quad[3]
    allocc = quad[0] & quad[1] & quad[2] & quad[3]
    out: np.ndarray = anyocc & ~allocc
    return out


def _transforms(seeds: np.ndarray, g: np.ndarray) -> dict[str, tuple[Callable[[], Any], str]]:
    """name -> (call, what it gives) on the lattice seeds (``g``: the cell grid)."""
    free8 = np.ascontiguousarray((~seeds).view(np.uint8))
    out: dict[str, tuple[Callable[[], Any], str]] = {
        "scipy": (
            lambda: ndimage.distance_transform_edt(
                ~seeds, return_distances=False, return_indices=True
            ),
            "exact features",
        ),
    }
    try:
        import cv2

        out["opencv"] = (
            lambda: cv2.distanceTransform(free8, cv2.DIST_L2, cv2.DIST_MASK_PRECISE),
            "exact distances only",
        )
        out["opencv_labels"] = (
            lambda: cv2.distanceTransformWithLabels(
                free8, cv2.DIST_L2, cv2.DIST_MASK_5, labelType=cv2.DIST_LABEL_PIXEL
            ),
            "approximate (5x5 mask) distances and features",
        )
    except ImportError:
        pass
    try:
        import edt

        out["edt"] = (lambda: edt.edt(free8, black_border=False, parallel=1), "distances only")
        out["edt_2threads"] = (
            lambda: edt.edt(free8, black_border=False, parallel=2),
            "distances only",
        )
    except ImportError:
        pass
    out["safenav_numba"] = (
        lambda: _vertex_ft.vertex_codes(g, threads=1),
        "exact features (scipy's, bit for bit) + star bits + codes",
    )
    out["safenav_numba_2threads"] = (
        lambda: _vertex_ft.vertex_codes(g, threads=2),
        "exact features (scipy's, bit for bit) + star bits + codes",
    )
    return out


def _dist_error_cells(name: str, res: Any, exact: np.ndarray, seeds: np.ndarray) -> float | None:
    """Worst |distance − exact| (cells) of a transform's output (features: of the feature)."""
    if name == "scipy" or name.startswith("safenav"):
        return 0.0  # safenav's codes are checked equal to the scipy path's separately
    if name == "opencv_labels":
        _, labels = res
        si, sj = np.nonzero(seeds)  # DIST_LABEL_PIXEL numbers the zero pixels in raster order
        if not np.array_equal(labels[si, sj], np.arange(1, len(si) + 1)):
            return None
        k = labels.ravel() - 1
        ii, jj = np.indices(seeds.shape)
        d = np.hypot(ii.ravel() - si[k], jj.ravel() - sj[k])
        return float(np.abs(d - exact.ravel()).max())
    return float(np.abs(np.asarray(res, dtype=np.float64) - exact).max())


def _numba_passes(g: np.ndarray) -> dict[str, Callable[[], Any]]:
    """The numba transform's two passes alone (one thread, buffers allocated once)."""
    ny, nx = g.shape
    pad = np.ones((ny + 2, nx + 2), dtype=np.uint8)
    pad[1:-1, 1:-1] = g
    stars = np.empty((ny + 1, nx + 1), dtype=np.uint8)
    rows = np.empty((ny + 1, nx + 1), dtype=np.int32)
    has = np.empty(nx + 1, dtype=np.bool_)
    codes = np.empty((ny + 1) * (nx + 1), dtype=np.int64)
    _vertex_ft._columns(pad, stars, rows, has, 0, nx + 1)
    return {
        "numba_column_pass": lambda: _vertex_ft._columns(pad, stars, rows, has, 0, nx + 1),
        "numba_row_pass": lambda: _vertex_ft._rows(rows, has, stars, codes, 0, ny + 1),
    }


def _bench_build(size_m: float, kind: str, repeats: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """(main-table row, transform comparison) for one grid; every timing round-robin."""
    g = _grid(size_m, kind)
    seeds = _lattice_seeds(g)
    exact = ndimage.distance_transform_edt(~seeds)
    methods = _transforms(seeds, g)

    def build() -> DistanceField:
        return DistanceField.from_occupancy(g, resolution=RES_M, origin=(0.0, 0.0))

    def build_scipy() -> DistanceField:
        real = field_occupancy._fast_vertex_codes
        field_occupancy._fast_vertex_codes = lambda: None  # type: ignore[assignment]
        try:
            return build()
        finally:
            field_occupancy._fast_vertex_codes = real

    calls: dict[str, Callable[[], Any]] = {k: v[0] for k, v in methods.items()}
    calls["build"] = build
    calls["build_scipy"] = build_scipy
    calls["scipy_edt_cells"] = lambda: ndimage.distance_transform_edt(~g, return_indices=True)
    calls.update(_numba_passes(g))
    errors = {k: _dist_error_cells(k, fn(), exact, seeds) for k, (fn, _) in methods.items()}
    identical = bool(
        np.array_equal(
            _vertex_ft.vertex_codes(g), field_occupancy._vertex_codes_scipy(g, g.shape[1] + 1)
        )
        and build().checksum == build_scipy().checksum
    )
    load0 = os.getloadavg()
    times: dict[str, list[float]] = {k: [] for k in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    load1 = os.getloadavg()
    ms = {k: (1e3 * _pct(v, 50), 1e3 * _pct(v, 99)) for k, v in times.items()}
    case = f"build {size_m:g} m {kind} {g.shape[0]}x{g.shape[1]}"
    row = {
        "case": case,
        "ours_p50_ms": ms["build"][0],
        "ours_p99_ms": ms["build"][1],
        "ref_p50_ms": ms["scipy_edt_cells"][0],
        "ref_p99_ms": ms["scipy_edt_cells"][1],
        "ratio_p50": ms["build"][0] / ms["scipy_edt_cells"][0],
    }
    comparison = {
        "case": case,
        "lattice": list(seeds.shape),
        "seeds": int(seeds.sum()),
        "repeats": repeats,
        "loadavg_1m_before_after": [load0[0], load1[0]],
        "numba_codes_identical_to_scipy": identical,
        "methods": {
            k: {
                "p50_ms": ms[k][0],
                "p99_ms": ms[k][1],
                "ratio_p50_vs_scipy": ms[k][0] / ms["scipy"][0],
                "gives": methods[k][1] if k in methods else _GIVES.get(k, ""),
                "max_distance_error_cells": errors.get(k),
            }
            for k in calls
        },
    }
    return row, comparison


def _print_transforms(comps: list[dict[str, Any]]) -> None:
    names = list(comps[0]["methods"])
    print(
        f"{'transform / build (p50 / p99 ms)':<26}"
        + "".join(f" {c['case'][6:22]:>19}" for c in comps)
    )
    for name in names:
        cells = []
        for c in comps:
            m = c["methods"].get(name)
            cells.append(f"{m['p50_ms']:>8.1f} / {m['p99_ms']:<8.1f}" if m else f"{'—':>19}")
        print(f"{name:<26}" + " ".join(cells))
    for c in comps:
        errs = {
            k: m["max_distance_error_cells"]
            for k, m in c["methods"].items()
            if m["max_distance_error_cells"]
        }
        print(
            f"{c['case']}: load {c['loadavg_1m_before_after'][0]:.2f} -> "
            f"{c['loadavg_1m_before_after'][1]:.2f}, numba codes identical to scipy: "
            f"{c['numba_codes_identical_to_scipy']}, distance errors (cells): {errs}"
        )


def _cold_build_s() -> float:
    """First occupancy build in a fresh process (imports and numba's cached kernels)."""
    code = (
        "import time; t0 = time.perf_counter(); import numpy as np; "
        "from safenav.field import DistanceField; "
        "DistanceField.from_occupancy(np.eye(8, dtype=bool), resolution=0.05, origin=(0, 0)); "
        "print(time.perf_counter() - t0)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=600
    )
    return float(out.stdout.strip().splitlines()[-1])


def _bench_zones(repeats: int) -> dict[str, Any]:
    import shapely

    rng = np.random.default_rng(3)
    zones = [
        shapely.box(x, y, x + float(w), y + float(h))
        for x, y, w, h in zip(
            *rng.uniform(5.0, 90.0, (2, 3)), *rng.uniform(1.0, 5.0, (2, 3)), strict=True
        )
    ]
    times = _times(
        lambda: DistanceField.from_polygons(
            zones, bounds=(0.0, 0.0, 100.0, 100.0), resolution=RES_M
        ),
        repeats,
    )
    return {
        "case": "build 100 m polygons (3 zones, 2000x2000)",
        "ours_p50_ms": 1e3 * _pct(times, 50),
        "ours_p99_ms": 1e3 * _pct(times, 99),
        "ref_p50_ms": None,
        "ref_p99_ms": None,
        "ratio_p50": None,
    }


def _bench_query(field: DistanceField, label: str, n: int) -> list[dict[str, Any]]:
    rng = np.random.default_rng(1)
    xmin, ymin, xmax, ymax = field.bounds
    xs = rng.uniform(xmin, xmax, n).tolist()
    ys = rng.uniform(ymin, ymax, n).tolist()
    ny, nx = field.shape
    r = field.resolution
    cx = field.origin[0] + (np.arange(nx) + 0.5) * r
    cy = field.origin[1] + (np.arange(ny) + 0.5) * r
    rgi = RegularGridInterpolator(
        (cy, cx), field.distance_grid, method="linear", bounds_error=False, fill_value=None
    )
    q = field.query
    ours: list[float] = []
    ref: list[float] = []
    pc = time.perf_counter
    for x, y in zip(xs, ys, strict=True):
        t0 = pc()
        q(x, y)
        ours.append(pc() - t0)
    for x, y in zip(xs[: n // 10], ys[: n // 10], strict=True):
        t0 = pc()
        rgi((y, x))
        ref.append(pc() - t0)
    xa = np.asarray(xs)
    ya = np.asarray(ys)
    many = _times(lambda: field.query_many(xa, ya), 5)
    ref_many = _times(lambda: rgi(np.column_stack([ya, xa])), 5)
    return [
        {
            "case": f"query {label}",
            "ours_p50_us": 1e6 * _pct(ours, 50),
            "ours_p99_us": 1e6 * _pct(ours, 99),
            "ref_p50_us": 1e6 * _pct(ref, 50),
            "ref_p99_us": 1e6 * _pct(ref, 99),
            "ratio_p50": _pct(ours, 50) / _pct(ref, 50),
        },
        {
            "case": f"query_many {label} (per point, n={n})",
            "ours_p50_us": 1e6 * _pct(many, 50) / n,
            "ours_p99_us": 1e6 * _pct(many, 99) / n,
            "ref_p50_us": 1e6 * _pct(ref_many, 50) / n,
            "ref_p99_us": 1e6 * _pct(ref_many, 99) / n,
            "ratio_p50": _pct(many, 50) / _pct(ref_many, 50),
        },
    ]


def _polygon_field(size_m: float) -> DistanceField:
    import shapely

    rng = np.random.default_rng(2)
    polys = [
        shapely.Point(*rng.uniform(1.0, size_m - 1.0, 2)).buffer(float(rng.uniform(0.1, 0.6)), 8)
        for _ in range(30)
    ]
    polys += [
        shapely.box(x, y, x + float(w), y + float(h))
        for x, y, w, h in zip(
            *rng.uniform(0.5, size_m - 2.0, (2, 30)), *rng.uniform(0.2, 1.5, (2, 30)), strict=True
        )
    ]
    return DistanceField.from_polygons(polys, bounds=(0.0, 0.0, size_m, size_m), resolution=RES_M)


def _uncached(f: DistanceField) -> DistanceField:
    """Drop the cached wire body so that ``to_bytes`` encodes from scratch."""
    f._body = None
    f._obj = None
    for c in getattr(f, "_children", []):
        _uncached(c)
    return f


def _beta_sweep_field() -> DistanceField:
    from sim.run import prepare
    from sim.scenario import builtin_scenario, load_scenario

    return prepare(load_scenario(builtin_scenario("beta_sweep"))).field


def _bench_wire(field: DistanceField, label: str, repeats: int) -> list[dict[str, Any]]:
    enc = _times(lambda: _uncached(field).to_bytes(), repeats)
    ref_enc = _times(lambda: field_mod.to_bytes_v1(field), repeats)
    data = field.to_bytes()
    ref_data = field_mod.to_bytes_v1(field)
    dec = _times(lambda: DistanceField.from_bytes(data), repeats)
    ref_dec = _times(lambda: DistanceField.from_bytes(ref_data), repeats)
    rows = []
    for what, ours, ref in (("to_bytes", enc, ref_enc), ("from_bytes", dec, ref_dec)):
        rows.append(
            {
                "case": f"{what} {label}",
                "ours_p50_ms": 1e3 * _pct(ours, 50),
                "ours_p99_ms": 1e3 * _pct(ours, 99),
                "ref_p50_ms": 1e3 * _pct(ref, 50),
                "ref_p99_ms": 1e3 * _pct(ref, 99),
                "ratio_p50": _pct(ours, 50) / _pct(ref, 50),
                "bytes": len(data),
                "ref_bytes": len(ref_data),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, required=True, help="JSON output file")
    ap.add_argument("--repeats", type=int, default=15, help="build repeats (20 m)")
    ap.add_argument("--quick", action="store_true", help="fewer repeats, smaller samples")
    args = ap.parse_args(argv)
    reps = 3 if args.quick else args.repeats
    nq = 5_000 if args.quick else 50_000
    builds = [_bench_build(20.0, k, reps) for k in ("structured", "random")]
    builds += [_bench_build(100.0, k, max(3, reps // 2)) for k in ("structured", "random")]
    rows: list[dict[str, Any]] = [b[0] for b in builds]
    comps = [b[1] for b in builds]
    _print_transforms(comps)
    cold_s = _cold_build_s()
    rows.append(_bench_zones(1 if args.quick else 2))
    g = _grid(20.0, "structured")
    t0 = time.perf_counter()
    fpoly = _polygon_field(20.0)
    poly_build_s = time.perf_counter() - t0
    rows.append(
        {
            "case": "build 20 m polygons (exact, 60 polygons)",
            "ours_p50_ms": 1e3 * poly_build_s,
            "ours_p99_ms": 1e3 * poly_build_s,
            "ref_p50_ms": None,
            "ref_p99_ms": None,
            "ratio_p50": None,
        }
    )
    focc = DistanceField.from_occupancy(g, resolution=RES_M, origin=(0.0, 0.0))
    rows += _bench_query(focc, "occupancy 20 m", nq)
    rows += _bench_query(fpoly, "polygons 20 m", nq)
    rows += _bench_query(focc.union(fpoly), "union 20 m", nq)
    for size_m in (20.0, 100.0):
        for kind in ("structured", "random"):
            f = DistanceField.from_occupancy(
                _grid(size_m, kind), resolution=RES_M, origin=(0.0, 0.0)
            )
            wreps = reps if size_m < 50.0 else max(2, reps // 5)
            rows += _bench_wire(f, f"{size_m:g} m {kind}", wreps)
    rows += _bench_wire(_beta_sweep_field(), "beta_sweep polygons", reps)
    rows += _bench_wire(focc.union(fpoly), "union 20 m (structured ∪ polygons)", reps)

    print(
        f"{'case':<50} {'ours p50':>10} {'ours p99':>10} {'ref p50':>10} {'ref p99':>10}"
        f" {'ratio':>7}"
    )
    for row in rows:
        unit = "ms" if "ours_p50_ms" in row else "us"
        vals = [row[f"{w}_{p}_{unit}"] for w in ("ours", "ref") for p in ("p50", "p99")]
        cells = " ".join(f"{v:>8.2f}{unit}" if v is not None else f"{'—':>10}" for v in vals)
        ratio = row["ratio_p50"]
        rtxt = f"{ratio:>7.2f}" if ratio is not None else f"{'—':>7}"
        size = f"  {row['bytes']:>9} B (ref {row['ref_bytes']} B)" if "bytes" in row else ""
        print(f"{row['case']:<50} {cells} {rtxt}{size}")
    print(
        f"occupancy margin: {focc.margin * 1e3:.1f} mm = {focc.margin / RES_M:.2f} cells "
        f"(polygons: {fpoly.margin:.0e} m)"
    )
    print(f"first occupancy build in a fresh process (imports, numba kernels): {cold_s:.2f} s")
    print(
        "reference: build = scipy distance_transform_edt(return_indices=True); "
        "query = RegularGridInterpolator (linear) on the same field; "
        "to_bytes/from_bytes = format 1 (zlib 6 of the occupancy bits, EDT on decode)"
    )
    atomic_write_json(
        args.out,
        {
            "benchmark": "field",
            "python": platform.python_version(),
            "machine": platform.machine(),
            "resolution_m": RES_M,
            "occupancy_margin_m": focc.margin,
            "polygon_margin_m": fpoly.margin,
            "first_build_in_fresh_process_s": cold_s,
            "rows": rows,
            "transforms": comps,
        },
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
