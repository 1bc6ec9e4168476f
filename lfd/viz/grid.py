"""Success maps: where in the free space each policy reaches the goal (``lfd rollout --grid``, notebook 06).

One panel per policy and condition, the reference (the demonstrator) first: every cell of the grid coloured by the
share of its start headings that reached the goal, the map over it, the demonstrations' start region and their
paths (the recordings draw the same maps as images: :meth:`lfd.viz.recording.Recorder.log_success_maps`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from lfd.evaluation.grid import GridResult
from lfd.optional import lazy
from lfd.viz.demos import draw_map
from lfd.world.maps import Map

mpl_figure = lazy("matplotlib.figure")

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["success_maps_figure", "maps_of_tasks_figure", "draw_success_map", "CMAP"]

#: Success rate 0 (red) to 1 (green).
CMAP = "RdYlGn"


def _panels(result: GridResult, policies, conditions) -> list[tuple[str, str]]:
    policies = list(result.policies if policies is None else policies)
    reference = result.meta.get("reference")
    if reference in policies:  # the reference first
        policies.remove(reference)
        policies.insert(0, reference)
    conditions = list(result.conditions if conditions is None else conditions)
    return [(p, c) for c in conditions for p in policies if (p, c) in result.runs]


def draw_success_map(ax, result: GridResult, map: Map, policy: str, condition: str = "static", *, demos=True):
    """One panel: the per-cell success rate of ``policy`` under ``condition`` on ``ax``, the map, the start region
    and (``demos``) the demonstrations' paths over it. Returns the image artist."""
    image = ax.imshow(
        result.cell_map(policy, condition),
        origin="lower",
        extent=result.grid.extent(),
        cmap=CMAP,
        vmin=0.0,
        vmax=1.0,
        interpolation="nearest",
        zorder=1,
    )
    draw_map(ax, map)
    if demos and "demos_xy" in result.extra:
        xy, index = result.extra["demos_xy"], result.extra["demos_index"]
        for i in np.unique(index):
            path = xy[index == i]
            ax.plot(path[:, 0], path[:, 1], color="k", lw=0.8, alpha=0.7, zorder=5)
    ax.set_title(f"{policy}, {condition}: {result.success_share(policy, condition):.0%} of the free space", fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlabel("")
    ax.set_ylabel("")
    return image


def success_maps_figure(
    result: GridResult, map: Map, *, policies=None, conditions=None, panel_size: float = 3.2, title: str | None = None
) -> Figure:
    """Every (policy, condition) of ``result`` as a success map, a row per condition, the reference first."""
    panels = _panels(result, policies, conditions)
    if not panels:
        raise ValueError("the grid has none of the policies and conditions asked for")
    n_cols = len({p for p, _ in panels})
    n_rows = len({c for _, c in panels})
    fig = mpl_figure.Figure(figsize=(panel_size * n_cols + 0.8, panel_size * n_rows + 0.5), layout="constrained")
    axes = np.atleast_2d(fig.subplots(n_rows, n_cols, squeeze=False))
    image = None
    for ax, (policy, condition) in zip(axes.ravel(), panels):
        image = draw_success_map(ax, result, map, policy, condition)
    for ax in axes.ravel()[len(panels) :]:
        ax.set_visible(False)
    fig.colorbar(image, ax=axes, shrink=0.8, label="success rate over the start headings")
    g = result.grid
    fig.suptitle(
        title or f"{map.name}: {g.n_starts} starts, {g.spacing:g} m cells x {len(g.headings)} headings", fontsize=10
    )
    return fig


def maps_of_tasks_figure(results, *, condition: str = "static", panel_size: float = 2.4) -> Figure:
    """Several maps' success maps under one ``condition``: a row per (result, map) of ``results``, the reference
    first in each."""
    rows = [(r, m, _panels(r, None, [condition])) for r, m in results]
    n_cols = max(len(p) for _, _, p in rows)
    fig = mpl_figure.Figure(figsize=(panel_size * n_cols + 0.9, panel_size * len(rows) + 0.3), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(rows), n_cols, squeeze=False))
    image = None
    for row, (result, m, panels) in zip(axes, rows):
        for ax, (policy, cond) in zip(row, panels):
            image = draw_success_map(ax, result, m, policy, cond)
            ax.set_title(f"{m.name}, {policy}: {result.success_share(policy, cond):.0%}", fontsize=8)
        for ax in row[len(panels) :]:
            ax.set_visible(False)
    fig.colorbar(image, ax=axes, shrink=0.8, label="success over the start headings")
    return fig
