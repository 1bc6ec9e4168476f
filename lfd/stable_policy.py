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
from lfd.modulation import modulate_single

__all__ = ["StablePolicy", "fit_stable_from_demos", "stable_from_mixture"]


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
    v_max, omega_max, k_heading, command_period
        As in :class:`lfd.control.TimeDrivenPolicy`; ``horizon`` is unused (kept for the common constructor).
    """

    def __init__(self, model, goal, *, command_period: float = 0.05, horizon: float = 1.0, v_max: float = 0.7,
                 omega_max: float = np.pi, k_heading: float = 4.0, safe_distance: float = 0.45,
                 reactivity: float = 1.0, cutoff: float = 2.0, range_max: float | None = None,
                 max_obstacle_speed: float = 0.5, jump: float = 0.15, speed_gain: float = 1.0,
                 memory: float = 2.0):
        super().__init__(goal, command_period=command_period, horizon=horizon, v_max=v_max, omega_max=omega_max,
                         k_heading=k_heading)
        if not hasattr(model, "predict") or getattr(model, "n_features_in_", 2) != 2:
            raise ValueError("the stable policy needs a fitted 2-D lfd.models.stable.StableDS")
        for name, value in (("safe_distance", safe_distance), ("cutoff", cutoff), ("speed_gain", speed_gain),
                            ("jump", jump)):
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
        self.reset()

    @classmethod
    def for_map(cls, model, map, **kwargs):
        """The policy on ``map`` from a :class:`lfd.models.stable.StableDS`, or from a time-driven
        :class:`lfd.models.gmm.Mixture` (what ``lfd fit`` writes), distilled by :func:`stable_from_mixture`."""
        from lfd.models.gmm import Mixture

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
            self._points = np.vstack([self._points, point])
        else:
            self._last_scan = None
            self._obstacle_speed = 0.0
        if len(self._points):
            self._points = self._points[self._points[:, 0] >= float(t) - self.memory]
        if len(self._points):
            delta = np.array([x1, x2]) - self._points[:, 1:]
            dist = np.hypot(delta[:, 0], delta[:, 1])
            i = int(np.argmin(dist))
            gamma = dist[i] / self.safe_distance
            if gamma < 1.0 + self.cutoff and dist[i] > 1e-9:
                n1, n2 = (delta[i] / dist[i]).tolist()
                # an obstacle moving away is no reason to hurry after it: only its approach counts
                u1, u2 = modulate_single(u1, u2, float(gamma), n1, n2, max(vn, 0.0), reactivity=self.reactivity)
                modulated = True
        v, w = _unicycle(u1, u2, theta, self.v_max, self.omega_max, self.k_heading)
        self.last_ = dict(phase=float(t), u=(u1, u2), modulated=modulated, obstacle_speed=self._obstacle_speed)
        return v, w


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


def stable_from_mixture(mixture, n_samples: int = 200, **options):
    """A :class:`lfd.models.stable.StableDS` distilled from a time-driven mixture over ``t``, ``velocity`` and
    ``goal_delta`` (``lfd fit``'s default variables): the GMR retrieval of velocity and goal delta on time at
    ``n_samples`` instants of ``[0, info["duration"]]`` is the demonstration the field is fitted to (positions
    ``x − g = −goal delta``), with as many components as the mixture (``options`` override
    :class:`StableDS`'s; default ``lyapunov="identity"``: SEDS, which held the robot best). Deterministic.

    Raises
    ------
    ValueError
        When the mixture lacks one of those variables or its time axis.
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
    mean = gmr.predict_mean(np.linspace(0.0, float(duration), int(n_samples))[:, None])
    options = {"lyapunov": "identity", **options}
    model = StableDS(options.pop("n_components", mixture.n_components), **options).fit(-mean[:, :2], mean[:, 2:])
    model.info_ = {"distilled_from": "mixture", "n_samples": int(n_samples),
                   "map_names": list(mixture.info.get("map_names") or []), "inputs": "x - goal"}
    return model
