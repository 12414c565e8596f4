"""The replay figure: the map with the trajectory and where (colour: how much) the filter
intervened, and ``‖u_ref‖``, ``‖u_safe‖`` and ``h(x̂)`` over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.replay.core import ReplayReport
from safenav.maps import OccupancyMap


def figure(rep: ReplayReport, occ: OccupancyMap, path: Path) -> None:
    """Write the replay figure (map + interventions, speeds and h over time) to ``path``."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 5.5), gridspec_kw={"width_ratios": [1, 1.3]})
    xmin, ymin, xmax, ymax = occ.bounds
    ax.imshow(occ.grid, origin="lower", extent=(xmin, xmax, ymin, ymax), cmap="Greys", alpha=0.8)
    if rep.poses_xy_m:
        p = np.asarray(rep.poses_xy_m)
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=1, label="recorded pose x̂")
    d = rep.delta()
    ch = d > rep.threshold_mps
    if ch.any():
        xy = np.asarray(rep.xy_m)[ch]
        ur, us = np.asarray(rep.u_ref)[ch], np.asarray(rep.u_safe)[ch]
        sc = ax.scatter(
            xy[:, 0], xy[:, 1], c=d[ch], cmap="autumn_r", s=14, zorder=3, label="filter changed u"
        )
        fig.colorbar(sc, ax=ax, label="‖u_safe − u_ref‖ (m/s)")
        k = max(1, int(ch.sum()) // 25)
        ax.quiver(
            xy[::k, 0],
            xy[::k, 1],
            ur[::k, 0],
            ur[::k, 1],
            color="tab:red",
            width=0.004,
            label="u_ref",
        )
        ax.quiver(
            xy[::k, 0],
            xy[::k, 1],
            us[::k, 0],
            us[::k, 1],
            color="tab:green",
            width=0.004,
            label="u_safe",
        )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(f"where the filter intervened ({int(ch.sum())} of {len(d)} commands)")
    if rep.t_s:
        t = np.asarray(rep.t_s) - rep.t_s[0]
        ax2.plot(
            t, np.linalg.norm(rep.u_ref, axis=1), color="tab:red", lw=1, label="‖u_ref‖ recorded"
        )
        ax2.plot(
            t, np.linalg.norm(rep.u_safe, axis=1), color="tab:green", lw=1, label="‖u_safe‖ filter"
        )
        ax2.set_ylabel("speed (m/s)")
        ax3 = ax2.twinx()
        ax3.plot(t, rep.h_m, color="0.4", lw=0.8, ls="--", label="h(x̂) = d − γ")
        ax3.axhline(0.0, color="0.4", lw=0.5)
        ax3.set_ylabel("h (m)")
        ax3.legend(loc="upper right", fontsize=7)
    ax2.set_xlabel("t (s, bag time)")
    ax2.legend(loc="upper left", fontsize=7)
    ax2.set_title("recorded vs filtered command")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
