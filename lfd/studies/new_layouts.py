"""One skill for new goals and obstacle layouts (issue 11): a task-parameterised GMM learned from a map family's
demonstrations, run in closed loop on layouts never demonstrated, beside its baselines.

Stages (each plain data in, plain data out; the CLI and notebook 09 call them):

1. :func:`preprocess_layout_demos` -- the pipeline's filter, trim and resample, keeping :data:`REST` seconds of
   each demonstration's rest at the goal: every demonstration ends at rest there, and with that rest in the data
   the mixture has a component at the goal, tight in the goal's frame, whose velocity is zero;
2. :func:`fit_layouts` -- the TP-GMM (:mod:`lfd.models.tpgmm`; frames and K chosen on held-out layouts, or given)
   and, on the same processed data, the paper's world-frame GMM (the baseline);
3. :func:`layout_mixture` / :data:`LAYOUT_SETTINGS` -- the product of the frames' Gaussians for a layout and the
   policy that runs on it (the §4.4 law of :mod:`lfd.policies.base`, unchanged);
4. :func:`evaluate_layouts` -- layouts drawn with a seed, starts in each, and side by side in the same run: the
   TP-GMM policy, the world-frame GMM policy, the same GMM retrained on demonstrations of that layout (an upper
   bound: it needs new demonstrations) and the demonstrator itself; success, collisions, timeouts, clearance and
   path length over the demonstrator's, per layout and overall.

Which policy: the state-driven one on position (:class:`lfd.policies.state_driven.StateDrivenPolicy` with
``inputs=("position",)``: GMR of velocity on where the robot is, the tube term pulling back into the demonstrated
corridor and the goal's component attracting at the end). The time-driven one runs too (``policy="time"``), but on
new layouts it cut corners into boxes and stopped short of the goal where GMR extrapolates the last component's
velocity past the data (notebook 09 and the issue's note have the numbers). The obstacle distance is not in the
model: it is a number whose meaning changes with the layout (the goal 0.5 m or 1.5 m from a box), which no frame
can carry.
"""

from __future__ import annotations

import fnmatch
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from lfd.data.demos import Demonstration
from lfd.data.matrix import build_data_matrix
from lfd.data.preprocess import preprocess_demos
from lfd.data.sources import sim
from lfd.evaluation.conditions import condition_settings, sample_starts
from lfd.evaluation.rollout import evaluate
from lfd.models.gmm import GMMEstimator
from lfd.models.mixture import Mixture
from lfd.models.tpgmm import TaskParameterizedMixture, TPGMMError, TPGMMEstimator, demo_frames, select_tp_model
from lfd.policies.guard import Guard
from lfd.policies.registry import make_policy
from lfd.policies.state_driven import StateDrivenSettings
from lfd.policies.time_driven import TimeDrivenSettings
from lfd.world.demonstrator import Costmap, DemonstrationError, record_demonstration
from lfd.world.families import Family, layout_frames
from lfd.world.maps import Map
from lfd.world.sim import World

#: Seconds of each demonstration's rest at the goal kept by preprocessing.
REST = 2.0
#: Smallest velocity standard deviation [m/s] of a layout's product (:func:`layout_mixture`).
VELOCITY_FLOOR = 0.03
#: Columns of the TP-GMM: time (for the k-bins start and the time-driven policy), position and velocity.
TP_VARIABLES = ("t", "position", "velocity")
#: The settings a policy runs with on a layout's mixture: the state-driven one on position, the time-driven one on
#: position and velocity (the TP-GMM has neither goal delta nor obstacle distance).
LAYOUT_SETTINGS = {
    "state": StateDrivenSettings(inputs=("position",)),
    "time": TimeDrivenSettings(variables=("position", "velocity")),
}
POLICY_KINDS = tuple(LAYOUT_SETTINGS)
#: What evaluate_layouts runs side by side.
METHODS = ("tp", "world", "relearn", "demonstrator")
#: Frames model selection chooses from by default. ``start`` is left out: with it every start needs its own
#: product (no batch of robots shares a policy), and on task 2's family it lowered the closest approach to the
#: boxes (``docs/notes/new-layouts.md``).
DEFAULT_CANDIDATES = ("world", "goal", "goal_box*", "box*", "box*_lo", "box*_hi")


# ---------------------------------------------------------------------------------------------------------------
# 1. Preprocessing


def preprocess_layout_demos(
    demos: Sequence[Demonstration], *, n_samples: int = 100, filter: str = "savgol", rest: float = REST
) -> list[Demonstration]:
    """Filter, trim and resample demonstrations recorded across layouts, keeping ``rest`` [s] of the idle end.

    Each demo keeps its ``meta["frames"]`` and ``meta["layout"]``; each keeps its own time axis (a list in, a list
    out: :func:`lfd.data.preprocess.preprocess_demos`).
    """

    if not (isinstance(rest, (int, float)) and 0 <= rest <= 60):
        raise ValueError(f"rest must be between 0 and 60 s, got {rest!r}")
    return preprocess_demos(
        list(demos), n_samples=n_samples, filter=None if filter == "none" else filter, pad=(0.0, float(rest))
    )


def _layout_of(demo: Demonstration, k: int) -> str:
    layout = demo.meta.get("layout")
    if not isinstance(layout, dict) or "index" not in layout:
        raise TPGMMError(
            f"demo {k} carries no layout (meta['layout']); record it with a map family "
            f"(lfd demos --task FAMILY --layouts N)"
        )
    return f"{layout.get('family', '')}/{layout.get('seed', '')}/{layout['index']}"


def _outside_arena(origin, demo: Demonstration) -> bool:
    arena = ((demo.meta.get("layout") or {}).get("map") or {}).get("arena") or {}
    width, height = arena.get("width", math.inf), arena.get("height", math.inf)
    return not (0.0 <= origin[0] <= width and 0.0 <= origin[1] <= height)


def _expand_candidates(patterns: Iterable[str], names: Sequence[str]) -> tuple[str, ...]:
    """Frame names matching the patterns (``*`` stands for a box number), in the order of ``names``."""

    patterns = list(patterns)
    out = [n for n in names if any(fnmatch.fnmatchcase(n, p) and (p != "box*" or n[3:].isdigit()) for p in patterns)]
    return tuple(out)


# ---------------------------------------------------------------------------------------------------------------
# 2. Fitting


@dataclass
class LayoutFit:
    """What :func:`fit_layouts` produced.

    Attributes
    ----------
    model : TaskParameterizedMixture
        ``info`` holds ``duration`` [s], ``preprocess``, ``training_layouts`` (the frames of every training
        layout, for :func:`layout_distance`) and the selection.
    world : Mixture
        The world-frame GMM on the same processed data and K (the paper's model, the baseline).
    processed : list of Demonstration
    selection : TPSelection or None
    """

    model: TaskParameterizedMixture
    world: Mixture
    processed: list
    data: object
    frames: list
    layouts: list
    selection: object = None


def fit_layouts(
    demos: Sequence[Demonstration],
    *,
    n_components: int | str = "auto",
    frames: Sequence[str] | str = "auto",
    candidates: Sequence[str] = DEFAULT_CANDIDATES,
    k_values: Iterable[int] = range(4, 13),
    n_folds: int = 5,
    n_samples: int = 100,
    filter: str = "savgol",
    rest: float = REST,
    variables: Sequence[str] = TP_VARIABLES,
    reg_covar: float = 1e-6,
    seed: int = 0,
) -> LayoutFit:
    """Preprocess a family's demonstrations, choose the frames and K on held-out layouts, fit the TP-GMM and the
    world-frame GMM.

    Parameters
    ----------
    demos : sequence of Demonstration
        Raw demonstrations carrying ``meta["frames"]`` and ``meta["layout"]``
        (:func:`lfd.data.sources.sim.record_family`).
    n_components : int or "auto"
    frames : "auto" or sequence of str
        Frame names; ``"auto"``: backward selection on held-out layouts (:func:`lfd.models.tpgmm.select_tp_model`)
        among ``candidates`` (patterns, ``*`` for a box number) less the frames whose origin lies outside the
        arena in some training layout.
    """

    demos = list(demos)
    if len(demos) < 2:
        raise TPGMMError(
            f"a task-parameterised model needs demonstrations of at least 2 layouts, got {len(demos)} demo(s)"
        )
    layouts = [_layout_of(d, k) for k, d in enumerate(demos)]
    processed = preprocess_layout_demos(demos, n_samples=n_samples, filter=filter, rest=rest)
    data = build_data_matrix(processed, tuple(variables))
    demo_layout_frames = [demo_frames(d) for d in processed]
    available = tuple(demo_layout_frames[0])
    selection = None
    dropped = []
    if frames == "auto" or n_components == "auto":
        cands = _expand_candidates(candidates, available) if frames == "auto" else tuple(frames)
        if frames == "auto":
            # An end of a box that runs into a wall is a point inside the wall: it moves with the box's length,
            # not with anything a route goes around.
            dropped = [
                n for n in cands if any(_outside_arena(f[n].origin, d) for f, d in zip(demo_layout_frames, demos))
            ]
            cands = tuple(n for n in cands if n not in dropped)
        if not cands:
            raise TPGMMError(f"no frame matches the candidates {list(candidates)} (frames: {', '.join(available)})")
        k_list = sorted({int(k) for k in k_values}) if n_components == "auto" else [int(n_components)]
        selection = select_tp_model(
            data,
            demo_layout_frames,
            layouts,
            k_values=k_list,
            candidates=cands,
            required=() if frames == "auto" else tuple(frames),
            max_frames=None if frames == "auto" else len(cands),
            n_folds=n_folds,
            random_state=seed,
            reg_covar=reg_covar,
        )
        names = selection.frames
        k = selection.n_components if n_components == "auto" else int(n_components)
    else:
        names, k = tuple(frames), int(n_components)
    duration = float(processed[0].meta["common_duration"])
    training = []
    for f, layout in zip(demo_layout_frames, layouts):
        if not training or training[-1][0] != layout:
            training.append((layout, {n: {"origin": f[n].origin.tolist()} for n in f if n != "start"}))
    seeds = sorted({int(d.meta["layout"].get("seed", 0)) for d in demos})
    info = dict(
        duration=duration,
        variables=list(variables),
        n_demos=len(demos),
        n_layouts=len(set(layouts)),
        layout_seeds=seeds,
        preprocess=dict(n_samples=int(n_samples), filter=filter, rest=float(rest)),
        training_layouts=[t[1] for t in training],
        frames_outside_arena=dropped,
        selection=selection.to_dict() if selection is not None else None,
    )
    model = TPGMMEstimator(k, reg_covar=reg_covar).fit(data, demo_layout_frames, frame_names=names, info=info).model_
    world = (
        GMMEstimator(k, reg_covar=reg_covar, random_state=seed)
        .fit(
            data,
            info=dict(
                duration=duration,
                variables=list(variables),
                n_demos=len(demos),
                preprocess=info["preprocess"],
                baseline="world-frame GMM of the family's demos",
            ),
        )
        .mixture_
    )
    return LayoutFit(model, world, processed, data, demo_layout_frames, layouts, selection)


# ---------------------------------------------------------------------------------------------------------------
# 3. A layout's mixture and policy


def layout_mixture(model, map: Map, start=None, *, velocity_floor: float = VELOCITY_FLOOR) -> Mixture:
    """The mixture that runs on ``map``: a TP-GMM's product of the frames' Gaussians for that layout (and that
    start, if the model uses the start frame), or a plain mixture as it is.

    ``velocity_floor`` [m/s]: no velocity standard deviation of the product is below it (a variance below
    ``velocity_floor²`` is raised to it). The component of the rest at the goal has velocity exactly 0 in every
    demonstration, about 1 mm/s wide in each frame, and the product of the P frames narrows it √P-fold again; the
    state-driven policy, which widens its position inputs by ``input_floor``, then meets a "do not move" term
    10⁴ times stronger than its pull to the goal as soon as that component dominates, up to ~0.2 m before the
    goal, and the robot stops there (how often: ``docs/notes/new-layouts.md``).
    The demonstrated motion's components (0.03-0.1 m/s wide) are left as they are.
    """
    if isinstance(model, TaskParameterizedMixture):
        if "start" in model.frame_names and start is None:
            raise TPGMMError("the model uses the start frame: give the start")
        mixture = model.mixture_for(layout_frames(map, start if "start" in model.frame_names else None))
        return _floor_velocity(mixture, velocity_floor)
    return model


def _floor_velocity(mixture: Mixture, floor: float) -> Mixture:
    cols = list(mixture.columns)
    idx = [cols.index(c) for c in ("vx", "vy") if c in cols]
    if floor <= 0 or not idx:
        return mixture
    covs = np.array(mixture.covariances, dtype=float)
    for i in idx:
        covs[:, i, i] += np.maximum(floor**2 - covs[:, i, i], 0.0)
    return type(mixture)(mixture.weights, mixture.means, covs, mixture.columns, info=dict(mixture.info))


def layout_distance(map: Map, training_layouts: Sequence[dict]) -> float:
    """How far a layout lies from the training ones [m]: the RMS distance between the origins of their common
    frames (goal, boxes' centres and ends), to the nearest training layout."""
    frames = layout_frames(map)
    best = math.inf
    for other in training_layouts:
        names = [n for n in frames if n in other and n != "world"]
        if not names:
            continue
        d = np.array([np.subtract(frames[n]["origin"], other[n]["origin"]) for n in names])
        best = min(best, float(np.sqrt(np.mean(np.sum(d**2, axis=1)))))
    return best


# ---------------------------------------------------------------------------------------------------------------
# 4. Closed loop on drawn layouts


def _demonstrator_runs(map: Map, starts: np.ndarray, condition: str, seed: int) -> list[dict]:
    """The demonstrator (costmap planner + path follower) from each start: outcome, clearance, path length."""

    settings = condition_settings(condition)
    costmap = Costmap(map)
    out = []
    with World(
        map,
        seed=seed,
        odometry_noise=settings["odometry_noise"],
        depth_noise=settings["depth_noise"],
        moving_obstacle=settings["moving_obstacle"],
    ) as world:
        for start in starts:
            try:
                demo = record_demonstration(world, start, costmap=costmap, noise_seed=seed)
            except DemonstrationError as exc:
                text = str(exc)
                outcome = "contact" if "touched" in text or "clearance" in text else "timeout"
                out.append(
                    dict(outcome=outcome, min_clearance=0.0 if outcome == "contact" else math.nan, path_length=math.nan)
                )
            else:
                out.append(
                    dict(outcome="goal", min_clearance=demo.info["min_clearance"], path_length=demo.info["path_length"])
                )
    return out


def _relearned(map: Map, n_demos: int, seed: int, k: int, preprocess: dict, variables) -> Mixture:
    """The world-frame GMM retrained on ``n_demos`` new demonstrations of this very layout."""

    demos = sim.record(map, n_demos, seed, costmap=Costmap(map))
    processed = preprocess_layout_demos(demos, **preprocess)
    data = build_data_matrix(processed, tuple(variables))
    return (
        GMMEstimator(k, random_state=seed)
        .fit(data, info=dict(duration=float(processed[0].meta["common_duration"]), map_names=[map.name]))
        .mixture_
    )


def _row(method: str, runs: list[dict], reference: list[dict]) -> dict:
    ok = [r for r in runs if r["outcome"] == "goal"]
    ratios = [
        r["path_length"] / ref["path_length"]
        for r, ref in zip(runs, reference)
        if r["outcome"] == "goal" and ref["outcome"] == "goal" and ref["path_length"] > 0
    ]
    clearance = [r["min_clearance"] for r in runs if np.isfinite(r["min_clearance"])]
    return dict(
        method=method,
        n=len(runs),
        success=len(ok),
        collisions=sum(r["outcome"] == "contact" for r in runs),
        timeouts=sum(r["outcome"] == "timeout" for r in runs),
        min_clearance=float(min(clearance)) if clearance else math.nan,
        path_ratio=float(np.mean(ratios)) if ratios else math.nan,
    )


def evaluate_layouts(
    family: Family,
    model: TaskParameterizedMixture,
    *,
    world: Mixture | None = None,
    n_layouts: int = 100,
    n_starts: int = 5,
    seed: int = 1,
    policy: str = "state",
    conditions: Sequence[str] = ("static",),
    methods: Sequence[str] = METHODS,
    n_relearn: int = 2,
    settings=None,
    time_limit: float | None = None,
    keep_paths: bool = False,
    progress=None,
    known_boxes: bool = True,
) -> dict:
    """Closed loop of the TP-GMM policy and its baselines on ``n_layouts`` layouts drawn with ``seed``.

    Every method runs from the same starts (``n_starts`` per layout, in the layout's start region, from the
    stream ``(seed, layout)``), under every condition (``static``, ``moving``: the family's moving box, ...).
    Rollout i of a layout draws its sensor noise from ``(seed, i)``, whatever the method.

    Parameters
    ----------
    model : TaskParameterizedMixture
    world : Mixture, optional
        The world-frame baseline (needed for method ``"world"``).
    methods : sequence of {"tp", "world", "relearn", "demonstrator"}
        Path ratios need ``demonstrator`` (NaN without it). ``relearn`` records ``n_relearn`` demonstrations in each
        layout (seed ``(seed, layout, 7)``) and fits the world-frame GMM with the TP model's K on them.
    policy, settings
        The policy every method's mixture runs (:data:`POLICY_KINDS`) and its settings (default
        :data:`LAYOUT_SETTINGS` ``[policy]``); the map's limits and sensor replace the settings'.
    keep_paths : bool
        Keep every run's path (x, y every 0.5 s) in its run entry, ``path``.
    known_boxes : bool
        Give every policy's guard (:class:`lfd.policies.guard.Guard`) the layout's boxes besides what its scan
        shows (default): the TP-GMM is given them anyway, as its task parameters, and a narrow scan that never
        looked at a box's corner cannot keep the robot off it. False: the scan alone.
    progress : callable, optional
        Called with (layout index, rows of that layout) after each layout.

    Returns
    -------
    dict
        ``layouts``: one entry per layout (index, goal, distance to the training layouts, draws it took, and
        ``rows``: per condition and method, n, success, collisions, timeouts, min_clearance [m], path_ratio);
        ``summary``: per condition and method, :func:`summarize_methods`; ``draw_report``; the settings.
    """

    if policy not in LAYOUT_SETTINGS:
        raise ValueError(f"unknown policy {policy!r}; choose from {', '.join(POLICY_KINDS)}")
    settings = LAYOUT_SETTINGS[policy] if settings is None else settings
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise ValueError(f"unknown method {bad[0]!r}; choose from {', '.join(METHODS)}")
    if "world" in methods and world is None:
        raise ValueError("method 'world' needs the world-frame baseline model")
    for c in conditions:
        condition_settings(c)
    layouts, report = family.draw(n_layouts, seed)
    pre = dict(model.info.get("preprocess") or {})
    variables = tuple(model.info.get("variables") or TP_VARIABLES)
    training = model.info.get("training_layouts") or []
    out = []
    for layout in layouts:
        m = layout.map
        layout_settings = (
            replace(settings, guard=replace(settings.guard, boxes=m.boxes))
            if known_boxes and isinstance(getattr(settings, "guard", None), Guard)
            else settings
        )
        stream = np.random.SeedSequence([int(seed), layout.index])
        starts = sample_starts(m, n_starts, "demo", seed=int(stream.generate_state(1)[0]))
        mixtures = {}
        if "tp" in methods:
            mixtures["tp"] = (
                [layout_mixture(model, m, s) for s in starts]
                if "start" in model.frame_names
                else layout_mixture(model, m)
            )
        if "world" in methods:
            mixtures["world"] = world
        if "relearn" in methods:
            relearn_seed = int(np.random.SeedSequence([int(seed), layout.index, 7]).generate_state(1)[0])
            mixtures["relearn"] = _relearned(m, n_relearn, relearn_seed, model.n_components, pre, variables)
        rows = {}
        for condition in conditions:
            noise_seed = int(stream.generate_state(2)[1])
            # The demonstrator's runs are the reference of the path ratio; without it (a learning curve) the
            # ratio is left out rather than paid for.
            reference = (
                _demonstrator_runs(m, starts, condition, noise_seed)
                if "demonstrator" in methods
                else [dict(outcome="skipped", path_length=math.nan)] * len(starts)
            )
            results = {}
            if "demonstrator" in methods:
                results["demonstrator"] = reference
            for method, mix in mixtures.items():
                per_start = mix if isinstance(mix, list) else [mix] * len(starts)
                runs = []
                if isinstance(mix, list):
                    for mixture, start in zip(per_start, starts):
                        _, r = evaluate(
                            m,
                            make_policy(policy, mixture, m, layout_settings),
                            start[None],
                            seed=noise_seed,
                            condition=condition,
                            reference=False,
                            time_limit=time_limit,
                        )
                        runs.extend(r)
                else:
                    _, runs = evaluate(
                        m,
                        make_policy(policy, mix, m, layout_settings),
                        starts,
                        seed=noise_seed,
                        condition=condition,
                        reference=False,
                        time_limit=time_limit,
                    )
                results[method] = [
                    dict(
                        outcome=r.outcome,
                        min_clearance=r.min_clearance,
                        path_length=r.path_length,
                        start=r.start.tolist(),
                        **({"path": r.trace[::10, 1:3].round(3).tolist()} if keep_paths else {}),
                    )
                    for r in runs
                ]
            rows[condition] = {method: _row(method, runs, reference) for method, runs in results.items()}
            rows[condition]["_runs"] = results
        entry = dict(
            index=layout.index,
            goal=[float(g) for g in m.goal],
            attempts=layout.attempts,
            distance=layout_distance(m, training) if training else math.nan,
            starts=starts.tolist(),
            rows={c: {k: v for k, v in r.items() if k != "_runs"} for c, r in rows.items()},
            runs={c: r["_runs"] for c, r in rows.items()},
        )
        out.append(entry)
        if progress is not None:
            progress(layout.index, entry)
    summary = {c: summarize_methods(out, c, [m for m in METHODS if m in methods]) for c in conditions}
    return dict(
        family=family.name,
        seed=int(seed),
        n_layouts=len(layouts),
        n_starts=int(n_starts),
        policy=policy,
        sensor=layouts[0].map.sensor.label if layouts else None,
        known_boxes=bool(known_boxes),
        conditions=list(conditions),
        methods=[m for m in METHODS if m in methods],
        draw_report=report,
        summary=summary,
        layouts=out,
    )


def summarize_methods(layouts: list[dict], condition: str, methods: Sequence[str]) -> dict:
    """Per method over all layouts: rollouts, success rate, collisions, timeouts, the smallest and the median
    per-layout clearance [m], the mean path ratio to the demonstrator, and the layouts with every start a success."""
    out = {}
    for method in methods:
        rows = [l["rows"][condition][method] for l in layouts if method in l["rows"][condition]]
        if not rows:
            continue
        n = sum(r["n"] for r in rows)
        clearance = [r["min_clearance"] for r in rows if np.isfinite(r["min_clearance"])]
        ratios = [r["path_ratio"] for r in rows if np.isfinite(r["path_ratio"])]
        out[method] = dict(
            n=n,
            success_rate=sum(r["success"] for r in rows) / n if n else math.nan,
            collisions=sum(r["collisions"] for r in rows),
            timeouts=sum(r["timeouts"] for r in rows),
            min_clearance=float(min(clearance)) if clearance else math.nan,
            median_layout_clearance=float(np.median(clearance)) if clearance else math.nan,
            path_ratio=float(np.mean(ratios)) if ratios else math.nan,
            layouts_all_success=sum(r["success"] == r["n"] for r in rows),
            n_layouts=len(rows),
        )
    return out


def learning_curve(
    demos: Sequence[Demonstration],
    family: Family,
    layout_counts: Sequence[int],
    *,
    n_layouts: int = 20,
    n_starts: int = 2,
    seed: int = 1,
    n_components: int | str = "auto",
    frames: Sequence[str] | str = "auto",
    policy: str = "state",
    **fit_options,
) -> list[dict]:
    """Closed-loop success of TP-GMMs trained on the demos of the first L training layouts, for every L of
    ``layout_counts``, all on the same ``n_layouts`` new layouts (drawn with ``seed``) and starts.

    Returns
    -------
    list of dict
        Per L: ``n_train_layouts``, ``n_demos``, ``frames``, ``n_components`` and the TP policy's summary
        (``success_rate``, ``collisions``, ``timeouts``, ``min_clearance``, ...).
    """
    demos = list(demos)
    order = []
    for k, d in enumerate(demos):
        label = _layout_of(d, k)
        if label not in order:
            order.append(label)
    rows = []
    for count in layout_counts:
        if not 2 <= count <= len(order):
            raise ValueError(f"layout count {count} outside 2..{len(order)} (the demos cover {len(order)} layouts)")
        keep = set(order[:count])
        subset = [d for k, d in enumerate(demos) if _layout_of(d, k) in keep]
        fit = fit_layouts(subset, n_components=n_components, frames=frames, **fit_options)
        result = evaluate_layouts(
            family, fit.model, n_layouts=n_layouts, n_starts=n_starts, seed=seed, policy=policy, methods=("tp",)
        )
        rows.append(
            dict(
                n_train_layouts=int(count),
                n_demos=len(subset),
                frames=list(fit.model.frame_names),
                n_components=fit.model.n_components,
                **result["summary"]["static"]["tp"],
            )
        )
    return rows
