"""The six notebooks: committed clean, parameterised, and executed under papermill with tiny parameters, each in a
fresh kernel as in JupyterLab; the CLI gives their numbers."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import nbformat
import numpy as np
import pytest
import yaml

from lfd.cli.main import main
from lfd.data import RawDemos
from lfd.models.mixture import Mixture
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


#: params/smoke.yaml's parameters (K chosen by cross-validation over 2..3, a start per region and condition, the lidar
#: beside the Kinect) on task 2, with a success map of 3 m cells (two free ones on task 2), one heading each.
SMOKE = yaml.safe_load((ROOT / "params" / "smoke.yaml").read_text())
STANDALONE = {
    **SMOKE["parameters"],
    "task": "task2",
    "seed": 1,
    "n_components": "auto",
    "grid_spacing": 3.0,
    "grid_headings": 1,
}


def test_notebooks_run_standalone_with_their_default_folders(tmp_path, monkeypatch, capsys):
    """Each notebook in a fresh kernel, in order, as in JupyterLab: run_dir and run_name left at their defaults.
    Every notebook's outputs, figures and recordings are checked on this run; the same notebooks under the sweep
    (a shared stage of 01, 02 and the run of 03-06) in tests/sweep/test_published_results.py. Then ``lfd demos`` +
    ``lfd fit`` + ``lfd rollout`` with the same parameters give the notebooks' numbers: the same demos, K, scores,
    likelihood, model and closed-loop summary."""
    import papermill as pm

    logging.getLogger("papermill").setLevel(logging.ERROR)
    monkeypatch.setenv("LFD_RESULTS", str(tmp_path))
    for name in NOTEBOOKS:
        declared = notebook_parameters(ROOT / "notebooks" / f"{name}.ipynb")
        pm.execute_notebook(
            str(ROOT / "notebooks" / f"{name}.ipynb"),
            str(tmp_path / f"{name}.ipynb"),
            parameters={k: v for k, v in STANDALONE.items() if k in declared},
            kernel_name="lfd",
            progress_bar=False,
            cwd=str(tmp_path),
        )
    run_dir = tmp_path / "notebooks" / "task2-s1"
    metrics = notebook.read_metrics(run_dir)
    assert set(metrics) == set(NOTEBOOKS)
    for section, keys in METRIC_KEYS.items():
        assert keys <= set(metrics[section]), (section, keys - set(metrics[section]))
    assert metrics["03_gmm_encoding"]["n_components"] in (2, 3)
    loop = metrics["06_generalization"]
    assert set(loop["conditions"]) == {"static/demo", "static/wide", "moving/demo"}
    assert 0.0 <= loop["success_rate"] <= 1.0
    # the same starts with the lidar in place of the Kinect (more_sensors), reported beside it
    assert loop["sensor"].startswith("depth (57°") and loop["sensors"]["lidar"]["sensor"].startswith("lidar")
    assert set(loop["sensors"]["lidar"]["conditions"]) == set(loop["conditions"])
    assert 0.0 <= loop["grid_success_rate"] <= 1.0 and loop["grid_starts"] == loop["policies"]["time"]["grid_starts"]
    assert 0.0 <= loop["grid_reference_success_rate"] <= 1.0
    assert (run_dir / "grid.npz").is_file() and (run_dir / "figures" / "success_maps.png").is_file()
    figures = {p.stem for p in (run_dir / "figures").glob("*.png")}
    assert {
        "fig05_06_demos",
        "fig04_preprocessing",
        "em_convergence",
        "gmm_components",
        "gmr_tube",
        "model_selection",  # K = auto
        "fig09_position_velocity",  # task 2's numbers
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
    assert rec.recording_ids == {record.recording_id("task2-s1")}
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
        "world/grid/time/static",
        "world/grid/demonstrator/static",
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

    # The CLI with the same parameters: notebooks 01, 03 and 06's numbers.
    p, cli = STANDALONE, tmp_path / "cli"

    def run(argv):
        assert main([str(a) for a in argv]) == 0, capsys.readouterr().err
        return json.loads(capsys.readouterr().out)

    capsys.readouterr()
    demos = run(
        ["demos", "--task", p["task"], "--seed", p["seed"], "--n", p["n_demos"], "--heldout", p["n_heldout"]]
        + ["--out", cli]
    )
    fit = run(
        ["fit", "--demos", cli / "demos.npz", "--out", cli / "model.npz", "--seed", p["seed"]]
        + ["--samples", p["n_samples"], "--k-min", p["k_min"], "--k-max", p["k_max"], "--folds", p["n_folds"]]
    )
    rollout = run(
        ["rollout", "--task", p["task"], "--model", cli / "model.npz", "--seed", p["seed"]]
        + ["--starts", p["n_starts"], "--regions", "demo"]
    )
    assert metrics["01_demonstrations"] == demos["metrics"]
    for name in ("demos.npz", "heldout.npz"):
        for a, b in zip(RawDemos.load(cli / name), RawDemos.load(run_dir / name)):
            np.testing.assert_array_equal(a.time, b.time)
            np.testing.assert_array_equal(a.values, b.values)
            assert a.meta == b.meta
    enc = metrics["03_gmm_encoding"]
    assert enc["n_components"] == fit["n_components"] and enc["chosen"] == fit["chosen"]
    assert enc["k_values"] == fit["k_values"] == list(range(p["k_min"], p["k_max"] + 1))
    for key in ("log_likelihood", "bic", "score", "score_std"):
        assert enc[key] == pytest.approx(fit[key], rel=1e-9, abs=1e-12), key
    for key in ("scores", "heldout_rmse", "heldout_loglik", "bic_curve"):
        np.testing.assert_allclose(enc[key], fit[key], rtol=1e-9)
    np.testing.assert_allclose(
        Mixture.load(run_dir / "model.npz").means, Mixture.load(cli / "model.npz").means, rtol=1e-9, atol=1e-12
    )
    cli_loop = rollout["results"]["time"]["static"]["demo"]
    assert loop["conditions"]["static/demo"]["failed_starts"] == cli_loop["failed_starts"]
    assert loop["conditions"]["static/demo"]["n"] == cli_loop["n"] == p["n_starts"]
    assert loop["conditions"]["static/demo"]["success_rate"] == cli_loop["success_rate"]
    for key in ("min_clearance", "path_length", "time_to_goal"):
        a, b = loop["conditions"]["static/demo"][key], cli_loop[key]
        assert (a is None) == (b is None), key
        if a is not None:
            assert a["mean"] == pytest.approx(b["mean"], rel=1e-6), key
