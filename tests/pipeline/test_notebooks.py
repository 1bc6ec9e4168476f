"""The six notebooks: committed clean, parameterised, and executed under papermill with tiny parameters."""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path

import nbformat
import pytest

from lfd.pipeline import artifacts as notebook
from lfd.sweep import load_sweep, notebook_parameters
from lfd.viz import recording as record
from lfd.viz import viewer

pytestmark = pytest.mark.usefixtures("lfd_kernel")

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = [
    "01_demonstrations",
    "02_preprocessing",
    "03_gmm_encoding",
    "04_gmr_retrieval",
    "05_control_policy",
    "06_generalization",
]
#: Every notebook's metrics section and the keys the report reads from it.
METRIC_KEYS = {
    "01_demonstrations": {"n_demos", "retries", "duration_mean", "path_length_mean", "min_clearance"},
    "02_preprocessing": {"n_samples", "common_duration", "idle_trimmed_mean"},
    "03_gmm_encoding": {"n_components", "score", "score_std", "bic", "log_likelihood", "n_iter", "converged"},
    "04_gmr_retrieval": {"heldout_rmse", "train_rmse", "sigma_start", "sigma_end"},
    "05_control_policy": {"dtw_v", "dtw_omega", "corr_v", "corr_omega", "path_rmse_integrated"},
    "06_generalization": {"success_rate", "wide_success_rate", "moving_success_rate", "min_clearance", "path_length"},
}


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_is_committed_clean_and_parameterised(name):
    path = ROOT / "notebooks" / f"{name}.ipynb"
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{name} cell {i} has outputs: clear them before committing"
            assert cell.execution_count is None, f"{name} cell {i} has an execution count"
    assert "papermill" not in nb.metadata
    assert nb.metadata["kernelspec"]["name"] == "lfd"
    params = notebook_parameters(path)  # exactly one cell tagged "parameters", literal assignments
    assert {"task", "seed", "run_dir", "run_name"} <= set(params)
    assert params["run_dir"].default == "" and params["run_name"].default == ""
    first_code = next(c for c in nb.cells if c.cell_type == "code")
    assert "parameters" in first_code.metadata.get("tags", []), "the parameters cell comes first"


def test_sweep_files_load():
    paper = load_sweep(ROOT / "params" / "paper.yaml")
    assert len(paper.runs) == 30 and len(paper.shared_stages) == 6
    assert {r.parameters["n_components"] for r in paper.runs} == {"auto", 4, 6, 8, 10}
    assert {r.parameters["seed"] for r in paper.runs} == {0, 1, 2}
    by_name = {r.name: r.parameters for r in paper.runs}
    assert by_name["task1-K6-s0"]["n_starts"] == 50 and by_name["task2-K10-s2"]["n_wide"] == 50
    assert by_name["task1-K4-s0"]["n_starts"] == 50 and by_name["task2-Kauto-s1"]["more_policies"] == [
        "state",
        "stable",
    ]
    assert len(load_sweep(ROOT / "params" / "smoke.yaml").runs) == 2


def test_smoke_sweep_executes_every_notebook(smoke_sweep):
    """params/smoke.yaml end to end (its K = auto run): the shared stage (01, 02) and the run of 03-06."""
    failed, sweep_dir = smoke_sweep
    assert failed == 0
    for run in ("task1-Kauto-s0",):
        run_dir = sweep_dir / run
        status = json.loads((run_dir / "run.json").read_text())
        assert status["status"] == "complete", status["error"]
        for name in NOTEBOOKS:
            nb = nbformat.read(run_dir / f"{name}.ipynb", as_version=4)
            assert not [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
        metrics = json.loads((run_dir / "metrics.json").read_text())
        for section, keys in METRIC_KEYS.items():
            assert keys <= set(metrics[section]), (section, keys - set(metrics[section]))
        assert 0.0 <= metrics["06_generalization"]["success_rate"] <= 1.0
        # the same starts with the lidar in place of the Kinect (more_sensors), reported beside it
        closed = metrics["06_generalization"]
        assert closed["sensor"].startswith("depth (57°") and closed["sensors"]["lidar"]["sensor"].startswith("lidar")
        assert set(closed["sensors"]["lidar"]["conditions"]) == set(closed["conditions"])
        assert metrics["03_gmm_encoding"]["n_components"] in (2, 3)
        figures = {p.stem for p in (run_dir / "figures").glob("*.png")}
        assert {
            "fig05_06_demos",
            "fig04_preprocessing",
            "em_convergence",
            "gmm_components",
            "gmr_tube",
            "fig07_position_velocity",
            "fig11_integrated_path",
            "fig12_controls",
            "closed_loop_paths",
        } <= figures
        for data in ("demos.npz", "processed.npz", "model.npz", "rollouts.npz"):
            assert (run_dir / data).is_file(), data

        # The six recordings open as one recording, with every part of the run in the entity tree.
        files = record.recording_files(run_dir)
        assert [f.stem for f in files] == NOTEBOOKS
        rec = viewer.read_recording(files)
        assert rec.recording_ids == {record.recording_id(f"smoke/{run}")}
        expected = {
            "world/map/obstacles",
            "world/map/goal",
            "world/demos/raw/0",
            "world/demos/processed/3",
            "world/gmm/components/0",
            "world/gmr/mean",
            "world/gmr/tube",
            "controls/computed/v",
            "controls/computed/omega",
            "controls/recorded/v",
            "world/map/moving_obstacle",
        }
        assert expected <= set(rec.entities), expected - set(rec.entities)
        # each condition's rollouts: one entity per outcome (log_rollouts)
        for group in ("static/demo", "static/wide", "moving/demo"):
            poses = [e for e in rec.entities if e.startswith(f"world/rollouts/{group}/") and e.endswith("/poses")]
            assert poses and all(e.split("/")[-2] in record.OUTCOMES for e in poses), (group, poses)
        computed, recorded = rec.times("controls/computed/v"), rec.times("controls/recorded/v")
        # Commands at 20 Hz, recorded odometry at 10 Hz (the paper's rate mismatch).
        assert abs(computed[1] - computed[0] - 0.05) < 1e-6 and abs(recorded[1] - recorded[0] - 0.1) < 1e-6
        assert max(len(rec.times(e)) for e in rec.entities if e.startswith("world/rollouts/static/demo/")) > 10
    # The report covers the run.
    with open(sweep_dir / "summary.csv") as fh:
        rows = {r["n_components"]: r for r in csv.DictReader(fh)}
    assert set(rows) == {"auto"} and all(r["n_runs"] == "1" for r in rows.values())
    assert "| task1 | auto |" in (sweep_dir / "summary.md").read_text()


def test_notebooks_run_standalone_with_their_default_folders(tmp_path, monkeypatch):
    """Each notebook in a fresh kernel, in order, as in JupyterLab: run_dir and run_name left at their defaults."""
    import papermill as pm

    logging.getLogger("papermill").setLevel(logging.ERROR)
    monkeypatch.setenv("LFD_RESULTS", str(tmp_path))
    tiny = {
        "task": "task2",
        "seed": 1,
        "n_demos": 3,
        "n_heldout": 1,
        "n_samples": 30,
        "n_components": 2,
        "n_starts": 1,
        "n_wide": 0,
        "n_moving": 0,
        "grid_spacing": 2.0,  # a success map of 9 cells, one heading each
        "grid_headings": 1,
    }
    for name in NOTEBOOKS:
        params = {k: v for k, v in tiny.items() if k in notebook_parameters(ROOT / "notebooks" / f"{name}.ipynb")}
        pm.execute_notebook(
            str(ROOT / "notebooks" / f"{name}.ipynb"),
            str(tmp_path / f"{name}.ipynb"),
            parameters=params,
            kernel_name="lfd",
            progress_bar=False,
            cwd=str(tmp_path),
        )
    run_dir = tmp_path / "notebooks" / "task2-s1"
    metrics = notebook.read_metrics(run_dir)
    assert set(metrics) == set(NOTEBOOKS)
    assert metrics["03_gmm_encoding"]["n_components"] == 2
    assert set(metrics["06_generalization"]["conditions"]) == {"static/demo"}
    loop = metrics["06_generalization"]
    assert 0.0 <= loop["grid_success_rate"] <= 1.0 and loop["grid_starts"] == loop["policies"]["time"]["grid_starts"]
    assert 0.0 <= loop["grid_reference_success_rate"] <= 1.0
    assert (run_dir / "grid.npz").is_file() and (run_dir / "figures" / "success_maps.png").is_file()
    contents = viewer.read_recording(run_dir)
    assert contents.recording_ids == {record.recording_id("task2-s1")}
    assert {"world/grid/time/static", "world/grid/demonstrator/static"} <= set(contents.entities)
