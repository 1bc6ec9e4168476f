"""The pipeline's sixth stage: the learned policy in closed loop from new starts under each condition (``lfd
rollout``, notebook 06), the checks of a model against the map, and what a closed loop reports.

One of the stage modules of :mod:`lfd.pipeline` (see :mod:`lfd.pipeline.stages`), each importing only what its stage
runs."""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Sequence

import numpy as np

from lfd.evaluation.conditions import NOISE, sample_starts
from lfd.evaluation.names import CONDITIONS, REGIONS
from lfd.evaluation.rollout import evaluate_policies
from lfd.io import MAX_ABS_VALUE
from lfd.params import ParameterError
from lfd.pipeline.parameters import MAX_DURATION, check_parameters, default
from lfd.policies.registry import make_policy
from lfd.world.maps import Map


def start_seed(seed: int, region: str) -> int:
    """The seed of the starts drawn in start ``region`` for a run of seed ``seed``: one stream per (seed, region),
    the same for every condition, so that the conditions are compared on the same starts."""

    return int(np.random.SeedSequence([int(seed), REGIONS.index(region)]).generate_state(1)[0])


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
    controllers = [_controller(policy, mixture, map, policy_options, obstacles) for policy in policies]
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
    for mixture in mixtures:
        check_model(mixture, map, allow_other_map=allow_other_map)
    controllers = [_controller(policy, mixture, map, policy_options, obstacles) for mixture in mixtures]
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


def _controller(policy: str, mixture, map: Map, policy_options: dict | None, obstacles: str):
    """The policy ``policy`` of ``mixture`` for a closed loop: the stable policy modulates around the obstacles the
    loop gives the robots (``obstacles``) unless its options say otherwise."""
    options = dict(policy_options or {})
    if policy == "stable":
        options.setdefault("obstacles", obstacles)
    return make_policy(policy, mixture, map, **options)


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
