"""``python -m lfd bench perception``: what the robots' own perception costs per command period, and the closed
loop's rollouts per second with it and without it.

Per sensor (task 1's 57° depth camera, 64 rays at 10 Hz; the 360° lidar of ``task1_lidar``, 360 rays at 5 Hz) and
for 1 and 50 robots in one :class:`lfd.world.sim.MultiRobotWorld` with the noise conditions' noise, every command
period of a few seconds of driving is timed piece by piece (CPU time of this process, which other jobs on a
shared machine inflate less than wall time):

- the particle filter's prediction (every period) and its update with the scan (every sensor period),
  :class:`lfd.world.perception.localisation.ParticleFilter` with its default 200 particles and 30 beams;
- the tracker's update with the scan (every sensor period), :class:`lfd.world.perception.tracking.Tracker`;
- the guard (every period): its memory of scan points and the barrier on v (:mod:`lfd.policies.guard`).

Each row gives the mean per command period (the sensor-period costs spread over the periods between scans) and
the worst period (one with a scan), in milliseconds for all robots together, against the 50 ms command period.

The last rows run the time-driven policy from 2 x 25 starts in the moving + noise condition with all of it
(particle filter, tracker, guard: the defaults) and without (dead reckoning, the map's box, no guard) and give
rollouts per second of wall and CPU time.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from lfd.data.sources import sim
from lfd.evaluation.conditions import NOISE, sample_starts
from lfd.evaluation.rollout import evaluate
from lfd.pipeline.stages import fit_from_demos
from lfd.policies.guard import Guard, SensedGuard
from lfd.policies.registry import make_policy
from lfd.world.maps import load_map
from lfd.world.perception.field import LikelihoodField
from lfd.world.perception.localisation import ParticleFilter
from lfd.world.perception.tracking import Tracker
from lfd.world.sim import MultiRobotWorld

__all__ = ["run", "format_table"]

MAPS = ("task1", "task1_lidar")
PERIOD_MS = 50.0


def _cpu(fn):
    c0 = time.process_time()
    out = fn()
    return out, 1e3 * (time.process_time() - c0)


def _pieces(task: str, n: int, seconds: float) -> dict:
    """Per-period CPU [ms] of each piece for ``n`` robots driving slow arcs for ``seconds``."""
    m = load_map(task)
    starts = sample_starts(m, n, "wide", seed=5)
    field = LikelihoodField(m)
    pf, tracker = ParticleFilter(m, field=field), Tracker(m, field=field)
    guard = SensedGuard(Guard(radius=m.robot.radius, sensor=m.sensor))
    every = int(round(m.command_rate / m.sensor.rate))
    times: dict[str, list[float]] = {"predict": [], "update": [], "tracker": [], "guard": []}
    with MultiRobotWorld(
        m, starts, range(n), odometry_noise=NOISE["odometry"], depth_noise=NOISE["depth"], moving_obstacle=True
    ) as world:
        pf.reset(starts, range(n), odometry_noise=NOISE["odometry"], depth_noise=NOISE["depth"])
        tracker.reset(n)
        guard.reset(n)
        robots = np.arange(n)
        dt = world.command_period
        for k in range(int(seconds / dt)):
            odo = world.odometry()
            _, ms = _cpu(lambda: pf.predict(robots, odo[:, 3], odo[:, 4], dt))
            times["predict"].append(ms)
            if k % every == 0:
                scan = world.depth_scan()
                _, ms = _cpu(lambda: pf.update(robots, scan, world.angles))
                times["update"].append(ms)
                est = pf.estimate(robots)
                unexplained, ms = _cpu(lambda: tracker.update(world.time, robots, est, scan, world.angles))
                times["tracker"].append(ms)
            tracks = tracker.tracks(world.time, robots)
            v = np.full(n, 0.3)
            _, ms = _cpu(
                lambda: guard.limit(world.time, robots, odo, v, scan, world.angles, tracks, unexplained=unexplained)
            )
            times["guard"].append(ms)
            world.step(v, np.full(n, 0.3))
    per_scan = 1.0 / every
    mean = {
        "filter": np.mean(times["predict"]) + per_scan * np.mean(times["update"]),
        "tracker": per_scan * np.mean(times["tracker"]),
        "guard": np.mean(times["guard"]),
    }
    worst = {
        "filter": np.max(times["predict"]) + np.max(times["update"]),
        "tracker": np.max(times["tracker"]),
        "guard": np.max(times["guard"]),
    }
    return dict(task=task, sensor=m.sensor.label, robots=n, mean=mean, worst=worst)


def _rollouts(quick: bool) -> list[dict]:
    m = load_map("task1")
    mixture = fit_from_demos(sim.record(m, 6 if quick else 10, 0), 6).mixture
    n_half = 3 if quick else 25
    starts = np.vstack([sample_starts(m, n_half, "demo", seed=101), sample_starts(m, n_half, "wide", seed=102)])
    rows = []
    for label, guard, kw in (
        ("with (particles, tracker, guard)", True, dict(localisation="particles", obstacles="sensed")),
        ("without (dead reckoning, map box, no guard)", False, dict(localisation="dead_reckoning", obstacles="map")),
    ):
        settings = make_policy("time", mixture, m).settings
        settings = dataclasses.replace(settings, guard=dataclasses.replace(settings.guard, enabled=guard))
        policy = make_policy("time", mixture, m, settings)
        t0, c0 = time.perf_counter(), time.process_time()
        summary, runs = evaluate(m, policy, starts, condition="moving+noise", seed=7, reference=False, **kw)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        rows.append(
            dict(
                perception=label,
                n=len(starts),
                per_s=len(starts) / wall,
                cpu_per_s=len(starts) / cpu,
                success=summary["success_rate"],
                steps=sum(len(r.trace) for r in runs),
            )
        )
    return rows


def run(quick: bool = False) -> list[dict]:
    """The per-period costs for 1 and 50 robots on both sensors, then the rollouts per second with and without
    the robots' perception.

    Returns
    -------
    list of dict
        ``task``, ``sensor``, ``robots``, ``mean`` and ``worst`` (dicts of ``filter``, ``tracker``, ``guard`` [ms
        CPU per command period, all robots]); then rows with ``perception``, ``n``, ``per_s``, ``cpu_per_s``,
        ``success``, ``steps``.
    """
    seconds = 1.0 if quick else 4.0
    rows: list[dict] = [_pieces(task, n, seconds) for task in MAPS for n in (1, 50)]
    return rows + _rollouts(quick)


def format_table(rows: list[dict]) -> str:
    lines = [
        f"robots' perception per command period ({PERIOD_MS:.0f} ms), CPU ms for all robots together: mean (worst)",
        "",
        "| sensor | robots | particle filter | tracker | guard | all | share of the period |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "robots" not in r:
            continue
        total = sum(r["mean"].values())
        worst = sum(r["worst"].values())
        lines.append(
            f"| {r['sensor']} | {r['robots']} | "
            + " | ".join(f"{r['mean'][k]:.2f} ({r['worst'][k]:.2f})" for k in ("filter", "tracker", "guard"))
            + f" | {total:.2f} ({worst:.2f}) | {total / PERIOD_MS:.1%} ({worst / PERIOD_MS:.1%}) |"
        )
    lines += [
        "",
        "closed loop, time-driven policy, task 1, moving + noise:",
        "",
        "| perception | rollouts | per s (wall) | per s (CPU) | success | command steps |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "perception" in r:
            lines.append(
                f"| {r['perception']} | {r['n']} | {r['per_s']:.2f} | {r['cpu_per_s']:.2f} | {r['success']:.2f} | "
                f"{r['steps']} |"
            )
    return "\n".join(lines)
