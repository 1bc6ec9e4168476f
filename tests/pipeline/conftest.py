"""Fixtures of the notebook tests."""

import fcntl
import json
import os
from pathlib import Path

import pytest

from lfd.sweep import run_sweep

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def smoke_sweep(tmp_path_factory, lfd_kernel):
    """params/smoke.yaml executed once for the whole session: ``(failed runs, the sweep's folder)``.

    Under pytest-xdist the first worker that asks runs it under a file lock in the session's own temporary folder;
    the others wait for it and read the same folder (each notebook execution starts a kernel: the sweep is about
    30 s of CPU). The tests only read it."""

    def run(results: Path) -> int:
        return run_sweep(ROOT / "params" / "smoke.yaml", jobs=2, results_root=results, progress=False)

    if "PYTEST_XDIST_WORKER" not in os.environ:  # one process: its own folder (the parent is shared by sessions)
        results = tmp_path_factory.mktemp("smoke")
        return run(results), results / "smoke"
    shared = tmp_path_factory.getbasetemp().parent
    results, done = shared / "smoke-results", shared / "smoke-failed.json"
    with open(shared / "smoke.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            done.write_text(json.dumps(run(results)))
    return json.loads(done.read_text()), results / "smoke"
