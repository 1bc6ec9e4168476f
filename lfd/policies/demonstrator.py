"""The costmap demonstrator as a policy: the reference a learned policy's success map is read against.

Each robot's path is planned from its start when the episode begins (:func:`lfd.world.demonstrator.plan_path` on
one costmap for all, once per start position), and followed on the sensed pose by the law of
:class:`lfd.world.demonstrator.PathFollower`, as when the demonstrations were recorded (no idle time, no retries:
a start with no plan, within the costmap's inflation of an obstacle, stands still). The law runs for all robots
at once in numpy, with the follower's arithmetic (``tests/policies/test_demonstrator_policy.py`` checks the
commands against a follower per robot). It senses no obstacle: a moving box is not avoided.
"""

from __future__ import annotations

import numpy as np

from lfd.metrics import wrap_angle
from lfd.policies.base import Observation, Policy
from lfd.world.demonstrator import Costmap, DemonstrationError, PathFollower, plan_path
from lfd.world.maps import Map

__all__ = ["DemonstratorPolicy"]

# PathFollower's window of path points searched for progress each period.
_WINDOW = 40


class DemonstratorPolicy(Policy):
    """The demonstrator of ``map`` (planner and path follower at ``cruise_speed`` [m/s]) for n robots.

    ``reset`` takes the start poses (n, 3) (a count is refused: the plans start there). ``planned`` (bool (n,))
    says which robots got a path.
    """

    def __init__(self, map: Map, *, costmap: Costmap | None = None, cruise_speed: float = 0.5):
        self.map = map
        self.costmap = costmap if costmap is not None else Costmap(map)
        self.law = PathFollower(
            np.zeros((2, 2)),
            cruise_speed=float(cruise_speed),
            v_max=map.robot.v_max,
            omega_max=map.robot.omega_max,
            dt=1.0 / map.command_rate,
        )
        self._plans: dict[tuple[float, float], np.ndarray | None] = {}
        self.reset(np.empty((0, 3)))

    def plan(self, xy) -> np.ndarray | None:
        """The planned path (n, 2) [m] from ``xy`` to the goal, None where there is none (kept per start)."""
        key = (float(xy[0]), float(xy[1]))
        if key not in self._plans:
            try:
                self._plans[key] = plan_path(self.map, np.array(key), costmap=self.costmap)
            except DemonstrationError:
                self._plans[key] = None
        return self._plans[key]

    def reset(self, robots=1) -> None:
        starts = np.asarray(robots, dtype=float)
        if starts.ndim != 2 or starts.shape[1:] != (3,):
            raise ValueError(f"the demonstrator plans from start poses (n, 3), got {robots!r}")
        super().reset(starts)
        n = len(starts)
        paths = [self.plan(s[:2]) for s in starts]
        self.planned = np.array([p is not None for p in paths], dtype=bool)
        length = max([len(p) for p in paths if p is not None], default=2)
        # every robot's path and arc length, padded past its end (arc length inf there)
        self._path = np.zeros((n, length, 2))
        self._s = np.full((n, length), np.inf)
        self._len = np.full(n, 2)
        for i, p in enumerate(paths):
            if p is None:
                continue
            self._path[i, : len(p)] = p
            self._s[i, : len(p)] = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
            self._len[i] = len(p)
        self._index = np.zeros(n, dtype=int)
        self._v = np.zeros(n)
        self._omega = np.zeros(n)
        self._arrived = ~self.planned

    def commands(self, observation: Observation) -> tuple[np.ndarray, np.ndarray]:
        """PathFollower.command for every robot of ``observation`` (v, ω (n,)); robots without a plan stand."""
        robots = self.robot_rows(observation)
        law = self.law
        x, y, theta = (observation.odometry[:, k] for k in range(3))
        rows = np.arange(len(robots))
        path, s, length = self._path[robots], self._s[robots], self._len[robots]
        goal = path[rows, length - 1]
        d_goal = np.hypot(goal[:, 0] - x, goal[:, 1] - y)
        # progress: the nearest path point among the next _WINDOW from the last one
        lo = self._index[robots]
        window = lo[:, None] + np.arange(_WINDOW)
        inside = window < length[:, None]
        window = np.minimum(window, length[:, None] - 1)
        d = np.where(
            inside,
            np.hypot(path[rows[:, None], window, 0] - x[:, None], path[rows[:, None], window, 1] - y[:, None]),
            np.inf,
        )
        index = lo + np.argmin(d, axis=1)
        self._index[robots] = index
        s_target = s[rows, index] + law.lookahead
        k = np.count_nonzero(s < s_target[:, None], axis=1)  # searchsorted, left
        end = k >= length
        target = np.where(end[:, None], goal, path[rows, np.minimum(k, length - 1)])
        dx, dy = target[:, 0] - x, target[:, 1] - y
        dist = np.maximum(np.hypot(dx, dy), 1e-6)
        alpha = wrap_angle(np.arctan2(dy, dx) - theta)
        cos_a = np.cos(alpha)
        arrived = (
            self._arrived[robots]
            | (d_goal < law.arrive_radius)
            | ((d_goal < 2 * law.arrive_radius) & end & (cos_a < 0))
        )
        self._arrived[robots] = arrived
        v_cap = np.minimum(law.cruise_speed, np.sqrt(2 * law.decel * np.maximum(d_goal - law.arrive_radius / 2, 0.0)))
        v_des = np.where(arrived, 0.0, v_cap * np.maximum(cos_a, 0.0))
        w_des = 2.0 * np.maximum(v_cap, 0.15) * np.sin(alpha) / np.maximum(dist, 0.5 * law.lookahead)
        w_des = np.where(arrived, 0.0, np.where(cos_a < 0, np.copysign(law.omega_max, alpha), w_des))
        v_des = np.clip(v_des, -law.v_max, law.v_max)
        w_des = np.clip(w_des, -law.omega_max, law.omega_max)
        dv, dw = law.accel * law.dt, law.angular_accel * law.dt
        v_old, w_old = self._v[robots], self._omega[robots]
        v = np.minimum(np.maximum(v_des, v_old - max(dv, 2 * law.decel * law.dt)), v_old + dv)
        omega = np.minimum(np.maximum(w_des, w_old - dw), w_old + dw)
        rest = arrived & (np.abs(v) < 1e-9) & (np.abs(omega) < 1e-9)
        v, omega = np.where(rest, 0.0, v), np.where(rest, 0.0, omega)
        self._v[robots], self._omega[robots] = v, omega
        self.last_ = {}
        return v, omega
