"""``lfd bench import``: importing a 10-demonstration bag, in messages per second, against reading the same bag
with ``rosbags`` alone (open, iterate every message of the imported topics, deserialize it), in one run.

The demonstrations are the simulator's (task1, seed 0); they are exported with the realistic streams of the
round-trip tests (odom 30 Hz, scan 10 Hz, cmd_vel 20 Hz, /tf at the odom rate, jitter and drops) as a ROS 1 bag
and a ROS 2 MCAP bag. Each reader runs ``repeats`` times; the best time counts.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from lfd.data.sources import rosbag, sim
from lfd.data.sources.rosbag import typestore
from lfd.optional import require
from lfd.world.maps import load_map


def _rosbags_alone(path: Path, ros: int) -> int:
    AnyReader = require("rosbags.highlevel").AnyReader

    n = 0
    with AnyReader([path], default_typestore=typestore(ros)) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n += 1
    return n


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run(quick: bool = False, n_demos: int = 10) -> list[dict]:
    m = load_map("task1")
    demos = sim.record(m, n_demos, 0)
    repeats = 2 if quick else 5
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for fmt, name in (("bag", "demos.bag"), ("mcap", "demos_mcap")):
            path = rosbag.write_bag(
                Path(tmp) / name,
                demos,
                map=m,
                jitter=0.003,
                latency=0.005,
                drop=0.01,
                odom_offset=(0.5, -0.3, 0.1),
                seed=0,
            )
            ros = 1 if fmt == "bag" else 2
            n_messages = _rosbags_alone(path, ros)
            imported = rosbag.read_bags([path], map=m)
            t_ours = _best(lambda: rosbag.read_bags([path], map=m), repeats)
            t_peer = _best(lambda: _rosbags_alone(path, ros), repeats)
            rows.append(
                {
                    "format": fmt,
                    "demos": len(imported),
                    "messages": n_messages,
                    "lfd_s": t_ours,
                    "rosbags_s": t_peer,
                    "lfd_msgs_per_s": n_messages / t_ours,
                    "rosbags_msgs_per_s": n_messages / t_peer,
                    "ratio": t_peer / t_ours,
                }
            )
    return rows


def format_table(rows: list[dict]) -> str:
    header = (
        f"{'format':<7} {'demos':>5} {'messages':>9} {'lfd import [s]':>15} {'rosbags [s]':>12} "
        f"{'lfd msg/s':>10} {'rosbags msg/s':>14} {'lfd / rosbags speed':>20}"
    )
    lines = [header, "-" * len(header)]
    for r in rows:
        lines.append(
            f"{r['format']:<7} {r['demos']:>5} {r['messages']:>9} {r['lfd_s']:>15.3f} "
            f"{r['rosbags_s']:>12.3f} {r['lfd_msgs_per_s']:>10.0f} {r['rosbags_msgs_per_s']:>14.0f} "
            f"{r['ratio']:>20.2f}"
        )
    lines.append(
        "rosbags alone: open, iterate and deserialize every message; lfd import adds field extraction, "
        "synchronisation, tf and splitting"
    )
    return "\n".join(lines)
