"""Sweep files over the stand-in notebooks of tests/notebooks_fixtures/, shared by the sweep tests."""

from __future__ import annotations

import time
from pathlib import Path

import psutil

FIXTURES = Path(__file__).parent / "notebooks_fixtures"

#: Two runs (seeds 0, 1) of a_data (shared) and b_model.
GOOD = """
notebooks: [a_data, b_model]
shared: [a_data]
grid:
  task: [task1]
  seed: [0, 1]
  n_components: [2]
"""

#: A report section for the stand-in metrics of b_model.
REPORT = """
report:
  columns:
    - {metric: 03_gmm_encoding.score, header: score}
    - {metric: 06_generalization.success_rate, header: success}
  plots:
    - {metric: 03_gmm_encoding.score, x: n_components, ylabel: score, file: score_vs_k.png}
    - {metric: 06_generalization.success_rate, x: n_components, ylabel: success, file: success_vs_k.png}
"""


def write_sweep(path: Path, body: str) -> Path:
    """A sweep file at ``path`` over the fixture notebooks."""
    path.write_text(f"notebooks_dir: {FIXTURES}\n" + body)
    return path


def processes_in(folder: Path) -> list[psutil.Process]:
    """Every process whose working directory is ``folder`` or inside it."""
    prefix = str(folder.resolve())
    found = []
    for p in psutil.process_iter():
        try:
            cwd = p.cwd()
        except psutil.Error:
            continue
        if cwd == prefix or cwd.startswith(prefix + "/"):
            found.append(p)
    return found


def kernels_in(folder: Path) -> dict[str, psutil.Process]:
    """The kernels running in ``folder``'s runs, by run folder name."""
    out = {}
    for p in processes_in(folder):
        try:
            if any("ipykernel" in part for part in p.cmdline()):
                out[Path(p.cwd()).name] = p
        except psutil.Error:
            continue
    return out


def wait_for(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
