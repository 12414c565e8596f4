"""Figures (matplotlib, Agg backend): maps, safety margins, trajectories."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import PathPatch
from matplotlib.path import Path as MplPath
from shapely.geometry.base import BaseGeometry

from safenav.io import atomic_savefig
from sim.world import World


def draw_geometry(ax: Axes, geom: BaseGeometry, **kw: Any) -> None:
    """Fill every polygon of ``geom`` (with holes drawn as holes)."""
    polys = [geom] if geom.geom_type == "Polygon" else list(getattr(geom, "geoms", []))
    for p in polys:
        if p.geom_type != "Polygon" or p.is_empty:
            continue
        rings = [np.asarray(p.exterior.coords)] + [np.asarray(r.coords) for r in p.interiors]
        verts = np.concatenate(rings)
        codes = np.concatenate(
            [
                [MplPath.MOVETO] + [MplPath.LINETO] * (len(r) - 2) + [MplPath.CLOSEPOLY]
                for r in rings
            ]
        )
        ax.add_patch(PathPatch(MplPath(verts, codes), **kw))


def draw_margins(ax: Axes, world: World, levels_m: Sequence[float], styles: Sequence[str]) -> None:
    """Iso-distance lines of the exact obstacle distance (e.g. γ dashed, γ + ε dotted)."""
    x0, y0, x1, y1 = world.bounds
    n = 400
    xs = np.linspace(x0, x1, n)
    ys = np.linspace(y0, y1, max(int(n * (y1 - y0) / (x1 - x0)), 50))
    X, Y = np.meshgrid(xs, ys)
    D = world.true_distance(X.ravel(), Y.ravel()).reshape(X.shape)
    for lvl, st in zip(levels_m, styles, strict=True):
        ax.contour(X, Y, D, levels=[lvl], colors="0.35", linestyles=st, linewidths=0.9)


def new_map_axes(world: World, *, figsize: tuple[float, float] = (9.0, 6.0)) -> tuple[Any, Axes]:
    fig, ax = plt.subplots(figsize=figsize, constrained_layout=True)
    draw_geometry(ax, world.obstacles, facecolor="0.25", edgecolor="0.1", lw=0.5)
    x0, y0, x1, y1 = world.bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x₁ (m)")
    ax.set_ylabel("x₂ (m)")
    return fig, ax


def legend_below(ax: Axes, *, ncol: int = 3, fontsize: float = 8) -> None:
    """The axes' legend below the map, outside it: a legend inside covers part of the map
    (the fig1 room's pillar sits in its lower right corner)."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:  # "outside": the constrained layout makes room for it below the axes
        ax.figure.legend(handles, labels, loc="outside lower center", ncol=ncol,
                         fontsize=fontsize, frameon=False)  # fmt: skip


def save(fig: Any, path: str | Path) -> None:
    atomic_savefig(fig, path, dpi=130)
    plt.close(fig)
