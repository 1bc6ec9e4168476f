"""A sweep's run folders all or nothing, and its per-stage cache, on in-process sweeps (tests/sweep_helpers.py:
``inline_sweeps``, over the stand-in notebooks s_data, s_model, s_plot and s_eval): no kernel, milliseconds a stage,
so that every write of a sweep can be made to fail in turn."""

from __future__ import annotations

import json
import shutil
import signal
from collections import Counter
from pathlib import Path

import pytest
from faults import DiskFull
from sweep_helpers import FIXTURES, STAGES, inline_sweeps

from lfd.cli.main import main
from lfd.sweep import cache, job, run_sweep
from lfd.sweep.lock import live_holder
from lfd.sweep.report import sweep_state
from lfd.sweep.reuse import input_digest
from lfd.sweep.runner import SweepInterrupted

FULL = "no space left on the device: free some space or write to another disk"
RUNS = ["k2-s0", "k3-s0", "k2-s1", "k3-s1"]


def _info(sweep_dir: Path) -> dict:
    return json.loads((sweep_dir / "sweep.json").read_text())


@pytest.fixture
def package_copy(tmp_path, monkeypatch):
    """A copy of the lfd package that the keys are computed from (edited by the tests, never the real one)."""
    copy = tmp_path / "src" / "lfd"
    shutil.copytree(cache.PACKAGE_DIR, copy, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    monkeypatch.setattr(cache, "PACKAGE_DIR", copy)
    return copy


@pytest.fixture
def notebooks(tmp_path):
    """A copy of the stand-in notebooks (edited by the tests)."""
    folder = tmp_path / "notebooks"
    folder.mkdir()
    for name in ("s_data", "s_model", "s_plot", "s_eval"):
        shutil.copy(FIXTURES / f"{name}.ipynb", folder)
    return folder


def _sweep_file(path: Path, notebooks: Path, extra: str = "", grid: str = "") -> Path:
    body = STAGES if not grid else STAGES.split("grid:")[0] + grid
    path.write_text(f"notebooks_dir: {notebooks}\n" + body + extra)
    return path


def _append(path: Path, text: str) -> None:
    path.write_text(path.read_text() + text)


def _edit_cell(notebook: Path, text: str) -> None:
    """Append ``text`` to the notebook's last code cell (a comment: its data stay the same)."""
    nb = json.loads(notebook.read_text())
    nb["cells"][-1]["source"].append(text)
    notebook.write_text(json.dumps(nb))


# --------------------------------------------------------------------------------------------- the per-stage cache
def test_an_edit_reruns_only_the_stages_it_can_change(tmp_path, monkeypatch, package_copy, notebooks):
    """The stages executed after each kind of edit, counted; then the folders are those a sweep from scratch
    gives (the reused stages are not stale)."""
    executed = inline_sweeps(monkeypatch)
    sweep_file = _sweep_file(tmp_path / "st.yaml", notebooks)
    results = tmp_path / "results"
    sweep_dir = results / "st"

    def sweep() -> tuple[int, Counter]:
        before = len(executed)
        assert run_sweep(sweep_file, results_root=results, progress=False) == 0
        ran = executed[before:]
        shared = sum(1 for folder, _ in ran if folder.startswith("s"))
        info = _info(sweep_dir)
        assert info["stages_executed"] == len(ran) and info["state"] == "finished"
        return shared, Counter(nb for folder, nb in ran if not folder.startswith("s"))

    assert sweep() == (2, Counter({"s_model": 4, "s_plot": 4, "s_eval": 4}))
    edits = [
        # (kind of edit, the edit, shared stages executed, run stages executed)
        ("nothing", lambda: None, 0, {}),
        ("a figure-only module (viz/control.py: s_plot)", lambda: _append(package_copy / "viz/control.py", "#\n"),
         0, {"s_plot": 4}),
        ("a module only s_model imports (metrics.py), same data out",
         lambda: _append(package_copy / "metrics.py", "#\n"), 0, {"s_model": 4}),
        ("a parameter only s_eval declares (n_eval)", lambda: _append(sweep_file, "parameters: {n_eval: 7}\n"),
         0, {"s_eval": 4}),
        ("the shared notebook's code, same data out", lambda: _edit_cell(notebooks / "s_data.ipynb", "\n# note"),
         2, {}),
        ("a module every stage imports (io.py)", lambda: _append(package_copy / "io.py", "#\n"),
         2, {"s_model": 4, "s_plot": 4, "s_eval": 4}),
        ("the shared stage's data (n_items)", lambda: sweep_file.write_text(
            sweep_file.read_text().replace("{n_eval: 7}", "{n_eval: 7, n_items: 4}")),
         2, {"s_model": 4, "s_plot": 4, "s_eval": 4}),
    ]  # fmt: skip
    for what, edit, shared, runs in edits:
        edit()
        assert sweep() == (shared, Counter(runs)), what
        info = _info(sweep_dir)
        assert info["stages_reused"] == (12 - sum(runs.values()) if info["executed"] else 0), what

    # Oracle: the same sweep from scratch gives the same data and metrics in every run folder.
    fresh = tmp_path / "fresh"
    assert run_sweep(sweep_file, results_root=fresh, progress=False) == 0
    for run in RUNS:
        a, b = sweep_dir / run, fresh / "st" / run
        assert input_digest(a) == input_digest(b), run
        assert (a / "figures" / "plot.png").read_bytes() == (b / "figures" / "plot.png").read_bytes()
        stages = json.loads((a / "run.json").read_text())["stages"]
        assert [s["notebook"] for s in stages] == ["s_model", "s_plot", "s_eval"]
    # Four versions of the shared stage (the first, and after the three edits it can see), for two seeds: --gc
    # keeps only the two the sweep file gives now.
    assert len(list((sweep_dir / "_cache").iterdir())) == 8
    assert main(["sweep", str(sweep_file), "--results", str(results), "--gc"]) == 0
    in_use = {json.loads((sweep_dir / r / "run.json").read_text())["shared"] for r in RUNS}
    assert sorted(p.name for p in (sweep_dir / "_cache").iterdir()) == sorted(in_use) and len(in_use) == 2
    assert run_sweep(sweep_file, results_root=results, progress=False) == 0 and _info(sweep_dir)["skipped"] == 4


def test_gc_prints_what_it_removed(tmp_path, monkeypatch, notebooks, capsys):
    inline_sweeps(monkeypatch)
    sweep_file = _sweep_file(tmp_path / "st.yaml", notebooks)
    results = tmp_path / "results"
    assert run_sweep(sweep_file, results_root=results, progress=False) == 0
    cache_dir = results / "st" / "_cache"
    old = sorted(p.name for p in cache_dir.iterdir())
    _append(sweep_file, "parameters: {n_items: 4}\n")
    assert run_sweep(sweep_file, results_root=results, progress=False) == 0
    (cache_dir / ".tmp-old-left-over").mkdir()
    capsys.readouterr()
    assert main(["sweep", str(sweep_file), "--results", str(results), "--gc"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["removed"] == old and out["kept"] == 2 and out["freed_bytes"] > 0
    in_use = {json.loads((results / "st" / r / "run.json").read_text())["shared"] for r in RUNS}
    assert sorted(p.name for p in cache_dir.iterdir()) == sorted(in_use)


# --------------------------------------------------------------------------------------------- all or nothing
def _check_all_or_nothing(results: Path) -> dict[str, str]:
    """Every run and stage folder is complete or absent; no temporary file or folder; no folder marked running.
    Returns the state of each run folder."""
    left = [str(p.relative_to(results)) for p in results.rglob("*") if ".tmp" in p.name or p.name == ".running"]
    assert not left, left
    sweep_dir = results / "st"
    states = {}
    for folder in [*sweep_dir.glob("k*"), *(sweep_dir / "_cache").glob("*")]:
        status = json.loads((folder / "run.json").read_text())
        assert status["status"] == "complete" and job.is_complete(folder, status["key"]), folder
        states[folder.name] = "complete"
    return states


def test_a_full_disk_at_any_write_of_a_sweep_leaves_nothing_half_written(tmp_path, monkeypatch, capsys):
    inline_sweeps(monkeypatch)
    sweep_file = _sweep_file(tmp_path / "st.yaml", FIXTURES, grid="grid: {seed: [0], k: [2]}\n")
    with DiskFull() as disk:
        assert run_sweep(sweep_file, results_root=tmp_path / "clean", progress=False) == 0
    n_writes = disk.count
    assert n_writes > 15  # sweep.json twice, markers, data, metrics, notebooks, statuses, the report
    for n in range(1, n_writes + 1):
        results = tmp_path / f"r{n}"
        capsys.readouterr()
        with DiskFull(n):
            code = main(["sweep", str(sweep_file), "--results", str(results)])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and err[0].startswith("lfd sweep: error: "), (n, err)
        assert FULL in err[0], (n, err)
        if not results.exists():  # the first write (sweep.json) failed: the sweep made no folder
            assert n == 1
            continue
        _check_all_or_nothing(results)
        sweep_dir = results / "st"
        info = _info(sweep_dir)
        if info["state"] == "running":  # the disk refused even the last word: a reader sees the sweep stopped
            assert live_holder(sweep_dir) is None
            assert "stopped before it finished" in sweep_state(sweep_dir, info)
        elif info["state"] == "failed":
            assert FULL in info["error"]
        else:  # the runs are complete; the report could not be written, and none of it was
            assert info["state"] == "finished" and not (sweep_dir / "summary.md").exists()
        # The next sweep completes, executing only what was not complete.
        assert run_sweep(sweep_file, results_root=results, progress=False) == 0
        assert len(_check_all_or_nothing(results)) == 2 and (sweep_dir / "summary.md").is_file()


def test_a_redo_that_cannot_be_written_puts_the_previous_run_back(tmp_path, monkeypatch):
    inline_sweeps(monkeypatch)
    sweep_file = _sweep_file(tmp_path / "st.yaml", FIXTURES)
    results = tmp_path / "results"
    assert run_sweep(sweep_file, results_root=results, progress=False) == 0
    before = {r: (results / "st" / r / "run.json").read_text() for r in RUNS}
    _append(sweep_file, "parameters: {n_eval: 9}\n")  # every run redoes s_eval
    with DiskFull(4), pytest.raises(ValueError, match=f"{FULL}.*the sweep stopped: 0 of 4 runs complete"):
        run_sweep(sweep_file, results_root=results, progress=False)
    _check_all_or_nothing(results)
    assert {r: (results / "st" / r / "run.json").read_text() for r in RUNS} == before


def test_an_interrupted_sweep_says_so_and_leaves_no_half_run(tmp_path, monkeypatch):
    executed = inline_sweeps(monkeypatch)
    sweep_file = _sweep_file(tmp_path / "st.yaml", FIXTURES)
    results = tmp_path / "results"
    sweep_dir = results / "st"
    assert run_sweep(sweep_file, results_root=results, progress=False) == 0
    before = (sweep_dir / "k3-s0" / "run.json").read_text()
    _append(sweep_file, "parameters: {n_eval: 9}\n")
    real = job.run_notebook

    def interrupted(nb, folder, kernel, job_):
        if Path(folder).name == "k3-s0":
            (Path(folder) / "half-written").write_text("x")
            raise SweepInterrupted(signal.SIGINT)
        return real(nb, folder, kernel, job_)

    monkeypatch.setattr(job, "run_notebook", interrupted)
    with pytest.raises(SweepInterrupted):
        run_sweep(sweep_file, results_root=results, progress=False, report=False)
    info = _info(sweep_dir)
    assert (info["state"], info["error"]) == ("interrupted", "stopped by SIGINT")
    _check_all_or_nothing(results)
    assert (sweep_dir / "k3-s0" / "run.json").read_text() == before  # the previous run, put back
    monkeypatch.setattr(job, "run_notebook", real)
    n = len(executed)
    assert run_sweep(sweep_file, results_root=results, progress=False) == 0
    assert executed[n:] and all(nb == "s_eval" for _, nb in executed[n:])
