"""The time-driven policy (the paper's): GMR on time gives the targets of the §4.4 law."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lfd.metrics import clip
from lfd.models.gmr import GMR
from lfd.policies.base import (
    OBSTACLE_VIEW,
    Limits,
    Observation,
    UnicyclePolicy,
    add_obstacle_term,
    add_obstacle_term_one,
    check_choice,
    check_fields,
    check_names,
    fused_velocity,
    mixture_duration,
    one_robot,
    output_slices,
    reading_within,
    wait_factor,
)
from lfd.policies.guard import Guard
from lfd.policies.unicycle import Fusion, fclip, fhypot, fmax, fmin, inv2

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
    obstacle_view : float
        Field of view [rad] of the learned obstacle distance (default :data:`lfd.policies.base.OBSTACLE_VIEW`,
        the demonstrations' Kinect): from a wider scan (a 360° lidar) the policy reads the nearest range within it
        (:func:`lfd.policies.base.reading_within`); behind the robot a lidar sees what the demonstrations never
        measured, and the one-sided term held robots off the goal beside a box they had passed.
    retrieval : {"precomputed", "live"}
        GMR on time does not depend on the robot: "precomputed" tabulates the retrieved means and covariances
        every ``grid_step`` [s] once and interpolates them linearly; "live" queries GMR every period.
    grid_step : float
        [s], see ``retrieval``.
    duration : float, optional
        Length [s] of the mixture's time axis; default :func:`lfd.policies.base.mixture_duration`.
    wait_horizon, wait_margin : float
        The wait for tracked obstacles (:func:`lfd.policies.base.wait_factor`): over ``wait_horizon`` [s] the
        robot keeps the largest share of its velocity that passes no track within its radius plus
        ``wait_margin`` [m] (plus the track's half diagonal), and its phase waits with it. 0 horizon: no wait.
    guard : lfd.policies.guard.Guard
        The guard on v every command passes last: no motion into a sensed obstacle (:mod:`lfd.policies.guard`).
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
    obstacle_view: float = OBSTACLE_VIEW
    retrieval: str = "precomputed"
    grid_step: float = 0.01
    duration: float | None = None
    wait_horizon: float = 3.0
    wait_margin: float = 0.15
    guard: Guard = Guard()

    def __post_init__(self):
        if not isinstance(self.limits, Limits):
            raise ValueError(f"TimeDrivenSettings.limits must be a Limits, got {self.limits!r}")
        if not isinstance(self.guard, Guard):
            raise ValueError(f"TimeDrivenSettings.guard must be a lfd.policies.guard.Guard, got {self.guard!r}")
        check_fields(self, positive=("k_heading", "horizon", "lag_scale", "max_rate", "grid_step"))
        check_fields(self, positive=("obstacle_view",))
        check_fields(self, non_negative=("obstacle_weight", "obstacle_noise"), finite=("obstacle_sigmas",))
        check_fields(self, non_negative=("wait_horizon", "wait_margin"))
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
        self._one_robot_columns()
        self.reset()

    def _one_robot_columns(self) -> None:
        """What the float path of :meth:`command` reads of the retrieval at s, s + h/2 and s + h: for each of the
        three, the table columns it needs, and where each variable's mean and covariance entries sit among them."""
        d, sl = self._d_out, self._slices

        def entries(var, cov):
            i = sl[var].start
            if var == "obstacle_distance":
                return [d + i * d + i] if cov else [i]
            return [d + i * d + i, d + i * d + i + 1, d + (i + 1) * d + i + 1] if cov else [i, i + 1]

        wanted: list[list[tuple[str, bool]]] = [[("position", False), ("velocity", False)], [], []]
        if "velocity" in self.variables:
            wanted[1] += [("velocity", False), ("velocity", True)]
        for var in ("position", "goal_delta", "obstacle_distance"):
            if var in self.variables:
                wanted[2] += [(var, False), (var, True)]
        self._one_cols, self._one_at = [], []
        for row in wanted:
            cols, at = [], {}
            for var, cov in row:
                at[var, cov] = len(cols)
                cols += entries(var, cov)
            self._one_cols.append(cols)
            self._one_at.append(at)
        if self.settings.retrieval == "precomputed":
            self._one_table = [self._table[:, cols].tolist() for cols in self._one_cols]

    def reset(self, robots=1) -> None:
        """Start an episode for ``robots`` (a count, or start poses (n, 3)): every phase at 0."""
        super().reset(robots)
        self._phase = np.zeros(self.n_robots)

    def retrieve(self, s) -> tuple[np.ndarray, np.ndarray]:
        """GMR means (n, d_out) and covariances (n, d_out, d_out) at phases s (n,) [s], clipped to [0, T]."""
        s = np.asarray(s, dtype=float)
        s = clip(s.reshape(1) if s.ndim == 0 else s, 0.0, self.duration)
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
        odo = observation.odometry
        d_obs, bearing = reading_within(observation, self.settings.obstacle_view)
        n = len(odo)
        x1, x2, theta = odo[:, 0], odo[:, 1], odo[:, 2]
        clock = settings.phase == "clock"
        phase = np.full(n, observation.t) if clock else self._phase[robots]
        s = np.minimum(phase, self.duration)
        h = settings.horizon
        phases = np.empty((n, 3))
        phases[:, 0], phases[:, 1], phases[:, 2] = s, s + h / 2, s + h
        means, covs = self.retrieve(phases.ravel())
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
        wait = np.ones(n)
        if settings.wait_horizon > 0:
            # a tracked obstacle about to cross the way: slow down, the clock with the robot, and let it pass
            wait = wait_factor(
                u,
                odo[:, :2],
                observation.tracks,
                radius=settings.guard.radius,
                horizon=settings.wait_horizon,
                margin=settings.wait_margin,
            )
            u = u * wait[:, None]
        u = self.modulated(observation, u)
        v, w = self.to_unicycle(u, theta)
        asked = v
        v = self.guarded(observation, v)
        if not clock:
            self._phase[robots] = np.minimum(phase + wait * rate * settings.limits.command_period, self.duration)
        self.last_ = dict(
            phase=s,
            target=target,
            u=u,
            lag=lag,
            rate=rate,
            obstacle_active=obstacle_active,
            guarded=v < asked,
            wait=wait,
        )
        return v, w

    def command(
        self, t: float, odometry, obstacle_distance: float = math.inf, obstacle_bearing: float = 0.0
    ) -> tuple[float, float]:
        """(v [m/s], ω [rad/s]) of one robot (robot 0 of the last :meth:`reset`): :meth:`commands` of a batch of
        one, computed on Python floats with the same operations in the same order (the same numbers, bit for bit;
        ``tests/policies/test_interface.py``), for a robot driven one command at a time."""
        obs = one_robot(self.n_robots, t, odometry, obstacle_distance, obstacle_bearing)
        if obs is None or not self.guard_idle_one():
            return super().command(t, odometry, obstacle_distance, obstacle_bearing)
        # no scan and no tracks: the reading is the one given, no wait, and the guard has nothing to act on
        t, (x1, x2, theta, _, _), d_obs, bearing = obs
        self.guard_observe_one(t, x1, x2)
        settings = self.settings
        clock = settings.phase == "clock"
        phase = t if clock else float(self._phase[0])
        s = fmin(phase, self.duration)
        h = settings.horizon
        r0, r1, r2 = self._retrieve_one((s, s + h / 2, s + h))
        at0, at1, at2 = self._one_at

        # How well the robot keeps up with the retrieved path sets the phase rate ds/dt (as in commands).
        i = at0["position", False]
        p1, p2 = r0[i], r0[i + 1]
        i = at0["velocity", False]
        v1, v2 = r0[i], r0[i + 1]
        speed = fhypot(v1, v2)
        lag = ((p1 - x1) * v1 + (p2 - x2) * v2) / speed if speed > 1e-6 else 0.0
        if clock:
            rate = 1.0
        elif lag >= 0:
            rate = 1.0 / (1.0 + fmax(lag, 0.0) / settings.lag_scale)
        else:
            rate = fmin(1.0 - lag / settings.lag_scale, settings.max_rate)

        fusion = Fusion()
        if "position" in self.variables:
            i, j = at2["position", True], at2["position", False]
            fusion.add_isotropic(1.0, inv2(r2[i], r2[i + 1], r2[i + 2]), (r2[j], r2[j + 1]))
        if "velocity" in self.variables:
            k = fmin(rate, 1.0)
            i, j = at1["velocity", True], at1["velocity", False]
            w = inv2(r1[i], r1[i + 1], r1[i + 2])
            fusion.add_isotropic(1.0 / h, w, (k * r1[j], k * r1[j + 1]), (-x1 / h, -x2 / h))
        if "goal_delta" in self.variables:
            g1, g2 = self.goal.tolist()
            i, j = at2["goal_delta", True], at2["goal_delta", False]
            fusion.add_isotropic(-1.0, inv2(r2[i], r2[i + 1], r2[i + 2]), (r2[j], r2[j + 1]), (g1, g2))
        obstacle_active = False
        if "obstacle_distance" in self.variables:
            i, j = at2["obstacle_distance", True], at2["obstacle_distance", False]
            obstacle_active = add_obstacle_term_one(fusion, settings, r2[j], r2[i], d_obs, bearing, theta, x1, x2)
        xs1, xs2 = fusion.solve()
        u1, u2 = (xs1 - x1) / h, (xs2 - x2) / h
        v, w = self.to_unicycle_one(u1, u2, theta)
        wait = 1.0
        if not clock:
            self._phase[0] = fmin(phase + wait * rate * settings.limits.command_period, self.duration)
        self.last_ = dict(
            phase=s,
            target=(xs1, xs2),
            u=(u1, u2),
            lag=lag,
            rate=rate,
            obstacle_active=obstacle_active,
            guarded=False,
            wait=wait,
        )
        return v, w

    def _retrieve_one(self, phases) -> list[list[float]]:
        """:meth:`retrieve` at three phases [s], as floats: for each, the values of ``_one_cols``."""
        if self.settings.retrieval == "live":
            means, covs = self.retrieve(np.array(phases))
            rows = np.hstack([means, covs.reshape(len(means), -1)])
            return [rows[r, cols].tolist() for r, cols in enumerate(self._one_cols)]
        last = len(self._table) - 1
        out = []
        for s, table in zip(phases, self._one_table):
            x = fclip(s, 0.0, self.duration) / self._grid_step
            i = min(int(x), last - 1) if last > 0 else 0
            f = x - i
            a, b = table[i], table[min(i + 1, last)]
            g = 1.0 - f
            out.append([a[c] * g + b[c] * f for c in range(len(a))])
        return out
