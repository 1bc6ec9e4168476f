"""The README: at most ~12 KB, its quick start runs as written, its numbers are docs/results', its links resolve."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import numpy as np
from helpers import stroke_curve, write_strokes

from lfd.cli.main import main
from lfd.sweep.publish import BEGIN, END

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results"
FENCE = re.compile(r"^```(\w*)\n(.*?)^```$", re.S | re.M)


def _text() -> str:
    return README.read_text(encoding="utf-8")


def _block(text: str) -> str:
    return text.split(BEGIN, 1)[1].split(END, 1)[0]


def test_the_readme_is_a_product_page_of_at_most_12_kb():
    assert len(_text().encode()) <= 12 * 1024


def _quick_start_blocks(text: str) -> tuple[str, str]:
    """The quick start's Python block and its command-line block."""
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    blocks = dict(FENCE.findall(section))
    return blocks["python"], blocks["bash"]


def test_the_quick_start_runs_as_written_on_a_folder_of_csv_demonstrations(tmp_path, monkeypatch):
    assert [lang for lang, _ in FENCE.findall(_text())].count("python") == 1, "one Python block, the quick start"
    python, _ = _quick_start_blocks(_text())
    (tmp_path / "my_demos").mkdir()
    write_strokes(tmp_path / "my_demos")
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(python, "README.md quick start", "exec"), ns)

    fit, mean, cov, stable, paths = (ns[k] for k in ("fit", "mean", "cov", "stable", "paths"))
    assert fit.data.columns == ("t", "x", "y", "vx", "vy")
    assert fit.mixture.info["units"] == {"t": "s", "x": "mm", "y": "mm", "vx": "mm/s", "vy": "mm/s"}
    assert mean.shape == (200, 4) and cov.shape == (200, 4, 4)
    np.testing.assert_allclose(cov, np.swapaxes(cov, 1, 2), atol=1e-9)
    assert np.linalg.eigvalsh(cov).min() > 0
    # The retrieved path follows the strokes' noise-free S (mm) from its start to its end.
    curve = stroke_curve()
    gap = np.min(np.linalg.norm(mean[:, None, :2] - curve[None], axis=2), axis=1)
    assert gap.max() < 5.0, gap.max()
    assert np.hypot(*(mean[0, :2] - curve[0])) < 15 and np.hypot(*(mean[-1, :2] - curve[-1])) < 15
    # The stable system: V decreases along its field at the demonstrated positions, and from both starts (one far
    # from every demonstration) the integration ends at the demonstrations' common end.
    model = stable.model
    assert np.hypot(*(model.target_ - curve[-1])) < 5.0
    assert (model.lyapunov_derivative(fit.data.X[:, 1:3]) < 0).all()
    assert paths.shape == (201, 2, 2) and np.linalg.norm(paths[-1] - model.target_, axis=1).max() < 5.0


def test_the_quick_starts_commands_run_as_written(tmp_path, monkeypatch, capsys):
    _, bash = _quick_start_blocks(_text())
    lines = [line.split("  #", 1)[0].strip() for line in bash.splitlines() if line.strip()]
    assert [shlex.split(line)[1] for line in lines] == ["import", "fit", "predict", "plot"]
    (tmp_path / "my_demos").mkdir()
    write_strokes(tmp_path / "my_demos")
    monkeypatch.chdir(tmp_path)
    for line in lines:
        argv = shlex.split(line)
        assert argv[0] == "lfd"
        assert main(argv[1:]) == 0, line
    out = capsys.readouterr().out
    assert "[mm]" in out  # the predictions' CSV header
    png = tmp_path / "results" / "mine" / "model.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_results_block_is_what_docs_results_publishes():
    text = _text()
    assert text.count(BEGIN) == 1 and text.count(END) == 1
    headline = (RESULTS / "headline.md").read_text(encoding="utf-8")
    assert _block(text).strip() == headline.strip(), "run `make reproduce` (or `lfd report --publish`), not an edit"
    summary = (RESULTS / "summary.md").read_text(encoding="utf-8")
    cells = re.findall(r"\| ([^|]*±[^|]*) ", headline)
    assert cells and all(f"| {c} |" in summary for c in cells)


def test_no_result_is_quoted_outside_the_block():
    """Outside the block and the code, no ± and no percentage; a decimal only as docs/results has it (Python's
    version, say), and paper sections (§4.4) are not numbers."""
    text = _text()
    outside = text.split(BEGIN)[0] + text.split(END)[1]
    prose = FENCE.sub("", outside)
    assert "±" not in prose and not re.search(r"\d\s*%", prose)
    published = " ".join((RESULTS / name).read_text(encoding="utf-8") for name in ("provenance.json", "summary.md"))
    decimals = re.findall(r"(?<![§\w.])\d+\.\d+(?![\w])", prose)
    assert all(d in published for d in decimals), [d for d in decimals if d not in published]


def test_the_readmes_links_resolve():
    targets = re.findall(r"\]\(([^)#]+)\)", _text())
    assert targets
    missing = [t for t in targets if not t.startswith("http") and not (ROOT / t).exists()]
    assert not missing, missing
