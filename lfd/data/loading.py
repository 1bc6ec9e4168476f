"""What ``lfd import`` and ``lfd export`` run: other people's data in, ours out as ROS bags.

``lfd import`` takes ROS bags (``.bag``, ``.db3``, ``.mcap`` or ROS 2 bag folders), CSV files, LASA shapes
(``lasa:Angle``, ``lasa:all``) -> a :class:`~lfd.data.RawDemos` ``.npz``; or one map_server YAML -> an lfd map YAML.
``lfd export`` writes demonstrations (``lfd.raw-demos/1`` or today's ``lfd.demos/1``) or rollout traces
(``lfd.traces/1``) as a ROS 1 ``.bag`` or a ROS 2 bag folder (MCAP or SQLite).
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
from lfd.io import LfdFileError, load_demos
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
    """Demonstrations from any of our files: ``lfd.raw-demos/1``, today's ``lfd.demos/1`` or ``lfd.traces/1``."""

    schema = _schema(path)
    if schema == "lfd.demos/1":
        demos, meta = load_demos(path)
        return sim.from_demos(demos, {k: v for k, v in meta.items() if k != "demo_info"})
    if schema == "lfd.traces/1":
        return sim.from_traces(path, map)
    return RawDemos.load(path)  # and its one-line error for anything else


def load_raw_demos(path: str | os.PathLike):
    """Raw demonstrations for ``lfd fit``: a list of :class:`lfd.io.Demo` from today's ``lfd.demos/1`` file, or the
    :class:`RawDemos` of an ``lfd.raw-demos/1`` file (``lfd import``'s), which the pipeline's stages take as they
    are (channels by name)."""

    if _schema(path) == RawDemos.SCHEMA:
        return RawDemos.load(path)
    return load_demos(path)[0]  # and its one-line error for anything else


def _schema(path) -> str | None:
    """The schema string of one of our .npz files, or None; the loaders do the real checks."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            return str(npz["__schema__"]) if "__schema__" in npz.files else None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return None


def load_source(source: str, map, *, n_demos: int, n_heldout: int = 0, **import_options):
    """Demonstrations of ``source`` (a path or glob of ROS bags or CSV files with the Turtlebot channels) for the
    pipeline, as today's :class:`lfd.io.Demo` lists ``(train, heldout)``: the first ``n_demos`` and the
    ``n_heldout`` after them.

    ``info`` gets what the simulator's demonstrator records and the pipeline reports, computed from the data and
    ``map``: path_length [m], min_clearance [m] (robot edge to the nearest obstacle), arrival_time [s] (first sample
    within the map's goal tolerance, else the end) and retries 0.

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
    for i, d in enumerate(list(demos)[:need]):
        demo = sim.to_demo(d, i)
        xy = d.channels(["x", "y"])
        near = np.flatnonzero(np.hypot(*(np.asarray(map.goal) - xy).T) <= map.goal_tolerance)
        demo.info.update(
            path_length=path_length(xy),
            retries=0,
            min_clearance=float(np.min(map.clearance(xy)) - map.robot.radius),
            arrival_time=float(d.time[near[0]] if len(near) else d.time[-1]),
            source=str(d.meta.get("file", source)),
        )
        demo.map_name = map.name
        out.append(demo)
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
