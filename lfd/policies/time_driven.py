"""The time-driven policy (the paper's): GMR on time gives the targets of the §4.4 law."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lfd.models.gmr import GMR
from lfd.policies.base import (
    Limits,
    Observation,
    UnicyclePolicy,
    add_obstacle_term,
    check_choice,
    check_fields,
    check_names,
    fused_velocity,
    mixture_duration,
    output_slices,
)
from lfd.policies.unicycle import Fusion, inv2

#: The GMR outputs the metric can use.
VARIABLES = ("position", "velocity", "goal_delta", "obstacle_distance")


@dataclass(frozen=True)
class TimeDrivenSettings:
    """Settings of :class:`TimeDrivenPolicy`.

    Attributes
    ----------
    limits : Limits
        The robot's command period and speed limits.
    k_heading : float
        Heading gain [1/s] of the unicycle mapping.
    horizon : float
        Look-ahead h [s] of the position and goal constraints (:mod:`lfd.policies.unicycle`); the command period
        gives the paper's literal law.
    variables : tuple of str
        Which GMR outputs enter the metric: any of :data:`VARIABLES` present in the mixture.
    phase : {"progress", "clock"}
        "clock": GMR is queried at the time since the start. "progress": the query time (phase) advances only as
        fast as the robot keeps up with the retrieved path: ``ds/dt = 1 / (1 + lag / lag_scale)`` with ``lag``
        [m] how far the robot is behind the retrieved position along the retrieved velocity, and
        ``ds/dt = min(1 + |lag| / lag_scale, max_rate)`` when it is ahead. A robot that starts facing away, or is
        held up, then does not see its targets run ahead and cut corners; one that starts further along the
        demonstrated paths does not wait for the clock. On the warped clock the velocity target is scaled by
        ``min(ds/dt, 1)``: a robot held up is asked to wait, not to rush.
    lag_scale : float
        [m], see ``phase``.
    max_rate : float
        Fastest phase rate, see ``phase``.
    obstacle_sigmas, obstacle_weight, obstacle_noise : float
        The obstacle-distance term is one-sided: it acts only when the sensed distance is below
        ``d̂ − obstacle_sigmas · σ`` (closer than nearly all demonstrations were at that time) and then asks for
        that floor with precision ``obstacle_weight / σ²``: it pushes away, never pulls closer.
        ``σ² = σ̂² + obstacle_noise²`` [m²]: the sensed distance is the shortest range of a narrow scan, so it
        depends on the heading as much as on the position; where all demonstrations arrive alike (at the goal)
        σ̂ is millimetres, and without the floor a robot arriving at another heading would be held off the goal.
    retrieval : {"precomputed", "live"}
        GMR on time does not depend on the robot: "precomputed" tabulates the retrieved means and covariances
        every ``grid_step`` [s] once and interpolates them linearly; "live" queries GMR every period.
    grid_step : float
        [s], see ``retrieval``.
    duration : float, optional
        Length [s] of the mixture's time axis; default :func:`lfd.policies.base.mixture_duration`.
    """

    limits: Limits = Limits()
    k_heading: float = 4.0
    horizon: float = 1.0
    variables: tuple[str, ...] = VARIABLES
    phase: str = "progress"
    lag_scale: float = 0.3
    max_rate: float = 3.0
    obstacle_sigmas: float = 2.0
    obstacle_weight: float = 50.0
    obstacle_noise: float = 0.15
    retrieval: str = "precomputed"
    grid_step: float = 0.01
    duration: float | None = None

    def __post_init__(self):
        if not isinstance(self.limits, Limits):
            raise ValueError(f"TimeDrivenSettings.limits must be a Limits, got {self.limits!r}")
        check_fields(self, positive=("k_heading", "horizon", "lag_scale", "max_rate", "grid_step"))
        check_fields(self, non_negative=("obstacle_weight", "obstacle_noise"), finite=("obstacle_sigmas",))
        if self.duration is not None:
            check_fields(self, positive=("duration",))
        check_choice(self, "phase", ("progress", "clock"))
        check_choice(self, "retrieval", ("precomputed", "live"))
        check_names(self, "variables", VARIABLES)


class TimeDrivenPolicy(UnicyclePolicy):
    """The paper's policy: GMR on the phase (time) gives position, velocity, goal-delta and obstacle-distance
    targets with their covariances, fused by the §4.4 law every command period.

    Parameters
    ----------
    mixture : lfd.models.mixture.Mixture
        A GMM over ``t`` and at least ``position`` and ``velocity``.
    goal : array-like (2,)
        Goal position [m].
    settings : TimeDrivenSettings, optional
    """

    Settings = TimeDrivenSettings

    def __init__(self, mixture, goal, settings: TimeDrivenSettings | None = None):
        super().__init__(goal, TimeDrivenSettings() if settings is None else settings)
        settings = self.settings
        self.variables = tuple(v for v in VARIABLES if v in settings.variables)
        # Phase and lag need the retrieved position and velocity even when the metric leaves one out.
        outputs = tuple(v for v in VARIABLES if v in self.variables or v in ("position", "velocity"))
        self.gmr = GMR(mixture, ("t",), outputs)
        self._slices = output_slices(self.gmr, outputs)
        self.duration = float(mixture_duration(mixture) if settings.duration is None else settings.duration)
        self._d_out = len(self.gmr.output_columns)
        if settings.retrieval == "precomputed":
            # The retrieved means and covariances (the paper's "general trajectory") on a fine grid.
            n = max(int(math.ceil(self.duration / settings.grid_step)), 1) + 1
            grid = np.linspace(0.0, self.duration, n)
            means, covs = self.gmr.predict(grid[:, None])
            self._grid_step = self.duration / (n - 1) if n > 1 else 1.0
            self._table = np.hstack([means, covs.reshape(n, -1)])
        self.reset()

    def reset(self, robots=1) -> None:
        """Start an episode for ``robots`` (a count, or start poses (n, 3)): every phase at 0."""
        super().reset(robots)
        self._phase = np.zeros(self.n_robots)

    def retrieve(self, s) -> tuple[np.ndarray, np.ndarray]:
        """GMR means (n, d_out) and covariances (n, d_out, d_out) at phases s (n,) [s], clipped to [0, T]."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.duration)
        if self.settings.retrieval == "live":
            return self.gmr.predict(s[:, None])
        x = s / self._grid_step
        i = np.minimum(x.astype(int), len(self._table) - 2) if len(self._table) > 1 else np.zeros(len(s), int)
        f = (x - i)[:, None]
        rows = self._table[i] * (1.0 - f) + self._table[np.minimum(i + 1, len(self._table) - 1)] * f
        d = self._d_out
        return rows[:, :d], rows[:, d:].reshape(len(s), d, d)

    def commands(self, observation: Observation) -> tuple[np.ndarray, np.ndarray]:
        """(v [m/s], ω [rad/s]) (n,) for the robots of ``observation``; each robot's phase advances.

        ``last_``: ``phase`` (the phase queried [s]), ``target`` (n, 2) the fused position [m], ``u`` (n, 2) the
        planar velocity [m/s], ``lag`` [m], ``rate`` (ds/dt), ``obstacle_active``.
        """
        robots = self.robot_rows(observation)
        settings = self.settings
        odo, d_obs, bearing = observation.odometry, observation.obstacle_distance, observation.obstacle_bearing
        n = len(odo)
        x1, x2, theta = odo[:, 0], odo[:, 1], odo[:, 2]
        clock = settings.phase == "clock"
        phase = np.full(n, observation.t) if clock else self._phase[robots]
        s = np.minimum(phase, self.duration)
        h = settings.horizon
        means, covs = self.retrieve(np.column_stack([s, s + h / 2, s + h]).ravel())
        d = self._d_out
        means, covs = means.reshape(n, 3, d), covs.reshape(n, 3, d, d)
        sl = self._slices

        def mean2(row, var):
            i = sl[var].start
            return means[:, row, i], means[:, row, i + 1]

        def cov2(row, var):
            i = sl[var].start
            return covs[:, row, i, i], covs[:, row, i, i + 1], covs[:, row, i + 1, i + 1]

        # How well the robot keeps up with the retrieved path sets the phase rate ds/dt.
        p1, p2 = mean2(0, "position")
        v1, v2 = mean2(0, "velocity")
        speed = np.hypot(v1, v2)
        moving = speed > 1e-6
        lag = np.where(moving, ((p1 - x1) * v1 + (p2 - x2) * v2) / np.where(moving, speed, 1.0), 0.0)
        if clock:
            rate = np.ones(n)
        else:
            rate = np.where(
                lag >= 0,
                1.0 / (1.0 + np.maximum(lag, 0.0) / settings.lag_scale),
                np.minimum(1.0 - lag / settings.lag_scale, settings.max_rate),
            )

        fusion = Fusion()
        if "position" in self.variables:
            fusion.add_isotropic(1.0, inv2(*cov2(2, "position")), mean2(2, "position"))
        if "velocity" in self.variables:
            # On the warped clock the retrieved path moves at (ds/dt) dp̂/ds: a robot held up is asked to wait,
            # not to rush (never faster than demonstrated, though). J = I/h, c = −x_t/h.
            k = np.minimum(rate, 1.0)
            w1, w2 = mean2(1, "velocity")
            fusion.add_isotropic(1.0 / h, inv2(*cov2(1, "velocity")), (k * w1, k * w2), (-x1 / h, -x2 / h))
        if "goal_delta" in self.variables:
            # g − goal delta is the position again (a fixed goal): the paper's sum counts it a second time, so the
            # position target is weighted twice. Kept as the paper has it (docs/notes/departures.md).
            g1, g2 = self.goal.tolist()
            fusion.add_isotropic(-1.0, inv2(*cov2(2, "goal_delta")), mean2(2, "goal_delta"), (g1, g2))
        obstacle_active = np.zeros(n, dtype=bool)
        if "obstacle_distance" in self.variables:
            i = sl["obstacle_distance"].start
            obstacle_active = add_obstacle_term(
                fusion, settings, means[:, 2, i], covs[:, 2, i, i], d_obs, bearing, theta, x1, x2
            )
        target, u = fused_velocity(fusion, x1, x2, h)
        v, w = self.to_unicycle(u, theta)
        if not clock:
            self._phase[robots] = np.minimum(phase + rate * settings.limits.command_period, self.duration)
        self.last_ = dict(phase=s, target=target, u=u, lag=lag, rate=rate, obstacle_active=obstacle_active)
        return v, w
