"""The one pipeline behind the CLI and the notebooks: one function per stage, and every parameter declared once.

Stages, each taking and returning plain data (lists of demonstrations, a mixture, a map), so that any source of
demonstrations can come in at the second one:

1. :func:`record_demos` -- the simulator's demonstrator (``lfd demos``, notebook 01);
2. :func:`preprocess` -- filter, trim, resample (notebook 02, and inside ``lfd fit``);
3. :func:`fit` -- the data matrix, K chosen by cross-validation (or given), EM on all demos (``lfd fit``, 03);
4. :func:`retrieve` -- time-driven GMR of the model (notebook 04);
5. :func:`check_reference` -- the paper's §5.2 check on one demonstration (notebook 05);
6. :func:`closed_loop` -- the learned policy from new starts under each condition (``lfd rollout``, 06);
7. :func:`update` -- new demonstrations (:func:`preprocess_onto` the model's time base) into an existing model,
   from its statistics alone (``lfd update``, notebook 10).

Each stage is in its own module, which imports only what that stage runs: :mod:`.demonstrations` (1),
:mod:`.preprocessing` (2, scipy.signal), :mod:`.retrieval` (4), :mod:`.reference` (5), :mod:`.rollouts` (6, with the
checks of a model against the map), and here the fitting (3, 7, scikit-learn), with every stage's names re-exported:
a kernel that runs notebook 04 or 06, or a ROS node, does not import scikit-learn (1.5 s of CPU in every process).

Each stage's parameters are declared with :class:`lfd.params.Param` in :mod:`lfd.pipeline.parameters`: the
default (the only one: the stage functions, the CLI options and the notebooks' ``parameters`` cells take it from
there, and a test checks the notebooks' literal defaults equal it), the allowed values, the limits that keep memory
and time bounded, and the relations between parameters. :func:`~lfd.pipeline.parameters.check_parameters` checks a
dict of values against them; the CLI checks its options with it, the sweep checks every run of its grid with it
before anything runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from lfd.data.demos import Demonstration, ProcessedDemos
from lfd.data.matrix import build_data_matrix, default_variables
from lfd.data.preprocess import ROBOT_WINDOW
from lfd.models.gmm import GMMEstimator
from lfd.models.selection import select_n_components
from lfd.models.stable import StableDS
from lfd.params import ParameterError
from lfd.pipeline.demonstrations import demos_metrics, describe_demo, on_map, record_demos, save_demo_files
from lfd.pipeline.parameters import check_parameters, default
from lfd.pipeline.preprocessing import preprocess, preprocess_metrics
from lfd.pipeline.reference import ROBOT_DEMO_DURATION, ReferenceCheck, check_reference
from lfd.pipeline.retrieval import RETRIEVED, Retrieval, retrieval_rmse, retrieve
from lfd.pipeline.rollouts import (
    check_model,
    closed_loop,
    closed_loop_header,
    closed_loop_metrics,
    closed_loop_models,
    closed_loop_plan,
    closed_loop_values,
    closed_loops,
    obstacle_sources,
    start_seed,
)

__all__ = [
    "start_seed",
    "record_demos",
    "save_demo_files",
    "demos_metrics",
    "on_map",
    "describe_demo",
    "preprocess",
    "preprocess_metrics",
    "RETRIEVED",
    "Retrieval",
    "retrieve",
    "retrieval_rmse",
    "ROBOT_DEMO_DURATION",
    "ReferenceCheck",
    "check_reference",
    "check_model",
    "closed_loop_plan",
    "closed_loop",
    "obstacle_sources",
    "closed_loop_header",
    "closed_loop_metrics",
    "closed_loop_values",
    "closed_loops",
    "closed_loop_models",
    "FitResult",
    "fit",
    "units_info",
    "fit_from_demos",
    "fit_metrics",
    "UpdateResult",
    "preprocess_onto",
    "update",
    "fit_stable_from_demos",
]

# fit_stable_from_demos takes a ``preprocess`` argument that shadows the stage
_preprocess_stage = preprocess


@dataclass
class FitResult:
    """What :func:`fit` produced.

    Attributes
    ----------
    mixture : Mixture
        The model fitted on all demos; ``mixture.info`` records the variables, preprocessing, ``duration`` (the
        common time horizon T_mean [s]), ``map_names`` and, with ``"auto"``, the selection curves.
    estimator : GMMEstimator
    data : DataMatrix
    selection : Selection
        Over ``k_min..k_max`` with ``"auto"``, over the given K otherwise (its held-out score).
    auto : bool
    """

    mixture: object
    estimator: object
    data: object
    selection: object
    auto: bool
    processed: list = field(default_factory=list)

    @property
    def n_components(self) -> int:
        return self.mixture.n_components

    @property
    def score(self) -> tuple[float, float]:
        """The selection score at the fitted K and its spread over folds."""
        at = list(self.selection.k_values).index(self.n_components)
        return float(self.selection.scores[at]), float(self.selection.score_std[at])


def fit(
    processed: Sequence[Demonstration],
    *,
    n_components: int | str = default("n_components"),
    method: str = default("method"),
    k_min: int = default("k_min"),
    k_max: int = default("k_max"),
    n_folds: int = default("n_folds"),
    variables: Sequence[str] | None = None,
    seed: int = default("seed"),
) -> FitResult:
    """Build the data matrix, score K by demo-wise cross-validation (choose it with ``"auto"``), fit EM on all.

    Parameters
    ----------
    processed : ProcessedDemos or sequence of Demonstration
        Processed demos on one time axis (:func:`preprocess`).
    n_components : int or "auto"
    method : {"cv", "cv_loglik", "bic"}
        Selection curve (:func:`lfd.models.selection.select_n_components`).
    k_min, k_max : int
        Range of K tried by ``"auto"``.
    n_folds : int
        Folds over demos (leave-one-demo-out when >= the number of demos).
    variables : sequence of str, optional
        Variables of the data matrix; default what the channels allow of the paper's five
        (:func:`lfd.data.matrix.default_variables`: all five for the robot, t, position, velocity for x, y).
    seed : int
        Seed of the EM initialisation and of the fold split.

    The model's ``info`` records ``units`` (column -> unit, from the channels) and ``channels`` (the demos'
    channel -> unit), which figures and messages label the data with.
    """

    processed = list(processed)
    if variables is None:
        if not processed:
            raise ParameterError("fit: no demonstrations")
        variables = default_variables(processed[0])
    values = dict(
        n_components=n_components,
        method=method,
        k_min=k_min,
        k_max=k_max,
        n_folds=n_folds,
        variables=list(variables),
        seed=seed,
    )
    if processed:
        values.update(n_demos=len(processed), n_samples=len(processed[0]))
    check_parameters(values, "fit")
    data = build_data_matrix(processed, list(variables))
    auto = n_components == "auto"
    k_values = range(k_min, k_max + 1) if auto else [int(n_components)]
    selection = select_n_components(data, k_values, method=method, n_folds=n_folds, random_state=seed)
    k = selection.chosen if auto else int(n_components)
    info = dict(
        variables=list(data.variables),
        duration=float(processed[0].meta["common_duration"]),
        n_demos=len(processed),
        n_samples=int(len(processed[0])),
        preprocess=processed[0].meta["preprocess"],
        map_names=sorted({d.map_name for d in processed} - {""}),
        selection=selection.to_dict() if auto else None,
        **units_info(data, processed[0]),
    )
    est = GMMEstimator(k, random_state=seed).fit(data, info=info)
    return FitResult(est.mixture_, est, data, selection, auto, processed)


def units_info(data, demo: Demonstration) -> dict:
    """What a model records of its data's units: ``units`` (column -> unit) and ``channels`` (channel -> unit)."""
    return {"units": data.unit_of(), "channels": dict(zip(demo.names, demo.units))}


def fit_from_demos(
    demos: Sequence[Demonstration],
    n_components: int | str = default("n_components"),
    *,
    n_samples: int = default("n_samples"),
    filter: str = default("filter"),
    idle: str = default("idle"),
    window: float | None = default("window"),
    **fit_options,
) -> FitResult:
    """:func:`preprocess` then :func:`fit`, from raw demonstrations of any channels (the idle trim and the
    variables chosen from the channels present unless given)."""
    processed = preprocess(demos, n_samples=n_samples, filter=filter, idle=idle, window=window)
    return fit(processed, n_components=n_components, **fit_options)


def fit_metrics(result: FitResult) -> dict:
    """What notebook 03 reports and ``lfd fit`` prints: K, the score at K, EM's result, and with "auto" the
    selection curves."""
    sel, est = result.selection, result.estimator
    score, score_std = result.score
    values = {
        "n_components": result.n_components,
        "auto": result.auto,
        "method": sel.method,
        "rule": sel.rule,
        "score": score,
        "score_std": score_std,
        "bic": est.bic_,
        "log_likelihood": est.log_likelihood_,
        "n_iter": est.n_iter_,
        "converged": est.converged_,
        "n_features": result.data.n_features,
    }
    if result.auto:
        values.update(
            chosen=sel.chosen,
            best_k=sel.best_k,
            k_values=sel.k_values.tolist(),
            scores=sel.scores.tolist(),
            bic_curve=sel.bic.tolist(),
            heldout_loglik=sel.heldout_loglik.tolist(),
            heldout_rmse=sel.heldout_rmse.tolist(),
        )
    return values


@dataclass
class UpdateResult:
    """What :func:`update` produced: the updated ``mixture`` (with its statistics), the ``estimator``, the new
    ``data`` and the ``report`` (:class:`lfd.models.incremental.UpdateReport`; None when the model was fitted)."""

    mixture: object
    estimator: object
    data: object
    report: object = None


def preprocess_onto(mixture, demos: Sequence[Demonstration]) -> ProcessedDemos:
    """:func:`preprocess` new raw demos as the model's own were (its ``info["n_samples"]`` and filter) onto its
    time base ``info["duration"]`` -- not a new common duration."""
    info = mixture.info
    missing = [key for key in ("duration", "n_samples") if not info.get(key)]
    if missing:
        raise ParameterError(
            f"the model records no {' or '.join(missing)} (info), so new demonstrations cannot be "
            f"put on its time base; refit it with lfd fit"
        )
    params = info.get("preprocess") or {}
    filt = params.get("filter", default("filter"))
    # Models written before the idle trim was chosen from the channels trimmed on the controls with a 0.9 s window.
    idle = params.get("idle_source", "controls")
    return preprocess(
        demos,
        n_samples=int(info["n_samples"]),
        filter="none" if filt is None else filt,
        idle="none" if idle is None else idle,
        window=params.get("window", ROBOT_WINDOW) if filt == "savgol" else None,
        duration=float(info["duration"]),
    )


def update(
    processed: Sequence[Demonstration],
    mixture=None,
    *,
    n_components: int | str = default("n_components"),
    update_method: str = default("update_method"),
    forgetting: float = default("forgetting"),
    novelty: str = default("novelty"),
    merge: str = default("merge"),
    variables: Sequence[str] | None = None,
    seed: int = default("seed"),
    forget: str = default("forget"),
) -> UpdateResult:
    """Add processed demos to ``mixture`` from its statistics alone (:meth:`GMMEstimator.partial_fit`); with no
    mixture yet, fit them with ``n_components`` (a number) instead.

    Parameters
    ----------
    processed : ProcessedDemos or sequence of Demonstration
        On the model's time base (:func:`preprocess_onto`); every demo is one block of the update.
    mixture : Mixture, optional
        The model to update, with its statistics (``lfd fit`` keeps them).
    variables : sequence of str, optional
        Of a new model; an existing one keeps its own (``info["variables"]``).

    Returns
    -------
    UpdateResult
        ``mixture.info`` records the update (``updates``), the demos' count and their maps (``map_names``).
    """

    processed = list(processed)
    check_parameters(
        dict(
            update_method=update_method, forgetting=forgetting, novelty=novelty, merge=merge, seed=seed, forget=forget
        ),
        "update",
    )
    if not processed:
        raise ParameterError("update: no demonstrations to add")
    if mixture is None:
        if n_components == "auto":
            raise ParameterError("update: a first model needs a number of components, not 'auto'")
        check_parameters(dict(n_components=n_components), "update")
        data = build_data_matrix(processed, list(variables or default_variables(processed[0])))
        info = dict(
            variables=list(data.variables),
            duration=float(processed[0].meta["common_duration"]),
            n_demos=len(processed),
            n_samples=int(len(processed[0])),
            preprocess=processed[0].meta["preprocess"],
            map_names=sorted({d.map_name for d in processed} - {""}),
            **units_info(data, processed[0]),
        )
        est = GMMEstimator(int(n_components), random_state=seed).fit(data, info=info)
        return UpdateResult(est.mixture_, est, data)
    model_variables = mixture.info.get("variables")
    if not model_variables:
        raise ParameterError(
            "update: the model records no variables (info), so new demos cannot be laid out as "
            "its columns; refit it with lfd fit"
        )
    data = build_data_matrix(processed, list(model_variables))
    est = GMMEstimator(
        mixture.n_components,
        reg_covar=float(mixture.info.get("reg_covar", 1e-6)),
        tol=float(mixture.info.get("tol", 1e-3)),
        random_state=seed,
    )
    est.mixture_ = mixture
    est.partial_fit(
        data, method=update_method, forgetting=forgetting, novelty=novelty == "on", merge=merge == "on", forget=forget
    )
    updated = est.mixture_
    updated.info["map_names"] = sorted(set(mixture.info.get("map_names") or []) | {d.map_name for d in processed})
    return UpdateResult(updated, est, data, est.update_report_)


def fit_stable_from_demos(demos, n_components: int = 6, *, preprocess: dict | None = None, **options):
    """A :class:`lfd.models.stable.StableDS` on the goal-relative positions ``x − g = −(goal delta)`` and planar
    velocities of processed demonstrations (the pipeline's stage :func:`lfd.pipeline.stages.preprocess`, with its
    defaults; ``preprocess`` overrides them).

    Returns
    -------
    StableDS
        With ``info_`` recording the number of demonstrations, the preprocessing and the map names.
    """

    processed = _preprocess_stage(list(demos), **dict(preprocess or {}))
    data = build_data_matrix(processed, ("velocity", "goal_delta"))
    X = -data.X[:, data.slice("goal_delta")]
    V = data.X[:, data.slice("velocity")]
    model = StableDS(n_components, **options).fit(X, V)
    model.info_ = {
        "n_demos": len(processed),
        "preprocess": processed[0].meta.get("preprocess"),
        "map_names": sorted({d.map_name for d in processed}),
        "inputs": "x - goal",
    }
    return model
