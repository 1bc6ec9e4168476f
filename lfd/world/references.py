"""The demonstrator's planned path from a start: the yardstick of a rollout's path ratio.

A rollout's ``relative_path_length`` divides its path by the length of the path the demonstrator
(:func:`lfd.world.demonstrator.plan_path`) plans from the same start. That length depends on the map and the start only,
and a plan costs 5-30 ms, so it is computed once per start: in memory for the life of the process, and, given a
``store`` folder, on disk for every process that uses the folder (the runs of a sweep evaluate every K and seed
on the same starts: each start is planned once per sweep, not once per run).

A store file holds the lengths of one map under one version of the planner: its name carries a digest of the
map's every field, the source of the modules the plan runs (:data:`PLANNER_MODULES`) and the numpy and scipy
versions, so a changed map, planner or library never reads another's numbers. Files are written atomically
(temporary file and rename); two processes that add starts at once can lose one's additions, never corrupt a
file, and a lost length is planned again. An unreadable store file is planned over and replaced.
"""

from __future__ import annotations

import hashlib
import importlib
import warnings
from pathlib import Path

import numpy as np
import scipy

from lfd import metrics
from lfd.io import LfdFileError, atomic_write_npz, read_npz
from lfd.world.demonstrator import Costmap, plan_path
from lfd.world.maps import Map

__all__ = ["reference_lengths", "store_file", "PLANNER_MODULES", "SCHEMA"]

SCHEMA = "lfd.references/1"
#: The modules whose code decides a planned length: the planner, the map geometry it plans on, the length.
PLANNER_MODULES = ("lfd.world.demonstrator", "lfd.world.maps", "lfd.metrics")

# in-process: (map digest, x, y) -> length; bounded, cleared when full
_LENGTHS: dict[tuple[str, float, float], float] = {}
_COSTMAPS: dict[str, object] = {}
_MAX_LENGTHS = 20_000
_DIGESTS: dict[str, str] = {}


def _digest(map: Map) -> str:
    """Digest of what a planned length depends on: the map, the planner's code, numpy's and scipy's versions."""
    key = repr(map)
    if key not in _DIGESTS:
        h = hashlib.sha256(key.encode())
        for name in PLANNER_MODULES:
            h.update(Path(importlib.import_module(name).__file__).read_bytes())
        h.update(f"numpy {np.__version__} scipy {scipy.__version__}".encode())
        _DIGESTS[key] = h.hexdigest()[:16]
    return _DIGESTS[key]


def store_file(store: str | Path, map: Map) -> Path:
    """The file of ``store`` (a folder) that holds ``map``'s lengths under this planner."""
    return Path(store) / f"{map.name}-{_digest(map)}.npz"


def _plan_length(map: Map, xy: np.ndarray, costmap) -> float:
    try:
        return float(metrics.path_length(plan_path(map, xy, costmap=costmap)))
    except ValueError:  # no path from there (DemonstrationError): no yardstick
        return float("nan")


def _read(path: Path) -> dict[tuple[float, float], float]:
    if not path.is_file():
        return {}
    try:
        arrays, _ = read_npz(path, SCHEMA)
        xy, length = arrays["xy"], arrays["length"]
        if xy.ndim != 2 or xy.shape[1] != 2 or length.shape != (len(xy),):
            raise LfdFileError(f"{path}: xy {xy.shape} and length {length.shape} do not match")
    except (LfdFileError, KeyError) as exc:
        warnings.warn(f"reference store {path} is unreadable ({exc}); planning again and replacing it", stacklevel=3)
        return {}
    return {(float(x), float(y)): float(v) for (x, y), v in zip(xy.tolist(), length.tolist())}


def _write(path: Path, map: Map, lengths: dict[tuple[float, float], float]) -> None:
    merged = {**_read(path), **lengths}  # another process may have added starts meanwhile
    xy = np.array(list(merged), dtype=float).reshape(-1, 2)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_npz(
        path,
        SCHEMA,
        {"xy": xy, "length": np.array(list(merged.values()), dtype=float)},
        {"map": map.name, "digest": _digest(map), "planner_modules": list(PLANNER_MODULES)},
    )


def reference_lengths(map: Map, starts_xy, *, store: str | Path | None = None, costmap=None) -> np.ndarray:
    """Length [m] of the demonstrator's planned path from each start (nan where it plans none).

    Parameters
    ----------
    map : lfd.world.maps.Map
    starts_xy : array-like (n, 2)
        Start positions [m].
    store : path, optional
        Folder that keeps the lengths across processes (created when first written); None: memory only.
    costmap : lfd.world.demonstrator.Costmap, optional
        The map's costmap, reused (built once per map and process otherwise).

    Returns
    -------
    ndarray (n,)
    """
    xy = np.asarray(starts_xy, dtype=float).reshape(-1, 2)
    digest = _digest(map)
    keys = [(float(x), float(y)) for x, y in xy.tolist()]
    found = {k: _LENGTHS[(digest, *k)] for k in keys if (digest, *k) in _LENGTHS}
    path = store_file(store, map) if store is not None else None
    if len(found) < len(keys) and path is not None:
        stored = _read(path)
        found.update({k: stored[k] for k in keys if k not in found and k in stored})
    missing = [k for k in dict.fromkeys(keys) if k not in found]
    if missing:
        if costmap is None:
            costmap = _costmap(map, digest)
        planned = {k: _plan_length(map, np.array(k), costmap) for k in missing}
        found.update(planned)
        if path is not None:
            _write(path, map, planned)
    for k, v in found.items():
        _remember(digest, k, v)
    return np.array([found[k] for k in keys])


def _remember(digest: str, key: tuple[float, float], length: float) -> None:
    if len(_LENGTHS) >= _MAX_LENGTHS:
        _LENGTHS.clear()
    _LENGTHS[(digest, *key)] = length


def _costmap(map: Map, digest: str):
    if digest not in _COSTMAPS:
        if len(_COSTMAPS) >= 8:
            _COSTMAPS.clear()
        _COSTMAPS[digest] = Costmap(map)
    return _COSTMAPS[digest]
