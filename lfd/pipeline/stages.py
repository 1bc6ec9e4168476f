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

Each stage's parameters are declared with :class:`lfd.params.Param` in :mod:`lfd.pipeline.parameters`: the
default (the only one: the stage functions, the CLI options and the notebooks' ``parameters`` cells take it from
there, and a test checks the notebooks' literal defaults equal it), the allowed values, the limits that keep memory
and time bounded, and the relations between parameters. :func:`~lfd.pipeline.parameters.check_parameters` checks a
dict of values against them; the CLI checks its options with it, the sweep checks every run of its grid with it
before anything runs.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lfd import metrics
from lfd.data.demos import Demonstration, DemoSet, ProcessedDemos, RawDemos
from lfd.data.matrix import build_data_matrix, default_variables
from lfd.data.preprocess import ROBOT_WINDOW, preprocess_demos
from lfd.data.sources import sim
from lfd.evaluation.control_check import reference_check
from lfd.evaluation.rollout import CONDITIONS, NOISE, REGIONS, evaluate_policies, run_rollout, sample_starts
from lfd.io import MAX_ABS_VALUE
from lfd.models.gmm import GMMEstimator
from lfd.models.gmr import GMR
from lfd.models.selection import select_n_components
from lfd.models.stable import StableDS
from lfd.params import ParameterError
from lfd.pipeline.parameters import MAX_DURATION, check_parameters, default
from lfd.policies.registry import make_policy
from lfd.world.demonstrator import Costmap
from lfd.world.maps import Map


def start_seed(seed: int, region: str) -> int:
    """The seed of the starts drawn in start ``region`` for a run of seed ``seed``: one stream per (seed, region),
    the same for every condition, so that the conditions are compared on the same starts."""

    return int(np.random.SeedSequence([int(seed), REGIONS.index(region)]).generate_state(1)[0])


def record_demos(
    map: Map,
    *,
    n_demos: int = default("n_demos"),
    seed: int = default("seed"),
    n_heldout: int = default("n_heldout"),
    odometry_noise: float | None = default("odometry_noise"),
    costmap=None,
) -> tuple[list[Demonstration], list[Demonstration]]:
    """Record ``n_demos + n_heldout`` demonstrations with the costmap demonstrator
    (:func:`lfd.data.sources.sim.record`).

    Demo i does not depend on how many are drawn, so the training set is the same whatever ``n_heldout`` is.

    Returns
    -------
    train, heldout : list of Demonstration
        The first ``n_demos`` and the ``n_heldout`` after them, in the Turtlebot layout.
    """

    check_parameters(
        dict(n_demos=n_demos, seed=seed, n_heldout=n_heldout, odometry_noise=odometry_noise), "record_demos"
    )
    costmap = costmap if costmap is not None else Costmap(map)
    demos = sim.record(map, n_demos + n_heldout, seed, odometry_noise=odometry_noise, costmap=costmap)
    return demos[:n_demos], demos[n_demos:]


def save_demo_files(
    out_dir: str | os.PathLike,
    map: Map | None,
    train: Sequence[Demonstration],
    heldout: Sequence[Demonstration] = (),
    *,
    seed: int,
) -> list[Path]:
    """Write ``demos.npz`` (training demos) and, when there are any, ``heldout.npz`` into ``out_dir``
    (:class:`lfd.data.RawDemos`, schema ``lfd.raw-demos/1``); ``map`` None for a user's data off any map."""

    out = Path(out_dir)
    meta = {"task": map.name if map else "", "seed": int(seed), "map_source": map.source if map else ""}
    files = [RawDemos(train, {**meta, "role": "train"}).save(out / "demos.npz")]
    if heldout:
        files.append(RawDemos(heldout, {**meta, "role": "heldout"}).save(out / "heldout.npz"))
    return files


def demos_metrics(train: Sequence[Demonstration], heldout: Sequence[Demonstration] = ()) -> dict:
    """What notebook 01 reports and ``lfd demos`` prints: counts, retries, mean duration, arrival time, path
    length [s, m] and the smallest clearance [m] of the training demos (a user's data off the map: counts, retries,
    duration and path length [its unit])."""
    values = {
        "n_demos": len(train),
        "n_heldout": len(heldout),
        "retries": int(sum(d.meta.get("retries", 0) for d in [*train, *heldout])),
        "duration_mean": float(np.mean([d.duration for d in train])),
    }
    if all("arrival_time" in d.meta for d in train):
        values["arrival_time_mean"] = float(np.mean([d.meta["arrival_time"] for d in train]))
    if all("path_length" in d.meta for d in train):
        values["path_length_mean"] = float(np.mean([d.meta["path_length"] for d in train]))
    if all("min_clearance" in d.meta for d in train):
        values["min_clearance"] = float(min(d.meta["min_clearance"] for d in train))
    return values


def on_map(demo: Demonstration) -> bool:
    """Whether ``demo`` is the robot's, in the map's frame and metres (drawn over the map, run in the simulator);
    otherwise it is a user's own data, in its own frame and units."""
    return sim.is_turtlebot(demo)


def describe_demo(demo: Demonstration, index: int, role: str) -> str:
    """One line about a raw demonstration for notebook 01: its start, duration and path, in its units."""
    if on_map(demo) and "start" in demo.meta:
        x, y, theta = demo.meta["start"]
        return (
            f"demo {index:2d} ({role}): start ({x:.2f}, {y:.2f}, {theta:+.2f} rad), {demo.duration:5.1f} s, "
            f"path {demo.meta['path_length']:.2f} m, min clearance {demo.meta['min_clearance']:.3f} m, "
            f"retries {demo.meta['retries']}"
        )
    text = f"demo {index:2d} ({role}): {len(demo)} samples over {demo.duration:.2f} s"
    if {"x", "y"} <= set(demo.names):
        unit = demo.unit("x")
        x0, y0 = demo.channels(["x", "y"])[0]
        x1, y1 = demo.channels(["x", "y"])[-1]
        text += f", from ({x0:.4g}, {y0:.4g}) to ({x1:.4g}, {y1:.4g}) {unit}"
        if "path_length" in demo.meta:
            text += f", path {demo.meta['path_length']:.4g} {unit}"
    return text


def preprocess(
    demos: Sequence[Demonstration],
    *,
    n_samples: int = default("n_samples"),
    filter: str = default("filter"),
    idle: str = default("idle"),
    window: float | None = default("window"),
    duration: float | None = None,
    keep_end: bool = False,
) -> ProcessedDemos:
    """Filter, trim the idle ends and resample every demo onto one time axis
    (:func:`lfd.data.preprocess.preprocess_demos`).

    ``demos``: a list or :class:`lfd.data.RawDemos` of any source. ``idle`` says what the idle trim reads:
    ``"auto"`` chooses from the channels present (the controls v, omega when there are any, else the positions
    x, y, else nothing), ``"controls"``, ``"position"`` or ``"none"``; ``window`` [s] is the savgol window
    (None: 0.9 s, or a tenth of the shortest demonstration). ``duration`` [s], when given, is the time axis (an
    existing model's: :func:`preprocess_onto`) instead of the demos' mean duration. ``keep_end`` trims only the
    idle start and keeps every demo's end as recorded (a dynamical system's demonstrations come to rest at its
    target, and the trim would cut their approach there: :mod:`lfd.pipeline.dynamics`).
    :func:`lfd.data.preprocess.describe_preprocessing` of ``meta["preprocessing"]`` says in one line what was done.

    Returns
    -------
    ProcessedDemos
        ``n_samples`` samples each, on ``0 .. T_mean`` [s] (``meta["common_duration"]``); the set's meta is the
        raw set's with ``preprocessing`` (the parameters, the idle trim as resolved).
    """

    check_parameters(dict(n_samples=n_samples, filter=filter, idle=idle, window=window), "preprocess")
    # Preprocessed as a list, each demo keeps its own axis rescaled onto 0 .. T (equal to rounding), as the
    # pipeline always had them: every model and metric stays what it was, bit for bit.
    processed = preprocess_demos(
        list(demos),
        n_samples=n_samples,
        filter=None if filter == "none" else filter,
        idle_source=idle,
        window=window,
        duration=duration,
        pad=(0.0, None) if keep_end else 0.0,
    )
    set_meta = dict(demos.meta) if isinstance(demos, DemoSet) else {}
    return ProcessedDemos(processed, {**set_meta, "preprocessing": processed[0].meta["preprocess"]})


# fit_stable_from_demos takes a ``preprocess`` argument that shadows the stage
_preprocess_stage = preprocess


def preprocess_metrics(processed: Sequence[Demonstration]) -> dict:
    """What notebook 02 reports: samples, the common duration [s], mean raw duration and idle time trimmed [s]."""
    trimmed = np.array([d.meta["raw_duration"] - d.meta["duration"] for d in processed])
    return {
        "n_samples": int(len(processed[0])),
        "common_duration": float(processed[0].meta["common_duration"]),
        "raw_duration_mean": float(np.mean([d.meta["raw_duration"] for d in processed])),
        "idle_trimmed_mean": float(trimmed.mean()),
    }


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

    variables = mixture.info.get("variables") or []
    outputs = tuple(v for v in RETRIEVED if v in variables)
    gmr = GMR(mixture, "t", list(outputs))
    duration = float(mixture.info["duration"])
    times = np.linspace(0.0, duration, n_points)
    mean, cov = gmr.predict(times[:, None])
    p = gmr.output_slice("position")
    sigma = np.sqrt(np.trace(cov[:, p][:, :, p], axis1=1, axis2=2))
    return Retrieval(gmr, outputs, times, mean, cov, p, sigma, duration)


def retrieval_rmse(retrieval: Retrieval, demos: Sequence[Demonstration]) -> float:
    """Position RMSE [m] of processed ``demos`` against the GMR mean at the same phase (each demo's time scaled to
    the model's ``0 .. T`` axis)."""
    errs = []
    for d in demos:
        phase_t = d["t"] / d["t"][-1] * retrieval.duration
        mu = retrieval.gmr.predict_mean(phase_t[:, None])[:, retrieval.position]
        errs.append(np.sum((mu - np.column_stack([d["x"], d["y"]])) ** 2, axis=1))
    return float(np.sqrt(np.mean(np.concatenate(errs))))


def check_model(mixture, map: Map, source: str = "the model", *, allow_other_map: bool = False) -> None:
    """Refuse a model that cannot run on ``map``: fitted on another map's demonstrations (its
    ``info["map_names"]``, when recorded; unless ``allow_other_map``), or whose time axis (``info["duration"]``) is
    not a positive number of at most :data:`MAX_DURATION` seconds, or whose means are not within
    :data:`lfd.io.MAX_ABS_VALUE`, or whose positions are not in metres (a user's own data in its units). A model
    that records no map (a user's demonstrations off any map, a file whose metadata was lost) is run with a warning
    saying it could not be checked."""

    info = mixture.info
    duration = info.get("duration")
    if duration is not None and (
        isinstance(duration, bool) or not isinstance(duration, (int, float)) or not 0 < duration <= MAX_DURATION
    ):
        raise ParameterError(
            f"{source}: info.duration {duration!r} is not a time axis (allowed: a number of seconds "
            f"in (0, {MAX_DURATION:g}])"
        )
    if not np.all(np.abs(mixture.means) <= MAX_ABS_VALUE):
        raise ParameterError(f"{source}: component means beyond ±{MAX_ABS_VALUE:g}: not a model of a robot's motion")
    units = info.get("units")
    if isinstance(units, dict) and any(units.get(c, "m") != "m" for c in ("x", "y")):
        columns = ", ".join(f"{c} [{units[c]}]" if units.get(c) else c for c in mixture.columns)
        raise ParameterError(
            f"{source}: fitted on {columns}, not on a robot's positions in m: the closed loop drives the "
            f"Turtlebot on a map, so fit a model on its demonstrations ('lfd demos', or bags with its channels)"
        )
    names = info.get("map_names")
    if names is not None and not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
        raise ParameterError(f"{source}: info.map_names must be a list of map names, got {names!r}")
    if not names and not allow_other_map:
        warnings.warn(
            f"{source}: records no map its demonstrations were recorded on (info.map_names), so it is not checked "
            f"against {map.name}: fit it on {map.name}'s demonstrations to have it checked",
            stacklevel=2,
        )
    if names and map.name not in names and not allow_other_map:
        fitted_on = ", ".join(names)
        raise ParameterError(
            f"{source}: fitted on demonstrations of {fitted_on}, not of {map.name}: fit a model "
            f"on {map.name}'s demonstrations (or pass --allow-other-map to run it there anyway)"
        )


#: The robot's demonstrations last about this long [s]: the time scale of the control law's look-ahead and gain.
ROBOT_DEMO_DURATION = 15.0


@dataclass
class ReferenceCheck:
    """The §5.2 check of one demo (``metrics``, ``arrays`` of :func:`lfd.evaluation.control_check.reference_check`,
    with the
    closed loop from the demo's start) and that closed-loop ``rollout``."""

    metrics: dict
    arrays: dict
    rollout: object


def check_reference(
    demos: Sequence[Demonstration],
    mixture,
    map: Map | None,
    *,
    reference_demo: int = default("reference_demo"),
    policy: str = default("policy"),
    seed: int = default("seed"),
) -> ReferenceCheck:
    """Controls computed for ``demos[reference_demo]`` (raw) against its recorded ones, and the policy run in
    closed loop from where that demo starts to move. With ``map`` None, or a user's demonstration off the map
    (positions only, any unit), the controls are compared with those its path implies and there is no closed
    loop (``rollout`` None)."""

    check_parameters(
        dict(reference_demo=reference_demo, n_demos=max(len(demos), 2), policy=policy, seed=seed), "check_reference"
    )
    if reference_demo >= len(demos):
        raise ParameterError(f"reference_demo={reference_demo}: only {len(demos)} demonstrations (numbered from 0)")
    reference = demos[reference_demo]
    if map is None or not on_map(reference):
        # A user's data off any map: the control law along the demonstration against the controls its path
        # implies, speeds bounded by twice the demonstrated ones; no robot to run in closed loop. The law's
        # look-ahead and heading gain are the robot's (1 s and 4/s for its ~15 s demonstrations) in the
        # demonstrations' own time scale, so a 3 s stroke is tracked as the robot tracks its path.
        xy = reference.channels(["x", "y"])
        speed = np.hypot(*np.gradient(xy, reference.time, axis=0).T)
        time_scale = float(mixture.info.get("duration") or reference.duration) / ROBOT_DEMO_DURATION
        known = mixture.info.get("variables") or ()
        check, arrays = reference_check(
            reference,
            mixture,
            xy[-1],
            command_rate=20.0,
            variables=tuple(v for v in ("position", "velocity", "goal_delta") if v in known),
            v_max=2.0 * float(speed.max()),
            omega_max=4.0 * np.pi,
            horizon=1.0 * time_scale,
            k_heading=4.0 / time_scale,
        )
        return ReferenceCheck({**check, "path_rmse_integrated": check["path_rmse"], "policy": policy}, arrays, None)
    check_model(mixture, map)
    check, arrays = reference_check(
        demos[reference_demo],
        mixture,
        map.goal,
        command_rate=map.command_rate,
        v_max=map.robot.v_max,
        omega_max=map.robot.omega_max,
    )
    start = arrays["poses"][0]  # x, y, theta where the reference demo starts to move
    ro = run_rollout(map, make_policy(policy, mixture, map), start, seed=seed, reference=False)
    sim_xy = np.column_stack([ro.column("x"), ro.column("y")])
    res = {
        **check,
        "path_rmse_integrated": check["path_rmse"],
        "policy": policy,
        "reached_goal": ro.success,
        "outcome": ro.outcome,
        "path_rmse_closed_loop": metrics.path_rmse(sim_xy, arrays["reference"]),
    }
    return ReferenceCheck(res, arrays, ro)


def closed_loop_plan(
    n_starts: int = default("n_starts"),
    n_wide: int = default("n_wide"),
    n_moving: int = default("n_moving"),
    n_noise: int = default("n_noise"),
    n_moving_noise: int = default("n_moving_noise"),
) -> list[tuple[str, str, int]]:
    """Notebook 06's (condition, region, number of starts): static from the demo region and the wide one, moving,
    noise and moving + noise from the demo region; counts of 0 are left out."""
    check_parameters(
        dict(n_starts=n_starts, n_wide=n_wide, n_moving=n_moving, n_noise=n_noise, n_moving_noise=n_moving_noise),
        "closed_loop_plan",
    )
    plan = [
        ("static", "demo", n_starts),
        ("static", "wide", n_wide),
        ("moving", "demo", n_moving),
        ("noise", "demo", n_noise),
        ("moving+noise", "demo", n_moving_noise),
    ]
    return [p for p in plan if p[2] > 0]


def closed_loop(
    map: Map,
    mixture,
    plan: Iterable[tuple[str, str, int]],
    *,
    policy: str = default("policy"),
    seed: int = default("seed"),
    policy_options: dict | None = None,
    time_limit: float | None = None,
    allow_other_map: bool = False,
    reference_store=None,
    obstacles: str = default("obstacles"),
    localisation: str = default("localisation"),
) -> dict:
    """Run the policy in closed loop for every (condition, region, n) of ``plan``.

    The starts of a region are drawn from :func:`start_seed` ``(seed, region)``: the same for every condition
    (with the same n), so conditions are compared on the same starts. Rollout i's sensor noise comes from the
    stream ``(seed, i)`` (:func:`lfd.evaluation.rollout.evaluate`). ``reference_store``: a folder that keeps the
    demonstrator's planned path length per start across runs (:mod:`lfd.world.references`).
    ``policy_options``: keyword arguments of :func:`lfd.policies.registry.make_policy` (``settings``, ...).

    What the robot knows (:mod:`lfd.evaluation.onboard`): ``obstacles="sensed"`` (default) the moving obstacles it
    tracks from its scan and the static ones its scan sees; ``"map"`` (for studies) the map's moving box for
    every policy and, for the stable policy, the map's static boxes too. ``localisation``: how a robot with
    noisy odometry knows its pose (``"particles"`` against the map, default; ``"dead_reckoning"``).
    :func:`obstacle_sources` says it in words for each policy.

    Returns
    -------
    dict
        (condition, region) -> (summary, rollouts): :func:`lfd.evaluation.rollout.summarize` and the runs.
    """

    return closed_loops(
        map,
        mixture,
        plan,
        policies=[policy],
        seed=seed,
        policy_options=policy_options,
        time_limit=time_limit,
        allow_other_map=allow_other_map,
        reference_store=reference_store,
        obstacles=obstacles,
        localisation=localisation,
    )[policy]


def closed_loops(
    map: Map,
    mixture,
    plan: Iterable[tuple[str, str, int]],
    *,
    policies: Sequence[str],
    seed: int = default("seed"),
    policy_options: dict | None = None,
    time_limit: float | None = None,
    allow_other_map: bool = False,
    reference_store=None,
    obstacles: str = default("obstacles"),
    localisation: str = default("localisation"),
) -> dict:
    """:func:`closed_loop` of each of ``policies`` (names) on the same starts: policy -> its (condition, region)
    -> (summary, rollouts), each exactly what :func:`closed_loop` gives it alone. The policies' robots share the
    simulations (:func:`lfd.evaluation.rollout.evaluate_policies`), so the world is stepped and sensed once per
    period for all of them."""

    plan = list(plan)
    policies = list(dict.fromkeys(policies))
    _check_plan(plan, policies, seed, obstacles, localisation)
    check_model(mixture, map, allow_other_map=allow_other_map)
    controllers = []
    for policy in policies:
        options = dict(policy_options or {})
        if policy == "stable":
            options.setdefault("obstacles", obstacles)
        controllers.append(make_policy(policy, mixture, map, **options))
    done = _closed_loop_runs(
        map,
        controllers,
        plan,
        seed=seed,
        time_limit=time_limit,
        reference_store=reference_store,
        obstacles=obstacles,
        localisation=localisation,
    )
    return dict(zip(policies, done))


def closed_loop_models(
    map: Map,
    mixtures: Sequence,
    plan: Iterable[tuple[str, str, int]],
    *,
    policy: str = default("policy"),
    seed: int = default("seed"),
    policy_options: dict | None = None,
    time_limit: float | None = None,
    allow_other_map: bool = False,
    reference_store=None,
    obstacles: str = default("obstacles"),
    localisation: str = default("localisation"),
) -> list[dict]:
    """:func:`closed_loop` of ``policy`` made from each of ``mixtures`` on the same starts (a list of its
    results, one per mixture, each exactly what :func:`closed_loop` gives that mixture alone), their robots in
    the same simulations."""
    plan = list(plan)
    _check_plan(plan, [policy], seed, obstacles, localisation)
    controllers = []
    for mixture in mixtures:
        check_model(mixture, map, allow_other_map=allow_other_map)
        options = dict(policy_options or {})
        if policy == "stable":
            options.setdefault("obstacles", obstacles)
        controllers.append(make_policy(policy, mixture, map, **options))
    return _closed_loop_runs(
        map,
        controllers,
        plan,
        seed=seed,
        time_limit=time_limit,
        reference_store=reference_store,
        obstacles=obstacles,
        localisation=localisation,
    )


def _check_plan(plan: list, policies: Sequence[str], seed: int, obstacles: str, localisation: str) -> None:
    for policy in policies:
        check_parameters(dict(policy=policy, seed=seed, obstacles=obstacles, localisation=localisation), "closed_loop")
    for condition, region, n in plan:
        if condition not in CONDITIONS or region not in REGIONS:
            raise ParameterError(
                f"closed_loop: unknown condition {condition!r} or region {region!r} (conditions: "
                f"{', '.join(CONDITIONS)}; regions: {', '.join(REGIONS)})"
            )
        check_parameters(dict(n_starts=n), f"closed_loop {condition}/{region}")


def _closed_loop_runs(
    map: Map, controllers: list, plan: list, *, seed, time_limit, reference_store, obstacles, localisation
) -> list[dict]:
    starts: dict[tuple[str, int], np.ndarray] = {}
    for condition, region, n in plan:
        if (region, n) not in starts:
            starts[region, n] = sample_starts(map, n, region, seed=start_seed(seed, region))
    # All runs at once (evaluate_policies: one simulation per world, one call of each policy per period for all
    # of its robots); each rollout is the one a run of its own would give.
    done = evaluate_policies(
        map,
        controllers,
        [(c, starts[r, n]) for c, r, n in plan],
        seed=seed,
        time_limit=time_limit,
        reference_store=reference_store,
        localisation=localisation,
        obstacles=obstacles,
    )
    return [{(c, r): result for (c, r, _), result in zip(plan, runs)} for runs in done]


def obstacle_sources(policy: str, map: Map, *, obstacles: str = "sensed", localisation: str = "particles") -> dict:
    """Where a closed loop's policy took its knowledge from, in words (JSON-ready): the sensor, the static and the
    moving obstacles, and the pose under noise."""
    return {
        "sensor": map.sensor.label,
        "static_obstacles": "map boxes" if obstacles == "map" and policy == "stable" else "scan",
        "moving_obstacles": "map (exact box)" if obstacles == "map" else "tracked from the scan",
        "pose_under_noise": {
            "particles": "particle filter against the map",
            "dead_reckoning": "dead reckoning",
            "odometry": "odometry (exact)",
        }[localisation],
    }


def closed_loop_header(
    map: Map,
    model_path,
    policies,
    *,
    seed: int,
    n_starts: int,
    obstacles: str = "sensed",
    localisation: str = "particles",
) -> dict:
    """The head of a closed loop's JSON summary (``lfd rollout``, ``lfd ros try``): the task, the model file, the
    seed, the starts per region, the odometry noise, the sensor and, per policy, :func:`obstacle_sources`; its
    ``results`` to fill."""
    return {
        "task": map.name,
        "model": str(model_path),
        "seed": int(seed),
        "n_starts": int(n_starts),
        "noise": dict(NOISE),
        "sensor": map.sensor.label,
        "knows": {p: obstacle_sources(p, map, obstacles=obstacles, localisation=localisation) for p in policies},
        "results": {},
    }


def _stat(summary: dict, key: str, field: str = "mean"):
    value = summary.get(key)
    return value.get(field) if isinstance(value, dict) else value


def closed_loop_metrics(results: dict, policy: str, n_components: int) -> dict:
    """What notebook 06 reports: the static demo-region summary, the wide and moving success rates, and every
    (condition, region)'s summary under ``conditions``."""
    static = results.get(("static", "demo"), ({},))[0]
    values = {
        "policy": policy,
        "n_components": n_components,
        "success_rate": static.get("success_rate"),
        "collisions": static.get("collisions"),
        "min_clearance": _stat(static, "min_clearance"),
        "path_length": _stat(static, "path_length"),
        "relative_path_length": _stat(static, "relative_path_length"),
        "time_to_goal": _stat(static, "time_to_goal"),
    }
    if ("static", "wide") in results:
        values["wide_success_rate"] = results["static", "wide"][0]["success_rate"]
    if ("moving", "demo") in results:
        values["moving_success_rate"] = results["moving", "demo"][0]["success_rate"]
    values["conditions"] = {f"{c}/{r}": s for (c, r), (s, _) in results.items()}
    noisy = [s for (c, _), (s, _) in results.items() if "noise" in c]
    if noisy:
        ends = [s["pose_error_end"]["median"] for s in noisy if s.get("pose_error_end")]
        values["pose_error_end"] = float(np.median(ends)) if ends else None
    return values


def closed_loop_values(
    results: dict,
    policy: str,
    map: Map,
    n_components: int,
    *,
    obstacles: str = default("obstacles"),
    localisation: str = default("localisation"),
) -> dict:
    """What notebook 06 reports of one sensor's closed loops: ``results`` maps each policy to its
    :func:`closed_loop` results on ``map``; :func:`closed_loop_metrics` of ``policy`` at the top, every policy's
    under ``policies`` (each with what it knew, :func:`obstacle_sources`), and the map's ``sensor``."""
    values = closed_loop_metrics(results[policy], policy, n_components)
    values["policies"] = {p: closed_loop_metrics(res, p, n_components) for p, res in results.items()}
    for p in results:
        values["policies"][p]["knows"] = obstacle_sources(p, map, obstacles=obstacles, localisation=localisation)
    values["sensor"] = map.sensor.label
    values["knows"] = values["policies"][policy]["knows"]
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
