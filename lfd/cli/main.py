"""Command line: ``python -m lfd`` (installed as ``lfd``).

Each subcommand parses its arguments here and calls one function of :mod:`lfd.pipeline.stages` (or of the sweep, the
recorder, the benchmarks), imported only when the subcommand runs, so ``lfd --help`` stays fast. Options take
their defaults and allowed values from the pipeline's parameter declarations, and are checked before anything
runs.

Errors of the user's making (a bad option, map field or file, a folder that cannot be written, a full disk) print
one line, ``lfd <command>: error: <what and what to do>``, and exit 2; anything else prints one line too and
exits 1. ``--debug`` (or ``LFD_DEBUG=1``) shows the traceback as well.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import traceback

from lfd.cli.data import export_command, import_command
from lfd.cli.layouts import family_demos_command, fit_layouts_command, rollout_layouts_command
from lfd.cli.pipeline import demos_command, fit_command, rollout_command, update_command
from lfd.evaluation.rollout import CONDITIONS, REGIONS
from lfd.io import describe_os_error, results_root
from lfd.params import ParameterError
from lfd.pipeline.parameters import DEFAULTS, PARAMS, POLICIES, check_parameters
from lfd.sweep import run_sweep, write_report
from lfd.sweep.compare import compare_sweeps
from lfd.sweep.publish import publish_results
from lfd.sweep.runner import SweepInterrupted
from lfd.viz.viewer import view


class UsageError(Exception):
    """A command line argparse refused; the message is the whole line to print."""


class _Parser(argparse.ArgumentParser):
    # argparse prints the usage and then the error, two lines or more; one line is what a user and a script need
    # (``--help`` still shows the usage).
    def error(self, message):
        raise UsageError(f"{self.prog}: error: {message}")


def _value(name: str):
    """An argparse type for pipeline parameter ``name``: parse, then check against its declaration."""

    param = PARAMS[name]

    def parse(text: str):
        specials = {str(v): v for v in param.special}
        if text in specials:
            value = specials[text]
        elif param.nullable and text.lower() in ("none", "null"):
            value = None
        elif param.kind is int:
            try:
                value = int(text)
            except ValueError:
                raise argparse.ArgumentTypeError(
                    f"{text!r} is not a whole number (allowed: {param.allowed()})"
                ) from None
        elif param.kind is float:
            try:
                value = float(text)
            except ValueError:
                raise argparse.ArgumentTypeError(f"{text!r} is not a number (allowed: {param.allowed()})") from None
        else:
            value = text
        problem = param.problem(value)
        if problem is not None:
            raise argparse.ArgumentTypeError(f"{value!r} {problem} (allowed: {param.allowed()})")
        return value

    parse.__name__ = name
    return parse


def _help(name: str, text: str | None = None) -> str:

    param = PARAMS[name]
    return f"{text or param.doc} (default {param.default!r}; allowed: {param.allowed()})".replace("%", "%%")


def _n_demos(value: str) -> int:
    """``--n``: the pipeline's declaration, except that 1 passes here (a family's layouts may have one demo each;
    cmd_demos checks the declaration for a single map, where model selection holds demos out)."""
    return 1 if value.strip() == "1" else _value("n_demos")(value)


def _positive_int(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {value!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {n}")
    return n


#: The options of demos, fit and rollout that are pipeline parameters, as the messages name them.
OPTION_LABELS = {
    "n_demos": "--n",
    "n_heldout": "--heldout",
    "seed": "--seed",
    "odometry_noise": "--odometry-noise",
    "task": "--task",
    "n_components": "--components",
    "method": "--method",
    "k_min": "--k-min",
    "k_max": "--k-max",
    "n_folds": "--folds",
    "n_samples": "--samples",
    "filter": "--filter",
    "variables": "--variables",
    "n_starts": "--starts",
    "policy": "--policy",
    "update_method": "--method",
    "forgetting": "--forgetting",
    "novelty": "--novelty",
    "merge": "--merge",
    "forget": "--forget",
}


def _check_options(**values) -> None:
    """Relations between options (``--k-min`` <= ``--k-max``, ...), named as options."""

    check_parameters(values, "", labels=OPTION_LABELS)


def cmd_demos(args) -> int:

    if args.layouts is not None:
        _check_options(seed=args.seed, odometry_noise=args.odometry_noise)
        summary = family_demos_command(
            args.task, args.layouts, args.n, args.seed, args.out, odometry_noise=args.odometry_noise
        )
        print(json.dumps(summary, indent=2))
        return 0
    _check_options(
        task=args.task, n_demos=args.n, n_heldout=args.heldout, seed=args.seed, odometry_noise=args.odometry_noise
    )
    summary = demos_command(
        args.task, args.out, n_demos=args.n, seed=args.seed, n_heldout=args.heldout, odometry_noise=args.odometry_noise
    )
    print(json.dumps(summary, indent=2))
    return 0


def cmd_fit(args) -> int:

    if args.layouts:
        _check_options(
            n_components=args.components, k_min=args.k_min, k_max=args.k_max, n_samples=args.samples, seed=args.seed
        )
        frames = "auto" if args.frames == ["auto"] else args.frames
        summary = fit_layouts_command(
            args.demos,
            args.out,
            n_components=args.components,
            frames=frames,
            k_values=range(args.k_min, args.k_max + 1),
            n_folds=args.folds,
            n_samples=args.samples,
            seed=args.seed,
        )
        print(json.dumps(summary, indent=2))
        return 0
    _check_options(
        n_components=args.components,
        method=args.method,
        k_min=args.k_min,
        k_max=args.k_max,
        n_folds=args.folds,
        n_samples=args.samples,
        filter=args.filter,
        seed=args.seed,
        variables=args.variables,
    )
    summary = fit_command(
        args.demos,
        args.out,
        n_components=args.components,
        method=args.method,
        k_min=args.k_min,
        k_max=args.k_max,
        n_folds=args.folds,
        n_samples=args.samples,
        filter=args.filter,
        seed=args.seed,
        variables=args.variables,
    )
    print(json.dumps(summary, indent=2))
    return 0


def cmd_rollout(args) -> int:

    if args.layouts is not None:
        _check_options(n_starts=args.starts, seed=args.seed)
        summary = rollout_layouts_command(
            args.task,
            args.model,
            n_layouts=args.layouts,
            n_starts=args.starts,
            seed=args.seed,
            policy=args.layout_policy,
            conditions=args.conditions,
            methods=args.methods,
            baseline_path=args.baseline,
            out_path=args.out,
        )
        print(json.dumps(summary, indent=2))
        return 0
    _check_options(task=args.task, n_starts=args.starts, seed=args.seed)
    if args.obstacles != "sensed" and args.policy != "stable":
        raise ParameterError(f"--obstacles {args.obstacles} is an option of --policy stable only")
    options = {"obstacles": args.obstacles} if args.policy == "stable" else None
    summary = rollout_command(
        args.task,
        args.model,
        n_starts=args.starts,
        seed=args.seed,
        policy=args.policy,
        conditions=args.conditions,
        regions=args.regions,
        traces_out=args.traces,
        allow_other_map=args.allow_other_map,
        policy_options=options,
    )
    print(json.dumps(summary, indent=2))
    return 0


def cmd_update(args) -> int:

    _check_options(
        update_method=args.method,
        forgetting=args.forgetting,
        novelty=args.novelty,
        merge=args.merge,
        seed=args.seed,
        forget=args.forget,
    )
    summary = update_command(
        args.model,
        args.demos,
        args.out,
        update_method=args.method,
        forgetting=args.forgetting,
        novelty=args.novelty,
        merge=args.merge,
        seed=args.seed,
        forget=args.forget,
    )
    print(json.dumps(summary, indent=2))
    return 0


def cmd_sweep(args) -> int:
    try:
        failed = run_sweep(
            args.sweep, jobs=args.jobs, scheduler=args.scheduler, results_root=args.results, exit_after_interrupt=True
        )
    except SweepInterrupted as exc:
        return 128 + exc.signum  # 130 for SIGINT, 143 for SIGTERM, as a shell reports them
    return min(failed, 125)


def cmd_report(args) -> int:
    if args.compare:
        print(compare_sweeps(*args.compare, include_all=args.all))
        return 0
    if args.sweep_dir is None:
        raise ValueError("the following arguments are required: sweep_dir (or --compare A B)")
    if args.publish is not None and args.all:
        raise ValueError("--all does not go with --publish: a publication is of the sweep's current grid")
    if args.publish is not None:
        paths = publish_results(args.sweep_dir, args.publish, readme=args.readme)
    elif args.readme is not None:
        raise ValueError("--readme goes with --publish DIR")
    else:
        paths = write_report(args.sweep_dir, include_all=args.all)
    for path in paths:
        print(path)
    return 0


def cmd_view(args) -> int:
    return view(args.run_dir, web=args.web, dry_run=args.print_only) or 0


def cmd_import(args) -> int:
    summary = import_command(
        args.inputs, args.out, **{k: v for k, v in vars(args).items() if k not in ("inputs", "out", "func", "command")}
    )
    print(json.dumps(summary, indent=2))
    return 0


def cmd_export(args) -> int:
    summary = export_command(
        args.source,
        args.out,
        format=args.format,
        map=args.map,
        odom_rate=args.odom_rate,
        jitter=args.jitter,
        latency=args.latency,
        drop=args.drop,
        odom_offset=args.odom_offset,
        seed=args.seed,
    )
    print(json.dumps(summary, indent=2))
    return 0


def cmd_bench(args) -> int:
    module = importlib.import_module(f"lfd.bench.{_BENCH_MODULES.get(args.what, args.what)}")
    rows = module.run(quick=args.quick)
    print(module.format_table(rows))
    return 0


_BENCH_MODULES = {"import": "bag_import"}  # "import" is a keyword, not a module name


def build_parser() -> argparse.ArgumentParser:

    debug = _Parser(add_help=False)
    debug.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="show the traceback of an error too (or set LFD_DEBUG=1)",
    )
    parser = _Parser(
        prog="lfd",
        parents=[debug],
        description="Learning obstacle avoidance from demonstration with Gaussian mixture models (Zhang et al. 2016).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "demos",
        parents=[debug],
        help="record demonstrations in the simulator",
        description="Record obstacle-avoiding demonstrations with the costmap planner and local "
        "controller in pybullet; writes demos.npz, heldout.npz and demos.png to --out.",
    )
    p.add_argument("--task", required=True, help="map name in params/ (task1, task2, ...) or a map YAML file")
    p.add_argument(
        "--n",
        type=_n_demos,
        default=DEFAULTS["n_demos"],
        help=_help("n_demos") + "; with --layouts: per layout, at least 1",
    )
    p.add_argument("--heldout", type=_value("n_heldout"), default=DEFAULTS["n_heldout"], help=_help("n_heldout"))
    p.add_argument("--seed", type=_value("seed"), default=DEFAULTS["seed"], help=_help("seed"))
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--odometry-noise",
        type=_value("odometry_noise"),
        default=DEFAULTS["odometry_noise"],
        help=_help("odometry_noise"),
    )
    p.add_argument(
        "--layouts",
        type=_positive_int,
        default=None,
        help="--task is a map family: draw this many layouts (with --seed) and record --n demos in each",
    )
    p.set_defaults(func=cmd_demos)

    p = sub.add_parser(
        "fit",
        parents=[debug],
        help="fit a GMM to recorded demonstrations",
        description="Preprocess demonstrations, fit a GMM by EM (K fixed or chosen by held-out "
        "demonstrations) and save it as a model .npz.",
    )
    p.add_argument("--demos", required=True, help="demos.npz written by 'lfd demos' or 'lfd import'")
    p.add_argument(
        "--components", type=_value("n_components"), default=DEFAULTS["n_components"], help=_help("n_components")
    )
    p.add_argument("--out", required=True, help="model .npz to write")
    p.add_argument("--method", choices=PARAMS["method"].choices, default=DEFAULTS["method"], help=_help("method"))
    p.add_argument("--k-min", type=_value("k_min"), default=DEFAULTS["k_min"], help=_help("k_min"))
    p.add_argument("--k-max", type=_value("k_max"), default=DEFAULTS["k_max"], help=_help("k_max"))
    p.add_argument("--folds", type=_value("n_folds"), default=DEFAULTS["n_folds"], help=_help("n_folds"))
    p.add_argument("--samples", type=_value("n_samples"), default=DEFAULTS["n_samples"], help=_help("n_samples"))
    p.add_argument("--filter", choices=PARAMS["filter"].choices, default=DEFAULTS["filter"], help=_help("filter"))
    p.add_argument(
        "--variables",
        nargs="+",
        choices=PARAMS["variables"].choices,
        default=DEFAULTS["variables"],
        help=_help("variables"),
    )
    p.add_argument("--seed", type=_value("seed"), default=DEFAULTS["seed"], help=_help("seed"))
    p.add_argument(
        "--layouts",
        action="store_true",
        help="the demos were recorded across a family's layouts: fit the task-parameterised GMM and the "
        "world-frame GMM beside it (<out stem>.world.npz)",
    )
    p.add_argument(
        "--frames",
        nargs="+",
        default=["auto"],
        help="with --layouts: frame names (world, goal, start, box0, box0_lo, ...) or 'auto' (default: "
        "chosen on held-out layouts)",
    )
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser(
        "update",
        parents=[debug],
        help="add demonstrations to a model without the old ones",
        description="Preprocess new demonstrations onto the model's time base and update the model "
        "from the sufficient statistics it keeps (incremental EM, or Calinon & "
        "Billard's direct or generative update); writes the updated model.",
    )
    p.add_argument("--model", required=True, help="model .npz written by 'lfd fit' or 'lfd update'")
    p.add_argument("--demos", required=True, help="new demonstrations: demos.npz ('lfd demos') or an 'lfd import' file")
    p.add_argument("--out", required=True, help="updated model .npz to write")
    p.add_argument(
        "--method",
        choices=PARAMS["update_method"].choices,
        default=DEFAULTS["update_method"],
        help=_help("update_method"),
    )
    p.add_argument("--forgetting", type=_value("forgetting"), default=DEFAULTS["forgetting"], help=_help("forgetting"))
    p.add_argument("--forget", choices=PARAMS["forget"].choices, default=DEFAULTS["forget"], help=_help("forget"))
    p.add_argument("--novelty", choices=PARAMS["novelty"].choices, default=DEFAULTS["novelty"], help=_help("novelty"))
    p.add_argument("--merge", choices=PARAMS["merge"].choices, default=DEFAULTS["merge"], help=_help("merge"))
    p.add_argument("--seed", type=_value("seed"), default=DEFAULTS["seed"], help=_help("seed"))
    p.set_defaults(func=cmd_update)

    p = sub.add_parser(
        "rollout",
        parents=[debug],
        help="run a learned policy in closed loop from new starts",
        description="Run the time-driven, state-driven or stable policy in pybullet from random "
        "starts in the demo region and a wider one; prints a JSON summary.",
    )
    p.add_argument("--task", required=True, help="map name or file")
    p.add_argument("--model", required=True, help="model .npz written by 'lfd fit'")
    p.add_argument(
        "--starts",
        type=_value("n_starts"),
        default=DEFAULTS["n_starts"],
        help=_help("n_starts", "starts per start region"),
    )
    p.add_argument("--seed", type=_value("seed"), default=DEFAULTS["seed"], help=_help("seed"))
    p.add_argument(
        "--policy",
        choices=(*POLICIES, "both"),
        default=DEFAULTS["policy"],
        help=_help("policy") + " (not with --layouts: see --layout-policy)",
    )
    p.add_argument(
        "--conditions",
        nargs="+",
        default=["static"],
        choices=CONDITIONS,
        help="environment conditions to run (default static)",
    )
    p.add_argument("--regions", nargs="+", default=list(REGIONS), choices=REGIONS, help="start regions (default both)")
    p.add_argument("--traces", default=None, help="write every trace to this .npz")
    p.add_argument(
        "--obstacles",
        choices=("sensed", "map"),
        default="sensed",
        help="the stable policy's static obstacles: sensed by the depth scan (default) or the map's "
        "boxes (for studies); with the moving box it always knows that box from the map",
    )
    p.add_argument(
        "--allow-other-map",
        action="store_true",
        help="run a model fitted on another map's demonstrations (refused otherwise)",
    )
    p.add_argument(
        "--layouts",
        type=_positive_int,
        default=None,
        help="--task is a map family and --model a TP-GMM ('lfd fit --layouts'): draw this many layouts "
        "with --seed (not the training one) and run --starts starts in each, with the baselines",
    )
    p.add_argument(
        "--layout-policy",
        choices=("state", "time"),
        default="state",
        help="with --layouts: the policy every method's mixture runs (default state: GMR of velocity on position)",
    )
    p.add_argument(
        "--methods",
        nargs="+",
        default=["tp", "world", "relearn", "demonstrator"],
        choices=("tp", "world", "relearn", "demonstrator"),
        help="with --layouts: the TP-GMM, the world-frame GMM, the GMM retrained on each layout's own "
        "demos, the demonstrator (default all)",
    )
    p.add_argument(
        "--baseline",
        default=None,
        help="with --layouts: the world-frame model (default the one 'lfd fit --layouts' wrote)",
    )
    p.add_argument("--out", default=None, help="with --layouts: write every layout's rows and runs to this JSON")
    p.set_defaults(func=cmd_rollout)

    p = sub.add_parser(
        "sweep",
        parents=[debug],
        help="execute the notebooks over a parameter grid with papermill",
        description="Run every (task, seed, K) of a sweep file; skips complete runs; the exit "
        "code is the number of failed runs.",
    )
    p.add_argument("sweep", help="sweep file, e.g. params/paper.yaml")
    p.add_argument("--jobs", type=_positive_int, default=2, help="parallel runs (default 2)")
    p.add_argument("--scheduler", default=None, help="address of a Dask scheduler to run on instead")
    p.add_argument("--results", default=None, help="results folder (default results/)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        "report",
        parents=[debug],
        help="aggregate a sweep into summary.csv, summary.md and plots",
        description="Mean and std over seeds per task and K of a sweep's metrics (the runs of "
        "its current grid), or two sweeps side by side with --compare.",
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
    p.set_defaults(func=cmd_report)

    p = sub.add_parser(
        "view",
        parents=[debug],
        help="open a run's rerun recordings in the viewer",
        description="Open every .rrd file of a run folder in a rerun viewer of its own, on "
        "127.0.0.1 (they share one recording id, so they show as one recording).",
    )
    p.add_argument("run_dir", help="results/<sweep>/<run>")
    p.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 and print its address")
    p.add_argument("--print-only", action="store_true", help="print the viewer command instead of running it")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser(
        "import",
        parents=[debug],
        help="import ROS bags, CSV files, LASA shapes or a map_server map",
        description="ROS 1 .bag / ROS 2 .db3 .mcap (or bag folders), .csv files or lasa:SHAPE "
        "(lasa:all) -> demonstrations .npz; one map_server .yaml (+ PGM) -> an lfd "
        "map .yaml. Prints a JSON summary.",
    )
    p.add_argument("inputs", nargs="+", help="files or globs (quote them), lasa:NAME, or one map_server .yaml")
    p.add_argument("--out", required=True, help="demonstrations .npz, or the lfd map .yaml for a map_server map")
    p.add_argument("--odom-topic", default=None, help="nav_msgs/Odometry topic (default /odom)")
    p.add_argument("--cmd-vel-topic", default=None, help="Twist or TwistStamped topic (default /cmd_vel)")
    p.add_argument("--scan-topic", default=None, help="sensor_msgs/LaserScan topic (default /scan)")
    p.add_argument(
        "--depth-topic", default=None, help="sensor_msgs/Image depth topic (32FC1 or 16UC1) instead of the scan"
    )
    p.add_argument(
        "--goal-topic",
        dest="goal_topics",
        action="append",
        default=None,
        help="PoseStamped goal topic (repeatable; default /move_base_simple/goal and /goal_pose)",
    )
    p.add_argument(
        "--goal",
        type=float,
        nargs=2,
        metavar=("X", "Y"),
        default=None,
        help="goal [m]: for bags overrides goal messages; for a map_server map, in its frame",
    )
    p.add_argument("--map", default=None, help="lfd map (name or file) of the bags: its goal and name")
    p.add_argument(
        "--ros-map",
        default=None,
        help="map_server YAML the bags' map frame belongs to: positions are shifted into the lfd map made from it",
    )
    p.add_argument(
        "--split",
        choices=("goal", "idle", "none"),
        default=None,
        help="demos per bag: one per goal message (default), cut at idle periods, or one",
    )
    p.add_argument("--idle-split", type=float, default=None, help="shortest idle period [s] --split idle cuts at")
    p.add_argument("--max-gap", type=float, default=None, help="longest message gap [s] inside a demo (0.5)")
    p.add_argument(
        "--sector",
        type=float,
        nargs=2,
        metavar=("MIN", "MAX"),
        default=None,
        help="scan front sector [rad, robot frame] (default +-0.497, the simulator's 57 degrees)",
    )
    p.add_argument("--time-column", default=None, help="CSV time column (default t; header 't [s]')")
    p.add_argument("--demo-column", default=None, help="CSV column naming each row's demonstration")
    p.add_argument("--frame", default=None, help="CSV: frame of the spatial channels")
    p.add_argument(
        "--start-region",
        type=float,
        nargs=4,
        metavar=("XMIN", "XMAX", "YMIN", "YMAX"),
        default=None,
        help="map_server map: start region [m] in its frame",
    )
    p.add_argument("--side", default=None, help="map_server map: side YAML with goal, start_region, robot, ...")
    p.add_argument("--name", default=None, help="map_server map: name of the lfd map (default the file's)")
    p.set_defaults(func=cmd_import)

    p = sub.add_parser(
        "export",
        parents=[debug],
        help="write demonstrations or rollouts as a ROS 1 .bag or ROS 2 bag",
        description="Demonstrations (.npz from lfd demos or lfd import) or rollout traces "
        "(lfd rollout --traces) as /odom, /scan, /cmd_vel, /tf, /tf_static and a goal "
        "per demo, for Foxglove, rviz or lfd import.",
    )
    p.add_argument("source", help="demos.npz or traces.npz")
    p.add_argument("--out", required=True, help="NAME.bag (ROS 1) or a folder for a ROS 2 bag")
    p.add_argument("--format", choices=("bag", "mcap", "db3"), default=None, help="default: bag for .bag, else mcap")
    p.add_argument("--map", default=None, help="map whose sensor and walls shape the scans (default the demos')")
    p.add_argument("--odom-rate", type=float, default=30.0, help="odometry rate [Hz] (default 30)")
    p.add_argument("--jitter", type=float, default=0.0, help="stamp jitter +-[s] (default 0)")
    p.add_argument("--latency", type=float, default=0.0, help="bag-time latency 0..[s] (default 0)")
    p.add_argument("--drop", type=float, default=0.0, help="fraction of messages dropped (default 0)")
    p.add_argument(
        "--odom-offset",
        type=float,
        nargs=3,
        metavar=("X", "Y", "YAW"),
        default=(0.0, 0.0, 0.0),
        help="map -> odom transform [m, m, rad] (default 0 0 0)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of jitter and drops (default 0)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser(
        "bench",
        parents=[debug],
        help="benchmarks against peers, measured in one run",
        description="sim: demo recording wall time and real-time factor; learn: GMR and EM "
        "against gmr and scikit-learn; control: one policy step against the period; "
        "import: bag import messages/s against reading the bag with rosbags alone; stable: SEDS and "
        "CLF-DM fit time and rollout steps/s against gmr and the DMP on LASA shapes; "
        "incremental: one model update against a batch refit; "
        "rollout: closed-loop rollouts per second, batched against one at a time; "
        "selection: choosing K against the from-scratch reference; tpgmm: a TP-GMM's "
        "product for a new layout and a policy step on it against plain GMR.",
    )
    p.add_argument(
        "what", choices=("sim", "learn", "control", "import", "stable", "incremental", "rollout", "selection", "tpgmm")
    )
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.set_defaults(func=cmd_bench)
    return parser


def _one_line(text: str) -> str:
    lines = [line.strip() for line in str(text).splitlines() if line.strip()]
    return lines[0] if lines else ""


def explain(exc: BaseException) -> tuple[str, int]:
    """The one line a user sees for ``exc`` and the exit code: 2 for their mistakes, 1 for anything else."""

    if isinstance(exc, OSError):
        return describe_os_error(exc), 2
    if isinstance(exc, ValueError):  # every lfd error class: maps, files, parameters, sweeps, demos, ...
        return _one_line(exc) or type(exc).__name__, 2
    if isinstance(exc, MemoryError):
        return "out of memory: ask for fewer demos, samples, starts or components", 2
    return f"internal error {type(exc).__name__}: {_one_line(exc)} (run with --debug for the traceback)", 1


def main(argv: list[str] | None = None) -> int:

    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("LFD_DEBUG", "") not in ("", "0")
    try:
        args, extra = build_parser().parse_known_args(argv)
        if extra:
            # argparse reports these from the top-level parser ("lfd: error:"); they belong to the subcommand.
            raise UsageError(f"lfd {args.command}: error: unrecognized arguments: {' '.join(extra)}")
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    prog = f"lfd {args.command}"
    try:
        results_root()  # LFD_RESULTS="" is an error, whatever the command
        return args.func(args)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        message, code = explain(exc)
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {message}", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
