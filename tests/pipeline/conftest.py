"""Fixtures of the notebook tests."""

import fcntl
import json
import os
from pathlib import Path

import pytest
import yaml

from lfd.sweep import run_sweep

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def smoke_sweep(tmp_path_factory, lfd_kernel):
    """params/smoke.yaml's K = auto run (with its shared stage) executed once for the whole session: ``(failed
    runs, the sweep's folder)``.

    Its other run, K = 2, is left out: the same notebooks with a K given, which the published-results run (K = 6,
    through the sweep) and the standalone notebooks (K = 2) execute too. Under pytest-xdist the first worker that
    asks runs it under a file lock in the session's own temporary folder; the others wait for it and read the same
    folder (every job starts a kernel). The tests only read it."""

    def run(results: Path) -> int:
        data = yaml.safe_load((ROOT / "params" / "smoke.yaml").read_text())
        assert "auto" in data["grid"]["n_components"]
        data["grid"]["n_components"] = ["auto"]
        data["notebooks_dir"] = str(ROOT / "notebooks")
        results.mkdir(parents=True, exist_ok=True)
        sweep_file = results / "smoke.yaml"
        sweep_file.write_text(yaml.safe_dump(data, sort_keys=False))
        return run_sweep(sweep_file, jobs=2, results_root=results, progress=False)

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
