"""``python -m lfd bench rollout``: closed-loop rollouts per second, batched against one at a time, in one run.

For both tasks (a model of 10 simulator demonstrations, the paper's K: 6 for task 1, 10 for task 2), both policies
and every condition (static, moving box, sensor noise, both), the same starts (half in the demonstrations' start
region, half in the wide region) are evaluated twice by :func:`lfd.rollout.evaluate`: all of them in one pybullet
world (``batch_size=None``: one :class:`lfd.sim.MultiRobotWorld`, one ``rayTestBatch`` per sensor tick, the
policy stepped for all robots at once) and one at a time (``batch_size=1``: a world per rollout). The two runs
alternate per cell, so a change in the machine's load hits both alike. Rows give rollouts per second of wall
time and the speed-up both in wall and in CPU time of this process (which other jobs on a shared machine inflate
less), and check that every rollout has the same outcome and the same trace, bit for bit, both ways.

No reference paths are planned (``reference=False``): planning costs the same in both and is not part of the
closed loop.

Rows come for the maps' default drive (``velocity``): the time- and state-driven policies in every condition and
the stable policy (``lfd.stable_policy``, distilled from the same model) in the static one; and for the wheeled
multibody (``simulation.drive: wheels``) the time- and state-driven policies in the static condition, the same
models and starts: the last lines compare the default's batched evaluation with the wheeled one-at-a-time
evaluation that closed-loop evaluation was before.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

__all__ = ["run", "format_table"]

TASKS = (("task1", 6), ("task2", 10))


def _model(task: str, k: int, n_demos: int):
    from lfd.demonstrate import record_demonstrations
    from lfd.maps import load_map
    from lfd.pipeline import fit_from_demos

    m = load_map(task)
    return m, fit_from_demos(record_demonstrations(m, n_demos, seed=0), k).mixture


def _timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def _compare(batched, single) -> tuple[int, bool, float]:
    """Starts with the same outcome, whether every trace is bit-identical, the largest trace difference."""
    same = sum(a.outcome == b.outcome for a, b in zip(batched, single))
    equal = all(a.trace.shape == b.trace.shape and np.array_equal(a.trace, b.trace) for a, b in zip(batched, single))
    diff = max(float(np.abs(a.trace - b.trace).max()) if a.trace.shape == b.trace.shape else float("inf")
               for a, b in zip(batched, single))
    return same, equal, diff


def run(quick: bool = False) -> list[dict]:
    """Time every (task, policy, condition) cell both ways.

    Returns
    -------
    list of dict
        ``drive``, ``task``, ``policy``, ``condition``, ``n`` (starts), ``batched_per_s`` and ``single_per_s``
        (rollouts per wall second), ``speedup`` (wall), ``cpu_speedup``, ``same_outcomes`` (count),
        ``bit_identical``, ``max_trace_diff``, ``success`` (batched, single), ``steps`` (command steps
        simulated); a row with ``task`` "all" after each drive's rows sums them.
    """
    from lfd.rollout import CONDITIONS, evaluate, make_policy, sample_starts

    n_half = 3 if quick else 25
    cells = {"velocity": {"time": CONDITIONS, "state": CONDITIONS, "stable": ("static",)},
             "wheels": {"time": ("static",), "state": ("static",)}}
    rows = {drive: [] for drive in cells}
    for task, k in TASKS:
        m, mixture = _model(task, k, 6 if quick else 10)
        starts = np.vstack([sample_starts(m, n_half, "demo", seed=101), sample_starts(m, n_half, "wide", seed=102)])
        for drive, policies in cells.items():
            md = dataclasses.replace(m, drive=drive)
            for kind, conditions in policies.items():
                policy = make_policy(kind, mixture, md)
                for condition in conditions:
                    kw = dict(seed=7, condition=condition, reference=False)
                    (s_b, batched), wall_b, cpu_b = _timed(lambda: evaluate(md, policy, starts, **kw))
                    (s_1, single), wall_1, cpu_1 = _timed(lambda: evaluate(md, policy, starts, batch_size=1, **kw))
                    same, equal, diff = _compare(batched, single)
                    rows[drive].append(dict(drive=drive, task=task, policy=kind, condition=condition, n=len(starts),
                                            wall_batched=wall_b, wall_single=wall_1, cpu_batched=cpu_b,
                                            cpu_single=cpu_1, same_outcomes=same, bit_identical=equal,
                                            max_trace_diff=diff, success=(s_b["success_rate"], s_1["success_rate"]),
                                            steps=sum(len(r.trace) for r in batched)))
    out = []
    for drive, drive_rows in rows.items():
        total = {key: sum(r[key] for r in drive_rows) for key in ("n", "wall_batched", "wall_single", "cpu_batched",
                                                                   "cpu_single", "same_outcomes", "steps")}
        total.update(drive=drive, task="all", policy="", condition="",
                     bit_identical=all(r["bit_identical"] for r in drive_rows),
                     max_trace_diff=max(r["max_trace_diff"] for r in drive_rows), success=None)
        out += drive_rows + [total]
    rows = out
    for r in rows:
        r["batched_per_s"] = r["n"] / r["wall_batched"]
        r["single_per_s"] = r["n"] / r["wall_single"]
        r["speedup"] = r["wall_single"] / r["wall_batched"]
        r["cpu_speedup"] = r["cpu_single"] / r["cpu_batched"]
    return rows


def format_table(rows: list[dict]) -> str:
    """Plain-text table of :func:`run`'s rows."""
    header = (f"{'drive':8s} {'task':6s} {'policy':6s} {'condition':13s} {'n':>4s} {'batched/s':>10s} {'single/s':>9s} "
              f"{'speed-up':>8s} {'CPU':>6s} {'same outcome':>12s} {'bit-identical':>13s} {'success':>11s}")
    lines = [header, "-" * len(header)]
    for r in rows:
        success = "" if r["success"] is None else f"{r['success'][0]:.2f}/{r['success'][1]:.2f}"
        lines.append(f"{r['drive']:8s} {r['task']:6s} {r['policy']:6s} {r['condition']:13s} {r['n']:4d} {r['batched_per_s']:10.1f} "
                     f"{r['single_per_s']:9.1f} {r['speedup']:7.2f}x {r['cpu_speedup']:5.2f}x "
                     f"{r['same_outcomes']:>7d}/{r['n']:<4d} {'yes' if r['bit_identical'] else 'NO':>13s} "
                     f"{success:>11s}")
    totals = {r["drive"]: r for r in rows if r["task"] == "all"}
    for drive, total in totals.items():
        lines.append(f"{drive}: {total['steps']} command steps per side; largest trace difference batched vs one at "
                     f"a time: {total['max_trace_diff']:g}")
    vel, wheels = totals.get("velocity"), totals.get("wheels")
    if vel and wheels:
        static = [r for r in rows if r["drive"] == "velocity" and r["condition"] == "static"
                  and r["policy"] != "stable"]
        per_s = sum(r["n"] for r in static) / sum(r["wall_batched"] for r in static)
        lines.append(f"static cells: velocity drive batched {per_s:.1f} rollouts/s against the wheeled drive one at "
                     f"a time {wheels['single_per_s']:.1f}/s: {per_s / wheels['single_per_s']:.1f}x")
    lines.append("target: >= 5x the rollouts per second of one at a time, every outcome the same")
    return "\n".join(lines)
