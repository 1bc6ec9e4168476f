"""The time-driven policy: GMR on time, tracked with the §4.4 law."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from lfd.policies.base import Policy, as_rows, gmr_of, mixture_duration, output_slices
from lfd.policies.unicycle import Fusion, inv2


class TimeDrivenPolicy(Policy):
    """The paper's policy: GMR on time gives position, velocity, goal-delta (and obstacle-distance) targets, fused
    by :func:`fuse` at every command step.

    Parameters
    ----------
    mixture : lfd.models.mixture.Mixture
        A GMM over ``t`` and at least ``position`` and ``velocity``.
    goal : array-like (2,)
        Goal position [m].
    command_period : float
        Seconds between commands.
    horizon : float
        Look-ahead h [s] of the position and goal constraints (see the module docstring); ``command_period``
        gives the paper's literal law.
    variables : sequence of str
        Which GMR outputs enter the metric; any of "position", "velocity", "goal_delta", "obstacle_distance"
        present in the mixture.
    phase : {"progress", "clock"}
        "clock": GMR is queried at the time since the start. "progress": the query time (phase) advances with
        the clock only as fast as the robot keeps up with the retrieved path: ``ds/dt = 1 / (1 + lag / lag_scale)``
        with ``lag`` [m] how far the robot is behind the retrieved position along the retrieved velocity, and
        ``ds/dt = min(1 + |lag| / lag_scale, max_rate)`` when it is ahead. A robot that starts facing away, or is
        held up, then does not see its targets run ahead and cut corners; one that starts further along the
        demonstrated paths does not wait for the clock while the velocity target still points backward. On the
        warped clock the retrieved path moves at ``(ds/dt) dp̂/ds``, so the velocity target is scaled by
        ``min(ds/dt, 1)``: a robot held up (by a box in its way, say) is asked to wait, not to rush.
    lag_scale : float
        [m], see ``phase``.
    max_rate : float
        Fastest phase rate, see ``phase``.
    obstacle_sigmas, obstacle_weight, obstacle_noise : float
        The obstacle-distance term is one-sided: it acts only when the sensed distance is below
        ``d̂ − obstacle_sigmas · σ``, closer than nearly all demonstrations were at that time, and then asks for
        that floor with precision ``obstacle_weight / σ²``: it pushes away, never pulls closer. (An equality
        target would pull the robot toward obstacles whenever it is farther from them than the average demo.)
        ``σ² = σ̂² + obstacle_noise²``: the sensed distance is the shortest range of a 57° scan, so it depends on
        the heading as much as on the position, and where all demonstrations arrive alike (at the goal) σ̂ is
        millimetres; without the floor a robot arriving at another heading would be held off the goal.
    v_max, omega_max, k_heading
        See :func:`unicycle_command`.
    duration : float, optional
        Length [s] of the mixture's time axis; default :func:`mixture_duration`.
    """

    def __init__(
        self,
        mixture,
        goal,
        *,
        command_period: float = 0.05,
        horizon: float = 1.0,
        variables: Sequence[str] = ("position", "velocity", "goal_delta", "obstacle_distance"),
        phase: str = "progress",
        lag_scale: float = 0.3,
        max_rate: float = 3.0,
        obstacle_sigmas: float = 2.0,
        obstacle_weight: float = 50.0,
        obstacle_noise: float = 0.15,
        v_max: float = 0.7,
        omega_max: float = np.pi,
        k_heading: float = 4.0,
        duration: float | None = None,
        retrieval: str = "precomputed",
        grid_step: float = 0.01,
    ):
        super().__init__(
            goal, command_period=command_period, horizon=horizon, v_max=v_max, omega_max=omega_max, k_heading=k_heading
        )
        if retrieval not in ("precomputed", "live"):
            raise ValueError(f"retrieval must be 'precomputed' or 'live', got {retrieval!r}")
        if phase not in ("progress", "clock"):
            raise ValueError(f"phase must be 'progress' or 'clock', got {phase!r}")
        known = ("position", "velocity", "goal_delta", "obstacle_distance")
        variables = tuple(v for v in known if v in tuple(variables))
        bad = [v for v in variables if v not in known]
        if bad or not variables:
            raise ValueError(f"variables must be among {known}, got {bad or variables}")
        # Phase and lag need the retrieved position and velocity even when the metric leaves one out.
        outputs = tuple(v for v in known if v in variables or v in ("position", "velocity"))
        self.variables = variables
        self.phase_mode = phase
        self.lag_scale = float(lag_scale)
        self.max_rate = float(max_rate)
        self.obstacle_sigmas = float(obstacle_sigmas)
        self.obstacle_weight = float(obstacle_weight)
        self.obstacle_noise = float(obstacle_noise)
        self.gmr = gmr_of(mixture, ("t",), outputs)
        self._slices = output_slices(self.gmr, outputs)
        self.duration = float(mixture_duration(mixture) if duration is None else duration)
        self.retrieval = retrieval
        self._d_out = len(self.gmr.output_columns)
        if retrieval == "precomputed":
            # GMR on time does not depend on the robot: the retrieved means and covariances (the paper's "general
            # trajectory") are computed once on a fine grid and interpolated linearly in the loop.
            n = max(int(math.ceil(self.duration / grid_step)), 1) + 1
            grid = np.linspace(0.0, self.duration, n)
            means, covs = self.gmr.predict(grid[:, None])
            self._grid_step = self.duration / (n - 1) if n > 1 else 1.0
            self._table = np.hstack([means, covs.reshape(n, -1)])
        self.reset()

    def retrieve(self, s) -> tuple[np.ndarray, np.ndarray]:
        """GMR means (n, d_out) and covariances (n, d_out, d_out) at phases s (n,) [s], clipped to [0, T]."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.duration)
        if self.retrieval == "live":
            return self.gmr.predict(s[:, None])
        x = s / self._grid_step
        i = np.minimum(x.astype(int), len(self._table) - 2) if len(self._table) > 1 else np.zeros(len(s), int)
        f = (x - i)[:, None]
        rows = self._table[i] * (1.0 - f) + self._table[np.minimum(i + 1, len(self._table) - 1)] * f
        d = self._d_out
        return rows[:, :d], rows[:, d:].reshape(len(s), d, d)

    def commands(self, t: float, odometry, obstacle_distance, obstacle_bearing, phase):
        """Commands for n robots at once, one row per robot.

        Parameters
        ----------
        t : float
            Time [s] since the start (all robots started together).
        odometry : array (n, 5)
        obstacle_distance, obstacle_bearing : array (n,)
        phase : array (n,)
            Each robot's phase [s] (0 at the start; the ``next_phase`` of its previous command).

        Returns
        -------
        v, omega : ndarray (n,)
        info : dict of arrays (n, ...)
            ``phase`` (the phase queried), ``next_phase``, ``target`` (n, 2), ``u`` (n, 2), ``lag``, ``rate``,
            ``obstacle_active``.
        """
        odo, d_obs, bearing = as_rows(odometry, obstacle_distance, obstacle_bearing)
        n = len(odo)
        x1, x2, theta = odo[:, 0], odo[:, 1], odo[:, 2]
        if self.phase_mode == "clock":
            phase = np.full(n, float(t))
        phase = np.broadcast_to(np.asarray(phase, dtype=float), (n,))
        s = np.minimum(phase, self.duration)
        h = self.horizon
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
        if self.phase_mode == "clock":
            rate = np.ones(n)
        else:
            rate = np.where(
                lag >= 0,
                1.0 / (1.0 + np.maximum(lag, 0.0) / self.lag_scale),
                np.minimum(1.0 - lag / self.lag_scale, self.max_rate),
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
            g1, g2 = self.goal.tolist()
            fusion.add_isotropic(-1.0, inv2(*cov2(2, "goal_delta")), mean2(2, "goal_delta"), (g1, g2))
        obstacle_active = np.zeros(n, dtype=bool)
        if "obstacle_distance" in self.variables:
            i = sl["obstacle_distance"].start
            obstacle_active = self._add_obstacle_term(
                fusion, means[:, 2, i], covs[:, 2, i, i], d_obs, bearing, theta, x1, x2
            )
        v, w, target, u = self._to_commands(fusion, x1, x2, theta)
        next_phase = phase
        if self.phase_mode == "progress":
            next_phase = np.minimum(phase + rate * self.command_period, self.duration)
        return (
            v,
            w,
            dict(
                phase=s, next_phase=next_phase, target=target, u=u, lag=lag, rate=rate, obstacle_active=obstacle_active
            ),
        )
