"""Files on disk: demonstrations, models and traces as ``.npz`` with a schema version; YAML parameter files.

Every file is written to a temporary path in the destination folder and renamed into place, so a reader never
sees a half-written file; inside :func:`all_or_nothing` the renames wait for the end of the block, so that the
files of one command land together or not at all, and the folders it created go again when it fails. Every file
is read with ``allow_pickle=False`` and checked against its schema before anything is returned. YAML files (maps,
sweeps) are read by :func:`load_yaml` only: safe, and a key given twice is an error instead of the last one
silently winning.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import io
import json
import os
import shutil
import tempfile
import zipfile
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import yaml

__all__ = [
    "LfdFileError",
    "MAX_ABS_VALUE",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_npz",
    "all_or_nothing",
    "make_folders",
    "read_npz",
    "load_yaml",
    "results_root",
    "results_path",
    "prepare_output",
    "describe_os_error",
]

#: Largest magnitude a demo value may have (SI units: a position of 1000 km or a speed of 1000 km/s is a corrupt
#: file, and squaring it in a covariance would overflow long before anything useful came out).
MAX_ABS_VALUE = 1e6
#: Largest uncompressed size of an ``.npz`` that is read [bytes]: a few kilobytes of zeros compress to gigabytes,
#: and loading them would exhaust memory before any check ran.
MAX_NPZ_BYTES = 1 << 30
#: Largest YAML parameter file that is read [bytes].
MAX_YAML_BYTES = 1 << 20


class LfdFileError(ValueError):
    """A file that is missing, corrupt, of the wrong schema, or holds invalid values."""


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


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


class _Outputs:
    """The files and folders of one :func:`all_or_nothing` block: temporary files waiting for their rename, in the
    order they were written, and the folders the block created (the first missing ancestor of each)."""

    def __init__(self) -> None:
        self.staged: dict[Path, Path] = {}
        self.created: list[Path] = []

    def stage(self, path: Path, tmp: Path) -> None:
        key = path.absolute()
        earlier = self.staged.pop(key, None)
        if earlier is not None:  # written twice in the block: the last content wins, as it would on disk
            earlier.unlink(missing_ok=True)
        self.staged[key] = tmp

    def commit(self) -> None:
        # A rename takes no space: once every file is written (the part that fails on a full disk), the renames
        # go through.
        folders = set()
        try:
            while self.staged:
                path, tmp = next(iter(self.staged.items()))
                os.replace(tmp, path)
                del self.staged[path]
                folders.add(path.parent)
        finally:
            self.discard_staged()
        for folder in folders:
            _fsync_dir(folder)

    def discard_staged(self) -> None:
        for tmp in self.staged.values():
            try:
                tmp.unlink(missing_ok=True)
            except OSError:
                pass
        self.staged.clear()

    def rollback(self) -> None:
        self.discard_staged()
        for folder in reversed(self.created):
            shutil.rmtree(folder, ignore_errors=True)
        self.created.clear()


_OUTPUTS: contextvars.ContextVar[_Outputs | None] = contextvars.ContextVar("lfd_outputs", default=None)


@contextlib.contextmanager
def all_or_nothing() -> Iterator[None]:
    """The files written inside the block (through the atomic writers of this module) land together or not at all.

    Each file is written in full to a temporary file beside its destination when the code asks (so a full disk
    fails there, naming the file); the temporary files are renamed into place, in the order they were written, when
    the block ends without an error. When it raises (or is interrupted), they are removed, and so is every folder the
    block created (:func:`make_folders`, :func:`prepare_output`, the writers' own), with whatever else was put in
    it: a failed command leaves the disk as it found it. A block inside another one is part of the outer one.

    Code inside the block must not read back a file it wrote there: the file is not in place until the end.
    """
    if _OUTPUTS.get() is not None:
        yield
        return
    outputs = _Outputs()
    token = _OUTPUTS.set(outputs)
    try:
        yield
    except BaseException:
        _OUTPUTS.reset(token)
        outputs.rollback()
        raise
    _OUTPUTS.reset(token)
    try:
        outputs.commit()
    except BaseException:
        outputs.rollback()
        raise


def make_folders(path: str | os.PathLike) -> Path:
    """``mkdir -p path``; inside :func:`all_or_nothing`, the first folder it creates is removed again if the block
    fails."""
    path = Path(path)
    if path.is_dir():
        return path
    first = path
    while not first.parent.exists() and first.parent != first:
        first = first.parent
    path.mkdir(parents=True, exist_ok=True)
    outputs = _OUTPUTS.get()
    if outputs is not None and not any(first == c or c in first.parents for c in outputs.created):
        outputs.created.append(first.absolute())
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    Inside :func:`all_or_nothing` the temporary file is written and synced now, and renamed into place when the
    block ends without an error (removed when it does not).

    Raises
    ------
    OSError
        With ``filename`` set to ``path`` (not the temporary file) whatever failed: the folder cannot be made,
        the disk is full, the folder is read-only. Nothing is left behind: ``path`` keeps its old content.
    """
    path = Path(path)
    tmp = None
    outputs = _OUTPUTS.get()
    try:
        make_folders(path.parent)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            _write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(tmp, _umask_mode())
        if outputs is not None:
            outputs.stage(path, Path(tmp))
            return path
        os.replace(tmp, path)
    except BaseException as exc:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename != str(path.parent) and exc.errno is not None:
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise
    _fsync_dir(path.parent)
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_npz(
    path: str | os.PathLike, schema: str, arrays: dict[str, np.ndarray], meta: dict | None = None
) -> Path:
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
    # allow_pickle=False: an array named "allow_pickle" is then an error, not silently taken for the flag
    np.savez_compressed(buffer, allow_pickle=False, **payload)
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
    if path.is_dir():
        raise LfdFileError(f"{path}: is a folder, not an .npz file")
    if not path.is_file():
        raise LfdFileError(f"{path}: no such file")
    if not zipfile.is_zipfile(path):
        # np.load would take any other file for a raw pickle; an .npz is always a zip archive.
        raise LfdFileError(f"{path}: not a readable .npz file (not a zip archive)")
    try:
        with zipfile.ZipFile(path) as archive:
            size = sum(info.file_size for info in archive.infolist())
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
        raise LfdFileError(f"{path}: not a readable .npz file ({_first_line(exc)})") from None
    if size > MAX_NPZ_BYTES:
        raise LfdFileError(
            f"{path}: holds {size / 2**30:.1f} GiB uncompressed, more than the "
            f"{MAX_NPZ_BYTES / 2**30:.0f} GiB an lfd file may hold"
        )
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise LfdFileError(f"{path}: holds pickled objects, which are never loaded") from None
        raise LfdFileError(f"{path}: not a readable .npz file ({_first_line(exc)})") from None
    except (OSError, zipfile.BadZipFile, EOFError, zlib.error, NotImplementedError) as exc:
        # zlib.error and CRC mismatches: bytes changed inside the archive; NotImplementedError: an unknown
        # compression method.
        raise LfdFileError(
            f"{path}: not a readable .npz file, corrupt or truncated ({type(exc).__name__}: {_first_line(exc)})"
        ) from None
    if "__schema__" not in arrays:
        raise LfdFileError(f"{path}: no schema field; expected schema {schema!r}")
    raw_schema = arrays.pop("__schema__")
    found = _scalar_string(raw_schema)
    if found is None:
        raise LfdFileError(
            f"{path}: field __schema__ must hold one text, the schema's name, got {_describe_array(raw_schema)}; "
            f"expected schema {schema!r}"
        )
    if found != schema:
        raise LfdFileError(f"{path}: schema is {found!r}, expected {schema!r}")
    meta_array = arrays.pop("__meta__", np.array("{}"))
    raw_meta = _scalar_string(meta_array)
    if raw_meta is None:
        raise LfdFileError(f"{path}: field __meta__ must hold one JSON text, got {_describe_array(meta_array)}")
    try:
        meta = json.loads(raw_meta)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise LfdFileError(f"{path}: field __meta__ is not valid JSON ({_first_line(exc)})") from None
    if not isinstance(meta, dict):
        raise LfdFileError(f"{path}: field __meta__ must be a JSON object, got {type(meta).__name__}")
    return arrays, meta


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _describe_array(arr: np.ndarray) -> str:
    """``a float64 array of shape (2,)``, ``one int64 number``: what an array holds, for an error message."""
    kind = "text" if arr.dtype.kind in "US" else str(arr.dtype)
    if arr.shape == ():
        return f"one {kind} value" if kind != "text" else "one text"
    return f"a {kind} array of shape {arr.shape}"


def _scalar_string(arr: np.ndarray) -> str | None:
    """The text of a 0-d string array, or None for anything else (a number, a list of strings, ...)."""
    if arr.shape != () or arr.dtype.kind not in "US":
        return None
    return str(arr)


# ---------------------------------------------------------------------------------------------------------------
# YAML parameter files


class _DuplicateKeyError(yaml.constructor.ConstructorError):
    problem_mark: yaml.Mark  # always given: where the repeated key is


class _NoDuplicateKeys(yaml.constructor.SafeConstructor):
    """A constructor that refuses a mapping key given twice (PyYAML keeps the last one silently)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            first: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # "<<: *base" merges on purpose; its keys may be overridden
                key = self.construct_object(key_node, deep=True)
                try:
                    if key in first:
                        raise _DuplicateKeyError(
                            None,
                            None,
                            f"duplicate key {key!r} (first given at line {first[key] + 1})",
                            key_node.start_mark,
                        )
                    first[key] = key_node.start_mark.line
                except TypeError:  # an unhashable key: the base class says so
                    pass
        return super().construct_mapping(node, deep=deep)


class _StrictLoader(_NoDuplicateKeys, yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a mapping key given twice."""


# libyaml's parser, when PyYAML was built with it: the same documents, nine times faster (a map file 5 -> 0.55 ms;
# the tests and the sweeps read the maps hundreds of times). What it refuses is said by the pure-Python parser,
# whose messages name the line and the problem as users have always seen them.
_FastStrictLoader = (
    type("_FastStrictLoader", (_NoDuplicateKeys, yaml.CSafeLoader), {}) if hasattr(yaml, "CSafeLoader") else None
)


def load_yaml(path: str | os.PathLike):
    """Read a YAML parameter file (a map or a sweep) safely; a key given twice in a mapping is an error.

    Raises
    ------
    LfdFileError
        One line naming the file: missing, a folder, unreadable, larger than :data:`MAX_YAML_BYTES`, not UTF-8,
        not valid YAML (with the line), or a duplicate key (with both lines).
    """
    path = Path(path)
    if path.is_dir():
        raise LfdFileError(f"{path}: is a folder, not a YAML file")
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_YAML_BYTES + 1)
    except FileNotFoundError:
        raise LfdFileError(f"{path}: no such file") from None
    except OSError as exc:
        raise LfdFileError(describe_os_error(exc, path)) from None
    if len(raw) > MAX_YAML_BYTES:
        raise LfdFileError(f"{path}: larger than {MAX_YAML_BYTES // 1024} KiB, too large for a parameter file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise LfdFileError(f"{path}: not a UTF-8 text file (byte {exc.start})") from None
    if _FastStrictLoader is not None:
        try:
            return yaml.load(text, Loader=_FastStrictLoader)
        except (yaml.YAMLError, RecursionError):
            pass  # refused: read again below, for the message
    try:
        return yaml.load(text, Loader=_StrictLoader)
    except _DuplicateKeyError as exc:
        raise LfdFileError(f"{path}: line {exc.problem_mark.line + 1}: {exc.problem}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or _first_line(exc)
        raise LfdFileError(f"{path}: not valid YAML ({where}{problem})") from None
    except RecursionError:
        raise LfdFileError(f"{path}: not valid YAML (nested too deeply)") from None


# ---------------------------------------------------------------------------------------------------------------
# Where results go, and what an OSError means to the user

RESULTS_ROOT = Path(__file__).resolve().parent.parent / "results"


def results_root(root: str | os.PathLike | None = None) -> Path:
    """The results folder: ``root`` when given, else ``$LFD_RESULTS`` when set, else the repository's
    ``results/``.

    Raises
    ------
    ValueError
        ``LFD_RESULTS`` set to an empty (or blank) value: it would silently mean the current folder, so it is an
        error rather than treated as unset.
    """
    if root is not None and str(root) != "":
        return Path(root).resolve()
    env = os.environ.get("LFD_RESULTS")
    if env is None:
        return RESULTS_ROOT
    if not env.strip():
        raise ValueError(
            "environment variable LFD_RESULTS is set but empty: unset it (results go to the "
            "repository's results/) or set it to a folder"
        )
    return Path(env).resolve()


def results_path(*parts: str, root: str | os.PathLike | None = None) -> Path:
    """A path under the results folder built from parameter values, refused if it would leave that folder.

    ``root`` defaults to :func:`results_root` (the repository's ``results/``, or ``$LFD_RESULTS``).
    """
    base = results_root(root)
    for part in parts:
        part = str(part)
        if not part or part in (".", "..") or Path(part).is_absolute():
            raise ValueError(f"path part {part!r} is not a plain name inside {base}")
    candidate = base.joinpath(*map(str, parts)).resolve()
    if candidate != base and base not in candidate.parents:
        raise ValueError(f"path {'/'.join(map(str, parts))!r} leaves the results folder {base}")
    return candidate


def prepare_output(path: str | os.PathLike, *, folder: bool = False) -> Path:
    """Check before any work that ``path`` can be written: a folder (``folder=True``, created) or a file.

    So that a command fails at once, not after minutes of simulation, when its output cannot be written. The
    folders it creates are removed again if the :func:`all_or_nothing` block it runs in fails.

    Raises
    ------
    OSError
        With the offending path: a parent that is a file, a read-only or unwritable folder, a file where a folder
        is wanted or the other way round.
    """
    path = Path(path)
    target = path if folder else path.parent
    if folder and path.exists() and not path.is_dir():
        raise OSError(errno.ENOTDIR, "exists and is a file, not a folder", str(path))
    if not folder and path.is_dir():
        raise OSError(errno.EISDIR, "is a folder, not a file", str(path))
    make_folders(target)
    if len(path.name.encode()) > os.pathconf(target, "PC_NAME_MAX"):
        raise OSError(errno.ENAMETOOLONG, "File name too long", str(path))
    try:
        # A real write, not os.access: root passes every permission check, a read-only mount does not.
        with tempfile.TemporaryFile(dir=target):
            pass
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(target)) from exc
    return path


_OS_ADVICE = {
    errno.EACCES: "permission denied: choose a folder you can write to, or change its permissions",
    errno.EPERM: "operation not permitted: choose a folder you can write to, or change its permissions",
    errno.EROFS: "read-only file system: choose a writable folder (--out, --results or LFD_RESULTS)",
    errno.ENOSPC: "no space left on the device: free some space or write to another disk",
    errno.EDQUOT: "disk quota exceeded: free some space or write to another disk",
    errno.ENOTDIR: "a part of this path is a file, not a folder: remove or rename it, or choose another path",
    errno.EISDIR: "is a folder, where a file is expected: choose a file name",
    errno.EEXIST: "already exists and is in the way: remove or rename it, or choose another path",
    errno.ENOENT: "no such file or folder: check the path",
    errno.ENAMETOOLONG: "a name in this path is too long for the file system (at most 255 bytes a name)",
    errno.ELOOP: "too many symbolic links: check the path",
    errno.EMFILE: "too many open files: close other programs or raise the limit (ulimit -n)",
    errno.EIO: "input/output error: the disk may be failing",
}


def describe_os_error(exc: OSError, path: str | os.PathLike | None = None) -> str:
    """One line for an OSError: the path it concerns and what to do about it."""
    where = exc.filename if exc.filename is not None else path
    if exc.errno == errno.EEXIST and where is not None and os.path.isfile(where):
        # mkdir(parents=True) on a path through a file: the file is what is in the way
        return f"{where}: is a file, not a folder: remove or rename it, or choose another path"
    if exc.errno in _OS_ADVICE:
        what = _OS_ADVICE[exc.errno]
        if exc.errno in (errno.ENOTDIR, errno.EISDIR) and exc.strerror and "," in str(exc.strerror):
            what = f"{exc.strerror}: choose another path"
    else:
        what = exc.strerror or _first_line(exc)
    if exc.filename2 is not None:
        where = f"{where} -> {exc.filename2}"
    return f"{where}: {what}" if where is not None else what
