"""Figures of the maps, the demonstrator's costmap and the demonstrated paths (the paper's Fig. 5 and 6).

Built on ``matplotlib.figure.Figure`` directly (no pyplot, no GUI backend), so they render the same in a notebook,
a test or a headless run. ``draw_map`` is the plain map drawing other figure modules reuse.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lfd.io import atomic_write_bytes
from lfd.optional import lazy
from lfd.world.maps import Box, Map

mpl_figure = lazy("matplotlib.figure")
mpl_patches = lazy("matplotlib.patches")

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["draw_map", "draw_costmap", "draw_demos", "demos_figure", "own_demos_figure", "save_figure"]


def draw_map(
    ax,
    map: Map,
    *,
    goal: bool = True,
    start_region: bool = True,
    moving_box: Box | None = None,
    obstacle_color: str = "0.35",
    wall_color: str = "0.15",
):
    """Draw the arena, walls, obstacles, goal and start region on ``ax`` (metres, equal aspect).

    Parameters
    ----------
    ax : matplotlib Axes
    map : lfd.world.maps.Map
    goal, start_region : bool
        Draw the goal (a star and the goal-tolerance circle) and the start region (dashed rectangle).
    moving_box : Box, optional
        A moving obstacle's footprint to draw (hatched).

    Returns
    -------
    ax
    """
    w, h = map.arena_size
    for b in map.walls:
        ax.add_patch(
            mpl_patches.Rectangle((b.xmin, b.ymin), b.xmax - b.xmin, b.ymax - b.ymin, color=wall_color, lw=0, zorder=3)
        )
    for b in map.boxes:
        ax.add_patch(
            mpl_patches.Rectangle(
                (b.xmin, b.ymin),
                b.xmax - b.xmin,
                b.ymax - b.ymin,
                angle=np.degrees(b.yaw),
                rotation_point="center",
                facecolor=obstacle_color,
                edgecolor="k",
                lw=0.8,
                zorder=3,
            )
        )
    if moving_box is not None:
        b = moving_box
        ax.add_patch(
            mpl_patches.Rectangle(
                (b.xmin, b.ymin),
                b.xmax - b.xmin,
                b.ymax - b.ymin,
                facecolor="none",
                edgecolor="tab:red",
                hatch="//",
                lw=1.0,
                zorder=3,
            )
        )
    if start_region:
        r = map.start_region
        ax.add_patch(
            mpl_patches.Rectangle(
                (r.xmin, r.ymin),
                r.xmax - r.xmin,
                r.ymax - r.ymin,
                fill=False,
                ls="--",
                edgecolor="tab:blue",
                lw=1.0,
                zorder=4,
                label="start region",
            )
        )
    if goal:
        ax.add_patch(
            mpl_patches.Circle(map.goal, map.goal_tolerance, fill=False, edgecolor="tab:green", lw=1.0, zorder=4)
        )
        ax.plot(*map.goal, marker="*", ms=12, color="tab:green", mec="k", zorder=5, ls="none", label="goal")
    t = map.wall_thickness
    ax.set_xlim(-t, w + t)
    ax.set_ylim(-t, h + t)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return ax


def draw_costmap(ax, costmap, *, cmap: str = "viridis_r", colorbar: bool = True, alpha: float = 1.0):
    """Show the planner's cost per metre (lethal cells white) under a map; returns the image."""
    ny, nx = costmap.shape
    r = costmap.resolution
    x0, y0 = costmap.origin - r / 2
    cost = np.ma.masked_invalid(costmap.cost)
    im = ax.imshow(
        cost,
        origin="lower",
        extent=(x0, x0 + nx * r, y0, y0 + ny * r),
        cmap=cmap,
        alpha=alpha,
        interpolation="nearest",
        zorder=1,
    )
    if colorbar:
        ax.figure.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="cost per metre")
    return im


def _start_pose(demo) -> tuple[float, float, float | None]:
    """Start (x, y, heading or None): the demo's ``meta["start"]``, else its first sample."""
    start = demo.meta.get("start")
    if start is not None:
        return float(start[0]), float(start[1]), float(start[2])
    heading = float(demo["theta"][0]) if "theta" in demo.names else None
    return float(demo["x"][0]), float(demo["y"][0]), heading


def draw_demos(ax, demos: list, *, color=None, lw: float = 1.2, starts: bool = True):
    """Plot each demo's recorded (x, y) path (:class:`lfd.data.Demonstration`, channels by name), with its start
    pose as an arrow (a dot when it has no heading)."""
    colors = color or [f"C{i % 10}" for i in range(len(demos))]
    for i, d in enumerate(demos):
        c = colors if isinstance(colors, str) else colors[i]
        ax.plot(d["x"], d["y"], color=c, lw=lw, zorder=6)
        if starts:
            x, y, th = _start_pose(d)
            if th is not None:
                ax.annotate(
                    "",
                    xy=(x + 0.25 * np.cos(th), y + 0.25 * np.sin(th)),
                    xytext=(x, y),
                    arrowprops=dict(arrowstyle="->", color=c, lw=1.2),
                    zorder=7,
                )
            ax.plot(x, y, "o", ms=4, color=c, zorder=7)
    return ax


def demos_figure(map: Map, demos: list, *, costmap) -> Figure:
    """Two panels: (a) the map with its costmap (paper Fig. 5a/b); (b) the demonstrated paths (Fig. 6).

    ``costmap`` is the demonstrator's (:class:`lfd.world.demonstrator.Costmap`), or anything with its ``cost``
    (ny, nx) [per m], ``origin`` (2,) [m], ``resolution`` [m] and ``shape``: figures draw data, they never
    compute it.
    """
    fig = mpl_figure.Figure(figsize=(11, 5), layout="constrained")
    ax_cost, ax_demo = fig.subplots(1, 2)
    draw_costmap(ax_cost, costmap)
    draw_map(ax_cost, map)
    ax_cost.set_title(f"{map.name}: costmap (lethal: white)")
    draw_costmap(ax_demo, costmap, colorbar=False, alpha=0.35)
    draw_map(ax_demo, map)
    draw_demos(ax_demo, demos)
    ax_demo.set_title(f"{map.name}: {len(demos)} demonstrations (recorded motion)")
    return fig


def own_demos_figure(demos: list, title: str = "") -> Figure:
    """A user's demonstrations off any map: their (x, y) paths in their own frame and units, starts as dots and
    ends as crosses, and x, y against time beside them (the recorded samples, idle ends included)."""
    demos = list(demos)
    unit = demos[0].unit("x") if demos else ""
    label = (lambda name: f"{name} [{unit}]") if unit else (lambda name: name)
    fig = mpl_figure.Figure(figsize=(11, 4.5), layout="constrained")
    ax_xy, ax_t = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.2, 1]})
    draw_demos(ax_xy, demos)
    for i, d in enumerate(demos):
        c = f"C{i % 10}"
        ax_xy.plot(d["x"][-1], d["y"][-1], "x", ms=6, color=c, zorder=7)
        ax_t.plot(d.time, d["x"], color=c, lw=1.0)
        ax_t.plot(d.time, d["y"], color=c, lw=1.0, ls="--")
    ax_xy.set(xlabel=label("x"), ylabel=label("y"), aspect="equal")
    ax_xy.set_title(title or f"{len(demos)} demonstrations (start: dot, end: cross)")
    ax_t.set(xlabel="t [s]", ylabel="x (solid), y (dashed)" + (f" [{unit}]" if unit else ""))
    ax_t.set_title("as recorded")
    return fig


def save_figure(fig: Figure, path: str | os.PathLike, *, dpi: int = 120, **savefig) -> Path:
    """Render ``fig`` to PNG (or the format of the suffix) and write it atomically; ``savefig`` goes to
    :meth:`matplotlib.figure.Figure.savefig`."""
    path = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", dpi=dpi, **savefig)
    return atomic_write_bytes(path, buf.getvalue())
