"""The figure of a replay with obstacle sources: the reference and the filtered forward
speed over time, the filter's stops by mode, the obstacle window when it is scored."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.replay.sources import SourceReplay

#: The colour of each stopping mode's band.
MODE_COLOURS = {
    "stale_source": "tab:purple",
    "in_contact": "tab:red",
    "stale_pose": "tab:gray",
    "invalid": "black",
}


def figure(rep: SourceReplay, path: Path, window_s: tuple[float, float] | None = None) -> None:
    """Write the figure (module docstring) to ``path``."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    t = np.array([r.t_s for r in rep.rows])
    ref = np.array([r.ref[0] for r in rep.rows])
    safe = np.array([r.safe[0] for r in rep.rows])
    fig, ax = plt.subplots(figsize=(11, 4.2), constrained_layout=True)
    if window_s is not None:
        ax.axvspan(*window_s, color="gold", alpha=0.25, label="obstacle window")
    for mode, col in MODE_COLOURS.items():
        on = np.array([r.mode == mode for r in rep.rows])
        if on.any():
            ax.fill_between(t, 0, 1, where=on, transform=ax.get_xaxis_transform(), color=col,
                            alpha=0.15, step="mid", label=f"mode {mode}")  # fmt: skip
    ax.plot(t, ref, "-", color="tab:orange", lw=1.5, label="reference vx (recorded)")
    ax.plot(t, safe, "-", color="tab:green", lw=1.5, label="filtered vx")
    ax.axhline(0.02, color="k", lw=0.5, ls=":")
    ax.axhline(0.10, color="k", lw=0.5, ls="--")
    ax.set_xlabel("log time since the bag's first message (s)")
    ax.set_ylabel("forward speed (m/s)")
    names = ", ".join(f"{s['topic']} ({s['kind']})" for s in rep.sources)
    ax.set_title(f"replay against {names}: {rep.frame} frame", fontsize=10)
    ax.legend(fontsize=8, loc="center right", ncol=1)
    fig.savefig(path, dpi=110)
    plt.close(fig)
