"""What the notebooks call around their science: the run folder, ``metrics.json``, figures and inputs.

Kept apart from the sweep engine (:mod:`lfd.sweep`) so that a notebook run by hand in JupyterLab imports nothing
of the runner.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from lfd.io import LfdFileError, atomic_write_text, results_path
from lfd.optional import require
from lfd.viz.demos import save_figure as write_figure

__all__ = [
    "run_directory",
    "beside_run",
    "is_plain_name",
    "read_metrics",
    "update_metrics",
    "save_figure",
    "show_figure",
    "require_file",
]


def run_directory(run_dir: str, *default_parts: str) -> Path:
    """The folder a notebook writes to: ``run_dir`` when given (the runner passes ``"."``), else
    ``results/notebooks/<default_parts...>`` (interactive use), created if needed."""
    path = Path(run_dir) if run_dir else results_path("notebooks", *map(str, default_parts))
    path.mkdir(parents=True, exist_ok=True)
    return path


def is_plain_name(name: str) -> bool:
    """Whether ``name`` names a folder right here: no path separator, not ``.`` or ``..`` (``""`` is allowed:
    no folder)."""
    return "/" not in name and "\\" not in name and name not in (".", "..")


def beside_run(run_dir: str | os.PathLike, name: str) -> Path | None:
    """``<run_dir>/../<name>``, a folder the runs beside this one share (a sweep's runs, or the notebooks' runs
    under ``results/notebooks/``); None for ``""``.

    Raises
    ------
    ValueError
        If ``name`` is not a plain folder name (it would lead out of the runs' folder).
    """
    if not name:
        return None
    if not is_plain_name(name):
        raise ValueError(f"{name!r} is not a plain folder name")
    return Path(run_dir).resolve().parent / name


def jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None  # strict JSON has no NaN; the report treats null as missing
    if isinstance(obj, Path):
        return str(obj)
    return obj


def read_metrics(run_dir: str | os.PathLike) -> dict:
    """The run's ``metrics.json`` (empty when there is none yet)."""
    path = Path(run_dir) / "metrics.json"
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise LfdFileError(f"{path}: not valid JSON ({exc})") from None


def update_metrics(run_dir: str | os.PathLike, section: str, values: dict) -> Path:
    """Set ``metrics.json[section] = values`` (numpy scalars and arrays converted; NaN written as null)."""
    metrics = read_metrics(run_dir)
    metrics[section] = jsonable(values)
    return atomic_write_text(Path(run_dir) / "metrics.json", json.dumps(metrics, indent=2, sort_keys=True) + "\n")


def save_figure(fig, run_dir: str | os.PathLike, name: str, *, subdir: str | None = "figures", dpi: int = 110) -> Path:
    """Save a matplotlib figure as ``<run_dir>/figures/<name>.png`` atomically."""

    folder = Path(run_dir) / subdir if subdir else Path(run_dir)
    fname = name if name.endswith(".png") else f"{name}.png"
    return write_figure(fig, folder / fname, dpi=dpi, bbox_inches="tight")


def show_figure(fig, run_dir: str | os.PathLike, name: str, *, dpi: int = 110):
    """Save ``fig`` like :func:`save_figure` and return the same PNG as an ``IPython.display.Image``.

    As a cell's last expression it shows the figure; rendering it once instead of once for the file and again for
    the notebook halves the cost of every figure.
    """
    Image = require("IPython.display").Image

    path = save_figure(fig, run_dir, name, dpi=dpi)
    return Image(data=path.read_bytes(), format="png")


def require_file(run_dir: str | os.PathLike, name: str, producer: str) -> Path:
    """``<run_dir>/<name>``, or a one-line error saying which notebook writes it."""
    path = Path(run_dir) / name
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: run notebook {producer} first with the same run_dir")
    return path
