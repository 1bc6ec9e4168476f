"""The paper's §4.4 control law: GMR targets fused by precision into a planar velocity, then unicycle commands.

The imitation metric
--------------------
At a command step the robot is at position ``x_t`` (2,) [m]. GMR gives, for each variable i, a target
``ξ̂_i`` and its covariance ``Σ̂_i``; the metric is

    H = Σ_i (ξ̂_i − ξ_i)ᵀ W_i (ξ̂_i − ξ_i),      W_i = Σ̂_i⁻¹,

where every variable is tied to the position ``x`` the robot will reach a horizon ``h`` later by a linear
constraint ``ξ_i = J_i x + c_i``:

    position           ξ = x                    J = I,      c = 0
    goal delta         ξ = g − x                J = −I,     c = g           (paper eq. 8)
    velocity           ξ = (x − x_t) / h        J = I / h,  c = −x_t / h    (paper eq. 9, discretised)
    obstacle distance  ξ ≈ d_t + nᵀ (x − x_t)   J = nᵀ,     c = d_t − nᵀ x_t
                       (linearised about the sensed distance d_t; n is the unit vector from the nearest
                       obstacle point to the robot, the distance's gradient)

Lagrangian ``L = H + Σ_i λ_iᵀ (ξ_i − J_i x − c_i)``. Stationarity in ξ_i gives
``λ_i = 2 W_i (ξ̂_i − ξ_i)``; stationarity in x gives ``Σ_i J_iᵀ λ_i = 0``. Substituting the constraints,

    Σ_i J_iᵀ W_i (ξ̂_i − J_i x − c_i) = 0   ⇒   x* = (Σ_i J_iᵀ W_i J_i)⁻¹ Σ_i J_iᵀ W_i (ξ̂_i − c_i),

a precision-weighted fusion of the positions every variable asks for (``ξ̂_i − c_i`` mapped back through J_i).
The commanded planar velocity is ``u = (x* − x_t) / h``. The matrix ``A = Σ J_iᵀ W_i J_i`` is the precision of
the fused target.

Why a horizon: with only a position and a velocity term the law reads, per axis,
``u = (v̂ + h ρ e) / (1 + h² ρ)`` with ``e = p̂ − x_t`` and ``ρ = W_p / W_v``, a position feedback of gain
``h ρ / (1 + h² ρ) ≤ 1 / (2h)``. At the paper's literal ``h = 1/20 s`` the gain is ~ρ/20 s⁻¹, i.e. drift from
the retrieved path decays over tens of seconds; a horizon of the order of a second (the default) keeps the
paper's fusion but lets the position term correct drift within a couple of seconds. ``h`` equal to the command
period is the paper's law exactly.

Policies
--------
:class:`TimeDrivenPolicy` (the paper's, GMR on time) and :class:`StateDrivenPolicy` (the paper's future work ii,
GMR on the sensed goal delta and obstacle distance) both assemble terms of this metric every command period and
solve it in closed form; their docstrings give the terms each adds beyond the paper and why.
:func:`reference_check` is the paper's §5.2 check of the law against a recorded demonstration.

Unicycle
--------
The Turtlebot cannot move sideways: ``u`` becomes a linear speed along the heading, ``v = |u| cos(e)`` (zero
when the robot faces away by more than 90°, so it turns in place first), and an angular rate turning toward the
direction of ``u``, ``ω = k_θ e``, with ``e`` the heading error; both clipped to the robot's limits.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from lfd.metrics import wrap_angle

__all__ = ["Term", "precision", "fuse", "imitation_cost", "imitation_terms", "wrap_angle", "unicycle_command",
           "integrate_unicycle", "unicycle_step", "mixture_duration", "TimeDrivenPolicy", "StateDrivenPolicy",
           "reference_check"]


class Term(NamedTuple):
    """One variable of the imitation metric: ``(target − (J x + c))ᵀ W (target − (J x + c))``.

    Attributes
    ----------
    target : ndarray (d,)
        The GMR mean ξ̂ of the variable.
    precision : ndarray (d, d)
        W = Σ̂⁻¹.
    jacobian : ndarray (d, 2)
        J, how the variable depends on the position x.
    offset : ndarray (d,)
        c.
    """

    target: np.ndarray
    precision: np.ndarray
    jacobian: np.ndarray
    offset: np.ndarray


def precision(cov: np.ndarray, jitter: float = 1e-9) -> np.ndarray:
    """Inverse of covariance matrices (..., d, d), regularised by ``jitter`` times the mean variance."""
    cov = np.asarray(cov, dtype=float)
    d = cov.shape[-1]
    scale = np.trace(cov, axis1=-2, axis2=-1)[..., None, None] / d
    eye = np.eye(d)
    return np.linalg.inv(cov + jitter * np.maximum(scale, 1e-12) * eye)


def fuse(terms: Sequence[Term]) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form minimiser of the imitation metric over the position x.

    Returns
    -------
    x : ndarray (2,)
        x* = (Σ JᵀWJ)⁻¹ Σ JᵀW(ξ̂ − c).
    A : ndarray (2, 2)
        Σ JᵀWJ, the precision of x*.
    """
    if not terms:
        raise ValueError("the imitation metric needs at least one term")
    A = np.zeros((2, 2))
    b = np.zeros(2)
    for term in terms:
        JtW = term.jacobian.T @ term.precision
        A += JtW @ term.jacobian
        b += JtW @ (term.target - term.offset)
    return np.linalg.solve(A, b), A


def imitation_cost(x: np.ndarray, terms: Sequence[Term]) -> float:
    """The metric H(x) with every constraint substituted."""
    total = 0.0
    for term in terms:
        r = term.target - (term.jacobian @ x + term.offset)
        total += float(r @ term.precision @ r)
    return total


def imitation_terms(x_t: np.ndarray, horizon: float, *, position=None, velocity=None, goal_delta=None,
                    goal=None, obstacle=None) -> list[Term]:
    """The terms of §4.4 for a robot at ``x_t`` (2,) looking ``horizon`` [s] ahead.

    Parameters
    ----------
    position, velocity, goal_delta : (mean (2,), covariance (2, 2)) or None
        GMR targets: position [m] at the horizon, mean planar velocity [m/s] over it, goal minus position [m].
    goal : ndarray (2,)
        Needed with ``goal_delta``.
    obstacle : (sensed distance d_t [m], gradient n (2,), target [m], variance [m²]) or None
        The obstacle-distance term, linearised about the sensed distance.
    """
    x_t = np.asarray(x_t, dtype=float)
    eye = np.eye(2)
    terms = []
    if position is not None:
        terms.append(Term(np.asarray(position[0], float), precision(position[1]), eye, np.zeros(2)))
    if velocity is not None:
        terms.append(Term(np.asarray(velocity[0], float), precision(velocity[1]), eye / horizon, -x_t / horizon))
    if goal_delta is not None:
        if goal is None:
            raise ValueError("the goal-delta term needs the goal position")
        terms.append(Term(np.asarray(goal_delta[0], float), precision(goal_delta[1]), -eye,
                          np.asarray(goal, float)))
    if obstacle is not None:
        d_t, n, target, var = obstacle
        n = np.asarray(n, dtype=float).reshape(1, 2)
        terms.append(Term(np.array([target], float), np.array([[1.0 / var]]), n,
                          np.array([d_t - (n @ x_t)[0]])))
    return terms


def unicycle_command(u: np.ndarray, theta, *, v_max: float, omega_max: float, k_heading: float = 4.0,
                     min_speed: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Planar velocities to differential-drive commands.

    Parameters
    ----------
    u : ndarray (2,) or (n, 2)
        Desired planar velocity [m/s], world frame.
    theta : float or ndarray (n,)
        Current heading [rad].
    v_max, omega_max : float
        Limits [m/s], [rad/s]; v is in [0, v_max] (the robot drives forward only), |ω| ≤ omega_max.
    k_heading : float
        Heading gain [1/s]: ω = k_heading · heading error before clipping.
    min_speed : float
        Below this desired speed [m/s] the direction is meaningless: v = ω = 0.

    Returns
    -------
    v, omega : float or ndarray (n,)
    """
    u = np.asarray(u, dtype=float)
    single = u.ndim == 1
    u = np.atleast_2d(u)
    theta = np.broadcast_to(np.asarray(theta, dtype=float), (len(u),))
    speed = np.hypot(u[:, 0], u[:, 1])
    err = wrap_angle(np.arctan2(u[:, 1], u[:, 0]) - theta)
    moving = speed >= min_speed
    v = np.where(moving, np.clip(speed * np.cos(err), 0.0, v_max), 0.0)
    omega = np.where(moving, np.clip(k_heading * err, -omega_max, omega_max), 0.0)
    if single:
        return float(v[0]), float(omega[0])
    return v, omega


def integrate_unicycle(pose: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """Poses (n+1, 3) of a unicycle holding each command (v_k, ω_k) for ``dt`` [s], exact along arcs."""
    v = np.asarray(v, dtype=float)
    omega = np.asarray(omega, dtype=float)
    theta = pose[2] + np.concatenate(([0.0], np.cumsum(omega * dt)))
    th0, th1 = theta[:-1], theta[1:]
    small = np.abs(omega) < 1e-9
    w = np.where(small, 1.0, omega)
    # Exact displacement along a circular arc; the straight-line limit where ω ≈ 0.
    dx = np.where(small, v * dt * np.cos(th0), v / w * (np.sin(th1) - np.sin(th0)))
    dy = np.where(small, v * dt * np.sin(th0), -v / w * (np.cos(th1) - np.cos(th0)))
    xy = pose[:2] + np.column_stack([np.concatenate(([0.0], np.cumsum(dx))),
                                     np.concatenate(([0.0], np.cumsum(dy)))])
    return np.column_stack([xy, wrap_angle(theta)])


def unicycle_step(poses: np.ndarray, v, omega, dt: float) -> np.ndarray:
    """Poses (n, 3) of n unicycles after holding (v, ω) (n,) for ``dt`` [s]: one step of
    :func:`integrate_unicycle` per row, with the same arithmetic (dead reckoning in the batched control loop)."""
    poses = np.asarray(poses, dtype=float)
    v = np.asarray(v, dtype=float)
    omega = np.asarray(omega, dtype=float)
    th0 = poses[:, 2]
    th1 = th0 + omega * dt
    small = np.abs(omega) < 1e-9
    w = np.where(small, 1.0, omega)
    dx = np.where(small, v * dt * np.cos(th0), v / w * (np.sin(th1) - np.sin(th0)))
    dy = np.where(small, v * dt * np.sin(th0), -v / w * (np.cos(th1) - np.cos(th0)))
    return np.column_stack([poses[:, 0] + dx, poses[:, 1] + dy, wrap_angle(th1)])


# ---------------------------------------------------------------------------------------------------------------
# The same law for a batch of robots, for the control loop

def _inv2(p, q, r, jitter: float = 1e-9):
    """(w11, w12, w22) of the inverses of [[p, q], [q, r]] (floats or arrays (n,)), regularised as
    :func:`precision` does."""
    j = jitter * np.maximum(0.5 * (p + r), 1e-12)
    p = p + j
    r = r + j
    det = p * r - q * q
    return r / det, -q / det, p / det


class _Fusion:
    """Accumulates A = Σ JᵀWJ and b = Σ JᵀW(ξ̂ − c) of :func:`fuse` for n robots at once, as arrays (n,) of
    the entries of the symmetric 2 × 2 A and of b.

    Elementwise arithmetic only, so each robot's numbers do not depend on which other robots share the batch
    (``tests/test_control.py`` checks it, and checks the law against :func:`fuse`).
    """

    __slots__ = ("a", "b", "c", "u", "v")

    def __init__(self):
        self.a = self.b = self.c = self.u = self.v = 0.0

    def add_isotropic(self, alpha, w, target, offset=(0.0, 0.0)) -> None:
        """A term with J = alpha I and precision w = (w11, w12, w22)."""
        w11, w12, w22 = w
        e1 = target[0] - offset[0]
        e2 = target[1] - offset[1]
        a2 = alpha * alpha
        self.a = self.a + a2 * w11
        self.b = self.b + a2 * w12
        self.c = self.c + a2 * w22
        self.u = self.u + alpha * (w11 * e1 + w12 * e2)
        self.v = self.v + alpha * (w12 * e1 + w22 * e2)

    def add_row(self, n1, n2, w, target, offset, where=None) -> None:
        """A scalar term with J = (n1, n2) and precision w; ``where`` (bool (n,)) adds it for those robots only."""
        e = w * (target - offset)
        terms = (w * n1 * n1, w * n1 * n2, w * n2 * n2, n1 * e, n2 * e)
        for name, term in zip(self.__slots__, terms):
            total = getattr(self, name) + term
            setattr(self, name, total if where is None else np.where(where, total, getattr(self, name)))

    def solve(self):
        det = self.a * self.c - self.b * self.b
        return (self.c * self.u - self.b * self.v) / det, (self.a * self.v - self.b * self.u) / det


def _unicycle(u1: float, u2: float, theta: float, v_max: float, omega_max: float, k_heading: float,
              min_speed: float = 1e-3) -> tuple[float, float]:
    """:func:`unicycle_command` for one velocity, in floats (for policies stepped one robot at a time)."""
    speed = math.hypot(u1, u2)
    if speed < min_speed:
        return 0.0, 0.0
    err = (math.atan2(u2, u1) - theta + math.pi) % (2 * math.pi) - math.pi
    v = min(max(speed * math.cos(err), 0.0), v_max)
    return v, min(max(k_heading * err, -omega_max), omega_max)


def _as_rows(odometry, obstacle_distance, obstacle_bearing):
    """Odometry (n, 5) and the obstacle distance and bearing broadcast to (n,)."""
    odo = np.asarray(odometry, dtype=float).reshape(-1, 5)
    n = len(odo)
    return (odo, np.broadcast_to(np.asarray(obstacle_distance, dtype=float), (n,)),
            np.broadcast_to(np.asarray(obstacle_bearing, dtype=float), (n,)))


def _first_row(info: dict) -> dict:
    """The scalar ``last_`` of one robot from the batch ``info`` of :meth:`_Policy.commands`."""
    out = {}
    for key, value in info.items():
        if key == "next_phase":
            continue
        row = np.asarray(value)[0]
        out[key] = tuple(row.tolist()) if row.ndim else (bool(row) if row.dtype == bool else float(row))
    return out


# ---------------------------------------------------------------------------------------------------------------
# Policies

def _gmr(mixture, inputs, outputs):
    from lfd.models.gmr import GMR  # the learning core; imported late so the control law works on plain arrays alone
    return GMR(mixture, inputs=inputs, outputs=outputs)


def _output_slices(gmr, variables: Sequence[str]) -> dict[str, slice]:
    out = {}
    for var in variables:
        idx = gmr.output_slice(var)
        out[var] = slice(idx[0], idx[-1] + 1)
    return out


def mixture_duration(mixture) -> float:
    """Length T [s] of the common time axis a time-based mixture was fitted on.

    ``mixture.info["duration"]`` when the fit recorded it; otherwise from the data: the processed demos sample t
    uniformly on [0, T], so the mixture's mean of t is T / 2.
    """
    info = getattr(mixture, "info", None) or {}
    if info.get("duration"):
        return float(info["duration"])
    cols = list(mixture.columns)
    if "t" not in cols:
        raise ValueError(f"the mixture has no time column (columns {tuple(cols)})")
    k = cols.index("t")
    return float(2.0 * np.dot(mixture.weights, mixture.means[:, k]))


class _Policy:
    """Shared parts: robot limits, the unicycle mapping, and what the last command was made of."""

    def __init__(self, goal, *, command_period: float, horizon: float, v_max: float, omega_max: float,
                 k_heading: float):
        self.goal = np.asarray(goal, dtype=float)
        if self.goal.shape != (2,):
            raise ValueError(f"goal must be (x, y), got {self.goal.tolist()}")
        for name, value in (("command_period", command_period), ("horizon", horizon), ("v_max", v_max),
                            ("omega_max", omega_max), ("k_heading", k_heading)):
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be positive, got {value!r}")
        self.command_period = float(command_period)
        self.horizon = float(horizon)
        self.v_max = float(v_max)
        self.omega_max = float(omega_max)
        self.k_heading = float(k_heading)
        self.last_: dict = {}

    @classmethod
    def for_map(cls, mixture, map, **kwargs):
        """The policy with the goal, command period and robot limits of ``map`` (an :class:`lfd.maps.Map`)."""
        kwargs.setdefault("command_period", 1.0 / map.command_rate)
        kwargs.setdefault("v_max", map.robot.v_max)
        kwargs.setdefault("omega_max", map.robot.omega_max)
        return cls(mixture, map.goal, **kwargs)

    def reset(self, start=None) -> None:
        """Start a new episode (phase 0)."""
        self.phase_ = 0.0
        self.last_ = {}

    def command(self, t: float, odometry: np.ndarray, obstacle_distance: float = np.inf,
                obstacle_bearing: float = 0.0) -> tuple[float, float]:
        """(v [m/s], ω [rad/s]) for the robot's sensed state at time ``t`` [s] since the start.

        Parameters
        ----------
        odometry : array (5,)
            x, y [m], theta [rad], v [m/s], ω [rad/s] as sensed.
        obstacle_distance, obstacle_bearing : float
            Shortest depth range [m] and its bearing [rad, robot frame]; ``inf`` for nothing sensed.

        The one-robot case of :meth:`commands`; ``last_`` says what the command was made of.
        """
        v, w, info = self.commands(t, odometry, obstacle_distance, obstacle_bearing, self.phase_)
        self.phase_ = float(info["next_phase"][0])
        self.last_ = _first_row(info)
        return float(v[0]), float(w[0])

    def _to_commands(self, fusion: "_Fusion", x1, x2, theta):
        """Fused target, planar velocity and (v, ω) of the unicycle mapping."""
        xs1, xs2 = fusion.solve()
        h = self.horizon
        u = np.column_stack([(xs1 - x1) / h, (xs2 - x2) / h])
        v, w = unicycle_command(u, theta, v_max=self.v_max, omega_max=self.omega_max, k_heading=self.k_heading)
        return v, w, np.column_stack([xs1, xs2]), u

    def _add_obstacle_term(self, fusion: "_Fusion", d_mean, d_var, obstacle_distance, obstacle_bearing, theta,
                           x1, x2):
        """The one-sided obstacle term: active only below ``d̂ − obstacle_sigmas · σ`` (and for a finite sensed
        distance); returns where it acted (bool (n,))."""
        var = d_var + self.obstacle_noise ** 2
        floor = d_mean - self.obstacle_sigmas * np.sqrt(var)
        active = np.isfinite(obstacle_distance) & (obstacle_distance < floor)
        if not active.any():
            return active
        d = np.where(active, obstacle_distance, floor)
        # Linearised about the sensed distance: d(x) ≈ d_t + nᵀ(x − x_t), n pointing away from the nearest scan
        # point.
        a = theta + obstacle_bearing
        n1, n2 = -np.cos(a), -np.sin(a)
        fusion.add_row(n1, n2, self.obstacle_weight / var, floor, d - n1 * x1 - n2 * x2, where=active)
        return active


class TimeDrivenPolicy(_Policy):
    """The paper's policy: GMR on time gives position, velocity, goal-delta (and obstacle-distance) targets, fused
    by :func:`fuse` at every command step.

    Parameters
    ----------
    mixture : lfd.models.gmm.Mixture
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

    def __init__(self, mixture, goal, *, command_period: float = 0.05, horizon: float = 1.0,
                 variables: Sequence[str] = ("position", "velocity", "goal_delta", "obstacle_distance"),
                 phase: str = "progress", lag_scale: float = 0.3, max_rate: float = 3.0,
                 obstacle_sigmas: float = 2.0, obstacle_weight: float = 50.0, obstacle_noise: float = 0.15,
                 v_max: float = 0.7, omega_max: float = np.pi, k_heading: float = 4.0,
                 duration: float | None = None, retrieval: str = "precomputed", grid_step: float = 0.01):
        super().__init__(goal, command_period=command_period, horizon=horizon, v_max=v_max, omega_max=omega_max,
                         k_heading=k_heading)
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
        self.gmr = _gmr(mixture, ("t",), outputs)
        self._slices = _output_slices(self.gmr, outputs)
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
        odo, d_obs, bearing = _as_rows(odometry, obstacle_distance, obstacle_bearing)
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
            rate = np.where(lag >= 0, 1.0 / (1.0 + np.maximum(lag, 0.0) / self.lag_scale),
                            np.minimum(1.0 - lag / self.lag_scale, self.max_rate))

        fusion = _Fusion()
        if "position" in self.variables:
            fusion.add_isotropic(1.0, _inv2(*cov2(2, "position")), mean2(2, "position"))
        if "velocity" in self.variables:
            # On the warped clock the retrieved path moves at (ds/dt) dp̂/ds: a robot held up is asked to wait,
            # not to rush (never faster than demonstrated, though). J = I/h, c = −x_t/h.
            k = np.minimum(rate, 1.0)
            w1, w2 = mean2(1, "velocity")
            fusion.add_isotropic(1.0 / h, _inv2(*cov2(1, "velocity")), (k * w1, k * w2), (-x1 / h, -x2 / h))
        if "goal_delta" in self.variables:
            g1, g2 = self.goal.tolist()
            fusion.add_isotropic(-1.0, _inv2(*cov2(2, "goal_delta")), mean2(2, "goal_delta"), (g1, g2))
        obstacle_active = np.zeros(n, dtype=bool)
        if "obstacle_distance" in self.variables:
            i = sl["obstacle_distance"].start
            obstacle_active = self._add_obstacle_term(fusion, means[:, 2, i], covs[:, 2, i, i], d_obs, bearing,
                                                      theta, x1, x2)
        v, w, target, u = self._to_commands(fusion, x1, x2, theta)
        next_phase = phase
        if self.phase_mode == "progress":
            next_phase = np.minimum(phase + rate * self.command_period, self.duration)
        return v, w, dict(phase=s, next_phase=next_phase, target=target, u=u, lag=lag, rate=rate,
                          obstacle_active=obstacle_active)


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
    from lfd.preprocess import VARIABLES
    cols = list(mixture.columns)
    idx = [cols.index(c) for var in inputs for c in VARIABLES[var] if c in cols]
    covs = np.array(mixture.covariances, dtype=float)
    covs[:, idx, idx] += floor ** 2
    return type(mixture)(mixture.weights, mixture.means, covs, mixture.columns, info=dict(mixture.info))


class StateDrivenPolicy(_Policy):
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
    mixture : lfd.models.gmm.Mixture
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

    def __init__(self, mixture, goal, *, command_period: float = 0.05, horizon: float = 1.0,
                 inputs: Sequence[str] = ("goal_delta", "obstacle_distance"), v_max: float = 0.7,
                 omega_max: float = np.pi, k_heading: float = 4.0, range_max: float | None = None,
                 tube_weight: float = 10.0, min_flow: float = 0.05, input_floor: float = 0.1,
                 obstacle_sigmas: float = 2.0, obstacle_weight: float = 0.0, obstacle_noise: float = 0.15):
        super().__init__(goal, command_period=command_period, horizon=horizon, v_max=v_max, omega_max=omega_max,
                         k_heading=k_heading)
        known = ("position", "goal_delta", "obstacle_distance")
        inputs = tuple(inputs)
        bad = [v for v in inputs if v not in known]
        if bad or not inputs:
            raise ValueError(f"state inputs must be among {known}, got {bad or inputs}")
        self.inputs = inputs
        if input_floor < 0:
            raise ValueError(f"input_floor must not be negative, got {input_floor!r}")
        self.input_floor = float(input_floor)
        self.gmr = _gmr(_widen_inputs(mixture, inputs, self.input_floor), inputs, ("velocity",))
        self.range_max = range_max
        if tube_weight < 0 or obstacle_weight < 0:
            raise ValueError(f"tube_weight and obstacle_weight must not be negative, got {tube_weight!r}, "
                             f"{obstacle_weight!r}")
        self.tube_weight = float(tube_weight)
        self.min_flow = float(min_flow)
        where = _widen_inputs(mixture, ("position", "goal_delta"), self.input_floor)
        self._tube = _position_marginal(where, self.goal) if tube_weight > 0 else None
        # The obstacle distance the demonstrations had at this place: GMR on where the robot is.
        self._where = tuple(v for v in inputs if v != "obstacle_distance") or ("goal_delta",)
        self.obstacle_sigmas = float(obstacle_sigmas)
        self.obstacle_weight = float(obstacle_weight)
        self.obstacle_noise = float(obstacle_noise)
        self._obstacle_gmr = (_gmr(where, self._where, ("obstacle_distance",))
                              if obstacle_weight > 0 and "obstacle_distance" in _columns_of(mixture) else None)
        self.reset()

    def state(self, odometry, obstacle_distance) -> np.ndarray:
        """The GMR inputs (n, d_in) for sensed states: odometry (n, 5) or (5,), obstacle distances (n,)."""
        odo, d_obs, _ = _as_rows(odometry, obstacle_distance, 0.0)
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
        odo, d_obs, bearing = _as_rows(odometry, obstacle_distance, obstacle_bearing)
        n = len(odo)
        x1, x2, theta = odo[:, 0], odo[:, 1], odo[:, 2]
        mean, cov = self.gmr.predict_rows(self.state(odo, d_obs))
        m1, m2 = mean[:, 0], mean[:, 1]
        h = self.horizon
        fusion = _Fusion()
        fusion.add_isotropic(1.0 / h, _inv2(cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]), (m1, m2), (-x1 / h, -x2 / h))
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
                w_n = self.tube_weight * (n1 * n1 * prec[:, 0, 0] + 2 * n1 * n2 * prec[:, 0, 1]
                                          + n2 * n2 * prec[:, 1, 1])
                fusion.add_row(n1, n2, w_n, n1 * target[:, 0] + n2 * target[:, 1], 0.0, where=flowing)
            # Every demonstration ends at the goal: within the last component it attracts, in full.
            g = tube.goal_component
            wg = self.tube_weight * resp[:, g]
            (p11, p12), (_, p22) = tube.prec[g].tolist()
            fusion.add_isotropic(1.0, (wg * p11, wg * p12, wg * p22), self.goal.tolist())
        obstacle_active = np.zeros(n, dtype=bool)
        if self._obstacle_gmr is not None:
            d_mean, d_cov = self._obstacle_gmr.predict_rows(self._place(x1, x2))
            obstacle_active = self._add_obstacle_term(fusion, d_mean[:, 0], d_cov[:, 0, 0], d_obs, bearing, theta,
                                                      x1, x2)
        v, w, target, u = self._to_commands(fusion, x1, x2, theta)
        now = np.full(n, float(t))
        return v, w, dict(phase=now, next_phase=now, target=target, u=u, obstacle_active=obstacle_active)

    def _place(self, x1, x2) -> np.ndarray:
        g1, g2 = self.goal.tolist()
        out = []
        for name in self._where:
            out.extend((x1, x2) if name == "position" else (g1 - x1, g2 - x2))
        return np.column_stack(out)


# ---------------------------------------------------------------------------------------------------------------
# The paper's check (§5.2, Figs. 11-12)

def reference_check(demo, mixture, goal, *, command_rate: float = 20.0, horizon: float = 1.0,
                    variables: Sequence[str] = ("position", "velocity", "goal_delta"), v_max: float = 0.7,
                    omega_max: float = np.pi, k_heading: float = 4.0) -> tuple[dict, dict]:
    """Controls computed for one demonstration, compared with the ones it recorded (paper §5.2).

    The demonstration (its moving part, :func:`lfd.preprocess.idle_window`) is the desired trajectory: at every
    command period the law fuses its position, velocity and goal delta a horizon ahead, weighted by the GMR
    precisions of the mixture at the matching time of the mixture's axis (the demo's time scaled by
    ``T_mixture / T_demo``, velocity covariances scaled to match), and maps the result to (v, ω) for a unicycle
    that starts at the demo's first moving pose and integrates the commands exactly. The command-rate sequence
    is aligned with the sensor-rate recording by DTW, one channel at a time.

    Parameters
    ----------
    demo : lfd.data.Demonstration or lfd.io.Demo
        A raw recorded demonstration with the channels t, x, y, theta, v, omega (the paper uses the second one).
    mixture : lfd.models.gmm.Mixture
        The model, over ``t`` and ``variables``.
    goal : array-like (2,)
        Goal [m].

    Returns
    -------
    metrics : dict
        ``dtw_v``, ``dtw_omega`` (DTW distance per aligned pair, m/s and rad/s), ``dtw_v_total``,
        ``dtw_omega_total``, ``corr_v``, ``corr_omega`` (Pearson correlation after alignment),
        ``path_rmse`` (integrated path vs the demo's, time-matched [m]), ``path_shape_rmse`` (arc-length
        matched [m]), ``final_error`` [m], ``n_computed``, ``n_recorded``.
    arrays : dict
        ``t_cmd`` (n,), ``v_cmd``, ``omega_cmd``, ``t_rec`` (m,), ``v_rec``, ``omega_rec``, ``path_v`` and
        ``path_omega`` (L, 2) DTW index pairs (computed, recorded), ``poses`` (n+1, 3) integrated, ``reference``
        (m, 2) the demo's positions.
    """
    from lfd import metrics
    from lfd.preprocess import idle_window

    goal = np.asarray(goal, dtype=float)
    t0, t1 = idle_window(demo)
    t = demo["t"]
    moving = (t >= t0) & (t <= t1)
    t_rec = t[moving] - t0
    ref_xy = np.column_stack([demo["x"], demo["y"]])[moving]
    v_rec, w_rec = demo["v"][moving], demo["omega"][moving]
    start = np.array([ref_xy[0, 0], ref_xy[0, 1], demo["theta"][moving][0]])
    T_demo = float(t_rec[-1])
    if T_demo <= 0:
        raise ValueError("the reference demonstration never moves")
    ref_vel = np.gradient(ref_xy, t_rec, axis=0)

    gmr_vars = tuple(v for v in ("position", "velocity", "goal_delta") if v in variables)
    gmr = _gmr(mixture, ("t",), gmr_vars)
    sl = _output_slices(gmr, gmr_vars)
    T_mix = mixture_duration(mixture)
    scale = T_mix / T_demo                        # mixture time per demo second
    dt = 1.0 / command_rate
    n = int(round(T_demo * command_rate))
    t_cmd = np.arange(n) * dt

    def ref_at(t, arr):
        t = np.clip(t, 0.0, T_demo)
        return np.array([np.interp(t, t_rec, arr[:, 0]), np.interp(t, t_rec, arr[:, 1])])

    # The weights depend on time only: all of them in one batched GMR query.
    tau = np.clip(np.column_stack([t_cmd + horizon, t_cmd + horizon / 2]) * scale, 0.0, T_mix)
    means_h, covs_h = gmr.predict(tau[:, 0])
    means_m, covs_m = gmr.predict(tau[:, 1])
    pose = start.copy()
    poses = [pose]
    v_cmd = np.empty(n)
    w_cmd = np.empty(n)
    for k, t in enumerate(t_cmd):
        x_t = pose[:2]
        kw = {}
        p_target = ref_at(t + horizon, ref_xy)
        if "position" in sl:
            kw["position"] = (p_target, covs_h[k, sl["position"], sl["position"]])
        if "velocity" in sl:
            # Velocities on the mixture's axis are (demo velocity) / scale; their covariance scales by scale².
            kw["velocity"] = (ref_at(t + horizon / 2, ref_vel), covs_m[k, sl["velocity"], sl["velocity"]] * scale ** 2)
        if "goal_delta" in sl:
            kw["goal_delta"] = (goal - p_target, covs_h[k, sl["goal_delta"], sl["goal_delta"]])
            kw["goal"] = goal
        x_star, _ = fuse(imitation_terms(x_t, horizon, **kw))
        u = (x_star - x_t) / horizon
        v_cmd[k], w_cmd[k] = unicycle_command(u, pose[2], v_max=v_max, omega_max=omega_max, k_heading=k_heading)
        pose = integrate_unicycle(pose, v_cmd[k:k + 1], w_cmd[k:k + 1], dt)[-1]
        poses.append(pose)
    poses = np.array(poses)

    d_v, path_v = metrics.dtw(v_cmd, v_rec)
    d_w, path_w = metrics.dtw(w_cmd, w_rec)
    t_pose = np.arange(n + 1) * dt
    ref_now = np.column_stack([np.interp(np.minimum(t_pose, T_demo), t_rec, ref_xy[:, i]) for i in range(2)])
    out = {
        "dtw_v": d_v / len(path_v), "dtw_omega": d_w / len(path_w), "dtw_v_total": d_v, "dtw_omega_total": d_w,
        "corr_v": float(metrics.aligned_correlation(v_cmd, v_rec, path_v)[0]),
        "corr_omega": float(metrics.aligned_correlation(w_cmd, w_rec, path_w)[0]),
        "path_rmse": metrics.rmse(poses[:, :2], ref_now),
        "path_shape_rmse": metrics.path_rmse(poses[:, :2], ref_xy),
        "final_error": float(np.hypot(*(poses[-1, :2] - ref_xy[-1]))),
        "n_computed": int(n), "n_recorded": int(len(t_rec)), "duration": T_demo,
    }
    arrays = {"t_cmd": t_cmd, "v_cmd": v_cmd, "omega_cmd": w_cmd, "t_rec": t_rec, "v_rec": v_rec,
              "omega_rec": w_rec, "path_v": path_v, "path_omega": path_w, "poses": poses, "reference": ref_xy}
    return out, arrays
