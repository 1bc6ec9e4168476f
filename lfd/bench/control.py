"""``python -m lfd bench control``: cost of one policy step (GMR query + control law) against the command period.

One step is what the rollout loop calls every command period: :meth:`TimeDrivenPolicy.command` (the GMR
retrieval on time at three instants -- interpolated from the table the policy computes once, or, in the
"live GMR" row, a batched GMR query -- the fusion, the unicycle mapping, the phase update) or
:meth:`StateDrivenPolicy.command` (one GMR query on the sensed state, the tube term, the fusion, the mapping).
The peer in the same run is the simulator's own cost for that period (:meth:`lfd.world.sim.World.step`, five physics
steps at 100 Hz with contact checks), so the table also says how much of a closed-loop run the controller is.

The mixtures have the paper's K (6 for task 1, 10 for task 2) over the default columns
(t, x, y, vx, vy, obstacle_distance, goal_dx, goal_dy), with components strung along a path from the start
region to the goal so that every query lands where a model fitted to demonstrations would put it.
"""

from __future__ import annotations

import time

import numpy as np

from lfd.models.mixture import Mixture
from lfd.policies.state_driven import StateDrivenPolicy
from lfd.policies.time_driven import TimeDrivenPolicy, TimeDrivenSettings
from lfd.world.maps import load_map
from lfd.world.sim import World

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


def time_per_call(fn, n: int, repeats: int) -> float:
    """Best over ``repeats`` of the mean time per call of ``n`` calls [s]."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(n):
            fn(i)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def run(quick: bool = False) -> list[dict]:
    """Time one policy step per policy and K, and one simulator command period.

    Returns
    -------
    list of dict
        One row per measurement: ``what``, ``K``, ``us_per_step`` [µs], ``period_ms`` (the command period),
        ``fraction_of_period`` and, for the policies, ``vs_sim_step`` (policy step / simulator step).
    """
    n, repeats = (200, 3) if quick else (2000, 5)
    rows = []
    sim_us = None
    for task, k in (("task1", 6), ("task2", 10)):
        m = load_map(task)
        period = 1.0 / m.command_rate
        mixture = synthetic_mixture(m, k)
        odo, obstacle = _states(m, n, seed=k)
        for name, policy in (
            ("time-driven step", TimeDrivenPolicy.for_map(mixture, m)),
            ("time-driven step, live GMR", TimeDrivenPolicy.for_map(mixture, m, TimeDrivenSettings(retrieval="live"))),
            ("state-driven step", StateDrivenPolicy.for_map(mixture, m)),
        ):
            t_query = np.linspace(0, mixture.info["duration"], n)

            def step(i, policy=policy):
                policy.command(t_query[i], odo[i], obstacle[i, 0], obstacle[i, 1])

            step(0)
            sec = time_per_call(step, n, repeats)
            rows.append(
                {
                    "what": name,
                    "task": task,
                    "K": k,
                    "us_per_step": sec * 1e6,
                    "period_ms": period * 1e3,
                    "fraction_of_period": sec / period,
                }
            )
        gmr = TimeDrivenPolicy.for_map(mixture, m).gmr
        sec = time_per_call(lambda i: gmr.predict(np.array([[t_query[i]], [t_query[i]], [t_query[i]]])), n, repeats)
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
        if "step" in row["what"] and "peer" not in row["what"]:
            row["vs_sim_step"] = row["us_per_step"] / sim_us
    return rows


def format_table(rows: list[dict]) -> str:
    """A plain-text table of :func:`run`'s rows."""
    lines = [f"{'what':34s} {'task':6s} {'K':>3s} {'µs/step':>9s} {'% of period':>12s} {'× sim step':>11s}"]
    for r in rows:
        k = "" if r["K"] is None else str(r["K"])
        ratio = f"{r['vs_sim_step']:.3f}" if "vs_sim_step" in r else ""
        lines.append(
            f"{r['what']:34s} {r['task']:6s} {k:>3s} {r['us_per_step']:9.1f} "
            f"{100 * r['fraction_of_period']:11.3f}% {ratio:>11s}"
        )
    lines.append("target: a policy step under 100 µs, i.e. under 1 % of the 50 ms command period (20 Hz)")
    return "\n".join(lines)
