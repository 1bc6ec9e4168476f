"""A success map's chunks of starts as tasks of a real Dask cluster (``dask scheduler`` and two ``dask worker``
processes from the venv's CLI on 127.0.0.1): the same result, bit for bit, as one machine."""

from __future__ import annotations

import numpy as np
import pytest
from sweep_helpers import dask_cluster

from lfd.evaluation.grid import evaluate_grid, free_space_grid
from lfd.policies.demonstrator import DemonstratorPolicy
from lfd.world.maps import load_map


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler and two single-threaded workers without nannies (:func:`sweep_helpers.dask_cluster`)."""
    with dask_cluster(tmp_path_factory.mktemp("grid-cluster")) as address:
        yield address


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
