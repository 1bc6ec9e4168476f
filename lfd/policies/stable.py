"""The stable policy: a learned stable dynamical system on the goal delta, modulated by the sensed obstacle, mapped
to (v, ω) by the unicycle mapping.

Every command period the field ``f(x − g)`` of a :class:`lfd.models.stable.StableDS` fitted in goal-relative
coordinates is scaled up to a speed floor, modulated (:mod:`lfd.policies.modulation`) by the nearest remembered
scan point (a surface through it facing the robot), by the tracked moving obstacles (each footprint moving at its
tracked velocity, :mod:`lfd.world.perception.tracking`), by the map's boxes when they are known (a study), and
turned round a sensed surface on the side the learned path takes; then the unicycle's v is capped so its heading
approaches no obstacle faster than the modulated flow does, and by the guard every policy has
(:mod:`lfd.policies.guard`).
``docs/notes/stable_policy.md`` has the rules in full (memory, the side to pass, the moving box, the obstacle's
speed) with the trials behind the defaults.

What is proven and what is measured
    Proven, for the planar field alone in continuous time: the fitted field's Lyapunov function decreases along
    its flow, so the flow reaches the goal from anywhere (:mod:`lfd.models.stable`); scaling it by a factor ≥ 1
    keeps that. The policy is distilled from that field, not covered by it: the modulation's impenetrability holds
    for the modulated planar flow around convex surfaces, and the side rule, which reverses the tangential flow
    on one side, leaves that theorem's setting; the unicycle mapping (v = |u| cos e while the heading turns
    toward u) can make V rise during a turn; control is discrete at the command rate; and the approach cap lets
    the heading close on a surface at up to ``HEADING_SLACK`` v even at zero gap. Whether the robot reaches the
    goal without contact is therefore measured (notebook 06, ``lfd rollout --policy stable``), not guaranteed.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import numbers
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from lfd.metrics import clip
from lfd.models.gmr import GMR
from lfd.models.mixture import Mixture
from lfd.models.stable import StableDS
from lfd.policies.base import Limits, Observation, UnicyclePolicy, check_fields, one_robot
from lfd.policies.guard import Guard
from lfd.policies.modulation import (
    box_gamma,
    box_gamma_one,
    boxes_gamma_columns,
    modulate_planar,
    modulate_planar_one,
    orient_tangent_columns,
    orient_tangent_one,
    side_reference_columns,
    side_reference_one,
)
from lfd.policies.unicycle import fclip, fcos, fhypot, fmax, fmin, fsin
from lfd.world.maps import Sensor

__all__ = ["StablePolicy", "StableSettings", "stable_from_mixture"]


def _used_slots(tracks) -> list[int]:
    """The track slots that hold a track for some robot. An empty slot is an obstacle at Γ = inf for every robot:
    no weight, no modulation, no cap, and (its weight factor 1 exactly) no change to the others', so leaving it
    out gives the same numbers and spares a robot alone the modulation of four absent boxes every period."""
    return np.flatnonzero(tracks.valid.any(axis=0)).tolist()


#: The v cap lets the robot approach an obstacle at this fraction of its speed on top of what it allows (a
#: heading 3° off a wall the field slides along): exactly along the modulated flow, which is tangential on the
#: margin, the heading's approach is nil only to rounding, and a cap of 0 there held robots still for good.
HEADING_SLACK = 0.05

#: A sensed point this close [m] to the known moving box is taken as the box's (three depth-noise sigmas and more).
BOX_MATCH = 0.12


@dataclass(frozen=True)
class StableSettings:
    """Settings of :class:`StablePolicy`.

    Attributes
    ----------
    limits : Limits
        The robot's command period and speed limits.
    sensor : lfd.world.maps.Sensor, optional
        The depth sensor. A reading at or beyond ``range_max`` is nothing seen; one at or below ``range_min`` says
        only "something nearer" (its point is remembered as a guess, which modulates but chooses no side and gives
        no speed); a nearest point at the edge of the field of view (``fov``, ``n_rays``; none when
        ``full_circle``) is not the surface's nearest point, and gives no speed. None: every finite reading is a
        point, seen in full.
    k_heading : float
        Heading gain [1/s] of the unicycle mapping.
    speed_gain : float
        Scales the learned field (1: the demonstrations' speeds).
    min_speed, goal_radius : float
        Speed floor [m/s] of the field, reached ``goal_radius`` [m] from the goal and ramped down to 0 at it (0:
        none): where the demonstrations started at rest the learned field is a few cm/s. Scaling f by
        ``α(x) = max(1, floor(x) / |f(x)|) ≥ 1`` keeps its direction and its Lyapunov function.
    safe_distance : float
        Sensed range [m] (from the robot's centre) at which the modulation stops any approach (Γ = 1).
    reactivity : float
        ρ >= 1 of the modulation.
    cutoff : float
        The modulation acts only where Γ < 1 + cutoff.
    approach_rate : float
        [1/s] The v cap lets the heading approach an obstacle this many times the gap [m] to its margin faster
        than the modulated flow does (see :meth:`StablePolicy.commands`).
    max_obstacle_speed, jump : float
        Clip [m/s] of the sensed surface's normal speed estimated from successive nearest readings, and the
        change [m] of its normal position between two scans beyond which the estimate is dropped (another face
        became the nearest). 0 (default): the sensed surface is static and what moves comes from the
        observation's tracks (:mod:`lfd.world.perception.tracking`), with their velocity: under depth noise and
        a filtered pose the reading-to-reading estimate is mostly noise, an approach of up to the clip that
        holds robots still (``docs/notes/stable_policy.md``).
    memory, memory_distance : float
        A sensed point is remembered for ``memory`` [s] (0: only the current reading) and until the robot has
        driven ``memory_distance`` [m] since (odometry drifts with distance; a robot turning on the spot must not
        forget the wall beside it): the scan sees ahead only, so a wall the robot turns along leaves its view.
    memory_points : int
        At most this many points per robot; a new point replaces a forgotten one, else the farthest.
    side_angle, side_lookahead, side_scale : float
        The side to pass a sensed surface: the reference direction leans ``side_angle`` [rad] toward the side
        where the learned path point ``side_lookahead`` [m] (along the path) past the robot's place on it lies;
        ``side`` is that point's offset along the surface over ``side_scale`` [m], clipped to [−1, 1]. Within
        ``side_lookahead`` of the goal, remembered points beyond the ball round the goal through the robot do not
        count (:meth:`StablePolicy._nearest_point`).
    box_distance, moving_distance : float
        Distance [m] from the robot's centre to a known static box / to the known moving box at which its
        modulation stops any approach.
    guard : lfd.policies.guard.Guard
        The guard on v every command passes last: no motion into a sensed obstacle (:mod:`lfd.policies.guard`).
    """

    limits: Limits = Limits()
    sensor: Sensor | None = None
    k_heading: float = 4.0
    speed_gain: float = 1.0
    min_speed: float = 0.15
    goal_radius: float = 0.5
    safe_distance: float = 0.45
    reactivity: float = 1.0
    cutoff: float = 2.0
    approach_rate: float = 1.0
    max_obstacle_speed: float = 0.0
    jump: float = 0.15
    memory: float = 10.0
    memory_distance: float = 1.5
    memory_points: int = 48
    side_angle: float = math.radians(60.0)
    side_lookahead: float = 1.0
    side_scale: float = 0.05
    box_distance: float = 0.35
    moving_distance: float = 0.5
    guard: Guard = Guard()

    def __post_init__(self):
        if not isinstance(self.limits, Limits):
            raise ValueError(f"StableSettings.limits must be a Limits, got {self.limits!r}")
        if not isinstance(self.guard, Guard):
            raise ValueError(f"StableSettings.guard must be a lfd.policies.guard.Guard, got {self.guard!r}")
        if self.sensor is not None and not isinstance(self.sensor, Sensor):
            raise ValueError(f"StableSettings.sensor must be a lfd.world.maps.Sensor, got {self.sensor!r}")
        positive = ("k_heading", "speed_gain", "goal_radius", "safe_distance", "cutoff", "jump", "side_scale")
        check_fields(self, positive=(*positive, "box_distance", "moving_distance"))
        non_negative = ("min_speed", "approach_rate", "max_obstacle_speed", "memory", "memory_distance")
        check_fields(self, non_negative=(*non_negative, "side_lookahead"), finite=("reactivity", "side_angle"))
        if not (self.reactivity >= 1):
            raise ValueError(f"StableSettings.reactivity must be at least 1, got {self.reactivity!r}")
        if not (0 <= self.side_angle < math.pi / 2):
            raise ValueError(f"StableSettings.side_angle must be in [0, pi/2) rad, got {self.side_angle!r}")
        if (
            isinstance(self.memory_points, bool)
            or not isinstance(self.memory_points, numbers.Integral)
            or self.memory_points < 1
        ):
            raise ValueError(f"StableSettings.memory_points must be a whole number >= 1, got {self.memory_points!r}")


class StablePolicy(UnicyclePolicy):
    """(v, ω) from a stable field on the goal delta, modulated by the sensed obstacle (and known boxes).

    Parameters
    ----------
    model : lfd.models.stable.StableDS
        Fitted on positions relative to the goal (``x − g``) and planar velocities [m/s], target the origin.
    goal : array-like (2,)
        Goal position [m].
    settings : StableSettings, optional
    path : array (N, 2) or False, optional
        The learned path, positions relative to the goal in the order travelled (default: the model's
        ``reference_path_``, which :func:`stable_from_mixture` records: the GMR mean; False: none). It chooses the
        side to pass a sensed surface; without it the modulation is symmetric.
    moving_obstacle : lfd.world.maps.MovingObstacle, optional
        The map's moving box, known (footprint and velocity at every t of the rollout's clock): a second obstacle
        with its centre as reference point. Scan points on it are not remembered. Map knowledge, for studies;
        by default the moving obstacles are the observation's tracks (:attr:`Observation.tracks`), each modulating
        the field the same way with its tracked footprint and velocity.
    known_boxes : sequence of lfd.world.maps.Box
        The map's static boxes, known (for studies; default none: they are sensed). Each modulates the field with
        a reference point: its centre, or for a box that touches the arena's border the middle of the face on
        the border, so the flow goes round the box's free end.
    arena_size : (width, height), optional
        The arena [m], for the reference points of ``known_boxes``.
    """

    Settings = StableSettings

    def __init__(
        self,
        model,
        goal,
        settings: StableSettings | None = None,
        *,
        path=None,
        moving_obstacle=None,
        known_boxes=(),
        arena_size=None,
    ):
        super().__init__(goal, StableSettings() if settings is None else settings)
        settings = self.settings
        if not hasattr(model, "predict") or getattr(model, "n_features_in_", 2) != 2:
            raise ValueError("the stable policy needs a fitted 2-D lfd.models.stable.StableDS")
        self.model = model
        self._field = getattr(model, "predict_rows", None) or model.predict
        # predict_rows of one row on Python floats, the same bits (a robot alone: no numpy pass per component)
        row = getattr(model, "predict_row", None)
        self._field_row = row if row is not None and self._field == getattr(model, "predict_rows", None) else None
        sensor = settings.sensor
        self._range_max = None if sensor is None else sensor.range_max
        self._range_min = None if sensor is None else sensor.range_min
        self._edge = None
        if sensor is not None and not sensor.full_circle:
            n_rays = sensor.n_rays
            self._edge = 0.5 * float(sensor.fov) * (1.0 - (1.0 / (int(n_rays) - 1) if n_rays and n_rays > 1 else 1e-9))
        if path is None:
            path = getattr(model, "reference_path_", None)
        self.path = None if path is None or path is False else np.asarray(path, float).reshape(-1, 2)
        if self.path is not None:
            if len(self.path) < 2 or not np.all(np.isfinite(self.path)):
                raise ValueError(f"path must be at least 2 finite points (N, 2), got shape {self.path.shape}")
            step = np.hypot(*np.diff(self.path, axis=0).T)
            self._arc = np.concatenate([[0.0], np.cumsum(step)])
            self._path_one = _path_tables(self.path, self._arc, self.settings)
            self._ahead_index = np.asarray(self._path_one[4], dtype=int)
        if moving_obstacle is not None and not hasattr(moving_obstacle, "box_at"):
            raise ValueError(f"moving_obstacle must be a map's MovingObstacle, got {type(moving_obstacle).__name__}")
        self.moving_obstacle = moving_obstacle
        self.known_boxes = tuple(known_boxes)
        self._references = [reference_point(b, arena_size) for b in self.known_boxes]
        self._tan_side = np.tan(settings.side_angle)
        self.reset()

    @classmethod
    def for_map(cls, model, map, settings: StableSettings | None = None, *, obstacles: str = "sensed", **options):
        """The policy on ``map`` (its goal, limits and sensor) from a :class:`lfd.models.stable.StableDS`, or from
        a time-driven :class:`lfd.models.mixture.Mixture` (what ``lfd fit`` writes), distilled by
        :func:`stable_from_mixture` (which also records the GMR path that chooses the side to pass surfaces).

        ``obstacles="map"`` (for studies) gives it the map's static boxes (``known_boxes``); ``"sensed"`` (default)
        only the depth scan. ``options`` (``path``, ``moving_obstacle``) go to the constructor."""

        if obstacles not in ("sensed", "map"):
            raise ValueError(f"obstacles must be 'sensed' or 'map', got {obstacles!r}")
        if obstacles == "map":
            options.setdefault("known_boxes", map.boxes)
            options.setdefault("arena_size", map.arena_size)
        if isinstance(model, Mixture):
            model = _distilled(model)
        return super().for_map(model, map, settings, **options)

    # ------------------------------------------------------------------------------------------ per-robot memory
    def reset(self, robots=1) -> None:
        """Start an episode for ``robots`` (a count, or start poses (n, 3)): every robot's memory afresh."""
        super().reset(robots)
        n, cap = self.n_robots, self.settings.memory_points
        self._last_t = np.full(n, -np.inf)  # time of the last new range reading
        self._last_d = np.full(n, np.nan)  # that range (nan: none)
        self._last_p = np.zeros((n, 2))  # its point (odometry frame)
        self._last_inner = np.zeros(n, bool)  # whether it was inside the field of view's edge
        self._speed = np.zeros(n)  # estimated n·ẋ_o [m/s]
        self._points = np.zeros((n, cap, 5))  # remembered points t, x, y, guess, odometer (t = −inf: empty)
        self._points[:, :, 0] = -np.inf
        self._odometer = np.zeros(n)  # distance driven [m]
        self._last_x = np.full((n, 2), np.nan)  # position at the last command (nan: none)
        self._path_index = np.zeros(n, int)  # place on the learned path (index)

    def remembered_points(self, robot: int = 0, t: float | None = None) -> np.ndarray:
        """The points (k, 3: t, x, y) robot ``robot`` remembers (at time ``t``: those not forgotten yet)."""
        if robot >= self.n_robots:
            return np.empty((0, 3))
        pts = self._points[robot]
        keep = np.isfinite(pts[:, 0])
        if t is not None:
            keep &= self._valid(pts[None], t, self._odometer[[robot]])[0]
        return pts[keep][np.argsort(pts[keep, 0], kind="stable"), :3]

    def _valid(self, pts, t, odometer):
        """Which of the points (n, cap, 5) are remembered at time t with the robots' odometers (n,)."""
        settings = self.settings
        return (pts[:, :, 0] >= t - settings.memory) & (odometer[:, None] - pts[:, :, 4] <= settings.memory_distance)

    # ------------------------------------------------------------------------------------------------- commands
    def commands(self, observation: Observation) -> tuple[np.ndarray, np.ndarray]:
        """(v [m/s], ω [rad/s]) (n,) for the robots of ``observation``, each as if alone (elementwise arithmetic
        only); each robot's memory (scan points, last reading, place on the path) is updated.

        The observation's time ``t`` [s] times the moving box, the memory and the obstacle's speed. ``last_``:
        ``phase`` (t), ``u`` (n, 2) the modulated field, ``field`` (n, 2) the learned one (with the speed floor),
        ``modulated``, ``obstacle_speed``, ``side`` (the side chosen for the sensed surface).
        """
        slot = self.robot_rows(observation)
        odo, d_obs, bearing = observation.odometry, observation.obstacle_distance, observation.obstacle_bearing
        n = len(odo)
        t = observation.t
        cfg = self.settings
        if n == 0:
            empty = np.empty(0)
            self.last_ = dict(
                phase=empty,
                u=np.empty((0, 2)),
                field=np.empty((0, 2)),
                modulated=np.empty(0, bool),
                obstacle_speed=empty,
                side=empty,
                guarded=np.empty(0, bool),
            )
            return empty, empty
        x1, x2, theta = odo[:, 0], odo[:, 1], odo[:, 2]
        last = self._last_x[slot]
        step = np.hypot(x1 - last[:, 0], x2 - last[:, 1])
        self._odometer[slot] = self._odometer[slot] + np.where(np.isfinite(step), step, 0.0)
        self._last_x[slot] = odo[:, :2]
        g1, g2 = self.goal.tolist()
        z = np.empty((n, 2))
        z1 = np.subtract(x1, g1, out=z[:, 0])
        z2 = np.subtract(x2, g2, out=z[:, 1])
        if n == 1 and self._field_row is not None:
            f = cfg.speed_gain * np.array([self._field_row(z[0].tolist())], float)
        else:
            f = cfg.speed_gain * np.asarray(self._field(z), float).reshape(n, 2)
        to_goal = np.hypot(z1, z2)
        f = field = self._speed_floor(f, to_goal)

        # the sensed point, its approach speed, and the memory
        seen = np.isfinite(d_obs) & ((d_obs < self._range_max) if self._range_max is not None else True)
        blind = seen & (d_obs <= self._range_min) if self._range_min is not None else np.zeros(n, bool)
        d = np.where(seen, d_obs, 1.0)
        a = theta + bearing
        c1, c2 = -np.cos(a), -np.sin(a)  # from the obstacle point to the robot
        p1, p2 = x1 - d * c1, x2 - d * c2
        tracks = observation.tracks
        boxes = self._boxes_at(t)
        used = [] if tracks is None else _used_slots(tracks)
        footprints = tracks.boxes() if used else None
        on_box = self._on_track(tracks, footprints, used, p1, p2)
        if boxes:
            on_box |= self._on_known_box(boxes, p1, p2)
        on_box &= seen
        speed = self._update_speed(slot, t, seen, d, p1, p2, c1, c2, bearing, blind)
        vn = np.where(on_box, 0.0, np.maximum(speed, 0.0))  # only an approach counts; known boxes: their own
        pts = self._points[slot]
        valid = self._valid(pts, t, self._odometer[slot])
        self._remember(slot, t, seen & ~on_box, p1, p2, blind, valid, x1, x2, pts)
        gamma, s1, s2, guessed = self._nearest_point(slot, t, x1, x2, to_goal)
        ahead = self._path_ahead(slot, z1, z2)
        # every known box (static boxes first, then the moving one), then the tracks: (Γ, n1, n2, r1, r2, velocity)
        obstacles = self._known_obstacles(boxes, x1, x2)
        obstacles += self._track_obstacles(tracks, used, footprints, x1, x2)
        # within the cutoff the flow along a surface goes the path's way (fully up to half the cutoff, fading to
        # nothing at it): each known static box's (its reference point already sends the blocked part round its
        # free end), then the sensed one's, whose blocked part goes that way too (the leaning reference)
        # (the same reach as for a sensed surface: distances over safe_distance, not over box_distance)
        f1, f2 = f[:, 0], f[:, 1]
        for gb, nb1, nb2, _, _, _ in obstacles[: len(self.known_boxes)]:
            gs = gb * cfg.box_distance / cfg.safe_distance
            side = self._side(ahead, nb1, nb2, gs < 1.0 + cfg.cutoff) * self._fade(gs)
            f1, f2 = orient_tangent_columns(f1, f2, nb1, nb2, side)
        side = self._side(ahead, s1, s2, np.isfinite(gamma))
        f1, f2 = orient_tangent_columns(f1, f2, s1, s2, side * self._fade(gamma))
        f = np.empty((n, 2))
        f[:, 0], f[:, 1] = f1, f2
        # the lean only outside the margin and for a point seen (inside, getting out along the normal comes first;
        # a guessed point's normal may be far off the surface's)
        lean = np.where((gamma >= 1.0) & ~guessed, side, 0.0)

        # every obstacle: known boxes, tracks, then the sensed surface, as columns of Γ (n, m), normals,
        # reference directions and velocities (n, m, 2)
        m = len(obstacles) + 1
        G, N, R, V = np.empty((n, m)), np.empty((n, m, 2)), np.empty((n, m, 2)), np.empty((n, m, 2))
        for j, (gj, n1, n2, r1, r2, vj) in enumerate(obstacles):
            G[:, j], N[:, j, 0], N[:, j, 1], R[:, j, 0], R[:, j, 1], V[:, j] = gj, n1, n2, r1, r2, vj
        G[:, -1], N[:, -1, 0], N[:, -1, 1] = gamma, s1, s2
        R[:, -1, 0], R[:, -1, 1] = side_reference_columns(s1, s2, lean, self._tan_side)
        V[:, -1, 0], V[:, -1, 1] = vn * s1, vn * s2
        active = 1.0 + cfg.cutoff > G
        modulated = active.any(axis=1)
        some = bool(modulated.any())
        if some:
            u = modulate_planar(f, G, N, V, reference=R, reactivity=cfg.reactivity, cutoff=cfg.cutoff)
            u = np.where(modulated[:, None], u, f)
        else:  # (no obstacle within the cutoff of any robot: the field as it is, and no cap)
            u = f
        v, w = self.to_unicycle(u, theta)
        if some:
            scales = [scale for _, _, _, scale in boxes] + [cfg.moving_distance] * (m - 1 - len(boxes))
            gaps = (G - 1.0) * np.array([*scales, cfg.safe_distance])
            v = self._cap_approach(v, theta, u, N, active, gaps)
        capped = v
        v = self.guarded(observation, v)
        self.last_ = dict(
            phase=np.full(n, t),
            u=u,
            field=field,
            modulated=modulated,
            obstacle_speed=np.asarray(self._speed[slot], float),
            side=side,
            guarded=v < capped,
        )
        return v, w

    def _speed_floor(self, f, to_goal):
        """The field f (n, 2) scaled up to the speed floor at distances ``to_goal`` (n,) [m] from the goal."""
        if self.settings.min_speed == 0:
            return f
        floor = self.settings.min_speed * np.minimum(to_goal / self.settings.goal_radius, 1.0)
        speed = np.hypot(f[:, 0], f[:, 1])
        alpha = np.where(speed > 0, np.maximum(floor / np.where(speed > 0, speed, 1.0), 1.0), 1.0)
        return f * alpha[:, None]

    def _update_speed(self, slot, t, seen, d, p1, p2, c1, c2, bearing, blind):
        """The obstacle's speed along the normal from the motion of the nearest point between new readings:
        ``n·(p_t − p_prev) / Δt`` (a flat face that only slides through the view as the robot turns does not
        move along its normal). Readings at the view's edge, jumps (another face became the nearest) and
        nothing seen give 0."""
        last_d, last_t, last_p = self._last_d[slot], self._last_t[slot], self._last_p[slot]
        last_inner = self._last_inner[slot]
        new = seen & (d != last_d)
        prev = new & np.isfinite(last_d) & (t > last_t)
        inner = ~blind if self._edge is None else ~blind & (np.abs(bearing) < self._edge)
        dn = c1 * (p1 - last_p[:, 0]) + c2 * (p2 - last_p[:, 1])
        ok = prev & inner & last_inner & (np.abs(dn) <= self.settings.jump)
        dt = np.where(prev, t - last_t, 1.0)
        estimate = clip(dn / dt, -self.settings.max_obstacle_speed, self.settings.max_obstacle_speed)
        speed = np.where(ok, estimate, np.where(prev | ~seen, 0.0, self._speed[slot]))
        self._speed[slot] = speed
        self._last_t[slot] = np.where(new, t, last_t)
        self._last_d[slot] = np.where(new, d, np.where(seen, last_d, np.nan))
        p = np.empty((len(p1), 2))
        p[:, 0], p[:, 1] = p1, p2
        self._last_p[slot] = np.where(new[:, None], p, last_p)
        self._last_inner[slot] = np.where(new, inner, last_inner)
        return speed

    def _remember(self, slot, t, keep, p1, p2, blind, valid, x1, x2, pts) -> None:
        """Store the new points (those of blind readings, at the minimum range, flagged as guesses) in place of
        a forgotten point, else of the one farthest from the robot; ``pts`` (n, cap, 5) are the robots' points
        now and ``valid`` which of them are remembered."""
        if not keep.any():
            return
        if keep.all():
            rows = slot
        else:
            rows, pts, valid = slot[keep], pts[keep], valid[keep]
            p1, p2, blind, x1, x2 = p1[keep], p2[keep], blind[keep], x1[keep], x2[keep]
        far = np.where(valid, np.hypot(x1[:, None] - pts[:, :, 1], x2[:, None] - pts[:, :, 2]), np.inf)
        at = far.argmax(axis=1)
        new = np.empty((len(rows), 5))
        new[:, 0], new[:, 1], new[:, 2], new[:, 3], new[:, 4] = t, p1, p2, blind, self._odometer[rows]
        self._points[rows, at] = new

    def _nearest_point(self, slot, t, x1, x2, to_goal):
        """Γ (inf: none within the cutoff), the unit normal of each robot's nearest remembered point, and
        whether that point is a guess (a blind reading); ``to_goal`` (n,) the robots' distances [m] to the goal.

        Within ``side_lookahead`` of the goal (where the learned path ahead is the goal itself), points that lie
        ``safe_distance`` or more beyond the ball round the goal through the robot (``|p − g| − |x − g| ≥
        safe_distance``) do not count: the last stretch in need not pass them, and a wall behind the goal, or a
        box the robot has left behind, would otherwise turn the small field's tangential part against itself
        (:func:`~lfd.policies.modulation.orient_tangent` stops it at half the fade) and hold the robot short of
        the goal. Farther out the way in may lead away from the goal (round a box), so every point counts."""
        settings = self.settings
        pts = self._points[slot]  # (n, cap, 5)
        q1, q2 = x1[:, None] - pts[:, :, 1], x2[:, None] - pts[:, :, 2]
        in_play = self._valid(pts, t, self._odometer[slot])
        close = to_goal < settings.side_lookahead
        if close.any():  # (else no point is behind)
            g1, g2 = self.goal.tolist()
            beyond = np.hypot(pts[:, :, 1] - g1, pts[:, :, 2] - g2) - to_goal[:, None]
            in_play &= ~(close[:, None] & (beyond >= settings.safe_distance))
        dist = np.where(in_play, np.hypot(q1, q2), np.inf)
        i = dist.argmin(axis=1)
        rows = np.arange(len(slot))
        dmin = dist[rows, i]
        gamma = dmin / settings.safe_distance
        ok = (gamma < 1.0 + settings.cutoff) & (dmin > 1e-9)
        safe = np.where(ok, dmin, 1.0)
        return (
            np.where(ok, gamma, np.inf),
            np.where(ok, q1[rows, i] / safe, 1.0),
            np.where(ok, q2[rows, i] / safe, 0.0),
            ok & (pts[rows, i, 3] > 0),
        )

    def _path_ahead(self, slot, z1, z2):
        """Offsets (two arrays (n,)) from the robots to the path point ``side_lookahead`` m past their place on
        the path (None without a path). Each robot's place is the nearest path point within ``side_lookahead`` +
        0.5 m (along the path) of its place at the last command, starting from the path's start (as the
        time-driven policy's phase does): the straight-line nearest point of the whole path can lie on the far side
        of a wall (beside box A's upper half: the path's climb behind it)."""
        if self.path is None:
            return None
        P, arc = self.path, self._arc
        dist = np.hypot(z1[:, None] - P[None, :, 0], z2[:, None] - P[None, :, 1])
        window = np.abs(arc[None, :] - arc[self._path_index[slot]][:, None]) <= self.settings.side_lookahead + 0.5
        k = np.where(window, dist, np.inf).argmin(axis=1)
        self._path_index[slot] = k
        j = self._ahead_index[k]
        return P[j, 0] - z1, P[j, 1] - z2

    def _side(self, ahead, n1, n2, near):
        """Which end of a surface (unit normals n) to pass, in [−1, 1] along its tangent (−n₂, n₁): the offset of
        the path point ahead along it, over ``side_scale`` (0 without a path, or where not ``near``)."""
        if ahead is None:
            return np.zeros(len(n1))
        along = -n2 * ahead[0] + n1 * ahead[1]
        return np.where(near, clip(along / self.settings.side_scale, -1.0, 1.0), 0.0)

    def _fade(self, gamma):
        """1 up to Γ = 1 + cutoff / 2, 0 from Γ = 1 + cutoff on (and for no obstacle), linear between."""
        g = np.where(np.isfinite(gamma), gamma, 1e9)
        return clip((1.0 + self.settings.cutoff - g) / (0.5 * self.settings.cutoff), 0.0, 1.0)

    def _cap_approach(self, v, theta, u, normals, active, gaps):
        """v, lowered so the robot's own velocity ``v h`` (h its heading) approaches no obstacle faster than the
        modulated field ``u`` does, give or take ``approach_rate`` times the gap g [m] to the obstacle's margin
        (Γ = 1), and ``HEADING_SLACK`` v: ``v h·n ≥ min(u·n, 0) − approach_rate · max(g, 0) − HEADING_SLACK v``
        for each active obstacle's normal n. The
        unicycle drives along its heading while it turns toward u; without the cap it would drive into a wall it
        is turning away from, and the modulation's "never entering" would hold for u but not for the robot. The
        allowance keeps a robot whose heading is a hair toward a wall it slides along from stopping dead. With the
        ``approach_rate`` term alone the gap would shrink at most exponentially and never close; the slack term
        does not vanish at zero gap, so a robot can still reach the margin at up to ``HEADING_SLACK`` v (what
        keeps it off in practice is measured, not proven)."""
        h1, h2 = np.cos(theta), np.sin(theta)
        u1, u2 = u[:, 0], u[:, 1]
        for i in active.any(axis=0).nonzero()[0].tolist():  # an obstacle active for none caps none
            n1, n2 = normals[:, i, 0], normals[:, i, 1]
            on = active[:, i]
            hn = h1 * n1 + h2 * n2
            allowed = np.maximum(-(u1 * n1 + u2 * n2), 0.0) + self.settings.approach_rate * np.maximum(
                np.where(on, gaps[:, i], 0.0), 0.0
            )
            toward = hn < -HEADING_SLACK
            cap = allowed / np.where(toward, -hn - HEADING_SLACK, 1.0)
            v = np.where(on & toward, np.minimum(v, cap), v)
        return v

    def _boxes_at(self, t: float):
        """Every known box at time t: (Box, reference point, velocity, distance of Γ = 1)."""
        out = [(b, r, np.zeros(2), self.settings.box_distance) for b, r in zip(self.known_boxes, self._references)]
        mo = self.moving_obstacle
        if mo is not None:
            moving = mo.t_start <= t < mo.t_end
            out.append(
                (
                    mo.box_at(t),
                    mo.center_at(t),
                    np.asarray(mo.velocity, float) if moving else np.zeros(2),
                    self.settings.moving_distance,
                )
            )
        return out

    def _on_known_box(self, boxes, p1, p2) -> np.ndarray:
        """Whether sensed points lie on a known box (within ``BOX_MATCH`` of its footprint): ``boxes`` as
        :meth:`_boxes_at` gives them."""
        out = np.zeros(len(p1), bool)
        for b, _, _, _ in boxes:
            out |= np.hypot(p1 - clip(p1, b.xmin, b.xmax), p2 - clip(p2, b.ymin, b.ymax)) <= BOX_MATCH
        return out

    def _on_track(self, tracks, boxes, used, p1, p2) -> np.ndarray:
        """Whether sensed points (one per robot) lie on one of that robot's tracks (within ``BOX_MATCH`` of its
        footprint): the track slots ``used`` of ``boxes``, the tracks' footprints (n, m, 4)."""
        out = np.zeros(len(p1), bool)
        for j in used:
            b = boxes[:, j]
            near = np.hypot(p1 - clip(p1, b[:, 0], b[:, 1]), p2 - clip(p2, b[:, 2], b[:, 3])) <= BOX_MATCH
            out |= tracks.valid[:, j] & near
        return out

    def _track_obstacles(self, tracks, used, boxes, x1, x2) -> list:
        """(Γ (n,), normal (two (n,)), reference direction (two (n,)), velocity (n, 2)) of the track slots ``used``
        (a slot without a track for a robot: Γ = inf there), ``boxes`` the tracks' footprints (n, m, 4): the
        tracked footprint (grown by two standard deviations of its centre) moving at the tracked velocity, with its
        centre as reference point and Γ = 1 at ``moving_distance``."""
        out = []
        for j in used:
            gamma, n1, n2 = boxes_gamma_columns(x1, x2, boxes[:, j], self.settings.moving_distance)
            r1, r2 = x1 - tracks.position[:, j, 0], x2 - tracks.position[:, j, 1]
            dist = np.hypot(r1, r2)
            dist = np.where(dist > 1e-12, dist, 1.0)
            velocity = np.where(tracks.valid[:, j, None], tracks.velocity[:, j], 0.0)
            out.append((gamma, n1, n2, r1 / dist, r2 / dist, velocity))
        return out

    def _known_obstacles(self, boxes, x1, x2) -> list:
        """(Γ (n,), normal (two (n,)), reference direction (two (n,)), velocity (2,)) of every known box
        (``boxes`` as :meth:`_boxes_at` gives them)."""
        out = []
        if not boxes:
            return out
        x = np.column_stack([x1, x2])
        for box, ref, velocity, scale in boxes:
            gamma, normal = box_gamma(x, box, scale)
            r1, r2 = x1 - ref[0], x2 - ref[1]
            dist = np.hypot(r1, r2)
            dist = np.where(dist > 1e-12, dist, 1.0)
            out.append((gamma, normal[:, 0], normal[:, 1], r1 / dist, r2 / dist, velocity))
        return out

    # ------------------------------------------------------------------------------------ one robot on floats
    def command(
        self, t: float, odometry, obstacle_distance: float = math.inf, obstacle_bearing: float = 0.0
    ) -> tuple[float, float]:
        """(v [m/s], ω [rad/s]) of one robot (robot 0 of the last :meth:`reset`): :meth:`commands` of a batch of
        one, computed on Python floats (and numpy passes over the robot's own remembered points and the path)
        with the same operations in the same order: the same numbers and the same memory, bit for bit
        (``tests/policies/test_stable_policy.py``), for a robot driven one command at a time."""
        obs = one_robot(self.n_robots, t, odometry, obstacle_distance, obstacle_bearing)
        if obs is None or not self.guard_idle_one():
            return super().command(t, odometry, obstacle_distance, obstacle_bearing)
        # no scan and no tracks: the moving obstacles are the known one only, and the guard has nothing to act on
        t, (x1, x2, theta, _, _), d_obs, bearing = obs
        self.guard_observe_one(t, x1, x2)
        cfg = self.settings
        l1, l2 = self._last_x[0].tolist()
        step = fhypot(x1 - l1, x2 - l2)
        self._odometer[0] = float(self._odometer[0]) + (step if math.isfinite(step) else 0.0)
        self._last_x[0] = (x1, x2)
        g1, g2 = self.goal.tolist()
        z1, z2 = x1 - g1, x2 - g2
        row = getattr(self.model, "predict_row", None)
        if row is not None and self._field == getattr(self.model, "predict_rows", None):
            F1, F2 = row([z1, z2])
        else:
            F1, F2 = np.asarray(self._field(np.array([[z1, z2]])), float).reshape(2).tolist()
        f1, f2 = self._speed_floor_one(cfg.speed_gain * F1, cfg.speed_gain * F2, z1, z2)
        field = (f1, f2)

        # the sensed point, its approach speed, and the memory
        seen = math.isfinite(d_obs) and (self._range_max is None or d_obs < self._range_max)
        blind = seen and d_obs <= self._range_min if self._range_min is not None else False
        d = d_obs if seen else 1.0
        a = theta + bearing
        c1, c2 = -fcos(a), -fsin(a)  # from the obstacle point to the robot
        p1, p2 = x1 - d * c1, x2 - d * c2
        boxes = self._boxes_at(t)
        on_box = seen and any(
            fhypot(p1 - fclip(p1, b.xmin, b.xmax), p2 - fclip(p2, b.ymin, b.ymax)) <= BOX_MATCH for b, _, _, _ in boxes
        )
        speed = self._update_speed_one(t, seen, d, p1, p2, c1, c2, bearing, blind)
        vn = 0.0 if on_box else fmax(speed, 0.0)
        pts = self._points[0]
        odometer = float(self._odometer[0])
        valid = (pts[:, 0] >= t - cfg.memory) & (odometer - pts[:, 4] <= cfg.memory_distance)  # as _valid
        q1, q2 = x1 - pts[:, 1], x2 - pts[:, 2]
        dist = np.hypot(q1, q2)
        if seen and not on_box:  # _remember, and the new point's offset and distance for _nearest_point
            at = int(np.argmax(np.where(valid, dist, np.inf)))
            pts[at] = (t, p1, p2, float(blind), odometer)
            valid[at] = True  # a point stored now is remembered now (memory, memory_distance >= 0)
            q1[at], q2[at] = x1 - p1, x2 - p2
            dist[at] = fhypot(float(q1[at]), float(q2[at]))
        gamma, s1, s2, guessed = self._nearest_point_one(pts, valid, q1, q2, dist, z1, z2)
        ahead = self._path_ahead_one(z1, z2)

        # every known box (static boxes first, then the moving one), as in commands
        gammas, normals, refs, vels = [], [], [], []
        for box, ref, velocity, scale in boxes:
            gb, nb = box_gamma_one(x1, x2, box, scale)
            r1, r2 = x1 - float(ref[0]), x2 - float(ref[1])
            dist = fhypot(r1, r2)
            dist = dist if dist > 1e-12 else 1.0
            gammas.append(gb)
            normals.append(nb)
            refs.append((r1 / dist, r2 / dist))
            vels.append(np.asarray(velocity, float).tolist())
        for gb, (n1, n2) in zip(gammas[: len(self.known_boxes)], normals):
            gs = gb * cfg.box_distance / cfg.safe_distance
            side = self._side_one(ahead, n1, n2, gs < 1.0 + cfg.cutoff) * self._fade_one(gs)
            f1, f2 = orient_tangent_one(f1, f2, n1, n2, side)
        side = self._side_one(ahead, s1, s2, math.isfinite(gamma))
        f1, f2 = orient_tangent_one(f1, f2, s1, s2, side * self._fade_one(gamma))
        lean = side if gamma >= 1.0 and not guessed else 0.0
        gammas.append(gamma)
        normals.append((s1, s2))
        refs.append(side_reference_one(s1, s2, lean, float(self._tan_side)))
        vels.append((vn * s1, vn * s2))
        active = [1.0 + cfg.cutoff > g for g in gammas]
        if any(active):
            u1, u2 = modulate_planar_one(
                (f1, f2), gammas, normals, vels, refs, reactivity=cfg.reactivity, cutoff=cfg.cutoff
            )
        else:
            u1, u2 = f1, f2
        v, w = self.to_unicycle_one(u1, u2, theta)
        scales = [scale for _, _, _, scale in boxes] + [cfg.safe_distance]
        gaps = [(g - 1.0) * scale for g, scale in zip(gammas, scales)]
        v = self._cap_approach_one(v, theta, u1, u2, normals, active, gaps)
        self.last_ = dict(
            phase=t,
            u=(u1, u2),
            field=field,
            modulated=any(active),
            obstacle_speed=float(self._speed[0]),
            side=side,
            guarded=False,
        )
        return v, w

    def _speed_floor_one(self, f1, f2, z1, z2):
        if self.settings.min_speed == 0:
            return f1, f2
        floor = self.settings.min_speed * fmin(fhypot(z1, z2) / self.settings.goal_radius, 1.0)
        speed = fhypot(f1, f2)
        alpha = fmax(floor / speed, 1.0) if speed > 0 else 1.0
        return f1 * alpha, f2 * alpha

    def _update_speed_one(self, t, seen, d, p1, p2, c1, c2, bearing, blind) -> float:
        """:meth:`_update_speed` of robot 0."""
        last_d, last_t = float(self._last_d[0]), float(self._last_t[0])
        new = seen and d != last_d
        prev = new and math.isfinite(last_d) and t > last_t
        inner = not blind if self._edge is None else (not blind and abs(bearing) < self._edge)
        q1, q2 = self._last_p[0].tolist()
        dn = c1 * (p1 - q1) + c2 * (p2 - q2)
        if prev and inner and bool(self._last_inner[0]) and abs(dn) <= self.settings.jump:
            m = self.settings.max_obstacle_speed
            speed = fclip(dn / (t - last_t), -m, m)
        else:
            speed = 0.0 if prev or not seen else float(self._speed[0])
        self._speed[0] = speed
        if new:
            self._last_t[0], self._last_d[0], self._last_p[0], self._last_inner[0] = t, d, (p1, p2), inner
        elif not seen:
            self._last_d[0] = np.nan
        return speed

    def _nearest_point_one(self, pts, valid, q1, q2, dist, z1, z2):
        """:meth:`_nearest_point` of robot 0 at z = x − g from its points, which are remembered, the offsets to
        them and their distances: Γ, the unit normal (two floats) and whether the point is a guess."""
        r = fhypot(z1, z2)
        if r < self.settings.side_lookahead:  # the points beyond the ball round the goal through the robot
            g1, g2 = self.goal.tolist()
            beyond = np.hypot(pts[:, 1] - g1, pts[:, 2] - g2) - r
            valid = valid & ~(beyond >= self.settings.safe_distance)
        dist = np.where(valid, dist, np.inf)
        i = int(np.argmin(dist))
        dmin = float(dist[i])
        if not (dmin / self.settings.safe_distance < 1.0 + self.settings.cutoff and dmin > 1e-9):
            return math.inf, 1.0, 0.0, False
        return dmin / self.settings.safe_distance, float(q1[i]) / dmin, float(q2[i]) / dmin, bool(pts[i, 3] > 0)

    def _path_ahead_one(self, z1, z2):
        """:meth:`_path_ahead` of robot 0 (None without a path), from the tables of :func:`_path_tables`: the
        nearest point among those of the window, the first of equals as argmin takes it."""
        if self.path is None:
            return None
        P1, P2, lo, hi, ahead, points = self._path_one
        i = int(self._path_index[0])
        a, b = lo[i], hi[i]
        k = a + int(np.argmin(np.hypot(z1 - P1[a:b], z2 - P2[a:b])))
        self._path_index[0] = k
        j1, j2 = points[ahead[k]]
        return j1 - z1, j2 - z2

    def _side_one(self, ahead, n1, n2, near) -> float:
        if ahead is None or not near:
            return 0.0
        return fclip((-n2 * ahead[0] + n1 * ahead[1]) / self.settings.side_scale, -1.0, 1.0)

    def _fade_one(self, gamma) -> float:
        g = gamma if math.isfinite(gamma) else 1e9
        return fclip((1.0 + self.settings.cutoff - g) / (0.5 * self.settings.cutoff), 0.0, 1.0)

    def _cap_approach_one(self, v, theta, u1, u2, normals, active, gaps) -> float:
        """:meth:`_cap_approach` of robot 0."""
        h1, h2 = fcos(theta), fsin(theta)
        rate = self.settings.approach_rate
        for (n1, n2), on, gap in zip(normals, active, gaps):
            hn = h1 * n1 + h2 * n2
            if on and hn < -HEADING_SLACK:
                allowed = fmax(-(u1 * n1 + u2 * n2), 0.0) + rate * fmax(gap, 0.0)
                v = fmin(v, allowed / (-hn - HEADING_SLACK))
        return v


def _path_tables(path: np.ndarray, arc: np.ndarray, settings: StableSettings):
    """What :meth:`StablePolicy._path_ahead` computes of the path alone, for the one-robot path: the path's
    columns, for every place i on it the index range [lo, hi) of its window (the points within
    ``side_lookahead`` + 0.5 m along the path, by the same test: one range, the arc length being monotone) and for
    every place k the index of the point ``side_lookahead`` past it, and the points as floats."""
    window = np.abs(arc[None, :] - arc[:, None]) <= settings.side_lookahead + 0.5
    lo = window.argmax(axis=1)
    hi = len(arc) - window[:, ::-1].argmax(axis=1)
    if not all(window[i, lo[i] : hi[i]].all() for i in range(len(arc))):
        raise AssertionError("a path window is not one range of points")  # cannot happen: arc is monotone
    ahead = np.minimum(np.searchsorted(arc, arc + settings.side_lookahead), len(path) - 1)
    P1, P2 = np.ascontiguousarray(path[:, 0]), np.ascontiguousarray(path[:, 1])
    return P1, P2, lo.tolist(), hi.tolist(), ahead.tolist(), path.tolist()


def reference_point(box, arena_size) -> np.ndarray:
    """A known box's reference point: the middle of its face on the arena's border if it touches one, else its
    centre (Huber, Billard & Slotine 2019: a wall-mounted obstacle's reference point on the wall)."""
    c = np.array([(box.xmin + box.xmax) / 2, (box.ymin + box.ymax) / 2])
    if arena_size is None:
        return c
    w, h = map(float, arena_size)
    tol = 1e-6
    if box.ymax >= h - tol:
        return np.array([c[0], box.ymax])
    if box.ymin <= tol:
        return np.array([c[0], box.ymin])
    if box.xmax >= w - tol:
        return np.array([box.xmax, c[1]])
    if box.xmin <= tol:
        return np.array([box.xmin, c[1]])
    return c


#: The last few fields :meth:`StablePolicy.for_map` distilled, by the mixture's content: notebook 06 builds the
#: stable policy of one model for each sensor and for the success maps, a second or more of EM each time.
_DISTILLED: OrderedDict[str, StableDS] = OrderedDict()
_DISTILLED_SIZE = 4


def _mixture_key(mixture: Mixture) -> str:
    h = hashlib.sha256()
    for a in (mixture.weights, mixture.means, mixture.covariances):
        a = np.ascontiguousarray(a, dtype=float)
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    h.update(json.dumps([list(mixture.columns), mixture.info], sort_keys=True, default=repr).encode())
    return h.hexdigest()


def _distilled(mixture: Mixture) -> StableDS:
    """:func:`stable_from_mixture` of ``mixture`` with its defaults (deterministic), a copy of the one distilled
    before when the same mixture comes again."""
    key = _mixture_key(mixture)
    if key not in _DISTILLED:
        _DISTILLED[key] = stable_from_mixture(mixture)
        while len(_DISTILLED) > _DISTILLED_SIZE:
            _DISTILLED.popitem(last=False)
    _DISTILLED.move_to_end(key)
    return copy.deepcopy(_DISTILLED[key])


def stable_from_mixture(mixture, n_samples: int = 200, *, tube: float = 1.5, k_track: float = 1.0, **options):
    """A :class:`lfd.models.stable.StableDS` distilled from a time-driven mixture over ``t``, ``velocity`` and
    ``goal_delta`` (``lfd fit``'s default variables), with as many components as the mixture (``options``
    override :class:`StableDS`'s). Deterministic.

    The demonstration the field is fitted to is the GMR tube: at ``n_samples`` instants of
    ``[0, info["duration"]]`` the retrieved mean position ``p̂(t) = g − goal delta`` with the retrieved velocity
    ``v̂(t)``, and ``tube`` standard deviations off it along both principal axes of the retrieved position
    covariance ``Σ(t)``, ``p = p̂ ± tube √λ_j u_j``, with the velocity that tracks the mean back,
    ``v̂(t) − k_track (p − p̂)`` [1/s]. The mean alone teaches the field nothing off the path (there it
    extrapolates its linear pieces, and on task 2 those climb into the dead end above the gap); the tube, wide
    where the demonstrations start apart and narrow at the goal (Fig. 7), teaches it to funnel into the path.
    The Lyapunov function is learned (``lyapunov="learned"``, LPV-DS's P-QLF) with its spectrum floored by
    ``p_floor=0.2`` (its smallest eigenvalue at least 0.2 / 1.4 ≈ 0.14 of its trace, condition number at most
    7): SEDS's ``V = |x − g|²`` cannot follow task 1's detour (down to the gap takes the robot farther from the
    goal), and a more anisotropic P lets the field run fast along its cheap axis off the data
    (``docs/notes/stable_policy.md``).

    The returned model carries ``reference_path_`` (``n_samples`` × 2): the GMR mean path ``p̂ − g``,
    from which :class:`StablePolicy` chooses the side to pass sensed surfaces (not saved by
    :meth:`StableDS.save`).

    Raises
    ------
    ValueError
        When the mixture lacks one of those variables or its time axis, or ``tube`` / ``k_track`` are negative.
    """

    duration = mixture.info.get("duration")
    try:
        gmr = GMR(mixture, "t", ("goal_delta", "velocity"))
    except ValueError as exc:
        raise ValueError(f"the stable policy distils a mixture over t, velocity and goal_delta: {exc}") from None
    if not (isinstance(duration, (int, float)) and duration > 0):
        raise ValueError(f"the stable policy needs the mixture's time axis (info.duration), got {duration!r}")
    for name, value in (("tube", tube), ("k_track", k_track)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a non-negative number, got {value!r}")
    mean, cov = gmr.predict(np.linspace(0.0, float(duration), int(n_samples))[:, None])
    centre, velocity = -mean[:, :2], mean[:, 2:]  # x − g = −goal delta
    X, V = [centre], [velocity]
    if tube > 0:
        # goal delta = g − x: its covariance is the position's
        w, U = np.linalg.eigh(cov[:, :2, :2])
        for j in range(2):
            axis = np.sqrt(np.maximum(w[:, j], 0.0))[:, None] * U[:, :, j]
            for sign in (-1.0, 1.0):
                X.append(centre + sign * tube * axis)
                V.append(velocity - k_track * sign * tube * axis)
    options = {"lyapunov": "learned", "p_floor": 0.2, **options}
    model = StableDS(options.pop("n_components", mixture.n_components), **options).fit(np.vstack(X), np.vstack(V))
    model.info_ = {
        "distilled_from": "mixture",
        "n_samples": int(n_samples),
        "tube": float(tube),
        "k_track": float(k_track),
        "map_names": list(mixture.info.get("map_names") or []),
        "inputs": "x - goal",
    }
    model.reference_path_ = centre  # the GMR mean path (x − g), for the policy's choice of side
    return model
