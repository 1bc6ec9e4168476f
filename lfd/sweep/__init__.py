"""Sweeps: execute the notebooks over a parameter grid with papermill, then aggregate a report.

- :mod:`~lfd.sweep.spec`: sweep files (with their ``report:`` section) and the notebooks' ``parameters`` cells;
- :mod:`~lfd.sweep.notebooks`: ``.ipynb`` files read as JSON;
- :mod:`~lfd.sweep.cache`: keys from the notebooks' import closure, maps, parameters and dependency versions;
- :mod:`~lfd.sweep.runner`: planning and scheduling the jobs, signals, ``sweep.json``;
- :mod:`~lfd.sweep.job`: one job in its folder (papermill, the kernel, ``run.json``);
- :mod:`~lfd.sweep.worker`, :mod:`~lfd.sweep.cluster`: local worker processes, or a Dask cluster;
- :mod:`~lfd.sweep.lock`: one sweep at a time per results folder;
- :mod:`~lfd.sweep.provenance`: git state, versions, platform, times and command of a run;
- :mod:`~lfd.sweep.report`, :mod:`~lfd.sweep.compare`: tables and plots, and two sweeps side by side;
- :mod:`~lfd.sweep.layout`: the results folder's file names, shared by runner and report.
"""

import importlib

# Imported on first use (see lfd.pipeline): a sweep's worker process (python -m lfd.sweep.worker) runs this file
# first and needs none of the report's or the runner's imports.
_REPORT = ("collect_runs", "summarize", "write_report")
_RUNNER = ("run_sweep",)
_SPEC = (
    "NOTEBOOKS_DIR",
    "RUNNER_PARAMETERS",
    "Parameter",
    "ReportSpec",
    "Run",
    "Sweep",
    "SweepError",
    "load_sweep",
    "notebook_parameters",
)

__all__ = [*_SPEC, *_RUNNER, *_REPORT]


def __getattr__(name):
    # Constant module names, so that lfd.sweep.cache's import closure still sees them.
    if name in _REPORT:
        return getattr(importlib.import_module("lfd.sweep.report"), name)
    if name in _RUNNER:
        return getattr(importlib.import_module("lfd.sweep.runner"), name)
    if name in _SPEC:
        return getattr(importlib.import_module("lfd.sweep.spec"), name)
    raise AttributeError(f"module 'lfd.sweep' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
