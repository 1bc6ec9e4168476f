"""Notebook 10 (incremental learning): committed clean and parameterised, and executed with tiny parameters."""

from __future__ import annotations

import logging
from pathlib import Path

import nbformat
import pytest
import yaml

from lfd.pipeline import artifacts as notebook
from lfd.sweep import notebook_parameters
from lfd.viz import viewer

ROOT = Path(__file__).resolve().parents[2]
PATH = ROOT / "notebooks" / "10_incremental.ipynb"


def test_notebook_is_committed_clean_with_its_parameters_first():
    nb = nbformat.read(PATH, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.outputs == [] and c.execution_count is None for c in code)
    assert "parameters" in code[0].metadata.get("tags", [])
    params = notebook_parameters(PATH)
    assert {"task", "seed", "n_demos", "forgetting", "forgetting_factors", "box_shift", "run_dir"} <= set(params)


@pytest.mark.usefixtures("lfd_kernel")
def test_notebook_runs_on_tiny_parameters(tmp_path):
    import papermill as pm

    logging.getLogger("papermill").setLevel(logging.ERROR)
    # Task 1 with a 30 s time limit instead of 60: the robot reaches its goal in 13 to 19 s when it does, and the
    # map change's failed starts (the old model on the moved box, most of its closed loops) run to the limit.
    task = yaml.safe_load((ROOT / "params" / "task1.yaml").read_text())
    task["simulation"]["time_limit"] = 30.0
    (tmp_path / "task1_30s.yaml").write_text(yaml.safe_dump(task))
    tiny = dict(
        task=str(tmp_path / "task1_30s.yaml"),
        seed=1,
        n_demos=3,
        n_heldout=1,
        n_samples=30,
        n_components=2,
        n_orders=2,
        n_starts=1,
        n_new_demos=2,
        run_dir=str(tmp_path),
    )
    pm.execute_notebook(
        str(PATH),
        str(tmp_path / "10_incremental.ipynb"),
        parameters=tiny,
        kernel_name="lfd",
        progress_bar=False,
        cwd=str(tmp_path),
    )
    metrics = notebook.read_metrics(tmp_path)["10_incremental"]
    assert metrics["n_components"] == 2 and len(metrics["growth_loglik"]) == 2
    assert len(metrics["growth_loglik"][0]) == len(metrics["batch_loglik_curve"]) == 3
    for key in (
        "loglik_rel",
        "rmse_rel",
        "order_spread_loglik",
        "success",
        "batch_success",
        "success_new_1",
        "success_old_0_001",
        "final_success_new_0_001",
        "final_success_old_1",
        "batch_new_success",
        "old_model_success_new",
    ):
        assert key in metrics, key
    assert len(metrics["success_new_0_001"]) == 3 and all(0.0 <= s <= 1.0 for s in metrics["success_old_1"])
    assert {p.stem for p in (tmp_path / "figures").glob("*.png")} == {
        "growth",
        "map_change_success",
        "map_change_paths",
    }
    assert "world/gmr/mean" in viewer.read_recording(tmp_path).entities
