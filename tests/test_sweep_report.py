"""The sweep report (lfd.sweep.report) on sweep folders laid out by hand: no kernels, so every case is fast."""
from __future__ import annotations

import csv
import json
import statistics
from pathlib import Path

import pytest

from lfd.sweep import write_report
from lfd.sweep.spec import Column, Plot, ReportSpec


def fake_run(sweep_dir: Path, name: str, parameters: dict, metrics: dict | None, status: str = "complete") -> Path:
    """A run folder as the runner leaves it: run.json, parameters.json and metrics.json."""
    d = sweep_dir / name
    d.mkdir(parents=True)
    (d / "parameters.json").write_text(json.dumps(parameters))
    (d / "run.json").write_text(json.dumps({"status": status, "name": name, "key": "k", "error": None,
                                            "timing": {"total": 1.0, "notebooks": {"nb": 1.0}}}))
    if metrics is not None:
        (d / "metrics.json").write_text(json.dumps(metrics))
    return d


def fake_sweep(sweep_dir: Path, grid: dict, report: ReportSpec, runs: list[str] | None = None) -> None:
    sweep_dir.mkdir(parents=True, exist_ok=True)
    (sweep_dir / "sweep.json").write_text(json.dumps({"name": sweep_dir.name, "grid": grid,
                                                      "grid_axes": list(grid), "report": report.to_json(),
                                                      **({"run_names": runs} if runs is not None else {})}))


def table(md: str) -> list[list[str]]:
    """The first markdown table of a report, as rows of cells (header first, separator dropped)."""
    rows = [line.strip("|").split("|") for line in md.splitlines() if line.startswith("|")]
    rows = [[c.strip() for c in r] for r in rows if not set("".join(r)) <= set("-")]
    return rows


GRID = {"task": ["t1"], "seed": [0, 1, 2], "k": [2, 3]}


def three_seeds(sweep_dir: Path) -> dict:
    values = {}
    for k in (2, 3):
        for seed in (0, 1, 2):
            m = {"fit": {"score": 10.0 * k + seed ** 2}, "zz_custom": {"value": -k * (seed + 1)}}
            fake_run(sweep_dir, f"t1-k{k}-s{seed}", {"task": "t1", "seed": seed, "k": k}, m)
            values[(k, seed)] = m
    return values


def test_columns_and_headers_come_from_the_report_section(tmp_path):
    sweep_dir = tmp_path / "s"
    values = three_seeds(sweep_dir)
    fake_sweep(sweep_dir, GRID, ReportSpec(columns=(Column("zz_custom.value", "my value [m]"),
                                                    Column("fit.score", "the score")),
                                           plots=(Plot("fit.score", "k", "score", "score_vs_k.png"),)))
    written = {p.name for p in write_report(sweep_dir)}
    assert written == {"summary.csv", "summary.md", "score_vs_k.png"}
    rows = table((sweep_dir / "summary.md").read_text())
    assert rows[0] == ["task", "k", "runs", "my value [m]", "the score"]
    for row, k in zip(rows[1:], (2, 3)):
        custom = [values[(k, s)]["zz_custom"]["value"] for s in range(3)]
        score = [values[(k, s)]["fit"]["score"] for s in range(3)]
        assert row == ["t1", str(k), "3", f"{statistics.fmean(custom):.3g} ± {statistics.stdev(custom):.2g}",
                       f"{statistics.fmean(score):.3g} ± {statistics.stdev(score):.2g}"]


def test_without_a_report_section_every_metric_is_a_column(tmp_path):
    sweep_dir = tmp_path / "s"
    three_seeds(sweep_dir)
    fake_sweep(sweep_dir, GRID, ReportSpec())
    assert {p.name for p in write_report(sweep_dir)} == {"summary.csv", "summary.md"}
    rows = table((sweep_dir / "summary.md").read_text())
    assert rows[0] == ["task", "k", "runs", "fit.score", "zz_custom.value"]
    with open(sweep_dir / "summary.csv") as fh:
        csv_rows = list(csv.DictReader(fh))
    assert [(r["k"], r["n_runs"]) for r in csv_rows] == [("2", "3"), ("3", "3")]
    assert float(csv_rows[0]["fit.score:mean"]) == pytest.approx(statistics.fmean([20, 21, 24]))
