"""A success map's chunks of starts as tasks of a real Dask cluster (``dask scheduler`` and two ``dask worker``
processes from the venv's CLI on 127.0.0.1): the same result, bit for bit, as one machine."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from sweep_helpers import processes_in, wait_for

from lfd.evaluation.grid import evaluate_grid, free_space_grid
from lfd.policies.demonstrator import DemonstratorPolicy
from lfd.world.maps import load_map

DASK = Path(sys.executable).parent / "dask"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler and two single-threaded workers, each its own ``dask`` process group."""
    tmp_path = tmp_path_factory.mktemp("grid-cluster")
    address = f"tcp://127.0.0.1:{free_port()}"
    common = dict(cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    procs = [
        subprocess.Popen(
            [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1], "--no-dashboard"],
            **common,
        )
    ]
    procs += [
        subprocess.Popen(
            [str(DASK), "worker", address, "--nworkers", "1", "--nthreads", "1", "--host", "127.0.0.1"]
            + ["--no-dashboard", "--name", f"w{i}"],
            **common,
        )
        for i in range(2)
    ]
    try:
        from distributed import Client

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
        wait_for(lambda: not processes_in(tmp_path), 15, f"no process left in {tmp_path}")


def test_a_grid_on_two_dask_workers_is_the_grid_of_one_machine(cluster):
    """The demonstrator (a policy with a plan and a follower per robot) with the moving box and sensor noise (its
    dead reckoning on noisy odometry), in chunks of 8 starts: every outcome, time and clearance the same."""
    from distributed import Client

    m = load_map("task2")
    reference = DemonstratorPolicy(m)
    grid = free_space_grid(m, 1.5, 2)
    policies = {"demonstrator": lambda c: reference}
    kw = dict(conditions=("moving+noise",), seed=4, chunk_size=8, time_limit=15.0, localisation="dead_reckoning")
    here = evaluate_grid(m, policies, grid, **kw)
    there = evaluate_grid(m, policies, grid, scheduler=cluster, **kw)
    assert list(there.runs) == list(here.runs)
    for key, run in here.runs.items():
        for name, values in run.items():
            np.testing.assert_array_equal(there.runs[key][name], values, err_msg=f"{key} {name}")
    outcomes = np.concatenate([r["outcome"] for r in here.runs.values()])
    assert {0, 1, 2} <= set(outcomes.tolist())  # goal, contact and timeout all among them
    with Client(cluster, timeout="20s") as client:  # both workers ran chunks
        executed = client.run(lambda dask_worker: dask_worker.state.executed_count)
    assert len(executed) == 2 and min(executed.values()) > 0, executed
