"""The pybullet world: arena, box obstacles, a Turtlebot-2-like robot, odometry and a Kinect-like depth scan.

The only module of the package that imports pybullet. The simulation runs in DIRECT mode (no GUI, no real-time
clock) at the map's fixed ``time_step``; a command ``(v, omega)`` is held for one command period
(``1 / map.command_rate`` s). Two drives (the map's ``simulation.drive``):

``"velocity"`` (default)
    The base follows the command through a first-order response (time constant
    :data:`lfd.world.drive.DRIVE_TIME_CONSTANT`, the wheeled model's measured step response) and moves on exact
    unicycle arcs, one per physics step (:mod:`lfd.world.drive`). The body (a cylinder of ``map.robot``'s radius
    and height) touches a wall, box or the moving box when its footprint meets the box's as Bullet sees it, corners
    rounded by Bullet's collision margin (:mod:`lfd.world.geometry`, checked against pybullet's contact points); no
    pybullet body is made for it.
    There is no contact response: in ``lfd`` a contact ends every episode (demonstrations, rollouts), so nothing
    past it is simulated. Per robot and physics step this costs well under a microsecond in a batch against
    ~30 us for the wheeled multibody, which is what makes batched closed-loop evaluation fast.
``"wheels"``
    Full rigid-body physics of the URDF (``lfd/urdf/turtlebot.urdf``): two velocity-servoed wheel joints found by
    name, frictionless casters, gravity and friction, contact response. For studies of the drive itself.

The depth scan is cast analytically against the map's boxes (walls, obstacles, the moving box where it is),
each robot's rays against the boxes in its view only (:mod:`lfd.world.scan`, :func:`lfd.world.geometry.cast_rays`).

Frames follow ROS: the world's x, y span the arena from its lower-left corner, z is up, theta is the heading
counter-clockwise from +x; the robot's x points forward. Units SI.

:class:`World` simulates one robot; ``reset`` rebuilds the whole simulation, so an episode depends only on its
start pose, its commands and its seed, never on the episodes run before it in the same world.
:class:`MultiRobotWorld` puts many robots in one simulation, all started at the same instant, for batched
closed-loop evaluation. Robots there ignore each other: collision filter groups keep every pair of wheeled robots
out of the broadphase (robots still touch the walls, the boxes and the moving box; wheeled robots the ground too),
and scans see obstacles only. The velocity drive's arithmetic is elementwise over robots, and Bullet solves bodies
that share no contact as separate islands, so every robot of a :class:`MultiRobotWorld` moves bit for bit as it
would alone in a :class:`World` with either drive (``tests/world/test_sim.py`` checks it): the two share every piece
of code that touches a number.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from lfd.metrics import clip
from lfd.optional import lazy
from lfd.world.drive import DRIVE_TIME_CONSTANT, clip_commands, velocity_drive, wheel_speeds
from lfd.world.geometry import BoxArrays, box_arrays, clearance, touching
from lfd.world.maps import DRIVES, Box, Map
from lfd.world.scan import ScanBoxes, cast_rays, nearest_obstacle, ray_angles, scan_boxes, sense

pb = lazy("pybullet")

__all__ = ["World", "MultiRobotWorld", "URDF_PATH", "WHEEL_JOINTS", "DRIVES"]

#: The robot model shipped with the package.
URDF_PATH = Path(__file__).resolve().parent / "urdf" / "turtlebot.urdf"
#: Names of the (left, right) wheel joints looked up in the URDF.
WHEEL_JOINTS = ("wheel_left_joint", "wheel_right_joint")

# Wheel motors are stiff velocity servos; this torque limit [N m] is far above what a 6 kg base needs for the
# demonstrator's accelerations (~0.1 N m per wheel), so the wheels track their targets.
_MOTOR_FORCE = 2.0
_GEOMETRY_TOL = 1e-6
# Standard normals drawn ahead per noisy robot of a MultiRobotWorld (at least four scans' worth).
_NORMALS = 1024
# Margin [m] on what a velocity-driven robot and the moving box can travel in a command period: robots farther
# than that from everything skip the contact test.
_NEAR_MARGIN = 0.02
# Height [m] of the robot body's underside (the URDF's base link); boxes lower than this pass under it.
_BODY_BOTTOM = 0.02
# Collision filter groups (bits). A pair of bodies collides when each one's group is in the other's mask. Rays
# are cast with mask _OBSTACLES from pybullet's ray group _RAY (Bullet's default filter), so they see walls, boxes
# and the moving box only. Robots leave their own bit out of their mask, so robots sharing a world pass through
# each other; the static bodies leave each other out (no pairs to test).
_RAY, _GROUND, _OBSTACLES, _ROBOTS = 1, 2, 4, 8


# ---------------------------------------------------------------------------------------------------- shared
# World and MultiRobotWorld build, drive and sense robots through these functions only, so that a robot's numbers
# cannot depend on which of the two it runs in.


class _Robot(NamedTuple):
    body: int
    wheels: tuple[int, ...]  # () for the velocity drive
    com_height: float  # height of the base's reference point above the ground


class _Scene(NamedTuple):
    ground: int
    static: int
    moving: int  # -1 without a moving obstacle
    moving_height: float


def _command_steps(map: Map) -> int:
    steps = 1.0 / (map.command_rate * map.time_step)
    if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
        raise ValueError(
            f"command period 1/{map.command_rate} s is not a whole number of time steps of {map.time_step} s"
        )
    return int(round(steps))


def _connect() -> int:
    client = pb.connect(pb.DIRECT)
    if client < 0:
        raise RuntimeError("pybullet could not start a DIRECT physics server")
    return client


def _build_scene(c: int, m: Map, moving_obstacle: bool) -> _Scene:
    """Reset the simulation and add the ground, the walls and boxes, and the moving box."""
    pb.resetSimulation(physicsClientId=c)
    pb.setGravity(0, 0, -9.81, physicsClientId=c)
    # 20 solver iterations keep odometry within ~1e-3 of the commands at half the cost of the default 50.
    pb.setPhysicsEngineParameter(
        fixedTimeStep=m.time_step,
        numSubSteps=0,
        numSolverIterations=20,
        deterministicOverlappingPairs=1,
        physicsClientId=c,
    )
    # The ground is a thin slab under the arena: a GEOM_PLANE body costs ~10 ms to create (its infinite
    # bounding box), which would dominate World.reset().
    w, h = m.arena_size
    pad = 1.0 + m.wall_thickness
    ground_shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[w / 2 + pad, h / 2 + pad, 0.05], physicsClientId=c)
    ground = pb.createMultiBody(0, ground_shape, basePosition=[w / 2, h / 2, -0.05], physicsClientId=c)
    pb.changeDynamics(ground, -1, lateralFriction=1.0, physicsClientId=c)
    pb.setCollisionFilterGroupMask(ground, -1, _GROUND, _ROBOTS, physicsClientId=c)

    # All walls and boxes in one static compound body: one contact query covers them all.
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


def _load_robot(c: int, urdf: Path, m: Map, drive: str) -> _Robot:
    """Load the robot: the URDF (above the arena) with its wheel motors off; the velocity drive has no pybullet
    body (body -1)."""
    if drive == "velocity":
        # the URDF's body spans _BODY_BOTTOM above the ground to the robot's height; the reference is its centre
        return _Robot(-1, (), 0.5 * (_BODY_BOTTOM + m.robot.height))
    # Implicit cylinders: pybullet otherwise turns URDF cylinders into convex meshes.
    body = pb.loadURDF(
        str(urdf),
        basePosition=[0, 0, 1.0],
        flags=pb.URDF_USE_IMPLICIT_CYLINDER | pb.URDF_USE_INERTIA_FROM_FILE,
        physicsClientId=c,
    )
    # pybullet places a base by its centre of mass; the URDF's base frame is at axle height.
    com_height = pb.getDynamicsInfo(body, -1, physicsClientId=c)[3][2]
    names = {
        pb.getJointInfo(body, j, physicsClientId=c)[1].decode(): j
        for j in range(pb.getNumJoints(body, physicsClientId=c))
    }
    missing = [n for n in WHEEL_JOINTS if n not in names]
    if missing:
        raise ValueError(f"robot model {urdf}: no joint named {missing[0]!r} (joints: {', '.join(sorted(names))})")
    pb.changeDynamics(body, -1, mass=m.robot.mass, physicsClientId=c)
    for link in (-1, *names.values()):
        pb.setCollisionFilterGroupMask(body, link, _ROBOTS, _GROUND | _OBSTACLES, physicsClientId=c)
        # Bullet keeps a rolling wheel's old manifold points (up to four, a few mm apart and no longer touching)
        # and solves a friction row for each; with threshold 0 the solver takes only points that touch. Same
        # drive accuracy (tests/world/test_sim.py), ~40 % less physics time per step.
        pb.changeDynamics(body, link, contactProcessingThreshold=0.0, physicsClientId=c)
    # The URDF's default joint motors would brake the wheels; the velocity motors replace them.
    for j in names.values():
        pb.setJointMotorControl2(body, j, pb.VELOCITY_CONTROL, targetVelocity=0, force=0, physicsClientId=c)
    return _Robot(body, (names[WHEEL_JOINTS[0]], names[WHEEL_JOINTS[1]]), com_height)


def _check_robot_geometry(c: int, robot: _Robot, urdf: Path, m: Map) -> None:
    """Refuse a robot model whose geometry disagrees with ``map.robot`` (the planner and controller use it)."""
    r = m.robot
    base = pb.getCollisionShapeData(robot.body, -1, physicsClientId=c)
    wheel = pb.getCollisionShapeData(robot.body, robot.wheels[0], physicsClientId=c)
    found = {}
    # getCollisionShapeData dimensions: cylinder (length, radius, -), sphere (radius, radius, radius)
    if base and base[0][2] == pb.GEOM_CYLINDER:
        found["radius"] = base[0][3][1]
    if wheel and wheel[0][2] in (pb.GEOM_CYLINDER, pb.GEOM_SPHERE):
        found["wheel_radius"] = wheel[0][3][1] if wheel[0][2] == pb.GEOM_CYLINDER else wheel[0][3][0]
    y = [pb.getJointInfo(robot.body, j, physicsClientId=c)[14][1] for j in robot.wheels]
    found["wheel_separation"] = y[0] - y[1]
    for key, value in found.items():
        want = getattr(r, key)
        if abs(value - want) > _GEOMETRY_TOL:
            raise ValueError(
                f"robot model {urdf}: {key} is {value:g} m but map {m.name!r} says robot.{key} = {want:g} m"
            )


def _check_start(m: Map, pose, moving_obstacle: bool) -> np.ndarray:
    """The start pose as an array (3,), or a ValueError saying why the robot cannot stand there."""
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (3,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"start pose must be three finite numbers (x, y, theta), got {pose.tolist()}")
    x, y, _ = pose
    w, h = m.arena_size
    radius = m.robot.radius
    if not (radius <= x <= w - radius and radius <= y <= h - radius):
        raise ValueError(
            f"start ({x:.3f}, {y:.3f}) is outside the arena of map {m.name!r} "
            f"(the robot of radius {radius} m must fit in [0, {w}] x [0, {h}] m)"
        )
    boxes = m.boxes + ((m.moving_obstacle.box_at(0.0),) if moving_obstacle else ())
    clearance = float(m.clearance(pose[None, :2], boxes=boxes)[0])
    if clearance < radius:
        raise ValueError(
            f"start ({x:.3f}, {y:.3f}) is inside an obstacle of map {m.name!r}: "
            f"clearance {clearance:.3f} m < robot radius {radius} m"
        )
    return pose


def _place_robot(c: int, robot: _Robot, pose: np.ndarray, m: Map) -> None:
    """The robot at rest at ``pose``, wheels commanded to stand still."""
    x, y, theta = pose
    if not robot.wheels:
        return
    # The base frame sits at axle height, so the wheels rest exactly on the ground.
    pb.resetBasePositionAndOrientation(
        robot.body,
        [x, y, m.robot.wheel_radius + robot.com_height],
        pb.getQuaternionFromEuler([0.0, 0.0, theta]),
        physicsClientId=c,
    )
    _set_wheels(c, robot, m, 0.0, 0.0)


def _set_wheels(c: int, robot: _Robot, m: Map, v, omega) -> None:
    left, right = wheel_speeds(v, omega, m.robot.wheel_radius, m.robot.wheel_separation)
    pb.setJointMotorControlArray(
        robot.body,
        list(robot.wheels),
        pb.VELOCITY_CONTROL,
        targetVelocities=[float(left), float(right)],
        forces=[_MOTOR_FORCE, _MOTOR_FORCE],
        physicsClientId=c,
    )


def _move_box(c: int, m: Map, scene: _Scene, step: int, centre=None) -> None:
    """Put the moving box where it is at the end of physics step ``step + 1`` (``centre``: that place, where the
    caller has it)."""
    mo = m.moving_obstacle
    dt = m.time_step
    t_next = (step + 1) * dt
    if mo.t_start <= t_next <= mo.t_end + dt:
        centre = mo.center_at(t_next) if centre is None else centre
        pb.resetBasePositionAndOrientation(
            scene.moving, [centre[0], centre[1], scene.moving_height / 2], [0, 0, 0, 1], physicsClientId=c
        )


def _touching(points) -> bool:
    # Bullet keeps manifold points up to a few mm apart; only penetration or touch counts as contact.
    return any(p[8] <= 0.0 for p in points)


def _contact_boxes(m: Map, boxes) -> BoxArrays:
    """The boxes the robot's body can touch (those rising above its underside)."""
    return box_arrays([b for b in boxes if b.height > _BODY_BOTTOM])


def _base_state(c: int, body: int) -> tuple[float, float, float, float, float]:
    """True x, y [m], theta [rad], v along the heading [m/s] and yaw rate [rad/s] of a robot's base."""
    pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=c)
    lin, ang = pb.getBaseVelocity(body, physicsClientId=c)
    theta = pb.getEulerFromQuaternion(orn)[2]
    return pos[0], pos[1], theta, lin[0] * math.cos(theta) + lin[1] * math.sin(theta), ang[2]


def _noise_std(name: str, value) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a finite non-negative standard deviation, got {value!r}")
    return value


def _check_noise(m: Map, odometry_noise, depth_noise) -> tuple[float, float]:
    return (
        _noise_std("odometry_noise", m.demo.odometry_noise if odometry_noise is None else odometry_noise),
        _noise_std("depth_noise", m.demo.depth_noise if depth_noise is None else depth_noise),
    )


def _robot_noise(m: Map, value, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-robot noise std (n,) of odometry and depth from a (odometry, depth) pair of floats, (n,) arrays or
    None (the map's ``demo`` noise)."""
    out = []
    for name, given, default in (
        ("odometry_noise", value[0], m.demo.odometry_noise),
        ("depth_noise", value[1], m.demo.depth_noise),
    ):
        given = default if given is None else given
        if np.ndim(given) == 0:
            out.append(np.full(n, _noise_std(name, given)))
            continue
        a = np.asarray(given, dtype=float)
        if a.shape != (n,):
            raise ValueError(f"{name} must be one standard deviation or one per start ({n}), got shape {a.shape}")
        for i, x in enumerate(a.tolist()):
            try:
                _noise_std(name, x)
            except ValueError as exc:
                raise ValueError(f"{exc} (start {i})") from None
        out.append(a)
    return out[0], out[1]


def _check_drive(map: Map, drive) -> str:
    drive = map.drive if drive is None else drive
    if drive not in DRIVES:
        raise ValueError(f"drive must be one of {', '.join(repr(d) for d in DRIVES)}, got {drive!r}")
    return drive


def _check_map(map, moving_obstacle: bool, urdf) -> Path:
    if not isinstance(map, Map):
        raise TypeError(f"map must be an lfd.world.maps.Map, got {type(map).__name__}")
    if moving_obstacle and map.moving_obstacle is None:
        raise ValueError(f"map {map.name!r} has no moving_obstacle section")
    urdf = Path(urdf) if urdf is not None else URDF_PATH
    if not urdf.is_file():
        raise ValueError(f"robot model {urdf}: no such file")
    return urdf


# ---------------------------------------------------------------------------------------------------- worlds
class _Simulation:
    """What :class:`World` and :class:`MultiRobotWorld` share: the map, sensor and noise settings, the pybullet
    client and its lifecycle."""

    def __init__(self, map: Map, *, moving_obstacle: bool, full_circle, n_rays, urdf, drive):
        self.urdf = _check_map(map, moving_obstacle, urdf)
        self.map = map
        #: "velocity" or "wheels" (:data:`DRIVES`).
        self.drive = _check_drive(map, drive)
        self._alpha = math.exp(-map.time_step / DRIVE_TIME_CONSTANT)
        self._static_scan_boxes = scan_boxes(map, map.walls + map.boxes)
        self._static_contact_boxes = _contact_boxes(map, map.walls + map.boxes)
        self._obstacle_boxes = box_arrays(map.boxes)
        self.moving_obstacle = bool(moving_obstacle)
        self.full_circle = bool(map.sensor.full_circle if full_circle is None else full_circle)
        self.n_rays = int(map.sensor.n_rays if n_rays is None else n_rays)
        self.angles = ray_angles(map, self.full_circle, self.n_rays)
        self._cos_sin = np.column_stack([np.cos(self.angles), np.sin(self.angles)])
        #: Physics steps per command period.
        self.steps_per_command = _command_steps(map)
        self._steps = 0
        # the static boxes a scan can hit, the body can touch, and the body's clearance is to (in that order), and
        # whether the moving box is among the first two (tall enough)
        self._static_boxes = (self._static_scan_boxes, self._static_contact_boxes, self._obstacle_boxes)
        self._boxes: tuple | None = None
        # the most the moving box travels per second [m/s] (0 without it)
        self._box_speed = math.hypot(*map.moving_obstacle.velocity) if self.moving_obstacle else 0.0
        self._client = _connect()

    @property
    def time(self) -> float:
        """Simulated time [s] since the start (:meth:`World.reset`)."""
        return self._steps * self.map.time_step

    @property
    def command_period(self) -> float:
        """Time [s] one ``step`` advances the clock."""
        return self.steps_per_command * self.map.time_step

    def moving_box(self) -> Box | None:
        """Footprint of the moving obstacle now, or None without one."""
        if not self.moving_obstacle:
            return None
        return self.map.moving_obstacle.box_at(self.time)

    def _boxes_now(self, kind: int) -> BoxArrays:
        """The boxes of this instant (the moving box where it is) a scan can hit (``kind`` 0), the body can touch
        (1) or the body's clearance is measured to (2), made once per physics step."""
        if not self.moving_obstacle:
            return self._static_boxes[kind]
        if self._boxes is None or self._boxes[0] != self._steps:
            self._boxes = (self._steps, self._moving_column(self.map.moving_obstacle.center_at(self.time)), [None] * 3)
        _, column, made = self._boxes
        if made[kind] is None:
            boxes = self._static_boxes[kind]
            height = self._scene.moving_height
            if kind == 2 or height > (self.map.sensor.height if kind == 0 else _BODY_BOTTOM):
                arr = np.empty((6, len(boxes.cx) + 1))
                arr[:, :-1] = boxes
                arr[:, -1] = column
                boxes = BoxArrays(*arr)
            made[kind] = boxes
        return made[kind]

    def _moving_column(self, centre) -> list[float]:
        """:func:`lfd.world.geometry.box_arrays`' numbers (centre, half extents, cos and sin of the yaw) of the
        moving box centred at ``centre`` (2,), as the Box of ``MovingObstacle.box_at`` gives them."""
        hx, hy = self.map.moving_obstacle.size[0] / 2, self.map.moving_obstacle.size[1] / 2
        x, y = float(centre[0]), float(centre[1])
        xmin, xmax, ymin, ymax = x - hx, x + hx, y - hy, y + hy
        return [(xmin + xmax) / 2, (ymin + ymax) / 2, (xmax - xmin) / 2, (ymax - ymin) / 2, 1.0, 0.0]

    def _scan_boxes_now(self) -> ScanBoxes:
        """The boxes a scan can hit now: walls, obstacles and the moving box where pybullet has it."""
        return self._boxes_now(0)

    def _contact_boxes_now(self) -> BoxArrays:
        """The boxes the body can touch now: walls, obstacles and the moving box where it is."""
        return self._boxes_now(1)

    def _body_clearance(self, xy: np.ndarray) -> np.ndarray:
        """Distance (m,) [m] between the bodies of robots at ``xy`` (m, 2) and the nearest obstacle, wall or the
        moving box now (negative when they overlap)."""
        m = self.map
        # Map.clearance's numbers, all boxes at once
        return clearance(self._boxes_now(2), m.arena_size, xy) - m.robot.radius

    def _velocity_period(
        self,
        state: np.ndarray,
        clearance: np.ndarray,
        v: np.ndarray,
        omega: np.ndarray,
        n_steps: int,
        *,
        contacts: bool = True,
    ) -> np.ndarray:
        """``n_steps`` physics steps of velocity-driven robots (their ``state`` (m, 5) advanced in place, their
        bodies ``clearance`` (m,) [m] from everything now) under a held command; returns whether each robot
        touched a wall, box or the moving box at the end of each step (bool (n_steps, m), all false when
        ``contacts`` is false, the clock still advancing)."""
        m = self.map
        xy = velocity_drive(state, v, omega, self._alpha, m.time_step, n_steps)
        touched = np.zeros((n_steps, len(state)), dtype=bool)
        # only robots that could reach a box within the period are tested: clearance within what robot and box
        # can travel meanwhile, plus a margin
        near = (clearance <= n_steps * m.time_step * (m.robot.v_max + self._box_speed) + _NEAR_MARGIN).nonzero()[0]
        move = contacts and self._scene.moving >= 0
        if not move and not (contacts and len(near)):
            self._steps += n_steps
            return touched
        if move:
            # where the moving box is at the end of each step, as MovingObstacle.center_at gives it for each time
            centres = m.moving_obstacle.center_at((self._steps + 1 + np.arange(n_steps)) * m.time_step)
        for j in range(n_steps):
            if move:
                # pybullet's box kept where it is, for the scene's ray casts and contacts (the tests' oracles)
                _move_box(self._client, m, self._scene, self._steps, centres[j])
            self._steps += 1  # the moving box where it is at the end of the step
            if contacts and len(near):
                if move:
                    self._boxes = (self._steps, self._moving_column(centres[j]), [None] * 3)
                touched[j, near] = touching(self._contact_boxes_now(), xy[j, near], m.robot.radius)
        return touched

    def close(self) -> None:
        """Disconnect from pybullet; safe to call twice."""
        if self._client >= 0:
            try:
                pb.disconnect(physicsClientId=self._client)
            except pb.error:
                pass
            self._client = -1

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


class World(_Simulation):
    """A pybullet simulation of one map with a differential-drive robot.

    Parameters
    ----------
    map : lfd.world.maps.Map
        Arena, obstacles, robot, sensor and timing.
    seed : int
        Seed of the sensor-noise stream (``np.random.default_rng``); ``reset(seed=...)`` can restart it.
    odometry_noise : float, optional
        Standard deviation of the Gaussian noise on the sensed v [m/s] and omega [rad/s]; None takes
        ``map.demo.odometry_noise``. The sensed pose stays the true one (a localised robot).
    depth_noise : float, optional
        Standard deviation [m] of the Gaussian noise on each depth range; None takes ``map.demo.depth_noise``.
    moving_obstacle : bool
        Add ``map.moving_obstacle`` as a kinematic box that moves with the clock since ``reset``.
    full_circle : bool, optional
        Scan 360 degrees instead of the sensor's field of view; None takes ``map.sensor.full_circle``.
    n_rays : int, optional
        Number of depth rays; None takes ``map.sensor.n_rays``.
    urdf : path, optional
        Robot model of the wheels drive; defaults to :data:`URDF_PATH`. Its base radius, wheel radius and wheel
        separation must match ``map.robot``.
    drive : {"velocity", "wheels"}, optional
        How the robot moves (the module docstring); None takes ``map.drive``.

    Examples
    --------
    >>> with World(load_map("task1")) as world:          # doctest: +SKIP
    ...     world.reset([1.0, 3.0, 0.0])
    ...     world.step(0.3, 0.0)
    ...     x, y, theta, v, omega = world.odometry()
    """

    def __init__(
        self,
        map: Map,
        *,
        seed: int = 0,
        odometry_noise: float | None = None,
        depth_noise: float | None = None,
        moving_obstacle: bool = False,
        full_circle: bool | None = None,
        n_rays: int | None = None,
        urdf: str | Path | None = None,
        drive: str | None = None,
    ):
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.odometry_noise, self.depth_noise = _check_noise(map, odometry_noise, depth_noise)
        super().__init__(
            map, moving_obstacle=moving_obstacle, full_circle=full_circle, n_rays=n_rays, urdf=urdf, drive=drive
        )
        self._robot: _Robot | None = None
        self._contact_now = False
        self._contact_steps = 0
        self._scan_cache: tuple[int, np.ndarray] | None = None
        self._command = (0.0, 0.0)
        # velocity drive: x, y, theta, v, omega (1, 5)
        self._state = np.zeros((1, 5))
        self._build()
        if self.drive == "wheels":
            _check_robot_geometry(self._client, self._robot, self.urdf, map)

    def _build(self) -> None:
        self._scene = _build_scene(self._client, self.map, self.moving_obstacle)
        self._robot = _load_robot(self._client, self.urdf, self.map, self.drive)

    # ------------------------------------------------------------------------------------------------ episodes
    @property
    def contact_steps(self) -> int:
        """Number of physics steps since :meth:`reset` in which the robot touched an obstacle, wall or the box."""
        return self._contact_steps

    @property
    def had_contact(self) -> bool:
        """Whether the robot touched anything but the ground since :meth:`reset`."""
        return self._contact_steps > 0

    def reset(self, pose, *, seed: int | None = None) -> None:
        """Rebuild the simulation with the robot at rest at ``pose`` and the clock at 0.

        Parameters
        ----------
        pose : array-like, shape (3,)
            x [m], y [m], theta [rad].
        seed : int, optional
            Restart the sensor-noise stream from this seed; None continues the current stream.

        Raises
        ------
        ValueError
            If the pose is not three finite numbers, or the robot's footprint there leaves the arena or
            overlaps an obstacle (clearance below the robot radius).
        """
        pose = _check_start(self.map, pose, self.moving_obstacle)
        if seed is not None:
            self.seed = int(seed)
            self.rng = np.random.default_rng(self.seed)
        self._build()
        _place_robot(self._client, self._robot, pose, self.map)
        self._state = np.array([[*pose, 0.0, 0.0]])
        self._command = (0.0, 0.0)
        self._steps = 0
        self._boxes = None
        self._contact_now = False
        self._contact_steps = 0
        self._scan_cache = None

    def step(self, v: float, omega: float) -> tuple[float, float]:
        """Hold the command for one command period, stepping physics at the map's time step.

        Parameters
        ----------
        v : float
            Linear speed command [m/s], clipped to +-``robot.v_max``.
        omega : float
            Angular speed command [rad/s] (counter-clockwise), clipped to +-``robot.omega_max``.

        Returns
        -------
        (v, omega) : tuple of float
            The command actually applied after clipping.
        """
        if self._client < 0:
            raise RuntimeError("World is closed")
        v, omega = (float(x) for x in clip_commands(self.map, v, omega))
        c, robot, scene = self._client, self._robot, self._scene
        if self.drive == "velocity":
            touched = self._velocity_period(
                self._state,
                self._body_clearance(self._state[:, :2]),
                np.full(1, v),
                np.full(1, omega),
                self.steps_per_command,
            )
            self._contact_now = bool(touched[-1, 0])
            self._contact_steps += int(touched.sum())
            self._command = (v, omega)
            return v, omega
        if (v, omega) != self._command:
            _set_wheels(c, robot, self.map, v, omega)
            self._command = (v, omega)
        for _ in range(self.steps_per_command):
            if scene.moving >= 0:
                _move_box(c, self.map, scene, self._steps)
            pb.stepSimulation(physicsClientId=c)
            self._steps += 1
            hit = _touching(pb.getContactPoints(robot.body, scene.static, physicsClientId=c))
            if not hit and scene.moving >= 0:
                hit = _touching(pb.getContactPoints(robot.body, scene.moving, physicsClientId=c))
            self._contact_now = hit
            self._contact_steps += hit
        return v, omega

    def advance_physics(self, n_steps: int) -> None:
        """Step physics ``n_steps`` times with the current command and no contact checks or moving box (bare
        stepping, for benchmarks); the clock advances."""
        if self.drive == "velocity":
            command = np.asarray(self._command, dtype=float)[:, None]
            self._velocity_period(self._state, np.zeros(1), command[0], command[1], int(n_steps), contacts=False)
            return
        for _ in range(int(n_steps)):
            pb.stepSimulation(physicsClientId=self._client)
        self._steps += int(n_steps)

    # ------------------------------------------------------------------------------------------------- sensors
    def pose(self) -> np.ndarray:
        """True pose (3,): x [m], y [m], theta [rad] in (-pi, pi]."""
        if self.drive == "velocity":
            return self._state[0, :3].copy()
        pos, orn = pb.getBasePositionAndOrientation(self._robot.body, physicsClientId=self._client)
        return np.array([pos[0], pos[1], pb.getEulerFromQuaternion(orn)[2]])

    def odometry(self) -> np.ndarray:
        """Odometry (5,): x, y [m], theta [rad], v [m/s], omega [rad/s], with Gaussian noise on v and omega.

        v is the base's true velocity projected on its heading and omega its yaw rate (the velocity drive's
        state; with wheels pybullet's ``getBaseVelocity``, wheel slip included), i.e. the motion the robot really
        makes.
        """
        if self.drive == "velocity":
            x, y, theta, v, omega = self._state[0].tolist()
        else:
            x, y, theta, v, omega = _base_state(self._client, self._robot.body)
        if self.odometry_noise > 0:
            nv, nw = self.rng.normal(0.0, self.odometry_noise, 2)
            v, omega = v + nv, omega + nw
        return np.array([x, y, theta, v, omega])

    def depth_scan(self) -> tuple[np.ndarray, np.ndarray]:
        """A Kinect-like planar depth scan at the sensor height.

        Returns
        -------
        ranges : ndarray, shape (n_rays,)
            Distance [m] from the robot's centre to the first obstacle, wall or moving box along each ray,
            with Gaussian noise if set, clipped to [range_min, range_max] (no hit reads range_max).
        angles : ndarray, shape (n_rays,)
            Ray directions [rad] in the robot frame (0 = forward, counter-clockwise positive).

        Repeated calls at the same simulated instant return the same scan (and draw noise once).
        """
        if self._scan_cache is not None and self._scan_cache[0] == self._steps:
            return self._scan_cache[1].copy(), self.angles.copy()
        ranges, hit = cast_rays(self.map, self._scan_boxes_now(), self.pose()[None, :], self._cos_sin)
        ranges = sense(self.map, ranges[0], hit[0], self.depth_noise, self.rng)
        self._scan_cache = (self._steps, ranges)
        return ranges.copy(), self.angles.copy()

    def obstacle_distance(self) -> tuple[float, float]:
        """The shortest range of the depth scan [m] and its bearing [rad, robot frame].

        With nothing in range the distance is ``range_max`` and the bearing 0 (straight ahead).
        """
        ranges, _ = self.depth_scan()
        d, bearing = nearest_obstacle(self.map, ranges[None, :], self.angles)
        return float(d[0]), float(bearing[0])

    def in_contact(self) -> bool:
        """Whether the robot touched an obstacle, a wall or the moving box in the last physics step."""
        return self._contact_now

    def wheel_velocities(self) -> np.ndarray:
        """Angular speeds (2,) [rad/s] of the left and right wheel joints (the velocity drive: the wheel speeds
        of its v and omega)."""
        if self.drive == "velocity":
            r = self.map.robot
            return np.array(wheel_speeds(self._state[0, 3], self._state[0, 4], r.wheel_radius, r.wheel_separation))
        states = pb.getJointStates(self._robot.body, list(self._robot.wheels), physicsClientId=self._client)
        return np.array([s[1] for s in states])


# ---------------------------------------------------------------------------------------------- MultiRobotWorld
class MultiRobotWorld(_Simulation):
    """Many robots in one pybullet simulation of a map, all started at rest at the same instant.

    Every robot is the robot of :class:`World` with its own sensor-noise stream; robots pass through each other
    and do not see each other, so each one moves, senses and touches exactly as it would alone (the module
    docstring says why). One :meth:`step` advances all active robots by one command period; :meth:`depth_scan`
    casts the rays of all of them in one ``rayTestBatch``. A robot whose episode is over is taken out of the
    world with :meth:`retire`; the other methods then act on the robots still active, in the order of
    :attr:`active`.

    Parameters
    ----------
    map : lfd.world.maps.Map
    starts : array-like (n, 3)
        Start poses x, y [m], theta [rad].
    seeds : sequence of int (n,)
        Seed of each robot's sensor-noise stream (``np.random.default_rng``).
    odometry_noise, depth_noise : float or array-like (n,), optional
        As for :class:`World`, for all robots or one per start (robots with and without noise share a world).
    moving_obstacle, full_circle, n_rays, urdf, drive
        As for :class:`World`.

    Raises
    ------
    ValueError
        For a start outside the arena or inside an obstacle (naming the start), and as :class:`World` does.
    """

    def __init__(
        self,
        map: Map,
        starts,
        seeds,
        *,
        odometry_noise=None,
        depth_noise=None,
        moving_obstacle: bool = False,
        full_circle: bool | None = None,
        n_rays: int | None = None,
        urdf: str | Path | None = None,
        drive: str | None = None,
    ):
        super().__init__(
            map, moving_obstacle=moving_obstacle, full_circle=full_circle, n_rays=n_rays, urdf=urdf, drive=drive
        )
        self._noise = (odometry_noise, depth_noise)
        try:
            self.reset(starts, seeds)
        except Exception:
            self.close()
            raise

    def reset(self, starts, seeds, *, odometry_noise=None, depth_noise=None) -> None:
        """Rebuild the simulation with new robots at rest at ``starts`` (n, 3), noise seeds ``seeds`` (n,), the
        clock at 0 (the pybullet client is reused: a new one costs milliseconds). ``odometry_noise`` and
        ``depth_noise`` (float or (n,)) replace the world's for these robots; None keeps the world's."""
        m = self.map
        starts = np.asarray(starts, dtype=float)
        if starts.ndim != 2 or starts.shape[1] != 3 or len(starts) < 1:
            raise ValueError(f"starts must have shape (n >= 1, 3), got {starts.shape}")
        seeds = [int(s) for s in seeds]
        if len(seeds) != len(starts):
            raise ValueError(f"{len(seeds)} seeds for {len(starts)} starts")
        #: Noise std (n,) of each robot's odometry [m/s, rad/s] and depth ranges [m].
        self.odometry_noise, self.depth_noise = _robot_noise(
            m,
            (
                self._noise[0] if odometry_noise is None else odometry_noise,
                self._noise[1] if depth_noise is None else depth_noise,
            ),
            len(starts),
        )
        for i, pose in enumerate(starts):
            try:
                _check_start(m, pose, self.moving_obstacle)
            except ValueError as exc:
                raise ValueError(f"start {i}: {exc}" if len(starts) > 1 else str(exc)) from None
        self.starts = starts
        self.rngs = [np.random.default_rng(s) for s in seeds]
        c = self._client
        self._scene = _build_scene(c, m, self.moving_obstacle)
        self._robots = [_load_robot(c, self.urdf, m, self.drive) for _ in starts]
        if self.drive == "wheels":
            _check_robot_geometry(c, self._robots[0], self.urdf, m)
        for robot, pose in zip(self._robots, starts):
            _place_robot(c, robot, pose, m)
        n = len(starts)
        # velocity drive: x, y, theta, v, omega of every robot (n, 5)
        self._kinematics = np.column_stack([starts, np.zeros((n, 2))])
        self._active = np.arange(n)
        self._noisy: tuple | None = None
        self._body_index = {r.body: i for i, r in enumerate(self._robots)}
        # Each noisy robot's standard normals, drawn ahead from its generator in blocks and taken in order
        # (sigma * z is what rng.normal(0, sigma) returns), so a batch's noise is drawn without a loop per robot.
        noisy = (self.odometry_noise > 0) | (self.depth_noise > 0)
        self._normal_row = np.where(noisy, np.cumsum(noisy) - 1, -1)
        width = max(_NORMALS, 4 * (2 + self.n_rays))
        self._normals = np.empty((int(noisy.sum()), width))
        self._normal_at = np.full(len(self._normals), width)
        self._command = np.zeros((n, 2))
        self._contact_steps = np.zeros(n, dtype=int)
        self._steps = 0
        self._boxes = None
        self._state_step = -1
        self._state = np.empty((0, 5))
        self._clearance: np.ndarray | None = None

    # ------------------------------------------------------------------------------------------------ episodes
    @property
    def n_robots(self) -> int:
        return len(self._robots)

    @property
    def active(self) -> np.ndarray:
        """Indices (into the starts) of the robots still in the world, ascending."""
        return self._active.copy()

    @property
    def contact_steps(self) -> np.ndarray:
        """Physics steps (n,) in which each robot touched an obstacle, wall or the moving box."""
        return self._contact_steps.copy()

    @property
    def had_contact(self) -> np.ndarray:
        """Whether each active robot (in the order of :attr:`active`) has touched anything but the ground."""
        return self._contact_steps[self._active] > 0

    def retire(self, which) -> None:
        """Take robots out of the world: ``which`` is a boolean mask over :attr:`active` or start indices."""
        which = np.asarray(which)
        idx = self._active[which] if which.dtype == bool else which
        if self.drive == "wheels":
            for i in np.atleast_1d(idx):
                pb.removeBody(self._robots[int(i)].body, physicsClientId=self._client)
        self._active = np.setdiff1d(self._active, idx)
        self._state_step = -1
        self._noisy = None

    def step(self, v, omega) -> None:
        """Hold the commands (one per active robot, clipped as :meth:`World.step` clips) for one command period."""
        if self._client < 0:
            raise RuntimeError("MultiRobotWorld is closed")
        c, m, scene, act = self._client, self.map, self._scene, self._active
        if not (isinstance(v, np.ndarray) and v.shape == act.shape):
            v = np.broadcast_to(v, act.shape)
        if not (isinstance(omega, np.ndarray) and omega.shape == act.shape):
            omega = np.broadcast_to(omega, act.shape)
        v, omega = clip_commands(m, v, omega)
        if self.drive == "velocity":
            clearance = self.clearance()
            # this instant's state (a copy of the active robots' rows) moved in place, then put back
            state = self._true_state()
            self._state_step = -1
            touched = self._velocity_period(state, clearance, v, omega, self.steps_per_command)
            self._contact_steps[act] += touched.sum(axis=0)
            self._kinematics[act] = state
            return
        touched = np.zeros(self.n_robots, dtype=bool)
        index = self._body_index
        changed = (v != self._command[act, 0]) | (omega != self._command[act, 1])
        for i, vi, wi in zip(act[changed].tolist(), v[changed], omega[changed]):
            _set_wheels(c, self._robots[i], m, vi, wi)
        self._command[act[changed]] = np.column_stack([v, omega])[changed]
        for _ in range(self.steps_per_command):
            if scene.moving >= 0:
                _move_box(c, m, scene, self._steps)
            pb.stepSimulation(physicsClientId=c)
            self._steps += 1
            # One query per obstacle body for all robots (pybullet reports the queried body as body A).
            touched[:] = False
            for body in (scene.static, scene.moving) if scene.moving >= 0 else (scene.static,):
                for p in pb.getContactPoints(bodyA=body, physicsClientId=c):
                    if p[8] <= 0.0:
                        touched[index[p[2]]] = True
            self._contact_steps += touched
        self._state_step = -1

    # ------------------------------------------------------------------------------------------------- sensors
    def _true_state(self) -> np.ndarray:
        """x, y, theta, v, omega (m, 5) of the active robots now (read once per instant)."""
        if self._state_step != self._steps:
            if self.drive == "velocity":
                self._state = self._kinematics[self._active]
            else:
                c = self._client
                self._state = np.array(
                    [_base_state(c, self._robots[i].body) for i in self._active.tolist()], dtype=float
                ).reshape(-1, 5)
            self._state_step = self._steps
            self._clearance = None
        return self._state

    def clearance(self) -> np.ndarray:
        """Distance (m,) [m] between each active robot's body and the nearest obstacle, wall or the moving box now
        (negative when they overlap; computed once per instant, for whoever traces it)."""
        state = self._true_state()
        if self._clearance is None:
            self._clearance = self._body_clearance(state[:, :2])
        return self._clearance.copy()

    def poses(self) -> np.ndarray:
        """True poses (m, 3) of the active robots."""
        return self._true_state()[:, :3].copy()

    def odometry(self) -> np.ndarray:
        """Odometry (m, 5) of the active robots, each with its own noise draw, as :meth:`World.odometry`."""
        odo = self._true_state().copy()
        rows, ids, sigma = self._noisy_rows()[0]
        if len(rows):
            z = self._standard_normals(ids, 2)
            odo[rows, 3] += sigma * z[:, 0]
            odo[rows, 4] += sigma * z[:, 1]
        return odo

    def _noisy_rows(self) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]:
        """For odometry and depth: the rows (into :attr:`active`) of the robots with that noise, their indices
        and noise std (kept until the active robots change)."""
        if self._noisy is None:
            act = self._active
            out = []
            for noise in (self.odometry_noise, self.depth_noise):
                sigma = noise[act]
                rows = (sigma > 0).nonzero()[0]
                out.append((rows, act[rows], sigma[rows]))
            self._noisy = tuple(out)
        return self._noisy

    def depth_scan(self) -> np.ndarray:
        """Scans (m, n_rays) of the active robots [m], noise and clipping as :meth:`World.depth_scan`; the ray
        angles are :attr:`angles`. Every call draws new noise."""
        ranges, hit = cast_rays(self.map, self._scan_boxes_now(), self._true_state()[:, :3], self._cos_sin)
        rows, ids, sigma = self._noisy_rows()[1]
        if len(rows):
            z = self._standard_normals(ids, self.n_rays)
            ranges[rows] = np.where(hit[rows], ranges[rows] + sigma[:, None] * z, ranges[rows])
        s = self.map.sensor
        return clip(ranges, s.range_min, s.range_max, out=ranges)

    def _standard_normals(self, robots: np.ndarray, k: int) -> np.ndarray:
        """The next ``k`` standard normals (len(robots), k) of each noisy robot's stream, in the order its
        generator gives them."""
        rows = self._normal_row[robots]
        buf, at = self._normals, self._normal_at
        width = buf.shape[1]
        for r, i in zip(*(a[at[rows] + k > width].tolist() for a in (rows, robots))):
            left = width - at[r]
            buf[r, :left] = buf[r, at[r] :]
            buf[r, left:] = self.rngs[i].standard_normal(width - left)
            at[r] = 0
        out = buf[rows[:, None], at[rows, None] + np.arange(k)]
        at[rows] += k
        return out

    def obstacle_distance(self) -> tuple[np.ndarray, np.ndarray]:
        """Shortest range (m,) [m] of each active robot's scan and its bearing [rad], as
        :meth:`World.obstacle_distance`."""
        return nearest_obstacle(self.map, self.depth_scan(), self.angles)
