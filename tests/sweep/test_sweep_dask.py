"""Scale-out for real: ``dask scheduler`` and two ``dask worker`` processes from the venv's CLI on 127.0.0.1,
``lfd sweep --scheduler`` interrupted, then with one worker killed mid-run.

One test on one cluster: the cluster's processes take more CPU to start than the sweeps they run, and two tests of
a module-scoped cluster run on two pytest-xdist workers would each start one. The workers run without a nanny
(``--no-nanny``, 1.7 s of CPU less to start): a killed worker then stays dead, and the sweep goes on with the
other one, which is what the scheduler does with a worker lost for good too. So the interrupt comes first, while
both workers are up."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from sweep_helpers import dask_cluster, kernels_in, processes_in, wait_for, write_sweep

pytestmark = pytest.mark.usefixtures("lfd_kernel")


@pytest.fixture
def cluster(tmp_path_factory):
    """A scheduler and two single-threaded workers without nannies (:func:`sweep_helpers.dask_cluster`)."""
    with dask_cluster(tmp_path_factory.mktemp("cluster")) as address:
        yield address


def test_a_dask_sweep_interrupted_stops_its_kernels_and_one_survives_a_killed_worker(tmp_path, cluster):
    (tmp_path / "interrupted").mkdir()
    (tmp_path / "killed").mkdir()
    interrupting_stops_its_kernels_on_the_workers(tmp_path / "interrupted", cluster)
    survives_a_killed_worker(tmp_path / "killed", cluster)


def survives_a_killed_worker(tmp_path: Path, cluster: str) -> None:
    sweep_file = write_sweep(
        tmp_path / "d.yaml", "notebooks: [sleeper]\nparameters: {seconds: 2.0}\ngrid: {seed: [0, 1, 2, 3]}\n"
    )
    sweep_dir = tmp_path / "results" / "d"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "lfd",
            "sweep",
            str(sweep_file),
            "--scheduler",
            cluster,
            "--jobs",
            "2",
            "--results",
            str(tmp_path / "results"),
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        # Once run s1 is executing, kill the Dask worker process that runs its kernel.
        wait_for(lambda: (sweep_dir / "s1" / "sleeper.ipynb").exists(), 60, "run s1 executing")
        kernel = kernels_in(tmp_path)["s1"]
        worker = kernel.parent()
        assert "worker" in worker.cmdline(), worker.cmdline()  # a `dask worker` process
        worker.kill()
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    status = {i: json.loads((sweep_dir / f"s{i}" / "run.json").read_text())["status"] for i in range(4)}
    assert set(status.values()) <= {"complete", "failed"}  # every run accounted for
    assert proc.returncode == sum(s == "failed" for s in status.values()), err
    assert status[0] == status[2] == status[3] == "complete"
    # The scheduler gave s1 to the other worker: it completed there, or failed as a killed worker's job.
    info = json.loads((sweep_dir / "sweep.json").read_text())
    assert info["executor"].startswith("dask scheduler tcp://127.0.0.1:") and info["executed"] == 4
    assert json.loads((sweep_dir / "s0" / "metrics.json").read_text())["sleeper"]["seed"] == 0
    # The killed worker's kernel went with it, and the sweep left nothing behind.
    wait_for(lambda: not processes_in(tmp_path), 10, "the sweep's processes and the killed worker's kernel")


def interrupting_stops_its_kernels_on_the_workers(tmp_path: Path, cluster: str) -> None:
    sweep_file = write_sweep(
        tmp_path / "i.yaml", "notebooks: [sleeper]\nparameters: {seconds: 60.0}\ngrid: {seed: [0, 1, 2]}\n"
    )
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "lfd",
            "sweep",
            str(sweep_file),
            "--scheduler",
            cluster,
            "--jobs",
            "2",
            "--results",
            str(tmp_path / "results"),
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        sweep_dir = tmp_path / "results" / "i"
        wait_for(
            lambda: all((sweep_dir / f"s{i}" / "sleeper.ipynb").exists() for i in (0, 1)), 60, "two runs executing"
        )
        assert len(kernels_in(tmp_path)) == 2
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    # Dask cannot interrupt a task: the jobs saw the sweep's stop event and killed their kernels.
    wait_for(lambda: not processes_in(tmp_path), 10, "the kernels on the cluster to stop")
    assert not any((sweep_dir / f"s{i}" / "run.json").exists() for i in range(3))  # redone next time
