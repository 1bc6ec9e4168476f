"""``python -m lfd bench sim``: how fast the simulator and the demonstrator run on this machine.

Rows: per task, the wall time to record ``n_demos`` demonstrations and the real-time factor while doing so
(simulated seconds per wall second, and per CPU second of this process, which other jobs on a shared machine do
not inflate); and the bare physics rate (``stepSimulation`` calls per second and the
real-time factor of stepping alone), the cost of one command period of :meth:`lfd.world.sim.World.step` (contact checks
included) and of one depth scan. The target is at least 100x real time on one core.
"""

from __future__ import annotations

import time

from lfd.world.demonstrator import Costmap, record_demonstrations
from lfd.world.maps import load_map
from lfd.world.sim import World

__all__ = ["run", "format_table"]


def _demo_rows(n_demos: int) -> list[dict]:
    rows = []
    for task in ("task1", "task2"):
        m = load_map(task)
        t0 = time.perf_counter()
        cm = Costmap(m)
        t_costmap = time.perf_counter() - t0
        t0, c0 = time.perf_counter(), time.process_time()
        demos = record_demonstrations(m, n_demos, seed=0, costmap=cm)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        # failed attempts (if any) count in the wall time only, so the factor errs low
        simulated = sum(len(d.commands["t"]) for d in demos) / m.command_rate
        rows.append(
            {
                "what": f"record {n_demos} demos {task}",
                "wall_s": wall,
                "simulated_s": simulated,
                "real_time_factor": simulated / wall,
                "cpu_real_time_factor": simulated / cpu,
                "note": f"retries {sum(d.info['retries'] for d in demos)}, costmap {t_costmap * 1e3:.0f} ms",
            }
        )
    return rows


def _physics_rows(seconds: float) -> list[dict]:
    m = load_map("task1")
    rows = []
    with World(m) as world:
        world.reset([1.0, 3.0, 0.0])
        n_cmd = int(round(seconds * m.command_rate))
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(n_cmd):
            world.step(0.3, 0.2 if (k // 40) % 2 else -0.2)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        rows.append(
            {
                "what": "World.step (contacts checked every physics step)",
                "wall_s": wall,
                "simulated_s": world.time,
                "real_time_factor": world.time / wall,
                "cpu_real_time_factor": world.time / cpu,
                "note": f"{wall / n_cmd * 1e6:.0f} us per command period",
            }
        )

        n_phys = int(round(seconds / m.time_step))
        t0, c0 = time.perf_counter(), time.process_time()
        world.advance_physics(n_phys)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        rows.append(
            {
                "what": "bare stepSimulation",
                "wall_s": wall,
                "simulated_s": n_phys * m.time_step,
                "real_time_factor": n_phys * m.time_step / wall,
                "cpu_real_time_factor": n_phys * m.time_step / cpu,
                "note": f"{n_phys / wall:.0f} steps/s at time_step {m.time_step} s",
            }
        )

        n_scan = max(10, int(round(seconds * m.sensor.rate)))
        t0 = time.perf_counter()
        for _ in range(n_scan):
            world._scan_cache = None  # force a fresh ray batch each time
            world.depth_scan()
        wall = time.perf_counter() - t0
        rows.append(
            {
                "what": f"depth_scan ({world.n_rays} rays)",
                "wall_s": wall,
                "simulated_s": float("nan"),
                "real_time_factor": float("nan"),
                "cpu_real_time_factor": float("nan"),
                "note": f"{wall / n_scan * 1e6:.0f} us per scan",
            }
        )
    return rows


def run(n_demos: int = 10, quick: bool = False) -> list[dict]:
    """Run the benchmark; ``quick`` records 2 demos per task and steps 20 simulated seconds instead of 100."""
    if quick:
        n_demos = min(n_demos, 2)
    return _demo_rows(n_demos) + _physics_rows(20.0 if quick else 100.0)


def format_table(rows: list[dict]) -> str:
    """Plain-text table of :func:`run`'s rows."""

    def num(value, fmt):
        return "" if value != value else format(value, fmt)  # NaN: not applicable

    header = f"{'what':<50} {'wall [s]':>9} {'sim [s]':>9} {'x real time':>11} {'x per CPU s':>11}  note"
    lines = [header, "-" * len(header)]
    for r in rows:
        lines.append(
            f"{r['what']:<50} {r['wall_s']:>9.3f} {num(r['simulated_s'], '.1f'):>9} "
            f"{num(r['real_time_factor'], '.0f'):>11} {num(r['cpu_real_time_factor'], '.0f'):>11}  "
            f"{r['note']}"
        )
    lines.append("target: at least 100x real time on one core (the simulator runs in this one thread)")
    return "\n".join(lines)
