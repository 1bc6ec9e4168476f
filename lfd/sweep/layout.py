"""The layout of a sweep's results folder, shared by the runner and the report.

``results/<sweep>/``::

    <run>/                 one per grid point: executed notebooks, figures/, recordings/, metrics.json,
                           parameters.json, run.json (status "complete" or "failed", timing, error, provenance,
                           and its stages: see :mod:`lfd.sweep.reuse`); .running while a job executes there
    _cache/<key>/          the shared notebooks, once per distinct inputs
    .lock                  held by the sweep that is running on this folder (see :mod:`lfd.sweep.lock`)
    .tmp-*                 folders being replaced or removed, and a run's previous folder while it is redone
    sweep.json             the last sweep's grid, report configuration, timing and state ("running", "finished",
                           "interrupted" or "failed")
    summary.csv, summary.md, plots

A run folder is complete (its ``run.json`` says so and lists its outputs), failed (its ``run.json`` says why), or
marked ``.running``: a job is executing there, or was until it was interrupted; the next sweep removes such a
folder (and puts back the previous one, if the job had set one aside) before it starts.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

STATUS_FILE = "run.json"
METRICS_FILE = "metrics.json"
PARAMETERS_FILE = "parameters.json"
SWEEP_FILE = "sweep.json"
CACHE_DIR = "_cache"
LOCK_FILE = ".lock"
#: Prefix of folders being replaced or cleared; never a run, removed at the start of the next sweep.
TMP_PREFIX = ".tmp-"
#: A run's previous folder, kept aside while a job redoes the run (its stages may be reused), renamed back if the job
#: cannot finish: ``.tmp-prev-<run>-<hex>``. Only ever renamed, never partly deleted.
PREV_PREFIX = TMP_PREFIX + "prev-"
#: Written first in a folder a job executes in, removed when the job writes its status.
RUNNING_FILE = ".running"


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


def _leaves(d: dict, prefix: str = ""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, f"{prefix}{k}.")
        elif isinstance(v, list):
            for i, item in enumerate(v):
                yield from _leaves({f"{k}[{i}]": item}, prefix)
        else:
            yield f"{prefix}{k}", v


def _has_number(d: dict) -> bool:
    return any(_has_number(v) if isinstance(v, dict) else isinstance(v, (int, float)) for v in d.values())


def metrics_problem(metrics) -> str | None:
    """What is wrong with a run's metrics (``metrics.json`` read as JSON), in words, or None: not an object, a
    value that is NaN or infinite (strict JSON has neither, ``json.loads`` reads them; lfd writes an undefined metric
    as null), or no number at all."""
    if not isinstance(metrics, dict):
        return f"{METRICS_FILE} does not hold a JSON object"
    bad = [(k, v) for k, v in _leaves(metrics) if isinstance(v, float) and not math.isfinite(v)]
    if bad:
        more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
        return (
            f"{METRICS_FILE}: {bad[0][0]} is {bad[0][1]!r}{more}, not a finite number "
            f"(an undefined metric is written as null)"
        )
    if not _has_number(metrics):
        return f"{METRICS_FILE} holds no number"
    return None
