"""Notebook files read as the JSON they are, for the cells the sweep needs (parameters, code, imports).

The sweep's own process never imports ``nbformat``: its import pulls in jsonschema's format checkers, which
compile dozens of grammars (about 1 s of CPU on an idle machine, 10 s measured on the loaded 2-core one) for
nothing the sweep uses. Executing a notebook (papermill, in the workers) still goes through nbformat.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

__all__ = ["NotebookError", "Cell", "read_cells"]


class NotebookError(ValueError):
    """A notebook file that is missing or not a version-4 notebook (one line naming the file)."""


@dataclass(frozen=True)
class Cell:
    cell_type: str
    source: str
    tags: tuple[str, ...] = ()


def read_cells(path: str | os.PathLike) -> list[Cell]:
    """The cells of a version-4 ``.ipynb`` file, sources joined into one string each."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise NotebookError(f"{path}: no such notebook") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise NotebookError(f"{path}: not a readable notebook ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict) or data.get("nbformat") != 4 or not isinstance(data.get("cells"), list):
        version = data.get("nbformat") if isinstance(data, dict) else None
        raise NotebookError(
            f"{path}: not a version-4 notebook (nbformat {version!r}); open and save it in JupyterLab to upgrade it"
        )
    cells = []
    for i, cell in enumerate(data["cells"]):
        source = cell.get("source", "") if isinstance(cell, dict) else None
        if isinstance(source, list) and all(isinstance(s, str) for s in source):
            source = "".join(source)
        tags = (cell.get("metadata") or {}).get("tags", []) if isinstance(cell, dict) else None
        if not isinstance(source, str) or not isinstance(cell.get("cell_type"), str) or not isinstance(tags, list):
            raise NotebookError(f"{path}: cell {i} is not a notebook cell (cell_type, source, metadata.tags)")
        cells.append(Cell(cell["cell_type"], source, tuple(map(str, tags))))
    return cells
