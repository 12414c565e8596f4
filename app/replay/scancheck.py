r"""Does the map fit the recording's laser scans? The endpoint check of the map check.

A map offset by a metre still holds most of a recording's poses in free space (the
robot drove in a room; the shifted room overlaps it), so the extent and obstacle
checks pass it. The scans do not: at the right pose on the right map, a beam ends on
an obstacle's surface. For scans spread over the recording (at most ``max_scans``,
each at most ``max_beams`` beams, evenly taken), each beam with ``range_min < r <
range_max`` gives the endpoint

.. math:: p = x̂ ∘ T_{base→laser} ∘ (r\cos a, r\sin a)

in the map frame (x̂ the replay's pose at the scan's time, :math:`T_{base→laser}` the
laser's mount from ``/tf_static``, the identity when it has none), and the **fit** is
the fraction of endpoints that lie within ``tolerance_m`` of the map's obstacles
(``|d(p)| ≤ tolerance_m``, d the map's signed distance field: a beam that ends in
free space, or deep inside an obstacle, does not fit). The replay refuses a map whose
fit is below ``min_scan_fit``, naming the figure.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from safenav.field import DistanceField
from safenav.ros2.tf import Planar, compose

SCAN_TYPE = "sensor_msgs/msg/LaserScan"


@dataclass(frozen=True)
class ScanFit:
    """The figure and what it was computed on."""

    topic: str
    scans: int
    endpoints: int
    fit: float
    tolerance_m: float
    #: The laser's mount in the base frame, or None when ``/tf_static`` has none (taken at
    #: the base).
    mount: Planar | None

    def as_dict(self) -> dict[str, Any]:
        return {
            "topic": self.topic,
            "scans": self.scans,
            "endpoints": self.endpoints,
            "fit": round(self.fit, 4),
            "tolerance_m": self.tolerance_m,
            "mount_in_base": None if self.mount is None else [round(v, 6) for v in self.mount],
        }


def endpoints(pose: Planar, mount: Planar, scan: Any, max_beams: int) -> np.ndarray:
    """The map-frame endpoints ``(n, 2)`` of the beams of ``scan`` that hit something
    (``range_min < r < range_max``), at most ``max_beams`` of them, evenly taken."""
    r = np.asarray(scan.ranges, dtype=np.float64)
    a = float(scan.angle_min) + float(scan.angle_increment) * np.arange(r.size)
    step = max(1, math.ceil(r.size / max_beams))
    r, a = r[::step], a[::step]
    ok = np.isfinite(r) & (r > float(scan.range_min)) & (r < float(scan.range_max))
    r, a = r[ok], a[ok]
    x, y, yaw = compose(pose, mount)
    c, s = math.cos(yaw), math.sin(yaw)
    lx, ly = r * np.cos(a), r * np.sin(a)
    return np.stack([x + c * lx - s * ly, y + s * lx + c * ly], axis=1)


def scan_fit(
    topic: str,
    scans: Sequence[tuple[float, Any]],
    pose_at: Callable[[float], Planar | None],
    mount: Planar | None,
    field: DistanceField,
    *,
    tolerance_m: float,
    max_scans: int = 300,
    max_beams: int = 90,
) -> ScanFit | None:
    """The fit of ``field``'s map to ``scans`` (``(t_s, LaserScan)``) at the poses
    ``pose_at`` gives (see the module docstring); None when no scan has a pose and a hit."""
    step = max(1, math.ceil(len(scans) / max_scans))
    pts, used = [], 0
    for t, scan in scans[::step]:
        pose = pose_at(t)
        if pose is None:
            continue
        p = endpoints(pose, mount or (0.0, 0.0, 0.0), scan, max_beams)
        if len(p):
            pts.append(p)
            used += 1
    if not pts:
        return None
    xy = np.concatenate(pts)
    d = field.query_many(xy[:, 0], xy[:, 1])[0]
    near = np.abs(np.asarray(d)) <= tolerance_m
    return ScanFit(topic, used, len(xy), float(near.mean()), tolerance_m, mount)
