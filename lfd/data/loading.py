"""What ``lfd import`` and ``lfd export`` run: other people's data in, ours out as ROS bags.

``lfd import`` takes ROS bags (``.bag``, ``.db3``, ``.mcap`` or ROS 2 bag folders), CSV files, LASA shapes
(``lasa:Angle``, ``lasa:all``) -> a :class:`~lfd.data.RawDemos` ``.npz``; or one map_server YAML -> an lfd map YAML.
``lfd export`` writes demonstrations (``lfd.raw-demos/1``, or ``lfd.demos/1`` of earlier versions) or rollout
traces (``lfd.traces/1``) as a ROS 1 ``.bag`` or a ROS 2 bag folder (MCAP or SQLite).
"""

from __future__ import annotations

import glob
import os
import zipfile
from pathlib import Path

import numpy as np

from lfd.data.demos import RawDemos
from lfd.data.sources import sim
from lfd.data.sources.csv import read_csv
from lfd.data.sources.rosbag import read_bags
from lfd.io import LfdFileError
from lfd.metrics import path_length

_BAG_SUFFIXES = (".bag", ".db3", ".mcap")


def input_kind(path: str) -> str:
    """``"bag"``, ``"csv"``, ``"lasa"`` or ``"rosmap"`` for one input; :class:`LfdFileError` otherwise."""
    if path.startswith("lasa:"):
        return "lasa"
    p = Path(path)
    if p.suffix in _BAG_SUFFIXES or (p.is_dir() and (p / "metadata.yaml").is_file()):
        return "bag"
    if p.suffix == ".csv":
        return "csv"
    if p.suffix in (".yaml", ".yml"):
        return "rosmap"
    if not p.exists():
        raise LfdFileError(f"{p}: no such file")
    raise LfdFileError(
        f"{p}: unsupported format {p.suffix or '(no suffix)'!r}; lfd import reads ROS bags (.bag, "
        f".db3, .mcap or a ROS 2 bag folder), .csv files, lasa:SHAPE and map_server .yaml maps"
    )


def load_any_demos(path: str | os.PathLike, map=None) -> RawDemos:
    """Demonstrations from any of our files: ``lfd.raw-demos/1`` (``lfd demos``', ``lfd import``'s), ``lfd.demos/1``
    (earlier versions', :func:`lfd.data.sources.sim.read_v1`) or ``lfd.traces/1`` (rollouts, with ``map``)."""

    schema = _schema(path)
    if schema == sim.V1_SCHEMA:
        return sim.read_v1(path)
    if schema == "lfd.traces/1":
        return sim.from_traces(path, map)
    return RawDemos.load(path)  # and its one-line error for anything else


def _schema(path) -> str | None:
    """The schema string of one of our .npz files, or None; the loaders do the real checks."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            return str(npz["__schema__"]) if "__schema__" in npz.files else None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return None


def load_source(source: str, map, *, n_demos: int, n_heldout: int = 0, **import_options):
    """Demonstrations of ``source`` (a path or glob of ROS bags or CSV files) for the pipeline as lists
    ``(train, heldout)``: the first ``n_demos`` and the ``n_heldout`` after them.

    With the Turtlebot's channels (bags always; CSV files with them, in metres) the demonstrations are the robot's,
    in the Turtlebot layout (:func:`lfd.data.sources.sim.as_turtlebot`), and ``meta`` gets what the simulator's
    demonstrator records and the pipeline reports, computed from the data and ``map``: path_length [m],
    min_clearance [m] (robot edge to the nearest obstacle), arrival_time [s] (first sample within the map's goal
    tolerance, else the end), retries 0, the file and the map's name. Other channels (a pen's x, y in mm) are a
    user's own data: kept as recorded, in their units and frame, with path_length [their unit], retries 0 and the
    file; ``map`` is not used for them.

    Raises
    ------
    LfdFileError
        Fewer demonstrations than ``n_demos + n_heldout``, or anything the importers refuse.
    """

    paths = expand_paths([source])
    kinds = sorted({input_kind(p) for p in paths})
    if kinds not in (["bag"], ["csv"]):
        raise LfdFileError(f"source {source!r}: expected ROS bags or CSV files, got {', '.join(kinds)}")
    if kinds == ["bag"]:
        demos = read_bags(paths, map=map, **import_options)
    else:
        demos = read_csv(paths, frame="map")
    need = n_demos + n_heldout
    if len(demos) < need:
        raise LfdFileError(f"source {source!r}: {len(demos)} demonstrations, n_demos + n_heldout = {need} needed")
    out = []
    if not sim.is_turtlebot(demos[0]):
        for d in list(demos)[:need]:
            facts = dict(retries=0, file=str(d.meta.get("file", source)))
            if {"x", "y"} <= set(d.names):
                facts["path_length"] = path_length(d.channels(["x", "y"]))
            out.append(d.replace(meta={**d.meta, **facts}))
        return out[:n_demos], out[n_demos:]
    for i, d in enumerate(list(demos)[:need]):
        demo = sim.as_turtlebot(d, i)
        xy = d.channels(["x", "y"])
        near = np.flatnonzero(np.hypot(*(np.asarray(map.goal) - xy).T) <= map.goal_tolerance)
        facts = dict(
            path_length=path_length(xy),
            retries=0,
            min_clearance=float(np.min(map.clearance(xy)) - map.robot.radius),
            arrival_time=float(d.time[near[0]] if len(near) else d.time[-1]),
            file=str(d.meta.get("file", source)),
            map_name=map.name,
        )
        out.append(demo.replace(meta={**demo.meta, **facts}))
    return out[:n_demos], out[n_demos:]


def expand_paths(inputs: list[str]) -> list[str]:
    out = []
    for item in inputs:
        if item.startswith("lasa:") or not glob.has_magic(item):
            out.append(item)
            continue
        hits = sorted(glob.glob(item))
        if not hits:
            raise LfdFileError(f"{item}: no file matches")
        out.extend(hits)
    return out
