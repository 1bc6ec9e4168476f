"""The pipeline's commands, ``lfd demos``, ``lfd fit``, ``lfd update`` and ``lfd rollout``: their arguments, their
handlers and the functions they run (files in, files out). ``lfd fit --model seds|lpvds|clfdm`` runs
:func:`lfd.pipeline.dynamics.fit_dynamics_command` instead of the GMM's :func:`fit_command`.

Each option's value is checked once, by the parser (:mod:`lfd.cli.options`: the option's declaration, named as the
option); a handler checks only what one option alone cannot say (the relations between options, ``--task`` as a
map rather than a family, ``--variables`` as a whole list), and the command functions leave the rest to the stages
they call, which check their own parameters for every caller (:mod:`lfd.pipeline.stages`).
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path

from lfd.cli.grid import rollout_grid_command
from lfd.cli.layouts import family_demos_command, fit_layouts_command, rollout_layouts_command
from lfd.cli.options import note, parameter, parameter_help, positive_int, writes_outputs
from lfd.data import DemoError
from lfd.data.loading import load_any_demos
from lfd.data.preprocess import PreprocessError, describe_preprocessing
from lfd.data.sources import sim
from lfd.evaluation.grid import DEFAULT_CHUNK
from lfd.evaluation.names import CONDITIONS, REGIONS
from lfd.evaluation.rollout import save_traces
from lfd.io import LfdFileError, prepare_output
from lfd.models.mixture import GMMError, Mixture
from lfd.params import ParameterError, check
from lfd.pipeline.dynamics import METHODS as DYNAMICS_METHODS
from lfd.pipeline.dynamics import REACH_HORIZON, dynamics_note, fit_dynamics_command
from lfd.pipeline.parameters import BOTH_POLICIES, DEFAULTS, PARAMS, POLICIES, RELATIONS, check_parameters, default
from lfd.pipeline.stages import (
    check_model,
    closed_loop,
    closed_loop_header,
    demos_metrics,
    fit,
    fit_metrics,
    preprocess,
    preprocess_onto,
    record_demos,
    save_demo_files,
    update,
)
from lfd.policies.registry import make_policy
from lfd.viz.demos import demos_figure, save_figure
from lfd.world.demonstrator import Costmap
from lfd.world.maps import load_map

#: The defaults of the options of ``lfd rollout --grid`` that nothing else takes.
GRID_DEFAULTS = {"headings": DEFAULTS["grid_headings"], "figure": None, "demos": None, "scheduler": None}

# ---------------------------------------------------------------------------------------------------------------
# Commands: files in, files out (what the CLI runs)


def demos_command(
    task: str,
    out_dir: str | os.PathLike,
    *,
    n_demos: int = default("n_demos"),
    seed: int = default("seed"),
    n_heldout: int = default("n_heldout"),
    odometry_noise: float | None = default("odometry_noise"),
    figure: bool = True,
) -> dict:
    """``lfd demos``: record demonstrations into ``out_dir``: ``demos.npz`` (training), ``heldout.npz`` (when
    ``n_heldout > 0``) and the Fig. 5/6-like ``demos.png``.

    Returns
    -------
    dict
        JSON-ready: task, n, seed, retries (total), failures, files, ``metrics`` (as notebook 01 reports them)
        and per-demo duration, path length, arrival time, minimum clearance and final distance.
    """

    out = prepare_output(out_dir, folder=True)
    m = load_map(task)
    cm = Costmap(m)
    train, heldout = record_demos(
        m, n_demos=n_demos, seed=seed, n_heldout=n_heldout, odometry_noise=odometry_noise, costmap=cm
    )
    files = [str(f) for f in save_demo_files(out, m, train, heldout, seed=seed)]
    if figure:
        files.append(str(save_figure(demos_figure(m, train, costmap=cm), out / "demos.png")))
    metrics = demos_metrics(train, heldout)
    return {
        "task": m.name,
        "n": int(n_demos),
        "n_heldout": int(n_heldout),
        "seed": int(seed),
        "retries": metrics["retries"],
        "failures": [f for d in [*train, *heldout] for f in d.meta["failures"]],
        "files": files,
        "metrics": metrics,
        "demos": [
            {
                "duration": d.duration,
                "path_length": d.meta["path_length"],
                "arrival_time": d.meta["arrival_time"],
                "min_clearance": d.meta["min_clearance"],
                "final_distance": d.meta["final_distance"],
            }
            for d in train
        ],
    }


def fit_command(
    demos_path: str | os.PathLike,
    out_path: str | os.PathLike,
    *,
    n_components: int | str = default("n_components"),
    method: str = default("method"),
    k_min: int = default("k_min"),
    k_max: int = default("k_max"),
    n_folds: int = default("n_folds"),
    n_samples: int = default("n_samples"),
    filter: str = default("filter"),
    idle: str = default("idle"),
    window: float | None = default("window"),
    seed: int = default("seed"),
    variables: Sequence[str] | None = None,
) -> dict:
    """``lfd fit``: load demos (``lfd demos``', ``lfd import``'s: any channels), :func:`preprocess` (the idle
    trim chosen from the channels with ``idle="auto"``), :func:`fit` (``variables`` None: what the channels
    allow), save the model (schema ``lfd.mixture/1``, with its columns' units).

    Returns
    -------
    dict
        JSON-ready: ``out`` (path written), ``n_demos``, ``duration`` [s], ``columns``, ``units``,
        ``variables``, ``preprocessing`` (one line: what was done) and what :func:`fit_metrics` reports
        (``n_components``, ``score``, ``log_likelihood``, ``bic``, ...).
    """

    prepare_output(out_path)
    demos = load_any_demos(demos_path)
    if len(demos) < (PARAMS["n_demos"].low or 2):
        raise ParameterError(
            f"{demos_path}: holds {len(demos)} demonstration(s); a fit needs at least {PARAMS['n_demos'].low} "
            f"(model selection holds demonstrations out; allowed: {PARAMS['n_demos'].allowed()})"
        )
    try:
        processed = preprocess(demos, n_samples=n_samples, filter=filter, idle=idle, window=window)
        result = fit(
            processed,
            n_components=n_components,
            method=method,
            k_min=k_min,
            k_max=k_max,
            n_folds=n_folds,
            variables=variables,
            seed=seed,
        )
    except (PreprocessError, ParameterError) as exc:
        raise type(exc)(f"{demos_path}: {exc}") from None
    path = result.mixture.save(out_path)
    return {
        "out": str(path),
        "n_demos": len(demos),
        "duration": result.mixture.info["duration"],
        "columns": list(result.mixture.columns),
        "units": result.mixture.info["units"],
        "variables": list(result.data.variables),
        "preprocessing": describe_preprocessing(processed.meta["preprocessing"], processed[0]),
        **fit_metrics(result),
    }


def _policy_names(policy: str) -> tuple[str, ...]:
    """The policies ``--policy`` names: one, ``both`` (time and state) or ``all`` (every one)."""
    return BOTH_POLICIES if policy == "both" else POLICIES if policy == "all" else (policy,)


def rollout_command(
    task: str,
    model_path: str | os.PathLike,
    *,
    n_starts: int = default("n_starts"),
    seed: int = default("seed"),
    policy: str = default("policy"),
    conditions: Sequence[str] = ("static",),
    regions: Sequence[str] = ("demo", "wide"),
    traces_out: str | os.PathLike | None = None,
    policy_options: dict | None = None,
    time_limit: float | None = None,
    allow_other_map: bool = False,
    obstacles: str = default("obstacles"),
    localisation: str = default("localisation"),
) -> dict:
    """``lfd rollout``: :func:`closed_loop` of the policy (or ``"both"``) for every condition and region with
    ``n_starts`` starts each.

    Returns
    -------
    dict
        JSON-ready: ``task``, ``model``, ``seed``, ``n_starts``, ``noise``, ``sensor``, ``knows`` (per policy,
        where its static and moving obstacles and its pose under noise came from: :func:`obstacle_sources`) and
        ``results[policy][condition][region]``, each a :func:`lfd.evaluation.rollout.summarize` dict; ``traces``
        when written.
    """

    kinds = _policy_names(policy)
    if traces_out is not None:
        prepare_output(traces_out)
    m = load_map(task)
    mixture = Mixture.load(model_path)
    check_model(mixture, m, str(model_path), allow_other_map=allow_other_map)
    for kind in kinds:
        try:  # a model the policy cannot use fails here, naming the file, before any run
            make_policy(kind, mixture, m, **dict(policy_options or {}))
        except ValueError as exc:
            raise ParameterError(f"{model_path}: the {kind}-driven policy cannot use this model: {exc}") from None
    plan = [(c, r, n_starts) for c in dict.fromkeys(conditions) for r in dict.fromkeys(regions)]
    summary = closed_loop_header(
        m, model_path, kinds, seed=seed, n_starts=n_starts, obstacles=obstacles, localisation=localisation
    )
    all_rollouts = {}
    for kind in kinds:
        results = closed_loop(
            m,
            mixture,
            plan,
            policy=kind,
            seed=seed,
            policy_options=policy_options,
            time_limit=time_limit,
            allow_other_map=True,
            obstacles=obstacles,
            localisation=localisation,
        )
        summary["results"][kind] = {}
        for (condition, region), (s, rollouts) in results.items():
            summary["results"][kind].setdefault(condition, {})[region] = s
            all_rollouts[(kind, condition, region)] = rollouts
    if traces_out is not None:
        save_traces(traces_out, all_rollouts, meta={k: v for k, v in summary.items() if k != "results"})
        summary["traces"] = str(traces_out)
    json.dumps(summary)  # fail here, not in the CLI, if anything is not JSON-ready
    return summary


def update_command(
    model_path: str | os.PathLike,
    demos_path: str | os.PathLike,
    out_path: str | os.PathLike,
    *,
    update_method: str = default("update_method"),
    forgetting: float = default("forgetting"),
    novelty: str = default("novelty"),
    merge: str = default("merge"),
    seed: int = default("seed"),
    forget: str = default("forget"),
) -> dict:
    """``lfd update``: load a model and new demos (any of our demonstration files), put them on the model's time
    base, :func:`update`, save the updated model to ``out_path``.

    Returns
    -------
    dict
        JSON-ready: ``out``, ``n_new_demos``, ``duration`` [s] and what the update did (K before and after,
        components added and merged, per-demo novelty fractions, EM sweeps, mean log-likelihood of the new rows).
    """

    prepare_output(out_path)
    mixture = Mixture.load(model_path)
    if mixture.statistics is None:
        raise LfdFileError(
            f"{model_path}: the model keeps no sufficient statistics (written before models kept "
            f"them), so it cannot be updated; refit it with lfd fit"
        )
    try:
        demos = [sim.as_turtlebot(d, i) for i, d in enumerate(load_any_demos(demos_path))]
    except DemoError as exc:
        raise LfdFileError(f"{demos_path}: {exc}") from None
    try:
        processed = preprocess_onto(mixture, demos)
        result = update(
            processed,
            mixture,
            update_method=update_method,
            forgetting=forgetting,
            novelty=novelty,
            merge=merge,
            seed=seed,
            forget=forget,
        )
    except (PreprocessError, GMMError, ParameterError) as exc:
        raise type(exc)(f"{demos_path}: {exc}") from None
    path = result.mixture.save(out_path)
    report = result.report
    return {
        "out": str(path),
        "model": str(model_path),
        "n_new_demos": len(demos),
        "duration": float(mixture.info["duration"]),
        "method": report.method,
        "forgetting": report.forgetting,
        "n_components_before": report.n_components_before,
        "n_components": report.n_components_after,
        "added": report.added,
        "merged": report.merged,
        "novelty_fraction": report.novelty_fraction,
        "n_sweeps": report.n_sweeps,
        "converged": report.converged,
        "restarted": report.restarted,
        "log_likelihood_new": report.log_likelihood,
    }


# ---------------------------------------------------------------------------------------------------------------
# The command line: arguments and handlers

#: How the handlers' messages name the options they check (the parser's messages name their option already).
OPTION_LABELS = {
    "task": "--task",
    "n_demos": "--n",
    "variables": "--variables",
    "k_min": "--k-min",
    "k_max": "--k-max",
}


def _check_values(**values) -> None:
    """Options the parser cannot check on their own (``--task``: a map here, a family with ``--layouts``; the
    whole ``--variables`` list), against their declarations, named as options."""
    check_parameters(values, "", labels=OPTION_LABELS)


def _check_relations(**values) -> None:
    """The relations between options (``--k-min`` <= ``--k-max``), named as options; the parser checked each
    value, so only the relations are checked here (no declaration is passed)."""
    check(values, "", {}, RELATIONS, labels=OPTION_LABELS)


def _n_demos(value: str) -> int:
    """``--n``: the pipeline's declaration, except that 1 passes here (a family's layouts may have one demo each;
    :func:`cmd_demos` checks the declaration for a single map, where model selection holds demos out)."""
    return 1 if value.strip() == "1" else parameter("n_demos")(value)


def _print_summary(summary: dict) -> int:
    print(json.dumps(summary, indent=2))
    return 0


@writes_outputs
def cmd_demos(args) -> int:
    if args.layouts is not None:
        summary = family_demos_command(
            args.task, args.layouts, args.n, args.seed, args.out, odometry_noise=args.odometry_noise
        )
        return _print_summary(summary)
    # One map: --task must load as a map, and --n be at least 2 (the parser let 1 through for a family's layouts).
    _check_values(task=args.task, n_demos=args.n)
    summary = demos_command(
        args.task, args.out, n_demos=args.n, seed=args.seed, n_heldout=args.heldout, odometry_noise=args.odometry_noise
    )
    return _print_summary(summary)


#: ``lfd fit``'s models: the GMM (default) and the stable dynamical systems.
FIT_MODELS = ("gmm", *DYNAMICS_METHODS)
#: Options of ``lfd fit`` for the GMM only (its choice of K, its data matrix, the layouts' TP-GMM): attribute ->
#: (option, default). Their defaults are the pipeline's (one table for the CLI and the stages), so "given" is "not
#: the default": the default spelled out is harmless with any model.
GMM_OPTIONS = {
    "method": ("--method", DEFAULTS["method"]),
    "k_min": ("--k-min", DEFAULTS["k_min"]),
    "k_max": ("--k-max", DEFAULTS["k_max"]),
    "folds": ("--folds", DEFAULTS["n_folds"]),
    "variables": ("--variables", None),
    "layouts": ("--layouts", False),
    "frames": ("--frames", ["auto"]),
}
#: Options of ``lfd fit`` for the stable dynamical systems only: attribute -> (option, default).
DYNAMICS_OPTIONS = {
    "columns": ("--columns", None),
    "target": ("--target", None),
    "horizon": ("--horizon", None),
    "max_iter": ("--max-iter", None),
}


def _given(args, options: dict[str, tuple[str, object]]) -> list[str]:
    """The options of ``options`` whose values are not their defaults."""
    return [flag for name, (flag, default) in options.items() if getattr(args, name) != default]


def _positive_number(text: str) -> float:
    """An argparse type: a positive finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (0 < value < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return value


def _fit_dynamics(args) -> int:
    """``lfd fit --model seds|lpvds|clfdm``: refuse the GMM's options, fit, print the summary and two notes."""
    model = args.model
    given = _given(args, GMM_OPTIONS)
    if given:
        raise ParameterError(
            f"{', '.join(given)}: {'an option' if len(given) == 1 else 'options'} of --model gmm (the mixture's "
            f"choice of K and its data matrix), not of --model {model}"
        )
    summary = fit_dynamics_command(
        args.demos,
        args.out,
        method=model,
        # 'auto' (the default) is the GMM's cross-validation; a stable system's K is then its class's default
        n_components=None if args.components == "auto" else args.components,
        seed=args.seed,
        columns=args.columns,
        target=args.target,
        n_samples=args.samples,
        filter=args.filter,
        idle=args.idle,
        window=args.window,
        horizon=REACH_HORIZON if args.horizon is None else args.horizon,
        max_iter=args.max_iter,
    )
    note("fit", f"preprocessing: {summary['preprocessing']}")
    note("fit", dynamics_note(summary))
    return _print_summary(summary)


@writes_outputs
def cmd_fit(args) -> int:
    if args.model != "gmm":
        return _fit_dynamics(args)
    given = _given(args, DYNAMICS_OPTIONS)
    if given:
        raise ParameterError(
            f"{', '.join(given)}: {'an option' if len(given) == 1 else 'options'} of --model seds, lpvds or "
            f"clfdm, not of --model gmm"
        )
    if args.layouts:
        _check_relations(k_min=args.k_min, k_max=args.k_max)
        summary = fit_layouts_command(
            args.demos,
            args.out,
            n_components=args.components,
            frames="auto" if args.frames == ["auto"] else args.frames,
            k_values=range(args.k_min, args.k_max + 1),
            n_folds=args.folds,
            n_samples=args.samples,
            seed=args.seed,
        )
        return _print_summary(summary)
    if args.variables is not None:
        _check_values(variables=args.variables)
    _check_relations(k_min=args.k_min, k_max=args.k_max)
    summary = fit_command(
        args.demos,
        args.out,
        n_components=args.components,
        method=args.method,
        k_min=args.k_min,
        k_max=args.k_max,
        n_folds=args.folds,
        n_samples=args.samples,
        filter=args.filter,
        idle=args.idle,
        window=args.window,
        seed=args.seed,
        variables=args.variables,
    )
    note("fit", f"preprocessing: {summary['preprocessing']}; variables {', '.join(summary['variables'])}")
    return _print_summary(summary)


@writes_outputs
def cmd_update(args) -> int:
    summary = update_command(
        args.model,
        args.demos,
        args.out,
        update_method=args.method,
        forgetting=args.forgetting,
        novelty=args.novelty,
        merge=args.merge,
        seed=args.seed,
        forget=args.forget,
    )
    return _print_summary(summary)


@writes_outputs
def cmd_rollout(args) -> int:
    if args.layouts is not None:
        summary = rollout_layouts_command(
            args.task,
            args.model,
            n_layouts=args.layouts,
            n_starts=args.starts,
            seed=args.seed,
            policy=args.layout_policy,
            conditions=args.conditions,
            methods=args.methods,
            baseline_path=args.baseline,
            out_path=args.out,
            known_boxes=not args.scan_only_guard,
        )
        return _print_summary(summary)
    _check_values(task=args.task)
    if args.grid is not None:
        for option, given in (
            ("starts", args.starts != DEFAULTS["n_starts"]),
            ("regions", list(args.regions) != list(REGIONS)),
            ("traces", args.traces is not None),
            ("obstacles", args.obstacles != "sensed"),
            ("localisation", args.localisation != DEFAULTS["localisation"]),
        ):
            if given:
                raise ParameterError(f"--{option} is not an option of --grid (a grid starts from every free cell)")
        policies = _policy_names("all" if args.policy is None else args.policy)
        summary = rollout_grid_command(
            args.task,
            args.model,
            spacing=args.grid,
            headings=args.headings,
            policies=policies,
            conditions=args.conditions,
            seed=args.seed,
            out_path=args.out if args.out is not None else Path(args.model).with_name(f"grid-{args.task}.npz"),
            figure_path=args.figure,
            demos_path=args.demos,
            reference=not args.no_reference,
            chunk_size=args.chunk,
            scheduler=args.scheduler,
            allow_other_map=args.allow_other_map,
        )
        return _print_summary(summary)
    for option in ("headings", "figure", "demos", "scheduler"):
        if getattr(args, option) != GRID_DEFAULTS[option]:
            raise ParameterError(f"--{option} is an option of --grid only")
    args.policy = DEFAULTS["policy"] if args.policy is None else args.policy
    summary = rollout_command(
        args.task,
        args.model,
        n_starts=args.starts,
        seed=args.seed,
        policy=args.policy,
        conditions=args.conditions,
        regions=args.regions,
        traces_out=args.traces,
        allow_other_map=args.allow_other_map,
        obstacles=args.obstacles,
        localisation=args.localisation,
    )
    return _print_summary(summary)


def add_parsers(add: Callable[..., argparse.ArgumentParser]) -> None:
    """Add ``demos``, ``fit``, ``update`` and ``rollout``: ``add(name, **kwargs)`` returns a new subparser."""

    p = add(
        "demos",
        description="Record obstacle-avoiding demonstrations with the costmap planner and local "
        "controller in pybullet; writes demos.npz, heldout.npz and demos.png to --out.",
    )
    p.add_argument("--task", required=True, help="map name in params/ (task1, task2, ...) or a map YAML file")
    p.add_argument(
        "--n",
        type=_n_demos,
        default=DEFAULTS["n_demos"],
        help=parameter_help("n_demos") + "; with --layouts: per layout, at least 1",
    )
    p.add_argument(
        "--heldout", type=parameter("n_heldout"), default=DEFAULTS["n_heldout"], help=parameter_help("n_heldout")
    )
    p.add_argument("--seed", type=parameter("seed"), default=DEFAULTS["seed"], help=parameter_help("seed"))
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--odometry-noise",
        type=parameter("odometry_noise"),
        default=DEFAULTS["odometry_noise"],
        help=parameter_help("odometry_noise"),
    )
    p.add_argument(
        "--layouts",
        type=positive_int,
        default=None,
        help="--task is a map family: draw this many layouts (with --seed) and record --n demos in each",
    )
    p.set_defaults(func=cmd_demos)

    p = add(
        "fit",
        description="Preprocess demonstrations, fit a GMM by EM (K fixed or chosen by held-out "
        "demonstrations) or a stable dynamical system (--model seds, lpvds, clfdm: reports its guaranteed "
        "convergence rate and where it brings each demonstration's start) and save it as a model .npz.",
    )
    p.add_argument("--demos", required=True, help="demos.npz written by 'lfd demos' or 'lfd import'")
    p.add_argument(
        "--model",
        choices=FIT_MODELS,
        default="gmm",
        help="gmm: the paper's mixture (default); seds, lpvds: a globally stable mixture of linear systems "
        "(SEDS; LPV-DS with a learned Lyapunov function); clfdm: GMR corrected by a learned control-Lyapunov "
        "function, its rate set so every start near the demonstrations reaches 1%% of their extent by --horizon",
    )
    p.add_argument(
        "--components",
        type=parameter("n_components"),
        default=DEFAULTS["n_components"],
        help=parameter_help(
            "n_components",
            "K, or 'auto' (--model gmm: cross-validation over k_min..k_max; --model seds, lpvds: 6, clfdm: 8)",
        ),
    )
    p.add_argument("--out", required=True, help="model .npz to write")
    p.add_argument(
        "--method", choices=PARAMS["method"].choices, default=DEFAULTS["method"], help=parameter_help("method")
    )
    p.add_argument("--k-min", type=parameter("k_min"), default=DEFAULTS["k_min"], help=parameter_help("k_min"))
    p.add_argument("--k-max", type=parameter("k_max"), default=DEFAULTS["k_max"], help=parameter_help("k_max"))
    p.add_argument("--folds", type=parameter("n_folds"), default=DEFAULTS["n_folds"], help=parameter_help("n_folds"))
    p.add_argument(
        "--samples", type=parameter("n_samples"), default=DEFAULTS["n_samples"], help=parameter_help("n_samples")
    )
    p.add_argument(
        "--filter", choices=PARAMS["filter"].choices, default=DEFAULTS["filter"], help=parameter_help("filter")
    )
    p.add_argument("--idle", choices=PARAMS["idle"].choices, default=DEFAULTS["idle"], help=parameter_help("idle"))
    p.add_argument("--window", type=parameter("window"), default=DEFAULTS["window"], help=parameter_help("window"))
    p.add_argument(
        "--variables",
        nargs="+",
        choices=PARAMS["variables"].choices,
        default=None,
        help="variables of the data matrix (default: of the paper's t, position, velocity, obstacle_distance, "
        "goal_delta, those the demonstrations' channels allow)",
    )
    p.add_argument("--seed", type=parameter("seed"), default=DEFAULTS["seed"], help=parameter_help("seed"))
    p.add_argument(
        "--layouts",
        action="store_true",
        help="the demos were recorded across a family's layouts: fit the task-parameterised GMM and the "
        "world-frame GMM beside it (<out stem>.world.npz)",
    )
    p.add_argument(
        "--frames",
        nargs="+",
        default=["auto"],
        help="with --layouts: frame names (world, goal, start, box0, box0_lo, ...) or 'auto' (default: "
        "chosen on held-out layouts)",
    )
    p.add_argument(
        "--columns",
        nargs="+",
        default=None,
        help="--model seds, lpvds, clfdm: the position channels, in one unit (default x y)",
    )
    p.add_argument(
        "--target",
        nargs="+",
        type=float,
        default=None,
        help="--model seds, lpvds, clfdm: the attractor, one number per column in their unit (default: the "
        "demonstrations' common end, which must be one point)",
    )
    p.add_argument(
        "--horizon",
        type=_positive_number,
        default=None,
        help=f"--model seds, lpvds, clfdm: how long the report integrates from each demonstration's start, and by "
        f"when clfdm guarantees every start near the demonstrations within 1%% of their extent, in durations of "
        f"the longest demonstration (default {REACH_HORIZON:g})",
    )
    p.add_argument(
        "--max-iter",
        type=positive_int,
        default=None,
        help="--model seds, lpvds, clfdm: iterations of the fit's optimiser (clfdm: of its Lyapunov function, "
        "per start; default the method's: 300)",
    )
    p.set_defaults(func=cmd_fit)

    p = add(
        "update",
        description="Preprocess new demonstrations onto the model's time base and update the model "
        "from the sufficient statistics it keeps (incremental EM, or Calinon & "
        "Billard's direct or generative update); writes the updated model.",
    )
    p.add_argument("--model", required=True, help="model .npz written by 'lfd fit' or 'lfd update'")
    p.add_argument("--demos", required=True, help="new demonstrations: demos.npz ('lfd demos') or an 'lfd import' file")
    p.add_argument("--out", required=True, help="updated model .npz to write")
    p.add_argument(
        "--method",
        choices=PARAMS["update_method"].choices,
        default=DEFAULTS["update_method"],
        help=parameter_help("update_method"),
    )
    p.add_argument(
        "--forgetting",
        type=parameter("forgetting"),
        default=DEFAULTS["forgetting"],
        help=parameter_help("forgetting"),
    )
    p.add_argument(
        "--forget", choices=PARAMS["forget"].choices, default=DEFAULTS["forget"], help=parameter_help("forget")
    )
    p.add_argument(
        "--novelty", choices=PARAMS["novelty"].choices, default=DEFAULTS["novelty"], help=parameter_help("novelty")
    )
    p.add_argument("--merge", choices=PARAMS["merge"].choices, default=DEFAULTS["merge"], help=parameter_help("merge"))
    p.add_argument("--seed", type=parameter("seed"), default=DEFAULTS["seed"], help=parameter_help("seed"))
    p.set_defaults(func=cmd_update)

    p = add(
        "rollout",
        description="Run the time-driven, state-driven or stable policy in pybullet from random "
        "starts in the demo region and a wider one, or (--grid) every policy and the demonstrator from the whole "
        "free space; prints a JSON summary.",
    )
    p.add_argument("--task", required=True, help="map name or file")
    p.add_argument("--model", required=True, help="model .npz written by 'lfd fit'")
    p.add_argument(
        "--starts",
        type=parameter("n_starts"),
        default=DEFAULTS["n_starts"],
        help=parameter_help("n_starts", "starts per start region"),
    )
    p.add_argument("--seed", type=parameter("seed"), default=DEFAULTS["seed"], help=parameter_help("seed"))
    p.add_argument(
        "--policy",
        choices=(*POLICIES, "both", "all"),
        default=None,
        help=parameter_help("policy") + "; 'both': time and state, 'all': the three; with --grid the default is all "
        "(not with --layouts: see --layout-policy)",
    )
    p.add_argument(
        "--conditions",
        nargs="+",
        default=["static"],
        choices=CONDITIONS,
        help="environment conditions to run (default static)",
    )
    p.add_argument("--regions", nargs="+", default=list(REGIONS), choices=REGIONS, help="start regions (default both)")
    p.add_argument("--traces", default=None, help="write every trace to this .npz")
    p.add_argument(
        "--obstacles",
        choices=PARAMS["obstacles"].choices,
        default=DEFAULTS["obstacles"],
        help="what the policies know of the obstacles: 'sensed' (default: the scan; the moving box tracked from "
        "it) or 'map' (for studies: the map's moving box for every policy, and the map's static boxes for the "
        "stable one); the JSON's 'knows' says it per policy",
    )
    p.add_argument(
        "--localisation",
        choices=PARAMS["localisation"].choices,
        default=DEFAULTS["localisation"],
        help="how a robot with noisy odometry (the noise conditions) knows its pose: 'particles' (default: a "
        "particle filter against the map), 'dead_reckoning', or 'odometry' (the exact pose, for studies)",
    )
    p.add_argument(
        "--allow-other-map",
        action="store_true",
        help="run a model fitted on another map's demonstrations (refused otherwise)",
    )
    p.add_argument(
        "--layouts",
        type=positive_int,
        default=None,
        help="--task is a map family and --model a TP-GMM ('lfd fit --layouts'): draw this many layouts "
        "with --seed (not the training one) and run --starts starts in each, with the baselines",
    )
    p.add_argument(
        "--layout-policy",
        choices=("state", "time"),
        default="state",
        help="with --layouts: the policy every method's mixture runs (default state: GMR of velocity on position)",
    )
    p.add_argument(
        "--scan-only-guard",
        action="store_true",
        help="with --layouts: the policies' guards know only what their scans show (by default they also know the "
        "layout's boxes, which the TP-GMM is given as its task parameters)",
    )
    p.add_argument(
        "--methods",
        nargs="+",
        default=["tp", "world", "relearn", "demonstrator"],
        choices=("tp", "world", "relearn", "demonstrator"),
        help="with --layouts: the TP-GMM, the world-frame GMM, the GMM retrained on each layout's own "
        "demos, the demonstrator (default all)",
    )
    p.add_argument(
        "--baseline",
        default=None,
        help="with --layouts: the world-frame model (default the one 'lfd fit --layouts' wrote)",
    )
    p.add_argument(
        "--out",
        default=None,
        help="with --layouts: write every layout's rows and runs to this JSON; with --grid: the success maps' .npz "
        "(default grid-TASK.npz beside the model)",
    )
    p.add_argument(
        "--grid",
        type=parameter("grid_spacing"),
        default=None,
        metavar="SPACING",
        help="success maps: start from every cell of this size [m] over the free space, --headings each; every "
        "policy and the demonstrator from the same starts; writes --out (.npz), the maps (.png) and "
        "recordings/grid.rrd beside it",
    )
    p.add_argument(
        "--headings",
        type=parameter("grid_headings"),
        default=GRID_DEFAULTS["headings"],
        help=parameter_help("grid_headings") + " (with --grid)",
    )
    p.add_argument(
        "--figure", default=GRID_DEFAULTS["figure"], help="with --grid: the maps' image (default beside --out)"
    )
    p.add_argument(
        "--demos",
        default=GRID_DEFAULTS["demos"],
        help="with --grid: demonstrations (.npz, bags, CSV) drawn over the maps",
    )
    p.add_argument(
        "--no-reference", action="store_true", help="with --grid: without the demonstrator's map (the reference)"
    )
    p.add_argument(
        "--chunk",
        type=positive_int,
        default=DEFAULT_CHUNK,
        help=f"with --grid: starts per simulation and Dask task (default {DEFAULT_CHUNK})",
    )
    p.add_argument(
        "--scheduler",
        default=GRID_DEFAULTS["scheduler"],
        metavar="ADDRESS",
        help="with --grid: run the chunks of starts as tasks on this Dask cluster (tcp://HOST:8786); the same "
        "result, bit for bit",
    )
    p.set_defaults(func=cmd_rollout)
