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

Unicycle
--------
The Turtlebot cannot move sideways: ``u`` becomes a linear speed along the heading, ``v = |u| cos(e)`` (zero
when the robot faces away by more than 90°, so it turns in place first), and an angular rate turning toward the
direction of ``u``, ``ω = k_θ e``, with ``e`` the heading error; both clipped to the robot's limits.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

__all__ = ["Term", "precision", "fuse", "imitation_cost", "imitation_terms", "wrap_angle", "unicycle_command",
           "integrate_unicycle"]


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


def wrap_angle(a):
    """Angles wrapped to [−π, π)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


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
