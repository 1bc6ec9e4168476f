"""Figures of a fitted model in its data's own units: a mixture with its GMR retrieval (:func:`mixture_figure`) and
a stable dynamical system with its Lyapunov function and rollouts (:func:`ds_figure`).

The units come from the model: ``Mixture.info["units"]`` (column -> unit) and a stable model's ``info_["columns"]``
and ``info_["units"]`` (its position columns; velocities are in unit + ``/s``). A model saved without them gets
bare names on its axes: nothing claims a unit the model does not record.

Built on ``matplotlib.figure.Figure`` directly (no pyplot, no GUI backend); save with
:func:`lfd.viz.demos.save_figure` (atomic) or show as the last expression of a notebook cell.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from lfd.data.demos import Demonstration
from lfd.models.clf import CLFDM
from lfd.models.gmr import GMR
from lfd.models.mixture import Mixture
from lfd.models.stable import StableDS
from lfd.optional import lazy
from lfd.viz.ellipses import ellipse

mpl_figure = lazy("matplotlib.figure")
mpl_colors = lazy("matplotlib.colors")

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "FigureError",
    "label",
    "mixture_units",
    "ds_columns",
    "demo_positions",
    "check_demos",
    "rollout_step",
    "lyapunov_climb",
    "time_range",
    "mixture_figure",
    "ds_figure",
]

#: The plane a mixture is drawn in, when it has these columns.
POSITION = ("x", "y")
#: Colours: demonstrations, GMR (and a DS's field), mixture components, rollouts, Lyapunov level sets.
_DEMO, _MODEL, _COMPONENTS, _ROLLOUT, _LEVELS = "0.55", "C0", "C4", "C3", "C1"


class FigureError(ValueError):
    """A model or demonstrations a figure cannot be drawn from (one line naming what and why)."""


# --------------------------------------------------------------------------------------------- names and units
def label(name: str, units: Mapping[str, str]) -> str:
    """``name [unit]`` when ``units`` knows a non-empty unit for ``name``, else the bare name."""
    unit = units.get(name)
    return f"{name} [{unit}]" if unit else name


def mixture_units(mixture: Mixture) -> dict[str, str]:
    """The unit of every column the mixture records one for (``info["units"]``), {column: unit}; {} without."""
    units = mixture.info.get("units")
    if not isinstance(units, dict):
        return {}
    return {c: units[c] for c in mixture.columns if isinstance(units.get(c), str) and units[c]}


def ds_columns(model: StableDS | CLFDM) -> tuple[list[str], list[str], dict[str, str]]:
    """Position columns, velocity columns and {column: unit} of a stable model.

    Positions are ``info_["columns"]`` when the model records them (``x1 .. xd`` otherwise), velocities ``v`` +
    the position's name (``vx``); units from ``info_["units"]``, a velocity's the position's + ``/s``.
    """
    info = getattr(model, "info_", None) or {}
    d = int(np.shape(model.target_)[0])
    cols = info.get("columns")
    if not (isinstance(cols, list) and len(cols) == d and all(isinstance(c, str) and c for c in cols)):
        cols = [f"x{i + 1}" for i in range(d)]
    vel = [f"v{c}" for c in cols]
    field = info.get("units")
    recorded: dict = field if isinstance(field, dict) else {}
    units: dict[str, str] = {}
    for c, v in zip(cols, vel):
        unit = recorded.get(c)
        if isinstance(unit, str) and unit:
            units[c], units[v] = unit, f"{unit}/s"
    return list(cols), vel, units


def time_range(mixture: Mixture) -> tuple[float, float]:
    """The span of the model's time axis [s]: ``0 .. info["duration"]`` when recorded, else the ``t`` marginal's
    component means ± 2 standard deviations."""
    if "duration" in mixture.info:
        return 0.0, float(mixture.info["duration"])
    t = mixture.index("t")[0]
    mu, sd = mixture.means[:, t], np.sqrt(mixture.covariances[:, t, t])
    return float((mu - 2 * sd).min()), float((mu + 2 * sd).max())


def _check_channel_units(demos: Sequence[Demonstration], units: Mapping[str, str], names: Sequence[str]) -> None:
    """Refuse demonstrations whose channel unit differs from the model's for the same column: drawn on one axis
    they would be off by the unit's factor."""
    for name in names:
        if name == "t" or not units.get(name):
            continue
        for demo in demos:
            if name in demo.names and demo.unit(name) and demo.unit(name) != units[name]:
                raise FigureError(
                    f"the demonstrations' channel {name!r} is in {demo.unit(name)!r}, the model's in {units[name]!r}"
                )


def check_demos(model: Mixture | StableDS | CLFDM, demos: Sequence[Demonstration]) -> None:
    """Refuse demonstrations a figure of ``model`` cannot draw with it: a channel named like one of the model's
    columns in another unit (both known), or (stable models) missing position channels. :class:`FigureError`."""
    if isinstance(model, Mixture):
        _check_channel_units(demos, mixture_units(model), model.columns)
    else:
        demo_positions(model, demos)


def _legend(ax: Axes, **kwargs) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles, labels, fontsize="small", framealpha=0.85, **kwargs)


# --------------------------------------------------------------------------------------------- mixture
def _tube(mean: np.ndarray, cov: np.ndarray, n_std: float) -> np.ndarray:
    """The outline (2n, 2) of the band ``n_std`` standard deviations across a path (n, 2) with covariances
    (n, 2, 2): the path offset along its normal by ``± n_std sqrt(nᵀ Σ n)``. Where the path stands still (no
    tangent) the nearest moving sample's normal is used."""
    tangent = np.gradient(mean, axis=0)
    norm = np.linalg.norm(tangent, axis=1)
    moving = norm > 1e-9 * max(float(norm.max()), 1e-300)
    if not moving.any():
        normal = np.tile([1.0, 0.0], (len(mean), 1))
    else:
        idx = np.flatnonzero(moving)
        nearest = idx[np.clip(np.searchsorted(idx, np.arange(len(mean))), 0, len(idx) - 1)]
        unit = tangent[nearest] / norm[nearest, None]
        normal = np.column_stack([-unit[:, 1], unit[:, 0]])
    sigma = np.sqrt(np.maximum(np.einsum("ni,nij,nj->n", normal, cov, normal), 0.0))
    offset = n_std * sigma[:, None] * normal
    return np.vstack([mean + offset, (mean - offset)[::-1]])


def _plane_columns(mixture: Mixture) -> tuple[str, str] | None:
    """The two columns of the plane panel: x, y when the model has them, else its first two non-time columns."""
    if all(c in mixture.columns for c in POSITION):
        return POSITION
    rest = [c for c in mixture.columns if c != "t"]
    return (rest[0], rest[1]) if len(rest) >= 2 else None


def mixture_figure(
    mixture: Mixture,
    demos: Sequence[Demonstration] | None = None,
    *,
    n_std: float = 2.0,
    n_query: int = 200,
    figsize: tuple[float, float] | None = None,
    title: str | None = None,
) -> Figure:
    """A mixture in its data's units: the position plane and one panel per other output against time.

    Plane (x against y when the model has both, else its first two non-time columns): the demonstrations as
    recorded, the components' ``n_std``-sigma ellipses (the mixture's marginal on the plane) and, for a model
    with a time column, the GMR mean path given ``t`` with its ``± n_std`` sigma band across the path; for a model
    without one that has the plane's velocities (``vx``, ``vy``), the streamlines of the GMR mean velocity given
    the position. Right column (models with ``t``): every other column's GMR mean given ``t`` and its
    ``± n_std`` sigma band, over the demonstrations' channel of that name when they have it (raw demonstrations
    have no velocities: their positions are not differentiated here, that is what preprocessing does).

    Parameters
    ----------
    mixture : Mixture
        Units from ``info["units"]``; time span from ``info["duration"]`` (:func:`time_range`).
    demos : sequence of Demonstration, optional
        Drawn as they are (raw: their own time axes); a channel named like a column must have the column's unit.
    n_std : float
        Width of ellipses and bands in standard deviations.
    n_query : int
        Query times of the GMR curves.

    Returns
    -------
    Figure

    Raises
    ------
    FigureError
        A model with fewer than two columns besides ``t`` and no ``t`` either, demonstrations in other units.
    """
    if not n_std > 0:
        raise FigureError(f"n_std must be positive, got {n_std!r}")
    units = mixture_units(mixture)
    demos = list(demos or [])
    check_demos(mixture, demos)
    has_t = "t" in mixture.columns
    plane = _plane_columns(mixture)
    others = [c for c in mixture.columns if c != "t" and c not in (plane or ())] if has_t else []
    if plane is None and not others:
        raise FigureError(f"nothing to draw: the model's columns are {', '.join(mixture.columns)}")
    rows = max(len(others), 1)
    if figsize is None:
        figsize = (11.0 if plane and others else 6.5, max(5.0, 2.0 * rows) if others else 5.5)
    fig = mpl_figure.Figure(figsize=figsize, layout="constrained")
    if plane and others:
        grid = fig.add_gridspec(rows, 2, width_ratios=[1.25, 1.0])
        ax_plane = fig.add_subplot(grid[:, 0])
        side = [fig.add_subplot(grid[r, 1]) for r in range(rows)]
    elif plane:
        ax_plane, side = fig.add_subplot(), []
    else:
        ax_plane, side = None, list(fig.subplots(rows, 1, squeeze=False)[:, 0])
    for ax in side[1:]:
        ax.sharex(side[0])
    tq = np.linspace(*time_range(mixture), n_query) if has_t else None

    if ax_plane is not None and plane is not None:
        px, py = plane
        # Bottom to top: the GMR band, the demonstrations, the components' outlines, the GMR mean.
        mean_path = None
        if tq is not None:
            mean_path, cov = GMR(mixture, "t", list(plane)).predict(tq)
            outline = _tube(mean_path, cov, n_std)
            ax_plane.fill(*outline.T, color=_MODEL, alpha=0.22, lw=0, label=f"GMR ±{n_std:g}σ across the path")
        _draw_plane_demos(ax_plane, demos, plane)
        idx = mixture.index(list(plane))
        for k in range(mixture.n_components):
            ax_plane.add_patch(
                ellipse(
                    mixture.means[k, idx],
                    mixture.covariances[k][np.ix_(idx, idx)],
                    n_std,
                    facecolor=mpl_colors.to_rgba(_COMPONENTS, 0.08),
                    edgecolor=_COMPONENTS,
                    lw=1.2,
                    label=f"GMM components ({n_std:g}σ)" if k == 0 else None,
                )
            )
        ax_plane.plot(*mixture.means[:, idx].T, "+", color=_COMPONENTS, ms=8, mew=1.5)
        if mean_path is not None:
            ax_plane.plot(*mean_path.T, color=_MODEL, lw=2.0, label="GMR mean given t")
            ax_plane.plot(*mean_path[0], "o", color=_MODEL, ms=6, mfc="white", label="GMR start (t = 0)")
        elif all(f"v{c}" in mixture.columns for c in plane):
            _gmr_streamlines(ax_plane, mixture, plane, units)
        ax_plane.set_xlabel(label(px, units))
        ax_plane.set_ylabel(label(py, units))
        ax_plane.set_aspect("equal", adjustable="datalim")
        ax_plane.set_title(f"{mixture.n_components} components" + (", GMR given t" if tq is not None else ""))
        _legend(ax_plane, loc="best")

    if tq is not None and side:
        for ax, name in zip(side, others):
            for i, demo in enumerate(d for d in demos if name in d.names):
                ax.plot(demo.time, demo[name], color=_DEMO, lw=0.7, label="demonstrations" if i == 0 else None)
            mean, cov = GMR(mixture, "t", name).predict(tq)
            sd = np.sqrt(np.maximum(cov[:, 0, 0], 0.0))
            ax.fill_between(
                tq,
                mean[:, 0] - n_std * sd,
                mean[:, 0] + n_std * sd,
                color=_MODEL,
                alpha=0.25,
                lw=0,
                label=f"GMR ±{n_std:g}σ",
            )
            ax.plot(tq, mean[:, 0], color=_MODEL, lw=1.8, label="GMR mean given t")
            ax.set_ylabel(label(name, units))
            ax.grid(alpha=0.3)
        for ax in side[:-1]:
            ax.tick_params(labelbottom=False)
        side[-1].set_xlabel(label("t", units))
        _legend(side[0], loc="best")
    if title:
        fig.suptitle(title)
    return fig


def _draw_plane_demos(ax: Axes, demos: Sequence[Demonstration], plane: tuple[str, str]) -> None:
    shown = [d for d in demos if all(c == "t" or c in d.names for c in plane)]
    for i, demo in enumerate(shown):
        ax.plot(
            demo[plane[0]],
            demo[plane[1]],
            color=_DEMO,
            lw=0.8,
            label=f"demonstrations ({len(shown)})" if i == 0 else None,
        )
        ax.plot(demo[plane[0]][0], demo[plane[1]][0], "o", color=_DEMO, ms=3)


def _gmr_streamlines(ax: Axes, mixture: Mixture, plane: tuple[str, str], units: Mapping[str, str]) -> None:
    """A state-driven mixture's GMR mean velocity given the position, as streamlines over the axes' data box."""
    idx = mixture.index(list(plane))
    sd = np.sqrt(mixture.covariances[:, idx, idx])
    lo = (mixture.means[:, idx] - 2.5 * sd).min(axis=0)
    hi = (mixture.means[:, idx] + 2.5 * sd).max(axis=0)
    gx, gy, points = _grid(lo, hi, 40)
    vel = GMR(mixture, list(plane), [f"v{c}" for c in plane]).predict_mean(points)
    ax.streamplot(
        gx,
        gy,
        vel[:, 0].reshape(gx.shape),
        vel[:, 1].reshape(gx.shape),
        color="0.35",
        density=1.0,
        linewidth=0.6,
        arrowsize=0.8,
    )
    ax.plot([], [], color="0.35", lw=0.6, label="GMR velocity given position")


# --------------------------------------------------------------------------------------------- stable systems
def _grid(lo: np.ndarray, hi: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n))
    return gx, gy, np.column_stack([gx.ravel(), gy.ravel()])


def _ds_extent(model: StableDS | CLFDM) -> np.ndarray:
    """The corners (2, 2) of the box ``target ± 1.5 scale`` (scale: the training data's RMS distance from the
    target, which the model keeps): where the model has seen data when no demonstrations say it. (SEDS moves its
    gating means during the fit, so they need not lie near the data.)"""
    scale = model.scale_ if isinstance(model, StableDS) else model.lyapunov_.scale_
    target = np.asarray(model.target_, dtype=float)
    return np.vstack([target - 1.5 * scale, target + 1.5 * scale])


def rollout_step(model: StableDS | CLFDM, duration: float, n_steps: int) -> float:
    """A step [s] for ``model.integrate`` over ``duration``: ``duration / n_steps``, and for a StableDS at most
    ``1 / max_k |A_k|`` (its fastest linear system's rate), well inside RK4's stability bound of about 2.8 / rate;
    always a whole fraction of ``duration``.
    (CLFDM's ``integrate`` holds every step to its Lyapunov decrease whatever the step.)"""
    step = duration / n_steps
    if isinstance(model, StableDS):
        fastest = float(np.linalg.norm(model.A_, ord=2, axis=(1, 2)).max())
        if fastest * step > 1.0:
            step = duration / math.ceil(duration * fastest)  # a whole number of steps: the last sample at duration
    return step


def lyapunov_climb(model: StableDS | CLFDM, paths: np.ndarray) -> tuple[int, int] | None:
    """The first (sample, trajectory) at which trajectories (n_steps + 1, m, d) from ``integrate`` gain Lyapunov
    value, or None: the guarantee makes V fall along every exact trajectory, so a climb means the step was too
    large for the field (beyond rounding: 1e-9 of the start's value)."""
    n, m, d = paths.shape
    V = _lyapunov(model, paths.reshape(-1, d)).reshape(n, m)
    rise = np.diff(V, axis=0) > 1e-9 * np.maximum(V[:1], 1e-300)
    if not rise.any():
        return None
    k, j = np.argwhere(rise)[0]
    return int(k + 1), int(j)


def _padded_box(points: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The bounding box of ``points`` (m, 2) widened by ``margin`` of its size on every side (of the larger side
    for a flat box)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    span = hi - lo
    pad = margin * np.maximum(span, 0.25 * max(float(span.max()), 1e-9))
    return lo - pad, hi + pad


def demo_positions(model: StableDS | CLFDM, demos: Sequence[Demonstration]) -> list[np.ndarray]:
    """Every demonstration's positions (n_i, d) in the model's columns (``info_["columns"]``; a model that records
    none takes the demos' first d channels), checked against the model's units."""
    cols, _, units = ds_columns(model)
    d = len(cols)
    recorded = (getattr(model, "info_", None) or {}).get("columns") == cols
    out = []
    for i, demo in enumerate(demos):
        if recorded:
            missing = [c for c in cols if c not in demo.names]
            if missing:
                raise FigureError(
                    f"demonstration {i} has no channel {missing[0]!r} (channels: {', '.join(demo.names)}); "
                    f"the model's positions are {', '.join(cols)}"
                )
            out.append(demo.channels(cols))
        else:
            if len(demo.names) < d:
                raise FigureError(f"demonstration {i} has {len(demo.names)} channels, the model {d} positions")
            out.append(np.asarray(demo.values[:, :d], dtype=float))
    if recorded:
        _check_channel_units(demos, units, cols)
    return out


def _lyapunov(model: StableDS | CLFDM, X: np.ndarray) -> np.ndarray:
    return model.lyapunov_function(X) if isinstance(model, StableDS) else model.lyapunov_(X)


def _rate_text(model: StableDS | CLFDM) -> str:
    """The guaranteed decay of V along every trajectory, ``V(t) ≤ V(0) exp(−r t)``, as text."""
    rate = 2.0 * model.eps_ if isinstance(model, StableDS) else model.min_rate_
    return f"V(t) ≤ V(0)·exp(−{rate:.3g}/s · t)"


def _describe(model: StableDS | CLFDM) -> str:
    if isinstance(model, StableDS):
        kind = "LPV-DS (learned P)" if model.lyapunov == "learned" else "SEDS"
        return f"{kind}, {len(model.priors_)} linear systems"
    return (
        f"CLF-DM, GMR of {model.gmr_.mixture.n_components} components, {model.lyapunov_.n_asymmetric} asymmetric terms"
    )


def ds_figure(
    model: StableDS | CLFDM,
    demos: Sequence[Demonstration] | None = None,
    *,
    starts: np.ndarray | None = None,
    duration: float | None = None,
    dt: float | None = None,
    n_grid: int = 60,
    margin: float = 0.15,
    n_levels: int = 8,
    density: float = 1.3,
    figsize: tuple[float, float] | None = None,
    title: str | None = None,
) -> Figure:
    """A planar stable dynamical system (:class:`StableDS` or :class:`CLFDM`) in its data's units.

    Streamlines of the field coloured by speed on a grid over the demonstrations' box (or, without them, the
    model's gating components ± 2 sigma) plus ``margin`` of its size on every side; level sets of the Lyapunov
    function (StableDS: ``lyapunov_function``; CLFDM: ``lyapunov_``) spaced evenly in ``sqrt(V)``; rollouts by
    the model's own ``integrate`` from ``starts``; the demonstrations as recorded; the target.

    Parameters
    ----------
    model : StableDS or CLFDM
        Two positions; columns and units from ``info_`` (:func:`ds_columns`).
    demos : sequence of Demonstration, optional
        Their positions (:func:`demo_positions`) are drawn and set the box.
    starts : ndarray (m, 2), optional
        Rollout starts [position units]. Default: the demonstrations' first samples, else the model's recorded
        ``info_["starts"]``, else the box's four corners.
    duration, dt : float, optional
        Rollout length and step [s]. Default duration: twice the longest demonstration, else five times the
        field's median time scale ``|x − x*| / |f(x)|`` over the grid; default dt: :func:`rollout_step` with 300
        steps.
    n_grid : int
        Grid points per axis of the streamlines and level sets.
    margin : float
        Of the box's size, added on every side.
    n_levels : int
        Lyapunov level sets drawn.
    density : float
        Of the streamlines (matplotlib's ``streamplot``).

    Returns
    -------
    Figure
    """
    cols, _, units = ds_columns(model)
    if len(cols) != 2:
        raise FigureError(f"the field figure is planar; this model has {len(cols)} position dimensions")
    target = np.asarray(model.target_, dtype=float)
    paths = demo_positions(model, demos or [])
    if starts is None:
        recorded = (getattr(model, "info_", None) or {}).get("starts")
        if paths:
            starts = np.array([p[0] for p in paths])
        elif recorded is not None and np.shape(recorded)[-1:] == (2,):
            starts = np.atleast_2d(np.asarray(recorded, dtype=float))
    points = np.vstack([*paths, target[None]] + ([np.atleast_2d(starts)] if starts is not None else []))
    if not paths:
        points = np.vstack([points, _ds_extent(model)])
    lo, hi = _padded_box(points, margin)
    if starts is None:
        starts = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    starts = np.atleast_2d(np.asarray(starts, dtype=float))
    if duration is None:
        if demos:
            duration = 2.0 * max(d.duration for d in demos)
        else:
            _, _, probe = _grid(lo, hi, 20)
            dist = np.linalg.norm(probe - target, axis=1)
            speed = np.linalg.norm(model.predict(probe), axis=1)
            ok = speed > 1e-12 * max(float(speed.max()), 1e-300)
            duration = 5.0 * float(np.median(dist[ok] / speed[ok])) if ok.any() else 10.0
    dt = rollout_step(model, duration, 300) if dt is None else dt
    rollouts = model.integrate(starts, duration, dt)  # (n_steps + 1, m, 2)
    # The rollouts may swing out of the data's box before they converge: the field is drawn where they go too.
    lo, hi = _padded_box(np.vstack([points, rollouts.reshape(-1, 2)]), margin)

    gx, gy, grid = _grid(lo, hi, n_grid)
    vel = model.predict(grid)
    speed = np.linalg.norm(vel, axis=1)
    if figsize is None:
        # Equal axes: the figure takes the box's shape, so the axes and the colour bar fill it.
        aspect = float(np.clip((hi[1] - lo[1]) / (hi[0] - lo[0]), 0.35, 1.6))
        figsize = (8.2, 6.4 * aspect + 1.3)
    fig = mpl_figure.Figure(figsize=figsize, layout="constrained")
    ax = fig.add_subplot()
    # The colour scale starts below zero so that the slowest streamlines stay visible, and ends at the 95th
    # percentile: far from the data a linear system's speed grows without bound and would wash out the rest.
    top = float(np.percentile(speed, 95)) or 1.0
    norm = mpl_colors.Normalize(vmin=-0.25 * top, vmax=top)
    stream = ax.streamplot(
        gx,
        gy,
        vel[:, 0].reshape(gx.shape),
        vel[:, 1].reshape(gx.shape),
        color=speed.reshape(gx.shape),
        cmap="Blues",
        norm=norm,
        density=density,
        linewidth=0.7,
        arrowsize=0.8,
    )
    bar = fig.colorbar(stream.lines, ax=ax, shrink=0.9, pad=0.02, extend="max" if speed.max() > top else "neither")
    bar.set_label(label("speed", {"speed": units.get(f"v{cols[0]}", "")}))
    bar.ax.set_ylim(0.0, top)
    V = _lyapunov(model, grid).reshape(gx.shape)
    levels = float(V.max()) * np.linspace(0.0, 1.0, n_levels + 2)[1:-1] ** 2
    ax.contour(gx, gy, V, levels=levels, colors=_LEVELS, linewidths=0.9, linestyles="--")
    ax.plot([], [], color=_LEVELS, lw=0.9, ls="--", label="Lyapunov level sets")
    for i, p in enumerate(paths):
        ax.plot(*p.T, color=_DEMO, lw=0.9, label=f"demonstrations ({len(paths)})" if i == 0 else None)
    for j in range(starts.shape[0]):
        ax.plot(*rollouts[:, j].T, color=_ROLLOUT, lw=1.6, label=f"rollouts ({duration:.3g} s)" if j == 0 else None)
    ax.plot(*starts.T, "o", color=_ROLLOUT, mfc="white", ms=6, label="starts")
    ax.plot(*target, "*", color="k", ms=15, label="target")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel(label(cols[0], units))
    ax.set_ylabel(label(cols[1], units))
    ax.set_aspect("equal", adjustable="box")
    ax.set_title(title or f"{_describe(model)}\nguarantee: {_rate_text(model)}", fontsize="medium")
    _legend(ax, loc="best")
    return fig
