"""One job of a sweep, executed where a worker runs it: a run's (or shared stage's) notebooks in one folder.

A job executes in its final folder (so the notebooks print and record where their outputs really are). It sets
the previous folder of the run aside first (``.tmp-prev-<run>-<hex>``), makes a new one marked ``.running``, and
goes through the notebooks in order: a notebook whose stage key matches an earlier execution (the previous
folder's, or for a shared stage any complete one of the sweep's cache) is copied from there, the others are
executed (:mod:`lfd.sweep.reuse`). Its ``run.json`` is written last, atomically, with the list of outputs and their
sizes and the stages; then the marker and the previous folder go. A folder without it, with a status other than
complete, with another key, with an output missing or an unusable ``metrics.json`` is not complete, and the next
sweep redoes it.

Whatever goes wrong outside the notebooks fails the job alone (:func:`run_job`): its status says why, or, when not
even that can be written (a full disk), the new folder is removed and the previous one put back. A run folder is
therefore complete, failed with its reason, or marked ``.running`` (being executed, or interrupted: the next
sweep removes it), never half-written without saying so.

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

from lfd.io import atomic_write_text, describe_os_error
from lfd.optional import require
from lfd.sweep import provenance
from lfd.sweep.layout import (
    METRICS_FILE,
    PARAMETERS_FILE,
    PREV_PREFIX,
    RUNNING_FILE,
    STATUS_FILE,
    TMP_PREFIX,
    metrics_problem,
    try_status,
)
from lfd.sweep.reuse import (
    changes,
    copy_stage,
    find_stage,
    input_digest,
    metrics_sections,
    snapshot,
    stage_key,
    stage_sources,
)
from lfd.viz import recording as record

__all__ = [
    "execute_job",
    "run_job",
    "fail_job",
    "write_failed",
    "is_complete",
    "clear_folder",
    "remove_folder",
    "put_back_previous",
    "clean_interrupted",
    "run_notebook",
    "Kernel",
]

_ENGINE_NAME = "lfd-shared-kernel"
_NOT_IMPORTED = (STATUS_FILE, PARAMETERS_FILE, RUNNING_FILE, "kernel.log")


def is_complete(path: Path, key: str) -> bool:
    """Whether ``path`` holds a complete run for ``key`` (not marked ``.running``) with every output it listed
    and usable metrics (:func:`lfd.sweep.layout.metrics_problem`; when it wrote a ``metrics.json``).

    Outputs are checked for existence, not size: opening an executed notebook in JupyterLab rewrites it, and that
    must not make a sweep redo the run.
    """
    st = try_status(path)
    if not st or st.get("status") != "complete" or st.get("key") != key or (path / RUNNING_FILE).exists():
        return False
    outputs = st.get("outputs")
    if not isinstance(outputs, dict) or not all(isinstance(rel, str) and (path / rel).is_file() for rel in outputs):
        return False
    if METRICS_FILE in outputs:
        try:
            return metrics_problem(json.loads((path / METRICS_FILE).read_text())) is None
        except (OSError, ValueError):
            return False
    return True


def remove_folder(folder: Path) -> None:
    """Delete ``folder``: renamed aside first (so no half-deleted run is ever seen under its name), then deleted."""
    if folder.exists() or folder.is_symlink():
        old = folder.with_name(f"{TMP_PREFIX}old-{folder.name}-{uuid.uuid4().hex[:8]}")
        os.replace(folder, old)
        shutil.rmtree(old, ignore_errors=True)


def clear_folder(final: Path) -> None:
    """Make ``final`` an empty folder (see :func:`remove_folder`)."""
    remove_folder(final)
    final.mkdir(parents=True)


def _set_previous_aside(final: Path) -> Path | None:
    """Rename the run's previous folder to ``.tmp-prev-<run>-<hex>`` (None if there is none)."""
    if not (final.exists() or final.is_symlink()):
        return None
    prev = final.with_name(f"{PREV_PREFIX}{final.name}-{uuid.uuid4().hex[:8]}")
    os.replace(final, prev)
    return prev


def _previous(final: Path) -> list[Path]:
    return sorted(final.parent.glob(f"{PREV_PREFIX}{_glob_escape(final.name)}-*"))


def _glob_escape(name: str) -> str:
    return "".join(f"[{c}]" if c in "*?[" else c for c in name)


def put_back_previous(final: Path) -> None:
    """Undo a job that could not finish: remove its folder ``final`` unless it holds a status, and rename the
    previous folder set aside for it back into place."""
    if final.exists() and (try_status(final) is None or (final / RUNNING_FILE).exists()):
        remove_folder(final)
    for prev in _previous(final):
        if not final.exists():
            os.replace(prev, final)
        else:
            remove_folder(prev)


def clean_interrupted(folder: Path) -> None:
    """In a sweep's folder (or its ``_cache``), whose lock this process holds: remove every folder a job left
    marked ``.running`` (interrupted) and put back the previous folder it had set aside; then remove every other
    temporary folder (``.tmp-*``)."""
    if not folder.is_dir():
        return
    for child in sorted(folder.iterdir()):
        if not child.name.startswith(TMP_PREFIX) and (child / RUNNING_FILE).exists():
            put_back_previous(child)
    for prev in sorted(folder.glob(f"{PREV_PREFIX}*")):
        name = prev.name[len(PREV_PREFIX) :].rsplit("-", 1)[0]
        if prev.exists() and name:
            put_back_previous(folder / name)
    for tmp in folder.glob(f"{TMP_PREFIX}*"):
        shutil.rmtree(tmp, ignore_errors=True)


def _outputs(folder: Path) -> dict:
    return {
        str(p.relative_to(folder)): p.stat().st_size
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name not in (STATUS_FILE, RUNNING_FILE)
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
    folder: Path,
    job: dict,
    error: dict | None,
    timing: dict,
    started: str,
    environment: dict | None,
    stages: list[dict] | None = None,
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
    if stages is not None:
        status["stages"] = stages
    atomic_write_text(folder / PARAMETERS_FILE, json.dumps(job["parameters"], indent=2, sort_keys=True) + "\n")
    status["outputs"] = _outputs(folder)
    atomic_write_text(folder / STATUS_FILE, json.dumps(status, indent=2, sort_keys=True, default=str) + "\n")
    (folder / RUNNING_FILE).unlink(missing_ok=True)
    return {
        "name": folder.name,
        "kind": job["kind"],
        "status": status["status"],
        "error": error,
        "timing": timing,
        "stages_executed": sum(1 for st in stages or () if not st.get("reused")),
        "stages_reused": sum(1 for st in stages or () if st.get("reused")),
    }


def run_notebook(nb: dict, folder: Path, kernel: Kernel, job: dict) -> dict | None:
    """Execute one notebook of a job with papermill on ``kernel``, its output notebook into ``folder``; None, or the
    error (notebook, cell, ename, evalue, traceback) when it failed."""
    pm = require("papermill")
    PapermillExecutionError = require("papermill.exceptions").PapermillExecutionError

    _register_engine()
    try:
        pm.execute_notebook(
            nb["path"],
            str(folder / f"{nb['name']}.ipynb"),
            parameters=nb["parameters"],
            engine_name=_ENGINE_NAME,
            kernel_name=job["kernel"],
            km=kernel.km,
            kc=kernel.kc,
            progress_bar=False,
            execution_timeout=job["timeout"],
        )
    except PapermillExecutionError as exc:
        return {
            "notebook": nb["name"],
            "cell": exc.cell_index,
            "ename": exc.ename,
            "evalue": _strip_ansi(str(exc.evalue)),
            "traceback": _strip_ansi("\n".join(exc.traceback)),
        }
    except Exception as exc:  # timeouts, a dead kernel: the run fails, the sweep goes on
        return _error(nb["name"], None, exc)
    return None


def _begin(final: Path, job: dict) -> Path | None:
    """Set the previous folder aside, make ``final`` and mark it ``.running``; returns the previous folder."""
    prev = _set_previous_aside(final)
    final.mkdir(parents=True)
    atomic_write_text(
        final / RUNNING_FILE,
        json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "started": provenance.now(), "key": job["key"]})
        + "\n",
    )
    return prev


def _read_metrics(folder: Path) -> dict:
    try:
        value = json.loads((folder / METRICS_FILE).read_text())
    except (OSError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


def _bad_metrics(folder: Path) -> dict | None:
    """The job's error when the notebooks wrote a ``metrics.json`` that is not usable (unreadable, not an object,
    NaN or infinite values, no number); None when they wrote none or a good one."""
    path = folder / METRICS_FILE
    if not path.exists():
        return None
    try:
        problem = metrics_problem(json.loads(path.read_text()))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        problem = f"{METRICS_FILE} is not valid JSON ({exc})"
    if problem is None:
        return None
    return {"notebook": None, "cell": None, "ename": "BadMetrics", "evalue": problem, "traceback": ""}


def execute_job(job: dict, on_kernel=None) -> dict:
    """Run one job's notebooks in its folder, reusing the stages it can; returns ``{"name", "kind", "status",
    "error", "timing", "stages_executed", "stages_reused"}``.

    Parameters
    ----------
    job : dict
        Built by the runner: ``final_dir``, ``notebooks`` (name, path, parameters, ``stage_key``: the static part of
        its key), ``reuse_from`` (more folders whose stages may be copied), ``kernel``, ``timeout``, ...
    on_kernel : callable, optional
        Called with the PID of each kernel the job starts (the local worker tells its parent, which kills the
        kernel should the worker die), and with None when it is gone.

    Raises
    ------
    OSError
        The job's own files cannot be written (see :func:`run_job`, which turns that into a failed job).
    """
    # papermill imports nbformat, which imports jsonschema, which compiles ~40 grammars of the optional IRI
    # checker rfc3987_syntax at import (measured: 2.1-2.5 s of CPU per worker process against 0.6-0.7 s without
    # it, on this 2-core machine). Notebook validation uses no IRI format; a None entry makes that import fail
    # fast. Workers (local or Dask) are the only processes that execute jobs.
    sys.modules.setdefault("rfc3987_syntax", None)
    # Papermill cannot parse union annotations (``k: int | str``) and warns about every such parameter; the
    # runner has already checked each parameter against the notebook's own declaration.
    logging.getLogger("papermill").setLevel(logging.ERROR)
    started = provenance.now()
    t_start = time.perf_counter()
    final = Path(job["final_dir"])
    prev = _begin(final, job)
    # The previous execution of this very run first, then the other folders the runner offers (complete shared
    # stages of the sweep); read before anything is copied.
    sources = stage_sources(([prev] if prev is not None else []) + [Path(p) for p in job.get("reuse_from") or ()])
    timing: dict = {"notebooks": {}}
    stages: list[dict] = []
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
        for nb in job["notebooks"]:
            if watch.stopped:
                break
            key = stage_key(nb.get("stage_key", ""), input_digest(final))
            found = find_stage(sources, nb["name"], key)
            if found is not None:
                src, src_status, stage = found
                copy_stage(src, src_status, stage, final, job["label"])
                stages.append({**stage, "key": key, "reused": src_status.get("label") or src.name})
                continue
            before, metrics_before = snapshot(final), _read_metrics(final)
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
            error = run_notebook(nb, final, kernel, job)
            timing["notebooks"][nb["name"]] = time.perf_counter() - t
            if error:
                break
            written, removed = changes(before, snapshot(final))
            stages.append(
                {
                    "notebook": nb["name"],
                    "key": key,
                    "files": written,
                    "removed": removed,
                    "metrics": metrics_sections(metrics_before, final),
                    "reused": None,
                    "seconds": timing["notebooks"][nb["name"]],
                }
            )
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
        # Like a local run stopped by Ctrl-C: no status (the folder stays marked .running), so the next sweep
        # removes it, puts the previous one back and redoes the run.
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
    if error is None:
        error = _bad_metrics(final)
    result = _write_status(final, job, error, timing, started, provenance.environment(), stages)
    if prev is not None:
        remove_folder(prev)
    return result


def run_job(job: dict, on_kernel=None) -> dict:
    """:func:`execute_job`, with whatever goes wrong outside the notebooks (the folder cannot be written, the disk
    is full) failing this job alone (:func:`fail_job`).

    A failure to write is marked ``fatal`` in the result's error, with its one-line description: the runner stops
    starting jobs, which would all fail the same way.
    """
    try:
        return execute_job(job, on_kernel=on_kernel)
    except Exception as exc:
        error = {
            "notebook": None,
            "cell": None,
            "ename": type(exc).__name__,
            "evalue": str(exc).strip().splitlines()[0] if str(exc).strip() else "",
            "traceback": "",
        }
        if isinstance(exc, OSError):
            error["fatal"] = describe_os_error(exc)
            error["evalue"] = error["fatal"]
        return fail_job(job, error)


def fail_job(job: dict, error: dict, *, clear: bool = False) -> dict:
    """:func:`write_failed`; when not even that can be written, the job's folder is removed and the previous one
    put back (:func:`put_back_previous`), and the result says so."""
    try:
        return write_failed(job, error, clear=clear)
    except Exception as exc:
        final = Path(job["final_dir"])
        try:
            put_back_previous(final)
        except OSError:
            pass
        if isinstance(exc, OSError) and "fatal" not in error:
            error = {**error, "fatal": describe_os_error(exc)}
        return {"name": final.name, "kind": job["kind"], "status": "failed", "error": error, "timing": {}}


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
    or its worker died mid-run (the partial outputs are kept to look at). The previous folder set aside for the job,
    if any, goes."""
    final = Path(job["final_dir"])
    if clear or not final.is_dir():
        clear_folder(final)
    now = provenance.now()
    result = _write_status(final, job, error, {"notebooks": {}, "total": 0.0}, now, None)
    for prev in _previous(final):
        remove_folder(prev)
    return result
