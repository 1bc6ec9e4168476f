"""``lfd bench``: its arguments and handler."""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable

#: The benchmarks: ``lfd bench WHAT`` runs ``lfd.bench.<module>.run(quick)``.
BENCHMARKS = {
    "sim": "sim",
    "learn": "learn",
    "control": "control",
    "import": "bag_import",  # "import" is a keyword, not a module name
    "stable": "stable",
    "incremental": "incremental",
    "rollout": "rollout",
    "selection": "selection",
    "tpgmm": "tpgmm",
    "perception": "perception",
    "ros": "ros",
}


def cmd_bench(args) -> int:
    # Like the command groups (lfd.cli.main.build_parser), a benchmark's module is named as a string and imported
    # when it runs: the benchmarks between them import every layer, which `lfd bench --help` does not need.
    module = importlib.import_module(f"lfd.bench.{BENCHMARKS[args.what]}")
    rows = module.run(quick=args.quick)
    print(module.format_table(rows))
    return 0


def add_parsers(add: Callable[..., argparse.ArgumentParser]) -> None:
    """Add ``bench``: ``add(name, **kwargs)`` returns a new subparser."""

    p = add(
        "bench",
        description="sim: demo recording wall time and real-time factor; learn: GMR and EM "
        "against gmr and scikit-learn; control: one policy step against the period; "
        "import: bag import messages/s against reading the bag with rosbags alone; stable: SEDS and "
        "CLF-DM fit time and rollout steps/s against gmr and the DMP on LASA shapes; "
        "incremental: one model update against a batch refit; "
        "rollout: batched closed-loop rollouts per second against a copy of the engine before; "
        "selection: choosing K against the from-scratch reference; tpgmm: a TP-GMM's "
        "product for a new layout and a policy step on it against plain GMR; perception: the particle filter, "
        "the tracker and the guard per command period for 1 and 50 robots, and rollouts per second with and "
        "without them; ros: per command period the scan-to-cmd_vel latency of the drive node against the "
        "in-process policy step, and lockstep rollouts per second through ROS against lfd rollout's.",
    )
    p.add_argument("what", choices=tuple(BENCHMARKS))
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.set_defaults(func=cmd_bench)
