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

from collections.abc import Sequence

import numpy as np

from lfd.models.gmr import GMR
from lfd.policies.unicycle import Fusion, unicycle_command


def as_rows(odometry, obstacle_distance, obstacle_bearing):
    """Odometry (n, 5) and the obstacle distance and bearing broadcast to (n,)."""
    odo = np.asarray(odometry, dtype=float).reshape(-1, 5)
    n = len(odo)
    return (
        odo,
        np.broadcast_to(np.asarray(obstacle_distance, dtype=float), (n,)),
        np.broadcast_to(np.asarray(obstacle_bearing, dtype=float), (n,)),
    )


def _first_row(info: dict) -> dict:
    """The scalar ``last_`` of one robot from the batch ``info`` of :meth:`Policy.commands`."""
    out = {}
    for key, value in info.items():
        if key == "next_phase":
            continue
        row = np.asarray(value)[0]
        out[key] = tuple(row.tolist()) if row.ndim else (bool(row) if row.dtype == bool else float(row))
    return out


# ---------------------------------------------------------------------------------------------------------------
# Policies


def gmr_of(mixture, inputs, outputs):
    return GMR(mixture, inputs=inputs, outputs=outputs)


def output_slices(gmr, variables: Sequence[str]) -> dict[str, slice]:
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


class Policy:
    """Shared parts: robot limits, the unicycle mapping, and what the last command was made of."""

    def __init__(
        self, goal, *, command_period: float, horizon: float, v_max: float, omega_max: float, k_heading: float
    ):
        self.goal = np.asarray(goal, dtype=float)
        if self.goal.shape != (2,):
            raise ValueError(f"goal must be (x, y), got {self.goal.tolist()}")
        for name, value in (
            ("command_period", command_period),
            ("horizon", horizon),
            ("v_max", v_max),
            ("omega_max", omega_max),
            ("k_heading", k_heading),
        ):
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
        """The policy with the goal, command period and robot limits of ``map`` (an :class:`lfd.world.maps.Map`)."""
        kwargs.setdefault("command_period", 1.0 / map.command_rate)
        kwargs.setdefault("v_max", map.robot.v_max)
        kwargs.setdefault("omega_max", map.robot.omega_max)
        return cls(mixture, map.goal, **kwargs)

    def reset(self, start=None) -> None:
        """Start a new episode (phase 0)."""
        self.phase_ = 0.0
        self.last_ = {}

    def command(
        self, t: float, odometry: np.ndarray, obstacle_distance: float = np.inf, obstacle_bearing: float = 0.0
    ) -> tuple[float, float]:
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

    def _to_commands(self, fusion: Fusion, x1, x2, theta):
        """Fused target, planar velocity and (v, ω) of the unicycle mapping."""
        xs1, xs2 = fusion.solve()
        h = self.horizon
        u = np.column_stack([(xs1 - x1) / h, (xs2 - x2) / h])
        v, w = unicycle_command(u, theta, v_max=self.v_max, omega_max=self.omega_max, k_heading=self.k_heading)
        return v, w, np.column_stack([xs1, xs2]), u

    def _add_obstacle_term(self, fusion: Fusion, d_mean, d_var, obstacle_distance, obstacle_bearing, theta, x1, x2):
        """The one-sided obstacle term: active only below ``d̂ − obstacle_sigmas · σ`` (and for a finite sensed
        distance); returns where it acted (bool (n,))."""
        var = d_var + self.obstacle_noise**2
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
