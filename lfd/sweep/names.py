"""Checks of a sweep's run names against the file system before anything runs."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from lfd.params import ParameterError
from lfd.pipeline.parameters import check_parameters

#: Room a sweep's runner needs around a run's folder name for its temporary folders (``.tmp-old-<run>-<hex>``).
RUN_NAME_RESERVE = 32


def _name_max(folder: Path) -> int:
    """Longest file name [bytes] the file system of ``folder`` (or of its nearest existing parent) allows."""
    probe = Path(folder)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        return int(os.pathconf(probe, "PC_NAME_MAX"))
    except (OSError, ValueError):
        return 255


def check_sweep_runs(source: str, runs: Iterable, folder: str | os.PathLike) -> None:
    """Check every run of a sweep's expanded grid before anything runs.

    Parameters
    ----------
    source : str
        The sweep file.
    runs : iterable
        ``(name, parameters)`` pairs, or objects with ``name`` and ``parameters``.
    folder : path
        The sweep's results folder; run names must fit its file system's name limit (``PC_NAME_MAX``, usually
        255 bytes) less :data:`RUN_NAME_RESERVE`.

    Raises
    ------
    ParameterError
        Naming the file, the run, the field, the value and the allowed values.
    """
    folder = Path(folder)
    limit = _name_max(folder)
    if len(folder.name.encode()) > limit:
        raise ParameterError(
            f"{source}: sweep name {folder.name[:40]!r}... is {len(folder.name.encode())} bytes "
            f"long; the file system allows folder names of at most {limit} bytes"
        )
    for run in runs:
        name, params = (run.name, run.parameters) if hasattr(run, "parameters") else run
        size = len(str(name).encode())
        if size > limit - RUN_NAME_RESERVE:
            raise ParameterError(
                f"{source}: field 'run_name': run name {str(name)[:40]!r}... is {size} bytes "
                f"long; allowed: at most {limit - RUN_NAME_RESERVE} bytes (the file system's "
                f"{limit} less {RUN_NAME_RESERVE} for the runner's temporary folders)"
            )
        check_parameters(params, f"{source}: run {name}")
