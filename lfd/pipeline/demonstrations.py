"""The pipeline's first stage: demonstrations recorded with the simulator's costmap demonstrator (``lfd demos``,
notebook 01), their files and what is reported of them.

One of the stage modules of :mod:`lfd.pipeline` (see :mod:`lfd.pipeline.stages`), each importing only what its stage
runs."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lfd.data.demos import Demonstration, RawDemos
from lfd.data.sources import sim
from lfd.pipeline.parameters import check_parameters, default
from lfd.world.demonstrator import Costmap
from lfd.world.maps import Map, map_reference


def record_demos(
    map: Map,
    *,
    n_demos: int = default("n_demos"),
    seed: int = default("seed"),
    n_heldout: int = default("n_heldout"),
    odometry_noise: float | None = default("odometry_noise"),
    costmap=None,
) -> tuple[list[Demonstration], list[Demonstration]]:
    """Record ``n_demos + n_heldout`` demonstrations with the costmap demonstrator
    (:func:`lfd.data.sources.sim.record`).

    Demo i does not depend on how many are drawn, so the training set is the same whatever ``n_heldout`` is.

    Returns
    -------
    train, heldout : list of Demonstration
        The first ``n_demos`` and the ``n_heldout`` after them, in the Turtlebot layout.
    """

    check_parameters(
        dict(n_demos=n_demos, seed=seed, n_heldout=n_heldout, odometry_noise=odometry_noise), "record_demos"
    )
    costmap = costmap if costmap is not None else Costmap(map)
    demos = sim.record(map, n_demos + n_heldout, seed, odometry_noise=odometry_noise, costmap=costmap)
    return demos[:n_demos], demos[n_demos:]


def save_demo_files(
    out_dir: str | os.PathLike,
    map: Map | None,
    train: Sequence[Demonstration],
    heldout: Sequence[Demonstration] = (),
    *,
    seed: int,
) -> list[Path]:
    """Write ``demos.npz`` (training demos) and, when there are any, ``heldout.npz`` into ``out_dir``
    (:class:`lfd.data.RawDemos`, schema ``lfd.raw-demos/1``); ``map`` None for a user's data off any map."""

    out = Path(out_dir)
    meta = {"task": map.name if map else "", "seed": int(seed), "map_source": map_reference(map) if map else ""}
    files = [RawDemos(train, {**meta, "role": "train"}).save(out / "demos.npz")]
    if heldout:
        files.append(RawDemos(heldout, {**meta, "role": "heldout"}).save(out / "heldout.npz"))
    return files


def demos_metrics(train: Sequence[Demonstration], heldout: Sequence[Demonstration] = ()) -> dict:
    """What notebook 01 reports and ``lfd demos`` prints: counts, retries, mean duration, arrival time, path
    length [s, m] and the smallest clearance [m] of the training demos (a user's data off the map: counts, retries,
    duration and path length [its unit])."""
    values = {
        "n_demos": len(train),
        "n_heldout": len(heldout),
        "retries": int(sum(d.meta.get("retries", 0) for d in [*train, *heldout])),
        "duration_mean": float(np.mean([d.duration for d in train])),
    }
    if all("arrival_time" in d.meta for d in train):
        values["arrival_time_mean"] = float(np.mean([d.meta["arrival_time"] for d in train]))
    if all("path_length" in d.meta for d in train):
        values["path_length_mean"] = float(np.mean([d.meta["path_length"] for d in train]))
    if all("min_clearance" in d.meta for d in train):
        values["min_clearance"] = float(min(d.meta["min_clearance"] for d in train))
    return values


def on_map(demo: Demonstration) -> bool:
    """Whether ``demo`` is the robot's, in the map's frame and metres (drawn over the map, run in the simulator);
    otherwise it is a user's own data, in its own frame and units."""
    return sim.is_turtlebot(demo)


def describe_demo(demo: Demonstration, index: int, role: str) -> str:
    """One line about a raw demonstration for notebook 01: its start, duration and path, in its units."""
    if on_map(demo) and "start" in demo.meta:
        x, y, theta = demo.meta["start"]
        return (
            f"demo {index:2d} ({role}): start ({x:.2f}, {y:.2f}, {theta:+.2f} rad), {demo.duration:5.1f} s, "
            f"path {demo.meta['path_length']:.2f} m, min clearance {demo.meta['min_clearance']:.3f} m, "
            f"retries {demo.meta['retries']}"
        )
    text = f"demo {index:2d} ({role}): {len(demo)} samples over {demo.duration:.2f} s"
    if {"x", "y"} <= set(demo.names):
        unit = demo.unit("x")
        x0, y0 = demo.channels(["x", "y"])[0]
        x1, y1 = demo.channels(["x", "y"])[-1]
        text += f", from ({x0:.4g}, {y0:.4g}) to ({x1:.4g}, {y1:.4g}) {unit}"
        if "path_length" in demo.meta:
            text += f", path {demo.meta['path_length']:.4g} {unit}"
    return text
