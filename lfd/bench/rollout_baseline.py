"""The closed-loop engine of the velocity drive as it was before the analytic contacts: the peer of ``lfd bench
rollout``.

A frozen copy, cut down to what a batched rollout of the velocity drive runs: a many-robot pybullet world whose
robots are cylinder bodies placed at every physics step near an obstacle, contacts by
``performCollisionDetection`` and ``getContactPoints``, the depth scan by the slab method over every
(robot, ray, box), noise drawn robot by robot, and today's closed loop of :mod:`lfd.evaluation.rollout` over it
(:func:`~lfd.evaluation.rollout.run_in_world`: localisation, tracking and the policies are the same code in
both). Nothing else uses it: it is what the benchmark measures the speed-up against, and what it checks every
outcome and trace against.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from lfd.evaluation.conditions import condition_settings, noise_seeds
from lfd.evaluation.rollout import Rollout, run_in_world
from lfd.optional import lazy
from lfd.world.drive import DRIVE_TIME_CONSTANT
from lfd.world.maps import Box, Map

pb = lazy("pybullet")

__all__ = ["BaselineWorld", "evaluate"]

_RAY_START_CLEARANCE = 0.005
_PARKING_HEIGHT, _PARKING_MARGIN = 10.0, 0.02
_RAY, _GROUND, _OBSTACLES, _ROBOTS = 1, 2, 4, 8


class _Robot(NamedTuple):
    body: int
    com_height: float


class _Scene(NamedTuple):
    ground: int
    static: int
    moving: int
    moving_height: float


class _ScanBoxes(NamedTuple):
    cx: np.ndarray
    cy: np.ndarray
    hx: np.ndarray
    hy: np.ndarray
    cos: np.ndarray
    sin: np.ndarray


def _build_scene(c: int, m: Map, moving_obstacle: bool) -> _Scene:
    pb.resetSimulation(physicsClientId=c)
    pb.setGravity(0, 0, -9.81, physicsClientId=c)
    pb.setPhysicsEngineParameter(
        fixedTimeStep=m.time_step,
        numSubSteps=0,
        numSolverIterations=20,
        deterministicOverlappingPairs=1,
        physicsClientId=c,
    )
    w, h = m.arena_size
    pad = 1.0 + m.wall_thickness
    ground_shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[w / 2 + pad, h / 2 + pad, 0.05], physicsClientId=c)
    ground = pb.createMultiBody(0, ground_shape, basePosition=[w / 2, h / 2, -0.05], physicsClientId=c)
    pb.changeDynamics(ground, -1, lateralFriction=1.0, physicsClientId=c)
    pb.setCollisionFilterGroupMask(ground, -1, _GROUND, _ROBOTS, physicsClientId=c)
    boxes = list(m.walls) + list(m.boxes)
    shape = pb.createCollisionShapeArray(
        [pb.GEOM_BOX] * len(boxes),
        halfExtents=[[*b.half_extents, b.height / 2] for b in boxes],
        collisionFramePositions=[[*b.center, b.height / 2] for b in boxes],
        collisionFrameOrientations=[pb.getQuaternionFromEuler([0.0, 0.0, b.yaw]) for b in boxes],
        physicsClientId=c,
    )
    static = pb.createMultiBody(0, shape, physicsClientId=c)
    pb.setCollisionFilterGroupMask(static, -1, _OBSTACLES, _ROBOTS | _RAY, physicsClientId=c)
    moving, height = -1, 0.0
    if moving_obstacle:
        mo = m.moving_obstacle
        height = max(b.height for b in m.boxes) if m.boxes else m.wall_height
        mshape = pb.createCollisionShape(
            pb.GEOM_BOX, halfExtents=[mo.size[0] / 2, mo.size[1] / 2, height / 2], physicsClientId=c
        )
        centre = mo.center_at(0.0)
        moving = pb.createMultiBody(0, mshape, basePosition=[centre[0], centre[1], height / 2], physicsClientId=c)
        pb.setCollisionFilterGroupMask(moving, -1, _OBSTACLES, _ROBOTS | _RAY, physicsClientId=c)
    return _Scene(ground, static, moving, height)


def _load_robot(c: int, m: Map) -> _Robot:
    r = m.robot
    length = r.height - 0.02
    shape = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=r.radius, height=length, physicsClientId=c)
    body = pb.createMultiBody(r.mass, shape, basePosition=[0, 0, 1.0 + r.height], physicsClientId=c)
    pb.setCollisionFilterGroupMask(body, -1, _ROBOTS, _OBSTACLES, physicsClientId=c)
    return _Robot(body, 0.02 + length / 2)


def _body_frames(poses: np.ndarray, robots) -> tuple[list, list]:
    half = 0.5 * poses[..., 2]
    z = np.broadcast_to(np.array([r.com_height for r in robots]), half.shape)
    positions = np.stack([poses[..., 0], poses[..., 1], z], axis=-1).transpose(1, 0, 2).tolist()
    zero = np.zeros_like(half)
    quats = np.stack([zero, zero, np.sin(half), np.cos(half)], axis=-1).transpose(1, 0, 2).tolist()
    return positions, quats


def _drive(state: np.ndarray, v: np.ndarray, omega: np.ndarray, alpha: float, dt: float, n_steps: int) -> np.ndarray:
    decay = alpha ** np.arange(1, n_steps + 1)[:, None]
    speed = v + (state[:, 3] - v) * decay
    rate = omega + (state[:, 4] - omega) * decay
    turn = rate * dt
    heading = state[:, 2] + np.cumsum(turn, axis=0)
    mid = heading - 0.5 * turn
    chord = speed * dt * np.sinc(turn / (2.0 * math.pi))
    poses = np.empty((n_steps, len(state), 3))
    poses[..., 0] = state[:, 0] + np.cumsum(chord * np.cos(mid), axis=0)
    poses[..., 1] = state[:, 1] + np.cumsum(chord * np.sin(mid), axis=0)
    poses[..., 2] = math.pi - np.remainder(math.pi - heading, 2.0 * math.pi)
    state[:, :3] = poses[-1]
    state[:, 3] = speed[-1]
    state[:, 4] = rate[-1]
    return poses


def _move_box(c: int, m: Map, scene: _Scene, step: int) -> None:
    mo = m.moving_obstacle
    dt = m.time_step
    t_next = (step + 1) * dt
    if mo.t_start <= t_next <= mo.t_end + dt:
        centre = mo.center_at(t_next)
        pb.resetBasePositionAndOrientation(
            scene.moving, [centre[0], centre[1], scene.moving_height / 2], [0, 0, 0, 1], physicsClientId=c
        )


def _scan_boxes(m: Map, boxes) -> _ScanBoxes:
    tall = [b for b in boxes if b.height > m.sensor.height]
    arr = np.array([[*b.center, *b.half_extents, math.cos(b.yaw), math.sin(b.yaw)] for b in tall], dtype=float).reshape(
        -1, 6
    )
    return _ScanBoxes(*arr.T)


def _scan(m: Map, boxes: _ScanBoxes, poses: np.ndarray, cos_sin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = m.sensor
    ct = np.cos(poses[:, 2])[:, None]
    st = np.sin(poses[:, 2])[:, None]
    dx = cos_sin[:, 0] * ct - cos_sin[:, 1] * st
    dy = cos_sin[:, 0] * st + cos_sin[:, 1] * ct
    r0 = m.robot.radius + _RAY_START_CLEARANCE
    r1 = max(s.range_max, r0 + 1e-3)
    c, sn = boxes.cos, boxes.sin
    rx, ry = poses[:, 0, None] - boxes.cx, poses[:, 1, None] - boxes.cy
    ox, oy = (c * rx + sn * ry)[:, None, :], (-sn * rx + c * ry)[:, None, :]
    dx, dy = dx[..., None], dy[..., None]
    ux, uy = c * dx + sn * dy, -sn * dx + c * dy
    with np.errstate(divide="ignore", invalid="ignore"):
        ax, bx = (-boxes.hx - ox) / ux, (boxes.hx - ox) / ux
        ay, by = (-boxes.hy - oy) / uy, (boxes.hy - oy) / uy
        near = np.fmax(np.fmin(ax, bx), np.fmin(ay, by))
        far = np.fmin(np.fmax(ax, bx), np.fmax(ay, by))
    crosses = (near <= far) & (far >= r0) & (near <= r1)
    best = np.where(crosses, np.maximum(near, r0), np.inf).min(axis=2, initial=np.inf)
    hit = np.isfinite(best)
    return np.where(hit, best, s.range_max), hit


def _sense(m: Map, ranges: np.ndarray, hit: np.ndarray, noise: float, rng: np.random.Generator) -> np.ndarray:
    if noise > 0:
        ranges = np.where(hit, ranges + rng.normal(0.0, noise, len(ranges)), ranges)
    return np.clip(ranges, m.sensor.range_min, m.sensor.range_max)


def _nearest(m: Map, ranges: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    i = np.argmin(ranges, axis=1)
    d = ranges[np.arange(len(ranges)), i]
    none = d >= m.sensor.range_max
    return np.where(none, m.sensor.range_max, d), np.where(none, 0.0, angles[i])


class BaselineWorld:
    """Velocity-driven robots in one pybullet world, as :class:`lfd.world.sim.MultiRobotWorld` was (starts taken
    as valid, the map's default sensor)."""

    def __init__(self, map: Map, starts, seeds, *, odometry_noise, depth_noise, moving_obstacle: bool):
        m = self.map = map
        self.moving_obstacle = bool(moving_obstacle)
        self._alpha = math.exp(-m.time_step / DRIVE_TIME_CONSTANT)
        self._static_scan_boxes = _scan_boxes(m, m.walls + m.boxes)
        s = m.sensor
        self.angles = (
            -math.pi + 2.0 * math.pi * np.arange(s.n_rays) / s.n_rays
            if s.full_circle
            else (np.zeros(1) if s.n_rays == 1 else np.linspace(-0.5 * s.fov, 0.5 * s.fov, s.n_rays))
        )
        self._cos_sin = np.column_stack([np.cos(self.angles), np.sin(self.angles)])
        self.steps_per_command = int(round(1.0 / (m.command_rate * m.time_step)))
        self._client = pb.connect(pb.DIRECT)
        starts = np.asarray(starts, dtype=float)
        n = len(starts)
        self.odometry_noise = np.broadcast_to(np.asarray(odometry_noise, dtype=float), (n,)).copy()
        self.depth_noise = np.broadcast_to(np.asarray(depth_noise, dtype=float), (n,)).copy()
        self.starts = starts
        self.rngs = [np.random.default_rng(int(s)) for s in seeds]
        c = self._client
        self._scene = _build_scene(c, m, self.moving_obstacle)
        self._parked: set[int] = set()
        self._robots = [_load_robot(c, m) for _ in starts]
        positions, quats = _body_frames(starts[None], self._robots)
        for robot, position, quat in zip(self._robots, positions, quats):
            pb.resetBasePositionAndOrientation(robot.body, position[0], quat[0], physicsClientId=c)
        self._kinematics = np.column_stack([starts, np.zeros((n, 2))])
        self._active = np.arange(n)
        self._body_index = {r.body: i for i, r in enumerate(self._robots)}
        self._contact_steps = np.zeros(n, dtype=int)
        self._steps = 0
        self._state_step = -1
        self._state = np.empty((0, 5))
        self._clearance: np.ndarray | None = None

    @property
    def time(self) -> float:
        return self._steps * self.map.time_step

    @property
    def command_period(self) -> float:
        return self.steps_per_command * self.map.time_step

    @property
    def active(self) -> np.ndarray:
        return self._active.copy()

    @property
    def contact_steps(self) -> np.ndarray:
        return self._contact_steps.copy()

    @property
    def had_contact(self) -> np.ndarray:
        return self._contact_steps[self._active] > 0

    def moving_box(self) -> Box | None:
        return self.map.moving_obstacle.box_at(self.time) if self.moving_obstacle else None

    def _scan_boxes_now(self) -> _ScanBoxes:
        if not self.moving_obstacle:
            return self._static_scan_boxes
        box = self.moving_box()
        moving = _scan_boxes(self.map, (dataclasses.replace(box, height=self._scene.moving_height),))
        return _ScanBoxes(*(np.concatenate([a, b]) for a, b in zip(self._static_scan_boxes, moving)))

    def _body_clearance(self, xy: np.ndarray) -> np.ndarray:
        m, box = self.map, self.moving_box()
        return m.clearance(xy, boxes=m.boxes + ((box,) if box is not None else ())) - m.robot.radius

    def retire(self, which) -> None:
        which = np.asarray(which)
        idx = self._active[which] if which.dtype == bool else which
        for i in np.atleast_1d(idx):
            pb.removeBody(self._robots[int(i)].body, physicsClientId=self._client)
        self._active = np.setdiff1d(self._active, idx)
        self._state_step = -1

    def step(self, v, omega) -> None:
        c, m, scene, act = self._client, self.map, self._scene, self._active
        r = m.robot
        v = np.clip(np.asarray(np.broadcast_to(v, act.shape), dtype=float), -r.v_max, r.v_max)
        omega = np.clip(np.asarray(np.broadcast_to(omega, act.shape), dtype=float), -r.omega_max, r.omega_max)
        touched = np.zeros(len(self._robots), dtype=bool)
        index = self._body_index
        robots = [self._robots[i] for i in act.tolist()]
        state = self._kinematics[act]
        n_steps = self.steps_per_command
        box_speed = math.hypot(*m.moving_obstacle.velocity) if self.moving_obstacle else 0.0
        near = self.clearance() <= n_steps * m.time_step * (r.v_max + box_speed) + _PARKING_MARGIN
        poses = _drive(state, v, omega, self._alpha, m.time_step, n_steps)
        parked = self._parked
        for robot, far in zip(robots, (~near).tolist()):
            if far and robot.body not in parked:
                pb.resetBasePositionAndOrientation(
                    robot.body, [0.0, 0.0, _PARKING_HEIGHT], [0, 0, 0, 1], physicsClientId=c
                )
                parked.add(robot.body)
            elif not far:
                parked.discard(robot.body)
        robots = [rb for rb, nr in zip(robots, near.tolist()) if nr]
        positions, quats = _body_frames(poses[:, near], robots)
        bodies = [rb.body for rb in robots]
        for j in range(n_steps):
            for body, position, quat in zip(bodies, positions, quats):
                pb.resetBasePositionAndOrientation(body, position[j], quat[j], physicsClientId=c)
            if scene.moving >= 0:
                _move_box(c, m, scene, self._steps)
            self._steps += 1
            pb.performCollisionDetection(physicsClientId=c)
            points = pb.getContactPoints(bodyA=scene.static, physicsClientId=c)
            if scene.moving >= 0:
                points = points + pb.getContactPoints(bodyA=scene.moving, physicsClientId=c)
            touched[:] = False
            for p in points:
                if p[8] <= 0.0:
                    touched[index[p[2]]] = True
            self._contact_steps += touched
        self._kinematics[act] = state
        self._state_step = -1

    def _true_state(self) -> np.ndarray:
        if self._state_step != self._steps:
            self._state = self._kinematics[self._active]
            self._state_step = self._steps
            self._clearance = None
        return self._state

    def clearance(self) -> np.ndarray:
        state = self._true_state()
        if self._clearance is None:
            self._clearance = self._body_clearance(state[:, :2])
        return self._clearance.copy()

    def poses(self) -> np.ndarray:
        return self._true_state()[:, :3].copy()

    def odometry(self) -> np.ndarray:
        odo = self._true_state().copy()
        sigma = self.odometry_noise[self._active]
        for row in np.flatnonzero(sigma > 0).tolist():
            nv, nw = self.rngs[self._active[row]].normal(0.0, sigma[row], 2)
            odo[row, 3] += nv
            odo[row, 4] += nw
        return odo

    def depth_scan(self) -> np.ndarray:
        ranges, hit = _scan(self.map, self._scan_boxes_now(), self._true_state()[:, :3], self._cos_sin)
        sigma = self.depth_noise[self._active]
        out = np.clip(ranges, self.map.sensor.range_min, self.map.sensor.range_max)
        for row in np.flatnonzero(sigma > 0).tolist():
            out[row] = _sense(self.map, ranges[row], hit[row], sigma[row], self.rngs[self._active[row]])
        return out

    def obstacle_distance(self) -> tuple[np.ndarray, np.ndarray]:
        return _nearest(self.map, self.depth_scan(), self.angles)

    def close(self) -> None:
        if self._client >= 0:
            pb.disconnect(physicsClientId=self._client)
            self._client = -1

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def evaluate(
    map: Map,
    policy,
    starts,
    *,
    seed: int = 0,
    condition: str = "static",
    time_limit: float | None = None,
    localisation: str = "particles",
    obstacles: str = "sensed",
) -> list[Rollout]:
    """Every start's rollout (no reference paths) under ``condition``, all starts in one world, as
    ``lfd.evaluation.rollout.evaluate(..., reference=False)`` gives them."""
    settings = condition_settings(condition)
    starts = np.asarray(starts, dtype=float).reshape(-1, 3)
    n = len(starts)
    seeds = noise_seeds(seed, np.arange(n))
    world = BaselineWorld(
        map,
        starts,
        seeds,
        odometry_noise=np.full(n, settings["odometry_noise"]),
        depth_noise=np.full(n, settings["depth_noise"]),
        moving_obstacle=settings["moving_obstacle"],
    )
    with world:
        return run_in_world(
            world,
            policy,
            time_limit=time_limit,
            seeds=seeds,
            localisation=localisation,
            obstacles=obstacles,
        )
