"""Executing a sweep: plan the jobs, hold the folder's lock, feed a pool, survive what goes wrong, report.

``run_sweep`` locks ``results/<sweep>/`` (:mod:`lfd.sweep.lock`), skips every run and shared stage that is
complete for the same key (:func:`lfd.sweep.job.is_complete`), and executes the others, at most ``jobs`` at a
time, in local worker processes (:mod:`lfd.sweep.worker`) or on a Dask cluster (:mod:`lfd.sweep.cluster`).
Shared stages run first; each run waits for its stage and copies its outputs.

What can go wrong, and what happens:

- a notebook raises, times out, or its kernel dies: that run fails (the error is in its ``run.json``, the
  executed notebook with its traceback is kept), the others go on;
- a worker process dies: the run it was executing fails, a new worker takes the next job;
- a job cannot write its folder (a full disk, a read-only or vanished folder): it fails alone (its folder removed
  and the previous one put back when not even its status can be written, :func:`lfd.sweep.job.run_job`), no new
  job starts, the running ones finish, ``sweep.json`` says ``failed`` and why, and the sweep ends with that line
  as its error;
- SIGINT or SIGTERM: no new job starts, the workers kill their kernels and exit, the interrupted runs' folders are
  removed (the previous ones put back; on a Dask cluster, by the next sweep), ``sweep.json`` says ``interrupted``,
  and the sweep exits (130 or 143)
  within a few seconds; a second SIGINT exits at once after SIGKILLing every worker and kernel, leaving the
  interrupted folders marked ``.running`` for the next sweep to remove;
- the sweep itself is killed (SIGKILL): its workers notice and exit (see :mod:`lfd.sweep.worker`), the lock
  dies with it, ``sweep.json`` still says ``running`` (which a reader without the lock's holder alive takes for
  "stopped"), and the next sweep takes the stale lock over and cleans up.

Every sweep first removes what an earlier one left unfinished (:func:`lfd.sweep.job.clean_interrupted`), so a run
folder is complete, failed with its reason, or being executed right now. Within a run, the notebooks whose stage
key is unchanged are copied from its previous folder (or, for a shared stage, from any complete one in
``_cache``) instead of executed (:mod:`lfd.sweep.reuse`). :func:`collect_garbage` (``lfd sweep --gc``) removes the
``_cache`` entries the sweep file no longer uses.

The exit status of ``lfd sweep`` is the number of failed runs (capped at 125).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

from lfd.io import atomic_write_text
from lfd.optional import require
from lfd.sweep import provenance
from lfd.sweep.cluster import DaskPool
from lfd.sweep.job import clean_interrupted, fail_job, is_complete, remove_folder
from lfd.sweep.layout import CACHE_DIR, SWEEP_FILE, try_status
from lfd.sweep.lock import SweepLock
from lfd.sweep.report import write_report
from lfd.sweep.spec import SweepError, load_sweep
from lfd.sweep.worker import LocalPool

__all__ = ["run_sweep", "SweepInterrupted", "SweepFailed", "collect_garbage"]

#: How long the workers get to stop on the first SIGINT/SIGTERM before they are SIGKILLed [s].
STOP_GRACE = 3.0


class SweepFailed(SweepError):
    """The sweep stopped because its jobs could not write their folders (one line: where and why)."""


class SweepInterrupted(KeyboardInterrupt):
    """The sweep stopped on a signal; ``signum`` is the signal (the CLI exits with ``128 + signum``)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _stage_dir_name(key: str, params: dict) -> str:
    parts = [str(params[k]) for k in ("task",) if k in params]
    if "seed" in params:
        parts.append(f"s{params['seed']}")
    return "-".join(parts + [key])


def _check_kernel(name: str) -> None:
    _module = require("jupyter_client.kernelspec")
    KernelSpecManager, NoSuchKernel = _module.KernelSpecManager, _module.NoSuchKernel

    try:
        KernelSpecManager().get_kernel_spec(name)
    except NoSuchKernel:
        raise SweepError(
            f"Jupyter kernel {name!r} is not registered; run the set-up command "
            f"`{sys.executable} -m ipykernel install --sys-prefix --name {name}`"
        ) from None


def _clean_stale(sweep_dir: Path) -> None:
    """Remove what an earlier sweep left unfinished: interrupted run and stage folders (the previous ones put back)
    and temporary folders (safe: this sweep holds the lock)."""
    for d in (sweep_dir, sweep_dir / CACHE_DIR):
        clean_interrupted(d)


def _folder_size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink())


def collect_garbage(sweep_file: str | os.PathLike, *, results_root: str | os.PathLike | None = None) -> dict:
    """Remove the ``_cache`` entries of a sweep folder that its sweep file's grid no longer uses (older keys: code,
    parameters or versions that changed), and what an interrupted sweep left; under the folder's lock.

    Returns
    -------
    dict
        JSON-ready: ``sweep`` (the folder), ``removed`` (folder names), ``kept`` (how many entries are in use),
        ``freed_bytes``.
    """
    sweep = load_sweep(sweep_file, results_root=results_root)
    sweep_dir = sweep.directory
    cache = sweep_dir / CACHE_DIR
    if not sweep_dir.is_dir():
        raise SweepError(f"{sweep_dir}: no such sweep folder (nothing to collect)")
    used = {_stage_dir_name(key, params) for key, params in sweep.shared_stages.items()}
    removed, freed = [], 0
    with SweepLock(sweep_dir, command=provenance.command_line()):
        _clean_stale(sweep_dir)
        for entry in sorted(cache.iterdir()) if cache.is_dir() else []:
            if entry.is_dir() and entry.name not in used:
                freed += _folder_size(entry)
                remove_folder(entry)
                removed.append(entry.name)
    return {
        "sweep": str(sweep_dir),
        "removed": removed,
        "kept": len(used & {p.name for p in cache.iterdir()}) if cache.is_dir() else 0,
        "freed_bytes": freed,
    }


class Signals:
    """SIGINT/SIGTERM while the sweep executes: the first raises :class:`SweepInterrupted` in the main loop,
    a second SIGINT during the stop kills everything and exits at once.

    With ``ignore_after_interrupt`` (a process that exits once the sweep is interrupted: the CLI), the handlers
    are not restored after an interrupt but set to ignore: a second Ctrl-C that arrives after a fast stop
    finished would otherwise hit Python's default handler and turn exit status 130 into a KeyboardInterrupt."""

    def __init__(self, on_second, ignore_after_interrupt: bool = False):
        self.on_second = on_second
        self.ignore_after_interrupt = ignore_after_interrupt
        self.received: list[int] = []
        self.previous = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self.previous[signum] = signal.signal(signum, self._handle)
        return self

    def _handle(self, signum, frame):
        self.received.append(signum)
        if len(self.received) == 1:
            raise SweepInterrupted(signum)
        if signum == signal.SIGINT:
            self.on_second()

    def __exit__(self, *exc):
        keep_ignoring = self.ignore_after_interrupt and bool(self.received)
        for signum, handler in self.previous.items():
            signal.signal(signum, signal.SIG_IGN if keep_ignoring else handler)


def run_sweep(
    sweep_file: str | os.PathLike,
    *,
    jobs: int = 2,
    scheduler=None,
    results_root: str | os.PathLike | None = None,
    progress: bool = True,
    report: bool = True,
    exit_after_interrupt: bool = False,
) -> int:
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
        Write the report (:func:`~lfd.sweep.report.write_report`) when done.
    exit_after_interrupt : bool
        The caller exits once this raises :class:`SweepInterrupted` (the CLI): SIGINT and SIGTERM stay ignored
        after an interrupt instead of getting their previous handlers back.

    Returns
    -------
    int
        The number of failed runs (0 when all are complete).

    Raises
    ------
    SweepError
        A bad sweep file, a missing kernel, or a folder locked by another sweep (one line each).
    SweepFailed
        A job could not write its folder (a full disk): the sweep stopped (``sweep.json`` says so).
    OSError
        The sweep's own files cannot be written; the folders it created are removed if they hold nothing.
    SweepInterrupted
        On SIGINT or SIGTERM, once the workers and kernels are gone.
    """
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise SweepError(f"jobs must be a whole number >= 1, got {jobs!r}")
    sweep = load_sweep(sweep_file, results_root=results_root)
    _check_kernel(sweep.kernel)
    sweep_dir = sweep.directory
    command = provenance.command_line()
    first_new = _first_missing(sweep_dir)
    try:
        with SweepLock(sweep_dir, command=command) as lock:
            _clean_stale(sweep_dir)
            return _run_locked(sweep, sweep_dir, jobs, scheduler, progress, report, command, lock, exit_after_interrupt)
    except BaseException:
        if first_new is not None:
            _remove_empty(first_new)  # a sweep that failed before it wrote anything leaves no folder behind
        raise


def _first_missing(path: Path) -> Path | None:
    """The topmost folder of ``path`` that does not exist yet (None: it exists)."""
    if path.exists():
        return None
    while not path.parent.exists() and path.parent != path:
        path = path.parent
    return path


def _remove_empty(folder: Path) -> None:
    """Remove ``folder`` and the folders in it if none of them holds a file."""
    if not folder.is_dir() or any(p.is_file() or p.is_symlink() for p in folder.rglob("*")):
        return
    shutil.rmtree(folder, ignore_errors=True)


def _write_info(sweep_dir: Path, info: dict) -> None:
    atomic_write_text(sweep_dir / SWEEP_FILE, json.dumps(info, indent=2, sort_keys=True, default=str) + "\n")


def _try_write_info(sweep_dir: Path, info: dict) -> None:
    """``sweep.json`` when the sweep stops on an error: written if it can be (a full disk may refuse even that;
    then the ``running`` it says, with no sweep holding the lock, reads as stopped)."""
    try:
        _write_info(sweep_dir, info)
    except OSError:
        pass


def _run_locked(
    sweep,
    sweep_dir: Path,
    jobs: int,
    scheduler,
    progress: bool,
    report: bool,
    command: str,
    lock: SweepLock,
    exit_after_interrupt: bool,
) -> int:
    tqdm = require("tqdm").tqdm

    t0 = time.perf_counter()
    started = provenance.now()
    git = provenance.git_state()
    # One BLAS thread per kernel: the matrices are small (D <= 10), and multithreaded BLAS on cores that other
    # runs keep busy spins and slows EM by an order of magnitude (measured: 1.3 s against 0.1 s for one CV fit).
    threads = 1
    info = {
        "name": sweep.name,
        "source": sweep.source,
        "jobs": jobs,
        "runs": len(sweep.runs),
        "run_names": [r.name for r in sweep.runs],
        "kernel": sweep.kernel,
        "reuse_kernel": sweep.reuse_kernel,
        "grid": sweep.grid,
        "grid_axes": list(sweep.grid),
        "report": sweep.report.to_json(),
        "started": started,
        "command": command,
        "git": git,
        "state": "running",
    }
    # Written first, so that a report made while (or after) this sweep runs knows the current grid.
    _write_info(sweep_dir, info)

    def job_for(
        final: Path,
        kind: str,
        params: dict,
        notebooks,
        key: str,
        label: str,
        stage_keys: dict,
        copy_from=None,
        shared_name=None,
    ) -> dict:
        return {
            "kind": kind,
            "final_dir": str(final),
            "label": label,
            "key": key,
            "parameters": params,
            "kernel": sweep.kernel,
            "timeout": sweep.timeout,
            "reuse_kernel": sweep.reuse_kernel,
            "threads": threads,
            "copy_from": copy_from,
            "shared_name": shared_name,
            "reuse_from": [],
            "git": git,
            "command": command,
            "notebooks": [
                {
                    "name": s.name,
                    "path": str(s.path),
                    "parameters": sweep.notebook_parameters_for(s, params, str(final), label),
                    "stage_key": stage_keys.get(s.name, ""),
                }
                for s in notebooks
            ],
        }

    shared_specs = [s for s in sweep.notebooks if s.name in sweep.shared]
    run_specs = [s for s in sweep.notebooks if s.name not in sweep.shared]
    stage_jobs: dict[str, dict] = {}
    stage_done: set[str] = set()
    for key, params in sweep.shared_stages.items():
        name = _stage_dir_name(key, params)
        final = sweep_dir / CACHE_DIR / name
        stage_jobs[key] = job_for(
            final,
            "shared",
            params,
            shared_specs,
            key,
            f"{sweep.name}/{CACHE_DIR}/{name}",
            sweep.shared_stage_keys.get(key, {}),
        )
        if is_complete(final, key):
            stage_done.add(key)
    # A shared stage to execute may copy notebooks from any folder of the cache that no job of this sweep touches.
    executing = {Path(stage_jobs[k]["final_dir"]).name for k in stage_jobs if k not in stage_done}
    cache_dir = sweep_dir / CACHE_DIR
    cached = [str(p) for p in sorted(cache_dir.iterdir()) if p.name not in executing] if cache_dir.is_dir() else []
    for key in stage_jobs:
        stage_jobs[key]["reuse_from"] = cached
    run_jobs = []
    n_skipped = 0
    for run in sweep.runs:
        final = sweep_dir / run.name
        if is_complete(final, run.key):
            n_skipped += 1
            continue
        copy_from = shared_name = None
        if run.shared_key is not None:
            copy_from = stage_jobs[run.shared_key]["final_dir"]
            shared_name = Path(copy_from).name
        job = job_for(
            final,
            "run",
            run.parameters,
            run_specs,
            run.key,
            f"{sweep.name}/{run.name}",
            run.stage_keys,
            copy_from,
            shared_name,
        )
        job["shared_key"] = run.shared_key
        # Longest first (by the time this run took when it last executed, if it did), so that a long run does
        # not start last and leave the other workers idle; otherwise the sweep file's order.
        previous = try_status(final) or {}
        job["order"] = (-float((previous.get("timing") or {}).get("total") or 0.0), len(run_jobs))
        run_jobs.append(job)
    needed = {j["shared_key"] for j in run_jobs if j["shared_key"] is not None}

    # Runs wait for their shared stage. Every shared stage is submitted before any run: they are short and each
    # one unblocks several runs, so all runs are available early and the long ones can go first.
    waiting = [j for j in run_jobs if j["shared_key"] is not None and j["shared_key"] not in stage_done]
    ready = [stage_jobs[k] for k in stage_jobs if k in needed and k not in stage_done]
    ready += sorted(
        (j for j in run_jobs if j["shared_key"] is None or j["shared_key"] in stage_done), key=lambda j: j["order"]
    )
    results, failed = [], []
    fatal: str | None = None  # a job could not write its folder: start no more
    bar = tqdm(
        total=len(sweep.runs),
        initial=n_skipped,
        desc=f"sweep {sweep.name}",
        unit="run",
        disable=not progress,
        file=sys.stderr,
        dynamic_ncols=True,
    )
    if scheduler is not None:
        pool = DaskPool(scheduler, jobs)
    else:
        pool = LocalPool(jobs)

    def hard_stop():
        pool.kill()
        lock.release()
        print(f"sweep {sweep.name}: interrupted again, stopped at once", file=sys.stderr)
        os._exit(130)

    def stopped(state: str, **extra) -> dict:
        return {
            **info,
            "state": state,
            "finished": provenance.now(),
            "wall_seconds": time.perf_counter() - t0,
            "executed": sum(1 for r in results if r["kind"] == "run"),
            "failed": len(failed),
            **extra,
        }

    try:
        with Signals(hard_stop, ignore_after_interrupt=exit_after_interrupt):
            try:
                while ready or pool.busy:
                    while ready and pool.has_room() and fatal is None:
                        pool.submit(ready.pop(0))
                    for job, res in pool.wait(0.25):
                        results.append(res)
                        err = res.get("error") or {}
                        if err.get("fatal") and fatal is None:
                            fatal = err["fatal"]
                            ready, waiting = [], []  # the disk (or folder) refuses every job: stop here
                        if job["kind"] == "shared":
                            mine = [j for j in waiting if j["shared_key"] == job["key"]]
                            waiting = [j for j in waiting if j["shared_key"] != job["key"]]
                            if res["status"] == "complete":
                                n_stages = sum(1 for j in ready if j["kind"] == "shared")
                                ready = ready[:n_stages] + sorted(ready[n_stages:] + mine, key=lambda j: j["order"])
                            else:
                                for j in mine:
                                    r = fail_job(
                                        j,
                                        {
                                            "notebook": err.get("notebook"),
                                            "cell": err.get("cell"),
                                            "ename": "SharedStageFailed",
                                            "evalue": f"shared stage {Path(job['final_dir']).name} failed: "
                                            f"{err.get('ename')}: {err.get('evalue')}",
                                            "traceback": "",
                                        },
                                        clear=True,
                                    )
                                    results.append(r)
                                    failed.append(r)
                                    bar.update(1)
                        else:
                            if res["status"] != "complete":
                                failed.append(res)
                            bar.update(1)
                        bar.set_postfix(failed=len(failed), refresh=False)
            except SweepInterrupted as exc:
                bar.close()
                name = signal.Signals(exc.signum).name
                print(
                    f"sweep {sweep.name}: {name}: stopping {pool.busy} running job(s) (again to stop at once); "
                    f"run the same command to resume",
                    file=sys.stderr,
                )
                pool.stop(STOP_GRACE)
                if scheduler is None:  # the workers are gone; a Dask task may still write until it sees the stop
                    _clean_stale(sweep_dir)
                _try_write_info(sweep_dir, stopped("interrupted", error=f"stopped by {name}"))
                raise
            except BaseException as exc:
                pool.stop(STOP_GRACE)
                if scheduler is None:
                    _clean_stale(sweep_dir)
                _try_write_info(sweep_dir, stopped("failed", error=f"{type(exc).__name__}: {exc}"))
                raise
    finally:
        bar.close()
        pool.close()
    wall = time.perf_counter() - t0
    for res in failed:
        err = res.get("error") or {}
        if err.get("fatal"):
            continue  # said once, as the sweep's error
        where = f"{err.get('notebook')} cell {err.get('cell')}" if err.get("notebook") else "runner"
        print(
            f"run {res['name']} failed in {where}: {err.get('ename')}: {err.get('evalue')} "
            f"(see {sweep_dir / res['name']})",
            file=sys.stderr,
        )
    _clean_stale(sweep_dir)
    counts = {
        "wall_seconds": wall,
        "cpu_seconds": provenance.cpu_seconds(),
        "machine": provenance.machine(),
        "executor": pool.description,
        "skipped": n_skipped,
        "executed": sum(1 for r in results if r["kind"] == "run"),
        "shared_executed": sum(1 for r in results if r["kind"] == "shared"),
        "stages_executed": sum(int(r.get("stages_executed") or 0) for r in results),
        "stages_reused": sum(int(r.get("stages_reused") or 0) for r in results),
        "failed": len(failed),
        "finished": provenance.now(),
    }
    if fatal is not None:
        done = sum(1 for r in sweep.runs if is_complete(sweep_dir / r.name, r.key))
        line = f"{fatal} (the sweep stopped: {done} of {len(sweep.runs)} runs complete; run the same command to resume)"
        _try_write_info(sweep_dir, {**info, **counts, "state": "failed", "error": line})
        raise SweepFailed(line)
    info.update({**counts, "state": "finished"})
    _write_info(sweep_dir, info)
    if report:
        write_report(sweep_dir)
    return len(failed)
