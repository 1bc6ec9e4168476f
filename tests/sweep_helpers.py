"""Sweep files over the stand-in notebooks of tests/notebooks_fixtures/, shared by the sweep tests."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil

FIXTURES = Path(__file__).parent / "notebooks_fixtures"

#: Two runs (seeds 0, 1) of a_data (shared) and b_model.
GOOD = """
notebooks: [a_data, b_model]
shared: [a_data]
grid:
  task: [task1]
  seed: [0, 1]
  n_components: [2]
"""

#: A report section for the stand-in metrics of b_model.
REPORT = """
report:
  columns:
    - {metric: 03_gmm_encoding.score, header: score}
    - {metric: 06_generalization.success_rate, header: success}
  plots:
    - {metric: 03_gmm_encoding.score, x: n_components, ylabel: score, file: score_vs_k.png}
    - {metric: 06_generalization.success_rate, x: n_components, ylabel: success, file: success_vs_k.png}
"""


def write_sweep(path: Path, body: str) -> Path:
    """A sweep file at ``path`` over the fixture notebooks."""
    path.write_text(f"notebooks_dir: {FIXTURES}\n" + body)
    return path


def write_notebook(path: Path, parameters: str, *cells: str) -> Path:
    """A notebook at ``path``: a cell tagged ``parameters`` (which must declare ``run_dir``), then ``cells``."""
    import nbformat

    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "lfd", "display_name": "Python (lfd)", "language": "python"}
    nb.cells = [nbformat.v4.new_code_cell(parameters, metadata={"tags": ["parameters"]})]
    nb.cells += [nbformat.v4.new_code_cell(c) for c in cells]
    nbformat.write(nb, path)
    return path


def processes_in(folder: Path) -> list[psutil.Process]:
    """Every process whose working directory is ``folder`` or inside it."""
    prefix = str(folder.resolve())
    found = []
    for p in psutil.process_iter():
        try:
            cwd = p.cwd()
        except psutil.Error:
            continue
        if cwd == prefix or cwd.startswith(prefix + "/"):
            found.append(p)
    return found


def kernels_in(folder: Path) -> dict[str, psutil.Process]:
    """The kernels running in ``folder``'s runs, by run folder name."""
    out = {}
    for p in processes_in(folder):
        try:
            if any("ipykernel" in part for part in p.cmdline()):
                out[Path(p.cwd()).name] = p
        except psutil.Error:
            continue
    return out


def wait_for(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


# --------------------------------------------------------------------------------------------- in-process sweeps
#: Four stages over lfd.io only (tests/notebooks_fixtures/s_*.ipynb), each importing one module no other does:
#: s_data (shared; nothing else), s_model (lfd.metrics), s_plot (lfd.viz.control, figures only), s_eval
#: (lfd.params, and the parameter n_eval).
STAGES = """
notebooks: [s_data, s_model, s_plot, s_eval]
shared: [s_data]
run_name: "k{k}-s{seed}"
grid:
  seed: [0, 1]
  k: [2, 3]
"""


class FakeKernel:
    """In place of :class:`lfd.sweep.job.Kernel`: no process; the notebooks run in this one (:func:`run_inline`)."""

    def __init__(self, name, cwd, threads, start_timeout=120, log=None, on_start=None):
        self.km = self.kc = None
        self.pid = None

    def reset(self):
        pass

    def shutdown(self):
        pass

    def kill(self):
        pass


def run_inline(executed: list):
    """In place of :func:`lfd.sweep.job.run_notebook`: the notebook's code cells executed in this process (its
    parameters cell, then the job's parameters, then the rest), the output notebook written through lfd.io;
    ``executed`` gets ``(folder name, notebook)`` for each."""
    import json

    from lfd.io import atomic_write_text
    from lfd.sweep.notebooks import read_cells

    def run_notebook(nb, folder, kernel, job):
        executed.append((Path(folder).name, nb["name"]))
        namespace: dict = {"__name__": "__main__"}
        error = None
        for i, cell in enumerate(read_cells(nb["path"])):
            if cell.cell_type != "code":
                continue
            try:
                exec(compile(cell.source, f"{nb['name']} cell {i}", "exec"), namespace)
                if "parameters" in cell.tags:
                    namespace.update(nb["parameters"])
            except Exception as exc:
                error = {"notebook": nb["name"], "cell": i, "ename": type(exc).__name__, "evalue": str(exc)}
                error["traceback"] = ""
                break
        source = json.loads(Path(nb["path"]).read_text())
        atomic_write_text(Path(folder) / f"{nb['name']}.ipynb", json.dumps(source))
        return error

    return run_notebook


class InlinePool:
    """In place of :class:`lfd.sweep.worker.LocalPool`: each job runs in this process when the runner waits."""

    description = "in-process (tests)"

    def __init__(self, size: int):
        self.size = size
        self.queue: list[dict] = []

    @property
    def busy(self) -> int:
        return len(self.queue)

    def has_room(self) -> bool:
        return self.busy < self.size

    def submit(self, job: dict) -> None:
        self.queue.append(job)

    def wait(self, timeout: float):
        from lfd.sweep.job import run_job

        jobs, self.queue = self.queue, []
        return [(job, run_job(job)) for job in jobs]

    def stop(self, grace: float = 0.0) -> None:
        self.queue = []

    def kill(self) -> None:
        pass

    def close(self) -> None:
        pass


def inline_sweeps(monkeypatch) -> list:
    """Make every sweep of the test run in-process (no worker, no kernel, no papermill: milliseconds a stage);
    returns the list of ``(folder name, notebook)`` executed, in order."""
    from lfd import io as lfd_io
    from lfd.sweep import job, provenance, runner

    executed: list = []
    monkeypatch.setattr(lfd_io.os, "fsync", lambda fd: None)  # durability is not what these tests are about
    monkeypatch.setattr(runner, "LocalPool", InlinePool)
    monkeypatch.setattr(runner, "_check_kernel", lambda name: None)
    monkeypatch.setattr(job, "Kernel", FakeKernel)
    monkeypatch.setattr(job, "run_notebook", run_inline(executed))
    monkeypatch.setattr(provenance, "git_state", lambda *a: {"commit": "test", "dirty": False})
    return executed


#: The venv's ``dask`` command line.
DASK = Path(sys.executable).parent / "dask"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def dask_cluster(folder: Path):
    """A ``dask scheduler`` and two single-threaded ``dask worker`` processes without nannies on 127.0.0.1, each CLI
    with what it starts one process group, run in ``folder``: their address, once both workers are up; every process
    killed and gone from ``folder`` after."""
    from distributed import Client

    address = f"tcp://127.0.0.1:{free_port()}"
    common = dict(cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    scheduler = [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1], "--no-dashboard"]
    worker = [str(DASK), "worker", address, "--nworkers", "1", "--nthreads", "1", "--host", "127.0.0.1"]
    procs = [subprocess.Popen(scheduler, **common)]
    procs += [
        subprocess.Popen([*worker, "--no-dashboard", "--no-nanny", "--name", f"w{i}"], **common) for i in range(2)
    ]
    try:
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(timeout=15)
        wait_for(lambda: not processes_in(folder), 15, f"no process left in {folder}")
