"""The sweep commands, ``lfd sweep`` and ``lfd report``: their arguments and handlers."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable

from lfd.cli.options import note, positive_int
from lfd.sweep import run_sweep, write_report
from lfd.sweep.compare import compare_sweeps
from lfd.sweep.publish import publish_results
from lfd.sweep.report import run_problems
from lfd.sweep.runner import SweepInterrupted, collect_garbage


def cmd_sweep(args) -> int:
    if args.gc:
        print(json.dumps(collect_garbage(args.sweep, results_root=args.results), indent=2))
        return 0
    try:
        failed = run_sweep(
            args.sweep,
            jobs=args.jobs,
            scheduler=args.scheduler,
            results_root=args.results,
            exit_after_interrupt=True,
            progress=sys.stderr.isatty(),  # a bar for a person at a terminal, not in a log
        )
    except SweepInterrupted as exc:
        return 128 + exc.signum  # 130 for SIGINT, 143 for SIGTERM, as a shell reports them
    return min(failed, 125)


def cmd_report(args) -> int:
    """The report's files on stdout; then one line on stderr per run that is not complete with finite metrics (failed,
    interrupted, not run, unreadable), and as many as the exit status (capped at 125), as ``lfd sweep`` counts its
    failed runs."""
    if args.compare:
        print(compare_sweeps(*args.compare, include_all=args.all))
        return 0
    if args.sweep_dir is None:
        raise ValueError("the following arguments are required: sweep_dir (or --compare A B)")
    if args.publish is not None and args.all:
        raise ValueError("--all does not go with --publish: a publication is of the sweep's current grid")
    if args.publish is not None:
        paths = publish_results(args.sweep_dir, args.publish, readme=args.readme, check_current=not args.older_runs)
    elif args.readme is not None or args.older_runs:
        raise ValueError(f"{'--readme' if args.readme is not None else '--older-runs'} goes with --publish DIR")
    else:
        paths = write_report(args.sweep_dir, include_all=args.all)
    for path in paths:
        print(path)
    problems = run_problems(args.sweep_dir, include_all=args.all)
    for line in problems:
        note("report", line)
    return min(len(problems), 125)


def add_parsers(add: Callable[..., argparse.ArgumentParser]) -> None:
    """Add ``sweep`` and ``report``: ``add(name, **kwargs)`` returns a new subparser."""

    p = add(
        "sweep",
        description="Run every (task, seed, K) of a sweep file; skips complete runs; the exit "
        "code is the number of failed runs.",
    )
    p.add_argument("sweep", help="sweep file, e.g. params/paper.yaml")
    p.add_argument("--jobs", type=positive_int, default=2, help="parallel runs (default 2)")
    p.add_argument("--scheduler", default=None, help="address of a Dask scheduler to run on instead")
    p.add_argument("--results", default=None, help="results folder (default results/)")
    p.add_argument(
        "--gc",
        action="store_true",
        help="run nothing: remove the _cache entries this sweep file's grid no longer uses (older code, parameters "
        "or versions) and what an interrupted sweep left, and print what was removed",
    )
    p.set_defaults(func=cmd_sweep)

    p = add(
        "report",
        description="Mean and std over seeds per task and K of a sweep's metrics (the runs of "
        "its current grid), or two sweeps side by side with --compare. Only a sweep folder (one with sweep.json); "
        "the exit code is the number of runs that are not complete with finite metrics, each named on stderr.",
    )
    p.add_argument("sweep_dir", nargs="?", default=None, help="results/<sweep>")
    p.add_argument("--all", action="store_true", help="include run folders that are not in the sweep's current grid")
    p.add_argument(
        "--compare",
        nargs=2,
        metavar=("A", "B"),
        default=None,
        help="print sweeps A and B side by side: mean ± std over seeds, B − A, and which differences "
        "exceed the seed spread (|Δ| > std A + std B)",
    )
    p.add_argument(
        "--publish",
        metavar="DIR",
        default=None,
        help="also write the report, every run's metrics and their provenance into DIR (replaced whole); only a "
        "finished sweep whose runs are all complete and current",
    )
    p.add_argument("--readme", metavar="FILE", default=None, help="with --publish: rewrite FILE's results block")
    p.add_argument(
        "--older-runs",
        action="store_true",
        help="with --publish: publish runs made with older code too, knowingly (the provenance says their commit and "
        "that they were not checked against the code of this one)",
    )
    p.set_defaults(func=cmd_report)
