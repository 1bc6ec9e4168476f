"""The paper's §4.4 control law: GMR targets fused by precision into a planar velocity, then unicycle commands.

:class:`lfd.policies.time_driven.TimeDrivenPolicy` and :class:`lfd.policies.state_driven.StateDrivenPolicy` assemble
terms of this metric every command period (:class:`Fusion`, for n robots at once) and solve it in closed form;
:func:`fuse` and :func:`imitation_terms` are the same law for one robot, which
:func:`lfd.evaluation.control_check.reference_check` (the paper's §5.2 check) uses.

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

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from lfd.metrics import clip, wrap_angle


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


def imitation_terms(
    x_t: np.ndarray, horizon: float, *, position=None, velocity=None, goal_delta=None, goal=None, obstacle=None
) -> list[Term]:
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
        terms.append(Term(np.asarray(goal_delta[0], float), precision(goal_delta[1]), -eye, np.asarray(goal, float)))
    if obstacle is not None:
        d_t, n, target, var = obstacle
        n = np.asarray(n, dtype=float).reshape(1, 2)
        terms.append(Term(np.array([target], float), np.array([[1.0 / var]]), n, np.array([d_t - (n @ x_t)[0]])))
    return terms


def unicycle_command(
    u: np.ndarray, theta, *, v_max: float, omega_max: float, k_heading: float = 4.0, min_speed: float = 1e-3
) -> tuple[np.ndarray, np.ndarray]:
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
    if single:
        u = u.reshape(1, -1)
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (len(u),):
        theta = np.broadcast_to(theta, (len(u),))
    u1, u2 = u[:, 0], u[:, 1]
    speed = np.hypot(u1, u2)
    err = wrap_angle(np.arctan2(u2, u1) - theta)
    moving = speed >= min_speed
    v = np.where(moving, clip(speed * np.cos(err), 0.0, v_max), 0.0)
    omega = np.where(moving, clip(k_heading * err, -omega_max, omega_max), 0.0)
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
    xy = pose[:2] + np.column_stack([np.concatenate(([0.0], np.cumsum(dx))), np.concatenate(([0.0], np.cumsum(dy)))])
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
    out = np.empty((len(poses), 3))
    np.add(poses[:, 0], dx, out=out[:, 0])
    np.add(poses[:, 1], dy, out=out[:, 1])
    out[:, 2] = wrap_angle(th1)
    return out


# ---------------------------------------------------------------------------------------------------------------
# The same law for a batch of robots, for the control loop


def inv2(p, q, r, jitter: float = 1e-9):
    """(w11, w12, w22) of the inverses of [[p, q], [q, r]] (floats or arrays (n,)), regularised as
    :func:`precision` does."""
    j = jitter * (fmax(0.5 * (p + r), 1e-12) if type(p) is float else np.maximum(0.5 * (p + r), 1e-12))
    p = p + j
    r = r + j
    det = p * r - q * q
    return r / det, -q / det, p / det


class Fusion:
    """Accumulates A = Σ JᵀWJ and b = Σ JᵀW(ξ̂ − c) of :func:`fuse` for n robots at once, as arrays (n,) of
    the entries of the symmetric 2 × 2 A and of b.

    Elementwise arithmetic only, so each robot's numbers do not depend on which other robots share the batch
    (``tests/policies/test_control_law.py`` checks it, and checks the law against :func:`fuse`).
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


# ---------------------------------------------------------------------------------------------------------------
# The same arithmetic on Python floats, for one robot
#
# A policy's one-robot ``command`` runs its law on floats: a numpy call on arrays of one element costs about a
# microsecond whatever it computes, and a step is a few hundred of them. These functions give, for every finite
# input, the very number numpy gives for that element of an array (ties and signed zeros included), so the float
# path and the batched path agree bit for bit. Transcendental functions go through numpy's own ufuncs (a scalar
# call runs the same loop as an array's element), + - * / and sqrt are IEEE operations either way.


def fmax(a: float, b: float) -> float:
    """``np.maximum(a, b)`` of two finite floats (b on a tie, as numpy returns)."""
    return a if a > b else b


def fmin(a: float, b: float) -> float:
    """``np.minimum(a, b)`` of two finite floats (b on a tie)."""
    return a if a < b else b


def fclip(x: float, lo: float, hi: float) -> float:
    """``np.clip(x, lo, hi)`` of a finite float (x itself on a tie with a bound)."""
    return lo if x < lo else (hi if x > hi else x)


def fhypot(a: float, b: float) -> float:
    """``np.hypot(a, b)`` (``math.hypot`` rounds differently)."""
    return float(np.hypot(a, b))


def fcos(a: float) -> float:
    return float(np.cos(a))


def fsin(a: float) -> float:
    return float(np.sin(a))


def fatan2(y: float, x: float) -> float:
    return float(np.arctan2(y, x))


def fwrap(a: float) -> float:
    """:func:`lfd.metrics.wrap_angle` of a float (Python's ``%`` on floats is numpy's ``remainder``)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def unicycle_one(
    u1: float, u2: float, theta: float, *, v_max: float, omega_max: float, k_heading: float = 4.0, min_speed=1e-3
) -> tuple[float, float]:
    """:func:`unicycle_command` of one planar velocity (u1, u2) [m/s] and heading [rad], on floats."""
    speed = fhypot(u1, u2)
    err = fwrap(fatan2(u2, u1) - theta)
    if not speed >= min_speed:
        return 0.0, 0.0
    return fclip(speed * fcos(err), 0.0, v_max), fclip(k_heading * err, -omega_max, omega_max)
