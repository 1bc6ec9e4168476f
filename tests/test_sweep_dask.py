"""Scale-out for real: ``dask scheduler`` and two ``dask worker`` processes from the venv's CLI on 127.0.0.1,
``lfd sweep --scheduler``, and one worker killed mid-run."""
from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from sweep_helpers import kernels_in, processes_in, wait_for, write_sweep

pytestmark = pytest.mark.usefixtures("lfd_kernel")

DASK = Path(sys.executable).parent / "dask"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def cluster(tmp_path):
    """A scheduler and two single-threaded workers, each its own ``dask`` process tree in ``tmp_path``."""
    address = f"tcp://127.0.0.1:{free_port()}"
    common = dict(cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    procs = [subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
                               "--no-dashboard"], **common)]
    procs += [subprocess.Popen([str(DASK), "worker", address, "--nworkers", "1", "--nthreads", "1",
                                "--host", "127.0.0.1", "--no-dashboard", "--name", f"w{i}"], **common)
              for i in range(2)]
    try:
        from distributed import Client

        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in procs:
            try:
                p.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
        # Nothing of the cluster or the sweep outlives them: no process has its cwd in the test's folder.
        wait_for(lambda: not processes_in(tmp_path), 15, f"no process left in {tmp_path}")


def test_sweep_on_a_dask_cluster_survives_a_killed_worker(tmp_path, cluster):
    sweep_file = write_sweep(tmp_path / "d.yaml", "notebooks: [sleeper]\nparameters: {seconds: 2.0}\n"
                                                  "grid: {seed: [0, 1, 2, 3]}\n")
    sweep_dir = tmp_path / "results" / "d"
    proc = subprocess.Popen([sys.executable, "-m", "lfd", "sweep", str(sweep_file), "--scheduler", cluster,
                             "--jobs", "2", "--results", str(tmp_path / "results")], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        # Once run s1 is executing, kill the Dask worker process that runs its kernel (its nanny restarts it).
        wait_for(lambda: (sweep_dir / "s1" / "sleeper.ipynb").exists(), 60, "run s1 executing")
        kernel = kernels_in(tmp_path)["s1"]
        worker = kernel.parent()
        assert "worker" in worker.parent().cmdline(), worker.parent().cmdline()     # under a `dask worker` nanny
        worker.kill()
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    status = {i: json.loads((sweep_dir / f"s{i}" / "run.json").read_text())["status"] for i in range(4)}
    assert set(status.values()) <= {"complete", "failed"}                      # every run accounted for
    assert proc.returncode == sum(s == "failed" for s in status.values()), err
    assert status[0] == status[2] == status[3] == "complete"
    # The scheduler gave s1 to a worker again: it completed there, or failed as a killed worker's job.
    info = json.loads((sweep_dir / "sweep.json").read_text())
    assert info["executor"].startswith("dask scheduler tcp://127.0.0.1:") and info["executed"] == 4
    assert json.loads((sweep_dir / "s0" / "metrics.json").read_text())["sleeper"]["seed"] == 0
    # The killed worker's kernel went with it; only the cluster's own processes are left.
    wait_for(lambda: not kernels_in(tmp_path), 10, "the killed worker's kernel to exit")
    assert proc.pid not in {p.pid for p in processes_in(tmp_path)}
