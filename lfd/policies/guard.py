"""The last word of every policy on what it senses: no commanded motion into a sensed obstacle.

Whatever a policy's law asks for, :class:`SensedGuard` lowers its forward speed v so that the robot approaches
no sensed point faster than ``rate`` times its gap beyond ``margin``: for a point at range r [m] from the robot's
centre and bearing a [rad, robot frame], with gap ``g = r − radius`` to the robot's body, the unicycle's own
motion closes on it at ``v cos a``, and the guard keeps

    v cos a ≤ rate · max(g − margin, 0)          for every point with cos a > 0,

a control barrier (Ames et al. 2019) on each point's gap: in continuous time a gap above ``margin`` decays at
most exponentially toward it and is never crossed by the robot's own motion; at or below ``margin`` the robot may
turn (ω is left alone: turning in place moves no part of a round base) and drive away, never toward the point.
The robot's v is never negative here, so the guard only ever lowers it.

The points are those of the last scan (readings inside the sensor's range; a reading at its minimum says only
"something nearer": it counts as a point ``blind_gap`` from the body along its ray, by default touching it, so
a depth camera's blind zone stops forward motion toward whatever is in it), the points of earlier scans within
``reach`` of the robot
remembered in the world frame of the robot's pose estimate until the robot has driven ``memory_distance`` since
(or for ``memory`` seconds at most: a narrow depth scan sees ahead only, and a box face the robot creeps up to at
an angle, or a corner it turns past, leaves its view while it is still beside it), and the nearest point of every
tracked footprint (:class:`lfd.world.perception.tracking.Tracks`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lfd.world.maps import Sensor
from lfd.world.perception.tracking import Tracks

__all__ = ["Guard", "SensedGuard", "approach_limit"]


@dataclass(frozen=True)
class Guard:
    """Settings of :class:`SensedGuard` (part of every policy's settings).

    Attributes
    ----------
    enabled : bool
        False leaves the policy's v as its law asks (for studies of the law alone).
    radius : float
        The robot's radius [m] (the map's; :meth:`lfd.policies.base.UnicyclePolicy.for_map` puts it in).
    margin : float
        [m] The gap to the body below which no sensed point is approached at all; it covers the drive's lag
        (the velocity drive answers a command within ~0.04 s: 2.8 cm at full speed).
    rate : float
        [1/s] How fast the gap above ``margin`` may close (times that gap).
    memory, memory_distance : float
        Points of earlier scans are kept for at most ``memory`` [s] and until the robot has driven
        ``memory_distance`` [m] since (either 0: the last scan only).
    reach : float
        [m] Points farther than this from the robot's centre when they are seen are not remembered.
    memory_points : int
        Remembered points per robot (the oldest make way).
    blind_gap : float
        [m] Where a reading at the sensor's minimum range is taken to be: this far from the body along its ray.
    sensor : lfd.world.maps.Sensor, optional
        The scan's range limits (a reading at either says nothing of where the obstacle is); None: every finite
        reading is a point. :meth:`~lfd.policies.base.UnicyclePolicy.for_map` puts the map's in.
    """

    enabled: bool = True
    radius: float = 0.177
    margin: float = 0.03
    rate: float = 2.0
    memory: float = 10.0
    memory_distance: float = 0.5
    reach: float = 1.0
    memory_points: int = 192
    blind_gap: float = 0.0
    sensor: Sensor | None = None

    def __post_init__(self):
        if not isinstance(self.enabled, bool):
            raise ValueError(f"Guard.enabled must be true or false, got {self.enabled!r}")
        for name in ("radius", "margin", "rate", "memory", "memory_distance", "reach", "blind_gap"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"Guard.{name} must be a number >= 0, got {value!r}")
        if self.rate <= 0:
            raise ValueError(f"Guard.rate must be positive, got {self.rate!r}")
        m = self.memory_points
        if isinstance(m, bool) or not isinstance(m, int) or m < 1:
            raise ValueError(f"Guard.memory_points must be a whole number >= 1, got {m!r}")
        if self.sensor is not None and not isinstance(self.sensor, Sensor):
            raise ValueError(f"Guard.sensor must be a lfd.world.maps.Sensor, got {self.sensor!r}")


def approach_limit(poses: np.ndarray, points: np.ndarray, valid: np.ndarray, guard: Guard) -> np.ndarray:
    """The largest v [m/s] (k,) the barrier allows robots at ``poses`` (k, 3) among points (k, p, 2) [m] (those
    ``valid`` (k, p)); inf where no point limits it."""
    dx = points[..., 0] - poses[:, 0, None]
    dy = points[..., 1] - poses[:, 1, None]
    r = np.hypot(dx, dy)
    ahead = (dx * np.cos(poses[:, 2, None]) + dy * np.sin(poses[:, 2, None])) / np.where(r > 1e-9, r, 1.0)
    room = guard.rate * np.maximum(r - guard.radius - guard.margin, 0.0)
    limit = np.where(valid & (ahead > 0), room / np.where(ahead > 0, ahead, 1.0), np.inf)
    return limit.min(axis=1, initial=np.inf)


class SensedGuard:
    """The guard of n robots, each with its memory of scan points (see the module docstring)."""

    def __init__(self, guard: Guard):
        self.guard = guard
        self.sensor = guard.sensor
        self.reset(0)

    def reset(self, n: int) -> None:
        """Forget every robot's points; ``n`` robots."""
        cap = self.guard.memory_points
        self.points = np.zeros((n, cap, 4))  # t, x, y in the world frame of the pose estimate, odometer
        self.points[..., 0] = -np.inf
        self.odometer = np.zeros(n)  # distance each robot has driven [m]
        self.last_x = np.full((n, 2), np.nan)
        self.head = np.zeros(n, dtype=int)
        self.scan_t = np.full(n, -np.inf)  # when each robot's last new scan came
        self._last_scan: np.ndarray | None = None

    def _remember(self, rows, t, odometry, scan, angles) -> None:
        """Put the points of new scans (k, n_rays) of robots ``rows`` (k,), seen from their poses now, within
        ``reach`` into the robots' rings (nearest first, at most half the ring per scan)."""
        g = self.guard
        r = np.asarray(scan, float)
        lo = self.sensor.range_min if self.sensor is not None else 0.0
        hi = self.sensor.range_max if self.sensor is not None else np.inf
        near = np.isfinite(r) & (r > lo + 1e-6) & (r < hi - 1e-6) & (r <= g.reach)
        cap = g.memory_points
        k = min(max(cap // 2, 1), r.shape[1])
        order = np.argsort(np.where(near, r, np.inf), axis=1, kind="stable")[:, :k]
        ok = np.take_along_axis(near, order, axis=1)
        rk = np.take_along_axis(np.where(near, r, 0.0), order, axis=1)
        a = odometry[:, 2, None] + angles[order]
        x = odometry[:, 0, None] + rk * np.cos(a)
        y = odometry[:, 1, None] + rk * np.sin(a)
        slots = (self.head[rows, None] + np.cumsum(ok, axis=1) - 1) % cap
        rr = np.repeat(rows[:, None], k, axis=1)
        odo = np.broadcast_to(self.odometer[rows, None], ok.shape)
        self.points[rr[ok], slots[ok]] = np.column_stack([np.full(int(ok.sum()), t), x[ok], y[ok], odo[ok]])
        self.head[rows] = (self.head[rows] + ok.sum(axis=1)) % cap
        self.scan_t[rows] = t

    def limit(self, t: float, robots, odometry, v, scan=None, angles=None, tracks: Tracks | None = None):
        """The guarded v (k,) of robots ``robots`` (k,) at time ``t`` [s] with poses ``odometry[:, :3]``, their
        commanded ``v`` (k,) [m/s], the last scan (k, n_rays) [m] at ``angles`` (n_rays,) [rad] and their tracks.

        A scan that differs from the one a robot gave the guard last is new: its points are placed from the pose
        now (the scan is as old as this command period) and remembered."""
        g = self.guard
        v = np.asarray(v, float)
        if not g.enabled or len(v) == 0:
            return v
        robots = np.asarray(robots, dtype=int)
        odo = np.asarray(odometry, float)
        step = np.hypot(*(odo[:, :2] - self.last_x[robots]).T)
        self.odometer[robots] += np.where(np.isfinite(step), step, 0.0)
        self.last_x[robots] = odo[:, :2]
        if scan is not None:
            scan = np.asarray(scan, float)
            if self._last_scan is None or self._last_scan.shape[1] != scan.shape[1]:
                self._last_scan = np.full((len(self.head), scan.shape[1]), np.nan)
            new = ~np.all(scan == self._last_scan[robots], axis=1)
            rows = np.flatnonzero(new)
            if len(rows):
                self._remember(robots[rows], t, odo[rows], scan[rows], np.asarray(angles, float))
                self._last_scan[robots[rows]] = scan[rows]
        limit = np.full(len(v), np.inf)
        if scan is not None and self.sensor is not None and self.sensor.range_min > 0:
            # readings at the minimum range: an obstacle somewhere nearer along the ray, taken blind_gap off the body
            blind = np.isfinite(scan) & (scan <= self.sensor.range_min + 1e-6)
            rho = g.radius + g.blind_gap
            a = odo[:, 2, None] + np.asarray(angles, float)[None, :]
            pts = np.stack([odo[:, 0, None] + rho * np.cos(a), odo[:, 1, None] + rho * np.sin(a)], axis=-1)
            limit = approach_limit(odo, pts, blind, g)
        mem = self.points[robots]
        recent = (mem[..., 0] >= t - g.memory) & (self.odometer[robots, None] - mem[..., 3] <= g.memory_distance)
        keep = recent | (mem[..., 0] >= self.scan_t[robots, None])
        limit = np.minimum(limit, approach_limit(odo, mem[..., 1:3], keep, g))
        if tracks is not None:
            boxes = tracks.boxes()
            near = np.stack(
                [
                    np.clip(odo[:, None, 0], boxes[..., 0], boxes[..., 1]),
                    np.clip(odo[:, None, 1], boxes[..., 2], boxes[..., 3]),
                ],
                axis=-1,
            )
            limit = np.minimum(limit, approach_limit(odo, near, tracks.valid & np.isfinite(near[..., 0]), g))
        return np.minimum(v, np.maximum(limit, 0.0))
