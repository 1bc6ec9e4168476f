"""The simulator as a source: the demonstrator's recordings as :class:`~lfd.data.Demonstration`, rollout traces
as demonstrations, and the files earlier versions wrote (schema ``lfd.demos/1``).

A demonstration of the simulator is in the Turtlebot layout (:data:`lfd.data.channels.TURTLEBOT`): its samples
by name and unit, the velocity commands as the stream ``"commands"`` (:data:`~lfd.data.channels.TURTLEBOT_COMMANDS`),
in the frame ``"map"``. Its metadata holds ``seed``, ``map_name``, ``start`` (x, y [m], theta [rad]) and what the
demonstrator records of the run (retries, path_length, arrival_time, min_clearance, ...; see
:func:`lfd.world.demonstrator.record_demonstration`).
"""

from __future__ import annotations

import numpy as np

from lfd.data.channels import TURTLEBOT, TURTLEBOT_COMMANDS
from lfd.data.demos import Channels, DemoError, Demonstration, RawDemos
from lfd.io import MAX_ABS_VALUE, LfdFileError, read_npz
from lfd.world.demonstrator import Recording, record_demonstrations
from lfd.world.families import Family, record_family_demos
from lfd.world.maps import load_map

__all__ = ["FRAME", "V1_SCHEMA", "from_recording", "record", "record_family", "as_turtlebot", "read_v1", "from_traces"]

#: Frame of the simulator's poses: the map's (origin at the arena's lower-left corner).
FRAME = "map"
#: Schema of the demonstration files earlier versions wrote (``lfd demos``, notebooks 01, 02 and 09).
V1_SCHEMA = "lfd.demos/1"
#: Columns of a ``lfd.demos/1`` file's ``samples_<i>`` and ``commands_<i>``.
_V1_SAMPLES = ("t", *TURTLEBOT.names)
_V1_COMMANDS = ("t", *TURTLEBOT_COMMANDS.names)


def _demonstration(samples: np.ndarray, commands: np.ndarray, meta: dict) -> Demonstration:
    """A Turtlebot demonstration from a table of samples (n, 10: t and :data:`TURTLEBOT`) and one of commands
    (m, 3: t, v, omega)."""
    return Demonstration(
        time=samples[:, 0],
        values=samples[:, 1:],
        names=TURTLEBOT.names,
        units=TURTLEBOT.units,
        frame=FRAME,
        meta=meta,
        streams={
            "commands": Channels(commands[:, 0], commands[:, 1:], TURTLEBOT_COMMANDS.names, TURTLEBOT_COMMANDS.units)
        },
    )


def _meta(start, seed: int, map_name: str, info: dict) -> dict:
    return {**info, "seed": int(seed), "map_name": str(map_name), "start": [float(v) for v in np.asarray(start)]}


def from_recording(recording: Recording) -> Demonstration:
    """One run of the demonstrator (:class:`lfd.world.demonstrator.Recording`) as a demonstration."""
    samples = np.column_stack([recording.samples[n] for n in _V1_SAMPLES])
    commands = np.column_stack([recording.commands[n] for n in _V1_COMMANDS])
    return _demonstration(
        samples, commands, _meta(recording.start, recording.seed, recording.map_name, dict(recording.info))
    )


def record(map, n: int, seed: int, **kwargs) -> RawDemos:
    """Record ``n`` demonstrations with the simulator's demonstrator (``lfd.world.demonstrator.record_demonstrations``,
    same arguments); the set's meta names the source, map, n and seed.

    Demo i is the same whatever ``n``; a slice of the set (``demos[:k]``) is a list of them."""

    recordings = record_demonstrations(map, n, seed, **kwargs)
    return RawDemos(
        [from_recording(r) for r in recordings],
        {"source": "sim", "map_name": recordings[0].map_name, "n": int(n), "seed": int(seed)},
    )


def record_family(
    family: Family, n_layouts: int, n_per_layout: int, seed: int | None = None, *, odometry_noise: float | None = None
) -> tuple[list[Demonstration], list, dict]:
    """:func:`lfd.world.families.record_family_demos` as demonstrations: ``(demos, layouts, report)``; every demo's
    meta carries ``frames`` and ``layout``."""
    recordings, layouts, report = record_family_demos(
        family, n_layouts, n_per_layout, seed, odometry_noise=odometry_noise
    )
    return [from_recording(r) for r in recordings], layouts, report


def is_turtlebot(demo: Demonstration) -> bool:
    """Whether ``demo`` has every channel of the Turtlebot layout in its units (the robot's data, in metres)."""
    return all(n in demo.names and demo.unit(n) == u for n, u in zip(TURTLEBOT.names, TURTLEBOT.units))


def as_turtlebot(demo: Demonstration, index: int | None = None) -> Demonstration:
    """``demo`` in the Turtlebot layout, as the simulator records it: the :data:`TURTLEBOT` channels in their order
    (any order and extra channels in ``demo``), the ``"commands"`` stream (or, without one, the v and omega channels
    at the sample times), frame ``"map"`` and the metadata as it is.

    Raises
    ------
    DemoError
        A Turtlebot channel is missing or in other units.
    """
    label = f"demo {index}" if index is not None else "demo"
    for name, unit in zip(TURTLEBOT.names, TURTLEBOT.units):
        if name not in demo.names:
            raise DemoError(
                f"{label}: has no channel {name!r} of the Turtlebot layout (it has {', '.join(demo.names)})"
            )
        if demo.unit(name) != unit:
            raise DemoError(f"{label}: channel {name!r} is in {demo.unit(name)!r}, the Turtlebot layout wants {unit!r}")
    stream = demo.streams.get("commands")
    if stream is not None:
        commands = np.column_stack([stream.time, stream.channels(list(TURTLEBOT_COMMANDS.names))])
    else:
        commands = demo.channels(list(_V1_COMMANDS))
    return _demonstration(demo.channels(list(_V1_SAMPLES)), commands, demo.meta)


# --------------------------------------------------------------------------------------------- lfd.demos/1
def read_v1(path) -> RawDemos:
    """The demonstrations of a file earlier versions wrote (schema ``lfd.demos/1``), as :class:`RawDemos`.

    Such a file holds per demo ``samples_<i>`` (n, 10: t and the Turtlebot channels) and ``commands_<i>`` (m, 3:
    t, v, omega), and for all ``starts`` (N, 3), ``seeds`` (N,) and ``map_names`` (N,); ``__meta__`` holds the
    set's metadata and ``demo_info``, one dict per demo. Each demo's ``seed``, ``map_name``, ``start`` and info go
    to its meta, the rest of ``__meta__`` to the set's.

    Raises
    ------
    LfdFileError
        A missing field, a shape, a value that is not finite or beyond :data:`lfd.io.MAX_ABS_VALUE`, sample times
        that do not increase, with the file, demo, field and row.
    """
    arrays, meta = read_npz(path, V1_SCHEMA)
    for key in ("starts", "seeds", "map_names"):
        if key not in arrays:
            raise LfdFileError(f"{path}: missing field {key!r}")
    starts, seeds, names = arrays["starts"], arrays["seeds"], arrays["map_names"]
    n = len(starts) if starts.ndim else 0
    if n == 0:
        raise LfdFileError(f"{path}: holds no demonstrations")
    if starts.shape != (n, 3) or seeds.shape != (n,) or names.shape != (n,):
        raise LfdFileError(f"{path}: fields starts/seeds/map_names disagree on the number of demos")
    if seeds.dtype.kind not in "iu":
        raise LfdFileError(f"{path}: field 'seeds' must hold whole numbers, got dtype {seeds.dtype}")
    if names.dtype.kind not in "US":
        raise LfdFileError(f"{path}: field 'map_names' must hold text, got dtype {names.dtype}")
    infos = meta.get("demo_info", [{}] * n)
    if not isinstance(infos, list) or not all(isinstance(i, dict) for i in infos):
        raise LfdFileError(f"{path}: field __meta__.demo_info must be a list of JSON objects")
    demos = []
    for i in range(n):
        for key in (f"samples_{i}", f"commands_{i}"):
            if key not in arrays:
                raise LfdFileError(f"{path}: missing field {key!r}")
        samples, commands = arrays[f"samples_{i}"], arrays[f"commands_{i}"]
        _check_v1(samples, commands, starts[i], f"{path}: demo {i}")
        info = infos[i] if i < len(infos) else {}
        demos.append(_demonstration(samples, commands, _meta(starts[i], seeds[i], names[i], info)))
    set_meta = {k: v for k, v in meta.items() if k not in ("demo_info", "sample_fields", "command_fields")}
    try:
        return RawDemos(demos, set_meta)
    except DemoError as exc:
        raise LfdFileError(f"{path}: {exc}") from None


def _check_v1(samples: np.ndarray, commands: np.ndarray, start: np.ndarray, label: str) -> None:
    """The checks ``lfd.demos/1`` files were always read with, in their one-line messages."""
    if samples.ndim != 2 or samples.shape[1] != len(_V1_SAMPLES):
        raise LfdFileError(f"{label}: samples must have shape (n, {len(_V1_SAMPLES)}), got {samples.shape}")
    if samples.shape[0] < 2:
        raise LfdFileError(f"{label}: {samples.shape[0]} samples, at least 2 needed (an empty demonstration)")
    if commands.ndim != 2 or commands.shape[1] != len(_V1_COMMANDS) or commands.shape[0] < 1:
        raise LfdFileError(f"{label}: commands must have shape (m>=1, {len(_V1_COMMANDS)}), got {commands.shape}")
    for name, arr, fields in (("samples", samples, _V1_SAMPLES), ("commands", commands, _V1_COMMANDS)):
        if arr.dtype.kind not in "iuf":
            raise LfdFileError(f"{label}: {name} are not numeric (dtype {arr.dtype})")
        bad = ~np.isfinite(arr) | (np.abs(arr) > MAX_ABS_VALUE)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            value = arr[row, col]
            why = "must be finite" if not np.isfinite(value) else f"must lie within ±{MAX_ABS_VALUE:g}"
            raise LfdFileError(f"{label}: {name} field {fields[col]!r} is {value} at row {row} ({why})")
    steps = np.diff(samples[:, 0])
    if np.any(steps <= 0):
        raise LfdFileError(f"{label}: sample times are not strictly increasing at row {int(np.argmax(steps <= 0)) + 1}")
    start = np.asarray(start)
    if start.shape != (3,) or start.dtype.kind not in "iuf" or not np.all(np.abs(start) <= MAX_ABS_VALUE):
        raise LfdFileError(f"{label}: start must be 3 finite numbers (x, y, theta), got {start.tolist()}")


# --------------------------------------------------------------------------------------------- rollout traces
def from_traces(path, map=None) -> RawDemos:
    """Rollout traces (``lfd rollout --traces``, schema ``lfd.traces/1``) as :class:`RawDemos` in the Turtlebot
    layout, one demo per rollout: the true pose, the commanded (v, omega) as the twist and as the ``commands``
    stream, the sensed obstacle distance and bearing, the goal delta from ``map`` (default: the traces' task).
    Demo meta: policy, condition, region, rollout index, outcome."""

    arrays, meta = read_npz(path, "lfd.traces/1")
    m = map if map is not None else load_map(meta.get("task", ""))
    fields = list(meta.get("trace_fields", []))
    needed = ["rollout", "t", "x", "y", "theta", "v_cmd", "omega_cmd", "obstacle_distance", "obstacle_bearing"]
    missing = [f for f in needed if f not in fields]
    if missing:
        raise DemoError(f"{path}: traces have no field(s) {missing} (fields: {fields})")
    col = {f: fields.index(f) for f in needed}
    goal = np.asarray(m.goal, dtype=float)
    demos = []
    for policy, condition, region, key in meta.get("groups", []):
        trace = arrays[f"{key}__trace"]
        outcomes = arrays[f"{key}__outcomes"]
        for i in np.unique(trace[:, col["rollout"]]).astype(int):
            tr = trace[trace[:, col["rollout"]] == i]
            xy = tr[:, [col["x"], col["y"]]]
            values = np.column_stack(
                [
                    xy,
                    tr[
                        :,
                        [
                            col["theta"],
                            col["v_cmd"],
                            col["omega_cmd"],
                            col["obstacle_distance"],
                            col["obstacle_bearing"],
                        ],
                    ],
                    goal[0] - xy[:, 0],
                    goal[1] - xy[:, 1],
                ]
            )
            cmd = Channels(
                tr[:, col["t"]],
                tr[:, [col["v_cmd"], col["omega_cmd"]]],
                TURTLEBOT_COMMANDS.names,
                TURTLEBOT_COMMANDS.units,
            )
            demos.append(
                Demonstration(
                    tr[:, col["t"]],
                    values,
                    TURTLEBOT.names,
                    TURTLEBOT.units,
                    frame=FRAME,
                    meta={
                        "policy": policy,
                        "condition": condition,
                        "region": region,
                        "rollout": int(i),
                        "outcome": str(outcomes[i]),
                        "map_name": m.name,
                        "seed": int(meta.get("seed", 0)),
                        "start": [float(v) for v in values[0, :3]],
                    },
                    streams={"commands": cmd},
                )
            )
    return RawDemos(demos, {"source": "rollouts", "file": str(path), "task": m.name})
