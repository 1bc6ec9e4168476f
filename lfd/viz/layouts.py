"""Figures of map families: the layouts drawn with their demonstrations, the frames' Gaussians, retrievals in new
layouts (issue 11, notebook 09)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from lfd.optional import lazy
from lfd.viz.demos import draw_demos, draw_map
from lfd.viz.ellipses import ellipse

mpl_figure = lazy("matplotlib.figure")

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "layouts_figure",
    "draw_frames",
    "frame_gaussians_figure",
    "retrievals_figure",
    "closed_loop_figure",
    "learning_curve_figure",
    "distance_figure",
    "selection_figure",
]

#: Colours of the methods compared on new layouts.
METHOD_COLORS = {"tp": "tab:orange", "world": "tab:blue", "relearn": "tab:green", "demonstrator": "k"}


def _grid(n: int, cols: int, size: float = 3.0) -> tuple[Figure, list]:
    cols = max(1, min(cols, n))
    rows = math.ceil(n / cols)
    fig = mpl_figure.Figure(figsize=(size * cols, size * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, list(axes[:n])


def _demos_of(demos, index: int) -> list:
    return [d for d in demos if (d.meta.get("layout") or {}).get("index") == index]


def layouts_figure(layouts: Sequence, demos: Sequence = (), *, cols: int = 5) -> Figure:
    """One panel per layout: its map and the demonstrations recorded in it."""
    fig, axes = _grid(len(layouts), cols)
    for ax, layout in zip(axes, layouts):
        draw_map(ax, layout.map)
        draw_demos(ax, _demos_of(demos, layout.index), lw=1.0)
        ax.set_title(
            f"layout {layout.index}" + (f" ({layout.attempts} draws)" if layout.attempts > 1 else ""), fontsize=9
        )
        ax.set_xlabel("")
        ax.set_ylabel("")
    return fig


def draw_frames(ax, frames: dict, *, length: float = 0.4, names: Sequence[str] | None = None):
    """Each frame as its two axes (x red, y green) with its name."""
    for name, frame in frames.items():
        if names is not None and name not in names:
            continue
        origin = np.asarray(frame["origin"] if isinstance(frame, dict) else frame[0], dtype=float)
        rot = np.asarray(frame["rotation"] if isinstance(frame, dict) else frame[1], dtype=float)
        for axis, color in ((rot[:, 0], "tab:red"), (rot[:, 1], "tab:green")):
            ax.annotate(
                "",
                xy=origin + length * axis,
                xytext=origin,
                arrowprops=dict(arrowstyle="->", color=color, lw=1.2),
                zorder=8,
            )
        ax.text(*(origin + 0.08), name, fontsize=7, zorder=9)
    return ax


def frame_gaussians_figure(model, frames: dict, map=None, *, columns=("x", "y")) -> Figure:
    """One panel per frame: the components' position Gaussians as that frame sees them (its own coordinates),
    and, last, all of them carried into the layout ``frames`` with their product."""
    n = model.n_frames + 1
    fig, axes = _grid(n, min(n, 4), size=3.4)
    idx = [model.columns.index(c) for c in columns]
    for j, (ax, name) in enumerate(zip(axes, model.frame_names)):
        mix = model.frame_mixture(j)
        for k in range(model.n_components):
            ax.add_patch(
                ellipse(
                    mix.means[k, idx],
                    mix.covariances[k][np.ix_(idx, idx)],
                    facecolor=f"C{k % 10}",
                    alpha=0.35,
                    edgecolor="k",
                    lw=0.5,
                )
            )
        ax.plot(0, 0, "k+", ms=10)
        ax.set_title(f"frame {name!r}", fontsize=9)
        ax.set_aspect("equal")
        ax.autoscale_view()
    ax = axes[-1]
    if map is not None:
        draw_map(ax, map)
    for j, mix in enumerate(model.transformed(frames)):
        for k in range(model.n_components):
            ax.add_patch(
                ellipse(
                    mix.means[k, idx],
                    mix.covariances[k][np.ix_(idx, idx)],
                    facecolor="none",
                    edgecolor=f"C{j % 10}",
                    lw=0.7,
                    alpha=0.8,
                )
            )
    prod = model.mixture_for(frames)
    for k in range(model.n_components):
        ax.add_patch(
            ellipse(
                prod.means[k, idx],
                prod.covariances[k][np.ix_(idx, idx)],
                facecolor="gold",
                alpha=0.6,
                edgecolor="k",
                lw=0.8,
                zorder=7,
            )
        )
    draw_frames(ax, frames, names=model.frame_names)
    ax.set_title("frames carried into the layout (outlines), product (gold)", fontsize=9)
    return fig


def retrievals_figure(items: Sequence[tuple], *, cols: int = 4, n_std: float = 2.0) -> Figure:
    """Panels of (map, retrieved means (n, 2), covariances (n, 2, 2), label[, other paths (list of (n, 2))]):
    the retrieved path with its ±n_std tube over the map."""
    fig, axes = _grid(len(items), cols)
    for ax, item in zip(axes, items):
        map, mean, cov, label = item[:4]
        draw_map(ax, map)
        for k in range(0, len(mean), max(1, len(mean) // 40)):
            ax.add_patch(ellipse(mean[k], cov[k], n_std, facecolor="tab:orange", alpha=0.15, lw=0))
        ax.plot(mean[:, 0], mean[:, 1], color="tab:orange", lw=1.5, zorder=6)
        for path in item[4] if len(item) > 4 else []:
            ax.plot(path[:, 0], path[:, 1], color="k", lw=0.8, ls="--", zorder=6)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("")
        ax.set_ylabel("")
    return fig


def closed_loop_figure(
    result: dict,
    layout_maps: dict,
    *,
    condition: str = "static",
    methods=("tp", "world"),
    cols: int = 4,
    max_layouts: int = 8,
) -> Figure:
    """Panels of new layouts with every method's closed-loop paths (kept with ``keep_paths``), ending in a circle
    where a run reached the goal and a cross where it touched or timed out."""
    layouts = result["layouts"][:max_layouts]
    fig, axes = _grid(len(layouts), cols)
    for ax, entry in zip(axes, layouts):
        draw_map(ax, layout_maps[entry["index"]])
        rows = entry["rows"][condition]
        for method in methods:
            for run in entry["runs"][condition].get(method, []):
                if "path" in run:
                    path = np.asarray(run["path"])
                    ax.plot(path[:, 0], path[:, 1], color=METHOD_COLORS.get(method), lw=0.9, zorder=6)
                    ax.plot(
                        *path[-1],
                        "o" if run["outcome"] == "goal" else "x",
                        ms=5,
                        color=METHOD_COLORS.get(method),
                        zorder=7,
                    )
        for start in entry["starts"]:
            ax.plot(*start[:2], "o", ms=3, color="0.3", zorder=7)
        label = ", ".join(f"{m} {rows[m]['success']}/{rows[m]['n']}" for m in methods if m in rows)
        ax.set_title(f"layout {entry['index']}: {label}", fontsize=8)
        ax.set_xlabel("")
        ax.set_ylabel("")
    return fig


def learning_curve_figure(rows: Sequence[dict]) -> Figure:
    """Closed-loop success on new layouts against the number of training demonstrations."""
    fig = mpl_figure.Figure(figsize=(5.5, 3.8), layout="constrained")
    ax = fig.subplots()
    n = [r["n_demos"] for r in rows]
    ax.plot(n, [r["success_rate"] for r in rows], "o-", color=METHOD_COLORS["tp"], label="TP-GMM")
    for r in rows:
        ax.annotate(
            f"{r['n_train_layouts']} layouts",
            (r["n_demos"], r["success_rate"]),
            fontsize=7,
            textcoords="offset points",
            xytext=(3, -10),
        )
    return _success_axes(fig, ax, "training demonstrations", "success on new layouts")


def distance_figure(result: dict, *, condition: str = "static", methods=("tp", "world")) -> Figure:
    """Per-layout success rate against the layout's distance to the nearest training layout."""
    fig = mpl_figure.Figure(figsize=(5.5, 3.8), layout="constrained")
    ax = fig.subplots()
    for method in methods:
        pts = [
            (l["distance"], l["rows"][condition][method]["success"] / l["rows"][condition][method]["n"])
            for l in result["layouts"]
            if method in l["rows"][condition]
        ]
        if pts:
            d, s = np.array(pts).T
            ax.scatter(d, s, s=14, alpha=0.7, color=METHOD_COLORS.get(method), label=method)
    return _success_axes(
        fig,
        ax,
        "distance to the nearest training layout [m] (RMS over the frames' origins)",
        "success rate of the layout's starts",
    )


def _success_axes(fig: Figure, ax, xlabel: str, ylabel: str) -> Figure:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    ax.legend()
    return fig


def selection_figure(selection) -> Figure:
    """Held-out-layout RMSE of the frame sets tried (greedy steps) and against K with the chosen frames."""
    fig = mpl_figure.Figure(figsize=(11, 3.8), layout="constrained")
    ax_f, ax_k = fig.subplots(1, 2)
    steps = selection.frame_steps
    ax_f.barh(range(len(steps)), [s["rmse"] for s in steps], xerr=[s["rmse_std"] for s in steps], color="0.6")
    ax_f.set_yticks(range(len(steps)), ["+".join(s["frames"]) for s in steps], fontsize=6)
    ax_f.invert_yaxis()
    ax_f.set_xlabel("held-out-layout RMSE of the time-GMR position [m]")
    ax_f.set_title(f"frames (K = {selection.k_frames}): chose {', '.join(selection.frames)}", fontsize=9)
    ax_k.errorbar(selection.k_values, selection.k_rmse, yerr=selection.k_rmse_std, marker="o", capsize=3)
    ax_k.axvline(selection.n_components, color="tab:orange", ls="--", label=f"chosen K = {selection.n_components}")
    ax_k.set_xlabel("K")
    ax_k.set_ylabel("held-out-layout RMSE [m]")
    ax_k.legend()
    ax_k.grid(alpha=0.3)
    return fig
