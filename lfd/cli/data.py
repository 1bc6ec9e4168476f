"""The data commands: ``lfd import`` and ``lfd export``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lfd.data.demos import RawDemos
from lfd.data.loading import expand_paths, input_kind, load_any_demos
from lfd.data.rosmap import convert_ros_map, frame_shift
from lfd.data.sources import lasa, rosbag
from lfd.data.sources.csv import read_csv
from lfd.io import LfdFileError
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
        return _import_map(paths, out, options)
    if Path(out).suffix != ".npz":
        raise LfdFileError(f"{out}: demonstrations are written as .npz; name the output so")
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
