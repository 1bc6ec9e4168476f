"""LASA benchmark figures of :mod:`lfd.studies.lasa_benchmark`: one panel per shape with the learned field's
streamlines, the demonstrations and the reproductions from their starts."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from lfd.optional import lazy

mpl_figure = lazy("matplotlib.figure")

if TYPE_CHECKING:
    from matplotlib.figure import Figure


__all__ = ["shape_grid"]


def shape_grid(shapes, fitted: dict, method: str, *, n_cols: int = 6, grid: int = 40, panel: float = 2.2) -> Figure:
    """A grid of panels, one per shape: streamlines of ``method``'s field (none for a time-driven model), the
    demonstrations (grey), the reproductions from the demonstration starts (blue) and the target (black cross).

    Parameters
    ----------
    shapes : sequence of lfd.studies.lasa_benchmark.Shape
    fitted : dict
        ``(shape name, method) -> (Reproducer, metrics)`` as :func:`lfd.studies.lasa_benchmark.run_benchmark` returns.
    method : str
    grid : int
        Streamline grid points per side over the workspace (the demonstrations' box grown by 10 %).
    """
    n_cols = min(n_cols, len(shapes))
    n_rows = math.ceil(len(shapes) / n_cols)
    fig = mpl_figure.Figure(figsize=(panel * n_cols, panel * n_rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(n_rows, n_cols, squeeze=False)).ravel()
    for ax in axes[len(shapes) :]:
        ax.set_axis_off()
    for ax, shape in zip(axes, shapes):
        rep, result = fitted[(shape.name, method)]
        X = np.vstack(shape.positions)
        ext = shape.extent
        lo, hi = X.min(axis=0) - 0.1 * ext, X.max(axis=0) + 0.1 * ext
        if rep.field is not None:
            gx, gy = np.linspace(lo[0], hi[0], grid), np.linspace(lo[1], hi[1], grid)
            P = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)
            with np.errstate(all="ignore"):
                U = rep.field(P)
            U = np.where(np.isfinite(U), U, 0.0).reshape(grid, grid, 2)
            ax.streamplot(gx, gy, U[..., 0], U[..., 1], density=0.8, color="0.6", linewidth=0.5, arrowsize=0.5)
        for p in shape.positions:
            ax.plot(p[:, 0], p[:, 1], color="0.3", lw=1.2)
        for r in result["demo_rollouts"]:
            ax.plot(r[:, 0], r[:, 1], color="tab:blue", lw=0.9)
        ax.plot(*shape.target, "kx", ms=5)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"{shape.name}\narea {result['swept_area']:.0f}, reach {result['random_reach']:.0%}", fontsize=7)
    fig.suptitle(method)
    return fig
