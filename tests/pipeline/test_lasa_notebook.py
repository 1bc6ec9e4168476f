"""Notebook 08 (LASA stability): committed clean like the others, and executed by papermill on one shape."""

import json
import logging
from pathlib import Path

import nbformat
import pytest

from lfd.sweep import notebook_parameters

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOK = ROOT / "notebooks" / "08_lasa_stability.ipynb"


def test_committed_clean_with_the_other_notebooks_metadata():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    assert all(c.outputs == [] and c.execution_count is None for c in nb.cells if c.cell_type == "code")
    other = nbformat.read(ROOT / "notebooks" / "06_generalization.ipynb", as_version=4)
    assert nb.metadata == other.metadata and (nb.nbformat, nb.nbformat_minor) == (other.nbformat, other.nbformat_minor)
    assert {"shapes", "methods", "n_random", "seed", "run_dir"} <= set(notebook_parameters(NOTEBOOK))
    first_code = next(c for c in nb.cells if c.cell_type == "code")
    assert first_code.metadata.get("tags") == ["parameters"]


@pytest.mark.usefixtures("lfd_kernel")
def test_smoke_run_on_one_shape_has_every_method_and_figure(tmp_path):
    pytest.importorskip("gmr")
    pytest.importorskip("movement_primitives")
    import papermill as pm

    logging.getLogger("papermill").setLevel(logging.ERROR)
    run_dir = tmp_path / "run"
    pm.execute_notebook(
        str(NOTEBOOK),
        str(tmp_path / "08.ipynb"),
        kernel_name="lfd",
        progress_bar=False,
        cwd=str(tmp_path),
        # 2 demonstration durations instead of 6: the peers integrate step by step (the gmr package conditions its
        # mixture at every call, whatever the number of starts), so the horizon is the test's time; the stable
        # methods still have to be home by then (SEDS is within 1, CLF-DM, whose rate follows the horizon, 1.6)
        parameters={"shapes": ["Angle"], "n_random": 2, "horizon": 2.0, "run_dir": str(run_dir)},
    )
    metrics = json.loads((run_dir / "metrics.json").read_text())["08_lasa_stability"]
    methods = ["time_gmr", "state_gmr", "seds", "clf_dm", "gmr", "dmp"]
    # every method's row, and CLF-DM's projecting integrator as a row apart
    assert metrics["shapes"] == ["Angle"] and set(metrics["summary"]) == {*methods, "clf_dm_projected"}
    assert {f"lasa_{m}.png" for m in methods} <= {p.name for p in (run_dir / "figures").iterdir()}
    rows = (run_dir / "lasa_rows.csv").read_text().splitlines()
    assert len(rows) == 1 + len(methods) + 1
    # the stable methods bring every start home, CLF-DM's field by plain RK4 without any projection
    for m in ("seds", "clf_dm", "clf_dm_projected"):
        assert metrics["summary"][m]["shapes_all_reach"] == 1
    assert metrics["summary"]["clf_dm"]["mean_random_unprojected"] == 1.0
    assert metrics["summary"]["clf_dm"]["mean_pulled_steps"] == 0.0
