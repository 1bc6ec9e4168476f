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

Each stage's parameters are declared with :class:`lfd.parameters.Param` right above it: the default (the only
one: the stage functions, the CLI options and the notebooks' ``parameters`` cells take it from here, and a test
checks the notebooks' literal defaults equal it), the allowed values, the limits that keep memory and time
bounded, and the relations between parameters. :func:`check_parameters` checks a dict of values against them;
the CLI checks its options with it, the sweep checks every run of its grid with it before anything runs.

The heavy modules (scikit-learn, scipy's signal processing, the simulator) are imported inside the stages, so
that reading the declarations and checking values stays fast.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from lfd.data.sources.lasa import SHAPES as LASA_SHAPES
from lfd.io import Demo, prepare_output
from lfd.maps import Map, MapError, load_map
from lfd.notebook import is_plain_name
from lfd.parameters import Param, ParameterError, Relation, check
from lfd.preprocess import VARIABLES, PreprocessError

__all__ = [
    "PAPER_K", "PARAMS", "RELATIONS", "DEFAULTS", "ParameterError", "check_parameters", "check_sweep_runs",
    "start_seed", "record_demos", "save_demo_files", "demos_metrics", "preprocess", "preprocess_metrics", "FitResult", "fit",
    "fit_from_demos", "fit_metrics", "Retrieval", "retrieve", "retrieval_rmse", "ReferenceCheck",
    "check_reference", "closed_loop_plan", "closed_loop", "closed_loop_metrics", "check_model",
    "demos_command", "fit_command", "rollout_command", "UPDATE_METHODS", "UpdateResult", "preprocess_onto",
    "update", "update_command",
]

#: The number of components the paper reports (§5: chosen by cross-validation), per task.
PAPER_K = {"task1": 6, "task2": 10}

#: Every declared parameter by name, in declaration order (filled stage by stage below).
PARAMS: dict[str, Param] = {}
#: Constraints between parameters.
RELATIONS: list[Relation] = []


def _declare(*params: Param, relations: Sequence[Relation] = ()) -> None:
    for p in params:
        if p.name in PARAMS:
            raise AssertionError(f"parameter {p.name!r} declared twice")
        PARAMS[p.name] = p
    RELATIONS.extend(relations)


def default(name: str):
    """The declared default of parameter ``name``."""
    return PARAMS[name].default


def check_parameters(values: Mapping, source: str, *, labels: Mapping[str, str] | None = None) -> None:
    """Check parameter values against their declarations (see :func:`lfd.parameters.check`).

    Parameters
    ----------
    values : mapping
        Parameter name -> value; names the pipeline does not declare are ignored.
    source : str
        Where the values come from (a file, ``"<sweep file>: run <name>"``); prefixes the message.
    labels : mapping, optional
        How to name a field in the message instead of its parameter name (e.g. ``{"n_samples": "--samples"}``).

    Raises
    ------
    ParameterError
        One line: the source, the field, the value and the allowed values.
    """
    check(values, source, PARAMS, RELATIONS, labels=labels)


#: Room a sweep's runner needs around a run's folder name for its temporary folders (``.tmp-old-<run>-<hex>``).
RUN_NAME_RESERVE = 32


def _name_max(folder: Path) -> int:
    """Longest file name [bytes] the file system of ``folder`` (or of its nearest existing parent) allows."""
    probe = Path(folder)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        return int(os.pathconf(probe, "PC_NAME_MAX"))
    except (OSError, ValueError):
        return 255


def check_sweep_runs(source: str, runs: Iterable, folder: str | os.PathLike) -> None:
    """Check every run of a sweep's expanded grid before anything runs.

    Parameters
    ----------
    source : str
        The sweep file.
    runs : iterable
        ``(name, parameters)`` pairs, or objects with ``name`` and ``parameters``.
    folder : path
        The sweep's results folder; run names must fit its file system's name limit (``PC_NAME_MAX``, usually
        255 bytes) less :data:`RUN_NAME_RESERVE`.

    Raises
    ------
    ParameterError
        Naming the file, the run, the field, the value and the allowed values.
    """
    folder = Path(folder)
    limit = _name_max(folder)
    if len(folder.name.encode()) > limit:
        raise ParameterError(f"{source}: sweep name {folder.name[:40]!r}... is {len(folder.name.encode())} bytes "
                             f"long; the file system allows folder names of at most {limit} bytes")
    for run in runs:
        name, params = (run.name, run.parameters) if hasattr(run, "parameters") else run
        size = len(str(name).encode())
        if size > limit - RUN_NAME_RESERVE:
            raise ParameterError(f"{source}: field 'run_name': run name {str(name)[:40]!r}... is {size} bytes "
                                 f"long; allowed: at most {limit - RUN_NAME_RESERVE} bytes (the file system's "
                                 f"{limit} less {RUN_NAME_RESERVE} for the runner's temporary folders)")
        check_parameters(params, f"{source}: run {name}")


def start_seed(seed: int, region: str) -> int:
    """The seed of the starts drawn in start ``region`` for a run of seed ``seed``: one stream per (seed, region),
    the same for every condition, so that the conditions are compared on the same starts."""
    from lfd.rollout import REGIONS

    return int(np.random.SeedSequence([int(seed), REGIONS.index(region)]).generate_state(1)[0])


# ---------------------------------------------------------------------------------------------------------------
# 1. Demonstrations (the simulator's demonstrator; other sources come in at stage 2)

#: Largest seed: seeds are stored as 64-bit integers.
SEED_MAX = 2**63 - 1


def _task_problem(value: str) -> str | None:
    try:
        load_map(value)
    except MapError as exc:
        return str(exc)
    return None


_declare(
    Param("task", "task1", str, "map in params/ (task1: one obstacle, task2: two) or a map file",
          check=_task_problem, explains=True,
          allowed_text="a map name in params/ (task1, task2, ...) or a map YAML file"),
    Param("seed", 0, int, "seed of the starts, idle times, sensor noise, EM initialisation and folds",
          low=0, high=SEED_MAX),
    Param("n_demos", 10, int, "training demonstrations (at least 2: model selection holds demos out)",
          low=2, high=500),
    Param("n_heldout", 3, int, "extra demonstrations kept for testing the GMR", low=0, high=500),
    Param("odometry_noise", None, float, "std of odometry noise [m/s, rad/s]; None: the map's value",
          low=0.0, high=1.0, nullable=True),
    Param("source", "sim", str, "where demonstrations come from: 'sim' (the demonstrator) or a path or glob of "
          "ROS bags or CSV files with the Turtlebot channels (lfd.data.commands.load_source)"),
)


def record_demos(map: Map, *, n_demos: int = default("n_demos"), seed: int = default("seed"),
                 n_heldout: int = default("n_heldout"), odometry_noise: float | None = default("odometry_noise"),
                 costmap=None) -> tuple[list[Demo], list[Demo]]:
    """Record ``n_demos + n_heldout`` demonstrations with the costmap demonstrator.

    Demo i does not depend on how many are drawn, so the training set is the same whatever ``n_heldout`` is.

    Returns
    -------
    train, heldout : list of Demo
        The first ``n_demos`` and the ``n_heldout`` after them.
    """
    from lfd.demonstrate import Costmap, record_demonstrations

    check_parameters(dict(n_demos=n_demos, seed=seed, n_heldout=n_heldout, odometry_noise=odometry_noise),
                     "record_demos")
    costmap = costmap if costmap is not None else Costmap(map)
    demos = record_demonstrations(map, n_demos + n_heldout, seed, odometry_noise=odometry_noise, costmap=costmap)
    return demos[:n_demos], demos[n_demos:]


def save_demo_files(out_dir: str | os.PathLike, map: Map, train: Sequence[Demo], heldout: Sequence[Demo] = (), *,
                    seed: int) -> list[Path]:
    """Write ``demos.npz`` (training demos) and, when there are any, ``heldout.npz`` into ``out_dir``."""
    from lfd.io import COMMAND_FIELDS, SAMPLE_FIELDS, save_demos

    out = Path(out_dir)
    meta = {"task": map.name, "seed": int(seed), "map_source": map.source, "sample_fields": list(SAMPLE_FIELDS),
            "command_fields": list(COMMAND_FIELDS)}
    files = [save_demos(out / "demos.npz", train, {**meta, "role": "train"})]
    if heldout:
        files.append(save_demos(out / "heldout.npz", heldout, {**meta, "role": "heldout"}))
    return files


def demos_metrics(train: Sequence[Demo], heldout: Sequence[Demo] = ()) -> dict:
    """What notebook 01 reports and ``lfd demos`` prints: counts, retries, mean duration, arrival time, path
    length [s, m] and the smallest clearance [m] of the training demos."""
    return {
        "n_demos": len(train), "n_heldout": len(heldout),
        "retries": int(sum(d.info.get("retries", 0) for d in [*train, *heldout])),
        "duration_mean": float(np.mean([d.duration for d in train])),
        "arrival_time_mean": float(np.mean([d.info["arrival_time"] for d in train])),
        "path_length_mean": float(np.mean([d.info["path_length"] for d in train])),
        "min_clearance": float(min(d.info["min_clearance"] for d in train)),
    }


# ---------------------------------------------------------------------------------------------------------------
# 2. Preprocessing

FILTERS = ("savgol", "butter", "none")

_declare(
    Param("n_samples", 100, int, "samples per processed demo", low=2, high=2000),
    Param("filter", "savgol", str, "zero-phase noise filter: 'savgol', 'butter' or 'none'", choices=FILTERS),
)


def preprocess(demos: Sequence[Demo], *, n_samples: int = default("n_samples"),
               filter: str = default("filter"), duration: float | None = None) -> list[Demo]:
    """Filter, trim the idle ends and resample every demo onto one time axis (:func:`lfd.preprocess.preprocess_demos`).

    ``duration`` [s], when given, is that time axis (an existing model's: :func:`preprocess_onto`) instead of the
    demos' mean duration. ``demos`` are a list of :class:`lfd.io.Demo` or any source's :class:`lfd.data.RawDemos`
    with the channels the idle trim reads (v, omega).

    Returns
    -------
    list of Demo, or ProcessedDemos for RawDemos
        ``n_samples`` samples each, on ``0 .. T_mean`` [s] (``info["common_duration"]``).
    """
    from lfd.preprocess import preprocess_demos

    check_parameters(dict(n_samples=n_samples, filter=filter), "preprocess")
    return preprocess_demos(demos, n_samples=n_samples, filter=None if filter == "none" else filter,
                            duration=duration)


def preprocess_metrics(processed: Sequence[Demo]) -> dict:
    """What notebook 02 reports: samples, the common duration [s], mean raw duration and idle time trimmed [s]."""
    trimmed = np.array([d.info["raw_duration"] - d.info["duration"] for d in processed])
    return {"n_samples": int(len(processed[0])),
            "common_duration": float(processed[0].info["common_duration"]),
            "raw_duration_mean": float(np.mean([d.info["raw_duration"] for d in processed])),
            "idle_trimmed_mean": float(trimmed.mean())}


# ---------------------------------------------------------------------------------------------------------------
# 3. Encoding: K and EM

#: Largest number of components tried or fitted.
K_MAX = 64
METHODS = ("cv", "cv_loglik", "bic")
#: Variables every model needs: time in, position and velocity out (GMR retrieval, both policies, the check).
REQUIRED_VARIABLES = ("t", "position", "velocity")


def _training_rows(n_demos: int, n_folds: int, n_samples: int) -> int:
    """Rows of the smallest training set of a demo-wise split (leave-one-out when n_folds >= n_demos)."""
    held = math.ceil(n_demos / min(n_folds, n_demos))
    return (n_demos - held) * n_samples


def _largest_k(n_components, k_max) -> int:
    return k_max if n_components == "auto" else n_components


_declare(
    Param("n_components", "auto", int, "K, or 'auto' (cross-validation over k_min..k_max)", low=1, high=K_MAX,
          special=("auto",)),
    Param("method", "cv", str, "selection curve: 'cv' (held-out GMR RMSE), 'cv_loglik' or 'bic'", choices=METHODS),
    Param("k_min", 2, int, "smallest K tried by 'auto'", low=1, high=K_MAX),
    Param("k_max", 12, int, "largest K tried by 'auto'", low=1, high=K_MAX),
    Param("n_folds", 10, int, "folds over demonstrations (a demo is never split; >= n_demos: leave-one-out)",
          low=2, high=500),
    Param("variables", ["t", "position", "velocity", "obstacle_distance", "goal_delta"], list,
          "variables of the data matrix", choices=tuple(VARIABLES), required_items=REQUIRED_VARIABLES),
    relations=(
        Relation(("k_min", "k_max"), lambda lo, hi: lo <= hi, "k_min must not exceed k_max"),
        Relation(("n_components", "k_max", "n_demos", "n_folds", "n_samples"),
                 lambda k, k_max, n, folds, samples: _largest_k(k, k_max) <= _training_rows(n, folds, samples),
                 "the largest K must not exceed the rows of the smallest training fold "
                 "((n_demos - held-out demos) * n_samples)"),
    ),
)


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


def fit(processed: Sequence[Demo], *, n_components: int | str = default("n_components"),
        method: str = default("method"), k_min: int = default("k_min"), k_max: int = default("k_max"),
        n_folds: int = default("n_folds"), variables: Sequence[str] = tuple(default("variables")),
        seed: int = default("seed")) -> FitResult:
    """Build the data matrix, score K by demo-wise cross-validation (choose it with ``"auto"``), fit EM on all.

    Parameters
    ----------
    processed : sequence of Demo
        Processed demos on one time axis (:func:`preprocess`).
    n_components : int or "auto"
    method : {"cv", "cv_loglik", "bic"}
        Selection curve (:func:`lfd.models.selection.select_n_components`).
    k_min, k_max : int
        Range of K tried by ``"auto"``.
    n_folds : int
        Folds over demos (leave-one-demo-out when >= the number of demos).
    variables : sequence of str
        Variables of the data matrix.
    seed : int
        Seed of the EM initialisation and of the fold split.
    """
    from lfd.models.gmm import GMMEstimator
    from lfd.models.selection import select_n_components
    from lfd.preprocess import build_data_matrix

    processed = list(processed)
    values = dict(n_components=n_components, method=method, k_min=k_min, k_max=k_max, n_folds=n_folds,
                  variables=list(variables), seed=seed)
    if processed:
        values.update(n_demos=len(processed), n_samples=len(processed[0]))
    check_parameters(values, "fit")
    data = build_data_matrix(processed, list(variables))
    auto = n_components == "auto"
    k_values = range(k_min, k_max + 1) if auto else [int(n_components)]
    selection = select_n_components(data, k_values, method=method, n_folds=n_folds, random_state=seed)
    k = selection.chosen if auto else int(n_components)
    info = dict(variables=list(data.variables), duration=float(processed[0].info["common_duration"]),
                n_demos=len(processed), n_samples=int(len(processed[0])),
                preprocess=processed[0].info["preprocess"], map_names=sorted({d.map_name for d in processed} - {""}),
                selection=selection.to_dict() if auto else None)
    est = GMMEstimator(k, random_state=seed).fit(data, info=info)
    return FitResult(est.mixture_, est, data, selection, auto, processed)


def fit_from_demos(demos: Sequence[Demo], n_components: int | str = default("n_components"), *,
                   n_samples: int = default("n_samples"), filter: str = default("filter"), **fit_options) -> FitResult:
    """:func:`preprocess` then :func:`fit`, from raw demonstrations."""
    return fit(preprocess(demos, n_samples=n_samples, filter=filter), n_components=n_components, **fit_options)


def fit_metrics(result: FitResult) -> dict:
    """What notebook 03 reports and ``lfd fit`` prints: K, the score at K, EM's result, and with "auto" the
    selection curves."""
    sel, est = result.selection, result.estimator
    score, score_std = result.score
    values = {"n_components": result.n_components, "auto": result.auto, "method": sel.method, "rule": sel.rule,
              "score": score, "score_std": score_std, "bic": est.bic_, "log_likelihood": est.log_likelihood_,
              "n_iter": est.n_iter_, "converged": est.converged_, "n_features": result.data.n_features}
    if result.auto:
        values.update(chosen=sel.chosen, best_k=sel.best_k, k_values=sel.k_values.tolist(),
                      scores=sel.scores.tolist(), bic_curve=sel.bic.tolist(),
                      heldout_loglik=sel.heldout_loglik.tolist(), heldout_rmse=sel.heldout_rmse.tolist())
    return values


# ---------------------------------------------------------------------------------------------------------------
# 4. Retrieval

_declare(Param("n_std", 2.0, float, "width of the drawn band, in standard deviations", low=0.1, high=10.0))

#: GMR outputs retrieved over time, when the model has them.
RETRIEVED = ("position", "velocity", "goal_delta", "obstacle_distance")


@dataclass
class Retrieval:
    """Time-driven GMR of a model on ``times`` (n,) [s]: ``mean`` (n, d) and ``cov`` (n, d, d) of ``outputs``;
    ``position`` is the slice of x, y in them and ``sigma`` (n,) [m] the position's total standard deviation."""

    gmr: object
    outputs: tuple
    times: np.ndarray
    mean: np.ndarray
    cov: np.ndarray
    position: slice
    sigma: np.ndarray
    duration: float


def retrieve(mixture, *, n_points: int = 200) -> Retrieval:
    """GMR of every retrievable variable of ``mixture`` given time, on ``n_points`` times over ``0 .. T``."""
    from lfd.models.gmr import GMR

    variables = mixture.info.get("variables") or []
    outputs = tuple(v for v in RETRIEVED if v in variables)
    gmr = GMR(mixture, "t", list(outputs))
    duration = float(mixture.info["duration"])
    times = np.linspace(0.0, duration, n_points)
    mean, cov = gmr.predict(times[:, None])
    p = gmr.output_slice("position")
    sigma = np.sqrt(np.trace(cov[:, p][:, :, p], axis1=1, axis2=2))
    return Retrieval(gmr, outputs, times, mean, cov, p, sigma, duration)


def retrieval_rmse(retrieval: Retrieval, demos: Sequence[Demo]) -> float:
    """Position RMSE [m] of processed ``demos`` against the GMR mean at the same phase (each demo's time scaled to
    the model's ``0 .. T`` axis)."""
    errs = []
    for d in demos:
        phase_t = d["t"] / d["t"][-1] * retrieval.duration
        mu = retrieval.gmr.predict_mean(phase_t[:, None])[:, retrieval.position]
        errs.append(np.sum((mu - np.column_stack([d["x"], d["y"]])) ** 2, axis=1))
    return float(np.sqrt(np.mean(np.concatenate(errs))))


# ---------------------------------------------------------------------------------------------------------------
# 5. The paper's reference check (§5.2)

POLICIES = ("time", "state", "stable")
#: What ``--policy both`` runs: the paper's policy and its state-driven GMR counterpart.
BOTH_POLICIES = ("time", "state")

_declare(
    Param("reference_demo", 1, int, "which training demo is the reference (the paper uses the second)",
          low=0, high=499),
    Param("policy", "time", str, "'time' (the paper's time-driven GMR), 'state' (GMR on the sensed state) or "
          "'stable' (a stable dynamical system distilled from the model, modulated by the sensed obstacle)",
          choices=POLICIES),
    relations=(
        Relation(("reference_demo", "n_demos"), lambda ref, n: ref < n,
                 "reference_demo must be less than n_demos (demos are numbered from 0)"),
        Relation(("policy", "variables"),
                 lambda policy, v: policy != "state" or {"goal_delta", "obstacle_distance"} <= set(v),
                 "the state-driven policy needs 'goal_delta' and 'obstacle_distance' among the variables"),
    ),
)


#: Longest time axis [s] a model may have (a rollout's time limit is 60 s; the policy tabulates GMR over it).
MAX_DURATION = 3600.0


def check_model(mixture, map: Map, source: str = "the model", *, allow_other_map: bool = False) -> None:
    """Refuse a model that cannot run on ``map``: fitted on another map's demonstrations (its
    ``info["map_names"]``, when recorded; unless ``allow_other_map``), or whose time axis (``info["duration"]``) is not a positive number of
    at most :data:`MAX_DURATION` seconds, or whose means are not within :data:`lfd.io.MAX_ABS_VALUE`."""
    from lfd.io import MAX_ABS_VALUE

    info = mixture.info
    duration = info.get("duration")
    if duration is not None and (isinstance(duration, bool) or not isinstance(duration, (int, float))
                                 or not 0 < duration <= MAX_DURATION):
        raise ParameterError(f"{source}: info.duration {duration!r} is not a time axis (allowed: a number of seconds "
                             f"in (0, {MAX_DURATION:g}])")
    if not np.all(np.abs(mixture.means) <= MAX_ABS_VALUE):
        raise ParameterError(f"{source}: component means beyond ±{MAX_ABS_VALUE:g}: not a model of a robot's motion")
    names = info.get("map_names")
    if names is not None and not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
        raise ParameterError(f"{source}: info.map_names must be a list of map names, got {names!r}")
    if names and map.name not in names and not allow_other_map:
        fitted_on = ", ".join(names)
        raise ParameterError(f"{source}: fitted on demonstrations of {fitted_on}, not of {map.name}: fit a model "
                             f"on {map.name}'s demonstrations (or pass --allow-other-map to run it there anyway)")


def make_policy(kind: str, mixture, map: Map, **options):
    """The time-driven ("time"), state-driven ("state") or stable ("stable") policy of ``mixture`` on ``map``."""
    from lfd.rollout import make_policy as _make

    return _make(kind, mixture, map, **options)


@dataclass
class ReferenceCheck:
    """The §5.2 check of one demo (``metrics``, ``arrays`` of :func:`lfd.control.reference_check`, with the
    closed loop from the demo's start) and that closed-loop ``rollout``."""

    metrics: dict
    arrays: dict
    rollout: object


def check_reference(demos: Sequence[Demo], mixture, map: Map, *, reference_demo: int = default("reference_demo"),
                    policy: str = default("policy"), seed: int = default("seed")) -> ReferenceCheck:
    """Controls computed for ``demos[reference_demo]`` (raw) against its recorded ones, and the policy run in
    closed loop from where that demo starts to move."""
    from lfd import metrics
    from lfd.control import reference_check
    from lfd.rollout import run_rollout

    check_parameters(dict(reference_demo=reference_demo, n_demos=max(len(demos), 2), policy=policy, seed=seed),
                     "check_reference")
    if reference_demo >= len(demos):
        raise ParameterError(f"reference_demo={reference_demo}: only {len(demos)} demonstrations (numbered from 0)")
    check_model(mixture, map)
    check, arrays = reference_check(demos[reference_demo], mixture, map.goal, command_rate=map.command_rate,
                                    v_max=map.robot.v_max, omega_max=map.robot.omega_max)
    start = arrays["poses"][0]                 # x, y, theta where the reference demo starts to move
    ro = run_rollout(map, make_policy(policy, mixture, map), start, seed=seed, reference=False)
    sim_xy = np.column_stack([ro.column("x"), ro.column("y")])
    res = {**check, "path_rmse_integrated": check["path_rmse"], "policy": policy, "reached_goal": ro.success,
           "outcome": ro.outcome, "path_rmse_closed_loop": metrics.path_rmse(sim_xy, arrays["reference"])}
    return ReferenceCheck(res, arrays, ro)


# ---------------------------------------------------------------------------------------------------------------
# 6. Closed loop from new starts

#: Most starts of one condition and region.
MAX_STARTS = 1000

_declare(
    Param("n_starts", 10, int, "starts in the demonstrations' start region", low=1, high=MAX_STARTS),
    Param("n_wide", 10, int, "starts in the wider region around it", low=0, high=MAX_STARTS),
    Param("n_moving", 5, int, "starts with the moving obstacle", low=0, high=MAX_STARTS),
    Param("n_noise", 0, int, "starts with sensor noise (odometry and depth), demonstrations' region", low=0,
          high=MAX_STARTS),
    Param("n_moving_noise", 0, int, "starts with the moving obstacle and sensor noise", low=0, high=MAX_STARTS),
    Param("more_policies", [], list, "further policies run on the same starts", choices=POLICIES),
    Param("reference_store", "_references", str, "folder beside the run folder that keeps the demonstrator's "
          "planned path length per start for the runs beside it ('' plans in every run)",
          check=lambda v: None if is_plain_name(v) else "must be a plain folder name (no '/', not '.' or '..')",
          allowed_text="a plain folder name, or ''"),
)


def closed_loop_plan(n_starts: int = default("n_starts"), n_wide: int = default("n_wide"),
                     n_moving: int = default("n_moving"), n_noise: int = default("n_noise"),
                     n_moving_noise: int = default("n_moving_noise")) -> list[tuple[str, str, int]]:
    """Notebook 06's (condition, region, number of starts): static from the demo region and the wide one, moving,
    noise and moving + noise from the demo region; counts of 0 are left out."""
    check_parameters(dict(n_starts=n_starts, n_wide=n_wide, n_moving=n_moving, n_noise=n_noise,
                          n_moving_noise=n_moving_noise), "closed_loop_plan")
    plan = [("static", "demo", n_starts), ("static", "wide", n_wide), ("moving", "demo", n_moving),
            ("noise", "demo", n_noise), ("moving+noise", "demo", n_moving_noise)]
    return [p for p in plan if p[2] > 0]


def closed_loop(map: Map, mixture, plan: Iterable[tuple[str, str, int]], *, policy: str = default("policy"),
                seed: int = default("seed"), policy_options: dict | None = None, time_limit: float | None = None,
                allow_other_map: bool = False, reference_store=None) -> dict:
    """Run the policy in closed loop for every (condition, region, n) of ``plan``.

    The starts of a region are drawn from :func:`start_seed` ``(seed, region)``: the same for every condition
    (with the same n), so conditions are compared on the same starts. Rollout i's sensor noise comes from the
    stream ``(seed, i)`` (:func:`lfd.rollout.evaluate`). ``reference_store``: a folder that keeps the
    demonstrator's planned path length per start across runs (:mod:`lfd.references`).

    Returns
    -------
    dict
        (condition, region) -> (summary, rollouts): :func:`lfd.rollout.summarize` and the runs.
    """
    from lfd.rollout import CONDITIONS, REGIONS, evaluate_conditions, sample_starts

    plan = list(plan)
    check_parameters(dict(policy=policy, seed=seed), "closed_loop")
    for condition, region, n in plan:
        if condition not in CONDITIONS or region not in REGIONS:
            raise ParameterError(f"closed_loop: unknown condition {condition!r} or region {region!r} (conditions: "
                                 f"{', '.join(CONDITIONS)}; regions: {', '.join(REGIONS)})")
        check_parameters(dict(n_starts=n), f"closed_loop {condition}/{region}")
    check_model(mixture, map, allow_other_map=allow_other_map)
    controller = make_policy(policy, mixture, map, **dict(policy_options or {}))
    # The stable policy modulates by the map's moving box where there is one (its known footprint and velocity:
    # the 57° scan does not see a box crossing from the side); the same field, no second fit.
    knows_box = (policy == "stable" and map.moving_obstacle is not None
                 and "moving_obstacle" not in (policy_options or {}))
    with_box = (make_policy(policy, controller.model, map, **{**dict(policy_options or {}),
                                                               "moving_obstacle": map.moving_obstacle})
                if knows_box and any("moving" in c for c, _, _ in plan) else None)
    starts: dict[tuple[str, int], np.ndarray] = {}
    for condition, region, n in plan:
        if (region, n) not in starts:
            starts[region, n] = sample_starts(map, n, region, seed=start_seed(seed, region))
    # All runs of one controller at once (evaluate_conditions: one simulation per world, one policy call per
    # period for all of them); each rollout is the one a run of its own would give.
    def uses_box(condition: str) -> bool:
        return with_box is not None and "moving" in condition

    results = {}
    for ctrl, mine in ((controller, [run for run in plan if not uses_box(run[0])]),
                       (with_box, [run for run in plan if uses_box(run[0])])):
        if not mine:
            continue
        done = evaluate_conditions(map, ctrl, [(c, starts[r, n]) for c, r, n in mine], seed=seed,
                                   time_limit=time_limit, reference_store=reference_store)
        results.update({(c, r): result for (c, r, _), result in zip(mine, done)})
    return {(c, r): results[c, r] for c, r, _ in plan}


def _stat(summary: dict, key: str, field: str = "mean"):
    value = summary.get(key)
    return value.get(field) if isinstance(value, dict) else value


def closed_loop_metrics(results: dict, policy: str, n_components: int) -> dict:
    """What notebook 06 reports: the static demo-region summary, the wide and moving success rates, and every
    (condition, region)'s summary under ``conditions``."""
    static = results.get(("static", "demo"), ({},))[0]
    values = {"policy": policy, "n_components": n_components,
              "success_rate": static.get("success_rate"), "collisions": static.get("collisions"),
              "min_clearance": _stat(static, "min_clearance"), "path_length": _stat(static, "path_length"),
              "relative_path_length": _stat(static, "relative_path_length"),
              "time_to_goal": _stat(static, "time_to_goal")}
    if ("static", "wide") in results:
        values["wide_success_rate"] = results["static", "wide"][0]["success_rate"]
    if ("moving", "demo") in results:
        values["moving_success_rate"] = results["moving", "demo"][0]["success_rate"]
    values["conditions"] = {f"{c}/{r}": s for (c, r), (s, _) in results.items()}
    return values


# ---------------------------------------------------------------------------------------------------------------
# 7. Incremental learning: new demonstrations into an existing model, without the old ones

#: Update methods of :func:`lfd.models.incremental.update`.
UPDATE_METHODS = ("em", "direct", "generative")
ON_OFF = ("on", "off")


def _forgetting_factors_problem(value) -> str | None:
    if not value or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v <= 1 for v in value):
        return "must hold numbers in (0, 1]"
    return None


def _shift_problem(value) -> str | None:
    if len(value) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and abs(v) <= 100
                                  for v in value):
        return "must be two numbers [dx, dy] in metres"
    return None


_declare(
    Param("update_method", "em", str, "incremental update: 'em' (incremental EM over the model's summary and the "
          "new demos), 'direct' (old statistics held; Calinon & Billard) or 'generative' (refit on samples of the "
          "model plus the new demos)", choices=UPDATE_METHODS),
    Param("forgetting", 1.0, float, "factor on the old statistics at every update (1: keep everything)",
          low=0.001, high=1.0),
    Param("forget", "on_novelty", str, "when the forgetting factor applies: 'on_novelty' (only at an update with a "
          "poorly explained demo: a changed world) or 'always' (every update)", choices=("always", "on_novelty")),
    Param("novelty", "on", str, "add components where new demos are poorly explained ('on' or 'off')",
          choices=ON_OFF),
    Param("merge", "on", str, "merge components that become redundant ('on' or 'off')", choices=ON_OFF),
    Param("n_orders", 3, int, "orders of adding the demos compared (the first: as recorded)", low=1, high=50),
    Param("n_new_demos", 5, int, "demonstrations recorded after the map change", low=2, high=500),
    Param("box_shift", [0.0, -1.0], list, "map change: how far the first obstacle moves, [dx, dy] [m]",
          check=_shift_problem, allowed_text="two numbers [dx, dy] in metres"),
    Param("forgetting_factors", [1.0, 0.001], list, "forgetting factors compared after the map change",
          check=_forgetting_factors_problem, allowed_text="a list of numbers in (0, 1]"),
)


@dataclass
class UpdateResult:
    """What :func:`update` produced: the updated ``mixture`` (with its statistics), the ``estimator``, the new
    ``data`` and the ``report`` (:class:`lfd.models.incremental.UpdateReport`; None when the model was fitted)."""

    mixture: object
    estimator: object
    data: object
    report: object = None


def preprocess_onto(mixture, demos: Sequence[Demo]) -> list[Demo]:
    """:func:`preprocess` new raw demos as the model's own were (its ``info["n_samples"]`` and filter) onto its
    time base ``info["duration"]`` -- not a new common duration."""
    info = mixture.info
    missing = [key for key in ("duration", "n_samples") if not info.get(key)]
    if missing:
        raise ParameterError(f"the model records no {' or '.join(missing)} (info), so new demonstrations cannot be "
                             f"put on its time base; refit it with lfd fit")
    filt = (info.get("preprocess") or {}).get("filter", default("filter"))
    return preprocess(demos, n_samples=int(info["n_samples"]), filter="none" if filt is None else filt,
                      duration=float(info["duration"]))


def update(processed: Sequence[Demo], mixture=None, *, n_components: int | str = default("n_components"),
           update_method: str = default("update_method"), forgetting: float = default("forgetting"),
           novelty: str = default("novelty"), merge: str = default("merge"),
           variables: Sequence[str] | None = None, seed: int = default("seed"),
           forget: str = default("forget")) -> UpdateResult:
    """Add processed demos to ``mixture`` from its statistics alone (:meth:`GMMEstimator.partial_fit`); with no
    mixture yet, fit them with ``n_components`` (a number) instead.

    Parameters
    ----------
    processed : sequence of Demo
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
    from lfd.models.gmm import GMMEstimator
    from lfd.preprocess import build_data_matrix

    processed = list(processed)
    check_parameters(dict(update_method=update_method, forgetting=forgetting, novelty=novelty, merge=merge,
                          seed=seed, forget=forget), "update")
    if not processed:
        raise ParameterError("update: no demonstrations to add")
    if mixture is None:
        if n_components == "auto":
            raise ParameterError("update: a first model needs a number of components, not 'auto'")
        check_parameters(dict(n_components=n_components), "update")
        data = build_data_matrix(processed, list(variables or default("variables")))
        info = dict(variables=list(data.variables), duration=float(processed[0].info["common_duration"]),
                    n_demos=len(processed), n_samples=int(len(processed[0])),
                    preprocess=processed[0].info["preprocess"],
                    map_names=sorted({d.map_name for d in processed} - {""}))
        est = GMMEstimator(int(n_components), random_state=seed).fit(data, info=info)
        return UpdateResult(est.mixture_, est, data)
    model_variables = mixture.info.get("variables")
    if not model_variables:
        raise ParameterError("update: the model records no variables (info), so new demos cannot be laid out as "
                             "its columns; refit it with lfd fit")
    data = build_data_matrix(processed, list(model_variables))
    est = GMMEstimator(mixture.n_components, reg_covar=float(mixture.info.get("reg_covar", 1e-6)),
                       tol=float(mixture.info.get("tol", 1e-3)), random_state=seed)
    est.mixture_ = mixture
    est.partial_fit(data, method=update_method, forgetting=forgetting, novelty=novelty == "on", merge=merge == "on",
                    forget=forget)
    updated = est.mixture_
    updated.info["map_names"] = sorted(set(mixture.info.get("map_names") or []) | {d.map_name for d in processed})
    return UpdateResult(updated, est, data, est.update_report_)


# ---------------------------------------------------------------------------------------------------------------
# Commands: files in, files out (what the CLI runs)

def demos_command(task: str, out_dir: str | os.PathLike, *, n_demos: int = default("n_demos"),
                  seed: int = default("seed"), n_heldout: int = default("n_heldout"),
                  odometry_noise: float | None = default("odometry_noise"), figure: bool = True) -> dict:
    """``lfd demos``: record demonstrations into ``out_dir``: ``demos.npz`` (training), ``heldout.npz`` (when
    ``n_heldout > 0``) and the Fig. 5/6-like ``demos.png``.

    Returns
    -------
    dict
        JSON-ready: task, n, seed, retries (total), failures, files, ``metrics`` (as notebook 01 reports them)
        and per-demo duration, path length, arrival time, minimum clearance and final distance.
    """
    from lfd.demonstrate import Costmap

    check_parameters(dict(task=task, n_demos=n_demos, seed=seed, n_heldout=n_heldout,
                          odometry_noise=odometry_noise), "demos")
    out = prepare_output(out_dir, folder=True)
    m = load_map(task)
    cm = Costmap(m)
    train, heldout = record_demos(m, n_demos=n_demos, seed=seed, n_heldout=n_heldout,
                                  odometry_noise=odometry_noise, costmap=cm)
    files = [str(f) for f in save_demo_files(out, m, train, heldout, seed=seed)]
    if figure:
        from lfd.figures.demos import demos_figure, save_figure
        files.append(str(save_figure(demos_figure(m, train, costmap=cm), out / "demos.png")))
    metrics = demos_metrics(train, heldout)
    return {
        "task": m.name, "n": int(n_demos), "n_heldout": int(n_heldout), "seed": int(seed),
        "retries": metrics["retries"], "failures": [f for d in [*train, *heldout] for f in d.info["failures"]],
        "files": files, "metrics": metrics,
        "demos": [{"duration": d.duration, "path_length": d.info["path_length"],
                   "arrival_time": d.info["arrival_time"], "min_clearance": d.info["min_clearance"],
                   "final_distance": d.info["final_distance"]} for d in train],
    }


def fit_command(demos_path: str | os.PathLike, out_path: str | os.PathLike, *,
                n_components: int | str = default("n_components"), method: str = default("method"),
                k_min: int = default("k_min"), k_max: int = default("k_max"), n_folds: int = default("n_folds"),
                n_samples: int = default("n_samples"), filter: str = default("filter"), seed: int = default("seed"),
                variables: Sequence[str] = tuple(default("variables"))) -> dict:
    """``lfd fit``: load demos (``lfd demos``' or ``lfd import``'s), :func:`preprocess`, :func:`fit`, save the model
    (schema ``lfd.mixture/1``).

    Returns
    -------
    dict
        JSON-ready: ``out`` (path written), ``n_demos``, ``duration`` [s], ``columns`` and what
        :func:`fit_metrics` reports (``n_components``, ``score``, ``log_likelihood``, ``bic``, ...).
    """
    from lfd.data.commands import load_raw_demos

    check_parameters(dict(n_components=n_components, method=method, k_min=k_min, k_max=k_max, n_folds=n_folds,
                          n_samples=n_samples, filter=filter, seed=seed, variables=list(variables)), "fit")
    prepare_output(out_path)
    demos = load_raw_demos(demos_path)
    try:
        processed = preprocess(demos, n_samples=n_samples, filter=filter)
    except PreprocessError as exc:
        raise PreprocessError(f"{demos_path}: {exc}") from None
    result = fit(processed, n_components=n_components, method=method, k_min=k_min, k_max=k_max, n_folds=n_folds,
                 variables=variables, seed=seed)
    path = result.mixture.save(out_path)
    return {"out": str(path), "n_demos": len(demos), "duration": result.mixture.info["duration"],
            "columns": list(result.mixture.columns), **fit_metrics(result)}


def rollout_command(task: str, model_path: str | os.PathLike, *, n_starts: int = default("n_starts"),
                    seed: int = default("seed"), policy: str = default("policy"),
                    conditions: Sequence[str] = ("static",), regions: Sequence[str] = ("demo", "wide"),
                    traces_out: str | os.PathLike | None = None, policy_options: dict | None = None,
                    time_limit: float | None = None, allow_other_map: bool = False) -> dict:
    """``lfd rollout``: :func:`closed_loop` of the policy (or ``"both"``) for every condition and region with
    ``n_starts`` starts each.

    Returns
    -------
    dict
        JSON-ready: ``task``, ``model``, ``seed``, ``n_starts``, ``noise`` and ``results[policy][condition][region]``,
        each a :func:`lfd.rollout.summarize` dict; ``traces`` when written.
    """
    from lfd.models.gmm import Mixture
    from lfd.rollout import NOISE, save_traces

    kinds = BOTH_POLICIES if policy == "both" else (policy,)
    for kind in kinds:
        check_parameters(dict(task=task, n_starts=n_starts, seed=seed, policy=kind), "rollout")
    if traces_out is not None:
        prepare_output(traces_out)
    m = load_map(task)
    mixture = Mixture.load(model_path)
    check_model(mixture, m, str(model_path), allow_other_map=allow_other_map)
    for kind in kinds:
        try:     # a model the policy cannot use fails here, naming the file, before any run
            make_policy(kind, mixture, m, **dict(policy_options or {}))
        except ValueError as exc:
            raise ParameterError(f"{model_path}: the {kind}-driven policy cannot use this model: {exc}") from None
    plan = [(c, r, n_starts) for c in dict.fromkeys(conditions) for r in dict.fromkeys(regions)]
    summary = {"task": m.name, "model": str(model_path), "seed": int(seed), "n_starts": int(n_starts),
               "noise": dict(NOISE), "results": {}}
    all_rollouts = {}
    for kind in kinds:
        results = closed_loop(m, mixture, plan, policy=kind, seed=seed, policy_options=policy_options,
                              time_limit=time_limit, allow_other_map=True)
        summary["results"][kind] = {}
        for (condition, region), (s, rollouts) in results.items():
            summary["results"][kind].setdefault(condition, {})[region] = s
            all_rollouts[(kind, condition, region)] = rollouts
    if traces_out is not None:
        save_traces(traces_out, all_rollouts, meta={k: v for k, v in summary.items() if k != "results"})
        summary["traces"] = str(traces_out)
    json.dumps(summary)  # fail here, not in the CLI, if anything is not JSON-ready
    return summary


def update_command(model_path: str | os.PathLike, demos_path: str | os.PathLike, out_path: str | os.PathLike, *,
                   update_method: str = default("update_method"), forgetting: float = default("forgetting"),
                   novelty: str = default("novelty"), merge: str = default("merge"),
                   seed: int = default("seed"), forget: str = default("forget")) -> dict:
    """``lfd update``: load a model and new demos (any of our demonstration files), put them on the model's time
    base, :func:`update`, save the updated model to ``out_path``.

    Returns
    -------
    dict
        JSON-ready: ``out``, ``n_new_demos``, ``duration`` [s] and what the update did (K before and after,
        components added and merged, per-demo novelty fractions, EM sweeps, mean log-likelihood of the new rows).
    """
    from lfd.data import DemoError
    from lfd.data.commands import load_any_demos
    from lfd.data.sources.sim import to_demos
    from lfd.io import LfdFileError
    from lfd.models.gmm import GMMError, Mixture

    check_parameters(dict(update_method=update_method, forgetting=forgetting, novelty=novelty, merge=merge,
                          seed=seed, forget=forget), "update")
    prepare_output(out_path)
    mixture = Mixture.load(model_path)
    if mixture.statistics is None:
        raise LfdFileError(f"{model_path}: the model keeps no sufficient statistics (written before models kept "
                           f"them), so it cannot be updated; refit it with lfd fit")
    try:
        demos = to_demos(load_any_demos(demos_path))
    except DemoError as exc:
        raise LfdFileError(f"{demos_path}: {exc}") from None
    try:
        processed = preprocess_onto(mixture, demos)
        result = update(processed, mixture, update_method=update_method, forgetting=forgetting, novelty=novelty,
                        merge=merge, seed=seed, forget=forget)
    except (PreprocessError, GMMError, ParameterError) as exc:
        raise type(exc)(f"{demos_path}: {exc}") from None
    path = result.mixture.save(out_path)
    report = result.report
    return {"out": str(path), "model": str(model_path), "n_new_demos": len(demos),
            "duration": float(mixture.info["duration"]), "method": report.method, "forgetting": report.forgetting,
            "n_components_before": report.n_components_before, "n_components": report.n_components_after,
            "added": report.added, "merged": report.merged, "novelty_fraction": report.novelty_fraction,
            "n_sweeps": report.n_sweeps, "converged": report.converged, "restarted": report.restarted,
            "log_likelihood_new": report.log_likelihood}


# ---------------------------------------------------------------------------------------------------------------
# The LASA benchmark (notebook 07, lfd.lasa)

_declare(
    Param("lasa_shapes", "all", str, "LASA shapes: 'all' or comma-separated names (lfd.data.sources.lasa.SHAPES)"),
    Param("lasa_k", 8, int, "K of every LASA shape's GMM on (t, x, y)", low=1, high=K_MAX),
    Param("lasa_samples", 200, int, "samples per processed LASA demonstration", low=2, high=2000),
)


# ---------------------------------------------------------------------------------------------------------------
# Notebook 08: the LASA benchmark of stable dynamical systems (lfd.lasa_benchmark)

LASA_METHODS = ("time_gmr", "state_gmr", "seds", "lpv", "clf_dm", "gmr", "dmp")

_declare(
    Param("shapes", [], list, "LASA shapes of notebook 08 ([]: all 30)", choices=LASA_SHAPES),
    Param("methods", ["time_gmr", "state_gmr", "seds", "clf_dm", "gmr", "dmp"], list,
          "methods of the LASA benchmark (lfd.lasa_benchmark.METHODS)", choices=LASA_METHODS),
    Param("n_random", 100, int, "random starts per LASA shape", low=0, high=10_000),
    Param("horizon", 6.0, float, "LASA integration time / demonstration duration (lasa_benchmark.HORIZON)",
          low=0.1, high=100.0),
)


# ---------------------------------------------------------------------------------------------------------------
# Notebook 09: one skill across a map family's layouts (lfd.transfer)

def _curve_layouts_problem(value) -> str | None:
    if not value or not all(isinstance(v, int) and not isinstance(v, bool) and 2 <= v <= 200 for v in value):
        return "must hold whole numbers of training layouts from 2 to 200"
    return None


_declare(
    Param("family", "task2_family", str, "map family in params/ (task1_family, task2_family) or a family file"),
    Param("test_seed", 1, int, "seed of the new layouts (not the training seed)", low=0, high=SEED_MAX),
    Param("n_layouts", 10, int, "training layouts drawn from the family", low=2, high=200),
    Param("n_per_layout", 2, int, "demonstrations per training layout", low=1, high=50),
    Param("tp_components", "auto", int, "K of the TP-GMM, or 'auto' (chosen on held-out layouts)", low=1,
          high=K_MAX, special=("auto",)),
    Param("tp_frames", "auto", str, "frames of the TP-GMM, comma-separated (world,goal,box0_lo,...), or 'auto'"),
    Param("n_test_layouts", 20, int, "new layouts in the closed loop", low=1, high=1000),
    Param("layout_starts", 2, int, "starts per new layout", low=1, high=100),
    Param("relearn", "off", str, "also the GMM retrained on 2 demonstrations of each new layout ('on' or 'off')",
          choices=ON_OFF),
    Param("curve_layouts", [2, 5, 10], list, "training layouts of the learning curve's points",
          check=_curve_layouts_problem, allowed_text="a list of whole numbers from 2 to 200"),
    Param("curve_test_layouts", 10, int, "new layouts of the learning curve", low=1, high=1000),
)

#: Every parameter's declared default.
DEFAULTS = {name: p.default for name, p in PARAMS.items()}
