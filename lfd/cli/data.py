"""The data commands, ``lfd import`` and ``lfd export``: their arguments, their handlers and the functions they run."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from lfd.cli.options import writes_outputs
from lfd.data.demos import RawDemos
from lfd.data.loading import expand_paths, input_kind, load_any_demos
from lfd.data.rosmap import convert_ros_map, frame_shift
from lfd.data.sources import lasa, rosbag
from lfd.data.sources.csv import read_csv
from lfd.io import LfdFileError, prepare_output
from lfd.world.maps import load_map


def import_command(inputs: list[str], out: str, **options) -> dict:
    """``lfd import``: see the module docstring. Returns a JSON-ready summary."""
    paths = expand_paths(list(inputs))
    if not paths:
        raise LfdFileError("nothing to import")
    kinds = sorted({input_kind(p) for p in paths})
    if len(kinds) > 1:
        raise LfdFileError(f"inputs mix {' and '.join(kinds)}; import one kind at a time")
    kind = kinds[0]
    if kind == "rosmap":
        prepare_output(out)
        return _import_map(paths, out, options)
    if Path(out).suffix != ".npz":
        raise LfdFileError(f"{out}: demonstrations are written as .npz; name the output so")
    prepare_output(out)
    if kind == "bag":
        demos = _import_bags(paths, options)
    elif kind == "csv":
        demos = read_csv(
            paths,
            time=options.get("time_column") or "t",
            demo_column=options.get("demo_column"),
            frame=options.get("frame") or "",
        )
    else:
        names = [p[len("lasa:") :] for p in paths]
        if names == ["all"]:
            names = list(lasa.SHAPES)
        sets = [lasa.load_shape(n) for n in names]
        demos = RawDemos(
            [d for s in sets for d in s], {"source": "lasa", "shapes": names, "dt": [s.meta["dt"] for s in sets]}
        )
    path = demos.save(out)
    return {
        "kind": kind,
        "inputs": paths,
        "out": str(path),
        "n_demos": len(demos),
        "channels": [f"{n} [{u}]" for n, u in zip(demos.names, demos.units)],
        "samples": [len(d) for d in demos],
        "durations": [round(d.duration, 3) for d in demos],
        "streams": sorted(demos[0].streams),
    }


def _import_bags(paths: list[str], options: dict) -> RawDemos:
    topics = rosbag.Topics(
        odom=options.get("odom_topic") or "/odom",
        cmd_vel=options.get("cmd_vel_topic") or "/cmd_vel",
        scan=options.get("scan_topic") or "/scan",
        depth=options.get("depth_topic"),
        goals=tuple(options.get("goal_topics") or rosbag.Topics.goals),
    )
    map_ = None
    if options.get("map"):
        map_ = load_map(options["map"])
    shift = (0.0, 0.0)
    if options.get("ros_map"):
        shift = tuple(frame_shift(options["ros_map"]))
    kwargs = {k: options[k] for k in ("split", "idle_split", "max_gap") if options.get(k) is not None}
    if options.get("sector") is not None:
        kwargs["sector"] = tuple(options["sector"])
    return rosbag.read_bags(paths, topics=topics, goal=options.get("goal"), map=map_, shift=shift, **kwargs)


def _import_map(paths: list[str], out: str, options: dict) -> dict:
    if len(paths) != 1:
        raise LfdFileError(f"one map_server map at a time, got {len(paths)}")
    m = convert_ros_map(
        paths[0],
        out,
        goal=options.get("goal"),
        start_region=options.get("start_region"),
        side_file=options.get("side"),
        name=options.get("name"),
    )
    return {
        "kind": "rosmap",
        "inputs": paths,
        "out": str(out),
        "name": m.name,
        "arena": list(m.arena_size),
        "boxes": len(m.boxes),
        "goal": [float(v) for v in m.goal],
    }


def export_command(
    source: str,
    out: str,
    *,
    format: str | None = None,
    map: str | None = None,
    odom_rate: float = 30.0,
    jitter: float = 0.0,
    latency: float = 0.0,
    drop: float = 0.0,
    odom_offset=(0.0, 0.0, 0.0),
    seed: int = 0,
) -> dict:
    """``lfd export``: demonstrations or rollout traces as one ROS bag. Returns a JSON-ready summary."""

    prepare_output(Path(out).parent, folder=True)  # the bag itself: a file (ROS 1) or a new folder (ROS 2)
    m = load_map(map) if map else None
    demos = load_any_demos(source, m)
    if m is None and demos[0].meta.get("map_name"):
        try:
            m = load_map(demos[0].meta["map_name"])
        except ValueError:
            m = None  # a map that is not in params/: scans without the ray-cast walls
    path = rosbag.write_bag(
        out,
        demos,
        format=format,
        map=m,
        odom_rate=odom_rate,
        jitter=jitter,
        latency=latency,
        drop=drop,
        odom_offset=tuple(odom_offset),
        seed=seed,
    )
    return {
        "source": str(source),
        "out": str(path),
        "format": format or ("bag" if path.suffix == ".bag" else "mcap"),
        "n_demos": len(demos),
        "map": m.name if m else None,
        "duration": round(float(np.sum([d.duration for d in demos])), 3),
    }


# ---------------------------------------------------------------------------------------------------------------
# The command line: arguments and handlers


@writes_outputs
def cmd_import(args) -> int:
    options = {k: v for k, v in vars(args).items() if k not in ("inputs", "out", "func", "command")}
    print(json.dumps(import_command(args.inputs, args.out, **options), indent=2))
    return 0


@writes_outputs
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


def add_parsers(add: Callable[..., argparse.ArgumentParser]) -> None:
    """Add ``import`` and ``export``: ``add(name, **kwargs)`` returns a new subparser."""

    p = add(
        "import",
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

    p = add(
        "export",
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
