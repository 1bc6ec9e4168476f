"""Figures of what the robots knew (notebook 06): the pose error of the particle filter against dead reckoning
over the noise runs, and one run's tracks and particle clouds next to the truth."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from lfd.optional import lazy
from lfd.viz.demos import draw_map
from lfd.world.maps import Map

mpl_figure = lazy("matplotlib.figure")
mpl_patches = lazy("matplotlib.patches")

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["pose_error_figure", "perception_figure", "pose_errors"]


def pose_errors(traces, step: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position errors [m] of the estimate and of dead reckoning over time for runs' traces.

    Parameters
    ----------
    traces : sequence of ndarray (n_i, 5)
        Per run the columns t, x, y and the estimate's x, y, then (a second block) t, x, y and dead reckoning's
        x, y: ``Rollout.columns(["t", "x", "y", "x_est", "y_est", "x_dr", "y_dr"])``.
    step : float
        Time step [s] of the common axis.

    Returns
    -------
    t : ndarray (k,)
    estimate, dead_reckoning : ndarray (runs, k)
        Each run's error at each time (nan after its end).
    """
    end = max((float(tr[-1, 0]) for tr in traces), default=0.0)
    t = np.arange(0.0, end + step / 2, step)
    est = np.full((len(traces), len(t)), np.nan)
    dr = np.full((len(traces), len(t)), np.nan)
    for i, tr in enumerate(traces):
        keep = t <= tr[-1, 0]
        for out, cols in ((est, [3, 4]), (dr, [5, 6])):
            err = np.hypot(tr[:, cols[0]] - tr[:, 1], tr[:, cols[1]] - tr[:, 2])
            out[i, keep] = np.interp(t[keep], tr[:, 0], err)
    return t, est, dr


def pose_error_figure(traces, title: str = "") -> Figure:
    """Median and 10-90 % band over runs of the position error [m] of the pose the robot used (the particle
    filter) and of dead reckoning on the same runs, over time [s] (:func:`pose_errors`)."""
    t, est, dr = pose_errors(traces)
    fig = mpl_figure.Figure(figsize=(6.4, 3.6), layout="constrained")
    ax = fig.subplots()
    for err, label, color in ((dr, "dead reckoning", "tab:orange"), (est, "particle filter", "tab:blue")):
        with np.errstate(all="ignore"):
            if np.isfinite(err).any():
                lo, mid, hi = np.nanpercentile(err, [10, 50, 90], axis=0)
                ax.fill_between(t, lo, hi, color=color, alpha=0.25, lw=0)
                ax.plot(t, mid, color=color, lw=1.5, label=f"{label} (median, 10-90 %)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position error [m]")
    ax.set_ylim(bottom=0)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title or f"pose error over {len(traces)} runs with odometry and depth noise", fontsize=10)
    return fig


def perception_figure(map: Map, run, perception: dict, *, instants=None, title: str = "") -> Figure:
    """One run on the map: the true path, the estimated one, at a few instants the true moving box, the tracked
    footprints with their velocities (the distance covered in 1 s) and the particle cloud.

    Parameters
    ----------
    run : lfd.evaluation.rollout.Rollout
    perception : dict
        :func:`lfd.evaluation.rollout.record_perception`'s arrays.
    instants : sequence of float, optional
        Times [s] to draw (default five over the run).
    """
    fig = mpl_figure.Figure(figsize=(5.6, 5.6), layout="constrained")
    ax = fig.subplots()
    draw_map(ax, map)
    xy = run.columns(["x", "y"])
    est = run.columns(["x_est", "y_est"])
    ax.plot(xy[:, 0], xy[:, 1], color="k", lw=1.2, label="true path", zorder=6)
    ax.plot(est[:, 0], est[:, 1], color="tab:blue", lw=1.0, ls="--", label="estimated path", zorder=6)
    t = np.asarray(perception["t"], float)
    if len(t):
        instants = np.linspace(t[0], t[-1], 5) if instants is None else np.asarray(instants, float)
        mo = map.moving_obstacle
        for k, when in enumerate(instants):
            i = int(np.argmin(np.abs(t - when)))
            shade = 0.35 + 0.65 * k / max(len(instants) - 1, 1)
            if np.asarray(perception["particles"]).size:
                p = perception["particles"][i]
                ax.plot(p[:, 0], p[:, 1], ".", ms=1.5, color="tab:blue", alpha=shade, zorder=7)
            if mo is not None:
                b = mo.box_at(t[i])
                ax.add_patch(
                    mpl_patches.Rectangle(
                        (b.xmin, b.ymin), b.xmax - b.xmin, b.ymax - b.ymin, fill=False, ec="0.3", ls=":", zorder=7
                    )
                )
            for c, h, v in zip(
                perception["track_position"][i][perception["track_valid"][i]],
                perception["track_half_size"][i][perception["track_valid"][i]],
                perception["track_velocity"][i][perception["track_valid"][i]],
            ):
                ax.add_patch(
                    mpl_patches.Rectangle(
                        tuple(c - h), *(2 * h), fill=False, ec="tab:purple", lw=1.2, alpha=shade, zorder=8
                    )
                )
                ax.annotate(
                    "", xy=tuple(c + v), xytext=tuple(c), arrowprops=dict(arrowstyle="->", color="tab:purple"), zorder=9
                )
                ax.text(c[0], c[1], f"{t[i]:.0f} s", fontsize=7, ha="center", va="center", color="tab:purple")
    ax.plot([], [], color="tab:purple", label="tracked footprint, velocity")
    ax.plot([], [], ":", color="0.3", label="true moving box")
    ax.plot([], [], ".", color="tab:blue", label="particles")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(title or f"{run.outcome}: what the robot knew", fontsize=10)
    return fig
