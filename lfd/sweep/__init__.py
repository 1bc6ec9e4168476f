"""Sweeps: execute the notebooks over a parameter grid with papermill, then aggregate a report.

- :mod:`~lfd.sweep.spec`: sweep files and the notebooks' ``parameters`` cells, validated;
- :mod:`~lfd.sweep.cache`: the keys that say whether a run or shared stage is still up to date;
- :mod:`~lfd.sweep.runner`: executing the runs (worker processes or Dask, kernels);
- :mod:`~lfd.sweep.report`: tables and plots from the run folders;
- :mod:`~lfd.sweep.layout`: the results folder's file names, shared by runner and report.
"""
from lfd.sweep.report import collect_runs, summarize, write_report
from lfd.sweep.runner import run_sweep
from lfd.sweep.spec import (NOTEBOOKS_DIR, RUNNER_PARAMETERS, Parameter, ReportSpec, Run, Sweep, SweepError,
                            load_sweep, notebook_parameters)

__all__ = ["SweepError", "Parameter", "Sweep", "Run", "ReportSpec", "notebook_parameters", "load_sweep",
           "run_sweep", "collect_runs", "summarize", "write_report", "NOTEBOOKS_DIR", "RUNNER_PARAMETERS"]
