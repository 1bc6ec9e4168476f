"""The model's commands, ``lfd predict`` and ``lfd plot``: query a fitted model and draw it, in its data's units.

Any model file :func:`lfd.models.files.load_model` reads, but a task-parameterized mixture (whose queries need
frames the command line has no form for). ``lfd predict`` answers queries given on the command line (``--at``) or
in a CSV file (``--inputs``):

- a mixture (``lfd.mixture/1``, ``lfd fit``'s): the GMR mean and covariance of the outputs given the inputs
  (default inputs ``t`` when the model has it, else its positions x, y; default outputs every other column);
- a stable dynamical system (``lfd.stable/1``: SEDS, LPV-DS; ``lfd.clfdm/1``: CLF-DM): the velocity at each
  position, or with ``--duration`` the trajectories from those positions by the model's own ``integrate``.

Queries are checked before anything is computed, each problem one line naming the option or the file, line and
column: the wrong number of values in a tuple, a value that is not a finite number, a column the model does not
have, a CSV column in another unit than the model's (when both say theirs). A time outside the span the model was
fitted on (``0 .. info["duration"]``) is answered -- the GMR is defined for any time; there it extrapolates
the nearest components' regressions -- with a one-line warning on stderr and the same line in the JSON's ``warnings``.

``lfd plot`` draws :func:`lfd.viz.model.mixture_figure` or :func:`lfd.viz.model.ds_figure` into a PNG (or SVG,
PDF), written atomically. Neither command writes anything (not even ``--out``'s folder) when it fails.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from lfd.data.loading import load_any_demos
from lfd.data.sources.csv import parse_header
from lfd.io import LfdFileError, atomic_write_text, prepare_output
from lfd.models.clf import CLFDM, CLFDM_SCHEMA
from lfd.models.files import load_model
from lfd.models.gmr import GMR
from lfd.models.mixture import MIXTURE_SCHEMA, GMMError, Mixture
from lfd.models.stable import STABLE_SCHEMA, StableDS
from lfd.models.tpgmm import TaskParameterizedMixture
from lfd.params import ParameterError
from lfd.viz.demos import save_figure
from lfd.viz.model import (
    POSITION,
    FigureError,
    check_demos,
    ds_columns,
    ds_figure,
    lyapunov_climb,
    mixture_figure,
    mixture_units,
    rollout_step,
    time_range,
)

__all__ = ["read_model", "predict_command", "plot_command", "result_json", "result_csv", "add_parsers"]

Model = Mixture | StableDS | CLFDM

#: What the commands read: a mixture or a stable dynamical system.
Model = Mixture | StableDS | CLFDM
#: Their schemas, for the message that refuses any other model file.
SCHEMAS = (MIXTURE_SCHEMA, STABLE_SCHEMA, CLFDM_SCHEMA)
#: The figure formats ``lfd plot`` writes (by the suffix of ``--out``).
FIGURE_SUFFIXES = (".png", ".svg", ".pdf")


# ---------------------------------------------------------------------------------------------------------------
# Models and queries


def read_model(path: str | os.PathLike) -> Model:
    """The model in ``path`` (:func:`lfd.models.files.load_model`), one the commands can query.

    Raises
    ------
    LfdFileError
        One line naming the file: what ``load_model`` refuses (no such file, not a model file), or a
        task-parameterized mixture.
    """
    model = load_model(path)
    if isinstance(model, TaskParameterizedMixture):
        raise LfdFileError(
            f"{path}: a task-parameterized mixture (lfd.tpmixture/1), whose queries need its frames; lfd predict and "
            f"lfd plot read {', '.join(SCHEMAS)}"
        )
    return model


def kind_of(model: Model) -> str:
    """``"mixture"``, ``"stable"`` (StableDS) or ``"clfdm"``: the ``kind`` of the commands' output."""
    return "mixture" if isinstance(model, Mixture) else "stable" if isinstance(model, StableDS) else "clfdm"


def parse_at(values: Sequence[str], columns: Sequence[str]) -> np.ndarray:
    """``--at`` values as queries (n, len(columns)): plain numbers for one column, comma-separated tuples for more.

    Raises
    ------
    ParameterError
        A tuple of the wrong length, a value that is not a finite number.
    """
    k = len(columns)
    rows = []
    for text in values:
        parts = [p.strip() for p in text.split(",")]
        if len(parts) != k:
            example = ",".join(str(10 * (i + 1)) for i in range(k))
            raise ParameterError(
                f"--at {text!r}: {len(parts)} value{'s' if len(parts) != 1 else ''} for the "
                f"{k} input{'s' if k != 1 else ''} ({', '.join(columns)})"
                + (f"; write each query as a comma-separated tuple, e.g. --at {example}" if k > 1 else "")
            )
        try:
            row = [float(p) for p in parts]
        except ValueError:
            raise ParameterError(f"--at {text!r}: not a number") from None
        if not all(math.isfinite(v) for v in row):
            raise ParameterError(f"--at {text!r}: not a finite number")
        rows.append(row)
    return np.array(rows, dtype=float).reshape(len(rows), k)


def read_inputs(
    path: str | os.PathLike, columns: Sequence[str] | None, units: dict[str, str]
) -> tuple[list[str], np.ndarray]:
    """Queries from a CSV file whose header names the input columns with their units (``t [s]``), as
    ``lfd import`` reads them.

    Parameters
    ----------
    columns : sequence of str, optional
        The columns to take (the file may hold more); default every column of the file.
    units : dict
        The model's units {column: unit}: a column whose unit the file states must have the model's.

    Returns
    -------
    columns : list of str
    X : ndarray (n, len(columns))

    Raises
    ------
    LfdFileError
        One line naming the file (and the line and column): no such file, no header, a missing column, a unit that
        differs from the model's, a cell that is not a finite number, no rows.
    """
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            lines = [(i + 1, row) for i, row in enumerate(csv.reader(fh))]
    except FileNotFoundError:
        raise LfdFileError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise LfdFileError(f"{path}: is a folder, not a CSV file") from None
    except UnicodeDecodeError as exc:
        raise LfdFileError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except csv.Error as exc:
        raise LfdFileError(f"{path}: not valid CSV ({exc})") from None
    lines = [(n, r) for n, r in lines if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    if not lines:
        raise LfdFileError(f"{path}: empty file (no header)")
    names, file_units = parse_header(lines[0][1], str(path))
    wanted = list(names) if columns is None else list(columns)
    missing = [c for c in wanted if c not in names]
    if missing:
        raise LfdFileError(f"{path}: no column {missing[0]!r} (columns: {', '.join(names)})")
    for c in wanted:
        unit = file_units[names.index(c)]
        if unit and units.get(c) and unit != units[c]:
            raise LfdFileError(f"{path}: column {c!r} is in {unit!r}, the model's in {units[c]!r}")
    rows = lines[1:]
    if not rows:
        raise LfdFileError(f"{path}: header but no rows")
    idx = [names.index(c) for c in wanted]
    X = np.empty((len(rows), len(idx)))
    for r, (line, row) in enumerate(rows):
        if len(row) != len(names):
            raise LfdFileError(f"{path}: line {line} has {len(row)} fields, the header has {len(names)}")
        for j, i in enumerate(idx):
            text = row[i].strip()
            try:
                X[r, j] = float(text)
            except ValueError:
                what = "is empty" if not text else f"is {text!r}, not a number"
                raise LfdFileError(f"{path}: line {line}, column {names[i]!r} {what}") from None
            if not math.isfinite(X[r, j]):
                raise LfdFileError(f"{path}: line {line}, column {names[i]!r} is {text!r}, not a finite number")
    return wanted, X


def _columns(mixture: Mixture, names: Sequence[str], option: str) -> list[str]:
    """Column or variable names (``position`` -> x, y) as the model's column names."""
    try:
        return [mixture.columns[i] for i in mixture.index(list(names))]
    except GMMError as exc:
        raise ParameterError(f"{option}: {exc}") from None


def default_inputs(mixture: Mixture) -> list[str]:
    """``t`` when the model has it, else its position columns."""
    if "t" in mixture.columns:
        return ["t"]
    if all(c in mixture.columns for c in POSITION):
        return list(POSITION)
    raise ParameterError(
        f"the model has no t and no x, y columns, so there are no default inputs: name them with --given "
        f"(columns: {', '.join(mixture.columns)})"
    )


def _outside_time(mixture: Mixture, inputs: Sequence[str], X: np.ndarray) -> list[str]:
    """The warning for queries whose time lies outside the span the model was fitted on (none without one)."""
    if "t" not in inputs or "duration" not in mixture.info:
        return []
    lo, hi = time_range(mixture)
    t = X[:, list(inputs).index("t")]
    tol = 1e-9 * max(abs(hi - lo), 1.0)
    out = np.flatnonzero((t < lo - tol) | (t > hi + tol))
    if not len(out):
        return []
    unit = mixture_units(mixture).get("t", "s")
    shown = ", ".join(f"{t[i]:g}" for i in out[:5]) + (", ..." if len(out) > 5 else "")
    return [
        f"{len(out)} quer{'y' if len(out) == 1 else 'ies'} outside the model's time span {lo:g} .. {hi:g} {unit} "
        f"(t = {shown}): the GMR there extrapolates its nearest components, it has seen no data"
    ]


# ---------------------------------------------------------------------------------------------------------------
# Commands


def predict_command(
    model_path: str | os.PathLike,
    *,
    at: Sequence[str] | None = None,
    inputs_path: str | os.PathLike | None = None,
    given: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
    duration: float | None = None,
    dt: float | None = None,
) -> dict:
    """``lfd predict``: load the model, read the queries (``at`` or ``inputs_path``), answer them.

    Returns
    -------
    dict
        JSON-ready: ``model``, ``kind``, ``inputs``, ``outputs`` (column names), ``units`` {column: unit} (those
        the model records), ``at`` (n, n_inputs) and ``warnings``; a mixture adds ``mean`` (n, n_outputs) and
        ``cov`` (n, n_outputs, n_outputs); a stable model ``velocity`` (n, d) [unit/s], or with ``duration``
        ``t`` (n_steps + 1,) [s] and ``paths`` (n, n_steps + 1, d).
    """

    if (at is None) == (inputs_path is None):
        raise ParameterError("give the queries with --at or --inputs (one of them)")
    model = read_model(model_path)
    head: dict = {"model": str(model_path), "kind": kind_of(model)}
    if isinstance(model, Mixture):
        if duration is not None or dt is not None:
            raise ParameterError("--duration and --dt are for stable models; a mixture answers GMR queries")
        units = mixture_units(model)
        inputs = _columns(model, given, "--given") if given else None
        if at is not None:
            inputs = inputs or default_inputs(model)
            X = parse_at(at, inputs)
        else:
            assert inputs_path is not None
            inputs, X = read_inputs(inputs_path, inputs, units)
            inputs = _columns(model, inputs, str(inputs_path))
        out_cols = _columns(model, outputs, "--outputs") if outputs else None
        try:
            gmr = GMR(model, inputs, out_cols)
        except GMMError as exc:
            raise ParameterError(f"--given/--outputs: {exc}") from None
        mean, cov = gmr.predict(X)
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        cols = [*gmr.input_columns, *gmr.output_columns]
        return {
            **head,
            "inputs": list(gmr.input_columns),
            "outputs": list(gmr.output_columns),
            "units": {c: units[c] for c in cols if c in units},
            "at": X.tolist(),
            "mean": mean.tolist(),
            "cov": cov.tolist(),
            "warnings": _outside_time(model, inputs, X),
        }
    if given or outputs:
        raise ParameterError(
            "--given and --outputs are for mixtures; a stable model maps its positions to their velocities"
        )
    pos, vel, units = ds_columns(model)
    recorded = (getattr(model, "info_", None) or {}).get("columns") == pos
    if at is not None:
        X = parse_at(at, pos)
    else:
        assert inputs_path is not None
        _, X = read_inputs(inputs_path, pos if recorded else None, units)
        if X.shape[1] != len(pos):
            raise LfdFileError(f"{inputs_path}: {X.shape[1]} columns, the model has {len(pos)} positions")
    result = {
        **head,
        "inputs": pos,
        "outputs": vel,
        "units": {c: units[c] for c in [*pos, *vel] if c in units},
        "at": X.tolist(),
    }
    if duration is None:
        if dt is not None:
            raise ParameterError("--dt needs --duration (the trajectories' length)")
        result["velocity"] = np.atleast_2d(model.predict(X)).tolist()
    else:
        step = rollout_step(model, duration, 200) if dt is None else dt
        if step > duration:
            raise ParameterError(f"--dt {step:g} s is longer than --duration {duration:g} s")
        paths = model.integrate(X, duration, step)  # (n_steps + 1, n, d)
        climb = lyapunov_climb(model, paths)
        if climb is not None:
            k, j = climb
            raise ParameterError(
                f"--dt {step:g} s is too large for this field: the trajectory from {X[j].tolist()} climbs the "
                f"Lyapunov function at t = {k * step:g} s (the integration is unstable); try --dt "
                f"{min(rollout_step(model, duration, 200), step / 4):.3g} or less"
            )
        result["t"] = (step * np.arange(paths.shape[0])).tolist()
        result["paths"] = np.swapaxes(paths, 0, 1).tolist()
    result["warnings"] = []
    return result


def result_json(result: dict) -> str:
    """:func:`predict_command`'s result as JSON text: one key a line, and an array of arrays (``at``, ``mean``,
    ``cov``, ``paths``) one query a line."""
    lines = []
    for key, value in result.items():
        if isinstance(value, list) and value and isinstance(value[0], list):
            text = "[\n    " + ",\n    ".join(json.dumps(row) for row in value) + "\n  ]"
        else:
            text = json.dumps(value)
        lines.append(f"  {json.dumps(key)}: {text}")
    return "{\n" + ",\n".join(lines) + "\n}\n"


def _unit_product(a: str, b: str) -> str:
    """The unit of a covariance of quantities in ``a`` and ``b`` (``mm^2``, ``(mm/s)^2``, ``mm*(mm/s)``); ""
    when either is unknown."""
    if not a or not b:
        return ""
    wrap = [f"({u})" if any(ch in u for ch in "/*^ ") else u for u in (a, b)]
    return f"{wrap[0]}^2" if a == b else f"{wrap[0]}*{wrap[1]}"


def result_csv(result: dict) -> str:
    """:func:`predict_command`'s result as CSV text with a header of names and units (``x [mm]``).

    A mixture: one row per query, the inputs, every output's mean, then the covariance's upper triangle
    (``cov(x,y) [mm^2]``). A stable model: the positions and velocities per query, or with trajectories one row
    per sample (``start``, ``t [s]``, the positions). Numbers are written as Python's shortest round-trip form,
    as in the JSON: both carry the same values.
    """
    units = result["units"]
    inputs, outputs = result["inputs"], result["outputs"]

    def name(c: str, unit: str | None = None) -> str:
        unit = units.get(c, "") if unit is None else unit
        return f"{c} [{unit}]" if unit else c

    if "paths" in result:
        header = ["start", name("t", "s"), *(name(c) for c in inputs)]
        body = [
            [str(j), repr(t), *map(repr, p)]
            for j, path in enumerate(result["paths"])
            for t, p in zip(result["t"], path)
        ]
    elif "velocity" in result:
        header = [name(c) for c in [*inputs, *outputs]]
        body = [[*map(repr, x), *map(repr, v)] for x, v in zip(result["at"], result["velocity"])]
    else:
        pairs = [(a, b) for a in range(len(outputs)) for b in range(a, len(outputs))]
        header = [name(c) for c in [*inputs, *outputs]]
        header += [
            name(f"cov({outputs[a]},{outputs[b]})", _unit_product(units.get(outputs[a], ""), units.get(outputs[b], "")))
            for a, b in pairs
        ]
        body = [
            [*map(repr, x), *map(repr, m), *(repr(c[a][b]) for a, b in pairs)]
            for x, m, c in zip(result["at"], result["mean"], result["cov"])
        ]
    lines = [",".join(_csv_field(h) for h in header)] + [",".join(row) for row in body]
    return "\n".join(lines) + "\n"


def _csv_field(text: str) -> str:
    """A header field, quoted when it holds a comma (``cov(x,y) [mm^2]``)."""
    return '"' + text.replace('"', '""') + '"' if ("," in text or '"' in text) else text


def plot_command(
    model_path: str | os.PathLike,
    out_path: str | os.PathLike,
    *,
    demos_path: str | os.PathLike | None = None,
    n_std: float = 2.0,
    duration: float | None = None,
) -> dict:
    """``lfd plot``: the model's figure (:func:`lfd.viz.model.mixture_figure` or :func:`lfd.viz.model.ds_figure`)
    with the demonstrations of ``demos_path`` (any of our demo files, drawn as recorded), written atomically.

    Returns
    -------
    dict
        JSON-ready: ``out``, ``model``, ``kind``, ``n_demos`` and ``axes``: every panel's x and y labels.
    """

    out = Path(out_path)
    if out.suffix.lower() not in FIGURE_SUFFIXES:
        raise ParameterError(f"--out {out}: the figure is written as {', '.join(FIGURE_SUFFIXES)} (by the suffix)")
    model = read_model(model_path)
    demos = list(load_any_demos(demos_path)) if demos_path is not None else []
    try:
        check_demos(model, demos)
    except FigureError as exc:
        raise FigureError(f"{demos_path}: {exc}") from None
    title = Path(model_path).name
    try:
        if isinstance(model, Mixture):
            if duration is not None:
                raise ParameterError("--duration (of the rollouts) is for stable models")
            fig = mixture_figure(model, demos, n_std=n_std)
            fig.suptitle(title, fontsize="medium")
        else:
            fig = ds_figure(model, demos, duration=duration)
    except FigureError as exc:
        raise FigureError(f"{model_path}: {exc}") from None
    prepare_output(out)  # only now: a failed plot leaves no folder behind either
    save_figure(fig, out)
    return {
        "out": str(out),
        "model": str(model_path),
        "kind": kind_of(model),
        "n_demos": len(demos),
        "axes": [[ax.get_xlabel(), ax.get_ylabel()] for ax in fig.axes if ax.get_label() != "<colorbar>"],
    }


# ---------------------------------------------------------------------------------------------------------------
# The command line: arguments and handlers


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _warn(command: str, warnings: Sequence[str]) -> None:
    for line in warnings:
        print(f"lfd {command}: warning: {line}", file=sys.stderr)


def cmd_predict(args) -> int:
    fmt = args.format or ("csv" if args.out is not None and Path(args.out).suffix.lower() == ".csv" else "json")
    result = predict_command(
        args.model,
        at=args.at,
        inputs_path=args.inputs,
        given=args.given,
        outputs=args.outputs,
        duration=args.duration,
        dt=args.dt,
    )
    _warn("predict", result["warnings"])
    text = result_csv(result) if fmt == "csv" else result_json(result)
    if args.out is None:
        sys.stdout.write(text)
    else:
        prepare_output(args.out)  # after the queries are answered: a failed query leaves no folder behind
        atomic_write_text(args.out, text)
        print(json.dumps({"out": str(args.out), "kind": result["kind"], "format": fmt, "n": len(result["at"])}))
    return 0


def cmd_plot(args) -> int:
    summary = plot_command(args.model, args.out, demos_path=args.demos, n_std=args.n_std, duration=args.duration)
    sys.stdout.write(result_json(summary))
    return 0


def add_parsers(add: Callable[..., argparse.ArgumentParser]) -> None:
    """Add ``predict`` and ``plot``: ``add(name, **kwargs)`` returns a new subparser."""

    p = add(
        "predict",
        description="Query a fitted model: the GMR mean and covariance of a mixture's outputs given its inputs, "
        "or a stable model's velocity at positions (with --duration its trajectories from them). JSON (default) "
        "or CSV, in the model's units. A time outside the model's span is answered with a warning.",
    )
    p.add_argument(
        "--model",
        required=True,
        help="model .npz: 'lfd fit' (lfd.mixture/1), a stable model (lfd.stable/1) or a CLF-DM (lfd.clfdm/1)",
    )
    queries = p.add_mutually_exclusive_group(required=True)
    queries.add_argument(
        "--at",
        nargs="+",
        metavar="V",
        help="queries: numbers for one input (--at 0 0.5 1.2), comma-separated tuples for several (--at 10,20 30,40)",
    )
    queries.add_argument(
        "--inputs",
        metavar="FILE.csv",
        help="queries in a CSV file whose header names the input columns with units ('t [s]'); without --given "
        "every column of the file is an input",
    )
    p.add_argument(
        "--given",
        nargs="+",
        metavar="NAME",
        help="mixture: input columns or variables (default t, else x y)",
    )
    p.add_argument(
        "--outputs", nargs="+", metavar="NAME", help="mixture: output columns or variables (default every other)"
    )
    p.add_argument(
        "--duration",
        type=_positive_float,
        default=None,
        help="stable model: integrate trajectories this long [s] from the query positions",
    )
    p.add_argument(
        "--dt",
        type=_positive_float,
        default=None,
        help="with --duration: the step [s] (default duration/200, or less for a fast field)",
    )
    p.add_argument(
        "--format", choices=("json", "csv"), default=None, help="output format (default json; csv for an --out .csv)"
    )
    p.add_argument("--out", default=None, help="write to this file instead of stdout")
    # A query such as -3,0 is not an option: argparse takes an argument for a negative number (not an option)
    # only when it matches this pattern, by default a single number; here any word that starts like one.
    p._negative_number_matcher = re.compile(r"^-\.?\d")
    p.set_defaults(func=cmd_predict)

    p = add(
        "plot",
        description="Draw a fitted model in its data's units: a mixture's demonstrations, components and GMR tube; "
        "a stable model's streamlines, Lyapunov level sets and rollouts. Writes a PNG (or .svg, .pdf).",
    )
    p.add_argument(
        "--model",
        required=True,
        help="model .npz: 'lfd fit' (lfd.mixture/1), a stable model (lfd.stable/1) or a CLF-DM (lfd.clfdm/1)",
    )
    p.add_argument(
        "--demos", default=None, help="demonstrations to draw: any lfd demo file ('lfd import', 'lfd demos')"
    )
    p.add_argument("--out", required=True, help="figure file to write (.png, .svg or .pdf)")
    p.add_argument(
        "--n-std", type=_positive_float, default=2.0, help="ellipses and bands in standard deviations (default 2)"
    )
    p.add_argument(
        "--duration",
        type=_positive_float,
        default=None,
        help="stable model: rollout length [s] (default twice the longest demonstration)",
    )
    p.set_defaults(func=cmd_plot)
