"""Figures of incremental learning (notebook 10): growth against batch refits, and the map change."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from lfd.models.gmr import GMR
from lfd.optional import lazy
from lfd.viz.demos import draw_map

mpl_figure = lazy("matplotlib.figure")
mpl_patches = lazy("matplotlib.patches")
mpl_ticker = lazy("matplotlib.ticker")

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["growth_figure", "map_change_figure", "map_change_paths_figure"]


def growth_figure(growth, title: str = "") -> Figure:
    """Held-out log-likelihood, GMR position error and closed-loop success against the number of demos: the
    grown model in every order (thin; the recorded order thick) and the batch fit (dashed)."""
    panels = [
        ("held-out log-likelihood [nats / row]", growth.loglik, growth.batch_loglik),
        ("held-out GMR position RMSE [m]", growth.rmse, growth.batch_rmse),
    ]
    measured = np.isfinite(growth.success).any()
    fig = mpl_figure.Figure(figsize=(4.6 * (len(panels) + measured), 3.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(panels) + measured))
    n = growth.n_demos
    for ax, (label, grown, batch) in zip(axes, panels):
        for o in range(len(grown)):
            ax.plot(
                n,
                grown[o],
                color="tab:blue",
                lw=2.0 if o == 0 else 0.8,
                alpha=1.0 if o == 0 else 0.6,
                label="one at a time" if o == 0 else ("other orders" if o == 1 else None),
            )
        ax.plot(n, batch, color="k", ls="--", lw=1.5, label="batch refit")
        if len(n) > 2:
            # A model of one demonstration scores far below the rest: keep the scale for the others.
            rest = np.concatenate([grown[:, 1:].ravel(), batch[1:]])
            lo, hi = rest.min(), rest.max()
            pad = 0.1 * (hi - lo) if hi > lo else 0.1 * abs(hi) + 1e-3
            ax.set_ylim(lo - pad, hi + pad)
        ax.set_xlabel("demonstrations learnt")
        ax.set_ylabel(label)
        ax.xaxis.set_major_locator(mpl_ticker.MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    if measured:
        ax = axes[-1]
        ax.plot(n, growth.success, "o-", color="tab:blue", label="one at a time")
        ax.plot(n, growth.batch_success, "s--", color="k", label="batch refit")
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel("demonstrations learnt")
        ax.xaxis.set_major_locator(mpl_ticker.MaxNLocator(integer=True))
        ax.set_ylabel("closed-loop success rate")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def map_change_figure(change, title: str = "") -> Figure:
    """Closed-loop success on the new and on the old map against the new demonstrations added, per forgetting
    factor (0 new demos: the old model)."""
    fig = mpl_figure.Figure(figsize=(9.5, 3.8), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    for ax, (which, values) in zip(axes, (("new map", change.success_new), ("old map", change.success_old))):
        for lam in change.forgetting:
            ax.plot(
                np.arange(len(values[lam])),
                values[lam],
                "o-",
                label=f"forgetting {lam:g}" + (" (off)" if lam == 1.0 else ""),
            )
        if which == "new map" and np.isfinite(change.batch_new_success):
            ax.axhline(change.batch_new_success, color="k", ls=":", lw=1.0, label="batch fit on the new demos")
        ax.set_title(f"success on the {which}")
        ax.set_xlabel("new demonstrations added")
        ax.xaxis.set_major_locator(mpl_ticker.MaxNLocator(integer=True))
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("closed-loop success rate")
    axes[0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def map_change_paths_figure(change, old_map, new_map, *, n_points: int = 200, title: str = "") -> Figure:
    """The time-driven GMR mean path of the model after each update (light to dark), one panel per forgetting
    factor, on the new map; the old obstacles are outlined (dashed)."""

    fig = mpl_figure.Figure(figsize=(4.6 * len(change.forgetting), 4.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(change.forgetting)))
    for ax, lam in zip(axes, change.forgetting):
        draw_map(ax, new_map)
        for b in old_map.boxes:
            ax.add_patch(
                mpl_patches.Rectangle(
                    (b.xmin, b.ymin),
                    b.xmax - b.xmin,
                    b.ymax - b.ymin,
                    fill=False,
                    ls="--",
                    edgecolor="tab:red",
                    lw=1.0,
                    zorder=4,
                )
            )
        models = change.models[lam]
        colors = [(0.2, 0.4, 0.9, 0.25 + 0.75 * i / max(len(models) - 1, 1)) for i in range(len(models))]
        for i, (mix, color) in enumerate(zip(models, colors)):
            times = np.linspace(0.0, float(mix.info["duration"]), n_points)
            mean = GMR(mix, "t", "position").predict_mean(times[:, None])
            ax.plot(
                mean[:, 0],
                mean[:, 1],
                color="0.3" if i == 0 else color,
                lw=2.0 if i in (0, len(models) - 1) else 1.0,
                ls=":" if i == 0 else "-",
                zorder=6,
                label="old model" if i == 0 else (f"after {i} new demos" if i == len(models) - 1 else None),
            )
        ax.set_title(
            f"forgetting {lam:g}: success new {change.success_new[lam][-1]:.0%}, old {change.success_old[lam][-1]:.0%}",
            fontsize=9,
        )
        ax.legend(fontsize=7, loc="lower right")
    if title:
        fig.suptitle(title)
    return fig
