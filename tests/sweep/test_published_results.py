"""docs/results/ against the code: the published numbers are those the default sweep gives now.

What is covered: one run of the default sweep (task 1, K = 6, seed 0), its six notebooks executed through the sweep
machinery with the sweep file's parameters and published with ``lfd report --publish``. Every metric it gives must
equal, bit for bit, that run's row of docs/results/runs.csv: all of notebooks 01-05, and of notebook 06 the three
policies on the demo region's static, moving-box and moving-box + noise starts (the headline's static success of
each policy among them), with the Kinect and the lidar. Two cuts keep it cheap without changing a number: 06 leaves
out the wide region's and the noise condition's starts (50 each), and the success maps of the free space (2,144
rollouts) are checked on the published maps (docs/results/grids/): their shares are the row's free-space columns,
and one start in eight of each map, run again with this run's model, ends as the file has it. Every condition and
every grid start draws its own start and noise stream (``lfd.pipeline.start_seed``, one stream per start), so no
number depends on what else runs. The run is also the suite's run of the six notebooks under the sweep: 01 and 02
as the sweep's shared stage (copied into the run folder, their recordings re-stamped), 03-06 in the run's kernel;
every notebook's outputs, figures and recordings and the sweep's report are checked on its folder. The published
summary must be the mean and std of the published runs, so the one run ties the whole table to the code. When a
change of the code moves a number on purpose, run ``make reproduce`` (it republishes docs/results/ and the
README's block).
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import nbformat
import numpy as np
import pytest
import yaml

from lfd.cli.main import main
from lfd.evaluation.grid import NOT_RUN, OUTCOMES, GridResult
from lfd.models.mixture import Mixture
from lfd.pipeline.grid import grid_values, rerun_runs
from lfd.sweep import load_sweep, run_sweep, summarize
from lfd.viz import recording as record
from lfd.viz import viewer
from lfd.world.maps import load_map

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "docs" / "results"
DEFAULT_SWEEP = ROOT / "params" / "paper.yaml"
RUN = {"task": "task1", "n_components": 6, "seed": 0}
NOTEBOOKS = [
    "01_demonstrations",
    "02_preprocessing",
    "03_gmm_encoding",
    "04_gmr_retrieval",
    "05_control_policy",
    "06_generalization",
]
#: Notebook 06's conditions left out, as the sweep parameters that set their starts to none, and their metrics.
LEFT_OUT = {"n_wide": "static/wide", "n_noise": "noise/demo"}
#: One start in this many of the published success maps is run again (and the first of each outcome).
GRID_EVERY = 8


def _rows(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_the_published_sweep_is_the_default_sweep_as_it_is_now():
    assert yaml.safe_load((RESULTS / "sweep.yaml").read_text()) == yaml.safe_load(DEFAULT_SWEEP.read_text()), (
        "params/paper.yaml changed since docs/results/ was published: run `make reproduce`"
    )
    prov = json.loads((RESULTS / "provenance.json").read_text())
    sweep = load_sweep(DEFAULT_SWEEP)
    assert prov["sweep_file"] == "params/paper.yaml" and prov["runs"] == len(sweep.runs)
    assert sorted(r["name"] for r in _rows(RESULTS / "runs.csv")) == sorted(r.name for r in sweep.runs)
    assert isinstance(prov["wall_seconds"], float) and prov["git"]["commit"] != "unknown"


def test_the_published_summary_is_the_mean_and_std_of_the_published_runs():
    runs = _rows(RESULTS / "runs.csv")
    summary = _rows(RESULTS / "summary.csv")
    header = list(summary[0])
    group_by = tuple(header[: header.index("n_runs")])
    axes = {"name", *group_by, "seed"}
    rows = [
        {
            "parameters": {a: r[a] for a in group_by},
            "status": "complete",
            "metrics": {m: float(v) for m, v in r.items() if m not in axes and v != ""},
        }
        for r in runs
    ]
    computed = {tuple(s[g] for g in group_by): s for s in summarize(rows, group_by)}
    assert len(computed) == len(summary)
    for row in summary:
        mine = computed[tuple(row[g] for g in group_by)]
        assert int(row["n_runs"]) == mine["n_runs"] and int(row["n_failed"]) == 0
        for column, text in row.items():
            if ":" not in column:
                continue
            value = mine.get(column, math.nan)
            assert (text == "" and not math.isfinite(value)) or float(text) == value, (row[group_by[0]], column)


@pytest.mark.usefixtures("lfd_kernel")
def test_one_run_of_the_default_sweep_gives_its_published_metrics(tmp_path, capsys):
    data = yaml.safe_load(DEFAULT_SWEEP.read_text())
    assert set(data["grid"]) == set(RUN) and all(RUN[k] in v for k, v in data["grid"].items())
    data["grid"] = {k: [RUN[k]] for k in data["grid"]}  # the sweep file's axis order: the same run name
    data["notebooks_dir"] = str(ROOT / "notebooks")
    assert all(data["parameters"][k] > 0 for k in LEFT_OUT)
    data["parameters"].update(dict.fromkeys(LEFT_OUT, 0))
    assert data["parameters"]["grid_spacing"] > 0
    data["parameters"]["grid_spacing"] = 0  # the success maps: checked on the published grid file below
    sweep_file = tmp_path / "paper.yaml"
    sweep_file.write_text(yaml.safe_dump(data, sort_keys=False))
    results = tmp_path / "results"
    assert run_sweep(sweep_file, jobs=1, results_root=results, progress=False) == 0
    check_the_run_folder(results / "paper")
    out = tmp_path / "published"
    assert main(["report", str(results / "paper"), "--publish", str(out)]) == 0, capsys.readouterr().err

    (mine,) = _rows(out / "runs.csv")
    published = {r["name"]: r for r in _rows(RESULTS / "runs.csv")}[mine["name"]]
    assert set(mine) <= set(published), set(mine) - set(published)
    # runs.csv has the columns of every run (those of K = auto too); this run's others are empty, and so are those
    # of the conditions left out (and the wide success rate, which is static/wide's).
    left_out = {
        k
        for k, v in published.items()
        if v != "" and (any(f".conditions.{c}." in k for c in LEFT_OUT.values()) or k.endswith(".wide_success_rate"))
    }
    grid_columns = {k for k, v in published.items() if v != "" and ".grid_" in k}
    assert grid_columns and left_out.isdisjoint(grid_columns)
    left_out |= grid_columns
    assert left_out and {k for k, v in published.items() if v != "" and mine.get(k, "") == ""} == left_out
    # The pose error at the end is a median over every noisy condition's, noise/demo's among them.
    left_out |= {k for k in published if k.endswith(".pose_error_end") and ".conditions." not in k}
    # repr of the same double is the same text: this compares the numbers bit for bit.
    compared = [k for k in published if k not in left_out]
    assert len(compared) > 200
    differ = [f"{k}: {mine.get(k, '')} (published {published[k]})" for k in compared if mine.get(k, "") != published[k]]
    assert not differ, (
        f"{len(differ)} metrics of {mine['name']} differ from docs/results/runs.csv (if on purpose: make "
        "reproduce): " + "; ".join(differ[:5])
    )
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["cpu_seconds"] > 0 and prov["machine"]["cpu_count"] == len(os.sched_getaffinity(0))
    check_the_published_grid(results / "paper" / mine["name"] / "model.npz", published, grid_columns)


def check_the_published_grid(model_path: Path, published: dict, grid_columns: set) -> None:
    """The run's success maps as published (grids/RUN.npz): its free-space columns are the file's shares, and a
    share of its starts (one in :data:`GRID_EVERY`, and the first of each outcome) run again with the model this
    test fitted end as the file has them: outcome, time to goal and clearance, bit for bit. Each start's run is
    its own (its start, its noise stream), so any of them can be run alone."""
    result = GridResult.load(RESULTS / "grids" / f"{published['name']}.npz")
    policies = result.meta["policies"]
    assert result.meta["spacing"] == yaml.safe_load(DEFAULT_SWEEP.read_text())["parameters"]["grid_spacing"]
    values = grid_values(result, policies[0], policies, "static")
    flat = {f"06_generalization.policies.{p}.{k}": v for p, d in values.pop("policies").items() for k, v in d.items()}
    flat |= {f"06_generalization.{k}": v for k, v in values.items()}
    assert set(flat) == grid_columns
    assert all(float(published[k]) == v for k, v in flat.items()), {k: (published[k], v) for k, v in flat.items()}

    m, mixture = load_map(RUN["task"]), Mixture.load(model_path)
    chosen = {}
    for key, stored in result.runs.items():
        ran = np.flatnonzero(stored["outcome"] != NOT_RUN)
        firsts = [ran[stored["outcome"][ran] == o][:1] for o in range(len(OUTCOMES))]
        chosen[key] = np.union1d(ran[::GRID_EVERY], np.concatenate(firsts))
    # every policy's starts in one simulation per condition: each run is the one rerun_starts gives alone
    again = rerun_runs(m, mixture, result, chosen)
    for key, stored in result.runs.items():
        index, runs = chosen[key], again[key]
        np.testing.assert_array_equal([OUTCOMES.index(r.outcome) for r in runs], stored["outcome"][index])
        np.testing.assert_array_equal([r.time_to_goal for r in runs], stored["time_to_goal"][index])
        np.testing.assert_array_equal([r.min_clearance for r in runs], stored["min_clearance"][index])


def check_the_run_folder(sweep_dir: Path) -> None:
    """The run as the sweep left it: 01 and 02 executed once as the shared stage, every notebook without an error,
    its figures, data files and recordings (the shared stage's re-stamped with the run's id), and the report."""
    info = json.loads((sweep_dir / "sweep.json").read_text())
    assert (info["shared_executed"], info["executed"], info["failed"]) == (1, 1, 0)
    run = f"{RUN['task']}-K{RUN['n_components']}-s{RUN['seed']}"
    run_dir = sweep_dir / run
    status = json.loads((run_dir / "run.json").read_text())
    assert status["status"] == "complete", status["error"]
    for name in NOTEBOOKS:
        nb = nbformat.read(run_dir / f"{name}.ipynb", as_version=4)
        assert not [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"], name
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
    } <= {p.stem for p in (run_dir / "figures").glob("*.png")}
    for data in ("demos.npz", "processed.npz", "model.npz", "rollouts.npz"):
        assert (run_dir / data).is_file(), data
    files = record.recording_files(run_dir)
    assert [f.stem for f in files] == NOTEBOOKS
    rec = viewer.read_recording(files)
    assert rec.recording_ids == {record.recording_id(f"paper/{run}")}
    expected = {
        "world/map/obstacles",
        "world/map/moving_obstacle",
        "world/demos/raw/0",
        "world/demos/processed/9",
        "world/gmm/components/5",
        "world/gmr/tube",
        "controls/computed/v",
        "controls/recorded/v",
    }
    assert expected <= set(rec.entities), expected - set(rec.entities)
    for group in ("static/demo", "moving/demo"):  # each condition's rollouts: one entity per outcome
        poses = [e for e in rec.entities if e.startswith(f"world/rollouts/{group}/") and e.endswith("/poses")]
        assert poses and all(e.split("/")[-2] in record.OUTCOMES for e in poses), (group, poses)
    with open(sweep_dir / "summary.csv") as fh:
        (row,) = csv.DictReader(fh)
    assert (row["task"], row["n_components"], row["n_runs"]) == (RUN["task"], str(RUN["n_components"]), "1")
    assert f"| {RUN['task']} | {RUN['n_components']} |" in (sweep_dir / "summary.md").read_text()
