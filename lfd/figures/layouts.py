"""Figures of map families: the layouts drawn with their demonstrations, the frames' Gaussians, retrievals in new
layouts (issue 11, notebook 09)."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from matplotlib.figure import Figure

from lfd.figures.demos import draw_demos, draw_map
from lfd.figures.ellipses import ellipse

__all__ = ["layouts_figure", "draw_frames", "frame_gaussians_figure", "retrievals_figure"]


def _grid(n: int, cols: int, size: float = 3.0) -> tuple[Figure, list]:
    cols = max(1, min(cols, n))
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(size * cols, size * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, list(axes[:n])


def _demos_of(demos, index: int) -> list:
    return [d for d in demos if (d.info.get("layout") or {}).get("index") == index]


def layouts_figure(layouts: Sequence, demos: Sequence = (), *, cols: int = 5) -> Figure:
    """One panel per layout: its map and the demonstrations recorded in it."""
    fig, axes = _grid(len(layouts), cols)
    for ax, layout in zip(axes, layouts):
        draw_map(ax, layout.map)
        draw_demos(ax, _demos_of(demos, layout.index), lw=1.0)
        ax.set_title(f"layout {layout.index}" + (f" ({layout.attempts} draws)" if layout.attempts > 1 else ""),
                     fontsize=9)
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
            ax.annotate("", xy=origin + length * axis, xytext=origin,
                        arrowprops=dict(arrowstyle="->", color=color, lw=1.2), zorder=8)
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
            ax.add_patch(ellipse(mix.means[k, idx], mix.covariances[k][np.ix_(idx, idx)], facecolor=f"C{k % 10}",
                                 alpha=0.35, edgecolor="k", lw=0.5))
        ax.plot(0, 0, "k+", ms=10)
        ax.set_title(f"frame {name!r}", fontsize=9)
        ax.set_aspect("equal")
        ax.autoscale_view()
    ax = axes[-1]
    if map is not None:
        draw_map(ax, map)
    for j, mix in enumerate(model.transformed(frames)):
        for k in range(model.n_components):
            ax.add_patch(ellipse(mix.means[k, idx], mix.covariances[k][np.ix_(idx, idx)], facecolor="none",
                                 edgecolor=f"C{j % 10}", lw=0.7, alpha=0.8))
    prod = model.mixture_for(frames)
    for k in range(model.n_components):
        ax.add_patch(ellipse(prod.means[k, idx], prod.covariances[k][np.ix_(idx, idx)], facecolor="gold",
                             alpha=0.6, edgecolor="k", lw=0.8, zorder=7))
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
        for path in (item[4] if len(item) > 4 else []):
            ax.plot(path[:, 0], path[:, 1], color="k", lw=0.8, ls="--", zorder=6)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("")
        ax.set_ylabel("")
    return fig
