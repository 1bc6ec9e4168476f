"""Figures of the LASA benchmark: the grid of shapes (demos and time-driven GMR) and one state-driven field.

Axes carry the channels' own units (mm), read from the data, not assumed.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from lfd.optional import lazy

mpl_figure = lazy("matplotlib.figure")

if TYPE_CHECKING:
    from matplotlib.figure import Figure


__all__ = ["shape_grid", "velocity_field"]


def shape_grid(results: dict, n_cols: int = 6, n_std: float = 2.0) -> Figure:
    """One panel per shape: the processed demos (grey), the GMR mean (red) and its ``n_std`` band at a few times."""
    names = list(results)
    n_rows = math.ceil(len(names) / n_cols)
    fig = mpl_figure.Figure(figsize=(2.2 * n_cols, 2.2 * n_rows), layout="constrained")
    for i, name in enumerate(names):
        r = results[name]
        ax = fig.add_subplot(n_rows, n_cols, i + 1)
        for d in r.processed:
            ax.plot(d["x"], d["y"], color="0.6", lw=0.8)
        ax.plot(r.mean[:, 0], r.mean[:, 1], color="tab:red", lw=1.4)
        sd = np.sqrt(np.trace(r.cov, axis1=1, axis2=2))
        every = slice(None, None, max(1, len(r.time) // 12))
        ax.scatter(
            r.mean[every, 0], r.mean[every, 1], s=(n_std * sd[every]) ** 2 / 4, color="tab:red", alpha=0.15, lw=0
        )
        ax.plot(0, 0, "k+", ms=6)
        ax.set_title(f"{name}\nRMSE {r.metrics['rmse']:.1f} {r.processed.unit('x')}", fontsize=8)
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=6)
    return fig


def velocity_field(result, gmr, n_grid: int = 25) -> Figure:
    """The state-driven GMR's mean velocity over the shape's area, with the demos."""
    paths = [d.channels(["x", "y"]) for d in result.processed]
    lo = np.min([p.min(axis=0) for p in paths], axis=0)
    hi = np.max([p.max(axis=0) for p in paths], axis=0)
    pad = 0.1 * (hi - lo)
    gx, gy = np.meshgrid(
        np.linspace(lo[0] - pad[0], hi[0] + pad[0], n_grid), np.linspace(lo[1] - pad[1], hi[1] + pad[1], n_grid)
    )
    v, _ = gmr.predict(np.column_stack([gx.ravel(), gy.ravel()]))
    fig = mpl_figure.Figure(figsize=(5, 4.5), layout="constrained")
    ax = fig.add_subplot()
    ax.streamplot(
        gx, gy, v[:, 0].reshape(gx.shape), v[:, 1].reshape(gx.shape), color="tab:blue", density=1.0, linewidth=0.7
    )
    for p in paths:
        ax.plot(p[:, 0], p[:, 1], color="0.4", lw=0.8)
    unit = result.processed.unit("x")
    ax.set(title=f"{result.name}: GMR of velocity given position", xlabel=f"x [{unit}]", ylabel=f"y [{unit}]")
    ax.set_aspect("equal", adjustable="datalim")
    return fig
