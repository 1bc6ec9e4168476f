"""docs/results/ against the code: the published numbers are those the default sweep gives now.

What is covered: one run of the default sweep (task 1, K = 6, seed 0), its six notebooks executed through the sweep
machinery with the sweep file's parameters and published with ``lfd report --publish``. Every metric it gives must
equal, bit for bit, that run's row of docs/results/runs.csv: all of notebooks 01-05, and of notebook 06 the three
policies on the demo region's static, moving-box and moving-box + noise starts (the headline's static success of
each policy among them), 317 of the row's 481 values. Two cuts keep it cheap without changing a number: 01-06 run
in one kernel (the sweep's cache of 01-02 only copies their files), and 06 leaves out the wide region's and the
noise condition's starts (50 each): every condition draws its own starts and noise streams
(``lfd.pipeline.start_seed``, one stream per start), so the others' numbers do not depend on them. The published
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

import pytest
import yaml

from lfd.cli.main import main
from lfd.sweep import load_sweep, run_sweep, summarize

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "docs" / "results"
DEFAULT_SWEEP = ROOT / "params" / "paper.yaml"
RUN = {"task": "task1", "n_components": 6, "seed": 0}
#: Notebook 06's conditions left out, as the sweep parameters that set their starts to none, and their metrics.
LEFT_OUT = {"n_wide": "static/wide", "n_noise": "noise/demo"}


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
    del data["shared"]
    assert all(data["parameters"][k] > 0 for k in LEFT_OUT)
    data["parameters"].update(dict.fromkeys(LEFT_OUT, 0))
    sweep_file = tmp_path / "paper.yaml"
    sweep_file.write_text(yaml.safe_dump(data, sort_keys=False))
    results = tmp_path / "results"
    assert run_sweep(sweep_file, jobs=1, results_root=results, progress=False) == 0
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
