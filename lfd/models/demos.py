"""Demonstrations as the positions, velocities and target a stable dynamical system is fitted to.

:func:`dynamics_data` is the one route from :class:`lfd.data.Demonstration` (a list, a :class:`~lfd.data.RawDemos`
or :class:`~lfd.data.ProcessedDemos` set) to the arrays of ``StableDS.fit`` and ``CLFDM.fit``:

- positions: the channels ``columns`` (default ``x``, ``y``), in their own unit (one unit for all of them);
- velocities: ``np.gradient`` of each demonstration's positions on its own time [unit/s]. A processed demo's time
  axis was rescaled onto the set's common duration (its ``meta["time_scale"]``); that is undone first, so the
  velocities are the ones demonstrated, not those of the common axis;
- target: the demonstrations' common end (the mean of their last positions) unless one is given.

Two checks on what a stable system with one attractor can learn from them:

- the ends must be one point: with the target taken from the data, a spread of the ends (the largest distance of
  a demonstration's end from their mean) above :data:`END_SPREAD_TOLERANCE` of the extent is a
  :class:`DynamicsDataError` naming the numbers (pass a target to fit anyway);
- they should end at rest: a demonstration whose final speed is above :data:`REST_SPEED_FRACTION` of its peak
  speed gets a one-line :class:`NotAtRestWarning` with the numbers (the field comes to rest at the target, so it
  cannot reproduce a final motion).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from lfd.data.demos import Demonstration, DemoSet

__all__ = [
    "DEFAULT_COLUMNS",
    "END_SPREAD_TOLERANCE",
    "REST_SPEED_FRACTION",
    "DynamicsData",
    "DynamicsDataError",
    "NotAtRestWarning",
    "dynamics_data",
    "fit_inputs",
    "is_demonstrations",
    "speed_unit",
]

#: The position channels of a dynamical system fitted to demonstrations, unless told otherwise.
DEFAULT_COLUMNS = ("x", "y")

#: How far the demonstrations' ends may lie apart, relative to their extent, for their mean to be the target.
#: The model has one attractor and every demonstration is pulled to it: within 5 % each end moves by at most a
#: twentieth of the motion's size (five times the 1 % reach tolerance the fits are judged by, so a spread the
#: reach ball would hide is never an error). Beyond it the demonstrations end at different places (two goals,
#: strokes ending anywhere), and their mean is a point none of them reaches.
END_SPREAD_TOLERANCE = 0.05

#: A demonstration ends at rest when its final speed is at most this fraction of its peak speed. Motion that stops
#: decelerates to a few per cent of its peak or less at the last sample (a robot's demo with its idle end kept: 0;
#: a stroke held at its end: about 1 %); above 5 % the recording stopped while the motion went on. LASA's recordings
#: stop on arrival at the target, at a median of 16 % of their peak speed (178 of its 210 demonstrations above 5 %,
#: in every shape), so a LASA shape is warned about: truly, though the motion lost there is short.
REST_SPEED_FRACTION = 0.05


class DynamicsDataError(ValueError):
    """Demonstrations a stable dynamical system cannot be fitted to as they are (channels, units, ends)."""


class NotAtRestWarning(UserWarning):
    """The demonstrations do not end at rest; the message is one line with the numbers (the CLI prints it so)."""


class DynamicsData(NamedTuple):
    """What :func:`dynamics_data` returns.

    Attributes
    ----------
    X : ndarray (N, d)
        Positions of every demonstration, stacked [unit].
    V : ndarray (N, d)
        Their velocities [unit/s].
    target : ndarray (d,)
        The attractor [unit].
    info : dict
        JSON-ready: ``columns``, ``units`` (column -> unit), ``n_demos``, ``n_samples``, ``target``,
        ``target_source`` ("common end" or "given"), ``extent`` (the largest range of any position column over all
        demonstrations [unit]), ``end_spread`` (the largest distance of an end from the ends' mean [unit]) and
        ``end_spread_fraction`` (of the extent), ``end_distance`` (the largest distance of an end from the target
        [unit]), ``end_speed`` (the largest final speed [unit/s]), ``peak_speed`` (the median of the demonstrations'
        peak speeds [unit/s]), ``n_not_at_rest`` (demonstrations ending above :data:`REST_SPEED_FRACTION` of their
        peak speed).
    starts : ndarray (n_demos, d)
        Every demonstration's first position [unit].
    """

    X: np.ndarray
    V: np.ndarray
    target: np.ndarray
    info: dict
    starts: np.ndarray


def is_demonstrations(data) -> bool:
    """Whether ``data`` is demonstrations (one, a list of them or a set), not arrays."""
    if isinstance(data, (DemoSet, Demonstration)):
        return True
    return isinstance(data, (list, tuple)) and len(data) > 0 and all(isinstance(d, Demonstration) for d in data)


def speed_unit(unit: str) -> str:
    """The unit of a velocity of positions in ``unit``: ``"mm"`` -> ``"mm/s"``, ``""`` -> ``"1/s"``."""
    return f"{unit}/s" if unit else "1/s"


def _quantity(value: float, unit: str) -> str:
    return f"{value:.3g} {unit}" if unit else f"{value:.3g}"


def dynamics_data(demos, columns: Sequence[str] | None = None, target=None) -> DynamicsData:
    """Positions, velocities and the target of demonstrations, checked (module docstring).

    Parameters
    ----------
    demos : Demonstration, sequence of Demonstration, RawDemos or ProcessedDemos
    columns : sequence of str, optional
        The position channels (default :data:`DEFAULT_COLUMNS`), all in one unit.
    target : array-like (d,), optional
        The attractor [unit]; default the demonstrations' common end, checked against
        :data:`END_SPREAD_TOLERANCE`.

    Raises
    ------
    DynamicsDataError
        No demonstrations, a missing channel, units that differ (between the columns or between demonstrations),
        a demonstration with fewer than 2 samples or a bad ``time_scale``, a bad target, or (target not given)
        ends that lie further apart than the tolerance.

    Warns
    -----
    NotAtRestWarning
        Demonstrations ending above :data:`REST_SPEED_FRACTION` of their peak speed.
    """
    if isinstance(demos, Demonstration):
        demos = [demos]
    if not is_demonstrations(demos):
        raise DynamicsDataError(
            f"expected demonstrations (a list of lfd.data.Demonstration or a set), got {demos!r:.80}"
        )
    demos = list(demos)
    columns = tuple(DEFAULT_COLUMNS if columns is None else columns)
    if isinstance(columns, str) or not columns or not all(isinstance(c, str) for c in columns):
        raise DynamicsDataError(f"columns must be position channel names, got {columns!r}")
    if len(set(columns)) != len(columns) or "t" in columns:
        raise DynamicsDataError(f"columns must be distinct channels other than time 't', got {list(columns)}")
    unit = None
    positions, velocities = [], []
    for k, demo in enumerate(demos):
        missing = [c for c in columns if c not in demo.names]
        if missing:
            raise DynamicsDataError(
                f"demo {k} has no channel {', '.join(map(repr, missing))} (channels: {', '.join(demo.names)}); "
                f"choose the position channels (columns=[...]; lfd fit --columns)"
            )
        units = {c: demo.unit(c) for c in columns}
        if len(set(units.values())) > 1:
            raise DynamicsDataError(
                f"demo {k}: the position channels are in different units ({units}); a dynamical system's positions "
                f"share one unit"
            )
        if unit is None:
            unit = units[columns[0]]
        elif units[columns[0]] != unit:
            raise DynamicsDataError(f"demo {k} has its positions in {units[columns[0]]!r}, demo 0 in {unit!r}")
        if len(demo) < 2:
            raise DynamicsDataError(f"demo {k} has {len(demo)} sample(s); a velocity needs at least 2")
        scale = demo.meta.get("time_scale", 1.0)
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (0 < scale < math.inf):
            raise DynamicsDataError(f"demo {k}: meta['time_scale'] must be a positive number, got {scale!r}")
        p = np.array(demo.channels(list(columns)), dtype=float)
        positions.append(p)
        velocities.append(np.gradient(p, np.asarray(demo.time, float) / float(scale), axis=0))
    assert unit is not None
    d = len(columns)
    X, V = np.vstack(positions), np.vstack(velocities)
    starts = np.array([p[0] for p in positions])
    ends = np.array([p[-1] for p in positions])
    extent = float(np.ptp(X, axis=0).max())
    if not extent > 0:
        raise DynamicsDataError(f"the demonstrations never move: every position is {X[0].tolist()}")
    common_end = ends.mean(axis=0)
    spread = float(np.linalg.norm(ends - common_end, axis=1).max())
    if target is None:
        if spread > END_SPREAD_TOLERANCE * extent:
            raise DynamicsDataError(
                f"the demonstrations do not end at one point: an end lies {_quantity(spread, unit)} from their mean "
                f"end, {100 * spread / extent:.3g} % of their extent {_quantity(extent, unit)} (more than "
                f"{100 * END_SPREAD_TOLERANCE:g} %); pass the target (target=[...]; lfd fit --target)"
            )
        target, source = common_end, "common end"
    else:
        given = np.asarray(target, dtype=float).reshape(-1)
        if given.shape != (d,) or not np.all(np.isfinite(given)):
            raise DynamicsDataError(f"target must be {d} finite numbers ({', '.join(columns)}), got {target!r}")
        target, source = given, "given"
    end_speed = np.array([np.linalg.norm(v[-1]) for v in velocities])
    peak = np.array([np.linalg.norm(v, axis=1).max() for v in velocities])
    moving = end_speed > REST_SPEED_FRACTION * peak
    vunit = speed_unit(unit)
    if moving.any():
        warnings.warn(
            f"the demonstrations end at up to {_quantity(float(end_speed.max()), vunit)} ({int(moving.sum())} of "
            f"{len(demos)} above {100 * REST_SPEED_FRACTION:g} % of their peak speed, whose median is "
            f"{_quantity(float(np.median(peak)), vunit)}): the field comes to rest at the target, so it will not "
            f"reproduce their final motion; CLF-DM may overshoot",
            NotAtRestWarning,
            stacklevel=2,
        )
    info = {
        "columns": list(columns),
        "units": dict.fromkeys(columns, unit),
        "n_demos": len(demos),
        "n_samples": int(len(X)),
        "target": [float(v) for v in target],
        "target_source": source,
        "extent": extent,
        "end_spread": spread,
        "end_spread_fraction": spread / extent,
        "end_distance": float(np.linalg.norm(ends - target, axis=1).max()),
        "end_speed": float(end_speed.max()),
        "peak_speed": float(np.median(peak)),
        "n_not_at_rest": int(moving.sum()),
    }
    return DynamicsData(X, V, np.array(target, dtype=float), info, starts)


def fit_inputs(X, y, target, columns, error: type[Exception]) -> tuple:
    """``(X, y, target, info)`` of an estimator's ``fit(X, y, target)``: demonstrations X through
    :func:`dynamics_data` (with its ``info``), position and velocity arrays as given (``info`` empty; the estimator
    checks them). ``error`` is the estimator's error class, for the two ways of mixing them up."""
    if is_demonstrations(X):
        if y is not None:
            raise error("velocities come from the demonstrations: pass y=None with demonstrations")
        data = dynamics_data(X, columns, target)
        return data.X, data.V, data.target, data.info
    if y is None:
        raise error("velocities y are needed with position arrays X (or pass demonstrations as X)")
    return X, y, target, {}
