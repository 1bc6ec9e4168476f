"""``python -m lfd bench control``: cost of one policy step (GMR query + control law) against the command period.

One step is what a node driving one robot calls every command period, :meth:`Policy.command`: for the
time-driven policy the GMR retrieval on time at three instants (interpolated from the table the policy computes
once, or, in the "live GMR" row, a batched GMR query), the fusion, the unicycle mapping, the phase update; for the
state-driven one a GMR query on the sensed state, the tube term, the fusion, the mapping; for the stable one the
field, the scan memory, the modulation, the side rule and the approach cap. Each policy's ``command`` runs its
law on Python floats; the peer in the same run is the same step through the batched path with a batch of one
(:meth:`Policy.commands` of an :class:`~lfd.policies.base.Observation` of one row), and every command of the
sequence is checked to be the same, bit for bit, both ways. The live-GMR row (a setting that queries GMR every
period instead of the table, to check the table) has no target. The simulator's own cost for that period
(:meth:`lfd.world.sim.World.step`, five physics steps at 100 Hz with contact checks) is the last peer, so the
table also says how much of a closed-loop run the controller is. Target: a step under 100 µs.

The mixtures have the paper's K (6 for task 1, 10 for task 2) over the default columns
(t, x, y, vx, vy, obstacle_distance, goal_dx, goal_dy), with components strung along a path from the start
region to the goal so that every query lands where a model fitted to demonstrations would put it; the stable
policy's field is distilled from the same mixture (:func:`lfd.policies.stable.stable_from_mixture`).

Times are the fastest window of 20 consecutive calls over the run (:func:`time_per_call`): on a shared machine
the windows that no other job interrupted.
"""

from __future__ import annotations

import copy
import time

import numpy as np

from lfd.models.mixture import Mixture
from lfd.policies.base import Policy
from lfd.policies.stable import StablePolicy
from lfd.policies.state_driven import StateDrivenPolicy
from lfd.policies.time_driven import TimeDrivenPolicy, TimeDrivenSettings
from lfd.world.maps import load_map
from lfd.world.sim import World

#: The target of a one-robot step [µs].
TARGET_US = 100.0

COLUMNS = ("t", "x", "y", "vx", "vy", "obstacle_distance", "goal_dx", "goal_dy")


def synthetic_mixture(map, n_components: int, seed: int = 0, duration: float = 15.0):
    """A Mixture over :data:`COLUMNS` whose components follow a straight-ish path from the start region to the
    goal, with random positive-definite covariances."""

    rng = np.random.default_rng(seed)
    start = map.start_region.center
    goal = np.asarray(map.goal, dtype=float)
    s = (np.arange(n_components) + 0.5) / n_components
    xy = start + np.outer(s, goal - start) + rng.normal(0, 0.2, (n_components, 2))
    vel = np.tile((goal - start) / duration, (n_components, 1))
    means = np.column_stack([s * duration, xy, vel, rng.uniform(0.5, 2.0, n_components), goal - xy])
    d = len(COLUMNS)
    covs = np.empty((n_components, d, d))
    scales = np.array([duration / n_components / 3, 0.2, 0.2, 0.05, 0.05, 0.2, 0.2, 0.2])
    for k in range(n_components):
        a = rng.normal(size=(d, d)) * 0.3
        covs[k] = np.diag(scales) @ (a @ a.T + np.eye(d)) @ np.diag(scales)
    return Mixture(np.full(n_components, 1.0 / n_components), means, covs, COLUMNS, info={"duration": duration})


def _states(map, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    start = map.start_region.center
    goal = np.asarray(map.goal, dtype=float)
    s = rng.uniform(0, 1, n)
    xy = start + np.outer(s, goal - start) + rng.normal(0, 0.3, (n, 2))
    odo = np.column_stack([xy, rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 0.5, n), rng.normal(0, 0.5, n)])
    obstacle = np.column_stack([rng.uniform(0.45, 2.0, n), rng.uniform(-0.5, 0.5, n)])
    return odo, obstacle


def time_per_call(fn, n: int, repeats: int, window: int = 20) -> float:
    """Mean time per call [s] of the fastest window of ``window`` consecutive calls ``fn(i)``, over ``repeats``
    passes of ``i`` = 0 .. n - 1: on a machine shared with other jobs, a window of a millisecond or so that no
    other job interrupted measures the step itself."""
    best = np.inf
    for _ in range(repeats):
        for a in range(0, n - window + 1, window):
            t0 = time.perf_counter()
            for i in range(a, a + window):
                fn(i)
            best = min(best, (time.perf_counter() - t0) / window)
    return best


def _same_both_ways(policy: Policy, steps) -> bool:
    """Whether the float path and the batch of one give the same commands and ``last_``, bit for bit, over a run
    of ``steps`` (t, odometry, distance, bearing) from the same reset."""
    a, b = copy.deepcopy(policy), copy.deepcopy(policy)
    a.reset()
    b.reset()
    return all(a.command(*step) == Policy.command(b, *step) and a.last_ == b.last_ for step in steps)


def run(quick: bool = False) -> list[dict]:
    """Time one policy step per policy and K, both ways, and one simulator command period.

    Returns
    -------
    list of dict
        One row per measurement: ``what``, ``task``, ``K``, ``us_per_step`` [µs], ``period_ms`` (the
        command period), ``fraction_of_period``; for the policies also ``batch_us`` (the same step through
        ``commands`` with a batch of one), ``same`` (every command of the run equal both ways), ``vs_sim_step``
        (step / simulator step), ``target_us`` and ``met``.
    """
    n, repeats = (200, 3) if quick else (2000, 5)
    rows = []
    sim_us = None
    for task, k in (("task1", 6), ("task2", 10)):
        m = load_map(task)
        period = 1.0 / m.command_rate
        mixture = synthetic_mixture(m, k)
        odo, obstacle = _states(m, n, seed=k)
        t_query = np.linspace(0, mixture.info["duration"], n)
        steps = [(float(t_query[i]), odo[i], float(obstacle[i, 0]), float(obstacle[i, 1])) for i in range(n)]
        for name, policy, target in (
            ("time-driven step", TimeDrivenPolicy.for_map(mixture, m), TARGET_US),
            (
                "time-driven step, live GMR",
                TimeDrivenPolicy.for_map(mixture, m, TimeDrivenSettings(retrieval="live")),
                None,
            ),
            ("state-driven step", StateDrivenPolicy.for_map(mixture, m), TARGET_US),
            ("stable step", StablePolicy.for_map(mixture, m), TARGET_US),
        ):
            same = _same_both_ways(policy, steps)

            def step(i, policy=policy):
                policy.command(*steps[i])

            def batch_step(i, policy=policy):
                Policy.command(policy, *steps[i])

            policy.reset()
            step(0)
            sec = time_per_call(step, n, repeats)
            policy.reset()
            batch_sec = time_per_call(batch_step, n, repeats)
            rows.append(
                {
                    "what": name,
                    "task": task,
                    "K": k,
                    "us_per_step": sec * 1e6,
                    "batch_us": batch_sec * 1e6,
                    "same": same,
                    "period_ms": period * 1e3,
                    "fraction_of_period": sec / period,
                    "target_us": target,
                    "met": None if target is None else bool(sec * 1e6 <= target),
                }
            )
            if name == "time-driven step, live GMR":
                # the live step's GMR of its three phases (s, s + h / 2, s + h) alone, in the row below it
                gmr = policy.gmr
                sec = time_per_call(lambda i: gmr.predict(np.array([[t_query[i]]] * 3)), n, repeats)
                rows.append(
                    {
                        "what": "  of which GMR on t (3 rows)",
                        "task": task,
                        "K": k,
                        "us_per_step": sec * 1e6,
                        "period_ms": period * 1e3,
                        "fraction_of_period": sec / period,
                    }
                )
        if sim_us is None:
            with World(m) as world:
                world.reset([*m.start_region.center, 0.0])
                n_sim = 50 if quick else 200
                sec = time_per_call(lambda i: world.step(0.3, 0.2), n_sim, repeats)
            sim_us = sec * 1e6
            rows.append(
                {
                    "what": "simulator command period (peer)",
                    "task": task,
                    "K": None,
                    "us_per_step": sim_us,
                    "period_ms": period * 1e3,
                    "fraction_of_period": sec / period,
                }
            )
    for row in rows:
        if "batch_us" in row:
            row["vs_sim_step"] = row["us_per_step"] / sim_us
    return rows


def format_table(rows: list[dict]) -> str:
    """A plain-text table of :func:`run`'s rows: the step, the same step through the batch of one, their ratio,
    whether every command agreed, and the target."""
    head = (
        f"{'what':30s} {'task':5s} {'K':>2s} {'µs/step':>8s} {'batch of 1':>10s} {'ratio':>6s} {'same':>4s} "
        f"{'% period':>8s} {'× sim':>6s} {'target':>9s} {'met':>3s}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        k = "" if r["K"] is None else str(r["K"])
        policy = "batch_us" in r
        batch = f"{r['batch_us']:10.1f}" if policy else " " * 10
        ratio = f"{r['batch_us'] / r['us_per_step']:5.1f}x" if policy else " " * 6
        same = ("yes" if r["same"] else "NO") if policy else ""
        sim = f"{r['vs_sim_step']:6.3f}" if policy else ""
        target = f"<= {r['target_us']:g} µs" if policy and r["target_us"] is not None else ""
        met = ("yes" if r["met"] else "NO") if policy and r["met"] is not None else ""
        lines.append(
            f"{r['what']:30s} {r['task']:5s} {k:>2s} {r['us_per_step']:8.1f} {batch} {ratio} {same:>4s} "
            f"{100 * r['fraction_of_period']:7.3f}% {sim:>6s} {target:>9s} {met:>3s}"
        )
    lines.append(
        "µs/step: Policy.command on floats; batch of 1: the same step through commands(); ratio: batch / step;"
    )
    lines.append("same: every command and last_ of the run bit for bit equal both ways; the fastest window of 20 steps")
    return "\n".join(lines)
