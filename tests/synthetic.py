"""Synthetic demonstrations for the learning tests: a unicycle that drives around box obstacles to a goal.

The maps follow docs/architecture.md (task 1: one box with a gap at the bottom; task 2: two boxes, gaps at the bottom
and the top). A pure-pursuit controller follows jittered waypoints through the gaps at 20 Hz; samples are logged at
10 Hz, with idle time before and after the motion and optional odometry noise, as :class:`lfd.data.Demonstration`
in the Turtlebot layout (what the simulator records).
"""

from __future__ import annotations

import numpy as np

from lfd.data import TURTLEBOT, TURTLEBOT_COMMANDS, Channels, Demonstration

TASKS = {
    1: dict(
        goal=(5.0, 3.0),
        boxes=[(3.0, 3.5, 1.0, 6.0)],
        start=(0.5, 2.5, 2.0, 4.0),
        waypoints=[(2.5, 0.5), (3.9, 0.5), (4.6, 1.5)],
    ),
    2: dict(
        goal=(5.3, 3.0),
        boxes=[(2.5, 3.0, 1.2, 6.0), (4.0, 4.5, 0.0, 4.8)],
        start=(0.5, 2.0, 2.0, 3.5),
        waypoints=[(2.1, 0.6), (3.4, 0.6), (3.5, 2.0), (3.5, 5.4), (4.25, 5.4), (4.9, 5.0)],
    ),
    # Task 1 after the box moved down: the gap is now at the top (the map-change scenario of incremental learning).
    3: dict(
        goal=(5.0, 3.0),
        boxes=[(3.0, 3.5, 0.0, 5.0)],
        start=(0.5, 2.5, 2.0, 4.0),
        waypoints=[(2.5, 5.5), (3.9, 5.5), (4.6, 4.5)],
    ),
}


def _obstacle(points: np.ndarray, theta: np.ndarray, boxes) -> tuple[np.ndarray, np.ndarray]:
    """Distance [m] and robot-frame bearing [rad] to the nearest box surface, capped at 4 m (the sensor range)."""
    best = np.full(len(points), np.inf)
    bearing = np.zeros(len(points))
    for xmin, xmax, ymin, ymax in boxes:
        near = np.stack([np.clip(points[:, 0], xmin, xmax), np.clip(points[:, 1], ymin, ymax)], axis=1)
        delta = near - points
        dist = np.hypot(delta[:, 0], delta[:, 1])
        closer = dist < best
        best = np.where(closer, dist, best)
        bearing = np.where(closer, np.arctan2(delta[:, 1], delta[:, 0]) - theta, bearing)
    return np.minimum(best, 4.0), (bearing + np.pi) % (2 * np.pi) - np.pi


def make_demo(
    task: int = 1,
    seed: int = 0,
    *,
    rate: float = 10.0,
    command_rate: float = 20.0,
    idle: tuple[float, float] = (1.0, 3.0),
    noise: float = 0.0,
    speed: tuple[float, float] = (0.3, 0.45),
    jitter: float = 0.1,
) -> Demonstration:
    """One demonstration on ``task`` (1, 2, or 3: task 1 with the gap at the top) from a random start; everything
    drawn from ``default_rng(seed)``."""
    spec = TASKS[task]
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = spec["start"]
    pose = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(-0.6, 0.6)])
    start = pose.copy()
    goal = np.array(spec["goal"], dtype=float)
    waypoints = [np.array(w) + rng.uniform(-jitter, jitter, 2) for w in spec["waypoints"]] + [goal]
    v_des = rng.uniform(*speed)
    dt = 1.0 / command_rate
    idle_before, idle_after = rng.uniform(*idle, size=2)
    t, poses, cmds = 0.0, [], []

    def log(v, w):
        poses.append((t, *pose, v, w))
        cmds.append((t, v, w))

    while t < idle_before:
        log(0.0, 0.0)
        t += dt
    wp = 0
    for _ in range(int(120 / dt)):
        target = waypoints[wp]
        d = target - pose[:2]
        if wp < len(waypoints) - 1 and np.hypot(*d) < 0.15:
            wp += 1
            continue
        if wp == len(waypoints) - 1 and np.hypot(*d) < 0.08:
            break
        err = (np.arctan2(d[1], d[0]) - pose[2] + np.pi) % (2 * np.pi) - np.pi
        w = float(np.clip(2.0 * err, -1.5, 1.5))
        v = float(
            v_des * max(0.0, np.cos(err)) ** 2 * min(1.0, np.hypot(*d) / 0.3 if wp == len(waypoints) - 1 else 1.0)
        )
        log(v, w)
        pose[0] += v * np.cos(pose[2]) * dt
        pose[1] += v * np.sin(pose[2]) * dt
        pose[2] += w * dt
        t += dt
    t_end = t + idle_after
    while t < t_end:
        log(0.0, 0.0)
        t += dt
    arr = np.array(poses)
    step = int(round(command_rate / rate))
    arr = arr[::step]
    if noise:
        arr[:, 1:3] += rng.normal(0.0, noise, (len(arr), 2))
        arr[:, 3] += rng.normal(0.0, noise, len(arr))
    theta = (arr[:, 3] + np.pi) % (2 * np.pi) - np.pi
    dist, bearing = _obstacle(arr[:, 1:3], arr[:, 3], spec["boxes"])
    samples = np.column_stack(
        [
            arr[:, 0],
            arr[:, 1],
            arr[:, 2],
            theta,
            arr[:, 4],
            arr[:, 5],
            dist,
            bearing,
            goal[0] - arr[:, 1],
            goal[1] - arr[:, 2],
        ]
    )
    return turtlebot(
        samples,
        np.array(cmds),
        seed=seed,
        map_name=f"task{task}",
        start=start.tolist(),
        idle_before=float(idle_before),
        idle_after=float(idle_after),
    )


def make_demos(task: int = 1, n_demos: int = 8, seed: int = 0, **kwargs) -> list[Demonstration]:
    """``n_demos`` demonstrations with seeds ``seed, seed + 1, ...``."""
    return [make_demo(task, seed + i, **kwargs) for i in range(n_demos)]


#: Columns of :func:`samples_of`: the time, then the Turtlebot channels.
SAMPLE_COLUMNS = ("t", *TURTLEBOT.names)
#: Column of each name in :func:`samples_of`.
COL = {name: j for j, name in enumerate(SAMPLE_COLUMNS)}


def turtlebot(samples, commands, **meta) -> Demonstration:
    """A Turtlebot demonstration from a table of samples (n, 10: :data:`SAMPLE_COLUMNS`) and one of commands
    (m, 3: t, v, omega), as the simulator's come; ``meta`` as given."""
    samples, commands = np.asarray(samples, dtype=float), np.asarray(commands, dtype=float)
    return Demonstration(
        samples[:, 0],
        samples[:, 1:],
        TURTLEBOT.names,
        TURTLEBOT.units,
        frame="map",
        meta=meta,
        streams={
            "commands": Channels(commands[:, 0], commands[:, 1:], TURTLEBOT_COMMANDS.names, TURTLEBOT_COMMANDS.units)
        },
    )


def samples_of(demo: Demonstration) -> np.ndarray:
    """A writable copy of a Turtlebot demo's samples as one table (n, 10: :data:`SAMPLE_COLUMNS`)."""
    return demo.channels(list(SAMPLE_COLUMNS)).copy()


def commands_of(demo: Demonstration) -> np.ndarray:
    """A writable copy of a Turtlebot demo's commands as one table (m, 3: t, v, omega)."""
    stream = demo.streams["commands"]
    return np.column_stack([stream.time, stream.values])


def with_samples(demo: Demonstration, samples) -> Demonstration:
    """``demo`` with its samples (n, 10: :data:`SAMPLE_COLUMNS`) replaced; commands and meta kept."""
    return turtlebot(samples, commands_of(demo), **demo.meta)
