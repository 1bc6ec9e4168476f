"""Success maps over the whole free space, what ``lfd rollout --grid`` and notebook 06 run.

:func:`success_grid` builds the policies of a model (the stable one distilled once; with the moving box it knows
the map's box, as :func:`lfd.pipeline.stages.closed_loop` has it), adds the demonstrator as the reference
(:class:`lfd.policies.demonstrator.DemonstratorPolicy`, name :data:`REFERENCE`), runs them all from the grid's
starts (:func:`lfd.evaluation.grid.evaluate_grid`, here or on a Dask cluster) and keeps the start region and the
demonstrations' paths with the result, for the maps. :func:`grid_values` is what notebook 06 reports of it;
:func:`rerun_starts` runs any of its starts again, as the map counted them.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence

import numpy as np

from lfd.evaluation.grid import DEFAULT_CHUNK, NOT_RUN, OUTCOMES, GridResult, evaluate_grid, free_space_grid
from lfd.evaluation.names import CONDITIONS
from lfd.evaluation.rollout import Rollout, evaluate_starts_of
from lfd.params import ParameterError
from lfd.pipeline.parameters import POLICIES
from lfd.pipeline.rollouts import check_model
from lfd.policies.demonstrator import DemonstratorPolicy
from lfd.policies.registry import make_policy
from lfd.world.maps import Map

__all__ = [
    "REFERENCE",
    "success_grid",
    "grid_metrics",
    "grid_values",
    "demo_paths",
    "rerun_starts",
    "rerun_runs",
    "cell_rollouts",
]

#: The name of the demonstrator's runs in a grid: the reference map.
REFERENCE = "demonstrator"


def _policy_makers(
    map: Map, mixture, policies: Sequence[str], conditions: Sequence[str], policy_options: dict | None
) -> dict[str, Callable[[str], object]]:
    makers = {}
    for name in policies:
        options = dict(policy_options or {})
        base = make_policy(name, mixture, map, **options)
        moving = [c for c in conditions if "moving" in c]
        knows_box = name == "stable" and map.moving_obstacle is not None and "moving_obstacle" not in options
        with_box = (
            make_policy(name, base.model, map, **{**options, "moving_obstacle": map.moving_obstacle})
            if knows_box and moving
            else None
        )
        makers[name] = lambda c, base=base, with_box=with_box: (
            with_box if with_box is not None and "moving" in c else base
        )
    return makers


def demo_paths(demos) -> tuple[np.ndarray, np.ndarray]:
    """The x, y channels [m] of demonstrations, stacked (n, 2), and the demonstration of each row (n,)."""
    xy = [np.column_stack([d["x"], d["y"]]) for d in demos]
    if not xy:
        return np.empty((0, 2)), np.empty(0, dtype=np.int64)
    return np.vstack(xy), np.repeat(np.arange(len(xy)), [len(a) for a in xy]).astype(np.int64)


def success_grid(
    map: Map,
    mixture,
    *,
    spacing: float,
    headings=8,
    region=None,
    policies: Sequence[str] = POLICIES,
    conditions: Sequence[str] = ("static",),
    seed: int = 0,
    reference: bool = True,
    demos=None,
    policy_options: dict | None = None,
    chunk_size: int = DEFAULT_CHUNK,
    time_limit: float | None = None,
    scheduler=None,
    progress: Callable[[str], None] | None = None,
    allow_other_map: bool = False,
) -> GridResult:
    """Every policy of ``mixture`` (and the demonstrator, with ``reference``) from a grid of ``spacing`` [m] over
    ``map``'s free space, ``headings`` each, under every condition.

    Parameters
    ----------
    headings, region
        As :func:`lfd.evaluation.grid.free_space_grid`: a count or the angles [rad]; a box the cells must lie in.
    demos : sequence of Demonstration, optional
        Their paths are kept with the result (``extra["demos_xy"]``, ``extra["demos_index"]``) for the maps.
    scheduler : str or distributed cluster, optional
        Run the chunks of starts on this Dask cluster; the same result as here.
    Others
        As :func:`lfd.evaluation.grid.evaluate_grid` and :func:`lfd.pipeline.stages.closed_loop`.

    Raises
    ------
    ParameterError
        For an unknown policy or condition, or a grid that cannot be laid (the spacing, the headings).
    """
    policies = list(dict.fromkeys(policies))
    conditions = list(dict.fromkeys(conditions))
    bad = [p for p in policies if p not in POLICIES] + [c for c in conditions if c not in CONDITIONS]
    if bad or not policies or not conditions:
        raise ParameterError(
            f"success_grid: unknown policy or condition {bad[0]!r}" if bad else "success_grid: nothing to run"
        )
    check_model(mixture, map, allow_other_map=allow_other_map)
    try:
        grid = free_space_grid(map, spacing, headings, region=region)
    except ValueError as exc:
        raise ParameterError(f"success_grid: {exc}") from None
    makers = _policy_makers(map, mixture, policies, conditions, policy_options)
    if reference:
        demonstrator = DemonstratorPolicy(map)
        makers[REFERENCE] = lambda c: demonstrator
    result = evaluate_grid(
        map,
        makers,
        grid,
        conditions=conditions,
        seed=seed,
        chunk_size=chunk_size,
        time_limit=time_limit,
        scheduler=scheduler,
        progress=progress,
    )
    sr = map.start_region
    result.extra["start_region"] = np.array([sr.xmin, sr.xmax, sr.ymin, sr.ymax])
    if demos is not None:
        result.extra["demos_xy"], result.extra["demos_index"] = demo_paths(demos)
    result.meta.update(
        policies=policies,
        reference=REFERENCE if reference else None,
        conditions=conditions,
        spacing=grid.spacing,
        headings=len(grid.headings),
        n_components=int(mixture.n_components),
        policy_options=dict(policy_options or {}),
        time_limit=float(map.time_limit if time_limit is None else time_limit),
    )
    return result


def grid_metrics(result: GridResult, policy: str, condition: str = "static") -> dict:
    """What notebook 06 reports of a grid for ``policy``: the share of the free space's starts it succeeds from
    (``grid_success_rate``), with the grid's spacing, headings and starts."""
    summary = result.summary()[f"{policy}/{condition}"]
    return {
        "grid_success_rate": summary["success_share"],
        "grid_starts": summary["starts"],
        "grid_spacing": result.grid.spacing,
        "grid_headings": len(result.grid.headings),
    }


def grid_values(result: GridResult, policy: str, policies: Sequence[str], condition: str = "static") -> dict:
    """Notebook 06's metrics of a grid: :func:`grid_metrics` of the run's main ``policy`` at the top, of each of
    ``policies`` under ``"policies"``, and the demonstrator's share (``grid_reference_success_rate``) when the grid
    has the reference; ``condition`` is the one they report."""
    values: dict = {**grid_metrics(result, policy, condition), "policies": {}}
    for p in policies:
        values["policies"][p] = grid_metrics(result, p, condition)
    if (REFERENCE, condition) in result.runs:
        values["grid_reference_success_rate"] = result.success_share(REFERENCE, condition)
    return values


def rerun_starts(
    map: Map, mixture, result: GridResult, index, policy: str, condition: str = "static", *, reference=None
) -> list[Rollout]:
    """The rollouts, traces and all, from starts ``index`` (indices into ``result.grid.starts()``, each run under
    ``condition``) of ``policy``, run again in one simulation: each is the run the map counted (its start, its noise
    stream, the same policy), so its outcome, time to goal and clearance are the map's, to the last bit, where the
    model and the code are those that made it. ``reference`` (default: ``policy`` is :data:`REFERENCE`) runs the
    demonstrator."""
    if reference is None:
        reference = policy == REFERENCE
    return _rerun(map, mixture, result, condition, [(policy, index, reference)])[0]


def rerun_runs(map: Map, mixture, result: GridResult, runs: dict) -> dict:
    """:func:`rerun_starts` of each (policy, condition) -> starts ``index`` of ``runs``: every condition's runs in
    one simulation (each policy drives its own robots, :func:`lfd.evaluation.rollout.evaluate_starts_of`), each
    rollout the one :func:`rerun_starts` gives. Returns (policy, condition) -> rollouts."""
    out = {}
    for condition in dict.fromkeys(c for _, c in runs):
        keys = [key for key in runs if key[1] == condition]
        jobs = [(policy, runs[policy, condition], policy == REFERENCE) for policy, _ in keys]
        out.update(zip(keys, _rerun(map, mixture, result, condition, jobs)))
    return out


def _rerun(map: Map, mixture, result: GridResult, condition: str, jobs: list) -> list[list[Rollout]]:
    """Each (policy, starts ``index``, whether it is the demonstrator) of ``jobs`` under ``condition``, run again
    in one simulation as the grid ran it (its policy options, seed and time limit)."""
    options = result.meta.get("policy_options") or None
    makers = _policy_makers(map, mixture, [policy for policy, _, ref in jobs if not ref], [condition], options)
    work = []
    for policy, index, ref in jobs:
        index = np.asarray(index, dtype=int).reshape(-1)
        controller = DemonstratorPolicy(map) if ref else makers[policy](condition)
        work.append((controller, result.grid.starts(index), index))
    return evaluate_starts_of(
        map, work, seed=result.seed, condition=condition, time_limit=result.meta.get("time_limit")
    )


def cell_rollouts(
    map: Map, mixture, result: GridResult, cell: int, policy: str, condition: str = "static", *, reference=None
) -> list[Rollout]:
    """The rollouts, traces and all, from the starts of grid cell ``cell`` (an index into ``result.grid.cells``) of
    ``policy`` under ``condition``, run again (:func:`rerun_starts`); a warning says where they do not end as the
    map has them (another model or code)."""
    h = len(result.grid.headings)
    index = cell * h + np.arange(h)
    stored = result.runs[policy, condition]["outcome"][index]
    index = index[stored != NOT_RUN]
    runs = rerun_starts(map, mixture, result, index, policy, condition, reference=reference)
    again = np.array([OUTCOMES.index(r.outcome) for r in runs])
    if not np.array_equal(again, stored[stored != NOT_RUN]):
        warnings.warn(
            f"the cell's {policy} rollouts under {condition} end otherwise than the map has them "
            f"({[r.outcome for r in runs]}): another model, map or code",
            stacklevel=2,
        )
    return runs
