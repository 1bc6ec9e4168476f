"""Sweeps: execute the notebooks over a parameter grid with papermill, then aggregate a report.

A sweep file (``params/paper.yaml``) names the notebooks and the grid::

    name: paper                       # results go to results/<name>/ (default: the file's stem)
    notebooks: [01_demonstrations, 02_preprocessing, 03_gmm_encoding, ...]
    shared: [01_demonstrations, 02_preprocessing]   # a leading part computed once per distinct inputs
    kernel: lfd                       # Jupyter kernel (registered by the set-up command)
    timeout: 900                      # s, per cell
    reuse_kernel: true                # one kernel per run, namespace reset between notebooks
    run_name: "{task}-K{n_components}-s{seed}"
    parameters: {n_demos: 10}         # fixed for every run
    grid: {task: [task1, task2], seed: [0, 1, 2], n_components: [auto, 4, 6, 8, 10]}
    overrides:                        # optional: more parameters for the runs that match
      - when: {n_components: auto}
        set: {n_rollouts: 50}

Every parameter must be declared in the cell tagged ``parameters`` of at least one of the notebooks, and its value
must match the declared type (the annotation, or the default's type). Each notebook receives only the parameters
it declares, plus ``run_dir`` (``"."``: the kernel runs inside the run folder) and ``run_name``
(``<sweep>/<run>``, which gives the run's rerun recording id).

Layout of ``results/<sweep>/``::

    <run>/                 one per grid point: executed notebooks, figures/, recordings/, metrics.json,
                           parameters.json, run.json (status "complete" or "failed", timing, error)
    _cache/<key>/          the shared notebooks, once per distinct inputs (a hash of the parameters they
                           declare, their code, the map file and the stage modules they run)
    summary.csv, summary.md, score_vs_k.png, success_vs_k.png, sweep.json

A run is executed in a temporary folder ``.tmp-<run>-*`` and renamed into place when it ends, so an interrupted
run never looks complete; a re-run skips every run whose ``run.json`` says complete for the same inputs and redoes
the others. A failing notebook marks its run failed (the papermill error is in ``run.json``, the executed notebook
with its traceback is kept) and the other runs go on.

Runs execute in separate processes (``concurrent.futures.ProcessPoolExecutor``), at most ``jobs`` at a time, or on
a Dask cluster when ``scheduler`` is given (the workers must see the same file system and have the kernel).
"""
from __future__ import annotations

import ast
import hashlib
import io
import itertools
import json
import math
import os
import re
import shutil
import statistics
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from lfd.io import atomic_write_text, results_path
from lfd.notebook import save_figure

__all__ = [
    "SweepError", "Parameter", "Sweep", "Run", "notebook_parameters", "load_sweep", "run_sweep",
    "collect_runs", "summarize", "write_report",
    "NOTEBOOKS_DIR", "RUNNER_PARAMETERS",
]

REPO_ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS_DIR = REPO_ROOT / "notebooks"
#: Parameters the runner sets itself; a sweep file may not.
RUNNER_PARAMETERS = ("run_dir", "run_name")
#: lfd modules whose code the shared stages (demonstrations, preprocessing) depend on; their source is part of
#: the cache key, so a change there recomputes the demos.
SHARED_STAGE_MODULES = ("io", "maps", "metrics", "sim", "demonstrate", "preprocess", "record", "notebook",
                        "figures/__init__", "figures/demos", "figures/ellipses", "figures/learning",
                        "models/__init__", "models/gmm", "models/gmr", "models/selection")
#: Modules left out of a run's code hash: they organise runs but do not change their results.
_NOT_RESULT_CODE = ("experiment.py", "__main__.py")
STATUS_FILE = "run.json"
CACHE_DIR = "_cache"
_TMP_PREFIX = ".tmp-"
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+=-]*$")
_SWEEP_KEYS = {"name", "notebooks", "notebooks_dir", "shared", "kernel", "timeout", "reuse_kernel", "run_name",
               "parameters", "grid", "overrides"}
_ENGINE_NAME = "lfd-shared-kernel"
# Read once at import (setting and restoring it later would race with other threads creating files).
_UMASK = os.umask(0o022)
os.umask(_UMASK)


class SweepError(ValueError):
    """A sweep file or notebook that cannot be run: one line naming the file, the field and the value."""


# ---------------------------------------------------------------------------------------------------------------
# Notebook parameters


@dataclass(frozen=True)
class Parameter:
    """One assignment of a notebook's ``parameters`` cell.

    Attributes
    ----------
    name : str
    default : object
        The literal default value.
    types : tuple of type
        Accepted types: from the annotation (``n: int = 3``, ``k: int | str = "auto"``) or the default's type.
    annotation : str
        The annotation as written, or the default's type name.
    """

    name: str
    default: object
    types: tuple
    annotation: str

    def accepts(self, value) -> bool:
        for t in self.types:
            if t is type(None) and value is None:
                return True
            if t is bool:
                if isinstance(value, bool):
                    return True
            elif t is float:
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    return True
            elif t is int:
                if isinstance(value, int) and not isinstance(value, bool):
                    return True
            elif t is not type(None) and isinstance(value, t):
                return True
        return False


_TYPE_NAMES = {"int": int, "float": float, "str": str, "bool": bool, "list": list, "dict": dict, "None": type(None),
               "tuple": list}


def _annotation_types(node: ast.AST, where: str) -> tuple:
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.BitOr):
        return _annotation_types(node.left, where) + _annotation_types(node.right, where)
    if isinstance(node, ast.Constant) and node.value is None:
        return (type(None),)
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return _annotation_types(ast.parse(node.value, mode="eval").body, where)
    if isinstance(node, ast.Name) and node.id in _TYPE_NAMES:
        return (_TYPE_NAMES[node.id],)
    if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and node.value.id in ("list", "tuple"):
        return (list,)
    raise SweepError(f"{where}: annotation {ast.unparse(node)!r} is not one of "
                     f"{', '.join(sorted(_TYPE_NAMES))} (or a union of them with |)")


def _read_notebook(path: Path):
    import nbformat

    try:
        return nbformat.read(path, as_version=4)
    except FileNotFoundError:
        raise SweepError(f"{path}: no such notebook") from None
    except Exception as exc:  # nbformat raises several unrelated types for a broken file
        raise SweepError(f"{path}: not a readable notebook ({type(exc).__name__}: {exc})") from None


def notebook_parameters(path: str | os.PathLike) -> dict[str, Parameter]:
    """The parameters declared by the one cell tagged ``parameters`` of a notebook.

    The cell may hold only plain assignments of literals (optionally annotated) and comments.

    Raises
    ------
    SweepError
        No cell, or more than one, tagged ``parameters``; anything but literal assignments in it.
    """
    path = Path(path)
    nb = _read_notebook(path)
    cells = [c for c in nb.cells if "parameters" in c.get("metadata", {}).get("tags", [])]
    if len(cells) != 1:
        raise SweepError(f"{path}: needs exactly one cell tagged 'parameters', found {len(cells)}")
    source = cells[0].source
    try:
        tree = ast.parse(source)
    except SyntaxError as exc:
        raise SweepError(f"{path}: parameters cell line {exc.lineno}: {exc.msg}") from None
    params: dict[str, Parameter] = {}
    for node in tree.body:
        where = f"{path}: parameters cell line {node.lineno}"
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.value is not None:
            name, value_node, ann = node.target.id, node.value, node.annotation
        elif isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            name, value_node, ann = node.targets[0].id, node.value, None
        else:
            raise SweepError(f"{where}: only plain assignments 'name = literal' belong in the parameters cell")
        try:
            default = ast.literal_eval(value_node)
        except ValueError:
            raise SweepError(f"{where}: default of {name!r} is not a literal ({ast.unparse(value_node)})") from None
        if isinstance(default, tuple):
            default = list(default)
        if ann is not None:
            types, annotation = _annotation_types(ann, where), ast.unparse(ann)
        else:
            types, annotation = (type(default),), type(default).__name__
            if isinstance(default, float):
                types = (float,)
        params[name] = Parameter(name, default, types, annotation)
    return params


def _code_hash(nb) -> str:
    """Hash of a notebook's code cells (outputs and markdown do not change results)."""
    h = hashlib.sha256()
    for cell in nb.cells:
        if cell.cell_type == "code":
            h.update(cell.source.encode())
            h.update(b"\0")
    return h.hexdigest()


def _modules_hash(names: tuple[str, ...] | None) -> str:
    """Hash of lfd source files: ``names`` (module stems), or every result-producing module when None."""
    pkg = Path(__file__).resolve().parent
    if names is None:
        files = sorted(p for p in pkg.rglob("*.py") if p.name not in _NOT_RESULT_CODE)
    else:
        files = [pkg / f"{n}.py" for n in names]
    files += sorted((pkg / "urdf").glob("*.urdf"))
    h = hashlib.sha256()
    for f in files:
        if f.is_file():
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def _hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


# ---------------------------------------------------------------------------------------------------------------
# Sweep files


@dataclass(frozen=True)
class NotebookSpec:
    name: str
    path: Path
    parameters: dict
    code_hash: str


@dataclass(frozen=True)
class Run:
    """One grid point: its folder name, full parameters, and the shared stage it reuses (or None)."""

    name: str
    parameters: dict
    shared_key: str | None
    key: str


@dataclass
class Sweep:
    """A validated sweep file (see the module docstring)."""

    name: str
    source: str
    notebooks: tuple[NotebookSpec, ...]
    shared: tuple[str, ...]
    kernel: str
    timeout: float | None
    reuse_kernel: bool
    grid: dict
    runs: tuple[Run, ...]
    shared_stages: dict = field(default_factory=dict)   # key -> parameters of the shared notebooks
    results_root: Path | None = None

    @property
    def directory(self) -> Path:
        return results_path(self.name, root=self.results_root)

    def notebook_parameters_for(self, spec: NotebookSpec, params: dict, run_dir: str, run_name: str) -> dict:
        out = {k: v for k, v in params.items() if k in spec.parameters}
        if "run_dir" in spec.parameters:
            out["run_dir"] = run_dir
        if "run_name" in spec.parameters:
            out["run_name"] = run_name
        return out


def _plain_name(name: str, what: str, source: str, base: Path, note: str = "") -> str:
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise SweepError(f"{source}: {what} {name!r}{note} is not a plain folder name inside {base} (letters, "
                         f"digits, '_.+=-'; no '/', no leading '.' or '_')")
    results_path(name, root=base)      # second guard: refuses anything that would leave base
    return name


def _default_run_name(grid: dict) -> str:
    """``{task}-K{n_components}-s{seed}`` for the usual axes, then ``<axis><value>`` for any other."""
    short = {"task": "{task}", "n_components": "K{n_components}", "seed": "s{seed}"}
    parts = [short[a] for a in short if a in grid] + [f"{a}{{{a}}}" for a in grid if a not in short]
    return "-".join(parts) or "run"


def load_sweep(path: str | os.PathLike, *, results_root: str | os.PathLike | None = None) -> Sweep:
    """Read and validate a sweep file; every run's parameters and folder are resolved here.

    Raises
    ------
    SweepError
        One line naming the file, the field and the value: unknown keys or notebooks, parameters no notebook
        declares, values of the wrong type, unknown tasks, run names that would leave ``results/`` or repeat.
    """
    path = Path(path)
    source = str(path)
    if not path.is_file():
        raise SweepError(f"{source}: no such sweep file")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise SweepError(f"{source}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise SweepError(f"{source}: must hold a mapping of fields, got {type(data).__name__}")
    unknown = sorted(set(map(str, data)) - _SWEEP_KEYS)
    if unknown:
        raise SweepError(f"{source}: field {unknown[0]!r}: unknown key (known: {', '.join(sorted(_SWEEP_KEYS))})")

    root = Path(results_root or os.environ.get("LFD_RESULTS", REPO_ROOT / "results")).resolve()
    name = _plain_name(data.get("name", path.stem), "sweep name", source, root)

    nb_dir = data.get("notebooks_dir")
    if nb_dir is None:
        nb_dir = NOTEBOOKS_DIR
    elif not isinstance(nb_dir, str):
        raise SweepError(f"{source}: field 'notebooks_dir': must be a path, got {nb_dir!r}")
    else:
        nb_dir = (path.parent / nb_dir).resolve()
    names = data.get("notebooks")
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise SweepError(f"{source}: field 'notebooks': must be a non-empty list of notebook names, got {names!r}")
    if len(set(names)) != len(names):
        raise SweepError(f"{source}: field 'notebooks': lists a notebook twice")
    specs = []
    available = sorted(p.stem for p in Path(nb_dir).glob("*.ipynb"))
    for i, nb_name in enumerate(names):
        nb_path = Path(nb_dir) / (nb_name if nb_name.endswith(".ipynb") else f"{nb_name}.ipynb")
        if "/" in nb_name or not nb_path.is_file():
            raise SweepError(f"{source}: field 'notebooks[{i}]': unknown notebook {nb_name!r} "
                             f"(in {nb_dir}: {', '.join(available) or 'none'})")
        params = notebook_parameters(nb_path)
        if "run_dir" not in params:
            raise SweepError(f"{nb_path}: parameters cell must declare run_dir (where the notebook writes)")
        specs.append(NotebookSpec(nb_path.stem, nb_path, params, _code_hash(_read_notebook(nb_path))))
    declared: dict[str, list[tuple[str, Parameter]]] = {}
    for spec in specs:
        for p in spec.parameters.values():
            declared.setdefault(p.name, []).append((spec.name, p))

    shared = data.get("shared", [])
    if not isinstance(shared, list) or shared != [s.name for s in specs[:len(shared)]]:
        raise SweepError(f"{source}: field 'shared': must list the first notebooks of 'notebooks' in order, "
                         f"got {shared!r}")

    kernel = data.get("kernel", "lfd")
    if not isinstance(kernel, str) or not kernel:
        raise SweepError(f"{source}: field 'kernel': must be a kernel name, got {kernel!r}")
    timeout = data.get("timeout", 1800)
    if timeout is not None and (isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or timeout <= 0):
        raise SweepError(f"{source}: field 'timeout': must be a positive number of seconds, got {timeout!r}")
    reuse = data.get("reuse_kernel", True)
    if not isinstance(reuse, bool):
        raise SweepError(f"{source}: field 'reuse_kernel': must be true or false, got {reuse!r}")

    def check(field_name: str, key, value):
        if not isinstance(key, str) or key not in declared:
            known = ", ".join(sorted(k for k in declared if k not in RUNNER_PARAMETERS))
            raise SweepError(f"{source}: field '{field_name}': unknown parameter {key!r} (declared by the "
                             f"notebooks: {known})")
        if key in RUNNER_PARAMETERS:
            raise SweepError(f"{source}: field '{field_name}': parameter {key!r} is set by the runner")
        for nb_name, p in declared[key]:
            if not p.accepts(value):
                raise SweepError(f"{source}: field '{field_name}': {key}={value!r} has type "
                                 f"{type(value).__name__}, but {nb_name} declares {key}: {p.annotation}")

    fixed = data.get("parameters", {}) or {}
    if not isinstance(fixed, dict):
        raise SweepError(f"{source}: field 'parameters': must be a mapping, got {type(fixed).__name__}")
    for k, v in fixed.items():
        check(f"parameters.{k}", k, v)
    grid = data.get("grid", {}) or {}
    if not isinstance(grid, dict):
        raise SweepError(f"{source}: field 'grid': must be a mapping of parameter to list of values")
    for k, values in grid.items():
        if not isinstance(values, list) or not values:
            raise SweepError(f"{source}: field 'grid.{k}': must be a non-empty list of values, got {values!r}")
        for j, v in enumerate(values):
            check(f"grid.{k}[{j}]", k, v)
        if k in fixed:
            raise SweepError(f"{source}: field 'grid.{k}': also set in 'parameters'")
    overrides = data.get("overrides", []) or []
    if not isinstance(overrides, list):
        raise SweepError(f"{source}: field 'overrides': must be a list of {{when: ..., set: ...}}")
    for i, ov in enumerate(overrides):
        if not isinstance(ov, dict) or set(ov) != {"when", "set"} or not isinstance(ov["when"], dict) \
                or not isinstance(ov["set"], dict):
            raise SweepError(f"{source}: field 'overrides[{i}]': must be a mapping with 'when' and 'set' mappings")
        for k, v in ov["when"].items():
            check(f"overrides[{i}].when.{k}", k, v)
        for k, v in ov["set"].items():
            check(f"overrides[{i}].set.{k}", k, v)

    template = data.get("run_name", _default_run_name(grid))
    if not isinstance(template, str):
        raise SweepError(f"{source}: field 'run_name': must be a format string, got {template!r}")

    sweep_dir = results_path(name, root=root)
    defaults = {}
    for spec in specs:
        for p in spec.parameters.values():
            defaults.setdefault(p.name, p.default)
    tasks_checked: dict[str, str] = {}
    shared_specs = specs[:len(shared)]
    shared_code = _modules_hash(SHARED_STAGE_MODULES) if shared else ""
    all_code = _modules_hash(None)
    runs, seen, stages = [], {}, {}
    for combo in itertools.product(*grid.values()) if grid else [()]:
        params = {k: v for k, v in defaults.items() if k not in RUNNER_PARAMETERS}
        params.update(fixed)
        point = dict(zip(grid, combo))
        params.update(point)
        for ov in overrides:
            if all(params.get(k) == v for k, v in ov["when"].items()):
                params.update(ov["set"])
        try:
            run_name = template.format(**params)
        except (KeyError, IndexError, ValueError) as exc:
            raise SweepError(f"{source}: field 'run_name': {template!r} cannot be filled ({exc!r})") from None
        _plain_name(run_name, "run name", source, sweep_dir, f" (from run_name {template!r})")
        if run_name in seen:
            raise SweepError(f"{source}: field 'run_name': {template!r} gives {run_name!r} for both {seen[run_name]} "
                             f"and {point}; add the differing parameter to it")
        seen[run_name] = point
        map_hash = ""
        if "task" in params:
            task = params["task"]
            if task not in tasks_checked:
                from lfd.maps import MapError, load_map
                if not isinstance(task, str) or not _NAME_RE.match(task):
                    raise SweepError(f"{source}: parameter task={task!r} is not a plain map name")
                try:
                    tasks_checked[task] = hashlib.sha256(Path(load_map(task).source).read_bytes()).hexdigest()
                except MapError as exc:
                    raise SweepError(f"{source}: parameter task={task!r}: {exc}") from None
            map_hash = tasks_checked[task]
        shared_key = None
        if shared_specs:
            stage_params = {k: v for k, v in params.items()
                            if any(k in s.parameters for s in shared_specs)}
            shared_key = _hash({"parameters": stage_params, "notebooks": [s.code_hash for s in shared_specs],
                                "map": map_hash, "code": shared_code})[:16]
            stages.setdefault(shared_key, stage_params)
        key = _hash({"parameters": params, "notebooks": [s.code_hash for s in specs], "map": map_hash,
                     "code": all_code, "shared": shared_key, "reuse_kernel": reuse})[:16]
        runs.append(Run(run_name, params, shared_key, key))
    return Sweep(name=name, source=source, notebooks=tuple(specs), shared=tuple(shared), kernel=kernel,
                 timeout=None if timeout is None else float(timeout), reuse_kernel=reuse, grid=grid,
                 runs=tuple(runs), shared_stages=stages, results_root=root)


def _stage_dir_name(key: str, params: dict) -> str:
    parts = [str(params[k]) for k in ("task",) if k in params]
    if "seed" in params:
        parts.append(f"s{params['seed']}")
    return "-".join(parts + [key])


# ---------------------------------------------------------------------------------------------------------------
# Executing one job (in a worker process)


def _status(path: Path) -> dict | None:
    try:
        return json.loads((path / STATUS_FILE).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _is_complete(path: Path, key: str) -> bool:
    st = _status(path)
    return bool(st) and st.get("status") == "complete" and st.get("key") == key


def _make_tmp_dir(final: Path) -> Path:
    tmp = Path(tempfile.mkdtemp(prefix=f"{_TMP_PREFIX}{final.name}-", dir=final.parent))
    # mkdtemp makes the folder private (0700); once renamed it is an ordinary results folder.
    os.chmod(tmp, 0o777 & ~_UMASK)
    return tmp


def _replace_dir(tmp: Path, final: Path) -> None:
    """Move a finished temporary folder into place, replacing an older (failed or stale) one."""
    old = None
    if final.exists():
        old = final.with_name(f"{_TMP_PREFIX}old-{final.name}-{uuid.uuid4().hex[:8]}")
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _import_shared(src: Path, dst: Path, run_name: str) -> None:
    """Copy a shared stage's outputs into a run folder: recordings re-stamped with the run's recording id."""
    from lfd import record

    for item in src.rglob("*"):
        rel = item.relative_to(src)
        if item.is_dir() or rel.name in (STATUS_FILE, "parameters.json", "kernel.log") or rel.name.startswith("."):
            continue
        target = dst / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        if item.suffix == ".rrd":
            record.restamp(item, target, run_name)
        elif item.suffix == ".npz":
            try:
                os.link(item, target)      # data files are never modified in place: a hard link is a copy
            except OSError:
                shutil.copy2(item, target)
        else:
            shutil.copy2(item, target)


def _register_engine():
    from papermill.clientwrap import PapermillNotebookClient
    from papermill.engines import NBClientEngine, papermill_engines
    from papermill.log import logger

    class SharedKernelEngine(NBClientEngine):
        """Papermill's nbclient engine on a kernel the runner started (and owns) itself."""

        @classmethod
        def execute_managed_notebook(cls, nb_man, kernel_name, log_output=False, stdout_file=None,
                                     stderr_file=None, start_timeout=60, execution_timeout=None, km=None,
                                     kc=None, **kwargs):
            client = PapermillNotebookClient(nb_man, km=km, timeout=execution_timeout,
                                             startup_timeout=start_timeout, kernel_name=kernel_name, log=logger,
                                             log_output=log_output, stdout_file=stdout_file,
                                             stderr_file=stderr_file)
            client.kc = kc
            return client.execute()

    papermill_engines.register(_ENGINE_NAME, SharedKernelEngine)


class _Kernel:
    """A Jupyter kernel started in ``cwd`` and the client that talks to it."""

    def __init__(self, name: str, cwd: Path, threads: int | None, start_timeout: float = 120,
                 log: Path | None = None):
        from jupyter_client import AsyncKernelManager
        from jupyter_core.utils import run_sync

        self._run_sync = run_sync
        env = dict(os.environ)
        if threads:
            # Parallel runs on few cores: one BLAS thread per kernel avoids oversubscription.
            for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
                env.setdefault(var, str(threads))
        self.km = AsyncKernelManager(kernel_name=name)
        # The kernel's own stdout/stderr (start-up warnings, crashes) go to a log in the run folder, not the
        # console the progress bar is drawn on; cell outputs reach the notebook through the kernel protocol.
        self._log = open(log, "ab") if log is not None else None
        run_sync(self.km.start_kernel)(cwd=str(cwd), env=env, stdout=self._log, stderr=self._log)
        self.kc = self.km.client()
        self.kc.start_channels()
        try:
            run_sync(self.kc.wait_for_ready)(timeout=start_timeout)
        except BaseException:
            self.shutdown()
            raise

    def reset(self) -> None:
        """Clear the user namespace and close figures: the next notebook starts clean but imports stay warm."""
        code = ("import sys as _s\n"
                "_p = _s.modules.get('matplotlib.pyplot')\n"
                "_p is not None and _p.close('all')\n"
                "get_ipython().run_line_magic('reset', '-f')\n")
        reply = self._run_sync(self.kc.execute_interactive)(code, store_history=False, timeout=60,
                                                            output_hook=lambda msg: None)
        if reply["content"].get("status") != "ok":
            raise RuntimeError(f"namespace reset failed: {reply['content'].get('evalue')}")

    def shutdown(self) -> None:
        try:
            self.kc.stop_channels()
        except Exception:
            pass
        try:
            self._run_sync(self.km.shutdown_kernel)(now=True)
        except Exception:
            pass
        if self._log is not None:
            self._log.close()


def _strip_ansi(text: str) -> str:
    return re.sub(r"\x1b\[[0-9;]*m", "", text)


def _execute_job(job: dict) -> dict:
    """Run one job's notebooks in a temporary folder and move it into place. Returns a summary dict."""
    import logging

    import papermill as pm
    from papermill.exceptions import PapermillExecutionError

    # Papermill cannot parse union annotations (``k: int | str``) and warns about every such parameter; the
    # runner has already checked each parameter against the notebook's own declaration.
    logging.getLogger("papermill").setLevel(logging.ERROR)
    t_start = time.perf_counter()
    final = Path(job["final_dir"])
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = _make_tmp_dir(final)
    timing: dict = {"notebooks": {}}
    error = None
    kernel = None
    try:
        if job.get("copy_from"):
            t = time.perf_counter()
            _import_shared(Path(job["copy_from"]), tmp, job["label"])
            timing["import_shared"] = time.perf_counter() - t
        _register_engine()
        for i, nb in enumerate(job["notebooks"]):
            t = time.perf_counter()
            if kernel is None or not job["reuse_kernel"]:
                if kernel is not None:
                    kernel.shutdown()
                kernel = _Kernel(job["kernel"], tmp, job.get("threads"), log=tmp / "kernel.log")
                timing["kernel_start"] = timing.get("kernel_start", 0.0) + time.perf_counter() - t
            else:
                kernel.reset()
            t = time.perf_counter()
            try:
                pm.execute_notebook(nb["path"], str(tmp / f"{nb['name']}.ipynb"), parameters=nb["parameters"],
                                    engine_name=_ENGINE_NAME, kernel_name=job["kernel"], km=kernel.km,
                                    kc=kernel.kc, progress_bar=False, execution_timeout=job["timeout"])
            except PapermillExecutionError as exc:
                error = {"notebook": nb["name"], "cell": exc.cell_index, "ename": exc.ename,
                         "evalue": _strip_ansi(str(exc.evalue)),
                         "traceback": _strip_ansi("\n".join(exc.traceback))}
            except Exception as exc:  # timeouts, a dead kernel: the run fails, the sweep goes on
                error = {"notebook": nb["name"], "cell": None, "ename": type(exc).__name__,
                         "evalue": _strip_ansi(str(exc)).strip().splitlines()[-1] if str(exc).strip() else "",
                         "traceback": ""}
            timing["notebooks"][nb["name"]] = time.perf_counter() - t
            if error:
                break
    except Exception as exc:
        error = {"notebook": None, "cell": None, "ename": type(exc).__name__, "evalue": str(exc), "traceback": ""}
    finally:
        if kernel is not None:
            kernel.shutdown()
    timing["total"] = time.perf_counter() - t_start
    status = {"status": "failed" if error else "complete", "kind": job["kind"], "name": final.name,
              "label": job["label"], "key": job["key"], "shared": job.get("shared_name"), "error": error,
              "timing": timing, "kernel": job["kernel"], "reuse_kernel": job["reuse_kernel"],
              "notebooks": [nb["name"] for nb in job["notebooks"]], "host": os.uname().nodename}
    atomic_write_text(tmp / "parameters.json", json.dumps(job["parameters"], indent=2, sort_keys=True) + "\n")
    atomic_write_text(tmp / STATUS_FILE, json.dumps(status, indent=2, sort_keys=True) + "\n")
    _replace_dir(tmp, final)
    return {"name": final.name, "kind": job["kind"], "status": status["status"], "error": error, "timing": timing}


def _write_failed(final: Path, job: dict, error: dict) -> dict:
    """Mark a run failed without executing it (its shared stage failed)."""
    tmp = _make_tmp_dir(final)
    status = {"status": "failed", "kind": job["kind"], "name": final.name, "label": job["label"], "key": job["key"],
              "shared": job.get("shared_name"), "error": error, "timing": {"notebooks": {}, "total": 0.0},
              "kernel": job["kernel"], "reuse_kernel": job["reuse_kernel"],
              "notebooks": [nb["name"] for nb in job["notebooks"]]}
    atomic_write_text(tmp / "parameters.json", json.dumps(job["parameters"], indent=2, sort_keys=True) + "\n")
    atomic_write_text(tmp / STATUS_FILE, json.dumps(status, indent=2, sort_keys=True) + "\n")
    _replace_dir(tmp, final)
    return {"name": final.name, "kind": job["kind"], "status": "failed", "error": error, "timing": status["timing"]}


# ---------------------------------------------------------------------------------------------------------------
# Executors


class _LocalExecutor:
    """Separate worker processes on this machine."""

    description = "local processes"

    def __init__(self, jobs: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # spawn: workers start clean, whatever the parent process has imported or started (threads, rerun).
        self.pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"))

    def submit(self, fn, arg):
        return self.pool.submit(fn, arg)

    def wait_first(self, futures):
        from concurrent.futures import FIRST_COMPLETED, wait
        return wait(futures, return_when=FIRST_COMPLETED).done

    def close(self, cancel: bool = False):
        self.pool.shutdown(wait=not cancel, cancel_futures=cancel)


class _DaskExecutor:
    """A Dask distributed cluster: ``scheduler`` is its address (or a Cluster object)."""

    def __init__(self, scheduler):
        from distributed import Client

        self.client = Client(scheduler)
        self.description = f"dask scheduler {self.client.scheduler.address}"

    def submit(self, fn, arg):
        # pure=False: a job has side effects (its folder), it must run even if an identical one ran before.
        return self.client.submit(fn, arg, pure=False, key=f"lfd-{Path(arg['final_dir']).name}-{uuid.uuid4().hex}")

    def wait_first(self, futures):
        from distributed import wait
        return wait(list(futures), return_when="FIRST_COMPLETED").done

    def close(self, cancel: bool = False):
        self.client.close()


def _check_kernel(name: str) -> None:
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        KernelSpecManager().get_kernel_spec(name)
    except NoSuchKernel:
        raise SweepError(f"Jupyter kernel {name!r} is not registered; run the set-up command "
                         f"`{sys.executable} -m ipykernel install --sys-prefix --name {name}`") from None


def _clean_stale(sweep_dir: Path) -> None:
    for d in (sweep_dir, sweep_dir / CACHE_DIR):
        if d.is_dir():
            for p in d.glob(f"{_TMP_PREFIX}*"):
                shutil.rmtree(p, ignore_errors=True)


def run_sweep(sweep_file: str | os.PathLike, *, jobs: int = 2, scheduler=None,
              results_root: str | os.PathLike | None = None, progress: bool = True, report: bool = True) -> int:
    """Execute every run of a sweep file that is not complete yet.

    Parameters
    ----------
    sweep_file : path
        E.g. ``params/paper.yaml``.
    jobs : int
        Runs in flight at once (worker processes, or tasks on the Dask cluster).
    scheduler : str or distributed cluster, optional
        Address of a Dask scheduler (``tcp://host:8786``); local processes when None.
    results_root : path, optional
        Folder that holds ``<sweep>/`` (default ``results/`` or ``$LFD_RESULTS``).
    progress : bool
        Show one progress bar over the sweep (stderr).
    report : bool
        Write the report (:func:`write_report`) when done.

    Returns
    -------
    int
        The number of failed runs (0 when all are complete).
    """
    from tqdm import tqdm

    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise SweepError(f"jobs must be a whole number >= 1, got {jobs!r}")
    sweep = load_sweep(sweep_file, results_root=results_root)
    _check_kernel(sweep.kernel)
    sweep_dir = sweep.directory
    sweep_dir.mkdir(parents=True, exist_ok=True)
    _clean_stale(sweep_dir)
    t0 = time.perf_counter()
    # One BLAS thread per kernel: the matrices are small (D <= 10), and multithreaded BLAS on cores that other
    # runs keep busy spins and slows EM by an order of magnitude (measured: 1.3 s against 0.1 s for one CV fit).
    threads = 1

    def job_for(final: Path, kind: str, params: dict, notebooks, key: str, label: str, copy_from=None,
                shared_name=None) -> dict:
        return {"kind": kind, "final_dir": str(final), "label": label, "key": key, "parameters": params,
                "kernel": sweep.kernel, "timeout": sweep.timeout, "reuse_kernel": sweep.reuse_kernel,
                "threads": threads, "copy_from": copy_from, "shared_name": shared_name,
                "notebooks": [{"name": s.name, "path": str(s.path),
                               "parameters": sweep.notebook_parameters_for(s, params, ".", label)}
                              for s in notebooks]}

    shared_specs = [s for s in sweep.notebooks if s.name in sweep.shared]
    run_specs = [s for s in sweep.notebooks if s.name not in sweep.shared]
    stage_jobs: dict[str, dict] = {}
    stage_done: dict[str, dict | None] = {}
    for key, params in sweep.shared_stages.items():
        name = _stage_dir_name(key, params)
        final = sweep_dir / CACHE_DIR / name
        stage_jobs[key] = job_for(final, "shared", params, shared_specs, key, f"{sweep.name}/{CACHE_DIR}/{name}")
        if _is_complete(final, key):
            stage_done[key] = {"status": "complete"}
    run_jobs = []
    n_skipped = 0
    for run in sweep.runs:
        final = sweep_dir / run.name
        if _is_complete(final, run.key):
            n_skipped += 1
            continue
        copy_from = shared_name = None
        if run.shared_key is not None:
            copy_from = stage_jobs[run.shared_key]["final_dir"]
            shared_name = Path(copy_from).name
        job = job_for(final, "run", run.parameters, run_specs, run.key, f"{sweep.name}/{run.name}", copy_from,
                      shared_name)
        # Longest first (by the time this run took when it last executed, if it did), so that a long run does
        # not start last and leave the other workers idle; otherwise the sweep file's order.
        previous = _status(final) or {}
        job["order"] = (-float((previous.get("timing") or {}).get("total") or 0.0), len(run_jobs))
        run_jobs.append((run, job))
    needed = {run.shared_key for run, _ in run_jobs if run.shared_key is not None}

    failed: list[dict] = []
    bar = tqdm(total=len(sweep.runs), initial=n_skipped, desc=f"sweep {sweep.name}", unit="run",
               disable=not progress, file=sys.stderr, dynamic_ncols=True)
    executor = _DaskExecutor(scheduler) if scheduler is not None else _LocalExecutor(jobs)
    # Runs wait for their shared stage. Every shared stage is submitted before any run: they are short and
    # each one unblocks several runs, so all runs are available early and the long ones can go first.
    waiting = [job for run, job in run_jobs if run.shared_key is not None and run.shared_key not in stage_done]
    stages = [stage_jobs[k] for k in stage_jobs if k in needed and k not in stage_done]
    ready = stages + sorted((job for run, job in run_jobs if run.shared_key is None or run.shared_key in stage_done),
                            key=lambda j: j["order"])
    pending: dict = {}
    results = []
    try:
        while ready or pending or waiting:
            while ready and len(pending) < jobs:
                job = ready.pop(0)
                pending[executor.submit(_execute_job, job)] = job
            if not pending:          # only runs whose shared stage failed remain
                break
            for fut in executor.wait_first(list(pending)):
                job = pending.pop(fut)
                try:
                    res = fut.result()
                except Exception as exc:  # a worker crashed outside the notebooks
                    res = _write_failed(Path(job["final_dir"]), job, {"notebook": None, "cell": None,
                                        "ename": type(exc).__name__, "evalue": str(exc), "traceback": ""})
                results.append(res)
                if job["kind"] == "shared":
                    stage_done[job["key"]] = res
                    mine = [j for j in waiting if j["copy_from"] == job["final_dir"]]
                    waiting = [j for j in waiting if j["copy_from"] != job["final_dir"]]
                    if res["status"] == "complete":
                        n_stages = sum(1 for j in ready if j["kind"] == "shared")
                        ready = ready[:n_stages] + sorted(ready[n_stages:] + mine, key=lambda j: j["order"])
                    else:
                        err = res["error"] or {}
                        for j in mine:
                            r = _write_failed(Path(j["final_dir"]), j, {
                                "notebook": err.get("notebook"), "cell": err.get("cell"), "ename": "SharedStageFailed",
                                "evalue": f"shared stage {Path(job['final_dir']).name} failed: "
                                          f"{err.get('ename')}: {err.get('evalue')}", "traceback": ""})
                            results.append(r)
                            failed.append(r)
                            bar.update(1)
                else:
                    if res["status"] != "complete":
                        failed.append(res)
                    bar.update(1)
                bar.set_postfix(failed=len(failed), refresh=False)
    except BaseException as exc:
        executor.close(cancel=True)
        bar.close()
        if isinstance(exc, KeyboardInterrupt):
            # Runs in flight stay in their temporary folders, which never count as complete.
            print(f"sweep {sweep.name} interrupted; run the same command again to resume", file=sys.stderr)
        raise
    executor.close()
    bar.close()
    wall = time.perf_counter() - t0
    for res in failed:
        err = res.get("error") or {}
        where = f"{err.get('notebook')} cell {err.get('cell')}" if err.get("notebook") else "runner"
        print(f"run {res['name']} failed in {where}: {err.get('ename')}: {err.get('evalue')} "
              f"(see {sweep_dir / res['name']})", file=sys.stderr)
    info = {"name": sweep.name, "source": sweep.source, "wall_seconds": wall, "jobs": jobs,
            "executor": executor.description, "runs": len(sweep.runs), "skipped": n_skipped,
            "executed": sum(1 for r in results if r["kind"] == "run"),
            "shared_executed": sum(1 for r in results if r["kind"] == "shared"), "failed": len(failed),
            "kernel": sweep.kernel, "reuse_kernel": sweep.reuse_kernel, "grid": sweep.grid,
            "grid_axes": list(sweep.grid),
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}
    atomic_write_text(sweep_dir / "sweep.json", json.dumps(info, indent=2, sort_keys=True, default=str) + "\n")
    if report:
        write_report(sweep_dir)
    return len(failed)


# ---------------------------------------------------------------------------------------------------------------
# Report

#: Main columns of summary.md: (column, metrics.json "section.key", header). summary.csv holds every numeric metric.
REPORT_COLUMNS = (
    ("score", "03_gmm_encoding.score", "CV/BIC score"),
    ("chosen_k", "03_gmm_encoding.n_components", "K"),
    ("gmr_rmse", "04_gmr_retrieval.heldout_rmse", "GMR RMSE held-out [m]"),
    ("dtw_v", "05_control_policy.dtw_v", "DTW v"),
    ("dtw_omega", "05_control_policy.dtw_omega", "DTW ω"),
    ("corr_v", "05_control_policy.corr_v", "corr v"),
    ("corr_omega", "05_control_policy.corr_omega", "corr ω"),
    ("success", "06_generalization.success_rate", "success"),
    ("wide_success", "06_generalization.wide_success_rate", "success (wide)"),
    ("moving_success", "06_generalization.moving_success_rate", "success (moving)"),
    ("clearance", "06_generalization.min_clearance", "min clearance [m]"),
    ("path_length", "06_generalization.path_length", "path length [m]"),
    ("relative_path_length", "06_generalization.relative_path_length", "path / demonstrator's"),
    ("time_to_goal", "06_generalization.time_to_goal", "time to goal [s]"),
)


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, f"{key}."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[key] = float(v)
        elif isinstance(v, bool):
            out[key] = float(v)
    return out


def collect_runs(sweep_dir: str | os.PathLike) -> list[dict]:
    """Every run folder of a sweep: ``{"name", "status", "parameters", "metrics" (flat), "timing"}``."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise SweepError(f"{sweep_dir}: no such sweep folder")
    rows = []
    for d in sorted(p for p in sweep_dir.iterdir() if p.is_dir() and not p.name.startswith((".", "_"))):
        st = _status(d)
        if st is None:
            continue
        try:
            params = json.loads((d / "parameters.json").read_text())
        except (OSError, json.JSONDecodeError):
            params = {}
        metrics = {}
        if st.get("status") == "complete":
            try:
                metrics = _flatten(json.loads((d / "metrics.json").read_text()))
            except (OSError, json.JSONDecodeError) as exc:
                raise SweepError(f"{d / 'metrics.json'}: unreadable metrics of a complete run ({exc})") from None
        rows.append({"name": d.name, "status": st.get("status"), "parameters": params, "metrics": metrics,
                     "timing": st.get("timing", {}), "shared": st.get("shared"), "error": st.get("error")})
    return rows


def _sort_key(value):
    return (isinstance(value, str), value if not isinstance(value, str) else 0, str(value))


def summarize(rows: list[dict], group_by: tuple[str, ...]) -> list[dict]:
    """Mean and sample std (ddof=1; NaN for one run) over runs of every metric, per ``group_by`` values."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        key = tuple(r["parameters"].get(g) for g in group_by)
        groups.setdefault(key, []).append(r)
    out = []
    for key in sorted(groups, key=lambda k: tuple(_sort_key(v) for v in k)):
        members = groups[key]
        done = [r for r in members if r["status"] == "complete"]
        entry = dict(zip(group_by, key))
        entry["n_runs"] = len(done)
        entry["n_failed"] = len(members) - len(done)
        names = sorted({m for r in done for m in r["metrics"]})
        for m in names:
            vals = [r["metrics"][m] for r in done if m in r["metrics"] and math.isfinite(r["metrics"][m])]
            entry[f"{m}:mean"] = statistics.fmean(vals) if vals else math.nan
            entry[f"{m}:std"] = statistics.stdev(vals) if len(vals) > 1 else math.nan
        out.append(entry)
    return out


def _fmt(mean: float, std: float) -> str:
    if mean is None or not math.isfinite(mean):
        return "–"
    if std is None or not math.isfinite(std):
        return f"{mean:.3g}"
    return f"{mean:.3g} ± {std:.2g}"


def write_report(sweep_dir: str | os.PathLike) -> list[Path]:
    """Aggregate a sweep folder into ``summary.csv``, ``summary.md`` and plots of score and success against K.

    Groups by every grid axis but ``seed`` (from ``sweep.json``; task and n_components when absent).

    Returns
    -------
    list of Path
        The files written.
    """
    import csv

    sweep_dir = Path(sweep_dir)
    rows = collect_runs(sweep_dir)
    if not rows:
        raise SweepError(f"{sweep_dir}: holds no runs")
    try:
        info = json.loads((sweep_dir / "sweep.json").read_text())
    except (OSError, json.JSONDecodeError):
        info = {}
    axes = [a for a in (info.get("grid_axes") or []) if a != "seed"] or \
        [a for a in ("task", "n_components") if any(a in r["parameters"] for r in rows)]
    # Tables read task first, then K, whatever order the grid lists its axes in.
    axes.sort(key=lambda a: {"task": 0, "n_components": 1}.get(a, 2))
    group_by = tuple(axes)
    summary = summarize(rows, group_by)
    metric_names = sorted({k.rsplit(":", 1)[0] for s in summary for k in s if ":" in k})
    header = list(group_by) + ["n_runs", "n_failed"] + [f"{m}:{s}" for m in metric_names for s in ("mean", "std")]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for s in summary:
        writer.writerow(["" if (isinstance(s.get(h), float) and not math.isfinite(s[h])) else s.get(h, "")
                         for h in header])
    written = [atomic_write_text(sweep_dir / "summary.csv", buf.getvalue())]

    cols = [(c, m, h) for c, m, h in REPORT_COLUMNS if m in metric_names]
    lines = [f"# Sweep `{info.get('name', sweep_dir.name)}`", ""]
    n_done = sum(r["status"] == "complete" for r in rows)
    lines.append(f"{n_done} complete and {len(rows) - n_done} failed runs; mean ± std (sample, ddof=1) over seeds.")
    lines.append("")
    lines.append("| " + " | ".join(list(group_by) + ["runs"] + [h for _, _, h in cols]) + " |")
    lines.append("|" + "---|" * (len(group_by) + 1 + len(cols)))
    for s in summary:
        cells = [str(s[g]) for g in group_by] + [f"{s['n_runs']}" + (f" (+{s['n_failed']} failed)"
                                                                      if s["n_failed"] else "")]
        cells += [_fmt(s.get(f"{m}:mean"), s.get(f"{m}:std")) for _, m, _ in cols]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    failed = [r for r in rows if r["status"] != "complete"]
    if failed:
        lines.append("## Failed runs")
        lines.append("")
        for r in failed:
            e = r.get("error") or {}
            lines.append(f"- `{r['name']}`: {e.get('notebook')} cell {e.get('cell')}: {e.get('ename')}: "
                         f"{str(e.get('evalue', '')).splitlines()[0] if e.get('evalue') else ''}")
        lines.append("")
    lines += _timing_section(sweep_dir, rows, info)
    plots = _plot_against_k(sweep_dir, summary, group_by)
    written += plots
    if plots:
        lines += ["## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots] + [""]
    written.insert(1, atomic_write_text(sweep_dir / "summary.md", "\n".join(lines)))
    return written


def _timing_section(sweep_dir: Path, rows: list[dict], info: dict) -> list[str]:
    """Where the time goes: mean seconds per notebook over runs and shared stages."""
    per_nb: dict[str, list[float]] = {}
    kernel, imports, totals = [], [], []
    stages = []
    cache = sweep_dir / CACHE_DIR
    if cache.is_dir():
        for d in sorted(cache.iterdir()):
            st = _status(d)
            if st:
                stages.append(st.get("timing", {}))
    for t in [r["timing"] for r in rows] + stages:
        for nb, s in (t.get("notebooks") or {}).items():
            per_nb.setdefault(nb, []).append(s)
        if "kernel_start" in t:
            kernel.append(t["kernel_start"])
        if "import_shared" in t:
            imports.append(t["import_shared"])
        if t.get("total"):
            totals.append(t["total"])
    if not totals:
        return []
    lines = ["## Where the time goes", ""]
    if info.get("wall_seconds") is not None:
        lines.append(f"Last `lfd sweep`: {info['wall_seconds']:.1f} s wall time with {info.get('jobs')} jobs on "
                     f"{info.get('executor')}; {info.get('executed')} runs and {info.get('shared_executed')} shared "
                     f"stages executed, {info.get('skipped')} skipped as complete.")
        lines.append("")
    lines += ["| step | count | mean [s] | total [s] |", "|---|---|---|---|"]
    for name, vals in [("kernel start", kernel), ("copy shared stage", imports)] + sorted(per_nb.items()):
        if vals:
            lines.append(f"| {name} | {len(vals)} | {statistics.fmean(vals):.2f} | {sum(vals):.1f} |")
    lines.append(f"| whole job | {len(totals)} | {statistics.fmean(totals):.2f} | {sum(totals):.1f} |")
    lines += ["", "Times are of the last execution of each run folder (summed over workers, so the total exceeds "
              "the wall time when jobs run in parallel).", ""]
    return lines


def _plot_against_k(sweep_dir: Path, summary: list[dict], group_by: tuple[str, ...]) -> list[Path]:
    if "n_components" not in group_by:
        return []
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    others = [g for g in group_by if g != "n_components"]
    written = []
    for metric, ylabel, fname in (("03_gmm_encoding.score", "model-selection score", "score_vs_k.png"),
                                  ("06_generalization.success_rate", "closed-loop success rate",
                                   "success_vs_k.png")):
        if not any(f"{metric}:mean" in s for s in summary):
            continue
        fig, ax = plt.subplots(figsize=(5.5, 3.6))
        series: dict[tuple, list[dict]] = {}
        for s in summary:
            series.setdefault(tuple(s[g] for g in others), []).append(s)
        for label, members in series.items():
            fixed = sorted((s for s in members if not isinstance(s["n_components"], str)),
                           key=lambda s: s["n_components"])
            xs = [s["n_components"] for s in fixed]
            ys = [s.get(f"{metric}:mean", math.nan) for s in fixed]
            es = [s.get(f"{metric}:std", math.nan) for s in fixed]
            es = [0.0 if not math.isfinite(e) else e for e in es]
            line = ax.errorbar(xs, ys, yerr=es, marker="o", capsize=3, label=" ".join(map(str, label)) or "runs")
            for s in members:
                if isinstance(s["n_components"], str) and f"{metric}:mean" in s:
                    kx = s.get("03_gmm_encoding.n_components:mean", math.nan)
                    if math.isfinite(kx):
                        ax.errorbar([kx], [s[f"{metric}:mean"]],
                                    yerr=[0.0 if not math.isfinite(s.get(f"{metric}:std", math.nan))
                                          else s[f"{metric}:std"]],
                                    marker="*", markersize=12, capsize=3, color=line.lines[0].get_color(),
                                    linestyle="none", label=f"{' '.join(map(str, label))} {s['n_components']} "
                                                            f"(mean K {kx:.1f})")
        ax.set_xlabel("number of components K")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        written.append(save_figure(fig, sweep_dir, fname, subdir=None))
        plt.close(fig)
    return written
