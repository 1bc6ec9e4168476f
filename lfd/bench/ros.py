"""``python -m lfd bench ros``: the policy on a ROS graph against the policy in the process, in one run.

For both tasks (a model of 10 simulator demonstrations, the paper's K: 6 for task 1, 10 for task 2) and each
policy (time, state, stable), the same starts of the demonstrations' region run twice:

- through ROS: ``lfd ros try``'s episodes in lockstep (one master of the bench's own, one sim and one drive node
  for the three policies of a task), with the drive node's own timing of every command period: from
  the arrival of the period's last input to the publish of its ``cmd_vel`` (all periods), from the scan's arrival
  (the periods with a scan), and its policy step alone;
- in the process: :func:`lfd.evaluation.rollout.evaluate` one robot at a time, the policy step timed around each
  call (what the drive node's step is, without the graph), and all starts batched as ``lfd rollout`` runs them.

Rows give the latencies' p50 and p99 [ms] against the in-process step's, the episodes per second in lockstep
against ``lfd rollout``'s rollouts per second, and how many outcomes are the same both ways. The target: a p99
scan-to-command latency of at most 5 ms, a twentieth of the 50 ms command period. No reference paths are planned
(neither way): planning is not part of the loop.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from lfd.data.sources import sim
from lfd.evaluation.conditions import sample_starts
from lfd.evaluation.rollout import evaluate
from lfd.pipeline.stages import fit_from_demos, start_seed
from lfd.policies.base import Policy
from lfd.ros.drive import build_policy
from lfd.ros.session import Session, percentiles, try_command
from lfd.world.maps import load_map

__all__ = ["run", "format_table"]

TASKS = (("task1", 6), ("task2", 10))
POLICY_KINDS = ("time", "state", "stable")


class _Timed(Policy):
    """``policy`` with the wall time [ms] of each ``commands`` call kept."""

    def __init__(self, policy: Policy):
        self.policy = policy
        self.times: list[float] = []
        self.last_ = {}

    def reset(self, robots=1) -> None:
        super().reset(robots)
        self.policy.reset(robots)

    def commands(self, observation):
        t0 = time.perf_counter()
        out = self.policy.commands(observation)
        self.times.append((time.perf_counter() - t0) * 1e3)
        self.last_ = self.policy.last_
        return out


def run(quick: bool = False) -> list[dict]:
    """Every (task, policy) both ways.

    Returns
    -------
    list of dict
        ``task``, ``policy``, ``n`` (starts), ``periods`` (command periods through ROS), ``latency``,
        ``scan_latency``, ``node_step`` (the drive node's policy step) and ``step`` (in the process) as
        :func:`lfd.ros.session.percentiles` dicts [ms], ``ros_per_s`` (lockstep episodes per second),
        ``rollout_per_s`` (batched, as lfd rollout), ``single_per_s`` (one at a time), ``same_outcomes``.
    """
    n = 3 if quick else 10
    rows = []
    with tempfile.TemporaryDirectory(prefix="lfd-bench-ros-") as tmp, Session(log_dir=Path(tmp) / "logs") as session:
        for task, k in TASKS:
            m = load_map(task)
            mixture = fit_from_demos(sim.record(m, 6 if quick else 10, 0), k).mixture
            model = Path(tmp) / f"{task}.npz"
            mixture.save(model)
            starts = sample_starts(m, n, "demo", seed=start_seed(0, "demo"))
            for kind in POLICY_KINDS:
                ros = try_command(
                    task, model, policy=kind, n_starts=n, seed=0, regions=("demo",), reference=False, session=session
                )
                policy = build_policy(kind, mixture, m, {"obstacles": "sensed"} if kind == "stable" else {})
                timed = _Timed(policy)
                t0 = time.perf_counter()
                _, single = evaluate(m, timed, starts, seed=0, reference=False, batch_size=1)
                t_single = time.perf_counter() - t0
                t0 = time.perf_counter()
                _, batched = evaluate(m, policy, starts, seed=0, reference=False)
                t_batched = time.perf_counter() - t0
                runs = ros["rollouts"]["static", "demo"]
                info = ros["ros"]
                rows.append(
                    dict(
                        task=task,
                        policy=kind,
                        n=n,
                        periods=info["latency_ms"]["n"] if info["latency_ms"] else 0,
                        latency=info["latency_ms"],
                        scan_latency=info["scan_latency_ms"],
                        node_step=info["policy_step_ms"],
                        step=percentiles(timed.times),
                        ros_per_s=info["rollouts_per_s"],
                        rollout_per_s=n / t_batched,
                        single_per_s=n / t_single,
                        same_outcomes=sum(a.outcome == b.outcome for a, b in zip(runs, batched)),
                    )
                )
    return rows


def _p(stats: dict | None, q: str) -> str:
    return f"{stats[q]:6.2f}" if stats else f"{'-':>6s}"


def format_table(rows: list[dict]) -> str:
    """Plain-text table of :func:`run`'s rows."""
    head = (
        f"{'task':6s} {'policy':6s} {'n':>3s} {'periods':>7s} | {'scan→cmd p50':>12s} {'p99':>6s} | "
        f"{'input→cmd p50':>13s} {'p99':>6s} | {'node step p50':>13s} {'p99':>6s} | {'in-process p50':>14s} "
        f"{'p99':>6s} | {'lockstep/s':>10s} {'rollout/s':>9s} {'1-at-a-time/s':>13s} {'same':>6s}"
    )
    lines = ["latencies in ms per command period (50 ms); rollouts per second of wall time", head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['task']:6s} {r['policy']:6s} {r['n']:3d} {r['periods']:7d} | {_p(r['scan_latency'], 'p50'):>12s} "
            f"{_p(r['scan_latency'], 'p99')} | {_p(r['latency'], 'p50'):>13s} {_p(r['latency'], 'p99')} | "
            f"{_p(r['node_step'], 'p50'):>13s} {_p(r['node_step'], 'p99')} | {_p(r['step'], 'p50'):>14s} "
            f"{_p(r['step'], 'p99')} | {r['ros_per_s']:10.2f} {r['rollout_per_s']:9.2f} {r['single_per_s']:13.2f} "
            f"{r['same_outcomes']:>3d}/{r['n']:<2d}"
        )
    scan_p99 = [r["scan_latency"]["p99"] for r in rows if r["scan_latency"]]
    step_p99 = [r["step"]["p99"] for r in rows if r["step"]]
    if scan_p99 and step_p99:
        lines.append(
            f"worst scan→cmd p99 {max(scan_p99):.2f} ms against the in-process step's {max(step_p99):.2f} ms "
            f"({max(scan_p99) / max(step_p99):.1f}x); target p99 <= 5 ms"
        )
    ros = sum(r["n"] for r in rows) / sum(r["n"] / r["ros_per_s"] for r in rows)
    batched = sum(r["n"] for r in rows) / sum(r["n"] / r["rollout_per_s"] for r in rows)
    lines.append(f"all: lockstep {ros:.2f} rollouts/s against lfd rollout's {batched:.2f}/s ({batched / ros:.1f}x)")
    return "\n".join(lines)
