"""Demonstrations as named channels with units: one type for raw sets, one for processed sets.

A :class:`Demonstration` is a time axis ``time`` [s] (n,) and a 2-D array ``values`` (n, c) whose columns are the
channels ``names`` with ``units``, recorded in the frame ``frame``, plus JSON metadata and optional extra
streams at their own rates (``streams["commands"]``: the velocity commands of a robot). Channels are read by
name: ``demo["x"]`` (n,), ``demo.channels(["x", "y"])`` (n, 2); the name ``"t"`` is reserved for the time axis.

A set of demonstrations shares one layout (the same names, units and streams). :class:`RawDemos` holds them as
recorded; :class:`ProcessedDemos` as preprocessing leaves them, on one common time axis. The two are told apart
by type and by the schema of their ``.npz`` files (``lfd.raw-demos/1``, ``lfd.processed-demos/1``), written
atomically and read without pickle. :func:`validate` is the one check both construction and loading go through.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from lfd.data.channels import Layout
from lfd.io import LfdFileError, atomic_write_npz, read_npz

__all__ = [
    "DemoError",
    "Channels",
    "Demonstration",
    "DemoSet",
    "RawDemos",
    "ProcessedDemos",
    "validate",
    "describe",
    "TIME",
]

#: The reserved name of the time axis in :meth:`Channels.channels` and ``demo["t"]``.
TIME = "t"
#: How far a processed demo's time axis may differ from demo 0's, relative to its duration: each demo is rescaled
#: onto ``0 .. T`` on its own (:func:`lfd.data.preprocess.preprocess_demos` of a list), which gives the same axis
#: up to rounding.
COMMON_TIME_TOLERANCE = 1e-9
_STREAM_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


class DemoError(ValueError):
    """Demonstrations that are malformed: shapes, names, units, non-finite values, time not increasing."""


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class Channels:
    """A time series of named channels.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Sample times [s], strictly increasing.
    values : ndarray, shape (n, c)
        One column per channel.
    names : tuple of str, length c
        Channel names (unique; ``"t"`` is reserved for ``time``).
    units : tuple of str, length c
        Unit of each channel (``"m"``, ``"rad"``, ``"mm/s"``, ``""`` for dimensionless).
    """

    time: np.ndarray
    values: np.ndarray
    names: tuple[str, ...]
    units: tuple[str, ...]

    def __post_init__(self):
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "units", tuple(self.units))
        for name in ("time", "values"):
            arr = np.asarray(getattr(self, name))
            if np.issubdtype(arr.dtype, np.number) and not np.issubdtype(arr.dtype, np.complexfloating):
                arr = np.array(arr, dtype=float)
            object.__setattr__(self, name, _readonly(arr) if arr.dtype == float else arr)

    @property
    def layout(self) -> Layout:
        return Layout(self.names, self.units)

    def __len__(self) -> int:
        return len(self.time)

    def index(self, name: str) -> int:
        """Column of channel ``name`` in :attr:`values`."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no channel {name!r}; channels: {', '.join((TIME, *self.names))}") from None

    def __getitem__(self, name: str) -> np.ndarray:
        """Channel ``name`` (n,); ``"t"`` is the time axis."""
        if name == TIME:
            return self.time
        return self.values[:, self.index(name)]

    def channels(self, names: Sequence[str]) -> np.ndarray:
        """The channels ``names`` as columns (n, len(names)); ``"t"`` gives the time axis."""
        if isinstance(names, str):
            raise TypeError(f"channels() takes a list of names, got the string {names!r}")
        cols = [self.time if n == TIME else self.values[:, self.index(n)] for n in names]
        return np.column_stack(cols) if cols else np.empty((len(self), 0))

    def unit(self, name: str) -> str:
        """Unit of channel ``name`` (``"s"`` for ``"t"``)."""
        return "s" if name == TIME else self.units[self.index(name)]

    @property
    def duration(self) -> float:
        """Time from the first to the last sample [s]."""
        return float(self.time[-1] - self.time[0])

    @property
    def rate(self) -> float:
        """Sampling rate [Hz]: one over the median time step."""
        return float(1.0 / np.median(np.diff(self.time)))


@dataclass(frozen=True, eq=False)
class Demonstration(Channels):
    """One demonstration: channels over time, the frame they are expressed in, metadata and extra streams.

    Attributes
    ----------
    frame : str
        Frame of the spatial channels (``"map"`` for a robot's world frame, ``"lasa"``, ...).
    meta : dict
        JSON-ready metadata (seed, source file, start pose, ...).
    streams : mapping of str to Channels
        Other series at their own rates, e.g. ``"commands"`` (v, omega) of a robot.
    """

    frame: str = ""
    meta: dict = field(default_factory=dict)
    streams: Mapping[str, Channels] = field(default_factory=dict)

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "meta", dict(self.meta))
        object.__setattr__(self, "streams", dict(self.streams))

    @property
    def map_name(self) -> str:
        """``meta["map_name"]``: the map the demo was recorded on (``""`` when none is known)."""
        return str(self.meta.get("map_name", ""))

    def replace(self, **changes) -> Demonstration:
        """A copy with some fields replaced (``time``, ``values``, ``names``, ``units``, ``meta``, ...)."""
        fields_: dict[str, Any] = dict(
            time=self.time,
            values=self.values,
            names=self.names,
            units=self.units,
            frame=self.frame,
            meta=self.meta,
            streams=self.streams,
        )
        fields_.update(changes)
        return Demonstration(**fields_)


# --------------------------------------------------------------------------------------------------- validation
def _check_series(series: Channels, label: str, min_samples: int) -> None:
    names, units = series.names, series.units
    for name in names:
        if not isinstance(name, str) or not name or name != name.strip():
            raise DemoError(f"{label}: channel name {name!r} must be a non-empty string without outer spaces")
    if TIME in names:
        raise DemoError(f"{label}: channel name {TIME!r} is reserved for the time axis")
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise DemoError(f"{label}: channel {dup!r} appears more than once")
    if len(units) != len(names) or not all(isinstance(u, str) for u in units):
        raise DemoError(f"{label}: {len(names)} channels need {len(names)} unit strings, got {list(units)}")
    time, values = series.time, series.values
    for what, arr in (("time", time), ("values", values)):
        if arr.dtype != float:
            raise DemoError(f"{label}: {what} must be real numbers, got dtype {arr.dtype}")
    if time.ndim != 1:
        raise DemoError(f"{label}: time must have shape (n,), got {time.shape}")
    if values.ndim != 2 or values.shape != (len(time), len(names)):
        raise DemoError(
            f"{label}: values must have shape ({len(time)}, {len(names)}) for {len(time)} times and "
            f"channels {list(names)}, got {values.shape}"
        )
    if len(time) < min_samples:
        raise DemoError(f"{label}: {len(time)} samples, at least {min_samples} needed")
    if not np.all(np.isfinite(time)):
        raise DemoError(f"{label}: time is not finite at sample {int(np.argmax(~np.isfinite(time)))}")
    bad = ~np.isfinite(values)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise DemoError(f"{label}: channel {names[col]!r} is {values[row, col]} at sample {row}")
    steps = np.diff(time)
    if np.any(steps <= 0):
        row = int(np.argmax(steps <= 0)) + 1
        raise DemoError(
            f"{label}: time is not strictly increasing at sample {row} "
            f"({float(time[row - 1])!r} then {float(time[row])!r} s)"
        )


def validate(demos: Sequence[Demonstration], *, common_time: bool = False, min_samples: int = 2) -> None:
    """Check a set of demonstrations; raise :class:`DemoError` naming the demo, the channel and the sample.

    Every demo: a 1-D strictly increasing finite time axis, values (n, c) finite, unique channel names other
    than ``"t"``, one unit per channel, a string frame, a dict of metadata; its streams likewise. The set: at
    least one demo, all with the same names, units and streams (one layout). ``common_time``: all demos share one
    time axis, to rounding (:data:`COMMON_TIME_TOLERANCE`; processed sets).
    """
    demos = list(demos)
    if not demos:
        raise DemoError("no demonstrations")
    first = demos[0]
    for i, demo in enumerate(demos):
        label = f"demo {i}"
        if not isinstance(demo, Demonstration):
            raise DemoError(f"{label}: expected a Demonstration, got {type(demo).__name__}")
        _check_series(demo, label, min_samples)
        if not isinstance(demo.frame, str):
            raise DemoError(f"{label}: frame must be a string, got {demo.frame!r}")
        if not isinstance(demo.meta, dict):
            raise DemoError(f"{label}: meta must be a dict, got {type(demo.meta).__name__}")
        for name, stream in demo.streams.items():
            if not isinstance(name, str) or not _STREAM_NAME.match(name):
                raise DemoError(f"{label}: stream name {name!r} must be a letter then letters, digits or _")
            if not isinstance(stream, Channels):
                raise DemoError(f"{label}: stream {name!r} must be Channels, got {type(stream).__name__}")
            _check_series(stream, f"{label} stream {name!r}", 1)
        if (demo.names, demo.units) != (first.names, first.units):
            raise DemoError(
                f"{label}: channels {describe(demo)} differ from demo 0's {describe(first)}; a set shares one layout"
            )
        if sorted(demo.streams) != sorted(first.streams) or any(
            (s.names, s.units) != (first.streams[k].names, first.streams[k].units) for k, s in demo.streams.items()
        ):
            raise DemoError(f"{label}: streams {sorted(demo.streams)} differ from demo 0's {sorted(first.streams)}")
        if common_time and (
            len(demo.time) != len(first.time)
            or np.max(np.abs(demo.time - first.time)) > COMMON_TIME_TOLERANCE * max(abs(first.time[-1]), 1.0)
        ):
            raise DemoError(
                f"{label}: processed demonstrations share one time axis; this one differs from "
                f"demo 0's ({len(demo.time)} vs {len(first.time)} samples)"
            )


def describe(series) -> str:
    """``[x [m], y [m]]``: the names and units of anything with ``names`` and ``units`` (a series, a layout)."""
    return "[" + ", ".join(f"{n} [{u}]" for n, u in zip(series.names, series.units)) + "]"


# ------------------------------------------------------------------------------------------------------- sets
class DemoSet(Sequence[Demonstration]):
    """A validated, immutable sequence of demonstrations sharing one layout; see :class:`RawDemos`."""

    SCHEMA: ClassVar[str] = ""
    COMMON_TIME: ClassVar[bool] = False

    def __init__(self, demos: Iterable[Demonstration], meta: dict | None = None):
        self._demos = tuple(demos)
        if meta is not None and not isinstance(meta, dict):
            raise DemoError(f"set meta must be a dict, got {type(meta).__name__}")
        self.meta = dict(meta or {})
        validate(self._demos, common_time=self.COMMON_TIME)

    def __len__(self) -> int:
        return len(self._demos)

    def __getitem__(self, index):
        """Demo ``index``; a slice gives a list (wrap it in the set type again to save it)."""
        if isinstance(index, slice):
            return list(self._demos[index])
        return self._demos[index]

    def __iter__(self) -> Iterator[Demonstration]:
        return iter(self._demos)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({len(self)} demos, channels {describe(self._demos[0])})"

    @property
    def names(self) -> tuple[str, ...]:
        return self._demos[0].names

    @property
    def units(self) -> tuple[str, ...]:
        return self._demos[0].units

    @property
    def layout(self) -> Layout:
        return self._demos[0].layout

    def unit(self, name: str) -> str:
        return self._demos[0].unit(name)

    def channels(self, names: Sequence[str]) -> list[np.ndarray]:
        """Per demo, the channels ``names`` as columns: a list of (n_i, len(names)) arrays."""
        return [d.channels(names) for d in self._demos]

    # ----------------------------------------------------------------------------------------------- files
    def save(self, path: str | os.PathLike) -> Path:
        """Write the set to ``path`` (``.npz``, schema :attr:`SCHEMA`), atomically."""
        arrays: dict[str, np.ndarray] = {
            "names": np.array(self.names, dtype=str),
            "units": np.array(self.units, dtype=str),
            "frames": np.array([d.frame for d in self], dtype=str),
        }
        stream_layouts = {
            k: {"names": list(s.names), "units": list(s.units)} for k, s in self._demos[0].streams.items()
        }
        for i, demo in enumerate(self):
            arrays[f"time_{i}"] = demo.time
            arrays[f"values_{i}"] = demo.values
            for k, s in demo.streams.items():
                arrays[f"stream_{k}_time_{i}"] = s.time
                arrays[f"stream_{k}_values_{i}"] = s.values
        meta = {"set": self.meta, "demos": [d.meta for d in self], "streams": stream_layouts}
        try:
            return atomic_write_npz(path, self.SCHEMA, arrays, meta)
        except TypeError as exc:  # json.dumps: metadata that is not JSON
            raise DemoError(f"{path}: metadata is not JSON-ready ({exc})") from None

    @classmethod
    def load(cls, path: str | os.PathLike):
        """Read a set written by :meth:`save`; schema, fields and every value are checked."""
        arrays, meta = read_npz(path, cls.SCHEMA)
        for key in ("names", "units", "frames"):
            if key not in arrays:
                raise LfdFileError(f"{path}: missing field {key!r}")
        if (
            not isinstance(meta.get("demos"), list)
            or not isinstance(meta.get("set", {}), dict)
            or not isinstance(meta.get("streams", {}), dict)
        ):
            raise LfdFileError(f"{path}: field __meta__ must hold 'set' (dict), 'demos' (list), 'streams' (dict)")
        n = len(arrays["frames"])
        if len(meta["demos"]) != n:
            raise LfdFileError(f"{path}: {n} frames but {len(meta['demos'])} demo metadata entries")
        names = tuple(str(x) for x in arrays["names"])
        units = tuple(str(x) for x in arrays["units"])
        demos = []
        for i in range(n):
            streams = {}
            for k, lay in meta["streams"].items():
                try:
                    streams[k] = Channels(
                        _field(arrays, f"stream_{k}_time_{i}", path),
                        _field(arrays, f"stream_{k}_values_{i}", path),
                        tuple(lay["names"]),
                        tuple(lay["units"]),
                    )
                except (KeyError, TypeError):
                    raise LfdFileError(f"{path}: stream {k!r} has no valid names/units in __meta__") from None
            demos.append(
                Demonstration(
                    _field(arrays, f"time_{i}", path),
                    _field(arrays, f"values_{i}", path),
                    names,
                    units,
                    frame=str(arrays["frames"][i]),
                    meta=meta["demos"][i],
                    streams=streams,
                )
            )
        try:
            return cls(demos, meta.get("set", {}))
        except DemoError as exc:
            raise LfdFileError(f"{path}: {exc}") from None


def _field(arrays: dict, key: str, path) -> np.ndarray:
    if key not in arrays:
        raise LfdFileError(f"{path}: missing field {key!r}")
    return arrays[key]


class RawDemos(DemoSet):
    """Demonstrations as recorded or imported: each on its own time axis, at its own rate."""

    SCHEMA = "lfd.raw-demos/1"


class ProcessedDemos(DemoSet):
    """Demonstrations after preprocessing, all on one common time axis (``demo.time`` the same for every demo, to
    rounding: :data:`COMMON_TIME_TOLERANCE`).

    ``meta["preprocessing"]`` records the steps and their parameters.
    """

    SCHEMA = "lfd.processed-demos/1"
    COMMON_TIME = True
