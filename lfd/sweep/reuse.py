"""The per-stage cache: one notebook of a job (a *stage*) is copied from an earlier execution instead of executed
when that execution had the same stage key.

A stage's key hashes two things:

- its *static* inputs, computed from the sweep file (:mod:`lfd.sweep.spec`): the notebook's code cells, the
  package code its own imports can run (its import closure, :mod:`lfd.sweep.cache`), the parameters it declares,
  the map file, the pinned dependency versions and the kernel setting;
- the *content* of the data files in the folder when it starts: what the shared stage and the stages before it
  wrote (:func:`input_digest`). An ``.npz`` counts by its arrays (not its zip timestamps), ``metrics.json`` by
  its JSON value; executed notebooks, recordings, figures and logs are not inputs (no notebook reads another's
  figures), so an edit that changes only a stage's figures changes no later stage's key.

So editing a module re-runs the stages whose notebooks import it, and after them only the stages whose input
data came out different. Each execution records in its ``run.json`` (``stages``) every stage's key, the files it
wrote (new or changed), the files it removed and the sections of ``metrics.json`` it set: what a later job needs to
copy that stage into a folder of its own.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import zipfile
from pathlib import Path

from lfd.io import atomic_write_text
from lfd.sweep.layout import METRICS_FILE, PARAMETERS_FILE, RUNNING_FILE, STATUS_FILE, try_status
from lfd.viz import recording as record

__all__ = [
    "NOT_INPUT_SUFFIXES",
    "input_digest",
    "stage_key",
    "snapshot",
    "changes",
    "metrics_sections",
    "stage_sources",
    "find_stage",
    "copy_stage",
]

#: Files that are no stage's input: executed notebooks, recordings, figures, logs.
NOT_INPUT_SUFFIXES = frozenset({".ipynb", ".rrd", ".png", ".jpg", ".jpeg", ".svg", ".pdf", ".gif", ".html", ".log"})
#: The job's own files, never a stage's output either.
_JOB_FILES = frozenset({STATUS_FILE, PARAMETERS_FILE, RUNNING_FILE, "kernel.log"})


def _files(folder: Path):
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder)
        if p.is_file() and str(rel) not in _JOB_FILES and not any(part.startswith(".") for part in rel.parts):
            yield str(rel), p


def _content_digest(path: Path) -> str:
    h = hashlib.sha256()
    if path.name == METRICS_FILE:
        try:
            h.update(json.dumps(json.loads(path.read_text()), sort_keys=True).encode())
            return h.hexdigest()
        except (OSError, ValueError):
            pass  # unreadable: its bytes
    elif path.suffix == ".npz":
        try:
            with zipfile.ZipFile(path) as archive:
                for info in sorted(archive.infolist(), key=lambda i: i.filename):
                    h.update(info.filename.encode() + b"\0")
                    with archive.open(info) as member:
                        for block in iter(lambda: member.read(1 << 20), b""):
                            h.update(block)
            return h.hexdigest()
        except (OSError, zipfile.BadZipFile, ValueError):
            h = hashlib.sha256()  # not a readable archive: its bytes
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def input_digest(folder: str | os.PathLike) -> str:
    """Hash of the data files in ``folder`` (every file but :data:`NOT_INPUT_SUFFIXES`, hidden files and the job's
    own), by relative path and content."""
    folder = Path(folder)
    h = hashlib.sha256()
    for rel, path in _files(folder):
        if path.suffix.lower() in NOT_INPUT_SUFFIXES:
            continue
        h.update(rel.encode() + b"\0" + _content_digest(path).encode() + b"\0")
    return h.hexdigest()


def stage_key(static: str, digest: str) -> str:
    """The key of a stage: its static key (from the sweep file) and the digest of its input data."""
    return hashlib.sha256(f"{static}\0{digest}".encode()).hexdigest()[:16]


def snapshot(folder: str | os.PathLike) -> dict[str, tuple[int, int, int]]:
    """``relative path -> (size, mtime_ns, inode)`` of every file a stage could have written."""
    out = {}
    for rel, path in _files(Path(folder)):
        st = path.stat()
        out[rel] = (st.st_size, st.st_mtime_ns, st.st_ino)
    return out


def changes(before: dict, after: dict) -> tuple[dict[str, int], list[str]]:
    """The files written between two snapshots (new or changed, with their sizes; ``metrics.json`` apart) and the
    files removed."""
    written = {rel: v[0] for rel, v in after.items() if before.get(rel) != v and rel != METRICS_FILE}
    return written, sorted(set(before) - set(after))


def _read_metrics(folder: Path) -> dict:
    try:
        value = json.loads((folder / METRICS_FILE).read_text())
    except (OSError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


def metrics_sections(before: dict, folder: Path) -> list[str]:
    """The sections of ``metrics.json`` in ``folder`` that are new or changed since ``before`` (its value then)."""
    after = _read_metrics(folder)
    return sorted(k for k, v in after.items() if k not in before or before[k] != v)


def stage_sources(folders) -> list[tuple[Path, dict]]:
    """The folders among ``folders`` whose ``run.json`` records stages: ``(folder, status)`` pairs."""
    out = []
    for folder in folders:
        folder = Path(folder)
        st = try_status(folder)
        if st and isinstance(st.get("stages"), list):
            out.append((folder, st))
    return out


def _size(path: Path) -> int | None:
    try:
        return path.stat().st_size if path.is_file() else None
    except OSError:
        return None


def find_stage(sources: list[tuple[Path, dict]], notebook: str, key: str) -> tuple[Path, dict, dict] | None:
    """An earlier execution of ``notebook`` with stage key ``key`` whose outputs are all still there as it wrote
    them (every file, of the size it had, an executed notebook in any size; every section of ``metrics.json``):
    ``(folder, its status, the stage's record)``, or None."""
    for folder, status in sources:
        for stage in status["stages"]:
            if not isinstance(stage, dict) or stage.get("notebook") != notebook or stage.get("key") != key:
                continue
            files, sections = stage.get("files"), stage.get("metrics") or []
            # An executed notebook is only checked to exist: opening it in JupyterLab rewrites it.
            if not isinstance(files, dict) or any(
                _size(folder / rel) != size and not (rel.endswith(".ipynb") and (folder / rel).is_file())
                for rel, size in files.items()
            ):
                continue
            if sections and not set(sections) <= set(_read_metrics(folder)):
                continue
            return folder, status, stage
    return None


def copy_stage(src: Path, src_status: dict, stage: dict, dst: Path, label: str) -> None:
    """Put the outputs of ``stage`` (executed in ``src``) into ``dst``: its files (recordings re-stamped with the
    run ``label`` when they were made under another one; ``.npz`` data hard-linked, as a shared stage's are), its
    removals and its sections of ``metrics.json``."""
    same_run = src_status.get("label") == label
    for rel in stage["files"]:
        source, target = src / rel, dst / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        if target.exists():
            target.unlink()
        if source.suffix == ".rrd" and not same_run:
            record.restamp(source, target, label)
            continue
        if source.suffix == ".npz":
            try:
                os.link(source, target)  # data files are written anew, never modified in place: a link is a copy
                continue
            except OSError:
                pass
        shutil.copy2(source, target)
    for rel in stage.get("removed") or []:
        (dst / rel).unlink(missing_ok=True)
    sections = stage.get("metrics") or []
    if sections:
        source_metrics = _read_metrics(src)
        metrics = _read_metrics(dst)
        metrics.update({k: source_metrics[k] for k in sections if k in source_metrics})
        atomic_write_text(dst / METRICS_FILE, json.dumps(metrics, indent=2, sort_keys=True) + "\n")
