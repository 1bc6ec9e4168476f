"""Where a policy works: closed-loop rollouts from starts on a grid over the whole free space.

The arena is cut into square cells of ``spacing``; a cell takes part when the robot's footprint fits at its centre
(clearance above the robot radius), and from its centre the robot starts at rest facing each of ``headings``
directions, evenly round the circle from -pi. Every policy and condition runs from the same starts, start ``i``
(cell ``i // H``, heading ``i % H``) with the sensor-noise stream ``(seed, i)`` of
:func:`lfd.evaluation.conditions.noise_seeds`, so a rollout depends on nothing but its start, its stream, the policy,
the map and the condition: the grid can be cut into chunks of starts in any way, run on one machine or as tasks
of a Dask cluster (:func:`evaluate_grid`'s ``scheduler``), and every rollout comes out the same, bit for bit. With a
moving box, the cells its footprint covers at the start are not run for that condition.

Per start: the outcome (goal, contact, timeout), the time to the goal and the smallest clearance of the robot's
body; per cell (:class:`GridResult`): the success rate over its headings, the outcome mix, the mean time to goal of
its successes and the smallest clearance of its runs; per policy and condition the share of the free space's
starts from which it succeeds. :meth:`GridResult.save` writes all of it to one ``.npz`` (schema
:data:`GRID_SCHEMA`), :meth:`GridResult.load` reads it back (``allow_pickle=False``, every field checked).
"""

from __future__ import annotations

import copy
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lfd.evaluation.conditions import condition_settings
from lfd.evaluation.rollout import evaluate_starts
from lfd.io import LfdFileError, atomic_write_npz, read_npz
from lfd.optional import require
from lfd.world.maps import Box, Map

__all__ = [
    "GRID_SCHEMA",
    "OUTCOMES",
    "NOT_RUN",
    "Grid",
    "GridResult",
    "free_space_grid",
    "evaluate_grid",
    "run_chunk",
    "DEFAULT_CHUNK",
]

GRID_SCHEMA = "lfd.grid/1"
#: Outcome codes of a start: index into this tuple; :data:`NOT_RUN` for a start the condition does not run.
OUTCOMES = ("goal", "contact", "timeout")
NOT_RUN = -1
#: Starts per chunk (one simulation each): a chunk's traces take ~125 kB per start while it runs.
DEFAULT_CHUNK = 1000
# The largest grid: cells x headings (a 6 m arena at 1 cm with 8 headings is 2.9 million starts).
MAX_STARTS = 4_000_000


@dataclass(frozen=True)
class Grid:
    """Starts on a grid over a map's free space.

    Attributes
    ----------
    spacing : float
        Cell size [m].
    shape : (int, int)
        Cells (ny, nx) over the arena; cell (iy, ix) is centred at ``origin + spacing * (ix, iy)``.
    origin : ndarray (2,)
        Centre [m] of cell (0, 0).
    cells : ndarray (n_cells, 2) of int
        (iy, ix) of the cells whose centre the robot fits on, row by row from the bottom.
    headings : ndarray (H,)
        Start headings [rad].
    """

    spacing: float
    shape: tuple[int, int]
    origin: np.ndarray
    cells: np.ndarray
    headings: np.ndarray

    @property
    def n_starts(self) -> int:
        return len(self.cells) * len(self.headings)

    @property
    def centres(self) -> np.ndarray:
        """Cell centres (n_cells, 2) [m]."""
        return self.origin + self.spacing * self.cells[:, ::-1].astype(float)

    def starts(self, indices=None) -> np.ndarray:
        """Start poses (n, 3) of start ``indices`` (all by default): cell ``i // H``, heading ``i % H``."""
        h = len(self.headings)
        idx = np.arange(self.n_starts) if indices is None else np.asarray(indices, dtype=int)
        return np.column_stack([self.centres[idx // h], self.headings[idx % h]])

    def per_cell(self, values: np.ndarray, fill=np.nan) -> np.ndarray:
        """Values (n_cells, ...) laid out as the map (ny, nx, ...), ``fill`` in the cells not in the grid."""
        values = np.asarray(values)
        out = np.full(tuple(self.shape) + values.shape[1:], fill, dtype=np.result_type(values, type(fill)))
        out[self.cells[:, 0], self.cells[:, 1]] = values
        return out

    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) [m] of the cells' edges, for drawing the map."""
        half = self.spacing / 2
        ny, nx = self.shape
        x0, y0 = self.origin - half
        return float(x0), float(x0 + nx * self.spacing), float(y0), float(y0 + ny * self.spacing)


def free_space_grid(map: Map, spacing: float, headings, *, region: Box | None = None) -> Grid:
    """The grid of ``spacing`` [m] over ``map``'s arena, its cells where the robot fits at the centre (clearance
    above the robot radius; within ``region`` only, when given), each with ``headings``: a count, evenly round the
    circle from -pi, or the angles [rad] themselves.

    Raises
    ------
    ValueError
        For a spacing that is not finite, under 1 cm or larger than the arena, no headings, or a grid of no
        cell or of more than :data:`MAX_STARTS` starts.
    """
    spacing = float(spacing)
    if not (math.isfinite(spacing) and 0.01 <= spacing <= min(map.arena_size)):
        raise ValueError(f"grid spacing must be between 0.01 m and the arena's size, got {spacing!r}")
    if np.ndim(headings) == 0:
        if isinstance(headings, bool) or int(headings) != headings or headings < 1:
            raise ValueError(f"headings must be a whole number >= 1 or angles, got {headings!r}")
        angles = -math.pi + 2.0 * math.pi * np.arange(int(headings)) / int(headings)
    else:
        angles = np.asarray(headings, dtype=float).reshape(-1)
        if not len(angles) or not np.all(np.isfinite(angles)):
            raise ValueError(f"headings must be finite angles [rad], got {np.asarray(headings).tolist()}")
    centres, origin, shape = map.grid_centres(spacing)
    free = map.clearance(centres) > map.robot.radius
    if region is not None:
        free &= region.contains(centres)
    if free.sum() * len(angles) > MAX_STARTS:
        raise ValueError(
            f"grid of {spacing} m with {len(angles)} headings is {free.sum() * len(angles)} starts, above the limit "
            f"of {MAX_STARTS}: choose a larger spacing or fewer headings"
        )
    if not free.any():
        raise ValueError(f"map {map.name!r}: no cell of a {spacing} m grid has room for the robot")
    nx = shape[1]
    index = np.flatnonzero(free)
    cells = np.column_stack([index // nx, index % nx])
    return Grid(spacing, tuple(shape), origin, cells, angles)


def _runnable(map: Map, grid: Grid, condition: str) -> np.ndarray:
    """Which starts (bool (n_starts,)) a condition runs: all, but with the moving box those the box covers."""
    ok = np.ones(grid.n_starts, dtype=bool)
    if condition_settings(condition)["moving_obstacle"]:
        box = map.moving_obstacle.box_at(0.0)
        covered = map.clearance(grid.centres, boxes=map.boxes + (box,)) <= map.robot.radius
        ok &= ~np.repeat(covered, len(grid.headings))
    return ok


def run_chunk(task: dict) -> dict:
    """One chunk of a grid: the rollouts of ``task["policy"]`` from ``task["starts"]`` (m, 3), the grid's start
    indices ``task["indices"]`` (m,), under ``task["condition"]`` with noise seed ``task["seed"]`` (and
    ``task["localisation"]``, default "particles"); what a Dask
    worker runs. Returns ``outcome`` (int8), ``time_to_goal`` [s] and ``min_clearance`` [m] (m,), ``indices``."""
    rollouts = evaluate_starts(
        task["map"],
        # a copy: a worker running tasks in threads shares one object between them, and a policy keeps state
        copy.deepcopy(task["policy"]),
        task["starts"],
        task["indices"],
        seed=task["seed"],
        condition=task["condition"],
        time_limit=task.get("time_limit"),
        localisation=task.get("localisation", "particles"),
    )
    return {
        "indices": np.asarray(task["indices"], dtype=np.int64),
        "outcome": np.array([OUTCOMES.index(r.outcome) for r in rollouts], dtype=np.int8),
        "time_to_goal": np.array([r.time_to_goal for r in rollouts], dtype=float),
        "min_clearance": np.array([r.min_clearance for r in rollouts], dtype=float),
    }


@dataclass
class GridResult:
    """Per-start results of :func:`evaluate_grid` for every (policy, condition), and what is made of them.

    Attributes
    ----------
    map_name : str
    grid : Grid
    seed : int
    runs : dict
        (policy, condition) -> {"outcome": int8 (n_starts,) (index into :data:`OUTCOMES`, :data:`NOT_RUN`),
        "time_to_goal": (n_starts,) [s] (nan unless goal), "min_clearance": (n_starts,) [m] (nan if not run)}.
    meta : dict
        Anything JSON the caller records (the model, the start region, the demonstrations' paths are arrays:
        ``extra``).
    extra : dict of str to ndarray
        Arrays stored alongside (e.g. ``start_region`` (4,), ``demos_xy`` (n, 2) with ``demos_index`` (n,)).
    """

    map_name: str
    grid: Grid
    seed: int
    runs: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    @property
    def policies(self) -> list[str]:
        return list(dict.fromkeys(p for p, _ in self.runs))

    @property
    def conditions(self) -> list[str]:
        return list(dict.fromkeys(c for _, c in self.runs))

    def success_share(self, policy: str, condition: str = "static") -> float:
        """Share of the starts the condition runs from which ``policy`` reaches the goal."""
        outcome = self.runs[policy, condition]["outcome"]
        run = outcome != NOT_RUN
        return float(np.count_nonzero(outcome == 0) / max(np.count_nonzero(run), 1))

    def _per_cell(self, policy: str, condition: str) -> dict:
        h = len(self.grid.headings)
        r = self.runs[policy, condition]
        outcome = r["outcome"].reshape(-1, h)
        counts = np.stack([(outcome == k).sum(axis=1) for k in range(len(OUTCOMES))], axis=1)
        n = counts.sum(axis=1)
        goal = outcome == 0
        ttg = np.where(goal, r["time_to_goal"].reshape(-1, h), 0.0).sum(axis=1)
        clearance = np.where(outcome != NOT_RUN, r["min_clearance"].reshape(-1, h), np.inf).min(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return {
                "success": np.where(n > 0, counts[:, 0] / n, np.nan),
                "counts": counts,
                "time_to_goal": np.where(counts[:, 0] > 0, ttg / counts[:, 0], np.nan),
                "min_clearance": np.where(np.isfinite(clearance), clearance, np.nan),
            }

    def cell_map(self, policy: str, condition: str = "static", what: str = "success") -> np.ndarray:
        """A per-cell quantity as the map (ny, nx), nan outside the grid: ``success`` (rate over the cell's
        headings), ``time_to_goal`` (mean over its successes [s]), ``min_clearance`` (over its runs [m]), or
        ``goal`` / ``contact`` / ``timeout`` (share of its runs)."""
        cell = self._per_cell(policy, condition)
        if what in OUTCOMES:
            n = cell["counts"].sum(axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                values = np.where(n > 0, cell["counts"][:, OUTCOMES.index(what)] / n, np.nan)
        elif what in ("success", "time_to_goal", "min_clearance"):
            values = cell[what]
        else:
            raise ValueError(
                f"unknown grid quantity {what!r}; choose from success, time_to_goal, min_clearance, "
                + ", ".join(OUTCOMES)
            )
        return self.grid.per_cell(values)

    def cell_of(self, xy) -> int:
        """Index of the grid's cell that holds the point ``xy`` [m]; a ValueError if it is not in the grid."""
        x, y = (float(v) for v in np.asarray(xy, dtype=float).reshape(2))
        ix, iy = (int(math.floor((v - o) / self.grid.spacing + 0.5)) for v, o in zip((x, y), self.grid.origin))
        hit = np.flatnonzero((self.grid.cells[:, 0] == iy) & (self.grid.cells[:, 1] == ix))
        if not len(hit):
            raise ValueError(f"({x:.3f}, {y:.3f}) m is in no cell of the grid (outside the free space or the arena)")
        return int(hit[0])

    def summary(self) -> dict:
        """Per (policy, condition): starts run, success share and the counts of each outcome (JSON-ready)."""
        out = {}
        for (policy, condition), r in self.runs.items():
            outcome = r["outcome"]
            run = outcome != NOT_RUN
            ttg = r["time_to_goal"][outcome == 0]
            out[f"{policy}/{condition}"] = {
                "starts": int(np.count_nonzero(run)),
                "success_share": self.success_share(policy, condition),
                **{k: int(np.count_nonzero(outcome == i)) for i, k in enumerate(OUTCOMES)},
                "median_time_to_goal": float(np.median(ttg)) if len(ttg) else None,
            }
        return out

    # ------------------------------------------------------------------------------------------------- files
    def save(self, path: str | os.PathLike) -> Path:
        """Write everything to one ``.npz`` (schema :data:`GRID_SCHEMA`), atomically."""
        g = self.grid
        arrays = {
            "spacing": np.array(g.spacing),
            "shape": np.array(g.shape, dtype=np.int64),
            "origin": np.asarray(g.origin, dtype=float),
            "cells": np.asarray(g.cells, dtype=np.int64),
            "headings": np.asarray(g.headings, dtype=float),
        }
        keys = []
        for i, ((policy, condition), r) in enumerate(self.runs.items()):
            keys.append([policy, condition])
            for name in _RUN_FIELDS:
                arrays[f"run{i}_{name}"] = r[name]
        for name, value in self.extra.items():
            arrays[f"extra_{name}"] = np.asarray(value)
        meta = {**self.meta, "map": self.map_name, "seed": int(self.seed), "runs": keys, "outcomes": list(OUTCOMES)}
        return atomic_write_npz(path, GRID_SCHEMA, arrays, meta)

    @classmethod
    def load(cls, path: str | os.PathLike) -> GridResult:
        """Read a file written by :meth:`save`; schema, every field and its shape are checked (one-line
        :class:`lfd.io.LfdFileError` naming the file and the field)."""
        arrays, meta = read_npz(path, GRID_SCHEMA)

        def get(name: str, kind: str, ndim: int) -> np.ndarray:
            if name not in arrays:
                raise LfdFileError(f"{path}: missing field {name!r}")
            a = arrays[name]
            if a.dtype.kind not in kind or a.ndim != ndim:
                raise LfdFileError(f"{path}: field {name!r} must be a {ndim}-d {kind!r} array, got {a.dtype} {a.shape}")
            return a

        spacing = float(get("spacing", "f", 0))
        shape = get("shape", "i", 1)
        origin = get("origin", "f", 1)
        cells = get("cells", "i", 2)
        headings = get("headings", "f", 1)
        if shape.shape != (2,) or origin.shape != (2,) or cells.shape[1:] != (2,) or not len(headings):
            raise LfdFileError(f"{path}: fields shape, origin, cells, headings do not describe a grid")
        if len(cells) and (cells.min() < 0 or np.any(cells.max(axis=0) >= shape)):
            raise LfdFileError(f"{path}: field 'cells' has cells outside the grid's shape {shape.tolist()}")
        grid = Grid(spacing, (int(shape[0]), int(shape[1])), origin, cells, headings)
        keys = meta.get("runs")
        if not isinstance(keys, list) or not all(isinstance(k, list) and len(k) == 2 for k in keys):
            raise LfdFileError(f"{path}: field __meta__ must hold 'runs', a list of [policy, condition]")
        runs = {}
        for i, (policy, condition) in enumerate(keys):
            r = {name: get(f"run{i}_{name}", kind, 1) for name, kind in _RUN_FIELDS.items()}
            for name, a in r.items():
                if a.shape != (grid.n_starts,):
                    raise LfdFileError(
                        f"{path}: field 'run{i}_{name}' has {a.shape[0]} values for {grid.n_starts} starts"
                    )
            if not np.isin(r["outcome"], [NOT_RUN, *range(len(OUTCOMES))]).all():
                raise LfdFileError(f"{path}: field 'run{i}_outcome' holds codes outside {NOT_RUN}..{len(OUTCOMES) - 1}")
            runs[str(policy), str(condition)] = r
        extra = {k[len("extra_") :]: v for k, v in arrays.items() if k.startswith("extra_")}
        other = {k: v for k, v in meta.items() if k not in ("map", "seed", "runs", "outcomes")}
        return cls(str(meta.get("map", "")), grid, int(meta.get("seed", 0)), runs, other, extra)


#: Per-start arrays of a run in the file, and their dtype kinds.
_RUN_FIELDS = {"outcome": "i", "time_to_goal": "f", "min_clearance": "f"}


def evaluate_grid(
    map: Map,
    policies: dict[str, Callable[[str], object]],
    grid: Grid,
    *,
    conditions: Sequence[str] = ("static",),
    seed: int = 0,
    chunk_size: int = DEFAULT_CHUNK,
    time_limit: float | None = None,
    scheduler=None,
    progress: Callable[[str], None] | None = None,
    localisation: str = "particles",
) -> GridResult:
    """Every policy under every condition from every start of ``grid``.

    Parameters
    ----------
    policies : dict
        Name -> a function of the condition giving the policy to run under it (a policy may know the moving box).
    conditions : sequence of str
        Of :data:`lfd.evaluation.names.CONDITIONS`.
    chunk_size : int
        Starts per simulation (and per Dask task).
    scheduler : str or distributed cluster, optional
        Run the chunks as tasks of the Dask cluster at this address (``tcp://host:8786``) instead of one after
        the other here; the result is the same to the last bit.
    progress : callable, optional
        Called with one line per finished chunk.
    localisation : str
        How a robot with odometry noise knows its pose (:mod:`lfd.evaluation.onboard`).
    """
    for condition in conditions:
        condition_settings(condition)
    chunk_size = int(chunk_size)
    if chunk_size < 1:
        raise ValueError(f"chunk size must be at least 1, got {chunk_size}")
    tasks, keys = [], []
    for name, make in policies.items():
        for condition in conditions:
            policy = make(condition)
            run = np.flatnonzero(_runnable(map, grid, condition))
            for a in range(0, len(run), chunk_size):
                idx = run[a : a + chunk_size]
                tasks.append(
                    dict(
                        map=map,
                        policy=policy,
                        starts=grid.starts(idx),
                        indices=idx,
                        seed=int(seed),
                        condition=condition,
                        time_limit=time_limit,
                        localisation=localisation,
                    )
                )
                keys.append((name, condition))
    results = _run_tasks(tasks, keys, scheduler, progress)
    runs = {}
    for name in policies:
        for condition in conditions:
            r = {
                "outcome": np.full(grid.n_starts, NOT_RUN, dtype=np.int8),
                "time_to_goal": np.full(grid.n_starts, np.nan),
                "min_clearance": np.full(grid.n_starts, np.nan),
            }
            for key, out in zip(keys, results):
                if key == (name, condition):
                    for f in _RUN_FIELDS:
                        r[f][out["indices"]] = out[f]
            runs[name, condition] = r
    return GridResult(map.name, grid, int(seed), runs)


def _run_tasks(tasks: list[dict], keys: list, scheduler, progress) -> list[dict]:
    total = sum(len(t["indices"]) for t in tasks)
    done = 0

    def report(key, out):
        nonlocal done
        done += len(out["indices"])
        if progress is not None:
            progress(f"{key[0]}/{key[1]}: {done}/{total} starts")

    if scheduler is None:
        out = []
        for key, task in zip(keys, tasks):
            out.append(run_chunk(task))
            report(key, out[-1])
        return out
    distributed = require("distributed")
    with distributed.Client(scheduler, timeout="20s") as client:
        # the map and each policy go to the workers once, not with every chunk
        shared: dict[int, object] = {}
        for task in tasks:
            for key in ("map", "policy"):
                if id(task[key]) not in shared:
                    shared[id(task[key])] = client.scatter(task[key], broadcast=True, hash=False)
        # The chunks dealt round the workers as they are now (a hint: any worker may take a chunk later), so that
        # every worker starts at once instead of the scheduler learning from the first chunks how long one takes.
        workers = sorted(client.scheduler_info()["workers"]) or [None]
        futures = [
            client.submit(
                run_chunk,
                {**task, "map": shared[id(task["map"])], "policy": shared[id(task["policy"])]},
                pure=False,
                workers=None if workers[i % len(workers)] is None else [workers[i % len(workers)]],
                allow_other_workers=True,
            )
            for i, task in enumerate(tasks)
        ]
        index = {f.key: i for i, f in enumerate(futures)}
        out: list = [None] * len(tasks)
        for future in distributed.as_completed(futures):
            i = index[future.key]
            out[i] = future.result()
            report(keys[i], out[i])
    return out
