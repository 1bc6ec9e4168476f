"""Executing sweeps and their report (lfd.sweep.runner, lfd.sweep.report) on the stand-in notebooks of
tests/notebooks_fixtures/ (fast kernels)."""

from __future__ import annotations

import csv
import json
import statistics
from pathlib import Path

import nbformat
import numpy as np
import pytest
from sweep_helpers import FIXTURES, GOOD, REPORT, inline_sweeps, write_notebook, write_sweep

from lfd.pipeline import artifacts as notebook
from lfd.sweep import cache, run_sweep, write_report
from lfd.viz import recording as record
from lfd.viz import viewer

pytestmark = pytest.mark.usefixtures("lfd_kernel")


def _status(run_dir: Path) -> dict:
    return json.loads((run_dir / "run.json").read_text())


def test_sweep_failing_run_resume_and_report(tmp_path, monkeypatch):
    """A sweep on real kernels (two workers) in which one run fails; then resumed with the failure fixed, in this
    process (``inline_sweeps``: which runs are skipped, redone or reused is the runner's decision, not the
    kernel's); then its report, checked against the metrics files."""
    # Other work on lfd/ while the test runs must not change the runs' keys between the two sweeps.
    monkeypatch.setattr(cache, "code_hash", lambda notebooks: "fixed")
    results = tmp_path / "results"
    sweep_file = write_sweep(
        tmp_path / "two.yaml", GOOD + REPORT + "overrides:\n  - when: {seed: 1}\n    set: {fail: true}\n"
    )
    failed = run_sweep(sweep_file, jobs=2, results_root=results, progress=False)
    assert failed == 1
    sweep_dir = results / "two"
    ok, bad = sweep_dir / "task1-K2-s0", sweep_dir / "task1-K2-s1"
    assert _status(ok)["status"] == "complete"
    st = _status(bad)
    assert st["status"] == "failed"
    assert st["error"]["notebook"] == "b_model" and st["error"]["ename"] == "RuntimeError"
    assert "requested failure for seed 1" in st["error"]["evalue"]
    kept = nbformat.read(bad / "b_model.ipynb", as_version=4)  # the output notebook is kept
    assert any(o.get("output_type") == "error" for c in kept.cells for o in c.get("outputs", []))
    assert not list(sweep_dir.glob(".tmp-*")) and not list((sweep_dir / "_cache").glob(".tmp-*"))

    # The shared stage ran once per seed, in the cache; the run folder holds a copy with the run's recording id.
    caches = sorted(p.name for p in (sweep_dir / "_cache").iterdir())
    assert len(caches) == 2 and all(p.startswith("task1-s") for p in caches)
    metrics = json.loads((ok / "metrics.json").read_text())
    assert set(metrics) == {"a_data", "03_gmm_encoding", "06_generalization"}
    assert metrics["a_data"]["n_items"] == 3
    np.testing.assert_array_equal(np.load(ok / "data.npz")["data"].shape, (3, 2))
    rec = viewer.read_recording(ok)
    assert rec.recording_ids == {record.recording_id("two/task1-K2-s0")}
    assert {"world/demos/raw/0", "controls/recorded/v", "world/rollouts/static/demo/0/pose"} <= set(rec.entities)
    np.testing.assert_allclose(rec.times("controls/recorded/v"), [0.0, 0.1, 0.2])
    assert (ok / "figures" / "b_plot.png").is_file()
    params = json.loads((ok / "parameters.json").read_text())
    assert params["seed"] == 0 and params["n_components"] == 2 and "run_dir" not in params
    info = json.loads((sweep_dir / "sweep.json").read_text())
    assert (info["executed"], info["shared_executed"], info["failed"]) == (2, 2, 1)
    with open(sweep_dir / "summary.csv") as fh:
        (row,) = list(csv.DictReader(fh))
    assert (row["n_runs"], row["n_failed"]) == ("1", "1")

    # Resume with the failure fixed: the complete run is skipped, the failed one redone, the cache reused;
    # a left-over temporary folder of an interrupted run never counts and is cleaned up.
    stale = sweep_dir / ".tmp-task1-K2-s1-interrupted"
    stale.mkdir()
    (stale / "run.json").write_text(json.dumps({"status": "complete"}))
    before = (ok / "run.json").read_text()
    sweep_file.write_text(sweep_file.read_text().replace("fail: true", "fail: false"))
    executed = inline_sweeps(monkeypatch)
    assert run_sweep(sweep_file, jobs=2, results_root=results, progress=False, report=False) == 0
    assert executed == [("task1-K2-s1", "b_model")]
    info = json.loads((sweep_dir / "sweep.json").read_text())
    assert (info["executed"], info["shared_executed"], info["skipped"]) == (1, 0, 1)
    assert (ok / "run.json").read_text() == before
    assert _status(bad)["status"] == "complete" and not stale.exists()
    rec = viewer.read_recording(bad)  # the shared stage's recording copied in anew, with this run's id
    assert rec.recording_ids == {record.recording_id("two/task1-K2-s1")}

    # The report, checked against the metrics files it was built from.
    paths = write_report(sweep_dir)
    assert {p.name for p in paths} == {"summary.csv", "summary.md", "score_vs_k.png", "success_vs_k.png"}
    runs = [json.loads((d / "metrics.json").read_text()) for d in (ok, bad)]
    with open(sweep_dir / "summary.csv") as fh:
        (row,) = list(csv.DictReader(fh))
    assert (row["task"], row["n_components"], row["n_runs"], row["n_failed"]) == ("task1", "2", "2", "0")
    for section, key in (("03_gmm_encoding", "score"), ("06_generalization", "success_rate"), ("a_data", "mean")):
        values = [r[section][key] for r in runs]
        assert float(row[f"{section}.{key}:mean"]) == pytest.approx(statistics.fmean(values), rel=1e-12)
        assert float(row[f"{section}.{key}:std"]) == pytest.approx(statistics.stdev(values), rel=1e-12)
    md = (sweep_dir / "summary.md").read_text()
    mean, std = (
        statistics.fmean(r["03_gmm_encoding"]["score"] for r in runs),
        statistics.stdev(r["03_gmm_encoding"]["score"] for r in runs),
    )
    assert f"| task1 | 2 | 2 | {mean:.3g} ± {std:.2g} |" in md
    assert "## Where the time goes" in md and "b_model" in md


# --------------------------------------------------------------------------------------------- helpers
def test_metrics_helpers(tmp_path):
    notebook.update_metrics(
        tmp_path,
        "a",
        {"x": np.float64(1.5), "k": np.int64(3), "v": np.arange(3), "nan": float("nan"), "flag": np.bool_(True)},
    )
    notebook.update_metrics(tmp_path, "b", {"y": 2})
    data = json.loads((tmp_path / "metrics.json").read_text())  # strict JSON: NaN became null
    assert data == {"a": {"x": 1.5, "k": 3, "v": [0, 1, 2], "nan": None, "flag": True}, "b": {"y": 2}}
    with pytest.raises(FileNotFoundError, match="run notebook 02_preprocessing first"):
        notebook.require_file(tmp_path, "processed.npz", "02_preprocessing")
    assert notebook.run_directory(str(tmp_path / "r")).is_dir()


def test_runs_with_missing_or_corrupt_outputs_are_redone(tmp_path, monkeypatch):
    """A run whose output was deleted, whose metrics are corrupt or whose folder has no status (e.g. copied in by
    hand) is redone; a complete one is skipped. In-process (``inline_sweeps``): what is complete is the runner's
    decision, made on the folders, whatever executed them."""
    executed = inline_sweeps(monkeypatch)
    sweep_file = write_sweep(tmp_path / "r.yaml", "notebooks: [sleeper]\ngrid: {seed: [0, 1, 2, 3]}\n")
    assert run_sweep(sweep_file, jobs=2, results_root=tmp_path, progress=False, report=False) == 0
    assert len(executed) == 4
    sweep_dir = tmp_path / "r"
    (sweep_dir / "s0" / "metrics.json").unlink()  # a complete run's output deleted
    (sweep_dir / "s1" / "metrics.json").write_text('{"sleeper": ')  # corrupt metrics
    (sweep_dir / "s2" / "run.json").unlink()  # no status
    kept = (sweep_dir / "s3" / "run.json").read_text()
    assert run_sweep(sweep_file, jobs=2, results_root=tmp_path, progress=False) == 0
    assert sorted(run for run, _ in executed[4:]) == ["s0", "s1", "s2"]
    info = json.loads((sweep_dir / "sweep.json").read_text())
    assert (info["executed"], info["skipped"]) == (3, 1)
    assert (sweep_dir / "s3" / "run.json").read_text() == kept
    for i in range(3):
        assert json.loads((sweep_dir / f"s{i}" / "run.json").read_text())["status"] == "complete"
        assert json.loads((sweep_dir / f"s{i}" / "metrics.json").read_text())["sleeper"]["seed"] == i


def test_executed_notebooks_name_their_folder_and_number_cells_from_one_and_provenance(tmp_path):
    """Three notebooks in one kernel: each one's cells count from 1, none sees the names of the one before, and
    the run folder they print is the final one (the kernel runs there), not a temporary folder. The run's
    provenance is in its run.json. (Tiny notebooks: the kernel's reset is what is tested, not their imports.)"""
    import platform
    import shutil
    import subprocess

    import papermill

    from lfd.sweep import provenance

    notebooks = tmp_path / "notebooks"
    notebooks.mkdir()
    write_notebook(notebooks / "first.ipynb", 'run_dir: str = ""', "secret_of_first = 42", "x = 1")
    write_notebook(
        notebooks / "second.ipynb",
        'run_dir: str = ""',
        'assert "secret_of_first" not in globals(), "namespace leaked from the previous notebook"',
        "y = 2",
    )
    shutil.copy(FIXTURES / "sleeper.ipynb", notebooks)
    sweep_file = tmp_path / "n.yaml"
    sweep_file.write_text(f"notebooks_dir: {notebooks}\nnotebooks: [first, second, sleeper]\ngrid: {{seed: [0]}}\n")
    assert run_sweep(sweep_file, jobs=1, results_root=tmp_path, progress=False, report=False) == 0
    run = tmp_path / "n" / "s0"
    for name in ("first", "second", "sleeper"):
        nb = nbformat.read(run / f"{name}.ipynb", as_version=4)
        counts = [c.execution_count for c in nb.cells if c.cell_type == "code"]
        assert counts == list(range(1, len(counts) + 1)), (name, counts)
    nb = nbformat.read(run / "sleeper.ipynb", as_version=4)
    printed = "".join(o.get("text", "") for c in nb.cells for o in c.get("outputs", []))
    assert f"writing to {run.resolve()}\n" in printed
    assert not list((tmp_path / "n").glob(".tmp-*"))

    prov = json.loads((run / "run.json").read_text())["provenance"]
    repo = Path(provenance.__file__).resolve().parents[2]
    head = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:
        assert prov["git"]["commit"] == head.stdout.strip() and prov["git"]["dirty"] in (True, False)
    else:  # e.g. a source tree without .git
        assert prov["git"] == {"commit": "unknown", "dirty": "unknown"}
    assert prov["versions"]["numpy"] == np.__version__ and prov["versions"]["papermill"] == papermill.__version__
    assert "pytest" not in prov["versions"]  # the test extra is not part of a run
    assert prov["python"].startswith(platform.python_version()) and prov["platform"] == platform.platform()
    assert prov["started"] <= prov["finished"] and prov["command"] == provenance.command_line()


def test_importing_the_simulator_prints_nothing(tmp_path):
    """pybullet's build-time line would be a stderr box in notebooks 01 and 05 (lfd.world.sim loads pybullet on
    first use: the test uses it)."""
    import subprocess
    import sys

    code = "import lfd.world.sim as sim, sys; sim.pb.getAPIVersion(); print('after', file=sys.stderr)"
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        check=True,
    )
    assert (out.stdout, out.stderr) == ("", "after\n")


def test_git_state_of_a_work_tree_and_of_no_repository(tmp_path, monkeypatch):
    import subprocess

    from lfd.sweep.provenance import git_state

    assert git_state(tmp_path) == {"commit": "unknown", "dirty": "unknown"}
    run = lambda *a: subprocess.run(["git", "-C", str(tmp_path), *a], check=True, capture_output=True)  # noqa
    run("init", "-q")
    (tmp_path / "f").write_text("1")
    run("add", "f")
    run("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "x")
    head = subprocess.run(["git", "-C", str(tmp_path), "rev-parse", "HEAD"], capture_output=True, text=True)
    assert git_state(tmp_path) == {"commit": head.stdout.strip(), "dirty": False}
    (tmp_path / "untracked").write_text("scratch")
    assert git_state(tmp_path)["dirty"] is False
    (tmp_path / "f").write_text("2")
    assert git_state(tmp_path)["dirty"] is True
    monkeypatch.setenv("PATH", str(tmp_path / "no-bin"))
    assert git_state(tmp_path) == {"commit": "unknown", "dirty": "unknown"}
