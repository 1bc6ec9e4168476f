"""The robot policy interface, and the parts lfd's policies share.

:class:`Policy` is what the rollout engine and anything else that drives robots call: ``reset`` for n robots, then
every command period ``commands`` with an :class:`Observation` of them, giving (v, ω) per robot. A policy keeps
what it carries from one period to the next (a phase, remembered scan points) per robot, so the batched engine and
a node driving one robot make the same call, and a row's command is the one that robot would get alone.

:class:`UnicyclePolicy` is the shared part of the time-driven, state-driven and stable policies: a goal, a frozen
settings object (the robot's :class:`Limits`, gains, margins; defaults and checks in the settings class), the
unicycle mapping, and :meth:`UnicyclePolicy.for_map`.
"""

from __future__ import annotations

import abc
import functools
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar

import numpy as np

from lfd.policies.guard import Guard, SensedGuard
from lfd.policies.modulation import modulate_planar
from lfd.policies.unicycle import Fusion, fcos, fsin, unicycle_command, unicycle_one
from lfd.world.perception.tracking import Tracks

_FLOAT = np.dtype(float)


def _floats(a) -> bool:
    """Whether ``a`` is a plain ndarray of native float64 (the dtype of most arrays is that very object)."""
    return type(a) is np.ndarray and (a.dtype is _FLOAT or a.dtype == _FLOAT)


#: The one robot of :meth:`Policy.command`.
ROBOT_0 = np.zeros(1, dtype=int)
ROBOT_0.setflags(write=False)


@dataclass(frozen=True, eq=False)
class Observation:
    """What n robots sense at one command step: the input of :meth:`Policy.commands`.

    Attributes
    ----------
    t : float
        Time [s] since the start of the episode (one clock for all robots).
    odometry : ndarray (n, 5)
        x, y [m], theta [rad], v [m/s], ω [rad/s] as sensed; a row (5,) is one robot.
    obstacle_distance : ndarray (n,)
        Shortest depth range [m], ``inf`` for nothing sensed; one value is every robot's.
    obstacle_bearing : ndarray (n,)
        Its bearing [rad, robot frame]; one value is every robot's.
    robots : ndarray (n,) of int
        Which robots of the last :meth:`Policy.reset` the rows are; default all of them, in order. The rollout
        engine passes the robots still running, so each keeps its own state while others leave the batch.
    tracks : lfd.world.perception.tracking.Tracks, optional
        The moving obstacles tracked from the scan (or, for studies, the map's), one row per robot; None: none.
    scan : ndarray (n, n_rays), optional
        The last depth scan [m] (clipped to the sensor's range), at ray angles ``scan_angles`` (n_rays,) [rad,
        robot frame]; None: only the nearest reading above.
    unexplained : ndarray of bool (n, n_rays), optional
        Which readings of ``scan`` the known static map does not explain (something that may move: the tracker's,
        :meth:`lfd.world.perception.tracking.Tracker.unexplained`); None: not known.
    """

    t: float
    odometry: np.ndarray
    obstacle_distance: Any = math.inf
    obstacle_bearing: Any = 0.0
    robots: Any = None
    tracks: Tracks | None = None
    scan: Any = None
    scan_angles: Any = None
    unexplained: Any = None

    def __post_init__(self):
        # Arrays of the right type and shape are taken as they are (the batched engine gives those every
        # period); anything else is converted and checked.
        t = float(self.t)
        if not math.isfinite(t):
            raise ValueError(f"observation time must be a finite number of seconds, got {self.t!r}")
        odo = self.odometry
        if not (_floats(odo) and odo.ndim == 2 and odo.shape[1] == 5):
            odo = np.asarray(odo, dtype=float)
            if odo.ndim == 1:
                odo = odo.reshape(1, -1)
            if odo.ndim != 2 or odo.shape[1] != 5:
                raise ValueError(
                    f"odometry must be rows (n, 5) of x, y, theta, v, omega, got shape {np.shape(self.odometry)}"
                )
        n = len(odo)
        set_ = object.__setattr__
        set_(self, "t", t)
        set_(self, "odometry", odo)
        for name in ("obstacle_distance", "obstacle_bearing"):
            value = getattr(self, name)
            if _floats(value) and value.shape == (n,):
                continue
            value = np.asarray(value, dtype=float)
            if value.shape not in ((), (1,), (n,)):
                raise ValueError(f"{name} must be one value or one per robot ({n},), got shape {value.shape}")
            set_(self, name, np.broadcast_to(value, (n,)))
        robots = self.robots
        if type(robots) is not np.ndarray:
            robots = np.arange(n) if robots is None else np.asarray(robots)
        if robots.shape != (n,) or (n and robots.dtype.kind not in "iu"):
            raise ValueError(f"robots must be {n} robot indices (one per odometry row), got {self.robots!r}")
        set_(self, "robots", robots)
        if self.tracks is not None and (not isinstance(self.tracks, Tracks) or self.tracks.n != n):
            raise ValueError(f"tracks must be lfd Tracks with one row per robot ({n}), got {self.tracks!r}")
        if self.scan is not None:
            scan = self.scan
            if not _floats(scan):
                scan = np.asarray(scan, dtype=float)
            scan = scan.reshape(1, -1) if scan.ndim == 1 and n == 1 else scan
            angles = self.scan_angles
            if not (_floats(angles) and angles.ndim == 1):
                angles = np.asarray(angles, dtype=float).reshape(-1)
            if scan.ndim != 2 or len(scan) != n or scan.shape[1] != len(angles):
                raise ValueError(
                    f"scan must be ranges (n={n}, n_rays) with scan_angles (n_rays,), got shapes "
                    f"{np.shape(self.scan)} and {np.shape(self.scan_angles)}"
                )
            set_(self, "scan", scan)
            set_(self, "scan_angles", angles)
            mask = self.unexplained
            if mask is not None:
                if type(mask) is not np.ndarray or mask.shape != scan.shape:
                    mask = np.asarray(mask).reshape(scan.shape) if np.size(mask) == scan.size else None
                if mask is None or mask.dtype != bool:
                    raise ValueError(
                        f"unexplained must be booleans shaped like the scan {scan.shape}, got {self.unexplained!r}"
                    )
                set_(self, "unexplained", mask)
        elif self.unexplained is not None:
            raise ValueError("unexplained needs the scan it marks")

    @property
    def n(self) -> int:
        """Number of robots (rows)."""
        return len(self.odometry)


def robot_count(robots) -> int:
    """How many robots ``reset`` starts: a count, or start poses (3,) for one robot or (n, 3)."""
    if isinstance(robots, (int, np.integer)) and not isinstance(robots, bool):
        if robots < 0:
            raise ValueError(f"reset needs a number of robots >= 0, got {robots}")
        return int(robots)
    shape = np.shape(robots)
    if shape == (3,):
        return 1
    if len(shape) == 2 and shape[1] == 3:
        return shape[0]
    raise ValueError(f"reset takes a number of robots or start poses (n, 3), got {robots!r}")


#: Number types a one-robot command takes on its float path (anything else goes through :class:`Observation`).
_NUMBERS = (float, int, np.float64, np.float32, np.int64, np.int32)


def one_robot(n_robots: int, t, odometry, obstacle_distance, obstacle_bearing):
    """The floats ``(t, (x, y, theta, v, omega), distance, bearing)`` of one robot's observation, or None when
    the general path must take it: robot 0 missing, inputs other than plain numbers and an odometry row (5,) of
    floats, a time, odometry or bearing not finite, a NaN distance. That path checks them and says what is wrong.
    """
    if n_robots < 1:
        return None
    if type(t) not in _NUMBERS or type(obstacle_distance) not in _NUMBERS or type(obstacle_bearing) not in _NUMBERS:
        return None
    if type(odometry) is np.ndarray:
        if odometry.shape != (5,) or odometry.dtype != np.float64:
            return None
        odo = odometry.tolist()
    elif type(odometry) in (list, tuple) and len(odometry) == 5 and all(type(x) in _NUMBERS for x in odometry):
        odo = [float(x) for x in odometry]
    else:
        return None
    t, d, b = float(t), float(obstacle_distance), float(obstacle_bearing)
    # inf − inf is NaN: one sum tells every value finite (a finite sum that overflows takes the general path too)
    if not (math.isfinite(t + b + odo[0] + odo[1] + odo[2] + odo[3] + odo[4]) and not math.isnan(d)):
        return None
    return t, odo, d, b


def first_row(info: dict) -> dict:
    """One robot's ``last_`` (floats, bools, tuples) from a batch's (arrays with one row per robot)."""
    out = {}
    for key, value in info.items():
        row = np.asarray(value)[0]
        out[key] = tuple(row.tolist()) if row.ndim else (bool(row) if row.dtype == bool else float(row))
    return out


class Policy(abc.ABC):
    """The interface of every robot policy: (v, ω) for n robots at once, one command each per period.

    Attributes
    ----------
    n_robots : int
        Robots of the last :meth:`reset`.
    last_ : dict
        What the last :meth:`commands` were made of: arrays with one row per robot of that observation (after
        :meth:`command`, that robot's values). Its ``"phase"`` [s] is the time each command was made for, which
        rollout traces record; a policy without one leaves it out (the traces then record the clock).
    """

    n_robots: int = 0
    last_: dict

    def reset(self, robots=1) -> None:
        """Start an episode for ``robots`` (a count, or start poses (n, 3)): every robot's state afresh."""
        self.n_robots = robot_count(robots)
        self.last_ = {}

    @abc.abstractmethod
    def commands(self, observation: Observation) -> tuple[np.ndarray, np.ndarray]:
        """Linear speed v [m/s] and angular rate ω [rad/s], arrays (n,), for the n robots of ``observation``."""

    def command(
        self, t: float, odometry, obstacle_distance: float = math.inf, obstacle_bearing: float = 0.0
    ) -> tuple[float, float]:
        """(v [m/s], ω [rad/s]) of one robot (robot 0 of the last :meth:`reset`): :meth:`commands` of an
        observation of one row, ``odometry`` (5,) as in :class:`Observation`."""
        v, w = self.commands(Observation(t, odometry, obstacle_distance, obstacle_bearing, robots=ROBOT_0))
        self.last_ = first_row(self.last_)
        return float(v[0]), float(w[0])

    def robot_rows(self, observation: Observation) -> np.ndarray:
        """``observation.robots``, checked against the robots of the last :meth:`reset`."""
        robots = observation.robots
        # (the engine passes the same robots period after period)
        key = (self.n_robots, robots.dtype.str, len(robots), robots.tobytes())
        if getattr(self, "_rows_checked", None) != key:
            if len(robots) and (robots.min() < 0 or robots.max() >= self.n_robots):
                raise ValueError(
                    f"observation robots {robots.tolist()} are not among the {self.n_robots} robots of the last reset"
                )
            self._rows_checked = key
        return robots


# ---------------------------------------------------------------------------------------------------------------
# Settings


def check_fields(settings, *, positive=(), non_negative=(), finite=()) -> None:
    """Raise a one-line ValueError naming the first field of ``settings`` that is not a number of its kind."""
    kind = type(settings).__name__
    for names, ok, what in (
        (positive, lambda x: x > 0, "a positive number"),
        (non_negative, lambda x: x >= 0, "a number >= 0"),
        (finite, lambda x: True, "a finite number"),
    ):
        for name in names:
            value = getattr(settings, name)
            number = isinstance(value, numbers.Real) and not isinstance(value, bool)
            if not (number and math.isfinite(value) and ok(value)):
                raise ValueError(f"{kind}.{name} must be {what}, got {value!r}")


def check_choice(settings, name: str, choices: Sequence[str]) -> None:
    value = getattr(settings, name)
    if value not in choices:
        raise ValueError(
            f"{type(settings).__name__}.{name} must be one of {', '.join(map(repr, choices))}, got {value!r}"
        )


def check_names(settings, name: str, known: Sequence[str]) -> None:
    """A non-empty tuple of names among ``known`` (a list given is stored as a tuple)."""
    value = getattr(settings, name)
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise ValueError(f"{type(settings).__name__}.{name} must be a sequence of names, got {value!r}")
    value = tuple(value)
    bad = [v for v in value if v not in known]
    if bad or not value:
        raise ValueError(
            f"{type(settings).__name__}.{name} must be among {', '.join(map(repr, known))}, got {bad or list(value)}"
        )
    object.__setattr__(settings, name, value)


@dataclass(frozen=True)
class Limits:
    """The robot's command period [s] and speed limits: v in [0, v_max] [m/s], |ω| <= omega_max [rad/s]."""

    command_period: float = 0.05
    v_max: float = 0.7
    omega_max: float = math.pi

    def __post_init__(self):
        check_fields(self, positive=("command_period", "v_max", "omega_max"))

    @classmethod
    def of(cls, map) -> Limits:
        """The command period and robot limits of ``map`` (an :class:`lfd.world.maps.Map`)."""
        return cls(1.0 / map.command_rate, map.robot.v_max, map.robot.omega_max)


# ---------------------------------------------------------------------------------------------------------------
# The shared policy


class UnicyclePolicy(Policy):
    """A policy that drives a unicycle to a goal: the goal (2,) [m], ``settings`` (an instance of the subclass's
    ``Settings``, with the robot's ``limits`` and the heading gain ``k_heading``) and the unicycle mapping."""

    Settings: ClassVar[type]

    def __init__(self, goal, settings):
        self.goal = np.asarray(goal, dtype=float)
        if self.goal.shape != (2,) or not np.all(np.isfinite(self.goal)):
            raise ValueError(f"goal must be a finite (x, y) [m], got {np.asarray(goal).tolist()}")
        if not isinstance(settings, self.Settings):
            raise ValueError(f"{type(self).__name__} takes {self.Settings.__name__}, got {type(settings).__name__}")
        self.settings = settings
        guard = getattr(settings, "guard", None)
        self._guard = SensedGuard(guard if isinstance(guard, Guard) else Guard(enabled=False))

    def reset(self, robots=1) -> None:
        """Start an episode for ``robots`` (a count, or start poses (n, 3)): the guard's memory afresh too."""
        super().reset(robots)
        self._guard.reset(self.n_robots)

    def modulated(self, observation: Observation, u) -> np.ndarray:
        """The planar velocities u (n, 2) [m/s] modulated by each robot's nearest sensed point when the settings'
        guard asks for it (:attr:`lfd.policies.guard.Guard.modulation`): Γ = 1 at ``modulation_gap`` from the
        body, nothing beyond ``modulation_cutoff``."""
        g = self._guard.guard
        if not (g.enabled and g.modulation) or len(u) == 0:
            return u
        d, normal = self._guard.nearest(observation.t, observation.robots, observation.odometry, **_sensed(observation))
        gamma = d / (g.radius + g.modulation_gap)
        finite = np.isfinite(gamma)
        if not finite.any():  # (no robot near a sensed point: u as it is)
            return u
        out = modulate_planar(u, gamma[:, None], normal[:, None, :], cutoff=g.modulation_cutoff)
        return np.where(finite[:, None], out, u)

    def guarded(self, observation: Observation, v) -> np.ndarray:
        """The policy's v (n,) [m/s] lowered by its :class:`lfd.policies.guard.SensedGuard` (the settings'
        ``guard``): no commanded motion into what the observation's scan and tracks show."""
        if not self._guard.guard.enabled:
            return np.asarray(v, float)
        return self._guard.limit(observation.t, observation.robots, observation.odometry, v, **_sensed(observation))

    def guard_idle_one(self) -> bool:
        """Whether the guard leaves robot 0's command as the law asks when it comes without a scan and tracks (a
        one-robot :meth:`~Policy.command`): :meth:`lfd.policies.guard.SensedGuard.idle`. Where it does not, the
        float path hands the command to the batched one."""
        return self._guard.idle(0)

    def guard_observe_one(self, t: float, x1: float, x2: float) -> None:
        """The guard's bookkeeping of robot 0 at (x1, x2) [m] on the float path, as :meth:`modulated` and
        :meth:`guarded` do it (:meth:`lfd.policies.guard.SensedGuard.observe_one`)."""
        self._guard.observe_one(t, 0, x1, x2)

    @classmethod
    def for_map(cls, model, map, settings=None, **options):
        """The policy toward ``map.goal`` (an :class:`lfd.world.maps.Map`): ``settings`` (default
        ``cls.Settings()``) with the map's :class:`Limits` (and its depth sensor, for settings that have one; the
        robot's radius and the sensor for the :class:`lfd.policies.guard.Guard`); ``options`` go to the
        constructor."""
        settings = cls.Settings() if settings is None else settings
        if not isinstance(settings, cls.Settings):
            raise ValueError(f"{cls.__name__} takes {cls.Settings.__name__}, got {type(settings).__name__}")
        changes: dict = {"limits": Limits.of(map)}
        names = {f.name for f in fields(settings)}
        if "sensor" in names:
            changes["sensor"] = map.sensor
        if "guard" in names and isinstance(settings.guard, Guard):
            changes["guard"] = replace(settings.guard, radius=map.robot.radius, sensor=map.sensor)
        return cls(model, map.goal, replace(settings, **changes), **options)

    def to_unicycle(self, u, theta) -> tuple[np.ndarray, np.ndarray]:
        """(v, ω) (n,) turning toward planar velocities ``u`` (n, 2) [m/s] from headings ``theta`` (n,) [rad]."""
        lim = self.settings.limits
        return unicycle_command(u, theta, v_max=lim.v_max, omega_max=lim.omega_max, k_heading=self.settings.k_heading)

    def to_unicycle_one(self, u1: float, u2: float, theta: float) -> tuple[float, float]:
        """:meth:`to_unicycle` of one robot, on floats."""
        lim = self.settings.limits
        return unicycle_one(u1, u2, theta, v_max=lim.v_max, omega_max=lim.omega_max, k_heading=self.settings.k_heading)


# ---------------------------------------------------------------------------------------------------------------
# Shared by the two GMR policies (which import lfd.models.gmr themselves: a rollout without them, such as the ROS
# sim node's, does not load the models)


def output_slices(gmr, variables: Sequence[str]) -> dict[str, slice]:
    out = {}
    for var in variables:
        idx = gmr.output_slice(var)
        out[var] = slice(idx[0], idx[-1] + 1)
    return out


def mixture_duration(mixture) -> float:
    """Length T [s] of the common time axis a time-based mixture was fitted on.

    ``mixture.info["duration"]`` when the fit recorded it; otherwise from the data: the processed demos sample t
    uniformly on [0, T], so the mixture's mean of t is T / 2.
    """
    info = getattr(mixture, "info", None) or {}
    if info.get("duration"):
        return float(info["duration"])
    cols = list(mixture.columns)
    if "t" not in cols:
        raise ValueError(f"the mixture has no time column (columns {tuple(cols)})")
    k = cols.index("t")
    return float(2.0 * np.dot(mixture.weights, mixture.means[:, k]))


def fused_velocity(fusion: Fusion, x1, x2, horizon: float) -> tuple[np.ndarray, np.ndarray]:
    """The fused target x* (n, 2) [m] of the imitation metric and the planar velocity ``(x* − x_t) / h`` (n, 2)."""
    xs1, xs2 = fusion.solve()
    target, u = np.empty((len(x1), 2)), np.empty((len(x1), 2))
    target[:, 0], target[:, 1] = xs1, xs2
    u[:, 0], u[:, 1] = (xs1 - x1) / horizon, (xs2 - x2) / horizon
    return target, u


def add_obstacle_term(fusion: Fusion, settings, d_mean, d_var, obstacle_distance, obstacle_bearing, theta, x1, x2):
    """The one-sided obstacle term of :mod:`lfd.policies.unicycle`'s metric, for settings with ``obstacle_sigmas``,
    ``obstacle_weight`` and ``obstacle_noise``: active only below ``d̂ − obstacle_sigmas · σ`` (and for a finite
    sensed distance), where it asks for that floor. Returns where it acted (bool (n,))."""
    var = d_var + settings.obstacle_noise**2
    floor = d_mean - settings.obstacle_sigmas * np.sqrt(var)
    active = np.isfinite(obstacle_distance) & (obstacle_distance < floor)
    if not active.any():
        return active
    d = np.where(active, obstacle_distance, floor)
    # Linearised about the sensed distance: d(x) ≈ d_t + nᵀ(x − x_t), n pointing away from the nearest scan point.
    a = theta + obstacle_bearing
    n1, n2 = -np.cos(a), -np.sin(a)
    fusion.add_row(n1, n2, settings.obstacle_weight / var, floor, d - n1 * x1 - n2 * x2, where=active)
    return active


def add_obstacle_term_one(
    fusion: Fusion, settings, d_mean: float, d_var: float, obstacle_distance, obstacle_bearing, theta, x1, x2
) -> bool:
    """:func:`add_obstacle_term` of one robot, on floats (the same operations in the same order)."""
    var = d_var + settings.obstacle_noise**2
    floor = d_mean - settings.obstacle_sigmas * math.sqrt(var)
    if not (math.isfinite(obstacle_distance) and obstacle_distance < floor):
        return False
    a = theta + obstacle_bearing
    n1, n2 = -fcos(a), -fsin(a)
    fusion.add_row(n1, n2, settings.obstacle_weight / var, floor, obstacle_distance - n1 * x1 - n2 * x2)
    return True


#: Field of view [rad] of the learned obstacle distance: the demonstrations recorded the nearest range of the
#: Turtlebot's Kinect (57° ahead), so a policy that reads the variable from a wider scan takes it within that view.
OBSTACLE_VIEW = math.radians(57.0)


def _sensed(observation: Observation) -> dict:
    """What a :class:`lfd.policies.guard.SensedGuard` reads of an observation besides its time and poses."""
    return {
        "scan": observation.scan,
        "angles": observation.scan_angles,
        "tracks": observation.tracks,
        "unexplained": observation.unexplained,
    }


def reading_within(observation: Observation, view: float) -> tuple[np.ndarray, np.ndarray]:
    """The nearest reading (n,) [m] of each robot's scan within ``view`` [rad] centred on its heading, and its
    bearing [rad]: the observation's own nearest reading where it carries no scan, or where every ray lies within
    the view (the depth camera's), so nothing changes there. A sector with every reading at the largest range
    of the scan reads that range at bearing 0, as :func:`lfd.world.perception.field.nearest_reading` does."""
    d, bearing = observation.obstacle_distance, observation.obstacle_bearing
    if observation.scan is None:
        return d, bearing
    angles = observation.scan_angles
    sector = _sector(angles, view)
    if sector is None:
        return d, bearing
    columns, inside_angles = sector
    ranges = observation.scan[:, columns]
    i = ranges.argmin(axis=1)
    near = ranges[np.arange(len(ranges)), i]
    far = near >= observation.scan.max(axis=1)
    return near, np.where(far, 0.0, inside_angles[i])


def _sector(angles: np.ndarray, view: float):
    """The rays (a slice where they are consecutive, else their indices) and their angles within ``view`` [rad]
    centred on the heading, or None where that is every ray or none."""
    return _sector_of(view, angles.tobytes())


@functools.lru_cache(maxsize=8)
def _sector_of(view: float, raw: bytes):
    """:func:`_sector` of the ray layout whose float64 angles are ``raw``: the last few layouts' (made once each)."""
    angles = np.frombuffer(raw, dtype=float)
    inside = np.abs(angles) <= 0.5 * view + 1e-9
    if inside.all() or not inside.any():
        return None
    idx = inside.nonzero()[0]
    consecutive = idx[-1] - idx[0] + 1 == len(idx)
    return (slice(int(idx[0]), int(idx[-1]) + 1) if consecutive else idx, angles[idx])


#: The fractions of its planar velocity a policy tries, fastest first, when it waits for a tracked obstacle.
WAIT_LEVELS = (1.0, 0.5, 0.25, 0.0)


#: Tracks slower than this [m/s] are not waited for: a standing box is in the way for good, and going round it is
#: the obstacle terms' job.
WAIT_SPEED = 0.05


def wait_factor(u, x, tracks, *, radius: float, horizon: float, margin: float) -> np.ndarray:
    """How much of its planar velocity each robot keeps (n,) in [0, 1] to let tracked obstacles pass.

    Robot i at x (n, 2) [m] moving at u (n, 2) [m/s] and a confirmed track of ``tracks`` that moves (faster than
    :data:`WAIT_SPEED`; its centre goes on at its velocity) are in conflict at the speed k·u when, both on
    straight lines, they come within ``radius + margin`` plus the track's half diagonal of each other within
    ``horizon`` [s]. The robot keeps the largest k of :data:`WAIT_LEVELS` free of conflict; where even standing
    still is not (the obstacle comes at the robot), waiting helps nothing and k = 1: stepping aside is the
    obstacle terms' and the guard's job."""
    n = len(u)
    if tracks is None:
        return np.ones(n)
    moving = tracks.valid & (np.hypot(tracks.velocity[..., 0], tracks.velocity[..., 1]) > WAIT_SPEED)
    if not moving.any():
        return np.ones(n)
    d = tracks.position - x[:, None, :]  # (n, m, 2)
    reach = radius + margin + np.hypot(tracks.half_size[..., 0], tracks.half_size[..., 1])

    def conflict(k):
        r = tracks.velocity - k * u[:, None, :]
        rr = np.sum(r * r, axis=-1)
        tau = np.clip(-np.sum(d * r, axis=-1) / np.where(rr > 1e-12, rr, 1.0), 0.0, horizon)
        closest = np.hypot(d[..., 0] + r[..., 0] * tau, d[..., 1] + r[..., 1] * tau)
        return np.any(moving & (closest < reach), axis=1)

    keep = np.zeros(n)
    found = np.zeros(n, bool)
    for k in WAIT_LEVELS:
        free = ~found & ~conflict(k)
        keep = np.where(free, k, keep)
        found |= free
    return np.where(found, keep, 1.0)
