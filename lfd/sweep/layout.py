"""The layout of a sweep's results folder, shared by the runner and the report.

``results/<sweep>/``::

    <run>/                 one per grid point: executed notebooks, figures/, recordings/, metrics.json,
                           parameters.json, run.json (status "complete" or "failed", timing, error, provenance)
    _cache/<key>/          the shared notebooks, once per distinct inputs
    .lock                  held by the sweep that is running on this folder (see :mod:`lfd.sweep.lock`)
    sweep.json             the last sweep's grid, report configuration and timing
    summary.csv, summary.md, plots
"""

from __future__ import annotations

import json
from pathlib import Path

STATUS_FILE = "run.json"
METRICS_FILE = "metrics.json"
PARAMETERS_FILE = "parameters.json"
SWEEP_FILE = "sweep.json"
CACHE_DIR = "_cache"
LOCK_FILE = ".lock"
#: Prefix of folders being replaced or cleared; never a run, removed at the start of the next sweep.
TMP_PREFIX = ".tmp-"


class StatusError(ValueError):
    """A ``run.json`` that exists but cannot be read as a JSON object."""


def read_status(path: Path) -> dict | None:
    """The ``run.json`` of a run or stage folder, or None when there is none.

    Raises
    ------
    StatusError
        The file exists but is unreadable or not a JSON object.
    """
    status_file = Path(path) / STATUS_FILE
    try:
        text = status_file.read_text()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise StatusError(f"{status_file}: unreadable ({exc.strerror})") from None
    try:
        status = json.loads(text)
    except json.JSONDecodeError as exc:
        raise StatusError(f"{status_file}: not valid JSON ({exc})") from None
    if not isinstance(status, dict):
        raise StatusError(f"{status_file}: must hold a JSON object, got {type(status).__name__}")
    return status


def try_status(path: Path) -> dict | None:
    """Like :func:`read_status`, but None for an unreadable file too (the runner redoes such a folder)."""
    try:
        return read_status(path)
    except StatusError:
        return None
