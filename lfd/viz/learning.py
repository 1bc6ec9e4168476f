"""Figures of the learning stage: preprocessing (paper Fig. 4), GMM encoding and GMR retrieval (Figs. 7-10), EM
convergence (§3) and model selection curves.

Every function builds a :class:`matplotlib.figure.Figure` without pyplot (no global state, no GUI backend); save it
with ``fig.savefig(path)`` or show it as the last expression of a notebook cell.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from lfd.data.checks import BEARINGS
from lfd.data.matrix import DataMatrix
from lfd.models.gmr import GMR
from lfd.models.mixture import Mixture
from lfd.optional import lazy
from lfd.viz.ellipses import ellipse

mpl_figure = lazy("matplotlib.figure")

if TYPE_CHECKING:  # for the annotations: the figures only read the fitted objects' attributes (no scikit-learn)
    from matplotlib.figure import Figure

    from lfd.models.gmm import GMMEstimator
    from lfd.models.selection import Selection

__all__ = ["column_label", "plot_preprocessing", "plot_gmm_gmr", "plot_em_convergence", "plot_model_selection"]


def column_label(name: str, units: Mapping[str, str] | None = None) -> str:
    """``name [unit]`` with the unit from ``units`` (a model's ``info["units"]``, a data matrix's
    :meth:`~lfd.data.matrix.DataMatrix.unit_of`); the bare name when the unit is not known."""
    unit = (units or {}).get(name)
    return f"{name} [{unit}]" if unit else name


def _label(name: str, demo) -> str:
    """``name [unit]``: the unit of a demonstration's channel."""
    unit = demo.unit(name) if demo is not None and name in demo.names else ""
    return f"{name} [{unit}]" if unit else name


def _units(data: DataMatrix, mixture: Mixture) -> dict[str, str]:
    """The columns' units: the data matrix's, else those the model recorded."""
    return data.unit_of() or dict(mixture.info.get("units") or {})


def _is_angle(name: str, demo) -> bool:
    """An angle channel to unwrap for the plot (a heading; bearings jump by nature and are drawn as they are)."""
    return demo.unit(name) == "rad" and name not in BEARINGS


def plot_preprocessing(
    raw: Sequence,
    processed: Sequence,
    fields: Sequence[str] | None = ("x", "y", "theta", "v", "omega", "obstacle_distance"),
    figsize: tuple[float, float] | None = None,
) -> Figure:
    """Raw against processed demonstrations, one row per field (paper Fig. 4).

    Left column: the recorded samples on their own time axes, idle ends included; right column: filtered, trimmed
    and resampled demos on the common time axis. ``raw`` and ``processed`` hold :class:`lfd.data.Demonstration`
    (channels read by name, labelled with their units). Fields the demonstrations do not have are left out;
    ``fields=None`` draws every channel.
    """
    raw, processed = list(raw), list(processed)
    names = raw[0].names if raw else ()
    fields = [f for f in (names if fields is None else fields) if f in names]
    fig = mpl_figure.Figure(figsize=figsize or (10, 1.9 * len(fields)), layout="constrained")
    axes = fig.subplots(len(fields), 2, sharex="col", squeeze=False)
    for k, (r, p) in enumerate(zip(raw, processed)):
        color = f"C{k % 10}"
        for row, name in enumerate(fields):
            y_raw = np.unwrap(r[name]) if _is_angle(name, r) else r[name]
            axes[row, 0].plot(r["t"], y_raw, color=color, lw=0.8)
            axes[row, 1].plot(p["t"], p[name], color=color, lw=0.8)
    for row, name in enumerate(fields):
        axes[row, 0].set_ylabel(_label(name, raw[0] if raw else None))
    axes[0, 0].set_title("recorded")
    axes[0, 1].set_title("filtered, trimmed, resampled")
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s] (common axis)")
    return fig


def plot_gmm_gmr(
    data: DataMatrix,
    mixture: Mixture,
    variables: Sequence[str] = ("position", "goal_delta"),
    n_std: float = 2.0,
    n_query: int = 200,
    time: str = "t",
    figsize: tuple[float, float] | None = None,
) -> Figure:
    """GMM encoding and time-driven GMR retrieval per variable and dimension (paper Figs. 7-10).

    Left column: every demo against time with the components' ``n_std``-sigma ellipses in the (t, dimension)
    plane. Right column: the GMR mean given time with its ``n_std``-sigma band, over the demos.
    """
    units = _units(data, mixture)
    cols = [c for v in variables for c in data.columns_of(v)]
    t_idx = data.index(time)[0]
    gmr = GMR(mixture, time, cols)
    t = data.X[:, t_idx]
    tq = np.linspace(t.min(), t.max(), n_query)
    mean, cov = gmr.predict(tq[:, None])
    fig = mpl_figure.Figure(figsize=figsize or (10, 2.2 * len(cols)), layout="constrained")
    axes = fig.subplots(len(cols), 2, sharex=True, squeeze=False)
    for row, name in enumerate(cols):
        d = data.index(name)[0]
        m_idx = mixture.index(name)[0]
        mt = mixture.index(time)[0]
        for ax in axes[row]:
            for k in range(data.n_demos):
                rows = data.demo_index == k
                ax.plot(t[rows], data.X[rows, d], color="0.6", lw=0.6)
        for k in range(mixture.n_components):
            idx = [mt, m_idx]
            axes[row, 0].add_patch(
                ellipse(
                    mixture.means[k, idx],
                    mixture.covariances[k][np.ix_(idx, idx)],
                    n_std,
                    facecolor=f"C{k % 10}",
                    alpha=0.35,
                    edgecolor=f"C{k % 10}",
                )
            )
        sd = np.sqrt(np.maximum(cov[:, row, row], 0.0))
        axes[row, 1].fill_between(tq, mean[:, row] - n_std * sd, mean[:, row] + n_std * sd, color="C3", alpha=0.3, lw=0)
        axes[row, 1].plot(tq, mean[:, row], color="C3", lw=1.5)
        axes[row, 0].set_ylabel(column_label(name, units))
    axes[0, 0].set_title(f"GMM, K = {mixture.n_components} ({n_std:g} sigma)")
    axes[0, 1].set_title(f"GMR given {time}: mean +- {n_std:g} sigma")
    for ax in axes[-1]:
        ax.set_xlabel(column_label(time, units))
    return fig


def plot_em_convergence(
    history: np.ndarray | GMMEstimator | Mapping[str, np.ndarray | GMMEstimator],
    figsize: tuple[float, float] = (6, 3.5),
) -> Figure:
    """Mean log-likelihood per sample against EM iteration, for one or several labelled fits."""
    if not isinstance(history, Mapping):
        history = {"": history}
    fig = mpl_figure.Figure(figsize=figsize, layout="constrained")
    ax = fig.subplots()
    for label, h in history.items():
        h = np.asarray(getattr(h, "log_likelihood_history_", h))  # a fitted GMMEstimator or its history
        ax.plot(np.arange(1, len(h) + 1), h, marker=".", label=label or None)
    ax.set_xlabel("EM iteration")
    ax.set_ylabel("mean log-likelihood [nats / sample]")
    if any(history):
        ax.legend()
    return fig


def plot_model_selection(
    selection: Selection,
    paper_k: int | None = None,
    figsize: tuple[float, float] = (12, 3.5),
    unit: str | None = None,
) -> Figure:
    """Held-out GMR reconstruction RMSE, held-out log-likelihood and BIC against K, with the chosen K marked;
    ``unit``: the RMSE's (the reconstructed columns'), not drawn when None."""
    k = selection.k_values
    fig = mpl_figure.Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(1, 3)
    axes[0].errorbar(k, selection.heldout_rmse, selection.heldout_rmse_std, marker="o", capsize=3)
    axes[0].set_ylabel(f"held-out RMSE of GMR {'+'.join(selection.target)}" + (f" [{unit}]" if unit else ""))
    axes[1].errorbar(k, selection.heldout_loglik, selection.heldout_loglik_std, marker="o", capsize=3)
    axes[1].set_ylabel("held-out log-likelihood [nats / sample]")
    axes[2].plot(k, selection.bic, marker="o")
    axes[2].set_ylabel("BIC (all data)")
    for ax in axes:
        ax.axvline(selection.chosen, color="C3", ls="--", label=f"chosen K = {selection.chosen}")
        if paper_k is not None:
            ax.axvline(paper_k, color="0.4", ls=":", label=f"paper K = {paper_k}")
        ax.set_xlabel("K")
    axes[0].legend()
    fig.suptitle(f"model selection: {selection.method}, rule {selection.rule}")
    return fig
