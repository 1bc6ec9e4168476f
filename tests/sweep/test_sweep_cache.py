"""Cache keys from the notebooks' real import closure (lfd.sweep.cache)."""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

from lfd.sweep import cache, load_sweep

ROOT = Path(__file__).resolve().parents[2]
SHARED = ["01_demonstrations", "02_preprocessing"]
ALL = SHARED + ["03_gmm_encoding", "04_gmr_retrieval", "05_control_policy", "06_generalization"]


def notebooks(names):
    return [ROOT / "notebooks" / f"{n}.ipynb" for n in names]


def write_package(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def test_closure_follows_every_kind_of_import(tmp_path):
    pkg = write_package(
        tmp_path / "lfd",
        {
            "__init__.py": "",
            "a.py": "from lfd import b\n",
            "b.py": "def f():\n    from .sub import c\n",  # relative, inside a function
            "sub/__init__.py": "from . import d\n",
            "sub/c.py": "import lfd.e\n",
            "sub/d.py": "from ..f import thing as _\n",  # two levels up
            "e.py": "x = 1\n",
            "f.py": "thing = 1\nDATA = 'data'\nMODEL = 'model.urdf'\n",
            "data/table.csv": "1,2\n",
            "data/deeper/more.csv": "3\n",
            "model.urdf": "<robot/>\n",
            "g.py": "import importlib\n\ndef load(what):\n    return importlib.import_module(f'lfd.plug.{what}')\n",
            "plug/__init__.py": "",
            "plug/one.py": "",
            "outside.py": "import lfd.a\n",
            "unused.urdf": "<robot/>\n",
        },
    )
    got = {str(p.relative_to(pkg)) for p in cache.import_closure({"lfd.a"}, pkg)}
    assert got == {
        "__init__.py",
        "a.py",
        "b.py",
        "sub/__init__.py",
        "sub/c.py",
        "sub/d.py",
        "e.py",
        "f.py",
        "data/table.csv",
        "data/deeper/more.csv",
        "model.urdf",
    }
    # An attribute import stands for its module; a computed import_module name for everything under its prefix.
    got = {str(p.relative_to(pkg)) for p in cache.import_closure({"lfd.g.load", "numpy"}, pkg)}
    assert got == {"__init__.py", "g.py", "plug/__init__.py", "plug/one.py"}


def test_notebook_imports_read_every_code_cell_with_ipython_syntax(tmp_path):
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_code_cell("%matplotlib inline\nfrom lfd.pipeline import artifacts"),
        nbformat.v4.new_markdown_cell("import lfd.not_code"),
        nbformat.v4.new_code_cell("!ls\ndef f():\n    import lfd.evaluation.rollout as r\n"),
        nbformat.v4.new_code_cell("this is not python ("),
    ]
    nbformat.write(nb, tmp_path / "n.ipynb")
    names = cache.notebook_imports([tmp_path / "n.ipynb"])
    assert {"lfd.pipeline.artifacts", "lfd.evaluation.rollout"} <= names and "lfd.not_code" not in names


def test_closure_holds_every_module_the_notebooks_import_at_run_time(tmp_path):
    """Independent oracle: execute the notebooks' import statements in a fresh interpreter and list the lfd files
    that Python loaded; function-level imports only add to the closure, so it must hold all of them."""
    statements = []
    for path in notebooks(ALL):
        for cell in nbformat.read(path, as_version=4).cells:
            if cell.cell_type == "code" and "parameters" not in cell.metadata.get("tags", []):
                tree = ast.parse(cell.source)
                statements += [ast.unparse(n) for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))]
    code = "\n".join(statements) + (
        "\nimport sys, json\nprint(json.dumps(sorted({m.__file__ for n, m in sys.modules.items()"
        " if (n == 'lfd' or n.startswith('lfd.')) and getattr(m, '__file__', None)})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path)
    loaded = {Path(f).resolve() for f in json.loads(out.stdout.splitlines()[-1])}
    closure = set(cache.import_closure(cache.notebook_imports(notebooks(ALL))))
    assert loaded and loaded <= closure, loaded - closure
    assert (cache.PACKAGE_DIR / "world" / "sim.py") in closure
    assert (cache.PACKAGE_DIR / "world" / "urdf" / "turtlebot.urdf") in closure


@pytest.fixture
def package_copy(tmp_path, monkeypatch):
    """A copy of the lfd package that the keys are computed from."""
    copy = tmp_path / "src" / "lfd"
    shutil.copytree(cache.PACKAGE_DIR, copy, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    monkeypatch.setattr(cache, "PACKAGE_DIR", copy)
    return copy


def test_editing_a_module_changes_exactly_the_keys_whose_closure_holds_it(package_copy):
    shared_closure = set(cache.import_closure(cache.notebook_imports(notebooks(SHARED)), package_copy))
    all_closure = set(cache.import_closure(cache.notebook_imports(notebooks(ALL)), package_copy))
    rel = lambda paths: {str(p.relative_to(package_copy)) for p in paths}  # noqa: E731
    # The stale cache: metrics (imported by demonstrate and preprocess) was missing from the shared key.
    assert {
        "metrics.py",
        "world/demonstrator.py",
        "data/preprocess.py",
        "world/sim.py",
        "world/maps.py",
        "io.py",
        "__init__.py",
        "world/urdf/turtlebot.urdf",
        "pipeline/artifacts.py",
        "viz/recording.py",
    } <= rel(shared_closure)
    assert rel(shared_closure) < rel(all_closure)  # 03-06 draw on more (figures/control at least)
    outside = rel(p for p in package_copy.rglob("*") if p.is_file()) - rel(all_closure)
    assert {"__main__.py", "sweep/runner.py", "sweep/cache.py", "bench/sim.py", "cli/main.py"} <= outside

    base = cache.code_hash(notebooks(SHARED)), cache.code_hash(notebooks(ALL))
    for path in sorted(p for p in package_copy.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        original, st = path.read_bytes(), path.stat()
        path.write_bytes(original + b"\n# edited\n")
        try:
            shared, every = cache.code_hash(notebooks(SHARED)), cache.code_hash(notebooks(ALL))
        finally:
            path.write_bytes(original)
            # the file as it was, its times too (what the closure read of it is then still good: not parsed again)
            os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
        name = path.relative_to(package_copy)
        assert (shared != base[0]) == (path in shared_closure), name
        assert (every != base[1]) == (path in all_closure), name
    assert (cache.code_hash(notebooks(SHARED)), cache.code_hash(notebooks(ALL))) == base


def test_sweep_keys_follow_the_closure(package_copy, tmp_path):
    """Through load_sweep: a change in metrics recomputes the shared stage; one in a module only 03-06 import only
    the runs; one in the sweep engine nothing. The stage keys of the per-stage cache (lfd.sweep.reuse) follow each
    notebook's own closure: a figure module changes the keys of the notebooks that import it, and no other's."""
    sweep_file = tmp_path / "s.yaml"
    sweep_file.write_text(
        f"notebooks: {ALL}\nshared: {SHARED}\ngrid: {{task: [task1], seed: [0], n_components: [2, 3]}}\n"
    )

    def keys():
        sweep = load_sweep(sweep_file, results_root=tmp_path / "results")
        stages = [{**sweep.shared_stage_keys[r.shared_key], **r.stage_keys} for r in sweep.runs]
        return [(r.shared_key, r.key) for r in sweep.runs], stages

    shared = set(cache.import_closure(cache.notebook_imports(notebooks(SHARED)), package_copy))
    runs_only = sorted(set(cache.import_closure(cache.notebook_imports(notebooks(ALL)), package_copy)) - shared)
    assert package_copy / "viz" / "control.py" in runs_only
    base, base_stages = keys()
    assert all(sorted(s) == sorted(ALL) for s in base_stages)
    for rel, shared_changes, run_changes, stages_changed in (
        ("metrics.py", True, True, set(ALL)),
        ("viz/control.py", False, True, {"05_control_policy"}),  # figures of notebook 05 only
        ("viz/learning.py", True, True, {"02_preprocessing", "03_gmm_encoding", "04_gmr_retrieval"}),
        ("sweep/runner.py", False, False, set()),
    ):
        path = package_copy / rel
        original = path.read_text()
        path.write_text(original + "\n# edited\n")
        try:
            now, now_stages = keys()
        finally:
            path.write_text(original)
        for (s0, k0), (s1, k1) in zip(base, now):
            assert ((s0 != s1), (k0 != k1)) == (shared_changes, run_changes), rel
        for before, after in zip(base_stages, now_stages):
            assert {nb for nb in ALL if before[nb] != after[nb]} == stages_changed, rel
