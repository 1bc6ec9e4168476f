"""Cache keys: what a run or a shared stage depends on, hashed.

A key changes whenever anything that can change the outputs changes: the parameters, the notebooks' code cells,
the map file, the versions of the pinned dependencies, and the source of every ``lfd`` module the notebooks can
run. That last set is the *import closure* of the notebooks, found by reading source, never by importing it:

- every ``import`` statement of the notebooks' code cells that names the package (``import lfd.x``,
  ``from lfd import x``, ``from lfd.x import y``), followed transitively through the package's modules, including
  imports inside functions and relative imports (``from .gmm import Mixture``);
- importing ``lfd.a.b`` runs ``lfd/__init__.py`` and ``lfd/a/__init__.py`` first, so those count too;
- ``importlib.import_module("lfd.x")`` counts; with a computed name (``f"lfd.bench.{what}"``) every module
  under the constant prefix counts;
- data files of the package that a module in the closure names in a string literal (the robot model: ``sim``
  says ``"urdf"`` and ``"turtlebot.urdf"``): a file by its name, a data folder (one without ``__init__.py``) by
  its name, with everything in it.

Modules outside the closure (the sweep engine, the CLI, the benchmarks, stages a notebook never imports) do not
enter the key, so changing them recomputes nothing.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import json
import os
from collections.abc import Iterable
from pathlib import Path

from lfd.optional import require
from lfd.sweep.notebooks import read_cells

__all__ = [
    "PACKAGE_DIR",
    "notebook_code_hash",
    "notebook_imports",
    "import_closure",
    "files_hash",
    "code_hash",
    "hash_object",
]

#: The ``lfd`` package whose modules the keys hash (a test points it at a copy).
PACKAGE_DIR = Path(__file__).resolve().parent.parent


def notebook_code_hash(cells) -> str:
    """Hash of a notebook's code cells (:func:`lfd.sweep.notebooks.read_cells`; outputs and markdown do not
    change results)."""
    h = hashlib.sha256()
    for cell in cells:
        if cell.cell_type == "code":
            h.update(cell.source.encode())
            h.update(b"\0")
    return h.hexdigest()


def _cell_tree(source: str) -> ast.AST | None:
    """A code cell's AST with IPython syntax (``%magic``, ``!cmd``) turned into Python; None if unparsable."""
    TransformerManager = require("IPython.core.inputtransformer2").TransformerManager

    try:
        return ast.parse(TransformerManager().transform_cell(source))
    except SyntaxError:
        return None  # papermill will fail on it anyway; its text is in the notebook's code hash


class _Package:
    """The modules of one package on disk, by dotted name."""

    def __init__(self, package_dir: Path):
        self.dir = Path(package_dir).resolve()
        self.name = self.dir.name
        self._dir = str(self.dir)
        self._listed: dict[str, frozenset[str]] = {}

    def _files_in(self, folder: str) -> frozenset[str]:
        """The names of the files in ``folder`` (symbolic links followed, as ``os.path.isfile`` does), listed once
        for the life of this object: a closure looks up hundreds of names in a few dozen folders."""
        if folder not in self._listed:
            try:
                with os.scandir(folder) as entries:
                    self._listed[folder] = frozenset(e.name for e in entries if e.is_file())
            except OSError:
                self._listed[folder] = frozenset()
        return self._listed[folder]

    def file(self, module: str) -> str | None:
        """The source file of a module or package of this package, None if it is not one."""
        parts = module.split(".")
        if parts[0] != self.name:
            return None
        # os.path on strings: building Paths for hundreds of names took longer than looking them up
        base = os.path.join(self._dir, *parts[1:])
        if "__init__.py" in self._files_in(base):
            return os.path.join(base, "__init__.py")
        if parts[1:] and parts[-1] + ".py" in self._files_in(os.path.dirname(base)):
            return base + ".py"
        return None

    def module_name(self, path: Path) -> str:
        rel = path.relative_to(self.dir).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        return ".".join([self.name] + parts)

    def under(self, prefix: str) -> list[str]:
        """Every module whose dotted name starts with ``prefix`` (a package path like ``lfd.bench.``)."""
        return sorted(
            self.module_name(p)
            for p in self.dir.rglob("*.py")
            if self.module_name(p).startswith(prefix) and "__pycache__" not in p.parts
        )


def _imported_names(nodes: Iterable[ast.AST], module: str | None, is_package: bool) -> set[str]:
    """Dotted names a module (``module``; None for a notebook) may import, relative imports resolved.

    ``from a import b`` yields both ``a`` and ``a.b`` (``b`` may be a submodule); names that are not modules of the
    package are dropped later. A computed ``import_module`` name yields ``prefix*`` (see the module docstring).
    """
    names: set[str] = set()
    here = module.split(".") if module else []
    package = here if is_package else here[:-1]
    for node in nodes:
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                if not module or node.level > len(package):
                    continue
                base = ".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names if alias.name != "*")
        elif (
            isinstance(node, ast.Call)
            and node.args
            and (
                (isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                or (isinstance(node.func, ast.Name) and node.func.id == "import_module")
            )
        ):
            arg = node.args[0]
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                names.add(arg.value)
            elif isinstance(arg, ast.JoinedStr) and arg.values and isinstance(arg.values[0], ast.Constant):
                names.add(str(arg.values[0].value) + "*")
    return names


@functools.lru_cache(maxsize=512)
def _module_facts(path: str, mtime_ns: int, size: int, module: str) -> tuple[frozenset, frozenset]:
    """(imported names, string constants) of one source file; cached on its modification time and size."""
    with open(path, "rb") as fh:
        nodes = list(ast.walk(ast.parse(fh.read(), filename=path)))  # walked once for both
    is_package = os.path.basename(path) == "__init__.py"
    return frozenset(_imported_names(nodes, module, is_package)), frozenset(_string_constants(nodes))


def _string_constants(nodes: Iterable[ast.AST]) -> set[str]:
    return {n.value for n in nodes if isinstance(n, ast.Constant) and isinstance(n.value, str)}


def _data_files(package: _Package, named: set[str]) -> set[Path]:
    """The package's non-Python files named in ``named``: files by name, data folders by name (all inside).

    ``os.walk`` rather than ``Path.rglob``: a sweep file's keys walk the package once per notebook, and building a
    ``Path`` for every entry took most of the time of loading a small sweep."""
    out: set[Path] = set()
    for root, dirs, files in os.walk(package.dir):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        out.update(Path(root, f) for f in files if f in named and not f.endswith((".py", ".pyc")))
        for d in dirs:
            if (
                d in named
                and not d.endswith((".py", ".pyc"))
                and not os.path.exists(os.path.join(root, d, "__init__.py"))
            ):
                for sub, subdirs, subfiles in os.walk(os.path.join(root, d)):
                    subdirs[:] = [x for x in subdirs if x != "__pycache__"]
                    out.update(Path(sub, f) for f in subfiles if not f.endswith((".py", ".pyc")))
    return out


def notebook_imports(paths: Iterable[str | Path]) -> set[str]:
    """Dotted names imported by the code cells of these notebooks."""
    names: set[str] = set()
    for path in paths:
        st = Path(path).stat()
        names |= _notebook_imports(Path(path).resolve(), st.st_mtime_ns, st.st_size)
    return names


@functools.lru_cache(maxsize=64)
def _notebook_imports(path: Path, mtime_ns: int, size: int) -> frozenset:
    names: set[str] = set()
    for cell in read_cells(path):
        if cell.cell_type == "code":
            tree = _cell_tree(cell.source)
            if tree is not None:
                names |= _imported_names(ast.walk(tree), None, False)
    return frozenset(names)


def import_closure(roots: Iterable[str], package_dir: str | Path | None = None) -> list[Path]:
    """The files of the package that importing ``roots`` (dotted names) can run or read, sorted.

    Parameters
    ----------
    roots : iterable of str
        Dotted names as imported (``lfd.pipeline.artifacts``, ``lfd.viz.demos.demos_figure``, ``numpy``); names outside
        the package are ignored, and a name that is an attribute rather than a module stands for its module.
    package_dir : path, optional
        The package's folder (default: the installed ``lfd``).
    """
    package = _Package(Path(package_dir) if package_dir is not None else PACKAGE_DIR)
    files: set[str] = set()
    named: set[str] = set()
    todo = list(roots)
    seen: set[str] = set()
    # Every prefix of every name is looked up once: a.b of a.b.c and of a.b.d is the same file (or none), and the
    # look-ups (two stats each) were most of the time of a sweep's keys.
    looked_up: set[str] = set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        if name.endswith("*"):
            todo.extend(package.under(name[:-1]))
            continue
        parts = name.split(".")
        # Importing a.b.c runs a, a.b and a.b.c; for an attribute (a.b.f) the longest module prefix is the one.
        for i in range(1, len(parts) + 1):
            module = ".".join(parts[:i])
            if module in looked_up:
                continue
            looked_up.add(module)
            path = package.file(module)
            if path is None or path in files:
                continue
            files.add(path)
            st = os.stat(path)
            imported, constants = _module_facts(path, st.st_mtime_ns, st.st_size, module)
            todo.extend(imported)
            named |= constants
    return sorted({Path(f) for f in files} | _data_files(package, named))


def files_hash(files: Iterable[Path], root: Path | None = None) -> str:
    """Hash of files' contents and of their paths relative to ``root`` (default: the package's parent)."""
    root = (Path(root) if root is not None else PACKAGE_DIR.parent).resolve()
    prefix = os.path.join(str(root), "")
    real_dirs: dict[str, str] = {}
    h = hashlib.sha256()
    for f in sorted(files):
        # os.path on strings, as in _Package.file: Path's resolve and relative_to were half of a key's time. A
        # file's real path is its folder's (resolved once per folder) and its name, unless the file is a link.
        folder, name = os.path.split(os.path.abspath(f))
        if folder not in real_dirs:
            real_dirs[folder] = os.path.realpath(folder)
        real = os.path.realpath(f) if os.path.islink(f) else os.path.join(real_dirs[folder], name)
        rel = real[len(prefix) :] if real.startswith(prefix) else str(Path(real).relative_to(root))
        h.update(rel.encode())
        h.update(b"\0")
        with open(f, "rb") as fh:
            h.update(fh.read())
        h.update(b"\0")
    return h.hexdigest()


def code_hash(notebook_paths: Iterable[str | Path]) -> str:
    """Hash of the package code that these notebooks can run: the files of their import closure."""
    closure = import_closure(notebook_imports(notebook_paths), PACKAGE_DIR)
    return files_hash(closure, PACKAGE_DIR.parent)


def hash_object(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()
