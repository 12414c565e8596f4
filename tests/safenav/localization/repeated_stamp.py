"""A synthetic TUM pair with the structure of TUM RGB-D ``freiburg2_desk``'s ground truth.

The ground truth (100 Hz motion capture, slow planar loop) has two consecutive
poses with the same timestamp and different poses (freiburg2_desk repeats
``1311868229.5760``); this one repeats ``1311868229.5760`` too, and once more
further on. The estimate (30 Hz, offset, rotated, noisy, like a SLAM output)
has stamps exactly at, just before and just after the repeated times, and one
repeated stamp of its own.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

T0 = 1311868229.0
REPEATED_S = 1311868229.5760


def _lines(t: np.ndarray, xyz: np.ndarray) -> list[str]:
    return [
        f"{ti:.4f} {p[0]:.4f} {p[1]:.4f} {p[2]:.4f} 0 0 0 1" for ti, p in zip(t, xyz, strict=True)
    ]


def write_pair(folder: Path) -> tuple[Path, Path]:
    """Write ``groundtruth.txt`` and ``estimate.txt`` into ``folder``; return their paths."""
    rng = np.random.default_rng(13)
    t = np.round(T0 + 0.006 + np.arange(0.0, 20.0, 0.01), 4)  # on the grid: REPEATED_S
    ang = 2 * np.pi * (t - T0) / 20.0
    gt = np.c_[1.5 * np.cos(ang), 1.0 * np.sin(ang), 0.8 + 0.02 * np.sin(3 * ang)]
    rows = _lines(t, gt)
    # the repeated stamps: a second pose at the same time, 4 mm and 6 mm further on
    k1 = int(np.argmin(np.abs(t - REPEATED_S)))
    k2 = k1 + 731
    for k, dx in ((k2, 0.006), (k1, 0.004)):
        rows.insert(k + 1, _lines(t[k : k + 1], gt[k : k + 1] + np.array([dx, 0.0, 0.0]))[0])
    ref = folder / "groundtruth.txt"
    ref.write_text(
        "# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n" + "\n".join(rows) + "\n"
    )
    te = np.round(T0 + 0.004 + np.arange(0.0, 19.9, 1 / 30), 4)
    te = np.sort(np.r_[te, REPEATED_S, REPEATED_S - 0.003, t[k2] + 0.002, t[k2]])
    ang = 2 * np.pi * (te - T0) / 20.0
    est = np.c_[1.5 * np.cos(ang), 1.0 * np.sin(ang), 0.8 + 0.02 * np.sin(3 * ang)]
    est += rng.normal(0.0, 0.03, est.shape)
    c, s = np.cos(0.3), np.sin(0.3)
    est = est @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + [0.4, -0.2, 0.1]
    erows = _lines(te, est)
    j = int(np.flatnonzero(np.abs(te - REPEATED_S) < 1e-6)[0])
    erows.insert(j + 1, _lines(te[j : j + 1], est[j : j + 1] + np.array([0.01, 0.0, 0.0]))[0])
    out = folder / "estimate.txt"
    out.write_text("\n".join(erows) + "\n")
    return ref, out
