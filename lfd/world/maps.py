"""Map geometry from ``params/<name>.yaml``: arena, box obstacles, goal, start region, robot and sensor settings.

A map file is data: a user adds ``params/mymap.yaml`` and every command takes ``--task mymap``. Loading
validates every field and stops at the first problem with a one-line error naming the file and the field.
All lengths are metres, angles radians, rates hertz; the origin is the arena's lower-left corner.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from lfd.io import LfdFileError, load_yaml

__all__ = [
    "MapError",
    "DRIVES",
    "SENSOR_KINDS",
    "Box",
    "Robot",
    "Sensor",
    "Demonstration",
    "MovingObstacle",
    "Map",
    "load_map",
    "map_from_dict",
    "with_sensor",
    "map_reference",
    "PARAMS_DIR",
    "available_maps",
    "MAX_GRID_CELLS",
    "MAX_RAYS",
    "MAX_STEPS",
    "ROBOT_LIMITS",
    "SENSOR_LIMITS",
]

PARAMS_DIR = Path(__file__).resolve().parents[2] / "params"

#: Limits on sizes that would exhaust memory or time before anything useful ran. The demonstrator's costmap has
#: one node per cell (a 6 m arena at 0.05 m has 14 400; a million cells take about 1 GB and a minute to build).
MAX_GRID_CELLS = 1_000_000
#: Depth rays per scan (pybullet casts them in one batch; 64 is the default).
MAX_RAYS = 4096
#: How the simulator can drive the robot (``simulation.drive``; :mod:`lfd.world.sim` describes them).
DRIVES = ("velocity", "wheels")
#: Physics steps in one run (time_limit / time_step; the default is 6000).
MAX_STEPS = 1_000_000
#: Longest idle time before or after a demonstration [s].
MAX_IDLE = 600.0
#: Physical bounds of the robot's and the sensor's fields: field -> (largest value, unit, what the bound is). A
#: value beyond one is a slip (millimetres for metres, a missing decimal point), not a robot the simulator, the
#: demonstrator and the policies were made for: a 1e9 m/s top speed would be accepted and then never reached.
ROBOT_LIMITS = {
    "radius": (1.0, "m", "a mobile base of at most 1 m radius"),
    "height": (2.0, "m", "a mobile base of at most 2 m height"),
    "mass": (1000.0, "kg", "at most a tonne"),
    "wheel_radius": (0.5, "m", "wheels of at most 0.5 m radius"),
    "wheel_separation": (2.0, "m", "wheels at most 2 m apart, inside the base"),
    "v_max": (5.0, "m/s", "a ground robot's top speed, at most 5 m/s"),
    "omega_max": (4 * math.pi, "rad/s", "at most two turns a second"),
}
SENSOR_LIMITS = {
    "range_min": (100.0, "m", "a depth sensor's range, at most 100 m"),
    "range_max": (100.0, "m", "a depth sensor's range, at most 100 m"),
    "rate": (1000.0, "Hz", "at most 1 kHz"),
    "height": (2.0, "m", "mounted at most 2 m above the floor"),
}


class MapError(ValueError):
    """A map file that is missing, malformed or geometrically impossible."""


@dataclass(frozen=True)
class Box:
    """Rectangle [xmin, xmax] x [ymin, ymax] in metres, turned by ``yaw`` [rad, counter-clockwise] about its
    centre (0: axis-aligned); ``height`` for the simulator's box."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float
    height: float = 0.5
    yaw: float = 0.0

    @property
    def center(self) -> np.ndarray:
        return np.array([(self.xmin + self.xmax) / 2, (self.ymin + self.ymax) / 2])

    @property
    def half_extents(self) -> np.ndarray:
        """Half sizes along the box's own axes."""
        return np.array([(self.xmax - self.xmin) / 2, (self.ymax - self.ymin) / 2])

    def _local(self, points: np.ndarray) -> np.ndarray:
        """Points (n, 2) relative to the centre, in the box's axes."""
        p = np.atleast_2d(points) - self.center
        if self.yaw == 0.0:
            return p
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.column_stack([c * p[:, 0] + s * p[:, 1], -s * p[:, 0] + c * p[:, 1]])

    @property
    def corners(self) -> np.ndarray:
        """The four corners (4, 2) in world coordinates, counter-clockwise."""
        hx, hy = self.half_extents
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return self.center + local @ np.array([[c, s], [-s, c]])

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """Axis-aligned bounding box (xmin, xmax, ymin, ymax) of the turned box."""
        if self.yaw == 0.0:
            return self.xmin, self.xmax, self.ymin, self.ymax
        c = self.corners
        return float(c[:, 0].min()), float(c[:, 0].max()), float(c[:, 1].min()), float(c[:, 1].max())

    def contains(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether each point (n, 2) lies inside the box grown by ``margin`` [m] along its own axes."""
        q = np.abs(self._local(points)) - self.half_extents
        return (q[:, 0] <= margin) & (q[:, 1] <= margin)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed Euclidean distance (n,) from points (n, 2) to the box: positive outside, negative inside."""
        q = np.abs(self._local(points)) - self.half_extents
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        inside = np.minimum(np.max(q, axis=1), 0.0)
        return outside + inside


@dataclass(frozen=True)
class Robot:
    """Turtlebot-2-like differential-drive base."""

    radius: float = 0.177
    height: float = 0.4
    mass: float = 6.0
    wheel_radius: float = 0.035
    wheel_separation: float = 0.230
    v_max: float = 0.7
    omega_max: float = math.pi


@dataclass(frozen=True)
class Sensor:
    """A planar range scan: ``n_rays`` rays over ``fov`` (or 360° when ``full_circle``), clipped ranges.

    ``kind`` names the sensor model whose values every field not given in the map file takes
    (:data:`SENSOR_KINDS`): ``"depth"``, the Kinect v1 of the paper's Turtlebot (the defaults here), or
    ``"lidar"``, a 360° laser scanner as on a Turtlebot 3 or a Kobuki with an RPLidar.
    """

    fov: float = math.radians(57.0)
    range_min: float = 0.45
    range_max: float = 4.0
    n_rays: int = 64
    full_circle: bool = False
    rate: float = 10.0
    height: float = 0.3
    kind: str = "depth"

    @property
    def label(self) -> str:
        """What a table says about the sensor: its kind, field of view [deg], rays, range [m] and rate [Hz]."""
        fov = 360 if self.full_circle else round(math.degrees(self.fov))
        return f"{self.kind} ({fov}°, {self.n_rays} rays, {self.range_min:g}-{self.range_max:g} m, {self.rate:g} Hz)"


#: The sensor models a map file's ``sensor.kind`` chooses, and the values they give the fields it leaves out:
#: ``depth`` the Kinect v1 (57°, 0.45-4 m, 10 Hz); ``lidar`` a 360° scanner of the Turtlebot 3's LDS-01 /
#: RPLidar A1 class (360 rays, 0.12-3.5 m, 5 Hz) at the height of a Turtlebot 3's scanner.
SENSOR_KINDS: dict[str, dict] = {
    "depth": {},
    "lidar": dict(fov=2 * math.pi, range_min=0.12, range_max=3.5, n_rays=360, full_circle=True, rate=5.0, height=0.2),
}


@dataclass(frozen=True)
class Demonstration:
    """How the demonstrator behaves: idle ends, noise, and its costmap planner settings."""

    idle_before: tuple[float, float] = (1.0, 3.0)
    idle_after: tuple[float, float] = (1.0, 3.0)
    odometry_noise: float = 0.0
    depth_noise: float = 0.0
    grid_resolution: float = 0.05
    cost_decay: float = 0.4
    cost_weight: float = 5.0


@dataclass(frozen=True)
class MovingObstacle:
    """A box that moves at constant ``velocity`` [m/s] from ``start`` (its centre) between t_start and t_end."""

    size: tuple[float, float] = (0.4, 0.4)
    start: tuple[float, float] = (4.2, 0.6)
    velocity: tuple[float, float] = (0.0, 0.25)
    t_start: float = 4.0
    t_end: float = 16.0

    def center_at(self, t: float | np.ndarray) -> np.ndarray:
        """Centre (2,) or (n, 2) of the box at time(s) ``t`` [s]."""
        tau = np.clip(np.asarray(t, dtype=float) - self.t_start, 0.0, self.t_end - self.t_start)
        return np.asarray(self.start) + np.multiply.outer(tau, np.asarray(self.velocity))

    def box_at(self, t: float) -> Box:
        c = self.center_at(t)
        hx, hy = self.size[0] / 2, self.size[1] / 2
        return Box(c[0] - hx, c[0] + hx, c[1] - hy, c[1] + hy)


@dataclass(frozen=True)
class Map:
    """One task: the arena, its obstacles, the goal, where demonstrations start, and the robot that runs it."""

    name: str
    arena_size: tuple[float, float]
    wall_thickness: float
    wall_height: float
    boxes: tuple[Box, ...]
    goal: np.ndarray
    start_region: Box
    robot: Robot
    sensor: Sensor
    time_step: float
    command_rate: float
    goal_tolerance: float
    time_limit: float
    demo: Demonstration
    moving_obstacle: MovingObstacle | None = None
    source: str = ""
    #: How the simulator drives the robot: "velocity" or "wheels" (:mod:`lfd.world.sim`).
    drive: str = "velocity"

    @property
    def walls(self) -> tuple[Box, ...]:
        """The four walls as boxes just outside the arena."""
        w, h = self.arena_size
        t = self.wall_thickness
        return (
            Box(-t, w + t, -t, 0.0, self.wall_height),
            Box(-t, w + t, h, h + t, self.wall_height),
            Box(-t, 0.0, 0.0, h, self.wall_height),
            Box(w, w + t, 0.0, h, self.wall_height),
        )

    def clearance(self, points: np.ndarray, boxes: tuple[Box, ...] | None = None) -> np.ndarray:
        """Signed distance (n,) [m] from points (n, 2) to the nearest obstacle or wall (negative inside one).

        ``boxes`` replaces the map's obstacles (e.g. to add a moving obstacle at some instant).
        """
        p = np.atleast_2d(np.asarray(points, dtype=float))
        w, h = self.arena_size
        # Inside the arena the walls' distance is the distance to the nearest side.
        walls = np.minimum.reduce([p[:, 0], w - p[:, 0], p[:, 1], h - p[:, 1]])
        obstacles = self.boxes if boxes is None else boxes
        if not obstacles:
            return walls
        d_boxes = np.min([b.signed_distance(p) for b in obstacles], axis=0)
        return np.minimum(walls, d_boxes)

    def is_free(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether a disc of radius ``margin`` [m] at each point (n, 2) is clear of obstacles and walls."""
        return self.clearance(points) > margin

    def occupancy_grid(self, resolution: float, inflation: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Occupancy of cell centres, inflated by ``inflation`` [m].

        Returns
        -------
        grid : ndarray of bool, shape (ny, nx)
            True where a disc of radius ``inflation`` at the cell centre touches an obstacle or wall.
        origin : ndarray, shape (2,)
            World position [m] of the centre of cell (0, 0); cell (i, j) is at origin + resolution * (j, i).
        """
        centres, origin, shape = self.grid_centres(resolution)
        occupied = self.clearance(centres) <= inflation
        return occupied.reshape(shape), origin

    def grid_centres(self, resolution: float) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
        """Cell centres (ny*nx, 2) of a grid over the arena, its origin (2,) and shape (ny, nx)."""
        if resolution <= 0:
            raise ValueError(f"grid resolution must be positive, got {resolution}")
        w, h = self.arena_size
        nx, ny = int(round(w / resolution)), int(round(h / resolution))
        origin = np.array([resolution / 2, resolution / 2])
        xs = origin[0] + resolution * np.arange(nx)
        ys = origin[1] + resolution * np.arange(ny)
        gx, gy = np.meshgrid(xs, ys)
        return np.column_stack([gx.ravel(), gy.ravel()]), origin, (ny, nx)


def available_maps(params_dir: str | os.PathLike | None = None) -> list[str]:
    """Names of the map files in ``params/`` (files with an ``obstacles`` section)."""
    d = Path(params_dir or PARAMS_DIR)
    names = []
    for f in sorted(d.glob("*.yaml")):
        try:
            data = load_yaml(f)
        except LfdFileError:
            continue
        if (
            isinstance(data, dict)
            and ("extends" in data or ("obstacles" in data and "arena" in data))
            and "family" not in data
        ):
            names.append(f.stem)
    return names


# ---------------------------------------------------------------------------------------------------------------
# Loading and validation

_TOP_KEYS = {
    "name",
    "arena",
    "obstacles",
    "goal",
    "start_region",
    "robot",
    "sensor",
    "simulation",
    "demonstration",
    "moving_obstacle",
}
_REQUIRED_TOP = {"arena", "obstacles", "goal", "start_region"}


class _Reader:
    """Reads typed fields out of nested dicts, with errors that name the file and the dotted field."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, field: str, message: str) -> MapError:
        return MapError(f"{self.source}: field {field!r}: {message}")

    def section(self, data: dict, key: str, allowed: set[str], required: set[str], prefix: str = "") -> dict:
        field = f"{prefix}{key}"
        value = data.get(key, {}) if key not in required else data.get(key)
        if value is None:
            if key in required:
                raise self.fail(field, "missing")
            value = {}
        if not isinstance(value, dict):
            raise self.fail(field, f"must be a mapping, got {type(value).__name__}")
        self.check_keys(value, allowed, field)
        return value

    def check_keys(self, value: dict, allowed: set[str], field: str) -> None:
        unknown = sorted(set(map(str, value)) - allowed)
        if unknown:
            raise self.fail(
                f"{field}.{unknown[0]}" if field else unknown[0], f"unknown key (known: {', '.join(sorted(allowed))})"
            )

    def number(
        self,
        data: dict,
        key: str,
        field: str,
        default=None,
        *,
        positive=False,
        nonnegative=False,
        integer=False,
        maximum: float | None = None,
        limit: tuple[float, str, str] | None = None,
    ) -> float:
        """A number field; ``limit`` is ``(largest value, unit, what it bounds)`` of a physical quantity (its
        message says the allowed range)."""
        if limit is not None:
            maximum = limit[0]
        if key not in data:
            if default is None:
                raise self.fail(field, "missing")
            return default
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(field, f"must be a number, got {value!r}")
        if integer and int(value) != value:
            raise self.fail(field, f"must be a whole number, got {value!r}")
        if not math.isfinite(value):
            raise self.fail(field, f"must be finite, got {value!r}")
        if positive and value <= 0:
            raise self.fail(field, f"must be positive, got {value!r}")
        if nonnegative and value < 0:
            raise self.fail(field, f"must not be negative, got {value!r}")
        if maximum is not None and value > maximum:
            if limit is not None:
                low = "(0" if positive else "[0" if nonnegative else "(-inf"
                raise self.fail(
                    field,
                    f"{value!r} is above the limit of {maximum:g} {limit[1]} "
                    f"(allowed: {low}, {maximum:g}] {limit[1]}: {limit[2]})",
                )
            raise self.fail(field, f"{value!r} is above the limit of {maximum:g}")
        return int(value) if integer else float(value)

    def vector(
        self,
        data: dict,
        key: str,
        field: str,
        length: int,
        default=None,
        *,
        nonnegative=False,
        ordered=False,
        maximum: float | None = None,
    ) -> tuple[float, ...]:
        if key not in data:
            if default is None:
                raise self.fail(field, "missing")
            return tuple(default)
        value = data[key]
        if not isinstance(value, (list, tuple)) or len(value) != length:
            raise self.fail(field, f"must be a list of {length} numbers, got {value!r}")
        out = tuple(
            self.number({"v": v}, "v", f"{field}[{i}]", nonnegative=nonnegative, maximum=maximum)
            for i, v in enumerate(value)
        )
        if ordered and any(b < a for a, b in zip(out, out[1:])):
            raise self.fail(field, f"must be a [min, max] range, got {list(out)}")
        return out

    def pair(self, data: dict, key: str, field: str, default=None, **checks) -> tuple[float, float]:
        """:meth:`vector` of two numbers (typed as a pair)."""
        a, b = self.vector(data, key, field, 2, default, **checks)
        return a, b

    def box(self, data, field: str, *, with_height: bool) -> Box:
        if not isinstance(data, dict):
            raise self.fail(field, f"must be a mapping with xmin, xmax, ymin, ymax, got {data!r}")
        keys = {"xmin", "xmax", "ymin", "ymax"} | ({"height", "yaw"} if with_height else set())
        self.check_keys(data, keys, field)
        vals = {k: self.number(data, k, f"{field}.{k}") for k in ("xmin", "xmax", "ymin", "ymax")}
        for lo, hi in (("xmin", "xmax"), ("ymin", "ymax")):
            if vals[hi] <= vals[lo]:
                raise self.fail(f"{field}.{hi}", f"size must be positive: {hi}={vals[hi]} <= {lo}={vals[lo]}")
        height = self.number(data, "height", f"{field}.height", 0.5, positive=True) if with_height else 0.5
        yaw = self.number(data, "yaw", f"{field}.yaw", 0.0) if with_height else 0.0
        return Box(vals["xmin"], vals["xmax"], vals["ymin"], vals["ymax"], height, yaw)


def map_candidates(name: str, params_dir: str | os.PathLike | None = None) -> list[Path]:
    """Where a plain map name is looked for, in order: ``params/<name>.yaml`` of the repository (or
    ``params_dir``), then ``params/<name>.yaml`` and ``<name>.yaml`` in the working folder (a user's own maps)."""
    first = Path(params_dir or PARAMS_DIR) / f"{name}.yaml"
    local = [Path("params") / f"{name}.yaml", Path(f"{name}.yaml")]
    return [first, *(c for c in local if c.resolve() != first.resolve())]


def resolve_map(name_or_path: str | os.PathLike, params_dir: str | os.PathLike | None) -> Path:
    """The file of a map name or path (:func:`map_candidates` for a name); a name found nowhere is a
    :class:`MapError` listing where it was looked for."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.is_file():
        return p
    if not str(name_or_path) or "/" in str(name_or_path) or str(name_or_path).startswith("."):
        raise MapError(f"map name {str(name_or_path)!r} is neither a file nor a plain map name")
    candidates = map_candidates(str(name_or_path), params_dir)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    known = ", ".join(available_maps(params_dir)) or "none"
    raise MapError(
        f"map {str(name_or_path)!r}: no such map file (looked for {', '.join(map(str, candidates))}; "
        f"maps in params/: {known}); give a map name or the path of a map YAML file"
    )


def load_map(name_or_path: str | os.PathLike, params_dir: str | os.PathLike | None = None) -> Map:
    """Load and validate a map.

    Parameters
    ----------
    name_or_path : str or path
        A map name (``task1`` reads ``params/task1.yaml``) or the path of a YAML file.
    params_dir : path, optional
        Where map names are looked up; defaults to the repository's ``params/``.

    Raises
    ------
    MapError
        With one line naming the file and the field: unknown keys, missing fields, non-positive sizes,
        a goal or start region inside an obstacle, a start region outside the arena, ...
    """
    path = resolve_map(name_or_path, params_dir)
    source = str(path)
    if not path.exists():
        known = ", ".join(available_maps(params_dir)) or "none"
        raise MapError(f"{source}: no such map file (maps in params/: {known})")
    return map_from_dict(read_map_data(path, params_dir), source, default_name=path.stem)


def map_reference(m: Map) -> str:
    """How a file records the map it was made on, so that ``load_map`` of it gives the map back on any machine: the
    map's name where that name loads the same file from the project's ``params/`` with the same sensor (a run
    folder, or a published one, then reads in another clone), else the absolute path of the map's file; a map not
    read from a file (a family's layout, one made in code) as its ``source`` says."""
    source = Path(m.source) if m.source else None
    if source is None or not source.is_file():
        return m.source
    try:
        same = resolve_map(m.name, None).resolve() == source.resolve()
    except MapError:
        same = False
    return m.name if same and load_map(m.name).sensor == m.sensor else str(source.resolve())


def with_sensor(m: Map, kind: str) -> Map:
    """``m`` with the sensor model ``kind`` of :data:`SENSOR_KINDS` (all its defaults) in place of its own; the
    name stays, so a model fitted on ``m``'s demonstrations runs on it unchecked. The robot's geometry and every
    other field are ``m``'s."""
    if kind not in SENSOR_KINDS:
        raise ValueError(f"unknown sensor kind {kind!r}; choose from {', '.join(map(repr, SENSOR_KINDS))}")
    return replace(m, sensor=Sensor(kind=kind, **SENSOR_KINDS[kind]))


def read_map_data(path: Path, params_dir: str | os.PathLike | None = None, _seen: tuple[Path, ...] = ()) -> dict:
    """The fields of a map file, with those of the map it ``extends`` underneath.

    A map file may begin with ``extends: task1`` (a map name, or a path relative to the file's folder): it then
    holds only what differs from that map, e.g. ``sensor: {kind: lidar}``. Sections (mappings) are merged key by
    key, except a ``sensor`` section that names a ``kind``, which replaces the base's (another sensor model: none
    of the base sensor's values apply); anything else (a list of obstacles, a goal) replaces the base's; the name
    defaults to the file's own.
    """
    try:
        data = load_yaml(path)
    except LfdFileError as exc:
        raise MapError(str(exc)) from None
    if not isinstance(data, dict) or "extends" not in data:
        return data
    base_name = data.pop("extends")
    if not isinstance(base_name, str) or not base_name:
        raise MapError(f"{path}: field 'extends': must name a map or a map file, got {base_name!r}")
    local = path.parent / base_name
    base_path = local if local.suffix in (".yaml", ".yml") and local.is_file() else resolve_map(base_name, params_dir)
    if base_path.resolve() in _seen or base_path.resolve() == path.resolve():
        raise MapError(f"{path}: field 'extends': {base_name!r} extends this file again (a circle)")
    base = read_map_data(base_path, params_dir, (*_seen, path.resolve()))
    if not isinstance(base, dict):
        raise MapError(f"{path}: field 'extends': {base_path} does not hold a mapping of fields")
    merged = {k: v for k, v in base.items() if k != "name"}
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict) and not (key == "sensor" and "kind" in value):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


def map_from_dict(data, source: str, default_name: str = "map") -> Map:
    """Validate the fields of a map (what a map file holds, as a dict) and build the :class:`Map`.

    ``source`` names the data in error messages (a file path, or e.g. ``family.yaml, layout 3``).
    """
    if not isinstance(data, dict):
        raise MapError(f"{source}: must hold a mapping of fields, got {type(data).__name__}")
    r = _Reader(source)
    r.check_keys(data, _TOP_KEYS, "")
    for key in sorted(_REQUIRED_TOP):
        if key not in data:
            raise r.fail(key, "missing")

    name = data.get("name", default_name)
    if not isinstance(name, str) or not name or "/" in name:
        raise r.fail("name", f"must be a plain name, got {name!r}")

    arena = r.section(data, "arena", {"width", "height", "wall_thickness", "wall_height"}, {"arena"})
    width = r.number(arena, "width", "arena.width", positive=True)
    height = r.number(arena, "height", "arena.height", positive=True)
    wall_thickness = r.number(arena, "wall_thickness", "arena.wall_thickness", 0.1, positive=True)
    wall_height = r.number(arena, "wall_height", "arena.wall_height", 0.5, positive=True)

    obstacles = data["obstacles"]
    if obstacles is None:
        obstacles = []
    if not isinstance(obstacles, list):
        raise r.fail("obstacles", f"must be a list of boxes, got {type(obstacles).__name__}")
    boxes = tuple(r.box(b, f"obstacles[{i}]", with_height=True) for i, b in enumerate(obstacles))
    for i, b in enumerate(boxes):
        xmin, xmax, ymin, ymax = b.bounds
        if xmax <= 0 or xmin >= width or ymax <= 0 or ymin >= height:
            raise r.fail(f"obstacles[{i}]", f"lies outside the {width} x {height} m arena")

    goal = np.array(r.vector(data, "goal", "goal", 2))
    start_region = r.box(data["start_region"], "start_region", with_height=False)

    rob = r.section(data, "robot", {f.name for f in fields(Robot)}, set())
    robot = Robot(
        **{
            f.name: r.number(rob, f.name, f"robot.{f.name}", f.default, positive=True, limit=ROBOT_LIMITS[f.name])
            for f in fields(Robot)
        }
    )
    if robot.wheel_separation >= 2 * robot.radius:
        raise r.fail(
            "robot.wheel_separation", f"{robot.wheel_separation} m does not fit in a base of radius {robot.radius} m"
        )

    sen = r.section(data, "sensor", {f.name for f in fields(Sensor)}, set())
    kind = sen.get("kind", Sensor.kind)
    if kind not in SENSOR_KINDS:
        raise r.fail("sensor.kind", f"must be one of {', '.join(map(repr, SENSOR_KINDS))}, got {kind!r}")
    base = Sensor(kind=kind, **SENSOR_KINDS[kind])
    full_circle = sen.get("full_circle", base.full_circle)
    if not isinstance(full_circle, bool):
        raise r.fail("sensor.full_circle", f"must be true or false, got {full_circle!r}")
    sensor = Sensor(
        fov=r.number(sen, "fov", "sensor.fov", base.fov, positive=True),
        range_min=r.number(
            sen, "range_min", "sensor.range_min", base.range_min, nonnegative=True, limit=SENSOR_LIMITS["range_min"]
        ),
        range_max=r.number(
            sen, "range_max", "sensor.range_max", base.range_max, positive=True, limit=SENSOR_LIMITS["range_max"]
        ),
        n_rays=int(
            r.number(sen, "n_rays", "sensor.n_rays", base.n_rays, positive=True, integer=True, maximum=MAX_RAYS)
        ),
        full_circle=full_circle,
        rate=r.number(sen, "rate", "sensor.rate", base.rate, positive=True, limit=SENSOR_LIMITS["rate"]),
        height=r.number(sen, "height", "sensor.height", base.height, positive=True, limit=SENSOR_LIMITS["height"]),
        kind=kind,
    )
    if sensor.fov > 2 * math.pi:
        raise r.fail("sensor.fov", f"must be at most 2*pi rad, got {sensor.fov}")
    if sensor.range_max <= sensor.range_min:
        raise r.fail("sensor.range_max", f"must exceed range_min={sensor.range_min}, got {sensor.range_max}")

    sim = r.section(data, "simulation", {"time_step", "command_rate", "goal_tolerance", "time_limit", "drive"}, set())
    drive = sim.get("drive", "velocity")
    if drive not in DRIVES:
        raise r.fail("simulation.drive", f"must be one of {', '.join(repr(d) for d in DRIVES)}, got {drive!r}")
    time_step = r.number(sim, "time_step", "simulation.time_step", 0.01, positive=True)
    command_rate = r.number(sim, "command_rate", "simulation.command_rate", 20.0, positive=True)
    goal_tolerance = r.number(sim, "goal_tolerance", "simulation.goal_tolerance", 0.15, positive=True)
    time_limit = r.number(sim, "time_limit", "simulation.time_limit", 60.0, positive=True)
    if time_limit / time_step > MAX_STEPS:
        raise r.fail(
            "simulation.time_step",
            f"time_limit {time_limit} s / time_step {time_step} s is "
            f"{time_limit / time_step:.3g} physics steps a run, above the limit "
            f"of {MAX_STEPS:g}",
        )
    for rate, field in ((command_rate, "simulation.command_rate"), (sensor.rate, "sensor.rate")):
        steps = 1.0 / (rate * time_step)
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
            raise r.fail(field, f"period 1/{rate} s is not a whole number of time steps of {time_step} s")

    dem = r.section(data, "demonstration", {f.name for f in fields(Demonstration)}, set())
    demo = Demonstration(
        idle_before=r.pair(
            dem,
            "idle_before",
            "demonstration.idle_before",
            Demonstration.idle_before,
            nonnegative=True,
            ordered=True,
            maximum=MAX_IDLE,
        ),
        idle_after=r.pair(
            dem,
            "idle_after",
            "demonstration.idle_after",
            Demonstration.idle_after,
            nonnegative=True,
            ordered=True,
            maximum=MAX_IDLE,
        ),
        odometry_noise=r.number(dem, "odometry_noise", "demonstration.odometry_noise", 0.0, nonnegative=True),
        depth_noise=r.number(dem, "depth_noise", "demonstration.depth_noise", 0.0, nonnegative=True),
        grid_resolution=r.number(dem, "grid_resolution", "demonstration.grid_resolution", 0.05, positive=True),
        cost_decay=r.number(dem, "cost_decay", "demonstration.cost_decay", 0.4, positive=True),
        cost_weight=r.number(dem, "cost_weight", "demonstration.cost_weight", 5.0, nonnegative=True),
    )
    if demo.grid_resolution > robot.radius:
        raise r.fail(
            "demonstration.grid_resolution",
            f"{demo.grid_resolution:g} m cells are coarser than the robot radius {robot.radius:g} m: the "
            f"demonstrator's planner inflates the obstacles by the radius and a cell, and would find no way "
            f"(allowed: (0, {robot.radius:g}] m)",
        )
    cells = (width / demo.grid_resolution) * (height / demo.grid_resolution)  # float: never overflows
    if cells > MAX_GRID_CELLS:
        raise r.fail(
            "demonstration.grid_resolution",
            f"{demo.grid_resolution} m cells over the {width} x {height} m arena make {cells:.3g} cells, "
            f"above the limit of {MAX_GRID_CELLS:g} (use cells of at least "
            f"{math.sqrt(width * height / MAX_GRID_CELLS):.3g} m)",
        )

    moving = None
    if data.get("moving_obstacle") is not None:
        mov = r.section(data, "moving_obstacle", {f.name for f in fields(MovingObstacle)}, set())
        moving = MovingObstacle(
            size=r.pair(mov, "size", "moving_obstacle.size", MovingObstacle.size),
            start=r.pair(mov, "start", "moving_obstacle.start", MovingObstacle.start),
            velocity=r.pair(mov, "velocity", "moving_obstacle.velocity", MovingObstacle.velocity),
            t_start=r.number(mov, "t_start", "moving_obstacle.t_start", MovingObstacle.t_start, nonnegative=True),
            t_end=r.number(mov, "t_end", "moving_obstacle.t_end", MovingObstacle.t_end, nonnegative=True),
        )
        if min(moving.size) <= 0:
            raise r.fail("moving_obstacle.size", f"must be positive, got {list(moving.size)}")
        if moving.t_end < moving.t_start:
            raise r.fail("moving_obstacle.t_end", f"must not precede t_start={moving.t_start}")
        for field, at in (("moving_obstacle.start", moving.t_start), ("moving_obstacle.t_end", moving.t_end)):
            c = moving.center_at(at)
            if not (0 < c[0] < width and 0 < c[1] < height):
                raise r.fail(
                    field,
                    f"the box's centre at t = {at:g} s, ({c[0]:.3g}, {c[1]:.3g}), lies outside "
                    f"the {width} x {height} m arena",
                )
    if moving is not None:
        parked = moving.box_at(moving.t_end)
        gap = float(parked.signed_distance(goal)[0])
        if gap < robot.radius:
            raise r.fail(
                "moving_obstacle",
                f"parks at t_end = {moving.t_end:g} s on "
                f"[{parked.xmin:.3g}, {parked.xmax:.3g}] x [{parked.ymin:.3g}, "
                f"{parked.ymax:.3g}], within the robot radius {robot.radius} m of the "
                f"goal {goal.tolist()}: no run could ever reach it",
            )

    m = Map(
        name=name,
        arena_size=(width, height),
        wall_thickness=wall_thickness,
        wall_height=wall_height,
        boxes=boxes,
        goal=goal,
        start_region=start_region,
        robot=robot,
        sensor=sensor,
        time_step=time_step,
        command_rate=command_rate,
        goal_tolerance=goal_tolerance,
        time_limit=time_limit,
        demo=demo,
        moving_obstacle=moving,
        source=source,
        drive=drive,
    )

    # Geometry: the goal and the whole start region must be reachable poses for the robot.
    if not m.is_free(goal, robot.radius)[0]:
        where = (
            "outside the arena"
            if not (0 < goal[0] < width and 0 < goal[1] < height)
            else "inside an obstacle or closer than the robot radius to one"
        )
        raise r.fail("goal", f"{goal.tolist()} is {where}")
    sr = start_region
    if (
        sr.xmin < robot.radius
        or sr.ymin < robot.radius
        or sr.xmax > width - robot.radius
        or sr.ymax > height - robot.radius
    ):
        raise r.fail(
            "start_region",
            f"[{sr.xmin}, {sr.xmax}] x [{sr.ymin}, {sr.ymax}] is not inside the "
            f"{width} x {height} m arena (less the robot radius {robot.radius} m)",
        )
    for i, b in enumerate(boxes):
        xmin, xmax, ymin, ymax = b.bounds
        if (
            xmin - robot.radius < sr.xmax
            and sr.xmin < xmax + robot.radius
            and ymin - robot.radius < sr.ymax
            and sr.ymin < ymax + robot.radius
        ):
            raise r.fail("start_region", f"overlaps obstacles[{i}] (grown by the robot radius {robot.radius} m)")
    return m
