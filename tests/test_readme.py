"""The README: at most ~12 KB, its quick start runs as written, its numbers are docs/results', its links resolve."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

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


def _write_demos(folder: Path, n: int = 6, seed: int = 0) -> np.ndarray:
    """Quarter circles of radius ~1.5 m about (2, 1) in m at 50 Hz, 4-6 s of motion between 1 s still at each
    end, 2 mm noise: a user's CSV recordings. Returns where they end (the goal)."""
    rng = np.random.default_rng(seed)
    folder.mkdir()
    for i in range(n):
        motion = rng.uniform(4.0, 6.0)
        t = np.arange(0.0, motion + 2.0, 0.02)
        s = 0.5 - 0.5 * np.cos(np.pi * np.clip((t - 1.0) / motion, 0.0, 1.0))  # smooth start and stop
        r = 1.5 + rng.normal(0.0, 0.03)
        x = 2.0 - r * np.cos(0.5 * np.pi * s) + rng.normal(0.0, 0.002, len(t))
        y = 1.0 + r * np.sin(0.5 * np.pi * s) + rng.normal(0.0, 0.002, len(t))
        rows = "\n".join(f"{a:.3f},{b:.5f},{c:.5f}" for a, b, c in zip(t, x, y))
        (folder / f"demo{i}.csv").write_text("t [s],x [m],y [m]\n" + rows + "\n")
    return np.array([2.0, 2.5])


def test_the_quick_start_runs_as_written_on_a_folder_of_csv_demonstrations(tmp_path, monkeypatch):
    blocks = [code for lang, code in FENCE.findall(_text()) if lang == "python"]
    assert len(blocks) == 1, "the README has one Python block, the quick start"
    end = _write_demos(tmp_path / "my_demos")
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(blocks[0], "README.md quick start", "exec"), ns)

    fit, mean, cov, field, paths, goal = (ns[k] for k in ("fit", "mean", "cov", "field", "paths", "goal"))
    assert 2 <= fit.n_components <= 12 and fit.data.columns == ("t", "x", "y", "vx", "vy")
    assert mean.shape == (200, 4) and cov.shape == (200, 4, 4)
    np.testing.assert_allclose(cov, np.swapaxes(cov, 1, 2), atol=1e-12)
    assert np.linalg.eigvalsh(cov).min() > 0
    assert np.hypot(*(mean[0, :2] - [0.5, 1.0])) < 0.1 and np.hypot(*(mean[-1, :2] - end)) < 0.1  # m
    assert np.hypot(*(goal - end)) < 0.05
    # The stable system: V decreases along the field at every demonstrated position, and from both starts (one
    # far from every demonstration) the integration ends at the goal.
    assert (field.lyapunov_derivative(fit.data.X[:, 1:3]) < 0).all()
    assert paths.shape == (201, 2, 2) and np.linalg.norm(paths[-1] - goal, axis=1).max() < 0.02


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
