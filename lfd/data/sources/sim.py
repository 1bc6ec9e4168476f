"""The simulator as a source: today's demonstrator's output as :class:`~lfd.data.RawDemos`, and the converters
between :class:`lfd.io.Demo` (the fixed 10-column samples) and the channel type, so both live side by side.

The Turtlebot layout (:data:`lfd.data.channels.TURTLEBOT`) holds the sample columns by name; the commands are the
stream ``"commands"`` (:data:`~lfd.data.channels.TURTLEBOT_COMMANDS`); ``seed``, ``map_name``, ``start`` and
``info`` go to the demo's metadata.
"""

from __future__ import annotations

import numpy as np

from lfd.data.channels import TURTLEBOT, TURTLEBOT_COMMANDS
from lfd.data.demos import Channels, DemoError, Demonstration, RawDemos
from lfd.io import COMMAND_FIELDS, SAMPLE_FIELDS, Demo, read_npz
from lfd.world.demonstrator import record_demonstrations
from lfd.world.maps import load_map

__all__ = ["from_demo", "to_demo", "from_demos", "to_demos", "record", "from_traces"]

#: Frame of the simulator's poses: the map's (origin at the arena's lower-left corner).
FRAME = "map"


def from_demo(demo: Demo) -> Demonstration:
    """One :class:`lfd.io.Demo` as a :class:`Demonstration` in the Turtlebot layout."""
    samples = np.asarray(demo.samples, dtype=float)
    commands = np.asarray(demo.commands, dtype=float)
    return Demonstration(
        time=samples[:, 0],
        values=samples[:, [SAMPLE_FIELDS.index(n) for n in TURTLEBOT.names]],
        names=TURTLEBOT.names,
        units=TURTLEBOT.units,
        frame=FRAME,
        meta={
            "seed": int(demo.seed),
            "map_name": str(demo.map_name),
            "start": [float(v) for v in np.asarray(demo.start, dtype=float)],
            "info": dict(demo.info),
        },
        streams={
            "commands": Channels(
                commands[:, 0],
                commands[:, [COMMAND_FIELDS.index(n) for n in TURTLEBOT_COMMANDS.names]],
                TURTLEBOT_COMMANDS.names,
                TURTLEBOT_COMMANDS.units,
            )
        },
    )


def to_demo(demo: Demonstration, index: int | None = None) -> Demo:
    """A :class:`Demonstration` with the Turtlebot channels (any order, extra channels ignored) as a
    :class:`lfd.io.Demo`.

    Commands come from the ``"commands"`` stream, or, without one, from the v and omega channels at the sample
    times. The start pose is ``meta["start"]`` or the first sample's (x, y, theta); seed and map name default to
    0 and ``""``.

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
    samples = demo.channels(list(SAMPLE_FIELDS))
    stream = demo.streams.get("commands")
    if stream is not None:
        commands = np.column_stack([stream.time, stream.channels(list(COMMAND_FIELDS[1:]))])
    else:
        commands = demo.channels(list(COMMAND_FIELDS))
    start = demo.meta.get("start", [demo["x"][0], demo["y"][0], demo["theta"][0]])
    return Demo(
        samples=np.array(samples),
        commands=np.array(commands),
        start=np.asarray(start, dtype=float),
        seed=int(demo.meta.get("seed", 0)),
        map_name=str(demo.meta.get("map_name", "")),
        info=dict(demo.meta.get("info", {})),
    )


def from_demos(demos: list[Demo], meta: dict | None = None) -> RawDemos:
    """A list of :class:`lfd.io.Demo` (e.g. from ``lfd.io.load_demos``) as :class:`RawDemos`."""
    return RawDemos([from_demo(d) for d in demos], meta)


def to_demos(demos: RawDemos) -> list[Demo]:
    """:class:`RawDemos` in the Turtlebot layout as a list of :class:`lfd.io.Demo`."""
    return [to_demo(d, i) for i, d in enumerate(demos)]


def record(map, n: int, seed: int, **kwargs) -> RawDemos:
    """Record ``n`` demonstrations with the simulator's demonstrator (``lfd.world.demonstrator.record_demonstrations``,
    same arguments) as :class:`RawDemos`; the set's meta names the map, n and seed."""

    demos = record_demonstrations(map, n, seed, **kwargs)
    return from_demos(demos, {"source": "sim", "map_name": demos[0].map_name, "n": int(n), "seed": int(seed)})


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
