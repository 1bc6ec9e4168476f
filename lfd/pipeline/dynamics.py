"""Stable dynamical systems fitted to demonstrations, with what they guarantee and what they do: :func:`fit_dynamics`
(``lfd.fit_dynamics``) and :func:`fit_dynamics_command` (``lfd fit --model seds|lpvds|clfdm``).

The methods (:data:`METHODS`):

- ``"seds"``: :class:`lfd.models.stable.StableDS` with ``V = |x − x*|²`` and the gating optimised with the
  linear systems (Khansari-Zadeh & Billard 2011);
- ``"lpvds"``: :class:`~lfd.models.stable.StableDS` with the learned quadratic Lyapunov function (P-QLF) and EM's
  gating kept (Figueroa & Billard 2018);
- ``"clfdm"``: :class:`lfd.models.clf.CLFDM`, the unconstrained GMR corrected at run time by a learned
  control-Lyapunov function (Khansari-Zadeh & Billard 2014).

Demonstrations of any channels (the positions ``columns``, default ``x``, ``y``, in their own unit) are
preprocessed as ``lfd fit`` does (:func:`lfd.pipeline.stages.preprocess`: the noise filter, the idle trim chosen
from the channels, one number of samples), with one difference: only the idle *start* is trimmed. A dynamical
system's demonstrations come to rest at its target, and trimming the idle end would cut their approach at the
trim's speed threshold, so that every demonstration would seem to end moving (and the field would learn to arrive
fast). The velocities are each demonstration's own (:func:`lfd.models.demos.dynamics_data`, which also checks that
the demonstrations end at one point and warns, one line, when they do not end at rest: CLF-DM then overshoots).

The report (:class:`DynamicsFit`'s ``report``, also saved in the model's ``info_["report"]``):

- ``rate`` [1/s]: the guaranteed decay rate of the model's Lyapunov function, ``V(x(t)) ≤ V(x(0)) e^{−rate t}``
  everywhere (the model's ``min_rate_``);
- ``time_to_reach`` [s]: the time after which that bound puts every demonstration's start within
  ``reach_radius`` (:data:`REACH_FRACTION` of the demonstrations' extent) of the target (the model's
  ``time_to_reach``);
- ``final_distance`` [the data's unit]: measured, the distance to the target of the model's own ``integrate``
  from each demonstration's start after that demonstration's duration; ``reach_time`` [s]: the time after which
  that trajectory stays within ``reach_radius`` (None when it is not within by ``horizon``).

For CLF-DM the rate is raised (never lowered) by construction so that every start in the workspace (the
demonstrations' bounding box grown by :data:`WORKSPACE_MARGIN` of the extent) is within ``reach_radius`` of the
target after ``horizon`` times the longest demonstration's duration (:meth:`lfd.models.clf.CLFDM.rate_to_reach`
over the box's corners; the LASA benchmark's rule, :mod:`lfd.studies.lasa_benchmark`); a ``rate`` given as an
option is kept as it is. SEDS and LPV-DS guarantee the rate their fit found (a margin of the data's own rate).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from lfd.data.demos import ProcessedDemos
from lfd.data.loading import load_any_demos
from lfd.data.preprocess import PreprocessError, describe_preprocessing
from lfd.io import prepare_output
from lfd.models.clf import CLFDM, box_corners
from lfd.models.demos import DynamicsDataError
from lfd.models.stable import StableDS
from lfd.params import ParameterError
from lfd.pipeline.parameters import default
from lfd.pipeline.preprocessing import preprocess

__all__ = [
    "METHODS",
    "REACH_FRACTION",
    "REACH_HORIZON",
    "WORKSPACE_MARGIN",
    "DynamicsFit",
    "dynamics_note",
    "fit_dynamics",
    "fit_dynamics_command",
]

#: Method name -> the class and the parameters the method fixes.
METHODS: dict[str, tuple[type, dict]] = {
    "seds": (StableDS, {"lyapunov": "identity", "optimize_gating": True}),
    "lpvds": (StableDS, {"lyapunov": "learned", "optimize_gating": False}),
    "clfdm": (CLFDM, {}),
}

#: The reach ball's radius as a fraction of the demonstrations' extent (the LASA benchmark's tolerance).
REACH_FRACTION = 0.01
#: How long the report integrates, in durations of the longest demonstration, and by when CLF-DM guarantees every
#: start in the workspace within the reach ball: the LASA benchmark's horizon, where CLF-DM's reproduction stops
#: improving with a longer one (a horizon of one duration needs a rate several times the data's, which drags every
#: demonstration off its path along −∇V).
REACH_HORIZON = 6.0
#: The workspace of CLF-DM's guarantee: the demonstrations' bounding box grown by this fraction of their extent.
WORKSPACE_MARGIN = 0.1
#: Integration steps per duration of the longest demonstration.
STEPS_PER_DURATION = 50


class DynamicsFit(NamedTuple):
    """What :func:`fit_dynamics` returns.

    Attributes
    ----------
    model : StableDS or CLFDM
        Fitted; ``info_`` holds :func:`lfd.models.demos.dynamics_data`'s ``info`` (columns, units, target, ...),
        ``method``, ``preprocess`` and ``report``.
    report : dict
        JSON-ready (module docstring): ``method``, ``n_components``, ``columns``, ``units`` (column -> unit),
        ``unit``, ``target``, ``extent``, ``rate`` [1/s], ``reach_fraction``, ``reach_radius``,
        ``time_to_reach`` [s], ``durations`` [s], ``final_distance`` and ``final_distance_max`` [unit],
        ``horizon`` [s], ``reach_time`` [s or None], ``horizon_distance_max`` [unit], ``n_not_at_rest``,
        ``end_speed`` and ``peak_speed`` [unit/s], ``fit_time`` [s]; for CLF-DM ``workspace`` (``lo``, ``hi``:
        the box every start of which is guaranteed within ``reach_radius`` after ``horizon``).
    processed : ProcessedDemos
        The demonstrations the model was fitted to.
    """

    model: StableDS | CLFDM
    report: dict
    processed: ProcessedDemos


def _method(method) -> tuple[type, dict]:
    if not isinstance(method, str) or method not in METHODS:
        raise ParameterError(f"method must be one of {', '.join(map(repr, METHODS))}, got {method!r}")
    return METHODS[method]


def _positive(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 < value < math.inf):
        raise ParameterError(f"{name} must be a positive number, got {value!r}")
    return float(value)


def _estimator(method: str, n_components: int | None, seed: int, max_iter: int | None, options: dict):
    """The unfitted model of ``method``: its preset, ``n_components`` (None: the class's default), the seed, the
    optimiser's iterations (SEDS / LPV-DS: their fit's; CLF-DM: its Lyapunov function's, per start) and
    ``options`` for the class's constructor."""
    cls, preset = _method(method)
    fixed = sorted(set(options) & {*preset, "random_state"})
    if fixed:
        settings = ", ".join(f"{k}={v!r}" for k, v in preset.items())
        raise ParameterError(
            f"fit_dynamics: {', '.join(fixed)} is set by method={method!r} ({settings or 'its defaults'}) or by "
            f"seed; build {cls.__name__} directly for other settings"
        )
    options = dict(options)
    if max_iter is not None:
        if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
            raise ParameterError(f"max_iter must be a positive whole number, got {max_iter!r}")
        if cls is CLFDM:
            options["wsaqf"] = {**dict(options.get("wsaqf") or {}), "max_iter": max_iter}
        else:
            options["max_iter"] = max_iter
    if n_components is not None:
        options["n_components"] = n_components
    return cls(random_state=seed, **preset, **options)


def fit_dynamics(
    demos,
    method: str = "seds",
    n_components: int | None = None,
    seed: int = default("seed"),
    *,
    columns: Sequence[str] | None = None,
    target=None,
    n_samples: int = default("n_samples"),
    filter: str = default("filter"),
    idle: str = default("idle"),
    window: float | None = default("window"),
    horizon: float = REACH_HORIZON,
    max_iter: int | None = None,
    **options,
) -> DynamicsFit:
    """Fit a stable dynamical system to raw demonstrations and measure what it guarantees and does
    (module docstring).

    Parameters
    ----------
    demos : sequence of Demonstration or RawDemos
        Raw demonstrations of any source (a CSV's, ``lfd import``'s, the robot's).
    method : {"seds", "lpvds", "clfdm"}
    n_components : int, optional
        K; default the class's (6 for SEDS / LPV-DS, 8 for CLF-DM).
    seed : int
        The fit's random state.
    columns : sequence of str, optional
        The position channels (default ``x``, ``y``), all in one unit.
    target : array-like (d,), optional
        The attractor [unit]; default the demonstrations' common end (checked: they must end at one point).
    n_samples, filter, idle, window
        Preprocessing, as :func:`lfd.pipeline.stages.preprocess` (only the idle start is trimmed).
    horizon : float
        In durations of the longest demonstration: how long the report integrates, and by when CLF-DM guarantees
        every start in the workspace within the reach ball (its rate raised to do so unless ``rate`` is given).
    max_iter : int, optional
        Optimiser iterations (SEDS / LPV-DS: the fit's; CLF-DM: its Lyapunov function's, per start); default the
        class's.
    **options
        Further parameters of the class (``margin``, ``rate``, ``wsaqf``, ...).

    Raises
    ------
    ParameterError, PreprocessError, DynamicsDataError, StableDSError, CLFDMError
        One line: a bad method, option or preprocessing parameter, demonstrations that do not end at one point or
        lack the channels, a fit that cannot run.

    Warns
    -----
    lfd.models.demos.NotAtRestWarning
        The demonstrations do not end at rest (one line with the speeds).
    """
    model = _estimator(method, n_components, seed, max_iter, options)
    horizon = _positive(horizon, "horizon")
    processed = preprocess(demos, n_samples=n_samples, filter=filter, idle=idle, window=window, keep_end=True)
    model.fit(processed, target=target, columns=columns)
    info = model.info_
    cols = info["columns"]
    positions = [np.asarray(d.channels(cols), dtype=float) for d in processed]
    starts = np.array([p[0] for p in positions])
    durations = np.array([float(d.meta["duration"]) for d in processed])
    extent = float(info["extent"])
    radius = REACH_FRACTION * extent
    longest = float(durations.max())
    report: dict = {}
    if isinstance(model, CLFDM):
        X = np.vstack(positions)
        lo, hi = X.min(axis=0) - WORKSPACE_MARGIN * extent, X.max(axis=0) + WORKSPACE_MARGIN * extent
        if options.get("rate") is None:
            # 0.99: the bound then keeps every sample strictly inside the ball, whatever the rounding at its edge
            needed = model.rate_to_reach(box_corners(lo, hi), 0.99 * radius, horizon * longest)
            if needed > model.min_rate_:
                model.set_rate(needed)
        report["workspace"] = {"lo": lo.tolist(), "hi": hi.tolist()}
    dt = longest / STEPS_PER_DURATION
    traj = model.integrate(starts, horizon * longest, dt)
    dist = np.linalg.norm(traj - model.target_, axis=2)  # (n_steps + 1, n_demos)
    n_steps = len(dist) - 1
    # each start's position at its own demonstration's duration, between the two samples around it
    step = np.minimum(durations / dt, n_steps)
    below = np.minimum(np.floor(step).astype(int), n_steps - 1)
    frac = (step - below)[:, None]
    columns_k = np.arange(len(starts))
    at_end = (1 - frac) * traj[below, columns_k] + frac * traj[below + 1, columns_k]
    final = np.linalg.norm(at_end - model.target_, axis=1)
    outside = dist > radius
    # the time after which each trajectory stays inside: the sample after its last one outside
    inside_from = np.where(outside.any(axis=0), n_steps - np.argmax(outside[::-1], axis=0) + 1, 0)
    reach_time = [None if outside[-1, k] else float(inside_from[k] * dt) for k in range(len(starts))]
    unit = info["units"][cols[0]]
    report = {
        "method": method,
        "n_components": int(model.n_components),
        "columns": list(cols),
        "units": dict(info["units"]),
        "unit": unit,
        "target": [float(v) for v in model.target_],
        "extent": extent,
        "rate": float(model.min_rate_),
        "reach_fraction": REACH_FRACTION,
        "reach_radius": radius,
        "time_to_reach": float(np.max(model.time_to_reach(starts, radius))),
        "durations": durations.tolist(),
        "final_distance": final.tolist(),
        "final_distance_max": float(final.max()),
        "horizon": float(n_steps * dt),
        "reach_time": reach_time,
        "horizon_distance_max": float(dist[-1].max()),
        "n_not_at_rest": int(info["n_not_at_rest"]),
        "end_speed": float(info["end_speed"]),
        "peak_speed": float(info["peak_speed"]),
        "fit_time": float(model.fit_time_),
        **report,
    }
    model.info_ = {**info, "method": method, "preprocess": processed.meta["preprocessing"], "report": report}
    return DynamicsFit(model, report, processed)


def dynamics_note(report: dict) -> str:
    """One line of what a fit guarantees and did, in the data's unit (what ``lfd fit --model`` prints)."""
    unit = f" {report['unit']}" if report["unit"] else ""
    reached = [t for t in report["reach_time"] if t is not None]
    measured = (
        f"measured within it after {max(reached):.3g} s"
        if len(reached) == len(report["reach_time"])
        else f"measured: {len(report['reach_time']) - len(reached)} start(s) not within it after "
        f"{report['horizon']:.3g} s"
    )
    return (
        f"{report['method']}: guaranteed rate {report['rate']:.3g}/s (V <= V0 exp(-rate t)); within "
        f"{100 * report['reach_fraction']:g} % of the extent ({report['reach_radius']:.3g}{unit}) of the target "
        f"after {report['time_to_reach']:.3g} s from every demonstration's start ({measured}); after the "
        f"demonstrations' durations at most {report['final_distance_max']:.3g}{unit} from it"
    )


def fit_dynamics_command(
    demos_path: str | os.PathLike,
    out_path: str | os.PathLike,
    *,
    method: str = "seds",
    n_components: int | None = None,
    seed: int = default("seed"),
    columns: Sequence[str] | None = None,
    target=None,
    n_samples: int = default("n_samples"),
    filter: str = default("filter"),
    idle: str = default("idle"),
    window: float | None = default("window"),
    horizon: float = REACH_HORIZON,
    max_iter: int | None = None,
) -> dict:
    """``lfd fit --model seds|lpvds|clfdm``: load demonstrations (any of our demonstration files),
    :func:`fit_dynamics`, save the model to ``out_path`` atomically (``lfd.stable/1`` or ``lfd.clfdm/1``, read
    back by :func:`lfd.models.files.load_model`).

    Returns
    -------
    dict
        JSON-ready: ``out``, ``model`` (the class), ``n_demos``, ``preprocessing`` (one line) and the report of
        :func:`fit_dynamics`.
    """
    _method(method)
    prepare_output(out_path)
    demos = load_any_demos(demos_path)
    try:
        result = fit_dynamics(
            demos,
            method,
            n_components,
            seed,
            columns=columns,
            target=target,
            n_samples=n_samples,
            filter=filter,
            idle=idle,
            window=window,
            horizon=horizon,
            max_iter=max_iter,
        )
    except (PreprocessError, ParameterError, DynamicsDataError) as exc:
        raise type(exc)(f"{demos_path}: {exc}") from None
    path = result.model.save(out_path)
    return {
        "out": str(path),
        "model": type(result.model).__name__,
        "n_demos": len(demos),
        "preprocessing": describe_preprocessing(result.processed.meta["preprocessing"], result.processed[0]),
        **result.report,
    }
