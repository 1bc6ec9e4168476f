"""CSV files as demonstrations: one file per demonstration, or one file with a demo column.

The header names the channels with their units in brackets, ``t [s], x [m], y [m], theta [rad]``; a channel
without brackets is dimensionless (unit ``""``). The time column (``time``, default ``t``) must carry a time unit
(``s``, ``ms``, ``us`` or ``ns``; converted to seconds) and increase strictly within each demonstration. With
``demo_column`` the rows are grouped by that column's value (in order of first appearance) and the column itself
is not a channel. Lines starting with ``#`` are comments. Every problem is one line naming the file, the line and
the column.
"""

from __future__ import annotations

import csv
import os
import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from lfd.data.channels import Layout
from lfd.data.demos import Demonstration, RawDemos, describe
from lfd.io import LfdFileError

__all__ = ["CsvError", "TIME_UNITS", "parse_header", "read_csv"]

#: Time units the time column may have, as factors to seconds.
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_COLUMN = re.compile(r"^\s*(?P<name>[^\[\]]*?)\s*(?:\[(?P<unit>[^\[\]]*)\])?\s*$")


class CsvError(LfdFileError):
    """A CSV file that cannot be read as demonstrations."""


def parse_header(fields: list[str], source: str) -> tuple[list[str], list[str]]:
    """Channel names and units from header fields like ``x [m]``."""
    names, units = [], []
    for i, text in enumerate(fields):
        m = _COLUMN.match(text)
        if m is None or not m.group("name"):
            raise CsvError(f"{source}: header column {i + 1} {text!r} is not 'name' or 'name [unit]'")
        names.append(m.group("name"))
        units.append((m.group("unit") or "").strip())
    seen = set()
    for name in names:
        if name in seen:
            raise CsvError(f"{source}: header names column {name!r} twice")
        seen.add(name)
    return names, units


def _rows(path: Path) -> tuple[list[str], list[tuple[int, list[str]]]]:
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            lines = [(i + 1, row) for i, row in enumerate(csv.reader(fh))]
    except FileNotFoundError:
        raise CsvError(f"{path}: no such file") from None
    except UnicodeDecodeError as exc:
        raise CsvError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except csv.Error as exc:
        raise CsvError(f"{path}: not valid CSV ({exc})") from None
    lines = [
        (n, row) for n, row in lines if row and any(c.strip() for c in row) and not row[0].lstrip().startswith("#")
    ]
    if not lines:
        raise CsvError(f"{path}: empty file (no header)")
    return lines[0][1], lines[1:]


def _numbers(path: Path, rows: list[tuple[int, list[str]]], columns: list[int], names: list[str]) -> np.ndarray:
    cells = np.array([[row[j] for j in columns] for _, row in rows], dtype=str).reshape(len(rows), len(columns))
    try:
        return np.char.strip(cells).astype(float)
    except ValueError:
        for (line, row), r in zip(rows, cells):
            for j, text in zip(columns, r):
                try:
                    float(text)
                except ValueError:
                    what = "is empty" if not text.strip() else f"is {text.strip()!r}, not a number"
                    raise CsvError(f"{path}: line {line}, column {names[j]!r} {what}") from None
        raise


def read_csv(
    paths: Iterable[str | os.PathLike],
    *,
    time: str = "t",
    demo_column: str | None = None,
    frame: str = "",
    min_samples: int = 2,
) -> RawDemos:
    """Read CSV files as :class:`RawDemos`.

    Parameters
    ----------
    paths : paths
        One demonstration per file, or (with ``demo_column``) several per file.
    time : str
        Name of the time column (header ``t [s]`` for the default).
    demo_column : str, optional
        Column whose value says which demonstration a row belongs to.
    frame : str
        Frame of the spatial channels, stored with every demo.

    Raises
    ------
    CsvError
        One line naming the file, line and column: no such file, empty file, no rows, a header column named
        twice or malformed, no time column (the message lists the columns), a time column without a time unit,
        a row with the wrong number of fields, an empty or non-numeric cell, time not increasing, too few rows,
        files whose channels or units differ.
    """
    paths = [Path(p) for p in paths]
    if not paths:
        raise CsvError("no CSV files given")
    demos = []
    first_layout, first_path = None, None
    for path in paths:
        header, rows = _rows(path)
        names, units = parse_header(header, str(path))
        if time not in names:
            raise CsvError(
                f"{path}: no time column {time!r} (columns: {', '.join(names)}); name it or pass the time column's name"
            )
        ti = names.index(time)
        if units[ti] not in TIME_UNITS:
            raise CsvError(
                f"{path}: time column {time!r} has unit {units[ti]!r}; write it as '{time} [s]' (or ms, us, ns)"
            )
        di = None
        if demo_column is not None:
            if demo_column not in names:
                raise CsvError(f"{path}: no demo column {demo_column!r} (columns: {', '.join(names)})")
            di = names.index(demo_column)
        if not rows:
            raise CsvError(f"{path}: header but no rows")
        for line, row in rows:
            if len(row) != len(names):
                raise CsvError(f"{path}: line {line} has {len(row)} fields, the header has {len(names)}")
        channel_cols = [j for j in range(len(names)) if j not in (ti, di)]
        layout = ([names[j] for j in channel_cols], [units[j] for j in channel_cols])
        if first_layout is None:
            first_layout, first_path = layout, path
        elif layout != first_layout:
            raise CsvError(
                f"{path}: channels {describe(Layout(*layout))} differ from {first_path}'s "
                f"{describe(Layout(*first_layout))}"
            )
        if di is None:
            groups = [(path.stem, rows)]
        else:
            keys: dict[str, list] = {}
            for line, row in rows:
                keys.setdefault(row[di].strip(), []).append((line, row))
            groups = list(keys.items())
        for key, group in groups:
            label = f"{path}" + (f", demo {key!r}" if di is not None else "")
            t = _numbers(path, group, [ti], names)[:, 0] * TIME_UNITS[units[ti]]
            values = _numbers(path, group, channel_cols, names)
            if len(t) < min_samples:
                raise CsvError(f"{label}: {len(t)} rows, at least {min_samples} needed")
            bad = np.flatnonzero(np.diff(t) <= 0)
            if len(bad):
                raise CsvError(
                    f"{label}: line {group[bad[0] + 1][0]}: time {float(t[bad[0] + 1])!r} s does not "
                    f"increase (previous {float(t[bad[0]])!r} s)"
                )
            nonfinite = np.argwhere(~np.isfinite(values))
            if len(nonfinite):
                r, c = nonfinite[0]
                raise CsvError(f"{label}: line {group[r][0]}, column {layout[0][c]!r} is {values[r, c]}")
            demos.append(
                Demonstration(
                    t, values, layout[0], layout[1], frame=frame, meta={"source": "csv", "file": str(path), "demo": key}
                )
            )
    return RawDemos(demos, {"source": "csv", "files": [str(p) for p in paths]})
