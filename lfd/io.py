"""Files on disk: demonstrations, models and traces as ``.npz`` with a schema version.

Every file is written to a temporary path in the destination folder and renamed into place, so a reader never
sees a half-written file. Every file is read with ``allow_pickle=False`` and checked against its schema before
anything is returned.
"""
from __future__ import annotations

import io
import json
import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "LfdFileError",
    "SAMPLE_FIELDS",
    "COMMAND_FIELDS",
    "Demo",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_npz",
    "read_npz",
    "save_demos",
    "load_demos",
    "results_path",
]

DEMOS_SCHEMA = "lfd.demos/1"

#: Columns of :attr:`Demo.samples`, one row per sensor sample. SI units, ROS frames: t [s], x, y [m],
#: theta [rad, counter-clockwise from +x], v [m/s], omega [rad/s], obstacle_distance [m] (shortest depth range),
#: obstacle_bearing [rad, in the robot frame], goal_dx, goal_dy [m] (goal minus position).
SAMPLE_FIELDS = ("t", "x", "y", "theta", "v", "omega", "obstacle_distance", "obstacle_bearing",
                 "goal_dx", "goal_dy")
#: Columns of :attr:`Demo.commands`, one row per command: t [s], v [m/s], omega [rad/s].
COMMAND_FIELDS = ("t", "v", "omega")


class LfdFileError(ValueError):
    """A file that is missing, corrupt, of the wrong schema, or holds invalid values."""


@dataclass
class Demo:
    """One recorded demonstration.

    Attributes
    ----------
    samples : ndarray, shape (n_samples, 10)
        Sensor-rate samples, columns :data:`SAMPLE_FIELDS`.
    commands : ndarray, shape (n_commands, 3)
        Command-rate commands, columns :data:`COMMAND_FIELDS`.
    start : ndarray, shape (3,)
        Start pose (x [m], y [m], theta [rad]).
    seed : int
        Seed of the random stream this demo was drawn from.
    map_name : str
        Name of the map it was recorded on.
    """

    samples: np.ndarray
    commands: np.ndarray
    start: np.ndarray
    seed: int
    map_name: str
    info: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        """Column ``name`` of the samples (or ``command_<name>`` of the commands)."""
        if name in SAMPLE_FIELDS:
            return self.samples[:, SAMPLE_FIELDS.index(name)]
        if name.startswith("command_") and name[len("command_"):] in COMMAND_FIELDS:
            return self.commands[:, COMMAND_FIELDS.index(name[len("command_"):])]
        raise KeyError(f"unknown demo field {name!r}; known: {', '.join(SAMPLE_FIELDS)} "
                       f"and command_{{{', '.join(COMMAND_FIELDS)}}}")

    @property
    def duration(self) -> float:
        """Time from the first to the last sample [s]."""
        return float(self.samples[-1, 0] - self.samples[0, 0])


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _umask_mode() -> int:
    # mkstemp creates files 0600; results are meant to be read like any file the user writes (0666 & ~umask).
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_npz(path: str | os.PathLike, schema: str, arrays: dict[str, np.ndarray],
                     meta: dict | None = None) -> Path:
    """Write ``arrays`` to a compressed ``.npz`` at ``path`` atomically.

    The schema string and a JSON ``meta`` dict are stored as the arrays ``__schema__`` and ``__meta__``.
    Object arrays are refused, so nothing written here ever needs pickle to read.
    """
    path = Path(path)
    payload = {}
    for key, value in arrays.items():
        arr = np.asarray(value)
        if arr.dtype == object:
            raise TypeError(f"array {key!r} has dtype object; only plain numeric or string arrays are stored")
        payload[key] = arr
    payload["__schema__"] = np.array(schema)
    payload["__meta__"] = np.array(json.dumps(meta or {}, sort_keys=True))
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **payload)
    return atomic_write_bytes(path, buffer.getvalue())


def read_npz(path: str | os.PathLike, schema: str) -> tuple[dict[str, np.ndarray], dict]:
    """Read an ``.npz`` written by :func:`atomic_write_npz` and check its schema.

    Returns
    -------
    arrays : dict of str to ndarray
        Every stored array but the schema and meta entries.
    meta : dict
        The JSON metadata.

    Raises
    ------
    LfdFileError
        Missing file, not an npz archive, pickled content, no or a different schema.
    """
    path = Path(path)
    if not path.is_file():
        raise LfdFileError(f"{path}: no such file")
    if not zipfile.is_zipfile(path):
        # np.load would take any other file for a raw pickle; an .npz is always a zip archive.
        raise LfdFileError(f"{path}: not a readable .npz file (not a zip archive)")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise LfdFileError(f"{path}: holds pickled objects, which are never loaded") from None
        raise LfdFileError(f"{path}: not a readable .npz file ({exc})") from None
    except (OSError, zipfile.BadZipFile, EOFError) as exc:
        raise LfdFileError(f"{path}: not a readable .npz file ({exc})") from None
    if "__schema__" not in arrays:
        raise LfdFileError(f"{path}: no schema field; expected schema {schema!r}")
    found = str(arrays.pop("__schema__"))
    if found != schema:
        raise LfdFileError(f"{path}: schema is {found!r}, expected {schema!r}")
    try:
        meta = json.loads(str(arrays.pop("__meta__", np.array("{}"))))
    except json.JSONDecodeError as exc:
        raise LfdFileError(f"{path}: field __meta__ is not valid JSON ({exc})") from None
    return arrays, meta


def save_demos(path: str | os.PathLike, demos: list[Demo], meta: dict | None = None) -> Path:
    """Save demonstrations to one ``.npz`` file (schema ``lfd.demos/1``)."""
    if not demos:
        raise ValueError("no demonstrations to save")
    arrays: dict[str, np.ndarray] = {}
    for i, demo in enumerate(demos):
        _check_demo(demo, f"demo {i}")
        arrays[f"samples_{i}"] = np.asarray(demo.samples, dtype=float)
        arrays[f"commands_{i}"] = np.asarray(demo.commands, dtype=float)
    arrays["starts"] = np.array([d.start for d in demos], dtype=float)
    arrays["seeds"] = np.array([d.seed for d in demos], dtype=np.int64)
    arrays["map_names"] = np.array([d.map_name for d in demos])
    meta = dict(meta or {})
    meta["demo_info"] = [d.info for d in demos]
    return atomic_write_npz(path, DEMOS_SCHEMA, arrays, meta)


def load_demos(path: str | os.PathLike) -> tuple[list[Demo], dict]:
    """Load demonstrations saved by :func:`save_demos`; every array is checked for shape and finiteness."""
    arrays, meta = read_npz(path, DEMOS_SCHEMA)
    for key in ("starts", "seeds", "map_names"):
        if key not in arrays:
            raise LfdFileError(f"{path}: missing field {key!r}")
    n = len(arrays["starts"])
    if n == 0:
        raise LfdFileError(f"{path}: holds no demonstrations")
    if arrays["starts"].shape != (n, 3) or arrays["seeds"].shape != (n,) or arrays["map_names"].shape != (n,):
        raise LfdFileError(f"{path}: fields starts/seeds/map_names disagree on the number of demos")
    infos = meta.get("demo_info", [{}] * n)
    demos = []
    for i in range(n):
        for key in (f"samples_{i}", f"commands_{i}"):
            if key not in arrays:
                raise LfdFileError(f"{path}: missing field {key!r}")
        demo = Demo(samples=arrays[f"samples_{i}"], commands=arrays[f"commands_{i}"],
                    start=arrays["starts"][i], seed=int(arrays["seeds"][i]),
                    map_name=str(arrays["map_names"][i]), info=infos[i] if i < len(infos) else {})
        try:
            _check_demo(demo, f"demo {i}")
        except ValueError as exc:
            raise LfdFileError(f"{path}: {exc}") from None
        demos.append(demo)
    return demos, meta


def _check_demo(demo: Demo, label: str) -> None:
    samples = np.asarray(demo.samples)
    commands = np.asarray(demo.commands)
    if samples.ndim != 2 or samples.shape[1] != len(SAMPLE_FIELDS):
        raise ValueError(f"{label}: samples must have shape (n, {len(SAMPLE_FIELDS)}), got {samples.shape}")
    if samples.shape[0] < 2:
        raise ValueError(f"{label}: empty demonstration ({samples.shape[0]} samples)")
    if commands.ndim != 2 or commands.shape[1] != len(COMMAND_FIELDS) or commands.shape[0] < 1:
        raise ValueError(f"{label}: commands must have shape (m>=1, {len(COMMAND_FIELDS)}), got {commands.shape}")
    for name, arr in (("samples", samples), ("commands", commands)):
        if not np.issubdtype(arr.dtype, np.number):
            raise ValueError(f"{label}: {name} are not numeric (dtype {arr.dtype})")
        bad = ~np.isfinite(arr)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            fields = SAMPLE_FIELDS if name == "samples" else COMMAND_FIELDS
            raise ValueError(f"{label}: {name} field {fields[col]!r} is not finite at row {row}")
    if np.any(np.diff(samples[:, 0]) <= 0):
        raise ValueError(f"{label}: sample times are not strictly increasing")


RESULTS_ROOT = Path(__file__).resolve().parent.parent / "results"


def results_path(*parts: str, root: str | os.PathLike | None = None) -> Path:
    """A path under the results folder built from parameter values, refused if it would leave that folder.

    ``root`` defaults to the repository's ``results/`` (or ``$LFD_RESULTS`` when set).
    """
    base = Path(root or os.environ.get("LFD_RESULTS", RESULTS_ROOT)).resolve()
    for part in parts:
        part = str(part)
        if not part or part in (".", "..") or Path(part).is_absolute():
            raise ValueError(f"path part {part!r} is not a plain name inside {base}")
    candidate = base.joinpath(*map(str, parts)).resolve()
    if candidate != base and base not in candidate.parents:
        raise ValueError(f"path {'/'.join(map(str, parts))!r} leaves the results folder {base}")
    return candidate
