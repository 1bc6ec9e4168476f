"""Command line: ``python -m lfd`` (installed as ``lfd``).

Each subcommand parses its arguments here and calls one plain function of the stage module, imported only when
the subcommand runs, so ``lfd --help`` stays fast and a stage's heavy imports cost only the commands that use it.
Errors of the user's making (a bad map field, a corrupt file, an impossible start) print one line and exit 2.
"""
from __future__ import annotations

import argparse
import json
import sys


def _components(value: str) -> int | str:
    if value == "auto":
        return value
    try:
        k = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--components must be a whole number or 'auto', got {value!r}") from None
    if k < 1:
        raise argparse.ArgumentTypeError(f"--components must be at least 1, got {k}")
    return k


def _positive_int(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {value!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {n}")
    return n


def cmd_demos(args) -> int:
    from lfd.demonstrate import demos_command
    summary = demos_command(args.task, args.n, args.seed, args.out, odometry_noise=args.odometry_noise)
    print(json.dumps(summary, indent=2))
    return 0


def cmd_fit(args) -> int:
    from lfd.models.selection import fit_command
    summary = fit_command(args.demos, args.components, args.out, k_range=range(args.k_min, args.k_max + 1),
                          method=args.method, n_samples=args.samples, seed=args.seed)
    print(json.dumps(summary, indent=2))
    return 0


def cmd_rollout(args) -> int:
    from lfd.rollout import rollout_command
    summary = rollout_command(args.task, args.model, args.starts, args.seed, policy=args.policy,
                              conditions=args.conditions, regions=args.regions, traces_out=args.traces)
    print(json.dumps(summary, indent=2))
    return 0


def cmd_sweep(args) -> int:
    from lfd.sweep import run_sweep
    failed = run_sweep(args.sweep, jobs=args.jobs, scheduler=args.scheduler, results_root=args.results)
    return min(failed, 125)


def cmd_report(args) -> int:
    from lfd.sweep import write_report
    paths = write_report(args.sweep_dir)
    for path in paths:
        print(path)
    return 0


def cmd_view(args) -> int:
    from lfd.record import view
    return view(args.run_dir, dry_run=args.print_only) or 0


def cmd_import(args) -> int:
    from lfd.data.commands import import_command
    summary = import_command(args.inputs, args.out, **{k: v for k, v in vars(args).items()
                                                         if k not in ("inputs", "out", "func", "command")})
    print(json.dumps(summary, indent=2))
    return 0


def cmd_export(args) -> int:
    from lfd.data.commands import export_command
    summary = export_command(args.source, args.out, format=args.format, map=args.map, odom_rate=args.odom_rate,
                             jitter=args.jitter, latency=args.latency, drop=args.drop,
                             odom_offset=args.odom_offset, seed=args.seed)
    print(json.dumps(summary, indent=2))
    return 0


def cmd_bench(args) -> int:
    import importlib
    module = importlib.import_module(f"lfd.benchmarks.{_BENCH_MODULES.get(args.what, args.what)}")
    rows = module.run(quick=args.quick)
    print(module.format_table(rows))
    return 0


_BENCH_MODULES = {"import": "bag_import"}  # "import" is a keyword, not a module name


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lfd", description="Learning obstacle avoidance from demonstration "
                                     "with Gaussian mixture models (Zhang et al. 2016).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("demos", help="record demonstrations in the simulator",
                       description="Record obstacle-avoiding demonstrations with the costmap planner and local "
                                   "controller in pybullet; writes demos.npz and demos.png to --out.")
    p.add_argument("--task", required=True, help="map name in params/ (task1, task2, ...) or a map YAML file")
    p.add_argument("--n", type=_positive_int, default=10, help="number of demonstrations (default 10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts and idle times (default 0)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--odometry-noise", type=float, default=None,
                   help="std of odometry noise on v [m/s] and omega [rad/s] (default: the map's)")
    p.set_defaults(func=cmd_demos)

    p = sub.add_parser("fit", help="fit a GMM to recorded demonstrations",
                       description="Preprocess demonstrations, fit a GMM by EM (K fixed or chosen by held-out "
                                   "demonstrations) and save it as a model .npz.")
    p.add_argument("--demos", required=True, help="demos.npz written by 'lfd demos'")
    p.add_argument("--components", type=_components, default="auto", help="K, or 'auto' (default)")
    p.add_argument("--out", required=True, help="model .npz to write")
    p.add_argument("--method", choices=("cv", "bic"), default="cv", help="model selection for 'auto' (default cv)")
    p.add_argument("--k-min", type=_positive_int, default=2, help="smallest K tried by 'auto' (default 2)")
    p.add_argument("--k-max", type=_positive_int, default=14, help="largest K tried by 'auto' (default 14)")
    p.add_argument("--samples", type=_positive_int, default=200, help="samples per demo after resampling")
    p.add_argument("--seed", type=int, default=0, help="seed of EM initialisation and CV folds (default 0)")
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser("rollout", help="run a learned policy in closed loop from new starts",
                       description="Run the time- and/or state-driven policy in pybullet from random starts "
                                   "in the demo region and a wider one; prints a JSON summary.")
    p.add_argument("--task", required=True, help="map name or file")
    p.add_argument("--model", required=True, help="model .npz written by 'lfd fit'")
    p.add_argument("--starts", type=_positive_int, default=50, help="starts per region (default 50)")
    p.add_argument("--seed", type=int, default=0, help="seed of the starts and sensor noise (default 0)")
    p.add_argument("--policy", choices=("time", "state", "both"), default="time", help="default time")
    p.add_argument("--conditions", nargs="+", default=["static"],
                   choices=("static", "moving", "noise", "moving+noise"),
                   help="environment conditions to run (default static)")
    p.add_argument("--regions", nargs="+", default=["demo", "wide"], choices=("demo", "wide"),
                   help="start regions (default both)")
    p.add_argument("--traces", default=None, help="write every trace to this .npz")
    p.set_defaults(func=cmd_rollout)

    p = sub.add_parser("sweep", help="execute the notebooks over a parameter grid with papermill",
                       description="Run every (task, seed, K) of a sweep file; skips complete runs; the exit "
                                   "code is the number of failed runs.")
    p.add_argument("sweep", help="sweep file, e.g. params/paper.yaml")
    p.add_argument("--jobs", type=_positive_int, default=2, help="parallel runs (default 2)")
    p.add_argument("--scheduler", default=None, help="address of a Dask scheduler to run on instead")
    p.add_argument("--results", default=None, help="results folder (default results/)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("report", help="aggregate a sweep into summary.csv, summary.md and plots",
                       description="Mean and std over seeds per task and K of every metric of a sweep.")
    p.add_argument("sweep_dir", help="results/<sweep>")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("view", help="open a run's rerun recordings in the viewer",
                       description="Open every .rrd file of a run folder in the rerun viewer (they share one "
                                   "recording id, so they show as one recording).")
    p.add_argument("run_dir", help="results/<sweep>/<run>")
    p.add_argument("--print-only", action="store_true", help="print the viewer command instead of running it")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("import", help="import ROS bags, CSV files, LASA shapes or a map_server map",
                       description="ROS 1 .bag / ROS 2 .db3 .mcap (or bag folders), .csv files or lasa:SHAPE "
                                   "(lasa:all) -> demonstrations .npz; one map_server .yaml (+ PGM) -> an lfd "
                                   "map .yaml. Prints a JSON summary.")
    p.add_argument("inputs", nargs="+", help="files or globs (quote them), lasa:NAME, or one map_server .yaml")
    p.add_argument("--out", required=True, help="demonstrations .npz, or the lfd map .yaml for a map_server map")
    p.add_argument("--odom-topic", default=None, help="nav_msgs/Odometry topic (default /odom)")
    p.add_argument("--cmd-vel-topic", default=None, help="Twist or TwistStamped topic (default /cmd_vel)")
    p.add_argument("--scan-topic", default=None, help="sensor_msgs/LaserScan topic (default /scan)")
    p.add_argument("--depth-topic", default=None, help="sensor_msgs/Image depth topic (32FC1 or 16UC1) instead "
                                                       "of the scan")
    p.add_argument("--goal-topic", dest="goal_topics", action="append", default=None,
                   help="PoseStamped goal topic (repeatable; default /move_base_simple/goal and /goal_pose)")
    p.add_argument("--goal", type=float, nargs=2, metavar=("X", "Y"), default=None,
                   help="goal [m]: for bags overrides goal messages; for a map_server map, in its frame")
    p.add_argument("--map", default=None, help="lfd map (name or file) of the bags: its goal and name")
    p.add_argument("--ros-map", default=None, help="map_server YAML the bags' map frame belongs to: positions are "
                                                   "shifted into the lfd map made from it")
    p.add_argument("--split", choices=("goal", "idle", "none"), default=None,
                   help="demos per bag: one per goal message (default), cut at idle periods, or one")
    p.add_argument("--idle-split", type=float, default=None, help="shortest idle period [s] --split idle cuts at")
    p.add_argument("--max-gap", type=float, default=None, help="longest message gap [s] inside a demo (0.5)")
    p.add_argument("--sector", type=float, nargs=2, metavar=("MIN", "MAX"), default=None,
                   help="scan front sector [rad, robot frame] (default +-0.497, the simulator's 57 degrees)")
    p.add_argument("--time-column", default=None, help="CSV time column (default t; header 't [s]')")
    p.add_argument("--demo-column", default=None, help="CSV column naming each row's demonstration")
    p.add_argument("--frame", default=None, help="CSV: frame of the spatial channels")
    p.add_argument("--start-region", type=float, nargs=4, metavar=("XMIN", "XMAX", "YMIN", "YMAX"), default=None,
                   help="map_server map: start region [m] in its frame")
    p.add_argument("--side", default=None, help="map_server map: side YAML with goal, start_region, robot, ...")
    p.add_argument("--name", default=None, help="map_server map: name of the lfd map (default the file's)")
    p.set_defaults(func=cmd_import)

    p = sub.add_parser("export", help="write demonstrations or rollouts as a ROS 1 .bag or ROS 2 bag",
                       description="Demonstrations (.npz from lfd demos or lfd import) or rollout traces "
                                   "(lfd rollout --traces) as /odom, /scan, /cmd_vel, /tf, /tf_static and a goal "
                                   "per demo, for Foxglove, rviz or lfd import.")
    p.add_argument("source", help="demos.npz or traces.npz")
    p.add_argument("--out", required=True, help="NAME.bag (ROS 1) or a folder for a ROS 2 bag")
    p.add_argument("--format", choices=("bag", "mcap", "db3"), default=None,
                   help="default: bag for .bag, else mcap")
    p.add_argument("--map", default=None, help="map whose sensor and walls shape the scans (default the demos')")
    p.add_argument("--odom-rate", type=float, default=30.0, help="odometry rate [Hz] (default 30)")
    p.add_argument("--jitter", type=float, default=0.0, help="stamp jitter +-[s] (default 0)")
    p.add_argument("--latency", type=float, default=0.0, help="bag-time latency 0..[s] (default 0)")
    p.add_argument("--drop", type=float, default=0.0, help="fraction of messages dropped (default 0)")
    p.add_argument("--odom-offset", type=float, nargs=3, metavar=("X", "Y", "YAW"), default=(0.0, 0.0, 0.0),
                   help="map -> odom transform [m, m, rad] (default 0 0 0)")
    p.add_argument("--seed", type=int, default=0, help="seed of jitter and drops (default 0)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("bench", help="benchmarks against peers, measured in one run",
                       description="sim: demo recording wall time and real-time factor; learn: GMR and EM "
                                   "against gmr and scikit-learn; control: one policy step against the period; "
                                   "import: bag import messages/s against reading the bag with rosbags alone.")
    p.add_argument("what", choices=("sim", "learn", "control", "import"))
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from lfd.io import LfdFileError
    from lfd.maps import MapError
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print(f"lfd {args.command}: interrupted", file=sys.stderr)
        return 130
    except (MapError, LfdFileError, ValueError, FileNotFoundError) as exc:
        # One line for the user's mistakes; genuine bugs (other exceptions) keep their traceback.
        print(f"lfd {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
