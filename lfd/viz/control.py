"""Figures of the control policy: the paper's Fig. 11-12 check and closed-loop paths over the map.

Built on ``matplotlib.figure.Figure`` (no pyplot), like :mod:`lfd.viz.demos`; save with
:func:`lfd.viz.demos.save_figure`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from lfd.optional import lazy
from lfd.viz.demos import draw_map
from lfd.world.maps import Map

mpl_figure = lazy("matplotlib.figure")

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["controls_figure", "integrated_path_figure", "closed_loop_figure"]


def controls_figure(check: dict, arrays: dict, title: str = "") -> Figure:
    """Paper Fig. 12: computed (command rate) vs recorded (sensor rate) v and ω, on their own time axes and
    after DTW alignment.

    Parameters
    ----------
    check, arrays : dict
        The two results of :func:`lfd.evaluation.control_check.reference_check`.
    """
    fig = mpl_figure.Figure(figsize=(11, 6), layout="constrained")
    axes = fig.subplots(2, 2)
    units = arrays.get("units", {"v": "m/s", "omega": "rad/s"})
    recorded = arrays.get("controls", "recorded")
    for col, (name, key) in enumerate((("v", "v"), ("ω", "omega"))):
        unit = units[key]
        comp, rec = arrays[f"{key}_cmd"], arrays[f"{key}_rec"]
        path = arrays[f"path_{key}"]
        ax = axes[0, col]
        ax.plot(arrays["t_cmd"], comp, lw=1.2, label=f"computed ({len(comp)} commands)")
        ax.plot(arrays["t_rec"], rec, lw=1.2, alpha=0.8, label=f"{recorded} ({len(rec)} samples)")
        ax.set(xlabel="t [s]", ylabel=f"{name} [{unit}]", title=f"{name} on their own time axes")
        ax.legend(fontsize=8)
        ax = axes[1, col]
        ax.plot(comp[path[:, 0]], lw=1.2, label="computed")
        ax.plot(rec[path[:, 1]], lw=1.2, alpha=0.8, label=recorded)
        ax.set(
            xlabel="aligned step",
            ylabel=f"{name} [{unit}]",
            title=f"after DTW: r = {check[f'corr_{key}']:.3f}, {check[f'dtw_{key}']:.4f} {unit} per pair",
        )
    if title:
        fig.suptitle(title)
    return fig


def integrated_path_figure(map: Map | None, check: dict, arrays: dict, title: str = "") -> Figure:
    """Paper Fig. 11: the path obtained by integrating the computed controls against the reference demo's, over
    the map (``None``: a user's data in its own frame and units, no map)."""
    fig = mpl_figure.Figure(figsize=(5.5, 5.5), layout="constrained")
    ax = fig.subplots()
    unit = arrays.get("units", {}).get("x", "m")
    if map is not None:
        draw_map(ax, map)
    else:
        ax.set(xlabel=f"x [{unit}]", ylabel=f"y [{unit}]", aspect="equal")
    ref, poses = arrays["reference"], arrays["poses"]
    ax.plot(ref[:, 0], ref[:, 1], color="0.3", lw=3, alpha=0.5, zorder=6, label="reference demonstration")
    ax.plot(
        poses[:, 0],
        poses[:, 1],
        color="C1",
        lw=1.4,
        ls="--",
        zorder=7,
        label=f"integrated controls (RMSE {check['path_rmse']:.3g} {unit})",
    )
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title or "integrated controls vs reference path")
    return fig


def closed_loop_figure(map: Map, groups: dict, summaries: dict | None = None, title: str = "") -> Figure:
    """Closed-loop paths over the map, one panel per group: green reached the goal, red collided, orange timed out.

    Parameters
    ----------
    groups : dict of str to list of lfd.evaluation.rollout.Rollout
        Panel title -> rollouts. A title containing "moving" draws the moving box where it stops.
    summaries : dict of str to dict, optional
        Panel title -> :func:`lfd.evaluation.rollout.summarize` result, for the success rate in the title.
    """
    n = max(len(groups), 1)
    fig = mpl_figure.Figure(figsize=(4.6 * n, 4.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, n))
    colours = {"goal": "tab:green", "contact": "tab:red", "timeout": "tab:orange"}
    for ax, (name, rollouts) in zip(axes, groups.items()):
        mo = map.moving_obstacle
        draw_map(ax, map, moving_box=mo.box_at(mo.t_end) if ("moving" in name and mo is not None) else None)
        for r in rollouts:
            ax.plot(r.column("x"), r.column("y"), color=colours[r.outcome], lw=0.9, alpha=0.8, zorder=6)
            ax.plot(*r.start[:2], "o", ms=2.5, color="k", zorder=7)
        rate = (summaries or {}).get(name, {}).get("success_rate")
        if rate is None and rollouts:
            rate = float(np.mean([r.success for r in rollouts]))
        ax.set_title(f"{name}: {rate:.0%} of {len(rollouts)}" if rate is not None else name, fontsize=10)
    if title:
        fig.suptitle(title)
    return fig
