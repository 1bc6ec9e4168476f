"""The state-driven policy (the paper's future work ii): GMR on what the robot senses now gives its velocity."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lfd.data.channels import VARIABLES
from lfd.models.gmr import GMR, numpy_sum
from lfd.policies.base import (
    OBSTACLE_VIEW,
    Limits,
    Observation,
    UnicyclePolicy,
    add_obstacle_term,
    add_obstacle_term_one,
    check_fields,
    check_names,
    fused_velocity,
    one_robot,
    reading_within,
)
from lfd.policies.guard import Guard
from lfd.policies.unicycle import Fusion, fhypot, inv2
from lfd.world.maps import Sensor

#: The sensed variables GMR can condition on.
INPUTS = ("position", "goal_delta", "obstacle_distance")


class _PositionMarginal:
    """The mixture's marginal over position (from its ``x, y`` or its ``goal_dx, goal_dy`` columns); the float
    path of one robot (:meth:`responsibilities_one`, :meth:`mean_shift_one`) gives a batch of one's numbers."""

    def __init__(self, weights, means, covariances):
        self.log_w = np.log(np.maximum(weights, 1e-300))
        self.means = means
        self.prec = np.linalg.inv(covariances)
        self.prec_means = np.einsum("kij,kj->ki", self.prec, means)
        self.log_norm = -0.5 * np.linalg.slogdet(covariances)[1]
        self.goal_component = 0
        self._offset = self.log_w + self.log_norm
        # per component: mean (2), precision entries (00, 01, 10, 11), offset, precision-weighted mean (2)
        self._one = [
            (*m, *p.ravel(), c, *pm)
            for m, p, c, pm in zip(means.tolist(), self.prec, self._offset.tolist(), self.prec_means.tolist())
        ]
        self._one = [tuple(float(v) for v in row) for row in self._one]

    def responsibilities(self, x: np.ndarray) -> np.ndarray:
        """Responsibilities (n, K) of the components for positions x (n, 2)."""
        d = np.asarray(x, dtype=float)[:, None, :] - self.means
        logp = self.log_w + self.log_norm - 0.5 * np.einsum("nki,kij,nkj->nk", d, self.prec, d)
        logp -= logp.max(axis=1, keepdims=True)
        h = np.exp(logp)
        return h / h.sum(axis=1, keepdims=True)

    def mean_shift(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean-shift targets (n, 2) and their precisions (n, 2, 2) for responsibilities h (n, K)."""
        A = np.einsum("nk,kij->nij", h, self.prec)
        b = np.einsum("nk,ki->ni", h, self.prec_means)
        a11, a12, a22 = A[:, 0, 0], A[:, 0, 1], A[:, 1, 1]
        det = a11 * a22 - a12 * a12
        target = np.empty((len(h), 2))
        target[:, 0] = (a22 * b[:, 0] - a12 * b[:, 1]) / det
        target[:, 1] = (a11 * b[:, 1] - a12 * b[:, 0]) / det
        return target, A

    def responsibilities_one(self, x1: float, x2: float) -> list[float]:
        """:meth:`responsibilities` of one position, on floats, in the order numpy's ``einsum`` and ``sum`` add a
        batch of one: the quadratic form's four terms (d_i P_ij) d_j one by one (in two pairs when there is one
        component), the normaliser by :func:`lfd.models.gmr.numpy_sum`."""
        one = len(self._one) == 1
        logp = []
        for m1, m2, p00, p01, p10, p11, c, _, _ in self._one:
            d0, d1 = x1 - m1, x2 - m2
            t00, t01, t10, t11 = (d0 * p00) * d0, (d0 * p01) * d1, (d1 * p10) * d0, (d1 * p11) * d1
            q = (0.0 + (0.0 + t00 + t01)) + (0.0 + t10 + t11) if one else 0.0 + t00 + t01 + t10 + t11
            logp.append(c - 0.5 * q)
        top = max(logp)
        h = np.exp([v - top for v in logp]).tolist()
        total = numpy_sum(h)
        return [v / total for v in h]

    def mean_shift_one(self, h: list[float]) -> tuple[tuple[float, float], tuple[float, float, float]]:
        """:meth:`mean_shift` of one robot's responsibilities, on floats (the sums over the components one by
        one from 0, as ``einsum`` adds them): the target and the precision's entries (11, 12, 22)."""
        a11 = a12 = a22 = b1 = b2 = 0.0
        for hk, (_, _, p00, p01, _, p11, _, pm1, pm2) in zip(h, self._one):
            a11, a12, a22 = a11 + hk * p00, a12 + hk * p01, a22 + hk * p11
            b1, b2 = b1 + hk * pm1, b2 + hk * pm2
        det = a11 * a22 - a12 * a12
        return ((a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det), (a11, a12, a22)


def _position_marginal(mixture, goal) -> _PositionMarginal:
    cols = list(mixture.columns)
    if "x" in cols and "y" in cols:
        idx, sign, offset = [cols.index("x"), cols.index("y")], 1.0, np.zeros(2)
    elif "goal_dx" in cols and "goal_dy" in cols:
        # goal delta = g − x: the same Gaussian, mirrored and shifted
        idx, sign, offset = [cols.index("goal_dx"), cols.index("goal_dy")], -1.0, np.asarray(goal, float)
    else:
        raise ValueError(f"the tube term needs position or goal-delta columns, mixture has {tuple(cols)}")
    means = offset + sign * mixture.means[:, idx]
    covs = mixture.covariances[:, idx][:, :, idx]
    marginal = _PositionMarginal(np.asarray(mixture.weights), means, covs)
    marginal.goal_component = int(np.argmin(np.linalg.norm(means - np.asarray(goal, float), axis=1)))
    return marginal


def _columns_of(mixture) -> tuple[str, ...]:
    return tuple(mixture.columns)


def _widen_inputs(mixture, inputs: Sequence[str], floor: float):
    """A copy of the mixture with ``floor²`` added to the variances of the input columns."""
    if floor == 0:
        return mixture
    cols = list(mixture.columns)
    idx = [cols.index(c) for var in inputs for c in VARIABLES[var] if c in cols]
    covs = np.array(mixture.covariances, dtype=float)
    covs[:, idx, idx] += floor**2
    return type(mixture)(mixture.weights, mixture.means, covs, mixture.columns, info=dict(mixture.info))


@dataclass(frozen=True)
class StateDrivenSettings:
    """Settings of :class:`StateDrivenPolicy`.

    Attributes
    ----------
    limits : Limits
        The robot's command period and speed limits.
    sensor : lfd.world.maps.Sensor, optional
        The depth sensor: a reading of nothing (``inf``) counts as its ``range_max`` [m] (default
        ``Sensor()``'s).
    k_heading : float
        Heading gain [1/s] of the unicycle mapping.
    horizon : float
        Look-ahead h [s] of the velocity term (:mod:`lfd.policies.unicycle`).
    inputs : tuple of str
        Variables conditioned on: any of :data:`INPUTS`.
    tube_weight : float
        Scales the tube term's precision (see :class:`StateDrivenPolicy`); 0 leaves the GMR velocity alone.
    min_flow : float
        Below this GMR speed [m/s] the velocity has no direction to pull across: no tube term.
    input_floor : float
        Standard deviation [m] added to every component's inputs (and to the tube's position marginal).
    obstacle_sigmas, obstacle_weight, obstacle_noise : float
        The one-sided obstacle term of :class:`lfd.policies.time_driven.TimeDrivenSettings`, with the
        demonstrations' obstacle distance at the robot's place (GMR of ``obstacle_distance`` on where it is) in
        place of the one at that time; ``obstacle_weight=0`` (the default) leaves it out: without a clock to slow
        down, the term and the velocity field can balance into standstills away from the demonstrations
        (``docs/notes/stable_policy.md`` has the numbers).
    obstacle_view : float
        Field of view [rad] of the learned obstacle distance (default :data:`lfd.policies.base.OBSTACLE_VIEW`,
        the demonstrations' Kinect): from a wider scan (a 360° lidar) the policy reads the nearest range within it
        (:func:`lfd.policies.base.reading_within`); behind the robot a lidar sees what the demonstrations never
        measured, and the one-sided term held robots off the goal beside a box they had passed.
    guard : lfd.policies.guard.Guard
        The guard on v every command passes last: no motion into a sensed obstacle (:mod:`lfd.policies.guard`).
    """

    limits: Limits = Limits()
    sensor: Sensor | None = None
    k_heading: float = 4.0
    horizon: float = 1.0
    inputs: tuple[str, ...] = ("goal_delta", "obstacle_distance")
    tube_weight: float = 10.0
    min_flow: float = 0.05
    input_floor: float = 0.1
    obstacle_sigmas: float = 2.0
    obstacle_weight: float = 0.0
    obstacle_noise: float = 0.15
    obstacle_view: float = OBSTACLE_VIEW
    guard: Guard = Guard()

    def __post_init__(self):
        if not isinstance(self.limits, Limits):
            raise ValueError(f"StateDrivenSettings.limits must be a Limits, got {self.limits!r}")
        if not isinstance(self.guard, Guard):
            raise ValueError(f"StateDrivenSettings.guard must be a lfd.policies.guard.Guard, got {self.guard!r}")
        if self.sensor is not None and not isinstance(self.sensor, Sensor):
            raise ValueError(f"StateDrivenSettings.sensor must be a lfd.world.maps.Sensor, got {self.sensor!r}")
        check_fields(self, positive=("k_heading", "horizon"), finite=("obstacle_sigmas",))
        check_fields(self, positive=("obstacle_view",))
        check_fields(self, non_negative=("tube_weight", "min_flow", "input_floor", "obstacle_weight", "obstacle_noise"))
        check_names(self, "inputs", INPUTS)


class StateDrivenPolicy(UnicyclePolicy):
    """GMR on the robot's sensed state gives the planar velocity [m/s] with its covariance, fused by the §4.4 law
    with a tube term and, optionally, the one-sided obstacle term. Nothing depends on the clock: a robot held up
    resumes where it is.

    The inputs are what the robot senses now (default: the goal delta ``g − x`` [m] from odometry and the
    obstacle distance [m] from the depth scan). A velocity field learned from a handful of paths has no pull back
    toward them: a robot that drifts off the demonstrated corridor meets velocities never demonstrated there. The
    tube term adds that pull within the same metric: a position target at the mean-shift point of the mixture's
    position marginal, ``x̂ = (Σ_k h_k Λ_k)⁻¹ Σ_k h_k Λ_k μ_k`` (``Λ_k`` the inverse position covariance of
    component k, ``h_k`` its responsibility for the robot's position) with precision ``Σ_k h_k Λ_k``, acting
    across the GMR velocity only (``J = nᵀ``, n normal to it), so it pulls the robot back into the corridor
    without holding it back at a component's centre. Every demonstration ends at the goal, so the goal is a
    position target too, with the precision of the component nearest it times that component's responsibility:
    the robot settles at the goal rather than coasting through it.

    The demonstrations of a task often share their last stretch exactly (the planner's path into the goal), so
    some components are millimetres thin across it and their conditional slopes ``Σ_oi Σ_ii⁻¹`` huge.
    ``input_floor`` adds ``input_floor²`` to the input variances of every component before conditioning (ridge
    regression: the robot's state is not known better than that).

    Parameters
    ----------
    mixture : lfd.models.mixture.Mixture
        A GMM over the inputs, ``velocity`` and ``position`` or ``goal_delta`` (for the tube term).
    goal : array-like (2,)
        Goal position [m].
    settings : StateDrivenSettings, optional
    """

    Settings = StateDrivenSettings

    def __init__(self, mixture, goal, settings: StateDrivenSettings | None = None):
        super().__init__(goal, StateDrivenSettings() if settings is None else settings)
        settings = self.settings
        self.inputs = settings.inputs
        self.gmr = GMR(_widen_inputs(mixture, self.inputs, settings.input_floor), self.inputs, ("velocity",))
        self._fill = (settings.sensor or Sensor()).range_max
        where = _widen_inputs(mixture, ("position", "goal_delta"), settings.input_floor)
        self._tube = _position_marginal(where, self.goal) if settings.tube_weight > 0 else None
        # The obstacle distance the demonstrations had at this place: GMR on where the robot is.
        self._where = tuple(v for v in self.inputs if v != "obstacle_distance") or ("goal_delta",)
        self._obstacle_gmr = (
            GMR(where, self._where, ("obstacle_distance",))
            if settings.obstacle_weight > 0 and "obstacle_distance" in _columns_of(mixture)
            else None
        )
        self.reset()

    def state(self, odometry, obstacle_distance) -> np.ndarray:
        """The GMR inputs (n, d_in) for sensed states: odometry (n, 5), obstacle distances (n,) [m]."""
        odo, d_obs = odometry, obstacle_distance
        out = np.empty((len(odo), sum(1 if name == "obstacle_distance" else 2 for name in self.inputs)))
        j = 0
        for name in self.inputs:
            if name == "position":
                out[:, j : j + 2] = odo[:, :2]
            elif name == "goal_delta":
                np.subtract(self.goal, odo[:, :2], out=out[:, j : j + 2])
            else:
                out[:, j] = np.where(np.isfinite(d_obs), d_obs, self._fill)
                j -= 1
            j += 2
        return out

    def commands(self, observation: Observation) -> tuple[np.ndarray, np.ndarray]:
        """(v [m/s], ω [rad/s]) (n,) for the robots of ``observation`` (no state: each row alone).

        ``last_``: ``phase`` (the clock [s]), ``target`` (n, 2) the fused position [m], ``u`` (n, 2) the planar
        velocity [m/s], ``obstacle_active``.
        """
        self.robot_rows(observation)
        settings = self.settings
        odo = observation.odometry
        d_obs, bearing = reading_within(observation, self.settings.obstacle_view)
        n = len(odo)
        x1, x2, theta = odo[:, 0], odo[:, 1], odo[:, 2]
        mean, cov = self.gmr.predict_rows(self.state(odo, d_obs))
        m1, m2 = mean[:, 0], mean[:, 1]
        h = settings.horizon
        fusion = Fusion()
        fusion.add_isotropic(1.0 / h, inv2(cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]), (m1, m2), (-x1 / h, -x2 / h))
        if self._tube is not None:
            tube = self._tube
            resp = tube.responsibilities(odo[:, :2])
            speed = np.hypot(m1, m2)
            flowing = speed > settings.min_flow
            if flowing.any():
                # Across the flow only: along it the velocity term decides, else the robot would be held back
                # at the component centres.
                target, prec = tube.mean_shift(resp)
                norm = np.where(flowing, speed, 1.0)
                n1, n2 = -m2 / norm, m1 / norm
                w_n = settings.tube_weight * (
                    n1 * n1 * prec[:, 0, 0] + 2 * n1 * n2 * prec[:, 0, 1] + n2 * n2 * prec[:, 1, 1]
                )
                fusion.add_row(n1, n2, w_n, n1 * target[:, 0] + n2 * target[:, 1], 0.0, where=flowing)
            # Every demonstration ends at the goal: within the last component it attracts, in full.
            g = tube.goal_component
            wg = settings.tube_weight * resp[:, g]
            (p11, p12), (_, p22) = tube.prec[g].tolist()
            fusion.add_isotropic(1.0, (wg * p11, wg * p12, wg * p22), self.goal.tolist())
        obstacle_active = np.zeros(n, dtype=bool)
        if self._obstacle_gmr is not None:
            d_mean, d_cov = self._obstacle_gmr.predict_rows(self._place(x1, x2))
            obstacle_active = add_obstacle_term(
                fusion, settings, d_mean[:, 0], d_cov[:, 0, 0], d_obs, bearing, theta, x1, x2
            )
        target, u = fused_velocity(fusion, x1, x2, h)
        u = self.modulated(observation, u)
        v, w = self.to_unicycle(u, theta)
        asked = v
        v = self.guarded(observation, v)
        self.last_ = dict(
            phase=np.full(n, observation.t), target=target, u=u, obstacle_active=obstacle_active, guarded=v < asked
        )
        return v, w

    def _place(self, x1, x2) -> np.ndarray:
        g1, g2 = self.goal.tolist()
        out = []
        for name in self._where:
            out.extend((x1, x2) if name == "position" else (g1 - x1, g2 - x2))
        return np.column_stack(out)

    def command(
        self, t: float, odometry, obstacle_distance: float = math.inf, obstacle_bearing: float = 0.0
    ) -> tuple[float, float]:
        """(v [m/s], ω [rad/s]) of one robot: :meth:`commands` of a batch of one, computed on Python floats with
        the same operations in the same order (the same numbers, bit for bit; ``tests/policies/test_interface.py``),
        for a robot driven one command at a time."""
        obs = one_robot(self.n_robots, t, odometry, obstacle_distance, obstacle_bearing)
        if obs is None or not self.guard_idle_one():
            return super().command(t, odometry, obstacle_distance, obstacle_bearing)
        # no scan and no tracks: the reading is the one given, and the guard has nothing to act on
        t, (x1, x2, theta, _, _), d_obs, bearing = obs
        self.guard_observe_one(t, x1, x2)
        settings = self.settings
        g1, g2 = self.goal.tolist()
        state: list[float] = []
        for name in self.inputs:
            if name == "position":
                state += (x1, x2)
            elif name == "goal_delta":
                state += (g1 - x1, g2 - x2)
            else:
                state.append(d_obs if math.isfinite(d_obs) else self._fill)
        mean, cov = self.gmr.predict_row(state)
        m1, m2 = mean
        h = settings.horizon
        fusion = Fusion()
        fusion.add_isotropic(1.0 / h, inv2(cov[0][0], cov[0][1], cov[1][1]), (m1, m2), (-x1 / h, -x2 / h))
        if self._tube is not None:
            tube = self._tube
            resp = tube.responsibilities_one(x1, x2)
            speed = fhypot(m1, m2)
            if speed > settings.min_flow:
                (c1, c2), (a11, a12, a22) = tube.mean_shift_one(resp)
                n1, n2 = -m2 / speed, m1 / speed
                w_n = settings.tube_weight * (n1 * n1 * a11 + 2 * n1 * n2 * a12 + n2 * n2 * a22)
                fusion.add_row(n1, n2, w_n, n1 * c1 + n2 * c2, 0.0)
            g = tube.goal_component
            wg = settings.tube_weight * resp[g]
            (p11, p12), (_, p22) = tube.prec[g].tolist()
            fusion.add_isotropic(1.0, (wg * p11, wg * p12, wg * p22), (g1, g2))
        obstacle_active = False
        if self._obstacle_gmr is not None:
            place: list[float] = []
            for name in self._where:
                place += (x1, x2) if name == "position" else (g1 - x1, g2 - x2)
            d_mean, d_cov = self._obstacle_gmr.predict_row(place)
            obstacle_active = add_obstacle_term_one(
                fusion, settings, d_mean[0], d_cov[0][0], d_obs, bearing, theta, x1, x2
            )
        xs1, xs2 = fusion.solve()
        u1, u2 = (xs1 - x1) / h, (xs2 - x2) / h
        v, w = self.to_unicycle_one(u1, u2, theta)
        self.last_ = dict(phase=t, target=(xs1, xs2), u=(u1, u2), obstacle_active=obstacle_active, guarded=False)
        return v, w
