"""The demonstrator: a costmap planner and a path-following controller that drive the simulated robot.

It stands in for the ROS navigation stack the paper used (§4.1, teaching method ii): an occupancy grid inflated
by the robot radius, a costmap whose cost decays away from obstacles, Dijkstra on the 8-connected grid, a
smoothed path, and a pure-pursuit-like local controller. What is recorded is the robot's real motion in the
simulator (odometry, depth scan), not the planned path, with idle time before the start and after arrival.

Every demonstration is checked (goal reached within the map's tolerance, no contact, positive clearance); a start
that has no path or a run that fails is retried with the next random start, and the retries are counted.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import gaussian_filter1d, map_coordinates
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from lfd.metrics import path_length, wrap_angle
from lfd.world.maps import Map, load_map
from lfd.world.sim import World

__all__ = [
    "DemonstrationError",
    "Recording",
    "Costmap",
    "plan_path",
    "path_length",
    "PathFollower",
    "record_demonstration",
    "record_demonstrations",
    "draw_attempt",
]

# Lethal inflation beyond the robot radius: one grid cell, so the straight segment between two free cell centres
# (up to one diagonal apart) cannot clip the robot's footprint into an obstacle.
_EXTRA_INFLATION_CELLS = 1.0


class DemonstrationError(ValueError):
    """A start with no path, or a demonstration that misses the goal, touches an obstacle or runs out of time."""


#: Names of :attr:`Recording.samples`, in the order the recorder fills each row.
_SAMPLE_NAMES = ("t", "x", "y", "theta", "v", "omega", "obstacle_distance", "obstacle_bearing", "goal_dx", "goal_dy")
#: Names of :attr:`Recording.commands`: t [s], v [m/s], omega [rad/s].
_COMMAND_NAMES = ("t", "v", "omega")


@dataclass
class Recording:
    """One run of the demonstrator as plain named arrays; :mod:`lfd.data.sources.sim` makes it a demonstration.

    Attributes
    ----------
    samples : dict of str to ndarray, each shape (n,)
        Sensor-rate samples by name: ``t`` [s]; the true pose ``x``, ``y`` [m], ``theta`` [rad, counter-clockwise
        from +x]; the odometry twist ``v`` [m/s], ``omega`` [rad/s]; ``obstacle_distance`` [m] (shortest depth
        range) and ``obstacle_bearing`` [rad, robot frame]; ``goal_dx``, ``goal_dy`` [m] (goal minus position).
    commands : dict of str to ndarray, each shape (m,)
        Command-rate velocity commands: ``t`` [s], ``v`` [m/s], ``omega`` [rad/s].
    start : ndarray, shape (3,)
        Start pose x, y [m], theta [rad].
    seed : int
        Seed of the random stream the run was drawn from.
    map_name : str
        The map it ran on.
    info : dict
        JSON-ready facts of the run (see :func:`record_demonstration`).
    """

    samples: dict[str, np.ndarray]
    commands: dict[str, np.ndarray]
    start: np.ndarray
    seed: int
    map_name: str
    info: dict = field(default_factory=dict)


def _named_columns(rows: list, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Rows of numbers as one float table (n, len(names)), then one column (n,) per name."""
    table = np.asarray(rows, dtype=float)
    return {name: table[:, j] for j, name in enumerate(names)}


# ----------------------------------------------------------------------------------------------------- costmap
class Costmap:
    """Occupancy grid inflated by the robot radius and a cost decaying with the distance to obstacles.

    Parameters
    ----------
    map : lfd.world.maps.Map
    resolution : float, optional
        Cell size [m]; default ``map.demo.grid_resolution``.
    inflation : float, optional
        Radius [m] within which a cell centre is lethal; default robot radius plus one cell.
    cost_decay, cost_weight : float, optional
        Free cells cost ``1 + cost_weight * exp(-(d - inflation) / cost_decay)`` per metre travelled, where d is
        the cell's distance to the nearest obstacle or wall; defaults from ``map.demo``.

    Attributes
    ----------
    grid : ndarray of bool, shape (ny, nx)
        True where the cell is lethal (occupied or within ``inflation``).
    cost : ndarray of float, shape (ny, nx)
        Travel cost per metre; ``inf`` on lethal cells.
    clearance : ndarray, shape (ny, nx)
        Signed distance [m] of each cell centre to the nearest obstacle or wall.
    origin : ndarray, shape (2,)
        World position [m] of the centre of cell (0, 0); cell (i, j) is at ``origin + resolution * (j, i)``.
    resolution : float
    """

    def __init__(
        self,
        map: Map,
        *,
        resolution: float | None = None,
        inflation: float | None = None,
        cost_decay: float | None = None,
        cost_weight: float | None = None,
    ):
        self.map = map
        self.resolution = float(resolution or map.demo.grid_resolution)
        self.inflation = float(
            inflation if inflation is not None else map.robot.radius + _EXTRA_INFLATION_CELLS * self.resolution
        )
        self.cost_decay = float(cost_decay or map.demo.cost_decay)
        self.cost_weight = float(map.demo.cost_weight if cost_weight is None else cost_weight)
        centres, origin, shape = map.grid_centres(self.resolution)
        self.origin = origin
        self.shape = shape
        self.clearance = map.clearance(centres).reshape(shape)
        self.grid = self.clearance <= self.inflation
        self.cost = self._cost(self.clearance)
        self._graph = self._build_graph()
        self._trees: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _cost(self, clearance: np.ndarray) -> np.ndarray:
        with np.errstate(over="ignore"):
            cost = 1.0 + self.cost_weight * np.exp(-(clearance - self.inflation) / self.cost_decay)
        return np.where(clearance <= self.inflation, np.inf, cost)

    def cost_at(self, points, *, exact: bool = False) -> np.ndarray:
        """Cost per metre (n,) at world points (n, 2) (inf where lethal).

        From the map's exact clearance if ``exact``, else from the clearance grid interpolated bilinearly
        (error below a cell's size, many times faster).
        """
        p = np.atleast_2d(np.asarray(points, dtype=float))
        if exact:
            return self._cost(self.map.clearance(p))
        ij = ((p - self.origin) / self.resolution)[:, ::-1].T
        return self._cost(map_coordinates(self.clearance, ij, order=1, mode="nearest"))

    def _build_graph(self):
        """Sparse 8-connected grid graph over free cells; edge weight = length x mean cost of its two cells."""
        ny, nx = self.shape
        idx = np.arange(ny * nx).reshape(ny, nx)
        free = ~self.grid
        rows, cols, weights = [], [], []
        # four of the eight neighbours; the graph is used undirected
        for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
            i0, i1 = max(0, -di), ny - max(0, di)
            j0, j1 = max(0, -dj), nx - max(0, dj)
            a = idx[i0:i1, j0:j1]
            b = idx[i0 + di : i1 + di, j0 + dj : j1 + dj]
            ok = free[i0:i1, j0:j1] & free[i0 + di : i1 + di, j0 + dj : j1 + dj]
            length = self.resolution * math.hypot(di, dj)
            ca = self.cost[i0:i1, j0:j1][ok]
            cb = self.cost[i0 + di : i1 + di, j0 + dj : j1 + dj][ok]
            rows.append(a[ok])
            cols.append(b[ok])
            weights.append(length * 0.5 * (ca + cb))
        n = ny * nx
        return coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()

    def cell(self, xy) -> tuple[int, int]:
        """Grid index (row i, column j) of the cell containing world point ``xy`` [m]."""
        j, i = np.floor((np.asarray(xy, dtype=float) - self.origin) / self.resolution + 0.5).astype(int)
        ny, nx = self.shape
        return int(np.clip(i, 0, ny - 1)), int(np.clip(j, 0, nx - 1))

    def centre(self, i: int, j: int) -> np.ndarray:
        """World position (2,) [m] of the centre of cell (i, j)."""
        return self.origin + self.resolution * np.array([j, i], dtype=float)

    def tree(self, goal_xy) -> tuple[np.ndarray, np.ndarray]:
        """Cost-to-goal (ny*nx,) and next-cell-toward-goal (ny*nx,) of every cell (one Dijkstra, cached)."""
        i, j = self.cell(goal_xy)
        if self.grid[i, j]:
            raise DemonstrationError(
                f"map {self.map.name!r}: goal ({goal_xy[0]:.3f}, {goal_xy[1]:.3f}) is within "
                f"{self.inflation:.3f} m of an obstacle or wall; the planner cannot reach it"
            )
        key = i * self.shape[1] + j
        if key not in self._trees:
            dist, pred = dijkstra(self._graph, directed=False, indices=key, return_predecessors=True)
            self._trees[key] = (dist, pred)
        return self._trees[key]

    def cost_to_goal(self, goal_xy) -> np.ndarray:
        """Planner cost (ny, nx) from every cell to the goal (inf where unreachable)."""
        return self.tree(goal_xy)[0].reshape(self.shape)


# -------------------------------------------------------------------------------------------------- planning
def _resample(path: np.ndarray, spacing: float) -> np.ndarray:
    """Points at (nearly) uniform arc-length ``spacing`` along ``path``, both ends kept."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-12])
    path = path[keep]
    s = np.concatenate([[0.0], np.cumsum(seg[seg > 1e-12])])
    if s[-1] == 0.0:
        return path[:1].copy()
    n = max(2, int(math.ceil(s[-1] / spacing)) + 1)
    su = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(su, s, path[:, 0]), np.interp(su, s, path[:, 1])])


def _smooth(path: np.ndarray, sigma_samples: float) -> np.ndarray:
    """Gaussian smoothing with both ends pinned (point reflection about each end before filtering)."""
    n = len(path)
    pad = min(n - 1, int(math.ceil(4 * sigma_samples)))
    if pad < 1:
        return path.copy()
    head = 2 * path[0] - path[1 : pad + 1][::-1]
    tail = 2 * path[-1] - path[-pad - 1 : -1][::-1]
    ext = np.vstack([head, path, tail])
    out = gaussian_filter1d(ext, sigma_samples, axis=0, mode="nearest")[pad : pad + n]
    out[0], out[-1] = path[0], path[-1]
    return out


def _shortcut(raw: np.ndarray, cost_to_goal: np.ndarray, costmap: Costmap, step: float) -> np.ndarray:
    """Replace runs of the grid path by straight segments wherever that does not cost more on the costmap.

    An 8-connected grid path zigzags between equally cheap staircases; a segment from point i to point j is taken
    if it crosses no lethal cell and its cost integral is at most the grid path's cost between them
    (``cost_to_goal[i] - cost_to_goal[j]``). Greedy: from each kept point, jump to the farthest such j.
    """
    n = len(raw)
    keep = [0]
    i = 0
    while i < n - 1:
        j = np.arange(i + 1, n)
        seg = raw[j] - raw[i]
        length = np.linalg.norm(seg, axis=1)
        n_s = max(2, int(math.ceil(length.max() / step)) + 1)
        u = np.linspace(0.0, 1.0, n_s)
        pts = raw[i] + u[None, :, None] * seg[:, None, :]  # (len(j), n_s, 2)
        c = costmap.cost_at(pts.reshape(-1, 2)).reshape(len(j), n_s)
        # trapezoid rule with each segment's own spacing; the extra samples of short segments only refine it
        seg_cost = length * np.mean(0.5 * (c[:, 1:] + c[:, :-1]), axis=1)
        ok = np.isfinite(seg_cost) & (seg_cost <= (cost_to_goal[i] - cost_to_goal[j]) * (1 + 1e-9) + 1e-12)
        ok[0] = True  # the grid step itself is always allowed
        i = int(j[np.nonzero(ok)[0][-1]])
        keep.append(i)
    return raw[keep]


def plan_path(
    map: Map,
    start_xy,
    goal_xy=None,
    costmap: Costmap | None = None,
    *,
    smoothing: float = 0.25,
    spacing: float = 0.05,
    min_clearance: float | None = None,
) -> np.ndarray:
    """Least-cost path on the costmap from ``start_xy`` to the goal, smoothed and resampled.

    Parameters
    ----------
    map : lfd.world.maps.Map
    start_xy : array-like, shape (2,)
        Start position [m].
    goal_xy : array-like, shape (2,), optional
        Goal position [m]; default ``map.goal``.
    costmap : Costmap, optional
        Reused between calls (its Dijkstra tree per goal is cached); built from ``map`` if None.
    smoothing : float
        Standard deviation [m] of the Gaussian smoothing along the path; 0 returns the raw grid path
        (start, the centres of the visited cells, goal).
    spacing : float
        Arc-length spacing [m] of the returned points (ignored for the raw path).
    min_clearance : float, optional
        Smallest distance [m] every point of the smoothed path must keep from obstacles and walls; the smoothing is
        halved until it does. Default: robot radius + half the costmap's extra inflation.

    Returns
    -------
    path : ndarray, shape (n, 2)
        World points [m] from exactly ``start_xy`` to exactly ``goal_xy``.

    Raises
    ------
    DemonstrationError (a ValueError)
        If the start or goal is within the costmap's inflation of an obstacle, or no path joins them.
    """
    cm = costmap if costmap is not None else Costmap(map)
    start = np.asarray(start_xy, dtype=float).reshape(2)
    goal = np.asarray(map.goal if goal_xy is None else goal_xy, dtype=float).reshape(2)
    dist, pred = cm.tree(goal)
    i, j = cm.cell(start)
    if cm.grid[i, j]:
        raise DemonstrationError(
            f"map {map.name!r}: start ({start[0]:.3f}, {start[1]:.3f}) is within "
            f"{cm.inflation:.3f} m of an obstacle or wall; no path planned"
        )
    node = i * cm.shape[1] + j
    if not np.isfinite(dist[node]):
        raise DemonstrationError(
            f"map {map.name!r}: no path from start ({start[0]:.3f}, {start[1]:.3f}) "
            f"to goal ({goal[0]:.3f}, {goal[1]:.3f})"
        )
    nodes = [node]
    while pred[node] >= 0:
        node = int(pred[node])
        nodes.append(node)
    nodes = np.asarray(nodes)
    cells = cm.origin + cm.resolution * np.column_stack([nodes % cm.shape[1], nodes // cm.shape[1]])
    raw = np.vstack([start, cells[1:-1], goal]) if len(cells) > 2 else np.vstack([start, goal])
    if smoothing <= 0:
        return raw
    if len(raw) == len(nodes) > 2:
        # cost-to-goal along the raw path; the exact start and goal points inherit their cells' values
        raw = _shortcut(raw, dist[nodes], cm, 0.5 * cm.resolution)
    path = _resample(raw, spacing)
    if min_clearance is None:
        min_clearance = map.robot.radius + 0.5 * (cm.inflation - map.robot.radius)
    sigma = smoothing
    while sigma >= spacing:
        smooth = _smooth(path, sigma / spacing)
        if np.min(map.clearance(smooth)) >= min_clearance:
            return _resample(smooth, spacing)
        sigma /= 2
    return path


# ------------------------------------------------------------------------------------------------ controller
@dataclass
class PathFollower:
    """Pure-pursuit-like local controller with speed ramp-down at the goal and acceleration limits.

    Parameters
    ----------
    path : ndarray, shape (n, 2)
        Densely sampled path [m] ending at the goal.
    cruise_speed : float
        Linear speed [m/s] on straight stretches.
    lookahead : float
        Distance [m] along the path of the pursued point.
    accel, decel : float
        Limits [m/s^2] on speeding up and the braking profile toward the goal.
    angular_accel : float
        Limit [rad/s^2] on changes of omega.
    arrive_radius : float
        Distance [m] to the goal at which the robot stops.
    v_max, omega_max : float
        Robot limits.
    dt : float
        Command period [s].
    """

    path: np.ndarray
    cruise_speed: float = 0.5
    lookahead: float = 0.35
    accel: float = 0.8
    decel: float = 0.5
    angular_accel: float = 4.0
    arrive_radius: float = 0.04
    v_max: float = 0.7
    omega_max: float = math.pi
    dt: float = 0.05

    def __post_init__(self):
        self.path = np.asarray(self.path, dtype=float)
        seg = np.linalg.norm(np.diff(self.path, axis=0), axis=1)
        self._s = np.concatenate([[0.0], np.cumsum(seg)])
        self._index = 0
        self._v = 0.0
        self._omega = 0.0
        self.arrived = False

    def command(self, pose) -> tuple[float, float]:
        """Command (v [m/s], omega [rad/s]) for the robot at ``pose`` (x, y, theta)."""
        x, y, theta = (float(p) for p in pose[:3])
        goal = self.path[-1]
        d_goal = math.hypot(goal[0] - x, goal[1] - y)
        # progress: the nearest path point a little ahead of the last one (never backwards, never skipping loops)
        lo = self._index
        hi = min(len(self.path), lo + 40)
        d = np.hypot(self.path[lo:hi, 0] - x, self.path[lo:hi, 1] - y)
        self._index = lo + int(np.argmin(d))
        s_target = self._s[self._index] + self.lookahead
        k = int(np.searchsorted(self._s, s_target))
        target = goal if k >= len(self.path) else self.path[k]
        dx, dy = target[0] - x, target[1] - y
        dist = max(math.hypot(dx, dy), 1e-6)
        alpha = float(wrap_angle(math.atan2(dy, dx) - theta))

        if (
            self.arrived
            or d_goal < self.arrive_radius
            or (d_goal < 2 * self.arrive_radius and k >= len(self.path) and math.cos(alpha) < 0)
        ):
            self.arrived = True
            v_des, w_des = 0.0, 0.0
        else:
            v_cap = min(self.cruise_speed, math.sqrt(2 * self.decel * max(d_goal - self.arrive_radius / 2, 0.0)))
            v_des = v_cap * max(math.cos(alpha), 0.0)
            # pure pursuit curvature 2 sin(alpha) / L at cruise speed: turns in place when the target is abeam
            w_des = 2.0 * max(v_cap, 0.15) * math.sin(alpha) / max(dist, 0.5 * self.lookahead)
            if math.cos(alpha) < 0:  # target behind: turn toward it at full rate
                w_des = math.copysign(self.omega_max, alpha)
        v_des = min(max(v_des, -self.v_max), self.v_max)
        w_des = min(max(w_des, -self.omega_max), self.omega_max)
        dv = self.accel * self.dt
        dw = self.angular_accel * self.dt
        # braking is allowed at the decel profile's own rate, which already stays within the robot's limits
        self._v = min(max(v_des, self._v - max(dv, 2 * self.decel * self.dt)), self._v + dv)
        self._omega = min(max(w_des, self._omega - dw), self._omega + dw)
        if self.arrived and abs(self._v) < 1e-9 and abs(self._omega) < 1e-9:
            self._v = self._omega = 0.0
        return self._v, self._omega


# ------------------------------------------------------------------------------------------------- recording
def record_demonstration(
    world,
    start,
    *,
    costmap: Costmap | None = None,
    idle_before: float = 0.0,
    idle_after: float = 0.0,
    noise_seed: int | None = None,
    cruise_speed: float = 0.5,
    seed: int = 0,
) -> Recording:
    """Drive ``world``'s robot from ``start`` to the map's goal with the planner and controller; record it.

    Parameters
    ----------
    world : lfd.world.sim.World
        Simulator of the map; it is reset to ``start``.
    start : array-like, shape (3,)
        Start pose x, y [m], theta [rad].
    costmap : Costmap, optional
        Planner costmap (reuse it between demos); built if None.
    idle_before, idle_after : float
        Seconds [s] the robot stands still, sensors logging, before moving and after arriving.
    noise_seed : int, optional
        Seed of the world's sensor-noise stream for this run.
    cruise_speed : float
        Demonstrator's cruise speed [m/s].
    seed : int
        Stored as ``Recording.seed``.

    Returns
    -------
    Recording
        Samples at the sensor rate (the pose is the true one, v and omega carry the odometry noise), commands at
        the command rate. ``info`` holds planned_length and path_length (recorded) [m], idle_before and
        idle_after [s], arrival_time [s] (the controller's first zero command at the goal; the base settles within
        a few physics steps), final_distance [m] (to the goal, at the end), min_clearance [m] (robot edge to the
        nearest obstacle or wall, over every command step), cruise_speed, the noise levels and noise_seed.

    Raises
    ------
    DemonstrationError
        No path from the start, the goal not reached within ``map.time_limit`` of moving, a final distance above
        ``map.goal_tolerance``, any contact, or a non-positive clearance.
    """
    m = world.map
    cm = costmap if costmap is not None else Costmap(m)
    start = np.asarray(start, dtype=float)
    path = plan_path(m, start[:2], costmap=cm)
    dt = world.command_period
    sensor_every = int(round(1.0 / (m.sensor.rate * dt)))
    if sensor_every < 1 or abs(sensor_every * m.sensor.rate * dt - 1.0) > 1e-6:
        raise DemonstrationError(
            f"map {m.name!r}: sensor period 1/{m.sensor.rate} s is not a whole number of command periods of {dt} s"
        )
    follower = PathFollower(path, cruise_speed=cruise_speed, v_max=m.robot.v_max, omega_max=m.robot.omega_max, dt=dt)
    world.reset(start, seed=noise_seed)
    n_idle_before = int(round(idle_before / dt))
    n_idle_after = int(round(idle_after / dt))
    max_moving = int(math.ceil(m.time_limit / dt))
    goal = np.asarray(m.goal, dtype=float)

    samples, commands, poses = [], [], []
    k = 0
    arrived_at = None
    while True:
        t = world.time
        odom = world.odometry()
        poses.append(odom[:2])
        if k % sensor_every == 0:
            dist, bearing = world.obstacle_distance()
            samples.append((t, *odom, dist, bearing, goal[0] - odom[0], goal[1] - odom[1]))
            if arrived_at is not None and k - arrived_at >= n_idle_after:
                break
        if k < n_idle_before:
            v, w = 0.0, 0.0
        else:
            v, w = follower.command(odom[:3])
            if follower.arrived and arrived_at is None and v == 0.0 and w == 0.0:
                arrived_at = k
        if arrived_at is None and k - n_idle_before > max_moving:
            raise DemonstrationError(
                f"map {m.name!r}: start ({start[0]:.3f}, {start[1]:.3f}) did not reach the "
                f"goal within time_limit={m.time_limit} s"
            )
        v, w = world.step(v, w)
        commands.append((t, v, w))
        k += 1
        if world.had_contact:  # fail fast: a touching run is never kept
            raise DemonstrationError(
                f"map {m.name!r}, start ({start[0]:.3f}, {start[1]:.3f}): the robot touched "
                f"an obstacle at t = {world.time:.2f} s"
            )

    poses = np.asarray(poses)
    true_final = world.pose()[:2]
    final_distance = float(np.hypot(*(goal - true_final)))
    min_clearance = float(np.min(m.clearance(poses)) - m.robot.radius)
    label = f"map {m.name!r}, start ({start[0]:.3f}, {start[1]:.3f})"
    if min_clearance <= 0:
        raise DemonstrationError(f"{label}: clearance fell to {min_clearance:.3f} m")
    if final_distance > m.goal_tolerance:
        raise DemonstrationError(
            f"{label}: stopped {final_distance:.3f} m from the goal (tolerance {m.goal_tolerance} m)"
        )
    info = {
        "planned_length": path_length(path),
        "path_length": path_length(poses),
        "idle_before": n_idle_before * dt,
        "idle_after": n_idle_after * dt,
        "arrival_time": arrived_at * dt,
        "final_distance": final_distance,
        "min_clearance": min_clearance,
        "cruise_speed": float(cruise_speed),
        "odometry_noise": world.odometry_noise,
        "depth_noise": world.depth_noise,
        "noise_seed": None if noise_seed is None else int(noise_seed),
    }
    return Recording(
        samples=_named_columns(samples, _SAMPLE_NAMES),
        commands=_named_columns(commands, _COMMAND_NAMES),
        start=start.copy(),
        seed=int(seed),
        map_name=m.name,
        info=info,
    )


def draw_attempt(rng: np.random.Generator, map: Map, heading_spread: float = math.pi / 4):
    """One attempt's draws from ``rng``, in :func:`record_demonstrations`' order: the start (x, y, θ) (3,) [m, m,
    rad] uniform in the map's start region with θ within ``heading_spread`` of +x, the idle times before and after
    [s] (uniform in ``map.demo.idle_before`` / ``idle_after``) and the sensor-noise seed."""
    region = map.start_region
    x = rng.uniform(region.xmin, region.xmax)
    y = rng.uniform(region.ymin, region.ymax)
    theta = rng.uniform(-heading_spread, heading_spread)
    idle_before = rng.uniform(*map.demo.idle_before)
    idle_after = rng.uniform(*map.demo.idle_after)
    return np.array([x, y, theta]), idle_before, idle_after, int(rng.integers(2**32))


def record_demonstrations(
    map: Map | str,
    n: int,
    seed: int,
    *,
    odometry_noise: float | None = None,
    depth_noise: float | None = None,
    max_retries: int = 10,
    heading_spread: float = math.pi / 4,
    cruise_speed: float = 0.5,
    costmap: Costmap | None = None,
) -> list[Recording]:
    """Record ``n`` demonstrations from random starts in the map's start region.

    Every attempt draws, from one ``np.random.default_rng(seed)`` stream, a start (x, y) uniform in the start region,
    a heading uniform in ``[-heading_spread, heading_spread]`` around +x (the direction of travel), the idle times
    (uniform in ``map.demo.idle_before`` / ``idle_after``) and a sensor-noise seed. A failed attempt is retried with
    the next draw. Demo i is therefore the same whatever ``n``, and the same seed gives the same demos bit for bit.

    Parameters
    ----------
    map : Map or str
        The map, or its name in ``params/``.
    n : int
        Number of demonstrations (>= 1).
    seed : int
        Seed of the random stream.
    odometry_noise, depth_noise : float, optional
        Sensor noise standard deviations; None takes the map's ``demonstration`` values.
    max_retries : int
        Failed attempts allowed in total before giving up.
    heading_spread : float
        Half-width [rad] of the start heading's range.
    cruise_speed : float
        Demonstrator's cruise speed [m/s].
    costmap : Costmap, optional
        Reused planner costmap.

    Returns
    -------
    list of Recording
        ``demo.info["retries"]`` counts the failed attempts just before that demo and ``info["failures"]`` their
        reasons; their sum over the list is the total.

    Raises
    ------
    DemonstrationError
        More than ``max_retries`` failed attempts (the message gives the last reason).
    """

    m = load_map(map) if isinstance(map, (str, os.PathLike)) else map
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"number of demonstrations must be a positive whole number, got {n!r}")
    if max_retries < 0:
        raise ValueError(f"max_retries must not be negative, got {max_retries!r}")
    rng = np.random.default_rng(seed)
    cm = costmap if costmap is not None else Costmap(m)
    demos: list[Recording] = []
    failures: list[str] = []
    total_failures = 0
    with World(m, seed=seed, odometry_noise=odometry_noise, depth_noise=depth_noise) as world:
        attempt = 0
        while len(demos) < n:
            start, idle_before, idle_after, noise_seed = draw_attempt(rng, m, heading_spread)
            try:
                demo = record_demonstration(
                    world,
                    start,
                    costmap=cm,
                    idle_before=idle_before,
                    idle_after=idle_after,
                    noise_seed=noise_seed,
                    cruise_speed=cruise_speed,
                    seed=seed,
                )
            except ValueError as exc:  # DemonstrationError, or a start the world refuses
                failures.append(str(exc))
                total_failures += 1
                if total_failures > max_retries:
                    raise DemonstrationError(
                        f"map {m.name!r}: {total_failures} failed attempts for {n} demos "
                        f"(max_retries={max_retries}); last: {exc}"
                    ) from None
            else:
                demo.info.update(retries=len(failures), failures=failures, attempt=attempt)
                demos.append(demo)
                failures = []
            attempt += 1
    return demos
