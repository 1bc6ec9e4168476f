"""``lfd rollout --grid SPACING``: success maps over the whole free space, and the paths of one of their cells
(``lfd view RUN --cell X Y``)."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path

from lfd.cli.options import note
from lfd.data.loading import load_any_demos
from lfd.evaluation.grid import DEFAULT_CHUNK, GridResult
from lfd.evaluation.names import CONDITIONS
from lfd.io import LfdFileError, prepare_output
from lfd.models.mixture import Mixture
from lfd.params import ParameterError
from lfd.pipeline.grid import REFERENCE, cell_rollouts, success_grid
from lfd.viz.demos import save_figure
from lfd.viz.grid import success_maps_figure
from lfd.viz.recording import RECORDINGS_DIR, Recorder, recording_files
from lfd.viz.viewer import read_recording
from lfd.world.maps import load_map, map_reference

#: The recording ``lfd rollout --grid`` writes beside its file, and the one ``lfd view --cell`` (re)writes.
GRID_RECORDING = "grid.rrd"
CELL_RECORDING = "grid_cell.rrd"


def rollout_grid_command(
    task: str,
    model_path: str | os.PathLike,
    *,
    spacing: float,
    headings: int,
    policies: Sequence[str],
    conditions: Sequence[str],
    seed: int,
    out_path: str | os.PathLike,
    figure_path: str | os.PathLike | None = None,
    demos_path: str | os.PathLike | None = None,
    reference: bool = True,
    chunk_size: int = DEFAULT_CHUNK,
    scheduler: str | None = None,
    allow_other_map: bool = False,
) -> dict:
    """``lfd rollout --grid SPACING``: :func:`lfd.pipeline.grid.success_grid`, written to ``out_path`` (the
    ``.npz``), the maps to ``figure_path`` (default beside it, ``.png``) and a recording with the success maps to
    ``recordings/grid.rrd`` beside it. Returns the JSON-ready summary."""
    out = prepare_output(out_path)
    figure = prepare_output(figure_path if figure_path is not None else out.with_suffix(".png"))
    m = load_map(task)
    mixture = Mixture.load(model_path)
    demos = load_any_demos(demos_path) if demos_path is not None else None
    t0, c0 = time.perf_counter(), time.process_time()
    result = success_grid(
        m,
        mixture,
        spacing=spacing,
        headings=headings,
        policies=policies,
        conditions=conditions,
        seed=seed,
        reference=reference,
        demos=demos,
        chunk_size=chunk_size,
        scheduler=scheduler,
        progress=lambda line: note("rollout", f"grid {line}, {time.perf_counter() - t0:.0f} s"),
        allow_other_map=allow_other_map,
    )
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    result.meta.update(task=m.name, map_source=map_reference(m), model=str(Path(model_path).resolve()))
    result.save(out)
    save_figure(success_maps_figure(result, m), figure)
    recording = out.parent / RECORDINGS_DIR / GRID_RECORDING
    prepare_output(recording)
    with Recorder(recording, out.stem, m) as rec:
        rec.log_success_maps(result, main=policies[0])
    g = result.grid
    return {
        "task": m.name,
        "model": str(model_path),
        "seed": int(seed),
        "grid": {"spacing": g.spacing, "headings": len(g.headings), "cells": len(g.cells), "starts": g.n_starts},
        "results": result.summary(),
        "out": str(out),
        "figure": str(figure),
        "recording": str(recording),
        "wall_seconds": round(wall, 1),
        "cpu_seconds_here": round(cpu, 1),
        "scheduler": scheduler,
    }


def view_cell_command(
    run_dir: str | os.PathLike,
    xy,
    *,
    policy: str | None = None,
    condition: str = "static",
    grid_path: str | os.PathLike | None = None,
    model_path: str | os.PathLike | None = None,
) -> Path:
    """The rollouts from one cell of a success map, run again (bit for bit those of the map) and written to
    ``<run_dir>/recordings/grid_cell.rrd`` beside the run's other recordings. Returns that file.

    ``grid_path`` defaults to ``<run_dir>/grid.npz``, ``model_path`` to the one the grid names or
    ``<run_dir>/model.npz``; ``policy`` to every policy of the grid.
    """
    run_dir = Path(run_dir)
    grid_path = Path(grid_path) if grid_path is not None else run_dir / "grid.npz"
    if not grid_path.is_file():
        raise LfdFileError(f"{grid_path}: no success map here (lfd rollout --grid, or notebook 06 with grid_spacing)")
    result = GridResult.load(grid_path)
    m = load_map(result.meta.get("map_source") or result.map_name)
    if model_path is None:
        # the model the map names (relative: beside the map's file), else the run's
        named = Path(result.meta.get("model") or "model.npz")
        named = named if named.is_absolute() else grid_path.parent / named
        model_path = named if named.is_file() else run_dir / "model.npz"
    mixture = Mixture.load(model_path)
    if condition not in CONDITIONS:
        raise ParameterError(f"--condition {condition!r}: choose from {', '.join(CONDITIONS)}")
    policies = [policy] if policy is not None else list(result.policies)
    missing = [p for p in policies if (p, condition) not in result.runs]
    if missing:
        raise ParameterError(
            f"{grid_path}: no runs of {missing[0]!r} under {condition!r} (it has "
            f"{', '.join(f'{p}/{c}' for p, c in result.runs)})"
        )
    try:
        cell = result.cell_of(xy)
    except ValueError as exc:
        raise ParameterError(f"{grid_path}: {exc}") from None
    recording = run_dir / RECORDINGS_DIR / CELL_RECORDING
    prepare_output(recording)
    # the run's recording name, so that the viewer merges this file with the run's others
    names = read_recording(recording_files(run_dir)[:1]).names if recording_files(run_dir) else set()
    name = sorted(names)[0] if names else run_dir.resolve().name
    with Recorder(recording, name, m) as rec:
        for p in policies:
            runs = cell_rollouts(m, mixture, result, cell, p, condition, reference=p == REFERENCE)
            rec.log_grid_cell(result, cell, p, condition, runs)
    return recording
