"""``python -m lfd bench rollout``: batched closed-loop rollouts per second against a copy of the engine before, in
one run.

The velocity drive's engine (:mod:`lfd.world.sim` with :mod:`lfd.world.geometry`: contacts and scans in numpy,
noise drawn in blocks) against :mod:`lfd.bench.rollout_baseline`, a frozen copy of the engine it replaced
(pybullet bodies placed every physics step near an obstacle and its contact points, the scan over every
(robot, ray, box), noise drawn robot by robot), both batched (all starts of a cell in one world) and both calling
today's policies. Each cell runs on the same starts both ways, the two alternating, so a change in the machine's
load hits both alike. Rows give rollouts per second of wall time, the speed-up in wall and in CPU time of this
process (which other jobs on a shared machine inflate less), and check that every rollout has the same outcome
and the same trace, bit for bit.

Two kinds of cells, for both tasks (a model of 10 simulator demonstrations, the paper's K: 6 for task 1, 10 for
task 2):

``cells``
    As notebook 06 runs them: the time- and state-driven policies in every condition (static, moving box, sensor
    noise, both) and the stable policy (distilled from the same model) in the static one, from 50 starts (half in
    the demonstrations' start region, half in the wide region; ``--quick``: 6).
``free space``
    As a success map runs them (``lfd rollout --grid``, a chunk of its starts): each policy from 1000 starts
    (``--quick``: 100) uniform over the free space, headings uniform round the circle, static.

No reference paths are planned (``reference=False``): planning costs the same in both and is not part of the
closed loop.
"""

from __future__ import annotations

import time

import numpy as np

from lfd.bench import rollout_baseline
from lfd.data.sources import sim
from lfd.evaluation.conditions import sample_starts
from lfd.evaluation.names import CONDITIONS
from lfd.evaluation.rollout import evaluate
from lfd.pipeline.stages import fit_from_demos
from lfd.policies.registry import make_policy
from lfd.world.maps import load_map

__all__ = ["run", "format_table", "TARGET"]

TASKS = (("task1", 6), ("task2", 10))
#: The issue's target: batched rollouts per second against the engine before.
TARGET = 3.0


def _model(task: str, k: int, n_demos: int):
    m = load_map(task)
    return m, fit_from_demos(sim.record(m, n_demos, 0), k).mixture


def timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def free_starts(m, n: int, seed: int) -> np.ndarray:
    """``n`` starts (n, 3) uniform over the free space (the robot's footprint clear), headings uniform."""
    rng = np.random.default_rng(seed)
    w, h = m.arena_size
    out = np.empty((0, 2))
    while len(out) < n:
        xy = rng.uniform([0.0, 0.0], [w, h], (4 * n, 2))
        out = np.vstack([out, xy[m.clearance(xy) > m.robot.radius]])
    return np.column_stack([out[:n], rng.uniform(-np.pi, np.pi, n)])


def _compare(ours, before) -> tuple[int, bool, float]:
    """Starts with the same outcome, whether every trace is bit-identical, the largest trace difference (a trace's
    NaN, such as a track column with no track, equals NaN)."""
    same = sum(a.outcome == b.outcome for a, b in zip(ours, before))
    equal = all(
        a.trace.shape == b.trace.shape and np.array_equal(a.trace, b.trace, equal_nan=True) and a.info == b.info
        for a, b in zip(ours, before)
    )
    diff = max((_largest_difference(a.trace, b.trace) for a, b in zip(ours, before)), default=0.0)
    return same, equal, diff


def _largest_difference(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| over two traces of one shape (NaN against NaN: 0; NaN against a number: inf)."""
    if a.shape != b.shape:
        return float("inf")
    d = np.where(np.isnan(a) & np.isnan(b), 0.0, np.abs(a - b))
    return float(np.where(np.isnan(d), np.inf, d).max(initial=0.0))


def _cell(kind_of_cell: str, m, policy, kind: str, condition: str, starts) -> dict:
    kw = dict(seed=7, condition=condition)
    (summary, ours), wall, cpu = timed(lambda: evaluate(m, policy, starts, reference=False, **kw))
    before, wall_0, cpu_0 = timed(lambda: rollout_baseline.evaluate(m, policy, starts, **kw))
    same, equal, diff = _compare(ours, before)
    return dict(
        cells=kind_of_cell,
        task=m.name,
        policy=kind,
        condition=condition,
        n=len(starts),
        wall=wall,
        wall_before=wall_0,
        cpu=cpu,
        cpu_before=cpu_0,
        same_outcomes=same,
        bit_identical=equal,
        max_trace_diff=diff,
        success=summary["success_rate"],
        steps=sum(len(r.trace) for r in ours),
    )


def run(quick: bool = False) -> list[dict]:
    """Time every cell both ways.

    Returns
    -------
    list of dict
        ``cells`` ("cells" or "free space"), ``task``, ``policy``, ``condition``, ``n`` (starts), ``per_s`` and
        ``per_s_before`` (rollouts per wall second), ``speedup`` (wall), ``cpu_speedup``, ``same_outcomes``
        (count), ``bit_identical``, ``max_trace_diff``, ``success``, ``steps`` (command steps simulated); a row
        with ``task`` "all" after each kind of cell sums them.
    """
    n_half = 3 if quick else 25
    n_free = 100 if quick else 1000
    cell_policies = {"time": CONDITIONS, "state": CONDITIONS, "stable": ("static",)}
    rows: dict[str, list[dict]] = {"cells": [], "free space": []}
    for task, k in TASKS:
        m, mixture = _model(task, k, 6 if quick else 10)
        starts = np.vstack([sample_starts(m, n_half, "demo", seed=101), sample_starts(m, n_half, "wide", seed=102)])
        free = free_starts(m, n_free, seed=103)
        for kind, conditions in cell_policies.items():
            policy = make_policy(kind, mixture, m)
            for condition in conditions:
                rows["cells"].append(_cell("cells", m, policy, kind, condition, starts))
            rows["free space"].append(_cell("free space", m, policy, kind, "static", free))
    out = []
    for kind_of_cell, cell_rows in rows.items():
        total = {
            key: sum(r[key] for r in cell_rows)
            for key in ("n", "wall", "wall_before", "cpu", "cpu_before", "same_outcomes", "steps")
        }
        total.update(
            cells=kind_of_cell,
            task="all",
            policy="",
            condition="",
            bit_identical=all(r["bit_identical"] for r in cell_rows),
            max_trace_diff=max(r["max_trace_diff"] for r in cell_rows),
            success=None,
        )
        out += cell_rows + [total]
    for r in out:
        r["per_s"] = r["n"] / r["wall"]
        r["per_s_before"] = r["n"] / r["wall_before"]
        r["speedup"] = r["wall_before"] / r["wall"]
        r["cpu_speedup"] = r["cpu_before"] / r["cpu"]
    return out


def format_table(rows: list[dict]) -> str:
    """Plain-text table of :func:`run`'s rows."""
    header = (
        f"{'cells':10s} {'task':6s} {'policy':6s} {'condition':13s} {'n':>4s} {'rollouts/s':>10s} {'before/s':>9s} "
        f"{'speed-up':>8s} {'CPU':>6s} {'same outcome':>12s} {'bit-identical':>13s} {'success':>7s}"
    )
    lines = [header, "-" * len(header)]
    for r in rows:
        success = "" if r["success"] is None else f"{r['success']:.2f}"
        lines.append(
            f"{r['cells']:10s} {r['task']:6s} {r['policy']:6s} {r['condition']:13s} {r['n']:4d} "
            f"{r['per_s']:10.1f} {r['per_s_before']:9.1f} {r['speedup']:7.2f}x {r['cpu_speedup']:5.2f}x "
            f"{r['same_outcomes']:>7d}/{r['n']:<4d} {'yes' if r['bit_identical'] else 'NO':>13s} {success:>7s}"
        )
    for r in rows:
        if r["task"] == "all":
            met = r["cpu_speedup"] >= TARGET and r["bit_identical"] and r["same_outcomes"] == r["n"]
            lines.append(
                f"{r['cells']}: {r['steps']} command steps; {r['speedup']:.2f}x wall, {r['cpu_speedup']:.2f}x CPU "
                f"the engine before; largest trace difference {r['max_trace_diff']:g}; target >= {TARGET:g}x "
                f"with every outcome and trace the same: {'met' if met else 'NO'}"
            )
    return "\n".join(lines)
