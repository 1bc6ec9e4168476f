"""The pipeline's commands: ``lfd demos``, ``lfd fit``, ``lfd rollout``, ``lfd update``."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence

from lfd.data import DemoError
from lfd.data.loading import load_any_demos
from lfd.data.preprocess import PreprocessError
from lfd.data.sources import sim
from lfd.evaluation.rollout import NOISE, save_traces
from lfd.io import LfdFileError, prepare_output
from lfd.models.mixture import GMMError, Mixture
from lfd.params import ParameterError
from lfd.pipeline.parameters import BOTH_POLICIES, check_parameters, default
from lfd.pipeline.stages import (
    check_model,
    closed_loop,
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

    check_parameters(
        dict(task=task, n_demos=n_demos, seed=seed, n_heldout=n_heldout, odometry_noise=odometry_noise), "demos"
    )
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
    seed: int = default("seed"),
    variables: Sequence[str] = tuple(default("variables")),
) -> dict:
    """``lfd fit``: load demos (``lfd demos``' or ``lfd import``'s), :func:`preprocess`, :func:`fit`, save the model
    (schema ``lfd.mixture/1``).

    Returns
    -------
    dict
        JSON-ready: ``out`` (path written), ``n_demos``, ``duration`` [s], ``columns`` and what
        :func:`fit_metrics` reports (``n_components``, ``score``, ``log_likelihood``, ``bic``, ...).
    """

    check_parameters(
        dict(
            n_components=n_components,
            method=method,
            k_min=k_min,
            k_max=k_max,
            n_folds=n_folds,
            n_samples=n_samples,
            filter=filter,
            seed=seed,
            variables=list(variables),
        ),
        "fit",
    )
    prepare_output(out_path)
    demos = load_any_demos(demos_path)
    try:
        processed = preprocess(demos, n_samples=n_samples, filter=filter)
    except PreprocessError as exc:
        raise PreprocessError(f"{demos_path}: {exc}") from None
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
    path = result.mixture.save(out_path)
    return {
        "out": str(path),
        "n_demos": len(demos),
        "duration": result.mixture.info["duration"],
        "columns": list(result.mixture.columns),
        **fit_metrics(result),
    }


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
) -> dict:
    """``lfd rollout``: :func:`closed_loop` of the policy (or ``"both"``) for every condition and region with
    ``n_starts`` starts each.

    Returns
    -------
    dict
        JSON-ready: ``task``, ``model``, ``seed``, ``n_starts``, ``noise`` and ``results[policy][condition][region]``,
        each a :func:`lfd.evaluation.rollout.summarize` dict; ``traces`` when written.
    """

    kinds = BOTH_POLICIES if policy == "both" else (policy,)
    for kind in kinds:
        check_parameters(dict(task=task, n_starts=n_starts, seed=seed, policy=kind), "rollout")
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
    summary = {
        "task": m.name,
        "model": str(model_path),
        "seed": int(seed),
        "n_starts": int(n_starts),
        "noise": dict(NOISE),
        "results": {},
    }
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

    check_parameters(
        dict(
            update_method=update_method, forgetting=forgetting, novelty=novelty, merge=merge, seed=seed, forget=forget
        ),
        "update",
    )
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
