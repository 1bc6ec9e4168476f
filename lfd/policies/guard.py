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
an angle, or a corner it turns past, leaves its view while it is still beside it) or a new scan sees through it
(a box that moved on: the costmaps' ray clearing), and the nearest point of every tracked footprint
(:class:`lfd.world.perception.tracking.Tracks`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lfd.metrics import clip
from lfd.policies.unicycle import fhypot
from lfd.world.maps import Box, Sensor
from lfd.world.perception.tracking import Tracks

__all__ = ["Guard", "SensedGuard", "approach_limit", "box_points", "CLEAR"]

#: A remembered point is forgotten when a new scan's ray toward it reads this much [m] beyond it.
CLEAR = 0.1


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
        Points of earlier scans are kept for at most ``memory`` [s] (default: no limit; a point still there must
        not be forgotten while the robot waits beside it) and until the robot has driven ``memory_distance`` [m]
        since (either 0: the last scan only), unless a new scan sees through them.
    reach : float
        [m] Points farther than this from the robot's centre when they are seen are not remembered.
    memory_points : int
        Remembered points per robot (the oldest make way).
    blind_gap : float
        [m] Where a reading at the sensor's minimum range is taken to be: this far from the body along its ray.
    modulation : bool
        Whether the time- and state-driven policies modulate their planar velocity by the nearest sensed point
        (:meth:`SensedGuard.nearest`; :func:`lfd.policies.modulation.modulate_planar`, the surface through it
        facing the robot): the flow toward it stops at ``modulation_gap`` [m] from the body and goes round it,
        within ``modulation_cutoff`` (Γ < 1 + cutoff). The guard's cap on v stays whatever the law asks.
    boxes : tuple of lfd.world.maps.Box
        Static boxes known beside what the scan shows (default none: the guard knows what the robot senses). The
        layout study gives the TP-GMM policy its layout's boxes, which it is given anyway as its task parameters
        (:func:`lfd.studies.new_layouts.evaluate_layouts`): a 57° scan that never looked at a box's corner
        cannot keep the robot off it.
    sensor : lfd.world.maps.Sensor, optional
        The scan's range limits (a reading at either says nothing of where the obstacle is); None: every finite
        reading is a point. :meth:`~lfd.policies.base.UnicyclePolicy.for_map` puts the map's in.
    """

    enabled: bool = True
    radius: float = 0.177
    margin: float = 0.03
    rate: float = 2.0
    memory: float = math.inf
    memory_distance: float = 1.5
    reach: float = 1.0
    memory_points: int = 256
    blind_gap: float = 0.0
    modulation: bool = True
    modulation_gap: float = 0.1
    modulation_cutoff: float = 1.0
    boxes: tuple = ()
    sensor: Sensor | None = None

    def __post_init__(self):
        for name in ("enabled", "modulation"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"Guard.{name} must be true or false, got {getattr(self, name)!r}")
        for name in ("modulation_gap", "modulation_cutoff"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"Guard.{name} must be a positive number, got {value!r}")
        for name in ("radius", "margin", "rate", "memory", "memory_distance", "reach", "blind_gap"):
            value = getattr(self, name)
            number = not isinstance(value, bool) and isinstance(value, (int, float)) and not math.isnan(value)
            if not number or value < 0 or (math.isinf(value) and name != "memory"):
                raise ValueError(f"Guard.{name} must be a number >= 0, got {value!r}")
        if self.rate <= 0:
            raise ValueError(f"Guard.rate must be positive, got {self.rate!r}")
        m = self.memory_points
        if isinstance(m, bool) or not isinstance(m, int) or m < 1:
            raise ValueError(f"Guard.memory_points must be a whole number >= 1, got {m!r}")
        if not all(isinstance(b, Box) for b in self.boxes):
            raise ValueError(f"Guard.boxes must be lfd.world.maps.Box, got {self.boxes!r}")
        object.__setattr__(self, "boxes", tuple(self.boxes))
        if self.sensor is not None and not isinstance(self.sensor, Sensor):
            raise ValueError(f"Guard.sensor must be a lfd.world.maps.Sensor, got {self.sensor!r}")


def box_points(boxes, xy: np.ndarray) -> np.ndarray:
    """The nearest point (k, b, 2) [m] of each of the b boxes (turned by their yaw) to each of k points (k, 2)."""
    out = np.empty((len(xy), len(boxes), 2))
    for j, b in enumerate(boxes):
        c, s = math.cos(b.yaw), math.sin(b.yaw)
        d = xy - b.center
        lx, ly = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
        hx, hy = b.half_extents
        lx, ly = np.clip(lx, -hx, hx), np.clip(ly, -hy, hy)
        out[:, j, 0] = b.center[0] + c * lx - s * ly
        out[:, j, 1] = b.center[1] + s * lx + c * ly
    return out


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


def _approach_limit_flat(
    poses: np.ndarray, rows: np.ndarray, x: np.ndarray, y: np.ndarray, guard: Guard, offsets: tuple | None = None
):
    """:func:`approach_limit` over q points (x, y (q,) [m]) of robots ``rows`` (q,) into ``poses`` (k, 3), all valid:
    the same arithmetic point by point, the same minimum per robot. ``offsets``: the robots' positions less the
    points' (two (q,)) and their lengths (q,), where the caller has them."""
    theta = poses[:, 2]
    if offsets is None:
        dx = x - poses[rows, 0]
        dy = y - poses[rows, 1]
    else:
        # x − p is −(p − x) but for the sign of a zero, which changes no sum below that is tested or used (a zero
        # term adds nothing to a term that is not zero)
        dx, dy = -offsets[0], -offsets[1]
    along = dx * np.cos(theta)[rows] + dy * np.sin(theta)[rows]
    # ahead = along / r' (r' > 0) is positive only where along is: the other points never limit, and the
    # distances (hypot, a tenth of a microsecond a point) are taken of the rest only
    some = (along > 0).nonzero()[0]
    r = np.hypot(dx[some], dy[some]) if offsets is None else offsets[2][some]
    ahead = along[some] / np.where(r > 1e-9, r, 1.0)
    room = guard.rate * np.maximum(r - guard.radius - guard.margin, 0.0)
    out = np.full(len(poses), np.inf)
    go = ahead > 0
    np.minimum.at(out, rows[some][go], room[go] / ahead[go])
    return out


def _ray_points(odo: np.ndarray, angles, rho: float) -> np.ndarray:
    """The points (k, n_rays, 2) [m] at ``rho`` [m] from each robot's centre along its rays (``angles`` (n_rays,)
    [rad] from the heading of ``odo`` (k, 3+))."""
    a = odo[:, 2, None] + np.asarray(angles, float)[None, :]
    pts = np.empty((*a.shape, 2))
    pts[..., 0] = odo[:, 0, None] + rho * np.cos(a)
    pts[..., 1] = odo[:, 1, None] + rho * np.sin(a)
    return pts


def _track_points(odo: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """The nearest point (k, m, 2) [m] of each footprint of ``boxes`` (k, m, 4: tracks' boxes) to each robot."""
    near = np.empty((*boxes.shape[:2], 2))
    clip(odo[:, None, 0], boxes[..., 0], boxes[..., 1], out=near[..., 0])
    clip(odo[:, None, 1], boxes[..., 2], boxes[..., 3], out=near[..., 1])
    return near


class SensedGuard:
    """The guard of n robots, each with its memory of scan points (see the module docstring)."""

    def __init__(self, guard: Guard):
        self.guard = guard
        self.sensor = guard.sensor
        self.reset(0)

    def reset(self, n: int) -> None:
        """Forget every robot's points; ``n`` robots."""
        cap = self.guard.memory_points
        # per robot and slot (5, n, cap): t, x, y in the world frame of the pose estimate, odometer, whether the
        # static map leaves it unexplained; each field's slots of a robot one row, so that a field of some robots
        # is one gather of whole rows
        self.points = np.zeros((5, n, cap))
        self.points[0] = -np.inf
        self.odometer = np.zeros(n)  # distance each robot has driven [m]
        self.last_x = np.full((n, 2), np.nan)
        self.scan_t = np.full(n, -np.inf)  # when each robot's last new scan came
        self.observed = np.full(n, np.nan)  # when each robot was last observed
        self._last_scan: np.ndarray | None = None
        self._memo: tuple | None = None
        self._offsets_memo: tuple | None = None

    def _memory(self, robots: np.ndarray, t: float) -> tuple:
        """The kept points of robots ``robots`` at ``t`` (:meth:`_kept`), once per period: the mask (k, cap) and
        the kept points flat, their rows into ``robots`` (q,) and x, y (q,) [m] (row by row, slot order)."""
        key = (t, robots.tobytes())
        if self._memo is None or self._memo[0] != key:
            kept = self._kept(robots, t)
            # (row-major: rows and slots as kept.nonzero() gives them; a 2-d nonzero costs several times this)
            flat = kept.ravel().nonzero()[0]
            p = self.points
            x, y = p[1][robots].ravel().take(flat), p[2][robots].ravel().take(flat)
            self._memo = (key, kept, flat // kept.shape[1], x, y)
        return self._memo[1:]

    def _offsets(self, robots: np.ndarray, t: float, odometry: np.ndarray, make: bool = True) -> tuple | None:
        """The robots' positions (``odometry`` (k, 5)) less their kept points' (:meth:`_memory`), mx, my (q,) [m],
        and the distances (q,): made once per period and poses (:meth:`nearest` makes them, :meth:`limit` reads
        them); None where not made yet and ``make`` is false."""
        memo = self._memory(robots, t)
        xy = odometry[:, :2].tobytes()
        done = self._offsets_memo
        if done is not None and done[0] is self._memo and done[1] == xy:
            return done[2]
        if not make:
            return None
        _, rows, x, y = memo
        mx, my = odometry[rows, 0] - x, odometry[rows, 1] - y
        offsets = (mx, my, np.hypot(mx, my))
        self._offsets_memo = (self._memo, xy, offsets)
        return offsets

    def _kept(self, robots, t: float) -> np.ndarray:
        """Which remembered points (k, cap) robots still keep at time t: of the last scan, or explained by the
        static map and neither older than ``memory`` nor driven ``memory_distance`` past."""
        g = self.guard
        p = self.points
        seen = p[0][robots]
        recent = self.odometer[robots, None] - p[3][robots] <= g.memory_distance
        oldest = t - g.memory
        if oldest != -math.inf:  # (seen >= -inf holds for every slot isfinite keeps)
            recent &= seen >= oldest
        recent &= p[4][robots] == 0
        # t = -inf marks a slot empty or forgotten (with memory = inf, -inf >= t - memory would hold)
        return np.isfinite(seen) & (recent | (seen >= self.scan_t[robots, None]))

    def _remember(self, rows, t, odometry, scan, angles, unexplained=None) -> None:
        """Put the points of new scans (k, n_rays) of robots ``rows`` (k,), seen from their poses now, within
        ``reach`` into the robots' memories (nearest first, at most half the memory per scan), each in place of a
        forgotten point, else of the one farthest from the robot (a wall ahead must not push out the face beside
        the robot); ``unexplained`` (k, n_rays) flags the points kept for the last scan only."""
        g = self.guard
        r = np.asarray(scan, float)
        lo = self.sensor.range_min if self.sensor is not None else 0.0
        hi = self.sensor.range_max if self.sensor is not None else np.inf
        # (r <= reach, a finite reach, leaves out inf and nan; below hi it is the range test too)
        near = (r > lo + 1e-6) & (r <= g.reach)
        if not g.reach < hi - 1e-6:
            near &= r < hi - 1e-6
        count = near.sum(axis=1)
        some = count > 0
        if not some.all():
            # a scan with no point to remember changes nothing else (each robot's memory is its own)
            self.scan_t[rows[~some]] = t
            self._memo = None
            rows, odometry, r, near, count = rows[some], odometry[some], r[some], near[some], count[some]
            unexplained = None if unexplained is None else np.asarray(unexplained)[some]
            if not len(rows):
                return
        cap = g.memory_points
        k = min(max(cap // 2, 1), r.shape[1])
        ranges = np.where(near, r, np.inf)
        order = np.argsort(ranges, axis=1, kind="stable")[:, :k]
        # the near readings sort first (finite before inf), so a row's new points are the first min(count, k) of
        # its order: (row, place in order) row by row; their positions from those alone
        new_count = np.minimum(count, k)
        flat = (np.arange(k) < new_count[:, None]).ravel().nonzero()[0]
        okr = flat // k
        ray = order.ravel().take(flat)
        at = okr * r.shape[1] + ray  # (row, ray) flat
        rk = ranges.ravel().take(at)
        a = odometry[okr, 2] + angles[ray]
        p = self.points
        kept = self._kept(rows, t)
        # forgotten slots first (in slot order), then the farthest: the new points (nearest first) take the first
        # of them. Where a row's new points fit in its forgotten slots, a stable sort of the booleans puts those
        # first in that order; the other rows are sorted by distance.
        order_slots = np.argsort(kept, axis=1, kind="stable")[:, :k]
        short = (new_count > cap - kept.sum(axis=1)).nonzero()[0]
        if len(short):
            at_short = rows[short]
            far = np.hypot(p[1][at_short] - odometry[short, 0, None], p[2][at_short] - odometry[short, 1, None])
            order_slots[short] = np.argsort(np.where(kept[short], -far, -np.inf), axis=1, kind="stable")[:, :k]
        slots = order_slots.ravel().take(flat)
        new = np.empty((5, len(flat)))
        new[0] = t
        new[1] = odometry[okr, 0] + rk * np.cos(a)
        new[2] = odometry[okr, 1] + rk * np.sin(a)
        new[3] = self.odometer[rows][okr]
        new[4] = 0.0 if unexplained is None else np.asarray(unexplained, float).ravel().take(at)
        p[:, rows[okr], slots] = new
        self.scan_t[rows] = t
        self._memo = None

    def _clear(self, rows, odometry, scan, angles) -> None:
        """Forget remembered points of robots ``rows`` that their new scans see through: inside the view, and the
        ray toward the point reads ``CLEAR`` beyond it (a box that moved on, a point misplaced by the pose)."""
        if self.sensor is None:
            return
        s = self.sensor
        # empty and forgotten slots (t = -inf) stay so whatever the scan reads
        p = self.points
        finite = np.isfinite(p[0][rows])
        cap = finite.shape[1]
        flat = finite.ravel().nonzero()[0]
        rr, slots = flat // cap, flat % cap
        at = rows[rr]
        dx = p[1][rows].ravel().take(flat) - odometry[rr, 0]
        dy = p[2][rows].ravel().take(flat) - odometry[rr, 1]
        rho = np.hypot(dx, dy)
        # Only points a ray could see through are looked at further: farther than range_min, nearer than the
        # scan's largest reading less CLEAR, and (a limited view) within a hair more than half the field of view
        # of the heading, tested by the cosine. Each of these holds for every point the test below clears, so the
        # points it clears are the same, with the trigonometry of the few.
        near = (rho > s.range_min) & (rho + CLEAR < np.fmax.reduce(scan, axis=1)[rr])
        if not s.full_circle and s.fov / 2 + 1e-6 < np.pi:
            theta = odometry[:, 2]
            ahead = dx * np.cos(theta)[rr] + dy * np.sin(theta)[rr]
            near &= ahead >= rho * math.cos(s.fov / 2 + 1e-6)
        look = near.nonzero()[0]
        self._memo = None
        if not len(look):
            return
        rr, at, slots, dx, dy, rho = rr[look], at[look], slots[look], dx[look], dy[look], rho[look]
        # the bearing wrapped to (-pi, pi]: arg(exp(i a)), as atan2(sin a, cos a) without the complex temporaries
        a = np.arctan2(dy, dx) - odometry[rr, 2]
        bearing = np.arctan2(np.sin(a), np.cos(a))
        n_rays = scan.shape[1]
        # (every point looked at is farther than range_min)
        if s.full_circle:
            ray = np.rint((bearing + np.pi) / (2 * np.pi / n_rays)).astype(int) % n_rays
            reading = scan[rr, ray]
            through = (reading > s.range_min + 1e-6) & (reading > rho + CLEAR)
        else:
            step = s.fov / max(n_rays - 1, 1)
            ray = clip(np.rint((bearing + s.fov / 2) / step).astype(int), 0, n_rays - 1)
            reading = scan[rr, ray]
            through = (np.abs(bearing) <= s.fov / 2) & (reading > s.range_min + 1e-6) & (reading > rho + CLEAR)
        p[0][at[through], slots[through]] = -np.inf

    def observe(self, t: float, robots, odometry, scan=None, angles=None, unexplained=None) -> None:
        """Take the robots' poses (k, 5 odometry rows) and last scans (k, n_rays) at ``angles`` at time ``t``: the
        odometers advance; a scan that differs from the one a robot gave last is new: it clears what it sees
        through and its points, placed from the pose now (the scan is as old as this command period), are
        remembered; those ``unexplained`` (k, n_rays) marks only until the next scan: readings the static map
        does not explain are what may move, which the tracks cover (a point remembered where a box was would
        stop the robot in its wake until a scan looked back at it)."""
        robots = np.asarray(robots, dtype=int)
        odo = np.asarray(odometry, float)
        xy = odo[:, :2]
        moved = xy - self.last_x[robots]
        step = np.hypot(moved[:, 0], moved[:, 1])
        self.odometer[robots] += np.where(np.isfinite(step), step, 0.0)
        self.last_x[robots] = xy
        self._memo = None
        if scan is None:
            return
        scan = np.asarray(scan, float)
        if self._last_scan is None or self._last_scan.shape[1] != scan.shape[1]:
            self._last_scan = np.full((len(self.odometer), scan.shape[1]), np.nan)
        rows = (~(scan == self._last_scan[robots]).all(axis=1)).nonzero()[0]
        if len(rows):
            angles = np.asarray(angles, float)
            marks = None if unexplained is None else np.asarray(unexplained, bool)
            if len(rows) < len(robots):  # (else every row, in order)
                robots, odo, scan = robots[rows], odo[rows], scan[rows]
                marks = None if marks is None else marks[rows]
            self._clear(robots, odo, scan, angles)
            self._remember(robots, t, odo, scan, angles, marks)
            self._last_scan[robots] = scan

    def _observe_once(self, t: float, robots: np.ndarray, odo: np.ndarray, scan, angles, unexplained) -> None:
        """:meth:`observe`, unless every one of ``robots`` was observed at ``t`` already (:meth:`limit` and
        :meth:`nearest` both start so, in either order)."""
        if not (self.observed[robots] == t).all():
            self.observe(t, robots, odo, scan, angles, unexplained)
            self.observed[robots] = t

    def _blind(self, scan) -> np.ndarray | None:
        """Which readings (k, n_rays) of ``scan`` are at the sensor's minimum range (None: no scan, no such
        minimum, or no such reading)."""
        if scan is None or self.sensor is None or not self.sensor.range_min > 0:
            return None
        below = self.sensor.range_min + 1e-6
        # (none: the smallest reading, nan left out, above; one reduction where the mask takes three passes)
        if scan.size == 0 or not np.fmin.reduce(scan.ravel()) <= below:
            return None
        return np.isfinite(scan) & (scan <= below)

    def idle(self, robot: int) -> bool:
        """Whether the guard leaves robot ``robot``'s command as its law asks when the observation has no scan
        and no tracks: off, or with no known box and no point remembered (nothing to guard against)."""
        g = self.guard
        return not g.enabled or (not g.boxes and not np.isfinite(self.points[0][robot]).any())

    def observe_one(self, t: float, robot: int, x1: float, x2: float) -> None:
        """What :meth:`limit` and :meth:`nearest` do first for one robot at (x1, x2) [m] without a scan, on floats
        (its odometer advances; once per t, and not at all when the guard is off): for a one-robot float path
        that found the guard :meth:`idle`."""
        if not self.guard.enabled or self.observed[robot] == t:
            return
        l1, l2 = self.last_x[robot].tolist()
        step = fhypot(x1 - l1, x2 - l2)
        self.odometer[robot] = float(self.odometer[robot]) + (step if math.isfinite(step) else 0.0)
        self.last_x[robot] = (x1, x2)
        self.observed[robot] = t
        self._memo = None

    def limit(
        self,
        t: float,
        robots,
        odometry,
        v,
        scan=None,
        angles=None,
        tracks: Tracks | None = None,
        *,
        unexplained=None,
    ):
        """The guarded v (k,) of robots ``robots`` (k,) at time ``t`` [s] with poses ``odometry[:, :3]``, their
        commanded ``v`` (k,) [m/s], the last scan (k, n_rays) [m] at ``angles`` (n_rays,) [rad] and their tracks
        (:meth:`observe` first, unless done at this t; ``unexplained`` as there)."""
        g = self.guard
        v = np.asarray(v, float)
        if not g.enabled or len(v) == 0:
            return v
        robots = np.asarray(robots, dtype=int)
        odo = np.asarray(odometry, float)
        self._observe_once(t, robots, odo, scan, angles, unexplained)
        _, rows, x, y = self._memory(robots, t)
        # (the remembered points' limit is inf or a number, never nan: the minimum with inf is itself)
        limit = _approach_limit_flat(odo, rows, x, y, g, self._offsets(robots, t, odo, make=False))
        # readings at the minimum range: an obstacle somewhere nearer along the ray, taken blind_gap off the body
        # (none such, and no confirmed track, add nothing)
        blind = self._blind(scan)
        if blind is not None and blind.any():
            pts = _ray_points(odo, angles, g.radius + g.blind_gap)
            limit = np.minimum(approach_limit(odo, pts, blind, g), limit)
        if tracks is not None and tracks.valid.any():
            near = _track_points(odo, tracks.boxes())
            limit = np.minimum(limit, approach_limit(odo, near, tracks.valid & np.isfinite(near[..., 0]), g))
        if g.boxes:
            known = box_points(g.boxes, odo[:, :2])
            limit = np.minimum(limit, approach_limit(odo, known, np.ones(known.shape[:2], bool), g))
        return np.minimum(v, np.maximum(limit, 0.0))

    def nearest(
        self,
        t: float,
        robots,
        odometry,
        scan=None,
        angles=None,
        tracks: Tracks | None = None,
        *,
        unexplained=None,
    ):
        """The nearest sensed point of each robot: distance (k,) [m] from its centre (inf: none) and the unit
        normal (k, 2) from the point toward the robot; among the remembered points, the readings at the minimum
        range (at that range along their rays) and the tracked footprints (:meth:`observe` first, unless done at
        this t; ``unexplained`` as in :meth:`limit`)."""
        robots = np.asarray(robots, dtype=int)
        odo = np.asarray(odometry, float)
        self._observe_once(t, robots, odo, scan, angles, unexplained)
        pts, ok = [], []
        blind = self._blind(scan)  # (none such, and no confirmed track, add nothing)
        if blind is not None and blind.any():
            pts.append(_ray_points(odo, angles, self.sensor.range_min))
            ok.append(blind)
        if tracks is not None and tracks.valid.any():
            near = _track_points(odo, tracks.boxes())
            pts.append(near)
            ok.append(tracks.valid & np.isfinite(near[..., 0]))
        if self.guard.boxes:
            known = box_points(self.guard.boxes, odo[:, :2])
            pts.append(known)
            ok.append(np.ones(known.shape[:2], bool))
        n = len(odo)
        # the remembered points (the first of all points), flat: the nearest of each robot's, the first on a tie
        _, rows, _, _ = self._memory(robots, t)
        mx, my, md = self._offsets(robots, t, odo)
        d = np.full(n, np.inf)
        np.minimum.at(d, rows, md)
        first = (md == d[rows]).nonzero()[0]
        if len(first) > 1:
            of = rows[first]
            one = np.empty(len(first), bool)
            one[0] = True
            np.not_equal(of[1:], of[:-1], out=one[1:])
            first = first[one]
        dx, dy = np.zeros(n), np.zeros(n)
        of = rows[first]
        dx[of], dy[of] = mx[first], my[first]
        if pts:
            rows_n = np.arange(n)
            if len(pts) == 1:
                p, valid = pts[0], ok[0]
            else:
                p, valid = np.concatenate(pts, axis=1), np.concatenate(ok, axis=1)
            ox, oy = odo[:, 0, None] - p[..., 0], odo[:, 1, None] - p[..., 1]
            dist = np.where(valid, np.hypot(ox, oy), np.inf)
            j = np.argmin(dist, axis=1)
            other = dist[rows_n, j] < d
            d = np.where(other, dist[rows_n, j], d)
            dx, dy = np.where(other, ox[rows_n, j], dx), np.where(other, oy[rows_n, j], dy)
        finite = np.isfinite(d)
        safe = np.where(finite & (d > 1e-9), d, 1.0)
        normal = np.empty((n, 2))
        normal[:, 0] = np.where(finite, dx / safe, 1.0)
        normal[:, 1] = np.where(finite, dy / safe, 0.0)
        return d, normal
