"""Executing a sweep: notebooks run with papermill in kernels the runner owns, in worker processes or on Dask.

A run is executed in a temporary folder ``.tmp-<run>-*`` and renamed into place when it ends, so an interrupted
run never looks complete; a re-run skips every run whose ``run.json`` says complete for the same inputs and redoes
the others. A failing notebook marks its run failed (the papermill error is in ``run.json``, the executed notebook
with its traceback is kept) and the other runs go on.

Runs execute in separate processes (``concurrent.futures.ProcessPoolExecutor``), at most ``jobs`` at a time, or on
a Dask cluster when ``scheduler`` is given (the workers must see the same file system and have the kernel).
"""
from __future__ import annotations

import json
import os
import re
import shutil
import sys
import tempfile
import time
import uuid
from pathlib import Path

from lfd.io import atomic_write_text
from lfd.sweep.layout import CACHE_DIR, STATUS_FILE, SWEEP_FILE, TMP_PREFIX as _TMP_PREFIX, try_status as _status
from lfd.sweep.report import write_report
from lfd.sweep.spec import SweepError, load_sweep

__all__ = ["run_sweep"]

_ENGINE_NAME = "lfd-shared-kernel"
# Read once at import (setting and restoring it later would race with other threads creating files).
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def _stage_dir_name(key: str, params: dict) -> str:
    parts = [str(params[k]) for k in ("task",) if k in params]
    if "seed" in params:
        parts.append(f"s{params['seed']}")
    return "-".join(parts + [key])


# ---------------------------------------------------------------------------------------------------------------
# Executing one job (in a worker process)


def _status(path: Path) -> dict | None:
    try:
        return json.loads((path / STATUS_FILE).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _is_complete(path: Path, key: str) -> bool:
    st = _status(path)
    return bool(st) and st.get("status") == "complete" and st.get("key") == key


def _make_tmp_dir(final: Path) -> Path:
    tmp = Path(tempfile.mkdtemp(prefix=f"{_TMP_PREFIX}{final.name}-", dir=final.parent))
    # mkdtemp makes the folder private (0700); once renamed it is an ordinary results folder.
    os.chmod(tmp, 0o777 & ~_UMASK)
    return tmp


def _replace_dir(tmp: Path, final: Path) -> None:
    """Move a finished temporary folder into place, replacing an older (failed or stale) one."""
    old = None
    if final.exists():
        old = final.with_name(f"{_TMP_PREFIX}old-{final.name}-{uuid.uuid4().hex[:8]}")
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _import_shared(src: Path, dst: Path, run_name: str) -> None:
    """Copy a shared stage's outputs into a run folder: recordings re-stamped with the run's recording id."""
    from lfd import record

    for item in src.rglob("*"):
        rel = item.relative_to(src)
        if item.is_dir() or rel.name in (STATUS_FILE, "parameters.json", "kernel.log") or rel.name.startswith("."):
            continue
        target = dst / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        if item.suffix == ".rrd":
            record.restamp(item, target, run_name)
        elif item.suffix == ".npz":
            try:
                os.link(item, target)      # data files are never modified in place: a hard link is a copy
            except OSError:
                shutil.copy2(item, target)
        else:
            shutil.copy2(item, target)


def _register_engine():
    from papermill.clientwrap import PapermillNotebookClient
    from papermill.engines import NBClientEngine, papermill_engines
    from papermill.log import logger

    class SharedKernelEngine(NBClientEngine):
        """Papermill's nbclient engine on a kernel the runner started (and owns) itself."""

        @classmethod
        def execute_managed_notebook(cls, nb_man, kernel_name, log_output=False, stdout_file=None,
                                     stderr_file=None, start_timeout=60, execution_timeout=None, km=None,
                                     kc=None, **kwargs):
            client = PapermillNotebookClient(nb_man, km=km, timeout=execution_timeout,
                                             startup_timeout=start_timeout, kernel_name=kernel_name, log=logger,
                                             log_output=log_output, stdout_file=stdout_file,
                                             stderr_file=stderr_file)
            client.kc = kc
            return client.execute()

    papermill_engines.register(_ENGINE_NAME, SharedKernelEngine)


class _Kernel:
    """A Jupyter kernel started in ``cwd`` and the client that talks to it."""

    def __init__(self, name: str, cwd: Path, threads: int | None, start_timeout: float = 120,
                 log: Path | None = None):
        from jupyter_client import AsyncKernelManager
        from jupyter_core.utils import run_sync

        self._run_sync = run_sync
        env = dict(os.environ)
        if threads:
            # Parallel runs on few cores: one BLAS thread per kernel avoids oversubscription.
            for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
                env.setdefault(var, str(threads))
        self.km = AsyncKernelManager(kernel_name=name)
        # The kernel's own stdout/stderr (start-up warnings, crashes) go to a log in the run folder, not the
        # console the progress bar is drawn on; cell outputs reach the notebook through the kernel protocol.
        self._log = open(log, "ab") if log is not None else None
        run_sync(self.km.start_kernel)(cwd=str(cwd), env=env, stdout=self._log, stderr=self._log)
        self.kc = self.km.client()
        self.kc.start_channels()
        try:
            run_sync(self.kc.wait_for_ready)(timeout=start_timeout)
        except BaseException:
            self.shutdown()
            raise

    def reset(self) -> None:
        """Clear the user namespace and close figures: the next notebook starts clean but imports stay warm."""
        code = ("import sys as _s\n"
                "_p = _s.modules.get('matplotlib.pyplot')\n"
                "_p is not None and _p.close('all')\n"
                "get_ipython().run_line_magic('reset', '-f')\n")
        reply = self._run_sync(self.kc.execute_interactive)(code, store_history=False, timeout=60,
                                                            output_hook=lambda msg: None)
        if reply["content"].get("status") != "ok":
            raise RuntimeError(f"namespace reset failed: {reply['content'].get('evalue')}")

    def shutdown(self) -> None:
        try:
            self.kc.stop_channels()
        except Exception:
            pass
        try:
            self._run_sync(self.km.shutdown_kernel)(now=True)
        except Exception:
            pass
        if self._log is not None:
            self._log.close()


def _strip_ansi(text: str) -> str:
    return re.sub(r"\x1b\[[0-9;]*m", "", text)


def _execute_job(job: dict) -> dict:
    """Run one job's notebooks in a temporary folder and move it into place. Returns a summary dict."""
    import logging

    import papermill as pm
    from papermill.exceptions import PapermillExecutionError

    # Papermill cannot parse union annotations (``k: int | str``) and warns about every such parameter; the
    # runner has already checked each parameter against the notebook's own declaration.
    logging.getLogger("papermill").setLevel(logging.ERROR)
    t_start = time.perf_counter()
    final = Path(job["final_dir"])
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = _make_tmp_dir(final)
    timing: dict = {"notebooks": {}}
    error = None
    kernel = None
    try:
        if job.get("copy_from"):
            t = time.perf_counter()
            _import_shared(Path(job["copy_from"]), tmp, job["label"])
            timing["import_shared"] = time.perf_counter() - t
        _register_engine()
        for i, nb in enumerate(job["notebooks"]):
            t = time.perf_counter()
            if kernel is None or not job["reuse_kernel"]:
                if kernel is not None:
                    kernel.shutdown()
                kernel = _Kernel(job["kernel"], tmp, job.get("threads"), log=tmp / "kernel.log")
                timing["kernel_start"] = timing.get("kernel_start", 0.0) + time.perf_counter() - t
            else:
                kernel.reset()
            t = time.perf_counter()
            try:
                pm.execute_notebook(nb["path"], str(tmp / f"{nb['name']}.ipynb"), parameters=nb["parameters"],
                                    engine_name=_ENGINE_NAME, kernel_name=job["kernel"], km=kernel.km,
                                    kc=kernel.kc, progress_bar=False, execution_timeout=job["timeout"])
            except PapermillExecutionError as exc:
                error = {"notebook": nb["name"], "cell": exc.cell_index, "ename": exc.ename,
                         "evalue": _strip_ansi(str(exc.evalue)),
                         "traceback": _strip_ansi("\n".join(exc.traceback))}
            except Exception as exc:  # timeouts, a dead kernel: the run fails, the sweep goes on
                error = {"notebook": nb["name"], "cell": None, "ename": type(exc).__name__,
                         "evalue": _strip_ansi(str(exc)).strip().splitlines()[-1] if str(exc).strip() else "",
                         "traceback": ""}
            timing["notebooks"][nb["name"]] = time.perf_counter() - t
            if error:
                break
    except Exception as exc:
        error = {"notebook": None, "cell": None, "ename": type(exc).__name__, "evalue": str(exc), "traceback": ""}
    finally:
        if kernel is not None:
            kernel.shutdown()
    timing["total"] = time.perf_counter() - t_start
    status = {"status": "failed" if error else "complete", "kind": job["kind"], "name": final.name,
              "label": job["label"], "key": job["key"], "shared": job.get("shared_name"), "error": error,
              "timing": timing, "kernel": job["kernel"], "reuse_kernel": job["reuse_kernel"],
              "notebooks": [nb["name"] for nb in job["notebooks"]], "host": os.uname().nodename}
    atomic_write_text(tmp / "parameters.json", json.dumps(job["parameters"], indent=2, sort_keys=True) + "\n")
    atomic_write_text(tmp / STATUS_FILE, json.dumps(status, indent=2, sort_keys=True) + "\n")
    _replace_dir(tmp, final)
    return {"name": final.name, "kind": job["kind"], "status": status["status"], "error": error, "timing": timing}


def _write_failed(final: Path, job: dict, error: dict) -> dict:
    """Mark a run failed without executing it (its shared stage failed)."""
    tmp = _make_tmp_dir(final)
    status = {"status": "failed", "kind": job["kind"], "name": final.name, "label": job["label"], "key": job["key"],
              "shared": job.get("shared_name"), "error": error, "timing": {"notebooks": {}, "total": 0.0},
              "kernel": job["kernel"], "reuse_kernel": job["reuse_kernel"],
              "notebooks": [nb["name"] for nb in job["notebooks"]]}
    atomic_write_text(tmp / "parameters.json", json.dumps(job["parameters"], indent=2, sort_keys=True) + "\n")
    atomic_write_text(tmp / STATUS_FILE, json.dumps(status, indent=2, sort_keys=True) + "\n")
    _replace_dir(tmp, final)
    return {"name": final.name, "kind": job["kind"], "status": "failed", "error": error, "timing": status["timing"]}


# ---------------------------------------------------------------------------------------------------------------
# Executors


class _LocalExecutor:
    """Separate worker processes on this machine."""

    description = "local processes"

    def __init__(self, jobs: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # spawn: workers start clean, whatever the parent process has imported or started (threads, rerun).
        self.pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"))

    def submit(self, fn, arg):
        return self.pool.submit(fn, arg)

    def wait_first(self, futures):
        from concurrent.futures import FIRST_COMPLETED, wait
        return wait(futures, return_when=FIRST_COMPLETED).done

    def close(self, cancel: bool = False):
        self.pool.shutdown(wait=not cancel, cancel_futures=cancel)


class _DaskExecutor:
    """A Dask distributed cluster: ``scheduler`` is its address (or a Cluster object)."""

    def __init__(self, scheduler):
        from distributed import Client

        self.client = Client(scheduler)
        self.description = f"dask scheduler {self.client.scheduler.address}"

    def submit(self, fn, arg):
        # pure=False: a job has side effects (its folder), it must run even if an identical one ran before.
        return self.client.submit(fn, arg, pure=False, key=f"lfd-{Path(arg['final_dir']).name}-{uuid.uuid4().hex}")

    def wait_first(self, futures):
        from distributed import wait
        return wait(list(futures), return_when="FIRST_COMPLETED").done

    def close(self, cancel: bool = False):
        self.client.close()


def _check_kernel(name: str) -> None:
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        KernelSpecManager().get_kernel_spec(name)
    except NoSuchKernel:
        raise SweepError(f"Jupyter kernel {name!r} is not registered; run the set-up command "
                         f"`{sys.executable} -m ipykernel install --sys-prefix --name {name}`") from None


def _clean_stale(sweep_dir: Path) -> None:
    for d in (sweep_dir, sweep_dir / CACHE_DIR):
        if d.is_dir():
            for p in d.glob(f"{_TMP_PREFIX}*"):
                shutil.rmtree(p, ignore_errors=True)


def run_sweep(sweep_file: str | os.PathLike, *, jobs: int = 2, scheduler=None,
              results_root: str | os.PathLike | None = None, progress: bool = True, report: bool = True) -> int:
    """Execute every run of a sweep file that is not complete yet.

    Parameters
    ----------
    sweep_file : path
        E.g. ``params/paper.yaml``.
    jobs : int
        Runs in flight at once (worker processes, or tasks on the Dask cluster).
    scheduler : str or distributed cluster, optional
        Address of a Dask scheduler (``tcp://host:8786``); local processes when None.
    results_root : path, optional
        Folder that holds ``<sweep>/`` (default ``results/`` or ``$LFD_RESULTS``).
    progress : bool
        Show one progress bar over the sweep (stderr).
    report : bool
        Write the report (:func:`write_report`) when done.

    Returns
    -------
    int
        The number of failed runs (0 when all are complete).
    """
    from tqdm import tqdm

    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise SweepError(f"jobs must be a whole number >= 1, got {jobs!r}")
    sweep = load_sweep(sweep_file, results_root=results_root)
    _check_kernel(sweep.kernel)
    sweep_dir = sweep.directory
    sweep_dir.mkdir(parents=True, exist_ok=True)
    _clean_stale(sweep_dir)
    t0 = time.perf_counter()
    # One BLAS thread per kernel: the matrices are small (D <= 10), and multithreaded BLAS on cores that other
    # runs keep busy spins and slows EM by an order of magnitude (measured: 1.3 s against 0.1 s for one CV fit).
    threads = 1

    def job_for(final: Path, kind: str, params: dict, notebooks, key: str, label: str, copy_from=None,
                shared_name=None) -> dict:
        return {"kind": kind, "final_dir": str(final), "label": label, "key": key, "parameters": params,
                "kernel": sweep.kernel, "timeout": sweep.timeout, "reuse_kernel": sweep.reuse_kernel,
                "threads": threads, "copy_from": copy_from, "shared_name": shared_name,
                "notebooks": [{"name": s.name, "path": str(s.path),
                               "parameters": sweep.notebook_parameters_for(s, params, ".", label)}
                              for s in notebooks]}

    shared_specs = [s for s in sweep.notebooks if s.name in sweep.shared]
    run_specs = [s for s in sweep.notebooks if s.name not in sweep.shared]
    stage_jobs: dict[str, dict] = {}
    stage_done: dict[str, dict | None] = {}
    for key, params in sweep.shared_stages.items():
        name = _stage_dir_name(key, params)
        final = sweep_dir / CACHE_DIR / name
        stage_jobs[key] = job_for(final, "shared", params, shared_specs, key, f"{sweep.name}/{CACHE_DIR}/{name}")
        if _is_complete(final, key):
            stage_done[key] = {"status": "complete"}
    run_jobs = []
    n_skipped = 0
    for run in sweep.runs:
        final = sweep_dir / run.name
        if _is_complete(final, run.key):
            n_skipped += 1
            continue
        copy_from = shared_name = None
        if run.shared_key is not None:
            copy_from = stage_jobs[run.shared_key]["final_dir"]
            shared_name = Path(copy_from).name
        job = job_for(final, "run", run.parameters, run_specs, run.key, f"{sweep.name}/{run.name}", copy_from,
                      shared_name)
        # Longest first (by the time this run took when it last executed, if it did), so that a long run does
        # not start last and leave the other workers idle; otherwise the sweep file's order.
        previous = _status(final) or {}
        job["order"] = (-float((previous.get("timing") or {}).get("total") or 0.0), len(run_jobs))
        run_jobs.append((run, job))
    needed = {run.shared_key for run, _ in run_jobs if run.shared_key is not None}

    failed: list[dict] = []
    bar = tqdm(total=len(sweep.runs), initial=n_skipped, desc=f"sweep {sweep.name}", unit="run",
               disable=not progress, file=sys.stderr, dynamic_ncols=True)
    executor = _DaskExecutor(scheduler) if scheduler is not None else _LocalExecutor(jobs)
    # Runs wait for their shared stage. Every shared stage is submitted before any run: they are short and
    # each one unblocks several runs, so all runs are available early and the long ones can go first.
    waiting = [job for run, job in run_jobs if run.shared_key is not None and run.shared_key not in stage_done]
    stages = [stage_jobs[k] for k in stage_jobs if k in needed and k not in stage_done]
    ready = stages + sorted((job for run, job in run_jobs if run.shared_key is None or run.shared_key in stage_done),
                            key=lambda j: j["order"])
    pending: dict = {}
    results = []
    try:
        while ready or pending or waiting:
            while ready and len(pending) < jobs:
                job = ready.pop(0)
                pending[executor.submit(_execute_job, job)] = job
            if not pending:          # only runs whose shared stage failed remain
                break
            for fut in executor.wait_first(list(pending)):
                job = pending.pop(fut)
                try:
                    res = fut.result()
                except Exception as exc:  # a worker crashed outside the notebooks
                    res = _write_failed(Path(job["final_dir"]), job, {"notebook": None, "cell": None,
                                        "ename": type(exc).__name__, "evalue": str(exc), "traceback": ""})
                results.append(res)
                if job["kind"] == "shared":
                    stage_done[job["key"]] = res
                    mine = [j for j in waiting if j["copy_from"] == job["final_dir"]]
                    waiting = [j for j in waiting if j["copy_from"] != job["final_dir"]]
                    if res["status"] == "complete":
                        n_stages = sum(1 for j in ready if j["kind"] == "shared")
                        ready = ready[:n_stages] + sorted(ready[n_stages:] + mine, key=lambda j: j["order"])
                    else:
                        err = res["error"] or {}
                        for j in mine:
                            r = _write_failed(Path(j["final_dir"]), j, {
                                "notebook": err.get("notebook"), "cell": err.get("cell"), "ename": "SharedStageFailed",
                                "evalue": f"shared stage {Path(job['final_dir']).name} failed: "
                                          f"{err.get('ename')}: {err.get('evalue')}", "traceback": ""})
                            results.append(r)
                            failed.append(r)
                            bar.update(1)
                else:
                    if res["status"] != "complete":
                        failed.append(res)
                    bar.update(1)
                bar.set_postfix(failed=len(failed), refresh=False)
    except BaseException as exc:
        executor.close(cancel=True)
        bar.close()
        if isinstance(exc, KeyboardInterrupt):
            # Runs in flight stay in their temporary folders, which never count as complete.
            print(f"sweep {sweep.name} interrupted; run the same command again to resume", file=sys.stderr)
        raise
    executor.close()
    bar.close()
    wall = time.perf_counter() - t0
    for res in failed:
        err = res.get("error") or {}
        where = f"{err.get('notebook')} cell {err.get('cell')}" if err.get("notebook") else "runner"
        print(f"run {res['name']} failed in {where}: {err.get('ename')}: {err.get('evalue')} "
              f"(see {sweep_dir / res['name']})", file=sys.stderr)
    info = {"name": sweep.name, "source": sweep.source, "wall_seconds": wall, "jobs": jobs,
            "executor": executor.description, "runs": len(sweep.runs), "skipped": n_skipped,
            "executed": sum(1 for r in results if r["kind"] == "run"),
            "shared_executed": sum(1 for r in results if r["kind"] == "shared"), "failed": len(failed),
            "kernel": sweep.kernel, "reuse_kernel": sweep.reuse_kernel, "grid": sweep.grid,
            "grid_axes": list(sweep.grid), "report": sweep.report.to_json(),
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}
    atomic_write_text(sweep_dir / SWEEP_FILE, json.dumps(info, indent=2, sort_keys=True, default=str) + "\n")
    if report:
        write_report(sweep_dir)
    return len(failed)


