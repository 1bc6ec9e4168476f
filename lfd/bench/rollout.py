"""``python -m lfd bench rollout``: closed-loop rollouts per second, batched against one at a time, in one run.

For both tasks (a model of 10 simulator demonstrations, the paper's K: 6 for task 1, 10 for task 2), both policies
and every condition (static, moving box, sensor noise, both), the same starts (half in the demonstrations' start
region, half in the wide region) are evaluated twice by :func:`lfd.evaluation.rollout.evaluate`: all of them in one
pybullet world (``batch_size=None``: one :class:`lfd.world.sim.MultiRobotWorld`, one ``rayTestBatch`` per sensor
tick, the policy stepped for all robots at once) and one at a time (``batch_size=1``: a world per rollout). The two
runs alternate per cell, so a change in the machine's load hits both alike. Rows give rollouts per second of wall
time and the speed-up both in wall and in CPU time of this process (which other jobs on a shared machine inflate
less), and check that every rollout has the same outcome and the same trace, bit for bit, both ways.

No reference paths are planned (``reference=False``): planning costs the same in both and is not part of the
closed loop.

A last table times what the sweep runs, :func:`lfd.evaluation.rollout.evaluate_conditions`: for the time- and
state-driven policies all four conditions on the same starts at once (static and noise robots in one world, the
moving-box ones in another) against the four batched ``evaluate`` calls of the rows above, and checks the rollouts
are the same bit for bit.

Rows come for the maps' default drive (``velocity``): the time- and state-driven policies in every condition and
the stable policy (``lfd.policies.stable``, distilled from the same model) in the static one; and for the wheeled
multibody (``simulation.drive: wheels``) the time- and state-driven policies in the static condition, the same
models and starts: the last lines compare the default's batched evaluation with the wheeled one-at-a-time
evaluation that closed-loop evaluation was before.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from lfd.data.sources import sim
from lfd.evaluation.rollout import CONDITIONS, evaluate, evaluate_conditions, sample_starts
from lfd.pipeline.stages import fit_from_demos
from lfd.policies.registry import make_policy
from lfd.world.maps import load_map

__all__ = ["run", "format_table"]

TASKS = (("task1", 6), ("task2", 10))


def _model(task: str, k: int, n_demos: int):
    m = load_map(task)
    return m, fit_from_demos(sim.record(m, n_demos, 0), k).mixture


def timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def _compare(batched, single) -> tuple[int, bool, float]:
    """Starts with the same outcome, whether every trace is bit-identical, the largest trace difference."""
    same = sum(a.outcome == b.outcome for a, b in zip(batched, single))
    equal = all(a.trace.shape == b.trace.shape and np.array_equal(a.trace, b.trace) for a, b in zip(batched, single))
    diff = max(
        float(np.abs(a.trace - b.trace).max()) if a.trace.shape == b.trace.shape else float("inf")
        for a, b in zip(batched, single)
    )
    return same, equal, diff


def _conditions_at_once(m, policy, starts, kind: str, cells: list[dict]) -> dict:
    """One policy's conditions at once against its per-condition batched ``cells`` (timed above); the same
    rollouts are checked against a fresh per-condition evaluation kept in the cells' order."""

    conditions = [c["condition"] for c in cells]
    kw = dict(seed=7, reference=False)
    results, wall, cpu = timed(lambda: evaluate_conditions(m, policy, [(c, starts) for c in conditions], **kw))
    checks = [
        _compare(runs, evaluate(m, policy, starts, condition=c, **kw)[1]) for c, (_, runs) in zip(conditions, results)
    ]
    return dict(
        drive="conditions",
        task=m.name,
        policy=kind,
        condition="+".join(conditions),
        n=len(starts) * len(conditions),
        wall_batched=wall,
        cpu_batched=cpu,
        wall_single=sum(c["wall_batched"] for c in cells),
        cpu_single=sum(c["cpu_batched"] for c in cells),
        same_outcomes=sum(c[0] for c in checks),
        bit_identical=all(c[1] for c in checks),
        max_trace_diff=max(c[2] for c in checks),
        success=None,
        steps=sum(len(r.trace) for _, runs in results for r in runs),
    )


def run(quick: bool = False) -> list[dict]:
    """Time every (task, policy, condition) cell both ways.

    Returns
    -------
    list of dict
        ``drive``, ``task``, ``policy``, ``condition``, ``n`` (starts), ``batched_per_s`` and ``single_per_s``
        (rollouts per wall second), ``speedup`` (wall), ``cpu_speedup``, ``same_outcomes`` (count),
        ``bit_identical``, ``max_trace_diff``, ``success`` (batched, single), ``steps`` (command steps
        simulated); a row with ``task`` "all" after each drive's rows sums them. Rows with ``drive``
        "conditions" compare all conditions at once (``wall_batched``, ``cpu_batched``) with one batched call per
        condition (``wall_single``, ``cpu_single``).
    """

    n_half = 3 if quick else 25
    cells = {
        "velocity": {"time": CONDITIONS, "state": CONDITIONS, "stable": ("static",)},
        "wheels": {"time": ("static",), "state": ("static",)},
    }
    rows = {drive: [] for drive in cells}
    together = []
    for task, k in TASKS:
        m, mixture = _model(task, k, 6 if quick else 10)
        starts = np.vstack([sample_starts(m, n_half, "demo", seed=101), sample_starts(m, n_half, "wide", seed=102)])
        for drive, policies in cells.items():
            md = dataclasses.replace(m, drive=drive)
            for kind, conditions in policies.items():
                policy = make_policy(kind, mixture, md)
                for condition in conditions:
                    kw = dict(seed=7, condition=condition, reference=False)
                    (s_b, batched), wall_b, cpu_b = timed(lambda: evaluate(md, policy, starts, **kw))
                    (s_1, single), wall_1, cpu_1 = timed(lambda: evaluate(md, policy, starts, batch_size=1, **kw))
                    same, equal, diff = _compare(batched, single)
                    rows[drive].append(
                        dict(
                            drive=drive,
                            task=task,
                            policy=kind,
                            condition=condition,
                            n=len(starts),
                            wall_batched=wall_b,
                            wall_single=wall_1,
                            cpu_batched=cpu_b,
                            cpu_single=cpu_1,
                            same_outcomes=same,
                            bit_identical=equal,
                            max_trace_diff=diff,
                            success=(s_b["success_rate"], s_1["success_rate"]),
                            steps=sum(len(r.trace) for r in batched),
                        )
                    )
                if drive == "velocity" and tuple(conditions) == CONDITIONS:
                    together.append(_conditions_at_once(md, policy, starts, kind, rows[drive][-len(conditions) :]))
    out = []
    for drive, drive_rows in rows.items():
        total = {
            key: sum(r[key] for r in drive_rows)
            for key in ("n", "wall_batched", "wall_single", "cpu_batched", "cpu_single", "same_outcomes", "steps")
        }
        total.update(
            drive=drive,
            task="all",
            policy="",
            condition="",
            bit_identical=all(r["bit_identical"] for r in drive_rows),
            max_trace_diff=max(r["max_trace_diff"] for r in drive_rows),
            success=None,
        )
        out += drive_rows + [total]
    rows = out + together
    for r in rows:
        r["batched_per_s"] = r["n"] / r["wall_batched"]
        r["single_per_s"] = r["n"] / r["wall_single"]
        r["speedup"] = r["wall_single"] / r["wall_batched"]
        r["cpu_speedup"] = r["cpu_single"] / r["cpu_batched"]
    return rows


def format_table(rows: list[dict]) -> str:
    """Plain-text table of :func:`run`'s rows."""
    header = (
        f"{'drive':8s} {'task':6s} {'policy':6s} {'condition':13s} {'n':>4s} {'batched/s':>10s} {'single/s':>9s} "
        f"{'speed-up':>8s} {'CPU':>6s} {'same outcome':>12s} {'bit-identical':>13s} {'success':>11s}"
    )
    lines = [header, "-" * len(header)]
    for r in rows:
        if r["drive"] == "conditions":
            continue
        success = "" if r["success"] is None else f"{r['success'][0]:.2f}/{r['success'][1]:.2f}"
        lines.append(
            f"{r['drive']:8s} {r['task']:6s} {r['policy']:6s} {r['condition']:13s} {r['n']:4d} "
            f"{r['batched_per_s']:10.1f} "
            f"{r['single_per_s']:9.1f} {r['speedup']:7.2f}x {r['cpu_speedup']:5.2f}x "
            f"{r['same_outcomes']:>7d}/{r['n']:<4d} {'yes' if r['bit_identical'] else 'NO':>13s} "
            f"{success:>11s}"
        )
    totals = {r["drive"]: r for r in rows if r["task"] == "all"}
    for drive, total in totals.items():
        lines.append(
            f"{drive}: {total['steps']} command steps per side; largest trace difference batched vs one at "
            f"a time: {total['max_trace_diff']:g}"
        )
    vel, wheels = totals.get("velocity"), totals.get("wheels")
    if vel and wheels:
        static = [
            r for r in rows if r["drive"] == "velocity" and r["condition"] == "static" and r["policy"] != "stable"
        ]
        per_s = sum(r["n"] for r in static) / sum(r["wall_batched"] for r in static)
        lines.append(
            f"static cells: velocity drive batched {per_s:.1f} rollouts/s against the wheeled drive one at "
            f"a time {wheels['single_per_s']:.1f}/s: {per_s / wheels['single_per_s']:.1f}x"
        )
    lines.append("target: >= 5x the rollouts per second of one at a time, every outcome the same")
    at_once = [r for r in rows if r["drive"] == "conditions"]
    if at_once:
        head = (
            f"{'task':6s} {'policy':6s} {'n':>4s} {'at once [s]':>11s} {'per condition [s]':>17s} "
            f"{'speed-up':>8s} {'CPU':>6s} {'same outcome':>12s} {'bit-identical':>13s}"
        )
        lines += [
            "",
            "all four conditions at once (evaluate_conditions, as the sweep runs them) against one batched "
            "evaluate per condition",
            head,
            "-" * len(head),
        ]
        for r in at_once:
            lines.append(
                f"{r['task']:6s} {r['policy']:6s} {r['n']:4d} {r['wall_batched']:11.2f} "
                f"{r['wall_single']:17.2f} {r['speedup']:7.2f}x {r['cpu_speedup']:5.2f}x "
                f"{r['same_outcomes']:>7d}/{r['n']:<4d} {'yes' if r['bit_identical'] else 'NO':>13s}"
            )
        wall = sum(r["wall_single"] for r in at_once) / sum(r["wall_batched"] for r in at_once)
        cpu = sum(r["cpu_single"] for r in at_once) / sum(r["cpu_batched"] for r in at_once)
        lines.append(f"all: {wall:.2f}x wall, {cpu:.2f}x CPU")
    return "\n".join(lines)
