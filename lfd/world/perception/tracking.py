"""Moving obstacles from the scan: what the known static map does not explain, segmented and tracked.

Every scan, per robot (Arras, Mozos & Burgard 2007 and the laser trackers before them, in their plainest form):

1. **Unexplained points.** Each reading inside the sensor's range becomes a world point from the robot's pose
   estimate; a point within ``static_tolerance + tolerance_per_metre · range`` of the map's walls and boxes
   (:class:`lfd.world.perception.field.LikelihoodField`) is the map's, the others belong to something the map
   does not have. The tolerance grows with the range because a heading error moves far points most.
2. **Segments.** Unexplained points of neighbouring rays less than ``cluster_gap`` apart form one segment (on a
   360° scan the last ray neighbours the first); segments of fewer than ``min_points`` points, or longer than
   ``max_extent``, are dropped (noise, a misplaced wall).
3. **Footprint.** A segment is the visible part of an axis-aligned box: its bounding box gives the extent seen.
   The track keeps the largest extent seen on each axis (a face seen head-on has no depth: until the box shows a
   second face it is taken as deep as it is wide), and the measured centre lies half a footprint behind the
   visible face on each axis along which the box is seen end-on.
4. **Tracks.** A constant-velocity Kalman filter per track on the centre, (x, vx) and (y, vy) each with its own
   covariance (white acceleration of std ``acceleration_noise``); segments are assigned to the nearest
   predicted track within ``gate`` (a segment cut by the edge of a limited field of view only keeps its track
   alive: its visible part says nothing sure about the centre), a segment left over starts a track (at rest,
   velocity std ``initial_speed``), a track is confirmed after ``confirm`` updates and dropped when it has not
   been seen for ``max_coast`` seconds, or when it should have been in view (inside the field of view and the
   range) and was missed ``max_misses`` times in a row.

All of it is elementwise per robot (tracks are arrays (robots, ``max_tracks``, ...)), so one robot's tracks are
the same alone or in a batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from lfd.world.maps import Map
from lfd.world.perception.field import LikelihoodField, scan_points

__all__ = ["TrackerSettings", "Tracks", "Tracker", "no_tracks", "map_tracks"]


@dataclass(frozen=True)
class TrackerSettings:
    """Settings of :class:`Tracker` (lengths [m], times [s]; the module docstring says what each does)."""

    static_tolerance: float = 0.1
    tolerance_per_metre: float = 0.02
    cluster_gap: float = 0.2
    min_points: int = 3
    max_extent: float = 1.2
    min_size: float = 0.1
    max_size: float = 1.0
    gate: float = 0.6
    measurement_noise: float = 0.04
    acceleration_noise: float = 0.5
    initial_speed: float = 0.5
    confirm: int = 3
    max_coast: float = 1.5
    max_misses: int = 3
    max_tracks: int = 4

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"TrackerSettings.{f.name} must be a finite number, got {value!r}")
            if f.type == "int" and (int(value) != value or value < 1):
                raise ValueError(f"TrackerSettings.{f.name} must be a whole number >= 1, got {value!r}")
            if value < 0 or (value == 0 and f.name not in ("static_tolerance", "tolerance_per_metre")):
                raise ValueError(f"TrackerSettings.{f.name} must be positive, got {value!r}")
        if self.min_size > self.max_size:
            raise ValueError(f"TrackerSettings.min_size {self.min_size} exceeds max_size {self.max_size}")


#: The most [m] a footprint grows by its centre's uncertainty (:meth:`Tracks.boxes`). A track out of view
#: coasts on its white-acceleration model, whose standard deviation passes 0.5 m within a second: a footprint
#: grown by that would cover the robot that just turned away from a box standing still, and push it off its way.
MAX_SPREAD = 0.1


@dataclass(frozen=True, eq=False)
class Tracks:
    """Tracked obstacles of n robots, ``m`` slots each (rows of the robots of an observation).

    Attributes
    ----------
    position : ndarray (n, m, 2)
        Estimated centre [m] of each track's footprint.
    velocity : ndarray (n, m, 2)
        Estimated velocity [m/s].
    half_size : ndarray (n, m, 2)
        Half the estimated footprint [m] along x and y (an axis-aligned box round the centre).
    position_var, velocity_var : ndarray (n, m, 2)
        Variances [m², m²/s²] of the centre and the velocity along x and y.
    valid : ndarray of bool (n, m)
        Which slots hold a confirmed track.
    source : str
        Where the tracks came from: ``"scan"`` (the tracker) or ``"map"`` (the map's moving box, for studies).
    """

    position: np.ndarray
    velocity: np.ndarray
    half_size: np.ndarray
    position_var: np.ndarray
    velocity_var: np.ndarray
    valid: np.ndarray
    source: str = "scan"

    @property
    def n(self) -> int:
        return len(self.valid)

    def rows(self, rows) -> Tracks:
        """The tracks of robots ``rows`` (indices into these rows)."""
        rows = np.asarray(rows, dtype=int)
        return Tracks(
            self.position[rows],
            self.velocity[rows],
            self.half_size[rows],
            self.position_var[rows],
            self.velocity_var[rows],
            self.valid[rows],
            self.source,
        )

    def boxes(self, grow: float = 0.0) -> np.ndarray:
        """Footprints (n, m, 4) as xmin, xmax, ymin, ymax [m], each side moved out by ``grow`` [m] plus two
        standard deviations of the centre, at most :data:`MAX_SPREAD` (nan for empty slots)."""
        # made once per grow (the policies ask again within a command), a copy handed out each time
        made = self.__dict__.setdefault("_boxes", {})
        out = made.get(grow)
        if out is None:
            spread = np.minimum(2.0 * np.sqrt(np.maximum(self.position_var, 0.0)), MAX_SPREAD)
            h = self.half_size + grow + spread
            c = self.position
            out = np.empty((*self.valid.shape, 4))
            np.subtract(c[..., 0], h[..., 0], out=out[..., 0])
            np.add(c[..., 0], h[..., 0], out=out[..., 1])
            np.subtract(c[..., 1], h[..., 1], out=out[..., 2])
            np.add(c[..., 1], h[..., 1], out=out[..., 3])
            out[~self.valid] = np.nan
            made[grow] = out
        return out.copy()


def no_tracks(n: int, m: int = 1, source: str = "scan") -> Tracks:
    """``n`` robots with ``m`` empty slots each."""
    z = np.zeros((n, m, 2))
    return Tracks(z, z.copy(), z.copy(), z.copy(), z.copy(), np.zeros((n, m), bool), source)


def map_tracks(map: Map, t: float, n: int) -> Tracks:
    """The map's moving box at time ``t`` [s] as one exact track for each of ``n`` robots (map knowledge, for
    studies): its centre, velocity (0 before ``t_start`` and after ``t_end``) and footprint."""
    mo = map.moving_obstacle
    if mo is None:
        return no_tracks(n, 1, "map")
    moving = mo.t_start <= t < mo.t_end
    pos = np.broadcast_to(mo.center_at(t), (n, 1, 2)).copy()
    vel = np.broadcast_to(np.asarray(mo.velocity, float) if moving else np.zeros(2), (n, 1, 2)).copy()
    half = np.broadcast_to(np.asarray(mo.size, float) / 2, (n, 1, 2)).copy()
    z = np.zeros((n, 1, 2))
    return Tracks(pos, vel, half, z, z.copy(), np.ones((n, 1), bool), "map")


class Tracker:
    """Moving-obstacle tracks of n robots from their scans and pose estimates (see the module docstring).

    Parameters
    ----------
    map : lfd.world.maps.Map
        The known static map and the sensor (range limits, field of view).
    settings : TrackerSettings, optional
    field : LikelihoodField, optional
        The map's likelihood field, when one is at hand.
    """

    def __init__(self, map: Map, settings: TrackerSettings | None = None, field: LikelihoodField | None = None):
        self.map = map
        self.settings = TrackerSettings() if settings is None else settings
        self.field = LikelihoodField(map) if field is None else field
        self.reset(0)

    def reset(self, n: int) -> None:
        """No tracks for ``n`` robots."""
        m = self.settings.max_tracks
        self.n_robots = int(n)
        self.pos = np.zeros((n, m, 2))
        self.vel = np.zeros((n, m, 2))
        self.p_pp = np.zeros((n, m, 2))  # per-axis covariance of (position, velocity)
        self.p_pv = np.zeros((n, m, 2))
        self.p_vv = np.zeros((n, m, 2))
        self.size = np.zeros((n, m, 2))
        self.t = np.zeros((n, m))  # time the state refers to
        self.seen = np.zeros((n, m))  # last update
        self.hits = np.zeros((n, m), dtype=int)
        self.misses = np.zeros((n, m), dtype=int)
        self.alive = np.zeros((n, m), dtype=bool)

    # ----------------------------------------------------------------------------------------------- the filter
    def _predict(self, rows: np.ndarray, t: float) -> None:
        dt = (t - self.t[rows])[..., None]
        q = self.settings.acceleration_noise**2
        pp, pv, vv = self.p_pp[rows], self.p_pv[rows], self.p_vv[rows]
        self.pos[rows] = self.pos[rows] + self.vel[rows] * dt
        self.p_pp[rows] = pp + 2.0 * dt * pv + dt * dt * vv + q * dt**3 / 3.0
        self.p_pv[rows] = pv + dt * vv + q * dt * dt / 2.0
        self.p_vv[rows] = vv + q * dt
        self.t[rows] = t

    def unexplained(self, poses: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """Which readings (k, n_rays) of scans ``ranges`` (k, n_rays) [m] at ray ``angles`` (n_rays,) [rad] from
        ``poses`` (k, 3) the static map does not explain (step 1 of the module docstring): inside the sensor's
        range and the arena, and farther than the tolerance from every wall and box."""
        return self._unexplained(scan_points(poses, ranges, angles), ranges)

    def _unexplained(self, pts: np.ndarray, ranges: np.ndarray) -> np.ndarray:
        cfg, sensor = self.settings, self.map.sensor
        w, h = self.map.arena_size
        inside = (pts[..., 0] > 0) & (pts[..., 0] < w) & (pts[..., 1] > 0) & (pts[..., 1] < h)
        valid = (ranges > sensor.range_min + 1e-6) & (ranges < sensor.range_max - 1e-6) & inside
        tol = cfg.static_tolerance + cfg.tolerance_per_metre * ranges
        return valid & (self.field.distance(pts) > tol)

    def segments(self, poses: np.ndarray, ranges: np.ndarray, angles: np.ndarray):
        """The segments of unexplained points of scans ``ranges`` (k, n_rays) from ``poses`` (k, 3).

        Returns
        -------
        lo, hi : ndarray (k, c, 2)
            Corners [m] of each segment's bounding box (c the most segments of any robot; unused: nan).
        near : ndarray (k, c)
            The segment's nearest range [m] (inf: unused).
        edge : ndarray of bool (k, c)
            Segments that reach the edge of a limited field of view (their extent is cut there).
        unexplained : ndarray of bool (k, n_rays)
            The points the map does not explain.
        """
        cfg, sensor = self.settings, self.map.sensor
        k, n_rays = ranges.shape
        pts = scan_points(poses, ranges, angles)
        free = self._unexplained(pts, ranges)
        if not free.any():  # no segment (what the steps below give then)
            return (
                np.full((k, 1, 2), np.nan),
                np.full((k, 1, 2), np.nan),
                np.full((k, 1), np.inf),
                np.zeros((k, 1), bool),
                free,
            )
        step = np.zeros((k, n_rays))
        step[:, 1:] = np.hypot(*(pts[:, 1:] - pts[:, :-1]).transpose(2, 0, 1))
        joined = np.zeros((k, n_rays), bool)
        joined[:, 1:] = free[:, 1:] & free[:, :-1] & (step[:, 1:] < cfg.cluster_gap)
        starts = free & ~joined
        label = np.cumsum(starts, axis=1) - 1  # segment index within the robot's scan (where free)
        if self.map.sensor.full_circle and n_rays > 1:
            wrap_gap = np.hypot(*(pts[:, 0] - pts[:, -1]).T)
            wraps = free[:, 0] & free[:, -1] & (wrap_gap < cfg.cluster_gap) & (label[:, -1] > 0)
            label = np.where(wraps[:, None] & (label == label[:, -1:]), 0, label)
        c = int(max(1, starts.sum(axis=1).max(initial=0)))
        flat = np.flatnonzero(free.ravel())
        row = flat // n_rays
        idx = row * c + label.ravel()[flat]
        lo = np.full((k * c, 2), np.inf)
        hi = np.full((k * c, 2), -np.inf)
        p = pts.reshape(-1, 2)[flat]
        np.minimum.at(lo, idx, p)
        np.maximum.at(hi, idx, p)
        count = np.bincount(idx, minlength=k * c)
        near = np.full(k * c, np.inf)
        np.minimum.at(near, idx, ranges.ravel()[flat])
        edge = np.zeros(k * c, bool)
        if not sensor.full_circle:
            ray = flat % n_rays
            np.logical_or.at(edge, idx, (ray == 0) | (ray == n_rays - 1))
        extent = hi - lo
        keep = (count >= cfg.min_points) & np.all(extent <= cfg.max_extent, axis=1)
        lo = np.where(keep[:, None], lo, np.nan).reshape(k, c, 2)
        hi = np.where(keep[:, None], hi, np.nan).reshape(k, c, 2)
        return lo, hi, np.where(keep, near, np.inf).reshape(k, c), edge.reshape(k, c), free

    def update(self, t: float, robots, poses, ranges, angles) -> np.ndarray:
        """One scan per robot: ``robots`` (k,) indices, their pose estimates (k, 3) [m, rad], their scans
        ``ranges`` (k, n_rays) [m] at ray ``angles`` (n_rays,) [rad, robot frame], taken at time ``t`` [s].
        Returns which readings (k, n_rays) the map does not explain (:meth:`unexplained`)."""
        rows = np.asarray(robots, dtype=int)
        if len(rows) == 0:
            return np.zeros(np.shape(ranges), bool)
        poses = np.asarray(poses, float).reshape(-1, 3)
        ranges = np.asarray(ranges, float).reshape(len(rows), -1)
        angles = np.asarray(angles, float)
        self._predict(rows, t)
        lo, hi, near, edge, unexplained = self.segments(poses, ranges, angles)
        # a robot with no segment and no live track only has its counts cleared; the others' update is row by row
        busy = np.isfinite(near).any(axis=1) | self.alive[rows].any(axis=1)
        if not busy.all():
            self.hits[rows[~busy]] = 0
            self.misses[rows[~busy]] = 0
            if busy.any():
                self._assign(t, rows[busy], poses[busy], lo[busy], hi[busy], near[busy], edge[busy])
        else:
            self._assign(t, rows, poses, lo, hi, near, edge)
        return unexplained

    def _assign(self, t, rows, poses, lo, hi, near, edge) -> None:
        """Steps 3-5 of the module docstring for robots ``rows`` with their segments (:meth:`segments`)."""
        cfg = self.settings
        k, c = near.shape
        seg_ok = np.isfinite(near)
        extent = np.where(seg_ok[..., None], hi - lo, 0.0)
        mid = np.where(seg_ok[..., None], 0.5 * (lo + hi), np.inf)
        used = ~seg_ok
        alive = self.alive[rows]
        pos = self.pos[rows]
        assigned = np.full((k, cfg.max_tracks), -1)
        # confirmed tracks choose first, then tentative ones, each the nearest free segment within the gate
        order = np.argsort(-(self.hits[rows] * alive), axis=1, kind="stable")
        ar = np.arange(k)
        for j in range(cfg.max_tracks):
            slot = order[:, j]
            p = pos[ar, slot]
            d = np.hypot(mid[..., 0] - p[:, None, 0], mid[..., 1] - p[:, None, 1])
            d = np.where(used, np.inf, d)
            best = np.argmin(d, axis=1)
            ok = alive[ar, slot] & (d[ar, best] < cfg.gate + self.size[rows][ar, slot].max(axis=1) / 2)
            assigned[ar[ok], slot[ok]] = best[ok]
            used[ar[ok], best[ok]] = True
        got = assigned >= 0
        gi = np.maximum(assigned, 0)
        seg_lo = np.take_along_axis(lo, gi[..., None], axis=1)
        seg_hi = np.take_along_axis(hi, gi[..., None], axis=1)
        seg_ext = np.take_along_axis(extent, gi[..., None], axis=1)
        size = self.size[rows]
        size = np.where(got[..., None], np.clip(np.maximum(size, seg_ext), cfg.min_size, cfg.max_size), size)
        z = self._centre(seg_lo, seg_hi, size, poses[:, None, :2])
        # a segment cut by the edge of the view keeps its track alive but says nothing sure about its centre
        cut = np.take_along_axis(edge, gi, axis=1)
        self._correct(rows, got & ~cut, z, np.full(got.shape, cfg.measurement_noise))
        self.size[rows] = np.where((got & ~cut)[..., None], size, self.size[rows])
        size = self.size[rows]
        hits = self.hits[rows] + (got & ~cut)
        misses = np.where(got, 0, self.misses[rows] + (alive & ~got & self._in_view(rows, poses)))
        seen = np.where(got, t, self.seen[rows])
        dead = alive & ~got & ((misses >= cfg.max_misses) | (t - seen > cfg.max_coast) | (hits < cfg.confirm))
        alive = alive & ~dead
        # segments left over start tracks in free slots, nearest first
        fresh = ~used
        rank_seg = np.argsort(np.where(fresh, near, np.inf), axis=1, kind="stable")
        n_fresh = fresh.sum(axis=1)
        free_slots = np.argsort(alive, axis=1, kind="stable")  # free slots first
        n_free = (~alive).sum(axis=1)
        new_pos, new_size = self.pos[rows], size
        born = np.zeros_like(alive)
        for j in range(min(cfg.max_tracks, c)):
            ok = (j < n_fresh) & (j < n_free)
            s, slot = rank_seg[:, j], free_slots[:, j]
            r = ar[ok]
            e = extent[r, s[ok]]
            sq = np.clip(np.maximum(e, e.max(axis=1, keepdims=True)), cfg.min_size, cfg.max_size)
            new_size[r, slot[ok]] = sq
            new_pos[r, slot[ok]] = self._centre(lo[r, s[ok]], hi[r, s[ok]], sq, poses[r, :2])
            born[r, slot[ok]] = True
        sig2 = cfg.measurement_noise**2
        self.pos[rows] = np.where(born[..., None], new_pos, self.pos[rows])
        self.size[rows] = np.where(born[..., None], new_size, self.size[rows])
        for name, value in (("vel", 0.0), ("p_pp", sig2), ("p_pv", 0.0), ("p_vv", cfg.initial_speed**2)):
            arr = getattr(self, name)
            arr[rows] = np.where(born[..., None], value, arr[rows])
        self.t[rows] = t
        self.seen[rows] = np.where(born, t, seen)
        self.hits[rows] = np.where(born, 1, np.where(alive, hits, 0))
        self.misses[rows] = np.where(born | ~alive, 0, misses)
        self.alive[rows] = alive | born

    @staticmethod
    def _centre(lo, hi, size, robot):
        """The centre of a footprint of ``size`` whose visible part spans [lo, hi], seen from ``robot``: on each
        axis the hidden part lies beyond the visible one."""
        mid = 0.5 * (lo + hi)
        short = (hi - lo) < size
        behind_lo = robot < lo  # the robot is below the segment on this axis: the box extends upward
        behind_hi = robot > hi
        c = np.where(short & behind_lo, lo + size / 2, np.where(short & behind_hi, hi - size / 2, mid))
        return c

    def _correct(self, rows, got, z, sigma) -> None:
        """The Kalman update of the assigned tracks with measured centres z (k, m, 2) of std ``sigma`` (k, m) [m],
        per axis."""
        r2 = (sigma**2)[..., None]
        pp, pv, vv = self.p_pp[rows], self.p_pv[rows], self.p_vv[rows]
        s = pp + r2
        kp, kv = pp / s, pv / s
        innov = np.where(got[..., None], z - self.pos[rows], 0.0)
        g = got[..., None]
        self.pos[rows] = self.pos[rows] + kp * innov
        self.vel[rows] = self.vel[rows] + kv * innov
        self.p_pp[rows] = np.where(g, (1.0 - kp) * pp, pp)
        self.p_pv[rows] = np.where(g, (1.0 - kp) * pv, pv)
        self.p_vv[rows] = np.where(g, vv - kv * pv, vv)

    def _in_view(self, rows, poses) -> np.ndarray:
        """Whether each track's centre (k, m) lies where the scan sees: within range, and for a limited field of
        view inside it (less 5° either side)."""
        sensor = self.map.sensor
        d = self.pos[rows] - poses[:, None, :2]
        r = np.hypot(d[..., 0], d[..., 1])
        ok = (r > sensor.range_min + 0.2) & (r < sensor.range_max - 0.3)
        if not sensor.full_circle:
            bearing = np.arctan2(d[..., 1], d[..., 0]) - poses[:, None, 2]
            bearing = np.angle(np.exp(1j * bearing))
            ok &= np.abs(bearing) < 0.5 * sensor.fov - math.radians(5.0)
        return ok

    # -------------------------------------------------------------------------------------------------- readout
    def tracks(self, t: float, robots) -> Tracks:
        """The confirmed tracks of ``robots`` (k,) predicted to time ``t`` [s] (the filter's state unchanged)."""
        rows = np.asarray(robots, dtype=int)
        dt = (t - self.t[rows])[..., None]
        q = self.settings.acceleration_noise**2
        vv = self.p_vv[rows]
        vel = self.vel[rows]
        return Tracks(
            self.pos[rows] + vel * dt,
            vel,
            self.size[rows] / 2,
            self.p_pp[rows] + 2.0 * dt * self.p_pv[rows] + dt * dt * vv + q * dt**3 / 3.0,
            vv + q * dt,
            self.alive[rows] & (self.hits[rows] >= self.settings.confirm),
            "scan",
        )
