"""The map figures' legend lies outside the map (issue 24: up's legend covered the pillar)."""

from __future__ import annotations

from sim import plots
from sim.run import build_world
from sim.scenario import builtin_scenario, load_scenario


def test_the_legend_is_below_the_map_not_on_it() -> None:
    scn = load_scenario(builtin_scenario("fig1_room"))
    fig, ax = plots.new_map_axes(build_world(scn.map, scn))
    ax.plot([1, 9], [1, 1], label="true x")
    ax.plot(*scn.goal, "k*", label="goal")
    plots.legend_below(ax)
    fig.canvas.draw()
    legend = fig.legends[0].get_window_extent()
    axes = ax.get_window_extent()
    assert legend.y1 <= axes.y0  # entirely below the map
    assert not ax.get_legend()  # none inside the axes
    fig2, ax2 = plots.new_map_axes(build_world(scn.map, scn))
    plots.legend_below(ax2)  # nothing labelled: no legend (and no matplotlib warning)
    assert fig2.legends == []
