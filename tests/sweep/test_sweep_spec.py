"""Sweep files and notebook parameter cells (lfd.sweep.spec), on the stand-in notebooks of tests/notebooks_fixtures/."""

from __future__ import annotations

import nbformat
import pytest
from sweep_helpers import FIXTURES, GOOD, REPORT, write_sweep

from lfd.sweep import SweepError, load_sweep, notebook_parameters, run_sweep, spec

pytestmark = pytest.mark.usefixtures("lfd_kernel")


# --------------------------------------------------------------------------------------------- parameters
def test_notebook_parameters_types_and_defaults():
    a = notebook_parameters(FIXTURES / "a_data.ipynb")
    assert list(a) == ["task", "seed", "n_items", "run_dir", "run_name"]
    assert a["n_items"].default == 3 and a["n_items"].annotation == "int"
    b = notebook_parameters(FIXTURES / "b_model.ipynb")
    k = b["n_components"]
    assert k.default == "auto" and k.annotation == "int | str"
    assert k.accepts(4) and k.accepts("auto")
    assert not k.accepts(4.5) and not k.accepts(True) and not k.accepts(None)
    assert b["fail"].accepts(False) and not b["fail"].accepts(0)
    assert spec.Parameter("x", 1.0, (float,), "float").accepts(2)


def test_parameters_cell_rules(tmp_path):
    with pytest.raises(SweepError, match="exactly one cell tagged 'parameters', found 2"):
        notebook_parameters(FIXTURES / "two_parameter_cells.ipynb")
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("import os\nx = os.getcwd()")
    cell.metadata["tags"] = ["parameters"]
    nb.cells = [cell]
    nbformat.write(nb, tmp_path / "bad.ipynb")
    with pytest.raises(SweepError, match="only plain assignments"):
        notebook_parameters(tmp_path / "bad.ipynb")
    cell.source = "x = os.getcwd()"
    nbformat.write(nb, tmp_path / "bad.ipynb")
    with pytest.raises(SweepError, match="not a literal"):
        notebook_parameters(tmp_path / "bad.ipynb")


@pytest.mark.parametrize(
    "body, match",
    [
        ("notebooks: [a_data, nope]\n", r"field 'notebooks\[1\]': unknown notebook 'nope'"),
        ("notebooks: [a_data]\nparameters: {n_itemz: 4}\n", "field 'parameters.n_itemz': unknown parameter 'n_itemz'"),
        (
            "notebooks: [a_data]\ngrid: {seed: [0, one]}\n",
            r"field 'grid.seed\[1\]': seed='one' has type str, but "
            r"a_data declares seed: int",
        ),
        ("notebooks: [b_model]\ngrid: {n_components: [2.5]}\n", r"n_components: int \| str"),
        ("notebooks: [b_model]\nparameters: {fail: 1}\n", "fail=1 has type int"),
        ("notebooks: [a_data]\nparameters: {run_dir: /tmp}\n", "parameter 'run_dir' is set by the runner"),
        (
            "notebooks: [a_data]\nrun_name: '../{task}-s{seed}'\ngrid: {task: [task1], seed: [0]}\n",
            r"run name '\.\./task1-s0'.* is not a plain folder name",
        ),
        ("notebooks: [a_data]\ngrid: {task: ['../../etc'], seed: [0]}\n", r"run name '\.\./\.\./etc-s0'"),
        ("notebooks: [a_data]\nrun_name: '/abs/{seed}'\ngrid: {seed: [0]}\n", "is not a plain folder name"),
        ("name: ../outside\nnotebooks: [a_data]\n", r"sweep name '\.\./outside' is not a plain folder name"),
        ("notebooks: [a_data]\nrun_name: 's{seed}'\ngrid: {seed: [0, 1], n_items: [3, 4]}\n", "gives 's0' for both"),
        ("notebooks: [a_data]\ngrid: {task: [nomap]}\n", "no such map file"),
        ("notebooks: [a_data, b_model]\nshared: [b_model]\n", "field 'shared': must list the first notebooks"),
        ("notebooks: [a_data]\njobs: 3\n", "field 'jobs': unknown key"),
        ("notebooks: [a_data]\ngrid: {seed: 3}\n", "field 'grid.seed': must be a non-empty list"),
        ("notebooks: [a_data]\noverrides: [{when: {seed: 0}}]\n", r"field 'overrides\[0\]'"),
        ("notebooks: [a_data]\noverrides: [{when: {sed: 0}, set: {}}]\n", r"overrides\[0\].when.sed"),
        ("notebooks: a_data\n", "field 'notebooks': must be a non-empty list"),
        ("notebooks: [a_data]\ntimeout: -1\n", "field 'timeout'"),
        ("notebooks: [a_data\n", "not valid YAML"),
    ],
)
def test_bad_sweep_files_are_one_line_errors(tmp_path, body, match):
    path = write_sweep(tmp_path / "bad.yaml", body)
    with pytest.raises(SweepError, match=match) as info:
        load_sweep(path, results_root=tmp_path / "results")
    message = str(info.value)
    assert "\n" not in message and str(path) in message


def test_good_sweep_resolves_runs_and_shares_stages(tmp_path):
    sweep = load_sweep(
        write_sweep(tmp_path / "good.yaml", GOOD + "parameters: {n_items: 5}\n"), results_root=tmp_path / "results"
    )
    assert sweep.name == "good"
    assert [r.name for r in sweep.runs] == ["task1-K2-s0", "task1-K2-s1"]
    assert all(r.parameters["n_items"] == 5 and r.parameters["fail"] is False for r in sweep.runs)
    # One shared stage per seed: a_data declares seed, not n_components.
    assert len(sweep.shared_stages) == 2 and len({r.shared_key for r in sweep.runs}) == 2
    again = load_sweep(tmp_path / "good.yaml", results_root=tmp_path / "results")
    assert [r.key for r in again.runs] == [r.key for r in sweep.runs]  # keys are reproducible
    grid_k = load_sweep(
        write_sweep(tmp_path / "k.yaml", GOOD.replace("[2]", "[2, auto]")), results_root=tmp_path / "results"
    )
    assert len(grid_k.runs) == 4 and len(grid_k.shared_stages) == 2  # K does not redo the demos


def test_missing_kernel_is_a_clear_error(tmp_path):
    path = write_sweep(tmp_path / "k.yaml", GOOD + "kernel: no-such-kernel\n")
    with pytest.raises(SweepError, match="kernel 'no-such-kernel' is not registered.*ipykernel install"):
        run_sweep(path, results_root=tmp_path / "results", progress=False)


# --------------------------------------------------------------------------------------------- report section
def test_report_section_is_read_and_defaults_come_from_the_grid(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path / "r.yaml", GOOD + REPORT), results_root=tmp_path)
    assert [(c.metric, c.header) for c in sweep.report.columns] == [
        ("03_gmm_encoding.score", "score"),
        ("06_generalization.success_rate", "success"),
    ]
    assert [p.file for p in sweep.report.plots] == ["score_vs_k.png", "success_vs_k.png"]
    assert sweep.report.axes(list(sweep.grid)) == ("task", "n_components")  # every axis but seed
    assert spec.ReportSpec.from_json(sweep.report.to_json()) == sweep.report
    plain = load_sweep(write_sweep(tmp_path / "p.yaml", GOOD), results_root=tmp_path).report
    assert plain.columns is None and plain.plots == () and plain.group_by is None
    grouped = load_sweep(
        write_sweep(tmp_path / "g.yaml", GOOD + "report: {group_by: [n_components, task]}\n"), results_root=tmp_path
    ).report
    assert grouped.axes(["task", "seed", "n_components"]) == ("n_components", "task")


@pytest.mark.parametrize(
    "section, match",
    [
        ("report: [a]", "field 'report': must be a mapping"),
        ("report: {colums: []}", "field 'report.colums': unknown key"),
        ("report: {group_by: [tsk]}", r"field 'report.group_by\[0\]': 'tsk' is not a parameter"),
        ("report: {group_by: [task, seed]}", "holds over='seed'"),
        ("report: {columns: [{metric: score}]}", r"field 'report.columns\[0\].metric': 'score' is not a metrics key"),
        ("report: {columns: [{metric: a.b, header: 'x|y'}]}", r"columns\[0\].header"),
        ("report: {columns: [{metric: a.b, head: x}]}", r"field 'report.columns\[0\]'"),
        ("report: {plots: [{metric: a.b, x: n_components, file: ../x.png}]}", r"plots\[0\].file"),
        ("report: {plots: [{metric: a.b, x: K, file: x.png}]}", r"plots\[0\].x': 'K'"),
        ("report: {plots: [{metric: a.b, file: x.png}]}", r"field 'report.plots\[0\]': must be a mapping"),
        ("report: {headline: {task: task1}}", "field 'report.headline': must be a list"),
        ("report: {headline: [task1]}", r"field 'report.headline\[0\]': must be a mapping"),
        ("report: {group_by: [task], headline: [{seed: 0}]}", r"headline\[0\].seed': not a parameter of the rows"),
        ("report: {headline: [{task: [task1, task2]}]}", r"headline\[0\].task': must be one value"),
    ],
)
def test_bad_report_sections_are_one_line_errors(tmp_path, section, match):
    path = write_sweep(tmp_path / "bad.yaml", GOOD + section + "\n")
    with pytest.raises(SweepError, match=match) as info:
        load_sweep(path, results_root=tmp_path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)
