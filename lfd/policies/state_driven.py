"""The state-driven policy: GMR on the robot's state (position, obstacle distance), tracked with the §4.4 law."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lfd.data.preprocess import VARIABLES
from lfd.policies.base import Policy, as_rows, gmr_of
from lfd.policies.unicycle import Fusion, inv2


class _PositionMarginal:
    """The mixture's marginal over position (from its ``x, y`` or its ``goal_dx, goal_dy`` columns)."""

    def __init__(self, weights, means, covariances):
        self.log_w = np.log(np.maximum(weights, 1e-300))
        self.means = means
        self.prec = np.linalg.inv(covariances)
        self.prec_means = np.einsum("kij,kj->ki", self.prec, means)
        self.log_norm = -0.5 * np.linalg.slogdet(covariances)[1]
        self.goal_component = 0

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
        return np.column_stack([(a22 * b[:, 0] - a12 * b[:, 1]) / det, (a11 * b[:, 1] - a12 * b[:, 0]) / det]), A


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


class StateDrivenPolicy(Policy):
    """The paper's future work (ii): GMR on the robot's sensed state gives the velocity directly.

    The inputs are what the robot senses now (default: the goal delta ``g − x`` [m] from odometry and the
    obstacle distance [m] from the depth scan); the output is the planar velocity [m/s] with its covariance. The
    metric has that velocity term, the tube terms below and, optionally, the one-sided obstacle term; the fused
    velocity is mapped to (v, ω). Nothing depends on the clock: a robot held up resumes where it is.

    A velocity field learned from a handful of paths has no pull back toward them: a robot that drifts off the
    demonstrated corridor (late in a turn, say) meets velocities that were never demonstrated there. The tube
    term adds that pull within the same metric: a position target at the mean-shift point of the mixture's
    position marginal, ``x̂ = (Σ_k h_k Λ_k)⁻¹ Σ_k h_k Λ_k μ_k`` with ``Λ_k`` the inverse position covariance of
    component k and ``h_k`` its responsibility for the robot's position, and precision ``Σ_k h_k Λ_k``. The
    components are long along the paths and narrow across them. The term acts across the GMR velocity only
    (``J = nᵀ`` with n normal to it), so it pulls the robot back into the corridor without holding it back at a
    component's centre. Every demonstration ends at the goal, so the goal itself is a position target too, with
    the precision of the component nearest it times that component's responsibility: the robot settles at the
    goal rather than coasting through it on the demonstrations' arrival speed.

    The demonstrations of a task often share their last stretch exactly (the planner's path into the goal), so
    some components are millimetres thin across it; their conditional slopes ``Σ_oi Σ_ii⁻¹`` are then huge and
    a robot a few centimetres off that line meets wild extrapolated velocities. ``input_floor`` adds a variance
    floor ``input_floor²`` to the input block of every component before conditioning: ridge regression, or
    equivalently saying the robot's state is not known better than that.

    Parameters
    ----------
    mixture : lfd.models.mixture.Mixture
        A GMM over the inputs, ``velocity`` and ``position`` or ``goal_delta`` (for the tube term).
    inputs : sequence of str
        Variables conditioned on: "goal_delta", "obstacle_distance" and/or "position".
    tube_weight : float
        Scales the tube term's precision; 0 leaves the GMR velocity alone.
    input_floor : float
        Standard deviation [m] added to every component's inputs (and to the tube's position marginal).
    obstacle_sigmas, obstacle_weight, obstacle_noise : float
        The one-sided obstacle term of :class:`TimeDrivenPolicy`, with the demonstrations' obstacle distance at
        the robot's place (GMR of ``obstacle_distance`` on the goal delta) in place of the one at that time;
        ``obstacle_weight=0`` (the default) leaves it out. Off by default because without a clock to slow down
        it trades one failure for another: with weight 20-50 the crossing box of task 2 hits the robot about
        half as often, but from starts outside the demonstrations' region the term and the velocity field
        balance into standstills (task 2 wide region: 94 % success without it, 60-70 % with it).
    """

    def __init__(
        self,
        mixture,
        goal,
        *,
        command_period: float = 0.05,
        horizon: float = 1.0,
        inputs: Sequence[str] = ("goal_delta", "obstacle_distance"),
        v_max: float = 0.7,
        omega_max: float = np.pi,
        k_heading: float = 4.0,
        range_max: float | None = None,
        tube_weight: float = 10.0,
        min_flow: float = 0.05,
        input_floor: float = 0.1,
        obstacle_sigmas: float = 2.0,
        obstacle_weight: float = 0.0,
        obstacle_noise: float = 0.15,
    ):
        super().__init__(
            goal, command_period=command_period, horizon=horizon, v_max=v_max, omega_max=omega_max, k_heading=k_heading
        )
        known = ("position", "goal_delta", "obstacle_distance")
        inputs = tuple(inputs)
        bad = [v for v in inputs if v not in known]
        if bad or not inputs:
            raise ValueError(f"state inputs must be among {known}, got {bad or inputs}")
        self.inputs = inputs
        if input_floor < 0:
            raise ValueError(f"input_floor must not be negative, got {input_floor!r}")
        self.input_floor = float(input_floor)
        self.gmr = gmr_of(_widen_inputs(mixture, inputs, self.input_floor), inputs, ("velocity",))
        self.range_max = range_max
        if tube_weight < 0 or obstacle_weight < 0:
            raise ValueError(
                f"tube_weight and obstacle_weight must not be negative, got {tube_weight!r}, {obstacle_weight!r}"
            )
        self.tube_weight = float(tube_weight)
        self.min_flow = float(min_flow)
        where = _widen_inputs(mixture, ("position", "goal_delta"), self.input_floor)
        self._tube = _position_marginal(where, self.goal) if tube_weight > 0 else None
        # The obstacle distance the demonstrations had at this place: GMR on where the robot is.
        self._where = tuple(v for v in inputs if v != "obstacle_distance") or ("goal_delta",)
        self.obstacle_sigmas = float(obstacle_sigmas)
        self.obstacle_weight = float(obstacle_weight)
        self.obstacle_noise = float(obstacle_noise)
        self._obstacle_gmr = (
            gmr_of(where, self._where, ("obstacle_distance",))
            if obstacle_weight > 0 and "obstacle_distance" in _columns_of(mixture)
            else None
        )
        self.reset()

    def state(self, odometry, obstacle_distance) -> np.ndarray:
        """The GMR inputs (n, d_in) for sensed states: odometry (n, 5) or (5,), obstacle distances (n,)."""
        odo, d_obs, _ = as_rows(odometry, obstacle_distance, 0.0)
        parts = []
        for name in self.inputs:
            if name == "position":
                parts.append(odo[:, :2])
            elif name == "goal_delta":
                parts.append(self.goal - odo[:, :2])
            else:
                fill = self.range_max if self.range_max is not None else 4.0
                parts.append(np.where(np.isfinite(d_obs), d_obs, fill)[:, None])
        return np.hstack(parts)

    def commands(self, t: float, odometry, obstacle_distance, obstacle_bearing, phase=0.0):
        """Commands for n robots at once, one row per robot; as :meth:`TimeDrivenPolicy.commands` (``t`` and
        ``phase`` are not used; ``info["phase"]`` is ``t``)."""
        odo, d_obs, bearing = as_rows(odometry, obstacle_distance, obstacle_bearing)
        n = len(odo)
        x1, x2, theta = odo[:, 0], odo[:, 1], odo[:, 2]
        mean, cov = self.gmr.predict_rows(self.state(odo, d_obs))
        m1, m2 = mean[:, 0], mean[:, 1]
        h = self.horizon
        fusion = Fusion()
        fusion.add_isotropic(1.0 / h, inv2(cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]), (m1, m2), (-x1 / h, -x2 / h))
        if self._tube is not None:
            tube = self._tube
            resp = tube.responsibilities(odo[:, :2])
            speed = np.hypot(m1, m2)
            flowing = speed > self.min_flow
            if flowing.any():
                # Across the flow only: along it the velocity term decides, else the robot would be held back
                # at the component centres.
                target, prec = tube.mean_shift(resp)
                norm = np.where(flowing, speed, 1.0)
                n1, n2 = -m2 / norm, m1 / norm
                w_n = self.tube_weight * (
                    n1 * n1 * prec[:, 0, 0] + 2 * n1 * n2 * prec[:, 0, 1] + n2 * n2 * prec[:, 1, 1]
                )
                fusion.add_row(n1, n2, w_n, n1 * target[:, 0] + n2 * target[:, 1], 0.0, where=flowing)
            # Every demonstration ends at the goal: within the last component it attracts, in full.
            g = tube.goal_component
            wg = self.tube_weight * resp[:, g]
            (p11, p12), (_, p22) = tube.prec[g].tolist()
            fusion.add_isotropic(1.0, (wg * p11, wg * p12, wg * p22), self.goal.tolist())
        obstacle_active = np.zeros(n, dtype=bool)
        if self._obstacle_gmr is not None:
            d_mean, d_cov = self._obstacle_gmr.predict_rows(self._place(x1, x2))
            obstacle_active = self._add_obstacle_term(
                fusion, d_mean[:, 0], d_cov[:, 0, 0], d_obs, bearing, theta, x1, x2
            )
        v, w, target, u = self._to_commands(fusion, x1, x2, theta)
        now = np.full(n, float(t))
        return v, w, dict(phase=now, next_phase=now, target=target, u=u, obstacle_active=obstacle_active)

    def _place(self, x1, x2) -> np.ndarray:
        g1, g2 = self.goal.tolist()
        out = []
        for name in self._where:
            out.extend((x1, x2) if name == "position" else (g1 - x1, g2 - x2))
        return np.column_stack(out)
