"""The third robot policy: a learned stable dynamical system on the sensed goal delta, modulated by the sensed
obstacle, mapped to (v, ω) by the unicycle mapping of :mod:`lfd.control`.

Every command period the policy

1. reads the goal delta ``g − x`` from odometry and evaluates the stable field ``u = f(x − g)`` of a
   :class:`lfd.models.stable.StableDS` fitted in goal-relative coordinates (target at the origin): it converges
   to the goal from anywhere, by its Lyapunov function (:mod:`lfd.models.stable`);
2. modulates ``u`` by the nearest sensed obstacle point (:mod:`lfd.modulation`, a wall through that point
   facing the robot, ``Γ = d / safe_distance``), with the obstacle's approach speed along the normal estimated
   from successive scans, so a box that moves toward the robot pushes it away (``ẋ = M (u − ẋ_o) + ẋ_o``);
   beyond ``Γ = 1 + cutoff`` the field is left exactly as learned. The scan sees 57° ahead only, so a wall the
   robot turns along leaves its view while it is still beside it: the nearest points of the last ``memory``
   seconds are kept in the odometry frame and the nearest of them (to where the robot is now) counts;
3. maps the planar velocity to (v, ω) with :func:`lfd.control._unicycle` (turn toward it, drive along the
   heading, within the robot's limits).

The map's moving box (``moving_obstacle``, for studies): a depth scan of 57° does not see a box that crosses
the robot's path from the side until it is already beside it (task 2's box comes from the right and parks next
to box B, right where the robot comes down to the goal). With the map's :class:`lfd.maps.MovingObstacle` given,
the policy knows that box's footprint and velocity at every ``t`` (the rollout's clock, which starts with the
box's) and modulates the field by it as well, a second obstacle with Γ = (distance to the box) /
``box_distance``, its centre as reference point (so the flow goes round it instead of stopping at a face) and its
velocity as ẋ_o, the weights of :func:`lfd.modulation.modulate` sharing the two; sensed points that lie on
the known box (within :data:`BOX_MATCH`) are not remembered as walls (a box's face seen as a flat wall stops a
flow that meets it head-on; its footprint lets the flow go round). This is map knowledge, not
sensing: it is what the issue allows "for studies", and the results say which runs used it.

The obstacle velocity: the scan gives the distance ``d`` of the nearest point along the normal n (from it to the
robot), ``ḋ = n·(ẋ − ẋ_o)``; with the robot's own velocity from odometry, ``n·ẋ_o = n·ẋ − ḋ``. Only the normal
component of a surface's motion is observable from one range, and only it matters for not entering. Estimates
from scans whose nearest point jumped (another face or box became the nearest one: ``|Δd| > jump``) are dropped,
and the estimate is clipped to ``±max_obstacle_speed``.
"""
from __future__ import annotations

import math

import numpy as np

from lfd.control import _Policy, _unicycle
from lfd.modulation import box_gamma, modulate, modulate_single, reference_directions

__all__ = ["StablePolicy", "fit_stable_from_demos", "stable_from_mixture"]

#: A sensed point this close [m] to the known moving box is taken as the box's (three depth-noise sigmas and more).
BOX_MATCH = 0.12


class StablePolicy(_Policy):
    """(v, ω) from a stable field on the goal delta, modulated by the sensed obstacle.

    Parameters
    ----------
    model : lfd.models.stable.StableDS
        Fitted on positions relative to the goal (``x − g``) and planar velocities [m/s], target the origin.
    goal : array-like (2,)
        Goal position [m].
    safe_distance : float
        Sensed range [m] (from the robot's centre) at which the modulation stops any approach (Γ = 1).
    reactivity : float
        ρ of the modulation.
    cutoff : float
        The modulation acts only where Γ < 1 + cutoff.
    range_max : float, optional
        The sensor's maximum range [m]: a reading at or beyond it (nothing seen) is no obstacle.
    max_obstacle_speed, jump : float
        Clip [m/s] of the obstacle's estimated normal speed, and the range change [m] between two scans beyond
        which the estimate is dropped.
    memory : float
        Seconds a sensed point is remembered (0: only the current reading).
    speed_gain : float
        Scales the learned field (1: the demonstrations' speeds).
    moving_obstacle : lfd.maps.MovingObstacle, optional
        The map's moving box, known (footprint and velocity at every t), modulating the field as a second obstacle.
    known_boxes : sequence of lfd.maps.Box
        The map's static boxes, known (for studies; default none: they are sensed). Each modulates the field with
        a reference point: its centre, or for a box that touches the arena's border (``arena_size``) the middle
        of the face on the border, so the flow goes round the box's free end.
    arena_size : (width, height), optional
        The arena [m], for the reference points of ``known_boxes``.
    box_distance : float
        Distance [m] from the robot's centre to a known box at which its modulation stops any approach.
    v_max, omega_max, k_heading, command_period
        As in :class:`lfd.control.TimeDrivenPolicy`; ``horizon`` is unused (kept for the common constructor).
    """

    def __init__(self, model, goal, *, command_period: float = 0.05, horizon: float = 1.0, v_max: float = 0.7,
                 omega_max: float = np.pi, k_heading: float = 4.0, safe_distance: float = 0.45,
                 reactivity: float = 1.0, cutoff: float = 2.0, range_max: float | None = None,
                 max_obstacle_speed: float = 0.5, jump: float = 0.15, speed_gain: float = 1.0,
                 memory: float = 2.0, moving_obstacle=None, known_boxes=(), arena_size=None,
                 box_distance: float = 0.35):
        super().__init__(goal, command_period=command_period, horizon=horizon, v_max=v_max, omega_max=omega_max,
                         k_heading=k_heading)
        if not hasattr(model, "predict") or getattr(model, "n_features_in_", 2) != 2:
            raise ValueError("the stable policy needs a fitted 2-D lfd.models.stable.StableDS")
        for name, value in (("safe_distance", safe_distance), ("cutoff", cutoff), ("speed_gain", speed_gain),
                            ("jump", jump), ("box_distance", box_distance)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value!r}")
        if reactivity < 1:
            raise ValueError(f"reactivity must be at least 1, got {reactivity!r}")
        self.model = model
        self.safe_distance = float(safe_distance)
        self.reactivity = float(reactivity)
        self.cutoff = float(cutoff)
        self.range_max = range_max
        self.max_obstacle_speed = float(max_obstacle_speed)
        self.jump = float(jump)
        self.speed_gain = float(speed_gain)
        if not (math.isfinite(memory) and memory >= 0):
            raise ValueError(f"memory must be a non-negative number of seconds, got {memory!r}")
        self.memory = float(memory)
        if moving_obstacle is not None and not hasattr(moving_obstacle, "box_at"):
            raise ValueError(f"moving_obstacle must be a map's MovingObstacle, got {type(moving_obstacle).__name__}")
        self.moving_obstacle = moving_obstacle
        self.known_boxes = tuple(known_boxes)
        self._references = [_reference_point(b, arena_size) for b in self.known_boxes]
        self.box_distance = float(box_distance)
        self.reset()

    @classmethod
    def for_map(cls, model, map, *, obstacles: str = "sensed", **kwargs):
        """The policy on ``map`` from a :class:`lfd.models.stable.StableDS`, or from a time-driven
        :class:`lfd.models.gmm.Mixture` (what ``lfd fit`` writes), distilled by :func:`stable_from_mixture`.

        ``obstacles="map"`` (for studies) gives it the map's static boxes (``known_boxes``); ``"sensed"`` (default)
        only the depth scan."""
        from lfd.models.gmm import Mixture

        if obstacles not in ("sensed", "map"):
            raise ValueError(f"obstacles must be 'sensed' or 'map', got {obstacles!r}")
        if obstacles == "map":
            kwargs.setdefault("known_boxes", map.boxes)
            kwargs.setdefault("arena_size", map.arena_size)
        if isinstance(model, Mixture):
            model = stable_from_mixture(model)
        return super().for_map(model, map, **kwargs)

    def reset(self, start=None) -> None:
        self.last_ = {}
        self._last_scan = None           # (t, d) of the last new range reading
        self._obstacle_speed = 0.0       # estimated n·ẋ_o [m/s]
        self._points = np.empty((0, 3))  # remembered obstacle points: t, x, y (odometry frame)

    def _update_obstacle_speed(self, t: float, d: float, robot_normal_speed: float) -> float:
        last = self._last_scan
        if last is None or d != last[1]:
            if last is not None and t > last[0]:
                dd = d - last[1]
                if abs(dd) <= self.jump:
                    rate = dd / (t - last[0])
                    speed = robot_normal_speed - rate
                    self._obstacle_speed = min(max(speed, -self.max_obstacle_speed), self.max_obstacle_speed)
                else:
                    self._obstacle_speed = 0.0
            self._last_scan = (t, d)
        return self._obstacle_speed

    def command(self, t: float, odometry: np.ndarray, obstacle_distance: float = np.inf,
                obstacle_bearing: float = 0.0) -> tuple[float, float]:
        """(v [m/s], ω [rad/s]) for the sensed state; ``t`` only times the obstacle's motion."""
        x1, x2, theta = float(odometry[0]), float(odometry[1]), float(odometry[2])
        v_now = float(odometry[3]) if len(odometry) > 3 else 0.0
        g1, g2 = self.goal.tolist()
        u1, u2 = (self.speed_gain * self.model.predict_one(np.array([x1 - g1, x2 - g2]))).tolist()
        modulated = False
        seen = math.isfinite(obstacle_distance) and (self.range_max is None or obstacle_distance < self.range_max)
        vn = 0.0
        if seen:
            a = theta + obstacle_bearing
            n = np.array([-math.cos(a), -math.sin(a)])              # from the obstacle point to the robot
            robot_normal = v_now * (math.cos(theta) * n[0] + math.sin(theta) * n[1])
            vn = self._update_obstacle_speed(float(t), float(obstacle_distance), robot_normal)
            point = (float(t), x1 - obstacle_distance * n[0], x2 - obstacle_distance * n[1])
            if self._on_known_box(*point):
                vn = 0.0                 # the known box is modulated with its own geometry and velocity
            else:
                self._points = np.vstack([self._points, point])
        else:
            self._last_scan = None
            self._obstacle_speed = 0.0
        if len(self._points):
            self._points = self._points[self._points[:, 0] >= float(t) - self.memory]
        sensed = None                    # (Γ, n1, n2) of the nearest remembered point, if near enough
        if len(self._points):
            delta = np.array([x1, x2]) - self._points[:, 1:]
            dist = np.hypot(delta[:, 0], delta[:, 1])
            i = int(np.argmin(dist))
            gamma = dist[i] / self.safe_distance
            if gamma < 1.0 + self.cutoff and dist[i] > 1e-9:
                sensed = (float(gamma), *(delta[i] / dist[i]).tolist())
        known = self._known_obstacles(float(t), x1, x2)
        if known:
            u1, u2 = self._modulate_known(u1, u2, sensed, max(vn, 0.0), known)
            modulated = True
        elif sensed is not None:
            # an obstacle moving away is no reason to hurry after it: only its approach counts
            u1, u2 = modulate_single(u1, u2, sensed[0], sensed[1], sensed[2], max(vn, 0.0),
                                     reactivity=self.reactivity)
            modulated = True
        v, w = _unicycle(u1, u2, theta, self.v_max, self.omega_max, self.k_heading)
        if modulated:
            v = self._cap_approach(v, theta, u1, u2, sensed, known)
        self.last_ = dict(phase=float(t), u=(u1, u2), modulated=modulated, obstacle_speed=self._obstacle_speed)
        return v, w


    @staticmethod
    def _cap_approach(v, theta, u1, u2, sensed, known) -> float:
        """v, lowered so the robot's own velocity ``v h`` (h its heading) approaches no obstacle faster than the
        modulated field ``u`` does: ``v h·n ≥ min(u·n, 0)`` for each obstacle's normal n. The unicycle drives
        along its heading while it turns toward u; without this it would drive into a wall it is turning away
        from, and the modulation's "never entering" would hold for u but not for the robot."""
        h1, h2 = math.cos(theta), math.sin(theta)
        normals = ([sensed[1:]] if sensed is not None else []) + [k[1].tolist() for k in known]
        for n1, n2 in normals:
            hn = h1 * n1 + h2 * n2
            if hn < 0:
                v = min(v, max(-(u1 * n1 + u2 * n2), 0.0) / -hn)
        return v

    def _boxes_at(self, t: float):
        """Every known box at time t: (Box, reference point, velocity)."""
        out = [(b, r, np.zeros(2)) for b, r in zip(self.known_boxes, self._references)]
        mo = self.moving_obstacle
        if mo is not None:
            moving = mo.t_start <= t < mo.t_end
            out.append((mo.box_at(t), mo.center_at(t), np.asarray(mo.velocity, float) if moving else np.zeros(2)))
        return out

    def _on_known_box(self, t: float, p1: float, p2: float) -> bool:
        """Whether a sensed point lies on a known box (within ``BOX_MATCH`` of its footprint at t)."""
        return any(math.hypot(p1 - min(max(p1, b.xmin), b.xmax), p2 - min(max(p2, b.ymin), b.ymax)) <= BOX_MATCH
                   for b, _, _ in self._boxes_at(t))

    def _known_obstacles(self, t: float, x1: float, x2: float) -> list:
        """(Γ, normal, reference direction, velocity) of every known box within the cutoff at time t."""
        out = []
        for box, ref, velocity in self._boxes_at(t):
            gamma, normal = box_gamma([[x1, x2]], box, self.box_distance)
            if gamma[0] < 1.0 + self.cutoff:
                out.append((float(gamma[0]), normal[0], reference_directions([[x1, x2]], ref)[0], velocity))
        return out

    def _modulate_known(self, u1, u2, sensed, sensed_speed, known):
        """The field modulated by the known boxes and (if near) the sensed point, weighted as obstacles."""
        gammas, normals, refs, vels = (list(c) for c in zip(*known))
        if sensed is not None:
            n = np.array(sensed[1:])
            gammas.append(sensed[0])
            normals.append(n)
            refs.append(n)                       # a sensed wall has no reference point: its normal
            vels.append(sensed_speed * n)
        out = modulate(np.array([u1, u2]), np.array([gammas]), np.array([normals]), np.array([vels]),
                       reactivity=self.reactivity, cutoff=self.cutoff, reference=np.array([refs]))
        return float(out[0]), float(out[1])


def _reference_point(box, arena_size) -> np.ndarray:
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


def fit_stable_from_demos(demos, n_components: int = 6, *, preprocess: dict | None = None, **options):
    """A :class:`lfd.models.stable.StableDS` on the goal-relative positions ``x − g = −(goal delta)`` and planar
    velocities of processed demonstrations (the pipeline's stage :func:`lfd.pipeline.preprocess`, with its
    defaults; ``preprocess`` overrides them).

    Returns
    -------
    StableDS
        With ``info_`` recording the number of demonstrations, the preprocessing and the map names.
    """
    from lfd.models.stable import StableDS
    from lfd.pipeline import preprocess as preprocess_stage
    from lfd.preprocess import build_data_matrix

    processed = preprocess_stage(list(demos), **dict(preprocess or {}))
    data = build_data_matrix(processed, ("velocity", "goal_delta"))
    X = -data.X[:, data.slice("goal_delta")]
    V = data.X[:, data.slice("velocity")]
    model = StableDS(n_components, **options).fit(X, V)
    model.info_ = {"n_demos": len(processed), "preprocess": processed[0].info.get("preprocess"),
                   "map_names": sorted({getattr(d, "map_name", "") for d in demos}), "inputs": "x - goal"}
    return model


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
    The Lyapunov function is learned (``lyapunov="learned"``, LPV-DS's P-QLF) with its spectrum floored at
    ``p_floor=0.2`` of its trace (condition number at most 7): SEDS's ``V = |x − g|²`` cannot follow task 1's
    detour (from beside the box, down to the gap takes the robot farther from the goal), and a P learned with the
    default floor 0.02 came out so anisotropic (condition ~40) that off the data the field ran at several m/s
    along the cheap axis (task 1: no start reached the goal).

    Raises
    ------
    ValueError
        When the mixture lacks one of those variables or its time axis, or ``tube`` / ``k_track`` are negative.
    """
    from lfd.models.gmr import GMR
    from lfd.models.stable import StableDS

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
    centre, velocity = -mean[:, :2], mean[:, 2:]          # x − g = −goal delta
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
    model.info_ = {"distilled_from": "mixture", "n_samples": int(n_samples), "tube": float(tube),
                   "k_track": float(k_track), "map_names": list(mixture.info.get("map_names") or []),
                   "inputs": "x - goal"}
    return model
