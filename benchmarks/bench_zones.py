"""Benchmark of zone updates across processes: zone reported → new field in use in the filter.

A router, an EDF server process (``python -m services.edf_server``) on a site map
and a filter process (``python -m robot.safety_filter``), all on loopback. This
process plays the external sensor: it publishes a ZoneList whose active set
changes every ``--gap`` seconds (a random rectangle of 0.3–2 m added, or one of
1–5 active zones removed) and times, from the moment it published (``time.monotonic``,
one clock for every process of the host):

- **delta heard**: the EDF server's FieldDeltaMsg for that change arrives here
  (the server's zone-part build + encode + two hops);
- **in use**: the filter swapped the new field in — its FilterStatus carries the
  field version and its age, so the swap time is ``stamp − field_age`` (decode of
  the delta + apply on the base it holds, on the filter's worker thread).

The sites are 5 cm grids: a 20 m and a 100 m building (rooms with doorways and
boxes, bench_field's "structured"), the 100 m site with 5 % random occupancy,
and the worst case for locality, a 100 m empty hall (only the outer walls: a zone
is the nearest obstacle over a large region).

The filter is the paper's with a speed bound (``--v-max``, 0.6 m/s): its reach R
(``FilterConfig.reach_m``, docs/robust_constraint.md §9) is finite, the EDF server is
started with ``--zone-reach R`` and keeps each zone's part only within R of the zone
(``--no-reach``: unbounded parts, as before the reach existed), and the filter
accepts the field because it was built for its reach.

Reference, in this process on the same map and the same zone changes: the whole
rebuild the EDF server did before zone parts (the zones' exact field on the whole
grid, ``from_polygons``, the union's encoding, and the filter's decode of the whole
field), next to the zone part's build and the delta's apply. Goal: in use ≤ 10 ms
p99 on the 100 m site.

Usage::

    python -m benchmarks.bench_zones --out bench_zones.json [--quick]

Results are written (atomically) after every site; all processes are owned by one
:class:`safenav.procs.ProcessGroup` and stopped at the end, also on error.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.bench_field import _grid
from benchmarks.bench_stack import (
    ROBOT,
    _Feeder,
    _pct,
    _port_open,
    _Stack,
    _start_filter,
    _wait_until,
)
from robot.safety_filter.config import SafetyFilterConfig
from safenav.field import DistanceField, zone_part_key
from safenav.io import atomic_write_json
from safenav.maps import OccupancyMap, save_map_yaml
from safenav.messages import FieldDeltaMsg, FilterStatus, Zone, ZoneList, decode, encode
from safenav.procs import ProcessGroup, free_port, interrupt_on_sigterm
from safenav.topics import Topics
from safenav.zones import zone_geometry
from services.edf_server.core import zone_field

RES_M = 0.05
GOAL_P99_MS = 10.0
#: The filter the benchmark runs: the paper's at 10 Hz with a speed bound (a finite reach).
V_MAX_MPS = 0.6
FILTER = SafetyFilterConfig(rate_hz=10.0, v_max_mps=V_MAX_MPS)


def filter_reach_m(grid: np.ndarray) -> float:
    """The reach of :data:`FILTER` on the site's field (its margin and Lipschitz defect)."""
    field = DistanceField.from_occupancy(grid[:4, :4], resolution=RES_M, origin=(0.0, 0.0))
    return FILTER.reach_m(
        FILTER.plant,
        max_pose_age_s=FILTER.pose_timeout_s,
        field_margin_m=field.margin,
        lipschitz_defect_m=field.lipschitz_defect_m,
    )


_REPO = Path(__file__).resolve().parents[1]


def _hall(size_m: float) -> np.ndarray:
    n = round(size_m / RES_M)
    g = np.zeros((n, n), dtype=bool)
    g[:2, :] = g[-2:, :] = True
    g[:, :2] = g[:, -2:] = True
    return g


SITES: tuple[tuple[str, float, str], ...] = (
    ("20 m building", 20.0, "structured"),
    ("100 m building", 100.0, "structured"),
    ("100 m random 5 %", 100.0, "random"),
    ("100 m empty hall", 100.0, "hall"),
)


def _site_grid(size_m: float, kind: str) -> np.ndarray:
    return _hall(size_m) if kind == "hall" else _grid(size_m, kind)


def zone_changes(size_m: float, n: int, seed: int = 1) -> list[list[Zone]]:
    """``n`` active sets, each one zone added or removed from the last (1–5 active)."""
    rng = np.random.default_rng(seed)
    active: list[Zone] = []
    out: list[list[Zone]] = []
    for k in range(n):
        if active and (len(active) >= 5 or rng.random() < 0.4):
            active.pop(int(rng.integers(len(active))))
        else:
            w, h = rng.uniform(0.3, 2.0, 2)
            x, y = rng.uniform(1.0, size_m - 3.0, 2)
            poly = [(x, y), (x + w, y), (x + w, y + h), (x, y + h)]
            active.append(Zone(zone_id=f"spill{k}", polygon=poly))
        out.append(list(active))
    return out


class _Probe:
    """Deltas heard here and the filter's swaps (from its FilterStatus), by version."""

    def __init__(self) -> None:
        self.delta_rx: dict[int, float] = {}
        self.swap_s: dict[int, float] = {}
        self.delta_bytes: dict[int, int] = {}
        self.lock = threading.Lock()

    def on_delta(self, _key: str, payload: bytes) -> None:
        t = time.monotonic()
        msg = decode(payload, FieldDeltaMsg)
        with self.lock:
            self.delta_rx.setdefault(msg.version, t)
            self.delta_bytes[msg.version] = len(payload)

    def on_status(self, _key: str, payload: bytes) -> None:
        st = decode(payload, FilterStatus)
        if st.field_version is None or st.field_age_s is None:
            return
        with self.lock:
            self.swap_s.setdefault(st.field_version, st.stamp_s - st.field_age_s)


def _networked(
    group: ProcessGroup,
    st: _Stack,
    map_yaml: Path,
    changes: list[list[Zone]],
    *,
    gap_s: float,
    reach_m: float,
) -> dict[str, Any]:
    """Run one site: start the EDF server (its parts built for ``reach_m``) and a filter,
    publish the changes, time them."""
    t = Topics(ROBOT)
    reach = [] if math.isinf(reach_m) else ["--zone-reach", repr(reach_m)]
    group.start(
        "edf_server",
        "services.edf_server",
        [
            *reach,
            "--map",
            str(map_yaml),
            "--zone-wait",
            "0",
            "--republish-period",
            "0",
            "--mode",
            "client",
            "--connect",
            st.endpoint,
            "--robot",
            ROBOT,
            "--log-level",
            "INFO",
        ],
    )
    if not _wait_until(lambda: bool(st.bus.liveliness_get(t.site_alive("edf_server"))), 60.0, 0.1):
        raise RuntimeError(f"edf_server did not come up; see {group.log_dir}/edf_server.log")
    centre = 1.0  # a free corner of every site (walls are 10 cm)
    _start_filter(group, st, FILTER.rate_hz, centre, "filter", extra=["--v-max", repr(V_MAX_MPS)])
    probe = _Probe()
    subs = [
        st.bus.subscribe(t.field_delta, probe.on_delta),
        st.bus.subscribe(t.filter_status, probe.on_status),
    ]
    rows: list[dict[str, Any]] = []
    try:
        with _Feeder(st, 50.0, centre_m=centre):
            for i, zones in enumerate(changes):
                seen = set(probe.delta_rx)
                t0 = time.monotonic()
                st.bus.publish_latched(
                    t.zones, encode(ZoneList(zones=zones, seq=i + 1, stamp_s=t0))
                )

                def heard(s: set[int] = seen) -> bool:
                    return bool(set(probe.delta_rx) - s)

                if not _wait_until(heard, 10.0, 0.001):
                    rows.append({"change": i, "lost": True})
                    continue
                (v,) = set(probe.delta_rx) - seen

                def swapped(v: int = v) -> bool:
                    return v in probe.swap_s

                _wait_until(swapped, 5.0, 0.005)
                rows.append(
                    {
                        "change": i,
                        "version": v,
                        "zones": len(zones),
                        "delta_heard_s": probe.delta_rx[v] - t0,
                        "in_use_s": probe.swap_s[v] - t0 if v in probe.swap_s else None,
                        "delta_bytes": probe.delta_bytes[v],
                    }
                )
                time.sleep(gap_s)
    finally:
        for s in subs:
            s.close()
        group.stop_one("filter")
        group.stop_one("edf_server")
    return {"changes": rows}


def _local(
    grid: np.ndarray, changes: list[list[Zone]], n_ref: int, reach_m: float
) -> dict[str, Any]:
    """In this process: zone part build (for ``reach_m``) and delta apply, and the old whole
    rebuild."""
    t0 = time.perf_counter()
    base = DistanceField.from_occupancy(grid, resolution=RES_M, origin=(0.0, 0.0))
    build_map_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    base.prepare_zone_parts()
    prepare_s = time.perf_counter() - t0
    filter_base = DistanceField.from_bytes(base.to_bytes())
    whole_bytes = len(base.to_bytes())
    part_s: list[float] = []
    apply_s: list[float] = []
    cache: dict[str, DistanceField | None] = {}
    for zones in changes:
        parts = []
        for z in zones:
            key = zone_part_key(z.zone_id, z.polygon)
            if key not in cache:
                (geom,) = zone_geometry([z])
                t0 = time.perf_counter()
                cache[key] = base.zone_part(key, geom, reach_m=reach_m)
                part_s.append(time.perf_counter() - t0)
            if cache[key] is not None:
                parts.append(cache[key])
        delta = base.with_zone_parts([p for p in parts if p is not None]).zone_delta_bytes()
        t0 = time.perf_counter()
        filter_base.with_zone_delta(delta)
        apply_s.append(time.perf_counter() - t0)
    ref: list[dict[str, float]] = []
    for zones in [c for c in changes if c][:n_ref]:
        t0 = time.perf_counter()
        zf = zone_field(zones, base)
        t1 = time.perf_counter()
        assert zf is not None
        data = base.union(zf).to_bytes()
        t2 = time.perf_counter()
        DistanceField.from_bytes(data)
        t3 = time.perf_counter()
        ref.append(
            {"build_s": t1 - t0, "encode_s": t2 - t1, "decode_s": t3 - t2, "bytes": len(data)}
        )
    return {
        "map_build_s": build_map_s,
        "prepare_s": prepare_s,
        "whole_field_bytes": whole_bytes,
        "part_build_s": part_s,
        "delta_apply_s": apply_s,
        "whole_rebuild": ref,
    }


def _summary(site: dict[str, Any]) -> dict[str, Any]:
    rows = [r for r in site["networked"]["changes"] if not r.get("lost")]
    heard = [r["delta_heard_s"] for r in rows]
    in_use = [r["in_use_s"] for r in rows if r["in_use_s"] is not None]
    loc = site["local"]
    ref = loc["whole_rebuild"]
    ref_total = [r["build_s"] + r["encode_s"] + r["decode_s"] for r in ref]
    return {
        "changes": len(site["networked"]["changes"]),
        "lost": len(site["networked"]["changes"]) - len(rows),
        "delta_heard_ms_p50": _pct(heard, 50),
        "delta_heard_ms_p99": _pct(heard, 99),
        "in_use_ms_p50": _pct(in_use, 50),
        "in_use_ms_p99": _pct(in_use, 99),
        "part_build_ms_p50": _pct(loc["part_build_s"], 50),
        "part_build_ms_p99": _pct(loc["part_build_s"], 99),
        "delta_apply_ms_p50": _pct(loc["delta_apply_s"], 50),
        "delta_bytes_p50": float(np.median([r["delta_bytes"] for r in rows])) if rows else None,
        "whole_field_bytes": loc["whole_field_bytes"],
        "whole_rebuild_ms_p50": _pct(ref_total, 50),
        # In this process, on the same inputs: the whole rebuild over part build + apply.
        "ratio_whole_over_part": _ratio(
            _pct(ref_total, 50),
            (_pct(loc["part_build_s"], 50) or 0.0) + (_pct(loc["delta_apply_s"], 50) or 0.0),
        ),
        "goal_in_use_p99_ms": GOAL_P99_MS,
        "goal_met": bool(in_use) and (_pct(in_use, 99) or 1e9) <= GOAL_P99_MS,
    }


def _ratio(a: float | None, b: float | None) -> float | None:
    return a / b if a is not None and b else None


def _fmt(v: Any, nd: int = 1) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return f"{v:.{nd}f}" if isinstance(v, float) else str(v)


def table(sites: list[dict[str, Any]]) -> str:
    head = (
        f"{'site':18} {'heard p50/p99 ms':>17} {'in use p50/p99 ms':>18} {'part p50/p99 ms':>16}"
        f" {'apply ms':>8} {'delta B':>8} {'whole B':>9} {'whole rebuild ms':>16} {'ratio':>6}"
        f" {'≤10 ms':>6}"
    )
    lines = [head, "-" * len(head)]
    for s in sites:
        m = s["summary"]
        lines.append(
            f"{s['site']:18} {_fmt(m['delta_heard_ms_p50']):>8}/{_fmt(m['delta_heard_ms_p99']):<8}"
            f" {_fmt(m['in_use_ms_p50']):>9}/{_fmt(m['in_use_ms_p99']):<8}"
            f" {_fmt(m['part_build_ms_p50']):>7}/{_fmt(m['part_build_ms_p99']):<8}"
            f" {_fmt(m['delta_apply_ms_p50'], 2):>8} {_fmt(m['delta_bytes_p50'], 0):>8}"
            f" {m['whole_field_bytes']:>9} {_fmt(m['whole_rebuild_ms_p50'], 0):>16}"
            f" {_fmt(m['ratio_whole_over_part'], 0):>6} {_fmt(m['goal_met']):>6}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, required=True, help="JSON output file")
    ap.add_argument("--quick", action="store_true", help="10 changes per site, 1 whole rebuild")
    ap.add_argument("--changes", type=int, default=40, help="zone changes per site")
    ap.add_argument("--gap", type=float, default=0.3, help="seconds between changes")
    ap.add_argument(
        "--no-reach", action="store_true", help="unbounded zone parts (as before the reach)"
    )
    args = ap.parse_args(argv)
    interrupt_on_sigterm()
    n = 10 if args.quick else args.changes
    n_ref = 1 if args.quick else 3
    tmp = Path(tempfile.mkdtemp(prefix="bench_zones."))
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = {"PYTHONPATH": os.pathsep.join(filter(None, [str(_REPO), os.environ.get("PYTHONPATH")]))}
    out: dict[str, Any] = {
        "benchmark": "zones",
        "load_start": os.getloadavg(),
        "changes_per_site": n,
        "sites": [],
    }
    with ProcessGroup(log_dir=tmp / "logs", env=env) as group:
        group.start("router", "safenav.router", ["--listen", endpoint, "--log-level", "WARNING"])
        if not _wait_until(lambda: _port_open(port), 30.0, 0.05):
            raise RuntimeError(
                f"router did not listen on {endpoint}; see {group.log_dir}/router.log"
            )
        st = _Stack(endpoint)
        try:
            for label, size_m, kind in SITES:
                grid = _site_grid(size_m, kind)
                reach = math.inf if args.no_reach else filter_reach_m(grid)
                print(f"zones: {label} (zone parts within {reach:.3f} m) ...", flush=True)
                yaml_path = tmp / f"site-{size_m:g}-{kind}.yaml"
                save_map_yaml(yaml_path, OccupancyMap(grid, RES_M, (0.0, 0.0)))
                changes = zone_changes(size_m, n)
                site = {
                    "site": label,
                    "shape": list(grid.shape),
                    "reach_m": None if math.isinf(reach) else reach,
                    "networked": _networked(
                        group, st, yaml_path, changes, gap_s=args.gap, reach_m=reach
                    ),
                    "local": _local(grid, changes, n_ref, reach),
                }
                site["summary"] = _summary(site)
                out["sites"].append(site)
                out["load_end"] = os.getloadavg()
                atomic_write_json(args.out, out)
                print(table([site]).splitlines()[-1], flush=True)
        finally:
            st.close()
    print()
    print(table(out["sites"]))
    print(f"load {out['load_start']} → {out['load_end']}; written {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
