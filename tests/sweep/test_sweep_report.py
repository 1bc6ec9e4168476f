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
    (d / "run.json").write_text(
        json.dumps(
            {
                "status": status,
                "name": name,
                "key": "k",
                "error": None,
                "timing": {"total": 1.0, "notebooks": {"nb": 1.0}},
            }
        )
    )
    if metrics is not None:
        (d / "metrics.json").write_text(json.dumps(metrics))
    return d


def fake_sweep(sweep_dir: Path, grid: dict, report: ReportSpec, runs: list[str] | None = None) -> None:
    sweep_dir.mkdir(parents=True, exist_ok=True)
    (sweep_dir / "sweep.json").write_text(
        json.dumps(
            {
                "name": sweep_dir.name,
                "grid": grid,
                "grid_axes": list(grid),
                "report": report.to_json(),
                **({"run_names": runs} if runs is not None else {}),
            }
        )
    )


def table(md: str) -> list[list[str]]:
    """The first markdown table of a report, as rows of cells (header first, separator dropped)."""
    lines = md.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    rows = [line.strip("|").split("|") for line in lines[start:end]]
    return [[c.strip() for c in r] for r in rows if not set("".join(r)) <= set("-")]


GRID = {"task": ["t1"], "seed": [0, 1, 2], "k": [2, 3]}


def three_seeds(sweep_dir: Path) -> dict:
    values = {}
    for k in (2, 3):
        for seed in (0, 1, 2):
            m = {"fit": {"score": 10.0 * k + seed**2}, "zz_custom": {"value": -k * (seed + 1)}}
            fake_run(sweep_dir, f"t1-k{k}-s{seed}", {"task": "t1", "seed": seed, "k": k}, m)
            values[(k, seed)] = m
    return values


def test_columns_and_headers_come_from_the_report_section(tmp_path):
    sweep_dir = tmp_path / "s"
    values = three_seeds(sweep_dir)
    fake_sweep(
        sweep_dir,
        GRID,
        ReportSpec(
            columns=(Column("zz_custom.value", "my value [m]"), Column("fit.score", "the score")),
            plots=(Plot("fit.score", "k", "score", "score_vs_k.png"),),
        ),
    )
    written = {p.name for p in write_report(sweep_dir)}
    assert written == {"summary.csv", "summary.md", "score_vs_k.png"}
    rows = table((sweep_dir / "summary.md").read_text())
    assert rows[0] == ["task", "k", "runs", "my value [m]", "the score"]
    for row, k in zip(rows[1:], (2, 3)):
        custom = [values[(k, s)]["zz_custom"]["value"] for s in range(3)]
        score = [values[(k, s)]["fit"]["score"] for s in range(3)]
        assert row == [
            "t1",
            str(k),
            "3",
            f"{statistics.fmean(custom):.3g} ± {statistics.stdev(custom):.2g}",
            f"{statistics.fmean(score):.3g} ± {statistics.stdev(score):.2g}",
        ]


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


def test_the_report_tabulates_the_current_grid_and_lists_the_rest(tmp_path):
    sweep_dir = tmp_path / "s"
    three_seeds(sweep_dir)  # an earlier grid: k in {2, 3}
    current = [f"t1-k2-s{s}" for s in range(3)] + ["t1-k4-s0"]
    fake_sweep(sweep_dir, {"task": ["t1"], "seed": [0, 1, 2], "k": [2, 4]}, ReportSpec(), runs=current)
    write_report(sweep_dir)
    md = (sweep_dir / "summary.md").read_text()
    rows = table(md)
    assert [r[:3] for r in rows[1:]] == [["t1", "2", "3"]]
    assert md.count("\n3 complete and 0 failed runs; 1 of the grid not run yet;") == 1
    assert "- `t1-k4-s0`: not run yet" in md
    assert "3 folder(s) from an earlier grid" in md and "`t1-k3-s2`" in md and "lfd report --all" in md
    write_report(sweep_dir, include_all=True)
    md = (sweep_dir / "summary.md").read_text()
    assert [r[:3] for r in table(md)[1:]] == [["t1", "2", "3"], ["t1", "3", "3"]]
    assert "6 complete and 0 failed runs, including 3 not in the current grid" in md


def test_unreadable_runs_are_lines_of_the_report_not_crashes_or_silence(tmp_path):
    sweep_dir = tmp_path / "s"
    three_seeds(sweep_dir)
    (sweep_dir / "t1-k2-s0" / "run.json").write_text('{"status": "compl')  # truncated
    (sweep_dir / "t1-k2-s1" / "metrics.json").write_text("not json")
    (sweep_dir / "t1-k3-s0" / "metrics.json").unlink()
    (sweep_dir / "t1-k3-s1" / "run.json").write_text("[1, 2]")  # JSON, not an object
    (sweep_dir / "t1-k3-s2" / "run.json").unlink()  # interrupted
    fake_sweep(sweep_dir, GRID, ReportSpec(), runs=[f"t1-k{k}-s{s}" for k in (2, 3) for s in range(3)])
    write_report(sweep_dir)
    md = (sweep_dir / "summary.md").read_text()
    assert "1 complete and 4 failed runs; 1 of the grid not run yet" in md
    assert [r[:3] for r in table(md)[1:]] == [["t1", "2", "1 (+2 failed)"], ["t1", "3", "0 (+2 failed)"]]
    problems = md.split("## Problems")[1].split("##")[0]
    assert "`t1-k2-s0`: run.json is not valid JSON" in problems
    assert "`t1-k2-s1`: metrics.json is not valid JSON" in problems
    assert "`t1-k3-s0`: metrics.json is missing" in problems
    assert "`t1-k3-s1`: run.json does not hold a JSON object" in problems
    assert "`t1-k3-s2`: no run.json" in problems


def test_compare_flags_differences_beyond_the_seed_spread(tmp_path):
    spec = ReportSpec(columns=(Column("m.x", "x"), Column("m.y", "y")))
    grid = {"seed": [0, 1, 2], "k": [2, 3]}
    a_vals = {2: ([1.0, 1.1, 0.9], [5.0, 5.0, 5.0]), 3: ([2.0], [1.0])}
    b_vals = {2: ([1.05, 1.15, 0.95], [7.0, 7.1, 6.9]), 4: ([1.0, 2.0], [0.0, 0.0])}
    for name, vals in (("A", a_vals), ("B", b_vals)):
        for k, (xs, ys) in vals.items():
            for seed, (x, y) in enumerate(zip(xs, ys)):
                fake_run(tmp_path / name, f"k{k}-s{seed}", {"seed": seed, "k": k}, {"m": {"x": x, "y": y}})
        fake_sweep(tmp_path / name, grid, spec)
    import contextlib
    import io

    from lfd.cli.main import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["report", "--compare", str(tmp_path / "A"), str(tmp_path / "B")]) == 0
    rows = {(r[0], r[1]): r[2:] for r in table(out.getvalue())[1:]}
    sx = statistics.stdev([1.0, 1.1, 0.9])
    assert rows[("2", "x")] == [f"1 ± {sx:.2g}", f"1.05 ± {sx:.2g}", "+0.05", ""]  # within the spread
    sy = statistics.stdev([7.0, 7.1, 6.9])
    assert rows[("2", "y")] == ["5 ± 0", f"7 ± {sy:.2g}", "+2", "yes"]  # |2| > 0 + 0.1
    assert rows[("3", "x")] == ["2", "not in B", "–", ""]
    assert rows[("4", "y")][:2] == ["not in A", "0 ± 0"]
    assert "1 difference(s) beyond the seed spread" in out.getvalue()
    from lfd.sweep.compare import beyond_spread

    assert beyond_spread(1.0, 0.1, 3, 1.25, 0.1, 3) == "yes" and beyond_spread(1.0, 0.1, 3, 1.15, 0.1, 3) == ""
    assert beyond_spread(1.0, float("nan"), 1, 3.0, 0.1, 3) == "n < 2"


# --------------------------------------------------------------------------------------------- lfd report
def _report(capsys, *args) -> tuple[int, list[str], list[str]]:
    from lfd.cli.main import main

    capsys.readouterr()
    code = main(["report", *map(str, args)])
    captured = capsys.readouterr()
    return code, captured.out.splitlines(), captured.err.splitlines()


def test_report_refuses_what_is_not_a_sweep_folder_and_writes_nothing_there(tmp_path, capsys):
    results = tmp_path / "results"
    sweep_dir = results / "s"
    three_seeds(sweep_dir)
    fake_sweep(sweep_dir, GRID, ReportSpec())
    stage = sweep_dir / "_cache" / "t1-s0-abc"
    stage.mkdir(parents=True)
    (stage / "run.json").write_text(json.dumps({"status": "complete"}))
    (results / "t").mkdir()
    (results / "t" / "sweep.json").write_text("{}")
    (tmp_path / "empty").mkdir()
    (sweep_dir / "broken").mkdir()
    run = sweep_dir / "t1-k2-s0"
    for folder, message in [
        (run, f"{run}: is a run folder (it holds run.json), not a sweep folder; give its sweep folder {sweep_dir}"),
        (
            stage,
            f"{stage}: is a shared stage of a sweep (it holds run.json), not a sweep folder; give its sweep folder "
            f"{sweep_dir}",
        ),
        (
            sweep_dir / "_cache",
            f"{sweep_dir / '_cache'}: is a sweep's cache of shared stages, not a sweep folder; give its sweep "
            f"folder {sweep_dir}",
        ),
        (
            results,
            f"{results}: is a results folder of 2 sweep(s) (s, t), not a sweep folder; give one of them, e.g. "
            f"{sweep_dir}",
        ),
        (
            tmp_path / "empty",
            f"{tmp_path / 'empty'}: not a sweep folder (no sweep.json, which `lfd sweep` writes when it starts)",
        ),
        (tmp_path / "none", f"{tmp_path / 'none'}: no such sweep folder"),
        (run / "metrics.json", f"{run / 'metrics.json'}: is a file, not a sweep folder"),
    ]:
        before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
        assert _report(capsys, folder) == (2, [], [f"lfd report: error: {message}"])
        assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
    (results / "t" / "sweep.json").write_text('{"name": ')
    assert _report(capsys, results / "t") == (
        2,
        [],
        [
            f"lfd report: error: {results / 't' / 'sweep.json'}: sweep.json is not valid JSON "
            "(Expecting value: line 1 column 10 (char 9)); run `lfd sweep` again"
        ],
    )


def test_report_exits_with_the_number_of_unusable_runs_one_line_each(tmp_path, capsys):
    sweep_dir = tmp_path / "s"
    three_seeds(sweep_dir)
    names = [f"t1-k{k}-s{s}" for k in (2, 3) for s in range(3)]
    fake_sweep(sweep_dir, GRID, ReportSpec(), runs=names)
    files = [str(sweep_dir / "summary.csv"), str(sweep_dir / "summary.md")]
    assert _report(capsys, sweep_dir) == (0, files, [])
    fake_sweep(sweep_dir, GRID, ReportSpec(), runs=names + ["t1-k4-s0", "t1-k5-s0"])
    assert _report(capsys, sweep_dir) == (
        2,
        files,
        [f"lfd report: {sweep_dir / 't1-k4-s0'}: not run yet", f"lfd report: {sweep_dir / 't1-k5-s0'}: not run yet"],
    )

    (sweep_dir / "t1-k2-s0" / "metrics.json").unlink()
    (sweep_dir / "t1-k2-s1" / "metrics.json").write_text('{"fit": ')
    (sweep_dir / "t1-k2-s2" / "metrics.json").write_text("[1, 2]")
    (sweep_dir / "t1-k3-s0" / "metrics.json").write_text('{"fit": {"score": NaN}, "zz_custom": {"value": 1.0}}')
    (sweep_dir / "t1-k3-s1" / "metrics.json").write_text('{"fit": {"score": null}, "zz_custom": {"value": null}}')
    fake_run(sweep_dir, "t1-k4-s0", {"task": "t1", "seed": 0, "k": 4}, None, status="failed")
    st = json.loads((sweep_dir / "t1-k4-s0" / "run.json").read_text())
    st["error"] = {"notebook": "nb", "cell": 3, "ename": "RuntimeError", "evalue": "no luck\nsecond line"}
    (sweep_dir / "t1-k4-s0" / "run.json").write_text(json.dumps(st))
    (sweep_dir / "t1-k5-s0").mkdir()
    (sweep_dir / "t1-k5-s0" / ".running").write_text("{}")  # a job stopped before it wrote its status
    code, out, err = _report(capsys, sweep_dir)
    s = lambda name: sweep_dir / name  # noqa: E731
    assert err == [
        f"lfd report: {s('t1-k2-s0')}: metrics.json is missing",
        f"lfd report: {s('t1-k2-s1')}: metrics.json is not valid JSON (Expecting value: line 1 column 9 (char 8))",
        f"lfd report: {s('t1-k2-s2')}: metrics.json does not hold a JSON object",
        f"lfd report: {s('t1-k3-s0')}: metrics.json: fit.score is nan, not a finite number (an undefined metric is "
        "written as null)",
        f"lfd report: {s('t1-k3-s1')}: metrics.json holds no number",
        f"lfd report: {s('t1-k4-s0')}: failed in nb cell 3: RuntimeError: no luck",
        f"lfd report: {s('t1-k5-s0')}: interrupted before it finished (the next `lfd sweep` removes it and redoes "
        "the run)",
    ]
    assert code == 7 and out == files
    md = (sweep_dir / "summary.md").read_text()
    # the NaN run counts as failed in its row, not as complete
    assert [r[:3] for r in table(md)[1:]] == [
        ["t1", "2", "0 (+3 failed)"],
        ["t1", "3", "1 (+2 failed)"],
        ["t1", "4", "0 (+1 failed)"],
    ]
    assert "`t1-k3-s0`: metrics.json: fit.score is nan" in md
