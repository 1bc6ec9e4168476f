"""One job of a sweep, executed where a worker runs it: a run's (or shared stage's) notebooks in one folder.

A job executes in its final folder (so the notebooks print and record where their outputs really are), which it
clears first. Its ``run.json`` is written last, atomically, with the list of outputs and their sizes: a folder
without it, with a status other than complete, with another key, with an output missing or an unreadable
``metrics.json`` is not complete, and the next sweep redoes it.

The notebooks run under papermill in one Jupyter kernel the job starts itself (or one per notebook when
``reuse_kernel`` is false); between notebooks the namespace is reset and the execution counter restarted, so every
executed notebook numbers its cells from 1.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import signal
import socket
import sys
import threading
import time
import uuid
from pathlib import Path

from lfd.io import atomic_write_text
from lfd.optional import require
from lfd.sweep import provenance
from lfd.sweep.layout import METRICS_FILE, PARAMETERS_FILE, STATUS_FILE, TMP_PREFIX, try_status
from lfd.viz import recording as record

__all__ = ["execute_job", "write_failed", "is_complete", "clear_folder"]

_ENGINE_NAME = "lfd-shared-kernel"
_NOT_IMPORTED = (STATUS_FILE, PARAMETERS_FILE, "kernel.log")


def is_complete(path: Path, key: str) -> bool:
    """Whether ``path`` holds a complete run for ``key`` with every output it listed and a readable
    ``metrics.json`` (when it wrote one).

    Outputs are checked for existence, not size: opening an executed notebook in JupyterLab rewrites it, and that
    must not make a sweep redo the run.
    """
    st = try_status(path)
    if not st or st.get("status") != "complete" or st.get("key") != key:
        return False
    outputs = st.get("outputs")
    if not isinstance(outputs, dict) or not all(isinstance(rel, str) and (path / rel).is_file() for rel in outputs):
        return False
    if METRICS_FILE in outputs:
        try:
            return isinstance(json.loads((path / METRICS_FILE).read_text()), dict)
        except (OSError, ValueError):
            return False
    return True


def clear_folder(final: Path) -> None:
    """Make ``final`` an empty folder: an old one is renamed aside first (so no half-deleted run is ever seen
    under its name) and then deleted."""
    if final.exists() or final.is_symlink():
        old = final.with_name(f"{TMP_PREFIX}old-{final.name}-{uuid.uuid4().hex[:8]}")
        os.replace(final, old)
        shutil.rmtree(old, ignore_errors=True)
    final.mkdir(parents=True)


def _outputs(folder: Path) -> dict:
    return {
        str(p.relative_to(folder)): p.stat().st_size
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != STATUS_FILE
    }


def _import_shared(src: Path, dst: Path, run_name: str) -> None:
    """Copy a shared stage's outputs into a run folder: recordings re-stamped with the run's recording id."""

    for item in src.rglob("*"):
        rel = item.relative_to(src)
        if item.is_dir() or rel.name in _NOT_IMPORTED or rel.name.startswith("."):
            continue
        target = dst / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        if item.suffix == ".rrd":
            record.restamp(item, target, run_name)
        elif item.suffix == ".npz":
            try:
                os.link(item, target)  # data files are never modified in place: a hard link is a copy
            except OSError:
                shutil.copy2(item, target)
        else:
            shutil.copy2(item, target)


def _register_engine():
    PapermillNotebookClient = require("papermill.clientwrap").PapermillNotebookClient
    _module = require("papermill.engines")
    NBClientEngine, papermill_engines = _module.NBClientEngine, _module.papermill_engines
    logger = require("papermill.log").logger

    class SharedKernelEngine(NBClientEngine):
        """Papermill's nbclient engine on a kernel the job started (and owns) itself."""

        @classmethod
        def execute_managed_notebook(
            cls,
            nb_man,
            kernel_name,
            log_output=False,
            stdout_file=None,
            stderr_file=None,
            start_timeout=60,
            execution_timeout=None,
            km=None,
            kc=None,
            **kwargs,
        ):
            client = PapermillNotebookClient(
                nb_man,
                km=km,
                timeout=execution_timeout,
                startup_timeout=start_timeout,
                kernel_name=kernel_name,
                log=logger,
                log_output=log_output,
                stdout_file=stdout_file,
                stderr_file=stderr_file,
            )
            client.kc = kc
            return client.execute()

    papermill_engines.register(_ENGINE_NAME, SharedKernelEngine)


class Kernel:
    """A Jupyter kernel started in ``cwd`` and the client that talks to it; ``on_start`` is called with its PID
    as soon as the process exists (before the wait for readiness, which can take seconds).

    The kernel runs in a session of its own (jupyter_client starts it so); it exits by itself within a second
    when the process that started it dies (ipykernel's parent poller), and :meth:`shutdown` or :meth:`kill`
    stop it before that.
    """

    def __init__(
        self,
        name: str,
        cwd: Path,
        threads: int | None,
        start_timeout: float = 120,
        log: Path | None = None,
        on_start=None,
    ):
        AsyncKernelManager = require("jupyter_client").AsyncKernelManager
        run_sync = require("jupyter_core.utils").run_sync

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
        if on_start is not None:
            on_start(self.pid)  # before the (slow) wait for readiness: from now on it can be killed
        self.kc = self.km.client()
        self.kc.start_channels()
        try:
            run_sync(self.kc.wait_for_ready)(timeout=start_timeout)
        except BaseException:
            self.shutdown()
            raise

    @property
    def pid(self) -> int | None:
        process = getattr(self.km.provisioner, "process", None)
        return getattr(process, "pid", None)

    def reset(self) -> None:
        """Clear the user namespace, close figures and restart the cell counter: the next notebook starts clean
        (its cells numbered from 1) but imports stay warm."""
        code = (
            "import sys as _s\n"
            "_p = _s.modules.get('matplotlib.pyplot')\n"
            "_p is not None and _p.close('all')\n"
            "get_ipython().run_line_magic('reset', '-f')\n"
            "get_ipython().execution_count = 1\n"
        )
        reply = self._run_sync(self.kc.execute_interactive)(
            code, store_history=False, timeout=60, output_hook=lambda msg: None
        )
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
            self.kill()
        if self._log is not None:
            self._log.close()

    def kill(self) -> None:
        """SIGKILL the kernel's process group at once (safe from a signal handler)."""
        kill_group(self.pid)


def kill_group(pid: int | None) -> None:
    """SIGKILL the process group led by ``pid`` (a kernel: jupyter_client starts it as a session leader)."""

    if not pid:
        return
    try:
        os.killpg(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def _strip_ansi(text: str) -> str:
    return re.sub(r"\x1b\[[0-9;]*m", "", text)


def _error(notebook, cell, exc: BaseException) -> dict:
    text = _strip_ansi(str(exc)).strip()
    # nbclient's timeout message starts with a rule of dashes; the line that says what happened is the last.
    lines = [ln for ln in text.splitlines() if ln.strip() and not set(ln.strip()) <= set("-")]
    return {
        "notebook": notebook,
        "cell": cell,
        "ename": type(exc).__name__,
        "evalue": lines[-1] if lines else "",
        "traceback": "",
    }


def _write_status(
    folder: Path, job: dict, error: dict | None, timing: dict, started: str, environment: dict | None
) -> dict:
    status = {
        "status": "failed" if error else "complete",
        "kind": job["kind"],
        "name": folder.name,
        "label": job["label"],
        "key": job["key"],
        "shared": job.get("shared_name"),
        "error": error,
        "timing": timing,
        "kernel": job["kernel"],
        "reuse_kernel": job["reuse_kernel"],
        "notebooks": [nb["name"] for nb in job["notebooks"]],
        "host": socket.gethostname(),
        "provenance": {
            "git": job.get("git", {"commit": "unknown", "dirty": "unknown"}),
            **(environment or {}),
            "started": started,
            "finished": provenance.now(),
            "command": job.get("command", ""),
        },
    }
    atomic_write_text(folder / PARAMETERS_FILE, json.dumps(job["parameters"], indent=2, sort_keys=True) + "\n")
    status["outputs"] = _outputs(folder)
    atomic_write_text(folder / STATUS_FILE, json.dumps(status, indent=2, sort_keys=True, default=str) + "\n")
    return {"name": folder.name, "kind": job["kind"], "status": status["status"], "error": error, "timing": timing}


def execute_job(job: dict, on_kernel=None) -> dict:
    """Run one job's notebooks in its folder; returns ``{"name", "kind", "status", "error", "timing"}``.

    Parameters
    ----------
    job : dict
        Built by the runner: ``final_dir``, ``notebooks`` (name, path, parameters), ``kernel``, ``timeout``, ...
    on_kernel : callable, optional
        Called with the PID of each kernel the job starts (the local worker tells its parent, which kills the
        kernel should the worker die), and with None when it is gone.
    """
    # papermill imports nbformat, which imports jsonschema, which compiles ~40 grammars of the optional IRI
    # checker rfc3987_syntax at import (measured: 2.1-2.5 s of CPU per worker process against 0.6-0.7 s without
    # it, on this 2-core machine). Notebook validation uses no IRI format; a None entry makes that import fail
    # fast. Workers (local or Dask) are the only processes that execute jobs.
    sys.modules.setdefault("rfc3987_syntax", None)
    pm = require("papermill")
    PapermillExecutionError = require("papermill.exceptions").PapermillExecutionError

    # Papermill cannot parse union annotations (``k: int | str``) and warns about every such parameter; the
    # runner has already checked each parameter against the notebook's own declaration.
    logging.getLogger("papermill").setLevel(logging.ERROR)
    started = provenance.now()
    t_start = time.perf_counter()
    final = Path(job["final_dir"])
    clear_folder(final)
    timing: dict = {"notebooks": {}}
    error = None
    kernel = None
    kernel_pid: list[int | None] = [None]

    def started_kernel(pid):
        kernel_pid[0] = pid
        if on_kernel is not None:
            on_kernel(pid)

    watch = _StopWatch(job.get("stop_event"), kernel_pid)
    try:
        if job.get("copy_from"):
            t = time.perf_counter()
            _import_shared(Path(job["copy_from"]), final, job["label"])
            timing["import_shared"] = time.perf_counter() - t
        _register_engine()
        for nb in job["notebooks"]:
            if watch.stopped:
                break
            t = time.perf_counter()
            if kernel is None or not job["reuse_kernel"]:
                if kernel is not None:
                    kernel.shutdown()
                kernel = Kernel(
                    job["kernel"], final, job.get("threads"), log=final / "kernel.log", on_start=started_kernel
                )
                timing["kernel_start"] = timing.get("kernel_start", 0.0) + time.perf_counter() - t
            else:
                kernel.reset()
            t = time.perf_counter()
            try:
                pm.execute_notebook(
                    nb["path"],
                    str(final / f"{nb['name']}.ipynb"),
                    parameters=nb["parameters"],
                    engine_name=_ENGINE_NAME,
                    kernel_name=job["kernel"],
                    km=kernel.km,
                    kc=kernel.kc,
                    progress_bar=False,
                    execution_timeout=job["timeout"],
                )
            except PapermillExecutionError as exc:
                error = {
                    "notebook": nb["name"],
                    "cell": exc.cell_index,
                    "ename": exc.ename,
                    "evalue": _strip_ansi(str(exc.evalue)),
                    "traceback": _strip_ansi("\n".join(exc.traceback)),
                }
            except Exception as exc:  # timeouts, a dead kernel: the run fails, the sweep goes on
                error = _error(nb["name"], None, exc)
            timing["notebooks"][nb["name"]] = time.perf_counter() - t
            if error:
                break
    except Exception as exc:
        error = _error(None, None, exc)
    finally:
        watch.close()
        if kernel is not None:
            kernel.shutdown()
            if on_kernel is not None:
                on_kernel(None)
    timing["total"] = time.perf_counter() - t_start
    if watch.stopped:
        # Like a local run stopped by Ctrl-C: no status, so the next sweep redoes it.
        return {
            "name": final.name,
            "kind": job["kind"],
            "status": "failed",
            "timing": timing,
            "error": {
                "notebook": None,
                "cell": None,
                "ename": "SweepInterrupted",
                "evalue": "the sweep was interrupted",
                "traceback": "",
            },
        }
    return _write_status(final, job, error, timing, started, provenance.environment())


class _StopWatch:
    """On a Dask worker: kill the job's kernel when the sweep sets its stop event (Dask cannot interrupt a
    running task; without this, an interrupted sweep's notebooks would run on to their end)."""

    def __init__(self, name: str | None, kernel_pid: list):
        self.stopped = False
        self._done = threading.Event()
        self._lock = threading.Lock()  # ``stopped`` is final once close() returns
        self._thread = None
        if not name:
            return
        _module = require("distributed")
        Event, get_client = _module.Event, _module.get_client

        client = get_client()  # in the task's thread, where it finds the worker's client

        def watch():
            try:
                event = Event(name, client=client)
            except Exception:
                return
            while True:
                if self._done.is_set():
                    return
                try:
                    if event.wait(timeout=1.0):
                        break
                except Exception:  # the scheduler is gone: nothing to wait for
                    return
            with self._lock:
                if self._done.is_set():
                    return
                self.stopped = True
            while not self._done.is_set():  # a kernel still starting gets its PID known a moment later
                kill_group(kernel_pid[0])
                self._done.wait(0.2)

        self._thread = threading.Thread(target=watch, name="lfd-stop-watch", daemon=True)
        self._thread.start()

    def close(self) -> None:
        with self._lock:
            self._done.set()


def write_failed(job: dict, error: dict, *, clear: bool = True) -> dict:
    """Mark a job failed without executing it: its shared stage failed (``clear``: its folder is emptied first),
    or its worker died mid-run (the partial outputs are kept to look at)."""
    final = Path(job["final_dir"])
    if clear or not final.is_dir():
        clear_folder(final)
    now = provenance.now()
    return _write_status(final, job, error, {"notebooks": {}, "total": 0.0}, now, None)
