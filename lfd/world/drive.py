"""The robot's drive in numbers: body speeds to wheel speeds, the velocity drive's response to a held command, and
commands clipped to the robot's limits.

The velocity drive (:mod:`lfd.world.sim`'s default) has no pybullet body: the base's speeds follow the command
through a first-order response of time constant :data:`DRIVE_TIME_CONSTANT`, exact for a command held over a
command period, and the pose follows the exact unicycle arc of each physics step. Everything is elementwise over
robots (and sums over the steps of each robot), so a robot's numbers are the same whatever other robots share
its batch. Units SI, angles in radians counter-clockwise (ROS).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from lfd.metrics import clip
from lfd.world.maps import Map

__all__ = ["DRIVE_TIME_CONSTANT", "wheel_speeds", "decay_weights", "velocity_drive", "clip_commands"]

#: Time constant [s] of the velocity drive's first-order response to a command. The wheeled model's servos reach
#: 68 % of a step in v after 0.05 s and 93 % after 0.1 s (tau 0.037-0.044 s), 64 % / 89 % in omega (0.041-0.049
#: s); tests/world/test_sim.py checks that the two drives end within 2 cm of each other on the same commands.
DRIVE_TIME_CONSTANT = 0.04
# What np.sinc puts in place of 0 (float64 epsilon).
_EPS = float(np.finfo(float).eps)


def wheel_speeds(v, omega, wheel_radius: float, wheel_separation: float):
    """Wheel angular speeds (left, right) [rad/s] of a differential drive for body speeds v [m/s], omega [rad/s]
    (floats or arrays)."""
    half = 0.5 * wheel_separation
    return (v - omega * half) / wheel_radius, (v + omega * half) / wheel_radius


@functools.lru_cache(maxsize=16)
def decay_weights(alpha: float, n_steps: int) -> np.ndarray:
    """``alpha ** j`` (n_steps, 1) for j = 1 .. n_steps, read-only (the same every command period)."""
    decay = alpha ** np.arange(1, n_steps + 1)[:, None]
    decay.flags.writeable = False
    return decay


def velocity_drive(
    state: np.ndarray, v: np.ndarray, omega: np.ndarray, alpha: float, dt: float, n_steps: int
) -> np.ndarray:
    """``n_steps`` physics steps of the velocity drive under a held command; ``state`` (m, 5) = x, y, theta, v,
    omega is advanced in place and the positions (n_steps, m, 2) after each step are returned.

    Over step j the speeds relax towards the command, ``s_j = c + (s_0 - c) alpha^j`` with ``alpha = exp(-dt /
    tau)`` (the exact first-order response, the command held), and the pose follows the exact unicycle arc at
    ``s_j``: a chord of length ``v_j dt sinc(omega_j dt / 2)`` along the mean heading of the step. Elementwise
    and per-column sums only, so a robot's numbers do not depend on the others in the batch.
    """
    decay = decay_weights(alpha, n_steps)
    speed = v + (state[:, 3] - v) * decay
    rate = omega + (state[:, 4] - omega) * decay
    turn = rate * dt
    heading = state[:, 2] + turn.cumsum(axis=0)
    mid = heading - 0.5 * turn
    # np.sinc(turn / 2 pi) as numpy computes it (pi x, 0 replaced by eps, sin(y) / y), without its wrapper
    y = math.pi * (turn / (2.0 * math.pi))
    y = np.where(y, y, _EPS)
    chord = speed * dt * (np.sin(y) / y)
    xy = np.empty((n_steps, len(state), 2))
    xy[..., 0] = state[:, 0] + (chord * np.cos(mid)).cumsum(axis=0)
    xy[..., 1] = state[:, 1] + (chord * np.sin(mid)).cumsum(axis=0)
    state[:, :2] = xy[-1]
    # heading kept in (-pi, pi], as pybullet's Euler angles are
    state[:, 2] = math.pi - np.remainder(math.pi - heading[-1], 2.0 * math.pi)
    state[:, 3] = speed[-1]
    state[:, 4] = rate[-1]
    return xy


def clip_commands(m: Map, v, omega) -> tuple[np.ndarray, np.ndarray]:
    """Commands (arrays) clipped to the robot's limits; a ValueError for any that is not finite."""
    v, omega = np.asarray(v, dtype=float), np.asarray(omega, dtype=float)
    ok_v, ok_omega = np.isfinite(v), np.isfinite(omega)
    if not (ok_v.all() and ok_omega.all()):
        bad = int(np.argmax(~(ok_v & ok_omega).ravel()))
        raise ValueError(f"command must be finite, got v={v.ravel()[bad]!r}, omega={omega.ravel()[bad]!r}")
    r = m.robot
    return clip(v, -r.v_max, r.v_max), clip(omega, -r.omega_max, r.omega_max)
