"""The replay figure: the map with the trajectory and where (colour: how much) the filter
intervened, and ``‖u_ref‖``, ``‖u_safe‖`` and ``h(x̂)`` over time."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from app.replay.core import ReplayReport
from safenav.io import atomic_savefig
from safenav.maps import OccupancyMap


def _legend(ax: Any, **kw: Any) -> None:
    """A legend of the labelled artists of ``ax``, if it has any (matplotlib warns else)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


def figure(rep: ReplayReport, occ: OccupancyMap, path: Path) -> None:
    """Write the replay figure (map + interventions, speeds and h over time) to ``path``."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig = draw(rep, occ)
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)


def draw(rep: ReplayReport, occ: OccupancyMap) -> Any:
    """The replay figure (a matplotlib Figure, Agg)."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, (ax, ax2) = plt.subplots(
        1, 2, figsize=(13, 5.8), gridspec_kw={"width_ratios": [1, 1.3]}, layout="constrained"
    )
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
        fig.colorbar(sc, ax=ax, label="‖u_safe − u_ref‖ (m/s)", shrink=0.8)
        k = max(1, int(ch.sum()) // 25)  # about 25 arrows
        # the longest a fifteenth of the map (set here: quiver's own scale divides by zero
        # when every arrow shown is a stop)
        longest = float(np.max(np.linalg.norm(np.vstack([ur[::k], us[::k]]), axis=1)))
        scale = longest / (max(xmax - xmin, ymax - ymin) / 15.0) if longest > 0 else 1.0
        for u, color, name in ((ur, "tab:red", "u_ref"), (us, "tab:green", "u_safe")):
            ax.quiver(xy[::k, 0], xy[::k, 1], u[::k, 0], u[::k, 1], color=color, width=0.004,
                      angles="xy", scale_units="xy", scale=scale, label=name)  # fmt: skip
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    _legend(ax, loc="upper right", fontsize=7)
    ax.set_title(f"where the filter intervened\n({int(ch.sum())} of {len(d)} commands)")
    recorded = bool(rep.recorded)
    if rep.t_s:
        t = np.asarray(rep.t_s) - rep.t_s[0]
        ref = "‖u_ref‖ given to the filter" if recorded else "‖u_ref‖ recorded"
        ax2.plot(t, np.linalg.norm(rep.u_ref, axis=1), color="tab:red", lw=1, label=ref)
        ax2.plot(
            t, np.linalg.norm(rep.u_safe, axis=1), color="tab:green", lw=1, label="‖u_safe‖ filter"
        )
        ax2.set_ylabel("speed (m/s)")
        ax3 = ax2.twinx()
        ax3.plot(t, rep.h_m, color="0.4", lw=0.8, ls="--", label="h(x̂) = d − γ")
        ax3.axhline(0.0, color="0.4", lw=0.5)
        ax3.set_ylabel("h (m)")
        handles = [*ax2.get_legend_handles_labels()[0], *ax3.get_legend_handles_labels()[0]]
        ax2.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3,
                   fontsize=7, frameon=False)  # fmt: skip
    ax2.set_xlabel("t (s, bag time)")
    ax2.set_title("replayed: the recorded inputs, filtered again" if recorded
                  else "recorded vs filtered command")  # fmt: skip
    return fig
