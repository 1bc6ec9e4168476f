"""Publishing a sweep (lfd.sweep.publish, ``lfd report --publish``): what is written, what is refused, and that a
reader never sees half a publication. Sweep folders are laid out by hand with the keys the sweep file gives, so
every case but the last (a real sweep through the CLI) is fast."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pytest
from sweep_helpers import GOOD, REPORT, write_sweep

from lfd.cli.main import main
from lfd.sweep import load_sweep, publish
from lfd.sweep.layout import SWEEP_FILE
from lfd.sweep.publish import BEGIN, END, publish_results, replace_block
from lfd.sweep.spec import SweepError

#: The fixtures' report section, with K as a column as the default sweep has it.
REPORT_WITH_K = REPORT.replace(
    "  columns:\n",
    "  columns:\n    - {metric: 03_gmm_encoding.n_components, header: K}\n"
    '    - {metric: 06_generalization.sensors.lidar.policies.stable.moving_success_rate, header: "moving, lidar"}\n',
)
README = f"# a project\n\nbefore\n\n{BEGIN}\nold numbers 0.5\n{END}\n\nafter\n"


def _metrics(seed: int, k: int) -> dict:
    return {
        "03_gmm_encoding": {"score": seed + 0.1 * k + 1e-13, "n_components": k},
        "06_generalization": {
            "success_rate": 1.0 / (1 + seed + k),
            "note": "text",
            "sensors": {"lidar": {"policies": {"stable": {"moving_success_rate": 0.5}}}},
        },
    }


def laid_out_sweep(tmp_path: Path, *, seeds=(0, 1), ks=(2, 3), plots: bool = False) -> tuple[Path, Path]:
    """A finished sweep folder as the runner leaves it, with the run keys its sweep file gives: (folder, file).
    Its report draws the plots only when asked (``plots``): drawing them was most of a publication's time, and only
    the first test looks at them."""
    grid = f"grid:\n  task: [task1]\n  seed: {list(seeds)}\n  n_components: {list(ks)}\n"
    report = REPORT_WITH_K if plots else REPORT_WITH_K.split("  plots:\n")[0]
    sweep_file = write_sweep(tmp_path / "pub.yaml", GOOD.split("grid:")[0] + grid + report)
    results = tmp_path / "results"
    sweep = load_sweep(sweep_file, results_root=results)
    sweep_dir = sweep.directory
    commit = {"commit": "c0ffee" + "0" * 34, "dirty": False}
    machine = {"python": "3.11.7 (cpython)", "platform": "Linux-x", "host": "h", "cpu_count": 2}
    for run in sweep.runs:
        d = sweep_dir / run.name
        d.mkdir(parents=True)
        p = run.parameters
        (d / "parameters.json").write_text(json.dumps(p))
        (d / "metrics.json").write_text(json.dumps(_metrics(p["seed"], p["n_components"])))
        status = {
            "status": "complete",
            "name": run.name,
            "key": run.key,
            "error": None,
            "timing": {"total": 2.5, "notebooks": {"b_model": 2.0}},
            "provenance": {"git": commit, **machine, "versions": {"numpy": "2"}},
            "shared": "task1-stage",
        }
        (d / "run.json").write_text(json.dumps(status))
    # The grid's shared stage, and one an earlier grid left in _cache (not part of this publication).
    for name, total in (("task1-stage", 1.0), ("task1-old-stage", 100.0)):
        (sweep_dir / "_cache" / name).mkdir(parents=True)
        stage = {
            "status": "complete",
            "kind": "shared",
            "timing": {"total": total},
            "provenance": {"git": commit, "versions": {"numpy": "2"}},
        }
        (sweep_dir / "_cache" / name / "run.json").write_text(json.dumps(stage))
    info = {
        "name": sweep.name,
        "source": str(sweep_file),
        "jobs": 2,
        "runs": len(sweep.runs),
        "run_names": [r.name for r in sweep.runs],
        "grid": sweep.grid,
        "grid_axes": list(sweep.grid),
        "report": sweep.report.to_json(),
        "started": "2026-01-01T10:00:00+0000",
        "finished": "2026-01-01T10:07:30+0000",
        "git": commit,
        "state": "finished",
        "wall_seconds": 450.2,
        "cpu_seconds": 830.7,
        "machine": machine,
        "executor": "local processes",
        "executed": len(sweep.runs),
        "shared_executed": 0,
        "skipped": 0,
        "command": "python -m lfd sweep pub.yaml",
    }
    (sweep_dir / SWEEP_FILE).write_text(json.dumps(info))
    return sweep_dir, sweep_file


def _csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_publishing_writes_the_report_every_run_and_the_provenance(tmp_path):
    sweep_dir, sweep_file = laid_out_sweep(tmp_path, plots=True)
    readme = tmp_path / "README.md"
    readme.write_text(README)
    out = tmp_path / "docs" / "results"
    written = publish_results(sweep_dir, out, readme=readme)

    names = {p.name for p in out.iterdir()}
    assert names == {
        "README.md",
        "headline.md",
        "provenance.json",
        "runs.csv",
        "summary.csv",
        "summary.md",
        "sweep.yaml",
        "score_vs_k.png",
        "success_vs_k.png",
    }
    assert written[-1] == readme and {p.name for p in written[:-1]} == names
    # The report is the sweep folder's own, byte for byte.
    for name in ("summary.csv", "summary.md", "score_vs_k.png"):
        assert (out / name).read_bytes() == (sweep_dir / name).read_bytes()
    assert (out / "sweep.yaml").read_bytes() == sweep_file.read_bytes()

    # Every run's metrics as metrics.json holds them: the same doubles, not rounded.
    rows = {r["name"]: r for r in _csv(out / "runs.csv")}
    assert set(rows) == {"task1-K2-s0", "task1-K3-s0", "task1-K2-s1", "task1-K3-s1"}
    for name, row in rows.items():
        m = json.loads((sweep_dir / name / "metrics.json").read_text())
        assert float(row["03_gmm_encoding.score"]) == m["03_gmm_encoding"]["score"]
        assert float(row["06_generalization.success_rate"]) == m["06_generalization"]["success_rate"]
        assert int(row["seed"]) == json.loads((sweep_dir / name / "parameters.json").read_text())["seed"]
        assert "06_generalization.note" not in row  # text is not a metric

    prov = json.loads((out / "provenance.json").read_text())
    assert prov["git"]["commit"].startswith("c0ffee") and prov["git"]["dirty"] is False
    assert prov["wall_seconds"] == 450.2 and prov["cpu_seconds"] == 830.7
    assert prov["machine"]["cpu_count"] == 2 and prov["machine"]["platform"] == "Linux-x"
    assert prov["runs"] == 4 and prov["shared_stages"] == 1 and prov["job_seconds"] == pytest.approx(4 * 2.5 + 1.0)
    assert prov["sweep_file"] == str(sweep_file) and prov["runs_checked_current"] is True
    assert prov["versions"] == {"numpy": "2"} and prov["started"].startswith("2026-01-01T10:00")

    # The README's block is headline.md; the rest of the README is untouched.
    headline = (out / "headline.md").read_text()
    text = readme.read_text()
    assert text == README.replace("old numbers 0.5", headline.rstrip())
    assert "7 min 30 s" in headline and "13 min 51 s" in headline and "c0ffee0" in headline
    assert "[summary.md](docs/results/summary.md)" in headline  # a link from the README's folder
    table = [line for line in headline.splitlines() if line.startswith("| task1")]
    assert table[0].split(" | ")[:3] == ["| task1", "2", "2 ± 0"]  # K asked, then K used (n_components)
    assert all(cell.strip() in (out / "summary.md").read_text() for line in table for cell in line.split("|"))
    # a column of another sensor's runs is headed as such, and the text says what it is
    assert "| (moving box, lidar) |" in headline and "Columns marked lidar: the same starts" in headline


def test_the_headline_shows_the_rows_the_sweep_file_selects_and_summary_md_all(tmp_path):
    sweep_dir, _ = laid_out_sweep(tmp_path, ks=(2, 3, 4))
    info = json.loads((sweep_dir / SWEEP_FILE).read_text())
    info["report"]["headline"] = [{"n_components": 3}, {"task": "task1", "n_components": 4}]
    (sweep_dir / SWEEP_FILE).write_text(json.dumps(info))
    for run in ("task1-K2-s0", "task1-K3-s0", "task1-K4-s1"):  # success maps: published for the headline's runs
        (sweep_dir / run / "grid.npz").write_bytes(run.encode())
    out = tmp_path / "docs" / "results"
    publish_results(sweep_dir, out, check_current=False)
    assert {p.name: p.read_bytes() for p in (out / "grids").iterdir()} == {
        "task1-K3-s0.npz": b"task1-K3-s0",
        "task1-K4-s1.npz": b"task1-K4-s1",
    }
    assert "[`grids`](grids)" in (out / "README.md").read_text()
    headline = (out / "headline.md").read_text()
    ks = [line.split(" | ")[1] for line in headline.splitlines() if line.startswith("| task1")]
    assert ks == ["3", "4"] and "`report.headline`" in headline
    summary = (out / "summary.md").read_text()
    assert [line.split(" | ")[1] for line in summary.splitlines() if line.startswith("| task1")] == ["2", "3", "4"]


def test_republishing_replaces_the_whole_folder_and_leaves_nothing_behind(tmp_path):
    sweep_dir, _ = laid_out_sweep(tmp_path)
    out = tmp_path / "results-published"
    publish_results(sweep_dir, out)
    (out / "left-over-plot.png").write_bytes(b"old")
    publish_results(sweep_dir, out)
    assert not (out / "left-over-plot.png").exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_a_failed_swap_keeps_the_old_publication(tmp_path, monkeypatch):
    sweep_dir, _ = laid_out_sweep(tmp_path)
    out = tmp_path / "pub"
    publish_results(sweep_dir, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real_rename = os.rename

    def rename(src, dst):
        if Path(dst) == out and not str(src).endswith("-old"):  # the new folder into place fails (after the old
            # one was moved aside), as on a full disk
            raise OSError(28, "No space left on device", str(dst))
        real_rename(src, dst)

    monkeypatch.setattr(publish.os, "rename", rename)
    with pytest.raises(OSError, match="No space left"):
        publish_results(sweep_dir, out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def _edit_json(path: Path, **changes) -> None:
    data = json.loads(path.read_text())
    data.update(changes)
    path.write_text(json.dumps(data))


@pytest.mark.parametrize(
    "spoil, message",
    [
        (
            lambda d: _edit_json(d / "task1-K3-s1" / "run.json", status="failed"),
            r"1 run\(s\) .* task1-K3-s1 \(failed\)",
        ),
        (lambda d: (d / "task1-K2-s0" / "run.json").unlink(), r"task1-K2-s0 \(incomplete\)"),
        (lambda d: _edit_json(d / SWEEP_FILE, state="running"), r"did not finish \(state 'running'\)"),
        (lambda d: _edit_json(d / "task1-K2-s1" / "run.json", key="0123"), r"1 run\(s\) are not those .* task1-K2-s1"),
        (
            lambda d: _edit_json(
                d / SWEEP_FILE, run_names=[*json.loads((d / SWEEP_FILE).read_text())["run_names"], "x"]
            ),
            r"x \(not run\)",
        ),
    ],
    ids=["failed run", "unfinished run", "unfinished sweep", "stale run", "missing run"],
)
def test_only_a_finished_complete_and_current_sweep_is_published(tmp_path, spoil, message):
    sweep_dir, _ = laid_out_sweep(tmp_path)
    spoil(sweep_dir)
    readme = tmp_path / "README.md"
    readme.write_text(README)
    with pytest.raises(SweepError, match=message):
        publish_results(sweep_dir, tmp_path / "pub", readme=readme)
    assert not (tmp_path / "pub").exists() and readme.read_text() == README


def test_a_changed_sweep_file_makes_every_run_stale(tmp_path):
    sweep_dir, sweep_file = laid_out_sweep(tmp_path)
    sweep_file.write_text(sweep_file.read_text().replace("n_components: [2, 3]", "n_components: [2, 4]"))
    with pytest.raises(SweepError, match=r"not those .*pub.yaml gives with the code as it is now"):
        publish_results(sweep_dir, tmp_path / "pub")
    # knowingly (lfd report --older-runs): it says so
    assert main(["report", str(sweep_dir), "--publish", str(tmp_path / "pub"), "--older-runs"]) == 0
    assert json.loads((tmp_path / "pub" / "provenance.json").read_text())["runs_checked_current"] is False
    assert "not checked" in (tmp_path / "pub" / "README.md").read_text()


def test_a_folder_not_written_by_publishing_is_not_replaced_nor_a_readme_without_a_block(tmp_path):
    sweep_dir, _ = laid_out_sweep(tmp_path)
    mine = tmp_path / "notes"
    mine.mkdir()
    (mine / "draft.md").write_text("mine")
    with pytest.raises(SweepError, match=r"notes: exists and was not written by `lfd report --publish`"):
        publish_results(sweep_dir, mine)
    assert (mine / "draft.md").read_text() == "mine"
    readme = tmp_path / "README.md"
    readme.write_text("# no block\n")
    with pytest.raises(SweepError, match=r"README.md: needs one results block"):
        publish_results(sweep_dir, tmp_path / "pub", readme=readme)
    assert not (tmp_path / "pub").exists()


def test_replace_block_keeps_everything_outside_the_markers():
    assert replace_block(README, "new") == README.replace("old numbers 0.5", "new")
    for broken in (
        README.replace(END, ""),
        README + BEGIN,
        README.replace(BEGIN, "@").replace(END, BEGIN).replace("@", END),
    ):
        with pytest.raises(SweepError, match="needs one results block"):
            replace_block(broken, "new")


def test_the_cli_publishes_and_refuses_options_that_do_not_go_with_publishing(tmp_path, capsys):
    sweep_dir, _ = laid_out_sweep(tmp_path)
    readme = tmp_path / "README.md"
    readme.write_text(README)
    out = tmp_path / "published"
    assert main(["report", str(sweep_dir), "--publish", str(out), "--readme", str(readme)]) == 0
    printed = capsys.readouterr().out.split()
    assert str(out / "provenance.json") in printed and printed[-1] == str(readme)
    assert (out / "headline.md").read_text().rstrip() in readme.read_text()
    assert main(["report", str(sweep_dir), "--readme", str(readme)]) == 2
    assert "--readme goes with --publish" in capsys.readouterr().err
    assert main(["report", str(sweep_dir), "--older-runs"]) == 2
    assert "--older-runs goes with --publish" in capsys.readouterr().err
    assert main(["report", str(sweep_dir), "--publish", str(out), "--all"]) == 2
    assert "--all does not go with --publish" in capsys.readouterr().err
    (sweep_dir / "task1-K2-s0" / "run.json").unlink()
    assert main(["report", str(sweep_dir), "--publish", str(out)]) == 2
    assert "1 run(s) of the grid are not complete, so nothing is published" in capsys.readouterr().err
