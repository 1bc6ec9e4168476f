"""Sweep files: loading and validating them, and the notebooks' ``parameters`` cells.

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
    report:                           # optional: how `lfd report` lays out the table (see ReportSpec)
      group_by: [task, n_components]
      columns:
        - {metric: 03_gmm_encoding.score, header: CV score}
      plots:
        - {metric: 03_gmm_encoding.score, x: n_components, ylabel: score, file: score_vs_k.png}

Every parameter must be declared in the cell tagged ``parameters`` of at least one of the notebooks, and its value
must match the declared type (the annotation, or the default's type). Each notebook receives only the parameters
it declares, plus ``run_dir`` (the run folder) and ``run_name`` (``<sweep>/<run>``, which gives the run's rerun
recording id).
"""

from __future__ import annotations

import ast
import hashlib
import itertools
import os
import re
import string
from dataclasses import dataclass, field
from pathlib import Path

from lfd.io import LfdFileError, load_yaml, results_path
from lfd.io import results_root as results_root_folder
from lfd.sweep import cache, provenance
from lfd.sweep.names import check_sweep_runs
from lfd.sweep.notebooks import Cell, NotebookError, read_cells
from lfd.world.maps import MapError, load_map

__all__ = [
    "SweepError",
    "Parameter",
    "NotebookSpec",
    "Run",
    "Sweep",
    "ReportSpec",
    "notebook_parameters",
    "load_sweep",
    "NOTEBOOKS_DIR",
    "RUNNER_PARAMETERS",
]

REPO_ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS_DIR = REPO_ROOT / "notebooks"
#: Parameters the runner sets itself; a sweep file may not.
RUNNER_PARAMETERS = ("run_dir", "run_name")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+=-]*$")
_SWEEP_KEYS = {
    "name",
    "notebooks",
    "notebooks_dir",
    "shared",
    "kernel",
    "timeout",
    "reuse_kernel",
    "run_name",
    "parameters",
    "grid",
    "overrides",
    "report",
}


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


_TYPE_NAMES = {
    "int": int,
    "float": float,
    "str": str,
    "bool": bool,
    "list": list,
    "dict": dict,
    "None": type(None),
    "tuple": list,
}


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
    raise SweepError(
        f"{where}: annotation {ast.unparse(node)!r} is not one of "
        f"{', '.join(sorted(_TYPE_NAMES))} (or a union of them with |)"
    )


def _read_cells(path: Path) -> list[Cell]:
    try:
        return read_cells(path)
    except NotebookError as exc:
        raise SweepError(str(exc)) from None


def notebook_parameters(path: str | os.PathLike) -> dict[str, Parameter]:
    """The parameters declared by the one cell tagged ``parameters`` of a notebook.

    The cell may hold only plain assignments of literals (optionally annotated) and comments.

    Raises
    ------
    SweepError
        No cell, or more than one, tagged ``parameters``; anything but literal assignments in it.
    """
    path = Path(path)
    cells = [c for c in _read_cells(path) if "parameters" in c.tags]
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


@dataclass(frozen=True)
class Column:
    """One column of the report's table: the ``metrics.json`` key ``section.key`` and its header."""

    metric: str
    header: str


@dataclass(frozen=True)
class Plot:
    """One plot of the report: a metric's mean ± std over ``over`` against the group axis ``x``.

    Groups whose ``x`` value is not a number (K ``"auto"``) are drawn as stars at the mean of ``x_metric`` over
    their runs (the K actually chosen), when given.
    """

    metric: str
    x: str
    ylabel: str
    file: str
    x_metric: str | None = None


@dataclass(frozen=True)
class ReportSpec:
    """How the report lays out a sweep: taken from the sweep file's ``report:`` section.

    Attributes
    ----------
    group_by : tuple of str or None
        Parameters whose values make one row; None: every grid axis but ``over``, in the grid's order.
    over : str
        The parameter the rows aggregate over (mean ± std), ``seed`` unless given.
    columns : tuple of Column or None
        The table's columns; None: every numeric metric the runs wrote, headed by its key.
    plots : tuple of Plot
    headline : tuple of tuple of (str, str)
        The rows of the README's headline (``lfd report --publish``): a row is shown when it matches one of these
        selections, each a few (parameter, value) pairs compared as text; empty: every row. summary.md has all.
    """

    group_by: tuple[str, ...] | None = None
    over: str = "seed"
    columns: tuple[Column, ...] | None = None
    plots: tuple[Plot, ...] = ()
    headline: tuple[tuple[tuple[str, str], ...], ...] = ()

    def to_json(self) -> dict:
        return {
            "group_by": None if self.group_by is None else list(self.group_by),
            "over": self.over,
            "columns": None if self.columns is None else [vars(c) for c in self.columns],
            "plots": [vars(p) for p in self.plots],
            "headline": [dict(sel) for sel in self.headline],
        }

    @classmethod
    def from_json(cls, data) -> ReportSpec:
        """The inverse of :meth:`to_json`; the default spec for anything that is not such a mapping."""
        try:
            return cls(
                group_by=None if data.get("group_by") is None else tuple(data["group_by"]),
                over=data.get("over", "seed"),
                columns=None if data.get("columns") is None else tuple(Column(**c) for c in data["columns"]),
                plots=tuple(Plot(**p) for p in data.get("plots") or ()),
                headline=tuple(tuple((str(k), str(v)) for k, v in sel.items()) for sel in data.get("headline") or ()),
            )
        except (AttributeError, TypeError, KeyError):
            return cls()

    def in_headline(self, row: dict) -> bool:
        """Whether a summary row (parameter values by name) is one of :attr:`headline`'s."""
        return not self.headline or any(all(str(row.get(k)) == v for k, v in sel) for sel in self.headline)

    def axes(self, grid_axes) -> tuple[str, ...]:
        """The grouping parameters for a grid with these axes."""
        if self.group_by is not None:
            return self.group_by
        return tuple(a for a in grid_axes if a != self.over)


_REPORT_KEYS = {"group_by", "over", "columns", "plots", "headline"}
_PLOT_KEYS = {"metric", "x", "ylabel", "file", "x_metric"}
_METRIC_RE = re.compile(r"^[^\s.][^\s]*\.[^\s]+$")


def _report_spec(data, source: str, known: set[str]) -> ReportSpec:
    """Validate a sweep file's ``report:`` section; ``known`` are the parameters the notebooks declare."""
    if data is None:
        return ReportSpec()
    where = f"{source}: field 'report"
    if not isinstance(data, dict):
        raise SweepError(f"{where}': must be a mapping with keys {', '.join(sorted(_REPORT_KEYS))}")
    unknown = sorted(set(map(str, data)) - _REPORT_KEYS)
    if unknown:
        raise SweepError(f"{where}.{unknown[0]}': unknown key (known: {', '.join(sorted(_REPORT_KEYS))})")

    def parameter(value, field_name):
        if not isinstance(value, str) or value not in known:
            raise SweepError(
                f"{where}.{field_name}': {value!r} is not a parameter of the notebooks ({', '.join(sorted(known))})"
            )
        return value

    def metric(value, field_name):
        if not isinstance(value, str) or not _METRIC_RE.match(value):
            raise SweepError(
                f"{where}.{field_name}': {value!r} is not a metrics key 'section.key' (e.g. 03_gmm_encoding.score)"
            )
        return value

    over = parameter(data.get("over", "seed"), "over") if "over" in data else "seed"
    group_by = data.get("group_by")
    if group_by is not None:
        if not isinstance(group_by, list) or not group_by:
            raise SweepError(f"{where}.group_by': must be a non-empty list of parameters, got {group_by!r}")
        group_by = tuple(parameter(g, f"group_by[{i}]") for i, g in enumerate(group_by))
        if len(set(group_by)) != len(group_by) or over in group_by:
            raise SweepError(f"{where}.group_by': {list(group_by)} repeats a parameter or holds over={over!r}")
    columns = data.get("columns")
    if columns is not None:
        if not isinstance(columns, list) or not columns:
            raise SweepError(f"{where}.columns': must be a non-empty list of {{metric: ..., header: ...}}")
        parsed = []
        for i, c in enumerate(columns):
            if isinstance(c, str):
                c = {"metric": c}
            if not isinstance(c, dict) or not set(c) <= {"metric", "header"} or "metric" not in c:
                raise SweepError(
                    f"{where}.columns[{i}]': must be a metrics key or {{metric: ..., header: ...}}, got {c!r}"
                )
            header = c.get("header", c["metric"])
            if not isinstance(header, str) or not header.strip() or "|" in header:
                raise SweepError(f"{where}.columns[{i}].header': must be non-empty text without '|', got {header!r}")
            parsed.append(Column(metric(c["metric"], f"columns[{i}].metric"), header))
        columns = tuple(parsed)
    plots = data.get("plots") or []
    if not isinstance(plots, list):
        raise SweepError(f"{where}.plots': must be a list of {{metric, x, ylabel, file}}")
    parsed_plots = []
    for i, p in enumerate(plots):
        if not isinstance(p, dict) or not {"metric", "x", "file"} <= set(p) or not set(p) <= _PLOT_KEYS:
            raise SweepError(
                f"{where}.plots[{i}]': must be a mapping with metric, x, file (and optionally "
                f"ylabel, x_metric), got {p!r}"
            )
        file = p["file"]
        if not isinstance(file, str) or not _NAME_RE.match(file) or not file.endswith(".png"):
            raise SweepError(f"{where}.plots[{i}].file': {file!r} is not a plain file name ending in .png")
        ylabel = p.get("ylabel", p["metric"])
        if not isinstance(ylabel, str):
            raise SweepError(f"{where}.plots[{i}].ylabel': must be text, got {ylabel!r}")
        parsed_plots.append(
            Plot(
                metric(p["metric"], f"plots[{i}].metric"),
                parameter(p["x"], f"plots[{i}].x"),
                ylabel,
                file,
                None if p.get("x_metric") is None else metric(p["x_metric"], f"plots[{i}].x_metric"),
            )
        )
    headline = data.get("headline") or []
    rows = group_by if group_by is not None else tuple(sorted(known))
    if not isinstance(headline, list):
        raise SweepError(f"{where}.headline': must be a list of {{parameter: value}} selections, got {headline!r}")
    selections = []
    for i, sel in enumerate(headline):
        if not isinstance(sel, dict) or not sel:
            raise SweepError(f"{where}.headline[{i}]': must be a mapping {{parameter: value}}, got {sel!r}")
        for k, v in sel.items():
            if k not in rows:
                raise SweepError(f"{where}.headline[{i}].{k}': not a parameter of the rows ({', '.join(rows)})")
            if not isinstance(v, (str, int, float)) or isinstance(v, bool):
                raise SweepError(f"{where}.headline[{i}].{k}': must be one value, got {v!r}")
        selections.append(tuple((str(k), str(v)) for k, v in sel.items()))
    return ReportSpec(
        group_by=group_by, over=over, columns=columns, plots=tuple(parsed_plots), headline=tuple(selections)
    )


@dataclass(frozen=True)
class NotebookSpec:
    name: str
    path: Path
    parameters: dict
    code_hash: str


@dataclass(frozen=True)
class Run:
    """One grid point: its folder name, full parameters, the shared stage it reuses (or None), its key, and the
    static part of the stage key of each of its own notebooks (:mod:`lfd.sweep.reuse`), by notebook name."""

    name: str
    parameters: dict
    shared_key: str | None
    key: str
    stage_keys: dict = field(default_factory=dict)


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
    shared_stages: dict = field(default_factory=dict)  # key -> parameters of the shared notebooks
    shared_stage_keys: dict = field(default_factory=dict)  # key -> {notebook: static stage key}
    results_root: Path | None = None
    report: ReportSpec = field(default_factory=ReportSpec)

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
        raise SweepError(
            f"{source}: {what} {name!r}{note} is not a plain folder name inside {base} (letters, "
            f"digits, '_.+=-'; no '/', no leading '.' or '_')"
        )
    results_path(name, root=base)  # second guard: refuses anything that would leave base
    return name


def _default_run_name(grid: dict) -> str:
    """``{task}-K{n_components}-s{seed}`` for the usual axes, then ``<axis><value>`` for any other."""
    short = {"task": "{task}", "n_components": "K{n_components}", "seed": "s{seed}"}
    parts = [short[a] for a in short if a in grid] + [f"{a}{{{a}}}" for a in grid if a not in short]
    return "-".join(parts) or "run"


def _check_run_name(template: str, grid: dict, source: str) -> None:
    """A run name template may name only the grid's axes, each as ``{axis}`` or ``{axis:spec}``: anything else
    (``{task.__class__.__name__}``, ``{0}``, ``{seed!r}``, a fixed parameter) names no grid point."""
    axes = ", ".join(f"{{{a}}}" for a in grid) or "none: the sweep has no grid"
    allowed = f"allowed: {axes}; each may take a format spec, e.g. {{seed:03d}}"
    where = f"{source}: field 'run_name'"
    try:
        parts = list(string.Formatter().parse(template))
    except ValueError as exc:
        raise SweepError(f"{where}: {template!r} is not a format string ({exc}; {allowed})") from None
    for _, name, spec, conversion in parts:
        if name is None:
            continue
        shown = "{" + name + (f"!{conversion}" if conversion else "") + (f":{spec}" if spec else "") + "}"
        if name not in grid or conversion or "{" in (spec or ""):
            raise SweepError(f"{where}: placeholder {shown!r} of {template!r} is not an axis of the grid ({allowed})")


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
        data = load_yaml(path)  # the one YAML loader: a key given twice is an error, not the last one kept
    except LfdFileError as exc:
        raise SweepError(str(exc)) from None
    if not isinstance(data, dict):
        raise SweepError(f"{source}: must hold a mapping of fields, got {type(data).__name__}")
    unknown = sorted(set(map(str, data)) - _SWEEP_KEYS)
    if unknown:
        raise SweepError(f"{source}: field {unknown[0]!r}: unknown key (known: {', '.join(sorted(_SWEEP_KEYS))})")

    try:
        root = results_root_folder(results_root).resolve()
    except ValueError as exc:  # LFD_RESULTS="" would silently mean the current folder
        raise SweepError(f"{source}: {exc}") from None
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
            raise SweepError(
                f"{source}: field 'notebooks[{i}]': unknown notebook {nb_name!r} "
                f"(in {nb_dir}: {', '.join(available) or 'none'})"
            )
        params = notebook_parameters(nb_path)
        if "run_dir" not in params:
            raise SweepError(f"{nb_path}: parameters cell must declare run_dir (where the notebook writes)")
        specs.append(NotebookSpec(nb_path.stem, nb_path, params, cache.notebook_code_hash(_read_cells(nb_path))))
    declared: dict[str, list[tuple[str, Parameter]]] = {}
    for spec in specs:
        for p in spec.parameters.values():
            declared.setdefault(p.name, []).append((spec.name, p))

    shared = data.get("shared", [])
    if not isinstance(shared, list) or shared != [s.name for s in specs[: len(shared)]]:
        raise SweepError(
            f"{source}: field 'shared': must list the first notebooks of 'notebooks' in order, got {shared!r}"
        )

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
            raise SweepError(
                f"{source}: field '{field_name}': unknown parameter {key!r} (declared by the notebooks: {known})"
            )
        if key in RUNNER_PARAMETERS:
            raise SweepError(f"{source}: field '{field_name}': parameter {key!r} is set by the runner")
        for nb_name, p in declared[key]:
            if not p.accepts(value):
                raise SweepError(
                    f"{source}: field '{field_name}': {key}={value!r} has type "
                    f"{type(value).__name__}, but {nb_name} declares {key}: {p.annotation}"
                )

    fixed = data.get("parameters", {}) or {}
    if not isinstance(fixed, dict):
        raise SweepError(f"{source}: field 'parameters': must be a mapping, got {type(fixed).__name__}")
    for k, v in fixed.items():
        check(f"parameters.{k}", k, v)
    grid = data.get("grid", {})
    if "grid" in data and not grid:
        raise SweepError(
            f"{source}: field 'grid': is empty; give each parameter to vary and its values (e.g. seed: [0, 1, 2]), "
            f"or leave 'grid' out for one run of 'parameters'"
        )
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
        if (
            not isinstance(ov, dict)
            or set(ov) != {"when", "set"}
            or not isinstance(ov["when"], dict)
            or not isinstance(ov["set"], dict)
        ):
            raise SweepError(f"{source}: field 'overrides[{i}]': must be a mapping with 'when' and 'set' mappings")
        for k, v in ov["when"].items():
            check(f"overrides[{i}].when.{k}", k, v)
        for k, v in ov["set"].items():
            check(f"overrides[{i}].set.{k}", k, v)

    report = _report_spec(data.get("report"), source, set(declared) - set(RUNNER_PARAMETERS))

    template = data.get("run_name", _default_run_name(grid))
    if not isinstance(template, str):
        raise SweepError(f"{source}: field 'run_name': must be a format string, got {template!r}")
    _check_run_name(template, grid, source)

    sweep_dir = results_path(name, root=root)
    defaults = {}
    for spec in specs:
        for p in spec.parameters.values():
            defaults.setdefault(p.name, p.default)
    tasks_checked: dict[str, str] = {}
    points, seen = [], {}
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
            raise SweepError(
                f"{source}: field 'run_name': {template!r} gives {run_name!r} for both {seen[run_name]} "
                f"and {point}; add the differing parameter to it"
            )
        seen[run_name] = point
        map_hash = ""
        if "task" in params:
            task = params["task"]
            if task not in tasks_checked:
                if not isinstance(task, str) or not _NAME_RE.match(task):
                    raise SweepError(f"{source}: parameter task={task!r} is not a plain map name")
                try:
                    tasks_checked[task] = hashlib.sha256(Path(load_map(task).source).read_bytes()).hexdigest()
                except MapError as exc:
                    raise SweepError(f"{source}: parameter task={task!r}: {exc}") from None
            map_hash = tasks_checked[task]
        points.append((run_name, params, map_hash))
    # Every run's parameters are checked before any key is computed: a bad sweep file is refused at once, not
    # after hashing the package code of every notebook.
    check_sweep_runs(source, [(run_name, params) for run_name, params, _ in points], sweep_dir)

    shared_specs = specs[: len(shared)]
    # The package code each part can run: the import closure of its notebooks (see lfd.sweep.cache).
    shared_code = cache.code_hash([s.path for s in shared_specs]) if shared_specs else ""
    all_code = cache.code_hash([s.path for s in specs])
    own_code = {s.name: cache.code_hash([s.path]) for s in specs}  # each notebook's own closure: its stage key
    versions = provenance.pinned_versions()  # a new numpy or pybullet may change results too
    runs, stages, stage_keys = [], {}, {}
    for run_name, params, map_hash in points:
        shared_key = None
        if shared_specs:
            stage_params = {k: v for k, v in params.items() if any(k in s.parameters for s in shared_specs)}
            shared_key = cache.hash_object(
                {
                    "parameters": stage_params,
                    "notebooks": [s.code_hash for s in shared_specs],
                    "map": map_hash,
                    "code": shared_code,
                    "versions": versions,
                }
            )[:16]
            stages.setdefault(shared_key, stage_params)
        static = {
            spec.name: cache.hash_object(
                {
                    "notebook": spec.code_hash,
                    "code": own_code[spec.name],
                    "parameters": {k: v for k, v in params.items() if k in spec.parameters},
                    "map": map_hash,
                    "reuse_kernel": reuse,
                    "versions": versions,
                }
            )
            for spec in specs
        }
        if shared_key is not None:
            stage_keys.setdefault(shared_key, {s.name: static[s.name] for s in shared_specs})
        key = cache.hash_object(
            {
                "parameters": params,
                "notebooks": [s.code_hash for s in specs],
                "map": map_hash,
                "code": all_code,
                "shared": shared_key,
                "reuse_kernel": reuse,
                "versions": versions,
            }
        )[:16]
        runs.append(Run(run_name, params, shared_key, key, {s.name: static[s.name] for s in specs[len(shared) :]}))
    return Sweep(
        name=name,
        source=source,
        notebooks=tuple(specs),
        shared=tuple(shared),
        kernel=kernel,
        timeout=None if timeout is None else float(timeout),
        reuse_kernel=reuse,
        grid=grid,
        runs=tuple(runs),
        shared_stages=stages,
        shared_stage_keys=stage_keys,
        results_root=root,
        report=report,
    )
