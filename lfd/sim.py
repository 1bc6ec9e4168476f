"""The pybullet world: arena, box obstacles, a Turtlebot-2-like robot, odometry and a Kinect-like depth scan.

The only module of the package that imports pybullet. Physics runs in DIRECT mode (no GUI, no real-time
clock) at the map's fixed ``time_step``; a command ``(v, omega)`` is held for one command period
(``1 / map.command_rate`` s) and turned into wheel speeds for the two velocity motors of the URDF
(``lfd/urdf/turtlebot.urdf``), whose wheel joints are found by name.

Frames follow ROS: the world's x, y span the arena from its lower-left corner, z is up, theta is the heading
counter-clockwise from +x; the robot's x points forward. Units SI.

``reset`` rebuilds the whole simulation, so an episode depends only on its start pose, its commands and its seed,
never on the episodes run before it in the same world.
"""
from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np

from lfd.maps import Box, Map

# pybullet's C extension prints "pybullet build time: ..." on fd 2 when imported: a red stderr box in every
# notebook that simulates. Point fd 2 at /dev/null for the import only.
sys.stderr.flush()
_stderr = os.dup(2)
try:
    _null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(_null, 2)
    os.close(_null)
    import pybullet as pb
finally:
    os.dup2(_stderr, 2)
    os.close(_stderr)

__all__ = ["World", "URDF_PATH", "WHEEL_JOINTS", "wheel_speeds"]

#: The robot model shipped with the package.
URDF_PATH = Path(__file__).resolve().parent / "urdf" / "turtlebot.urdf"
#: Names of the (left, right) wheel joints looked up in the URDF.
WHEEL_JOINTS = ("wheel_left_joint", "wheel_right_joint")

# Wheel motors are stiff velocity servos; this torque limit [N m] is far above what a 6 kg base needs for the
# demonstrator's accelerations (~0.1 N m per wheel), so the wheels track their targets.
_MOTOR_FORCE = 2.0
# Rays start just outside the robot's body so they never hit the robot itself.
_RAY_START_CLEARANCE = 0.005
_GEOMETRY_TOL = 1e-6


def wheel_speeds(v: float, omega: float, wheel_radius: float, wheel_separation: float) -> tuple[float, float]:
    """Wheel angular speeds (left, right) [rad/s] of a differential drive for body speeds v [m/s], omega [rad/s]."""
    half = 0.5 * wheel_separation
    return (v - omega * half) / wheel_radius, (v + omega * half) / wheel_radius


class World:
    """A pybullet simulation of one map with a differential-drive robot.

    Parameters
    ----------
    map : lfd.maps.Map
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
        Robot model; defaults to :data:`URDF_PATH`. Its base radius, wheel radius and wheel separation must match
        ``map.robot``.

    Examples
    --------
    >>> with World(load_map("task1")) as world:          # doctest: +SKIP
    ...     world.reset([1.0, 3.0, 0.0])
    ...     world.step(0.3, 0.0)
    ...     x, y, theta, v, omega = world.odometry()
    """

    def __init__(self, map: Map, *, seed: int = 0, odometry_noise: float | None = None,
                 depth_noise: float | None = None, moving_obstacle: bool = False, full_circle: bool | None = None,
                 n_rays: int | None = None, urdf: str | Path | None = None):
        if not isinstance(map, Map):
            raise TypeError(f"map must be an lfd.maps.Map, got {type(map).__name__}")
        self.map = map
        self.odometry_noise = float(map.demo.odometry_noise if odometry_noise is None else odometry_noise)
        self.depth_noise = float(map.demo.depth_noise if depth_noise is None else depth_noise)
        for name, value in (("odometry_noise", self.odometry_noise), ("depth_noise", self.depth_noise)):
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite non-negative standard deviation, got {value!r}")
        if moving_obstacle and map.moving_obstacle is None:
            raise ValueError(f"map {map.name!r} has no moving_obstacle section")
        self.moving_obstacle = bool(moving_obstacle)
        self.full_circle = bool(map.sensor.full_circle if full_circle is None else full_circle)
        self.n_rays = int(map.sensor.n_rays if n_rays is None else n_rays)
        if self.n_rays < 1:
            raise ValueError(f"n_rays must be at least 1, got {n_rays!r}")
        self.urdf = Path(urdf) if urdf is not None else URDF_PATH
        if not self.urdf.is_file():
            raise ValueError(f"robot model {self.urdf}: no such file")
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)

        steps = 1.0 / (map.command_rate * map.time_step)
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
            raise ValueError(f"command period 1/{map.command_rate} s is not a whole number of time steps "
                             f"of {map.time_step} s")
        #: Physics steps per command period.
        self.steps_per_command = int(round(steps))

        if self.full_circle:
            # n rays evenly around the circle, none duplicated at +-pi
            self.angles = -math.pi + 2.0 * math.pi * np.arange(self.n_rays) / self.n_rays
        elif self.n_rays == 1:
            self.angles = np.zeros(1)
        else:
            self.angles = np.linspace(-0.5 * map.sensor.fov, 0.5 * map.sensor.fov, self.n_rays)
        self._cos_sin = np.column_stack([np.cos(self.angles), np.sin(self.angles)])

        self._client = pb.connect(pb.DIRECT)
        if self._client < 0:
            raise RuntimeError("pybullet could not start a DIRECT physics server")
        self._steps = 0
        self._robot = -1
        self._static = -1
        self._moving = -1
        self._wheels = (-1, -1)
        self._contact_now = False
        self._contact_steps = 0
        self._scan_cache: tuple[int, np.ndarray] | None = None
        self._command = (0.0, 0.0)
        self._build()
        self._check_robot_geometry()

    # ------------------------------------------------------------------------------------------------ building
    def _build(self) -> None:
        c = self._client
        m = self.map
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        # 20 solver iterations keep odometry within ~1e-3 of the commands at half the cost of the default 50.
        pb.setPhysicsEngineParameter(fixedTimeStep=m.time_step, numSubSteps=0, numSolverIterations=20,
                                     deterministicOverlappingPairs=1, physicsClientId=c)
        # The ground is a thin slab under the arena: a GEOM_PLANE body costs ~10 ms to create (its infinite
        # bounding box), which would dominate reset().
        w, h = m.arena_size
        pad = 1.0 + m.wall_thickness
        ground = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[w / 2 + pad, h / 2 + pad, 0.05],
                                         physicsClientId=c)
        self._ground = pb.createMultiBody(0, ground, basePosition=[w / 2, h / 2, -0.05], physicsClientId=c)
        pb.changeDynamics(self._ground, -1, lateralFriction=1.0, physicsClientId=c)

        # All walls and boxes in one static compound body: one contact query covers them all.
        boxes = list(m.walls) + list(m.boxes)
        shape = pb.createCollisionShapeArray(
            [pb.GEOM_BOX] * len(boxes),
            halfExtents=[[*b.half_extents, b.height / 2] for b in boxes],
            collisionFramePositions=[[*b.center, b.height / 2] for b in boxes],
            physicsClientId=c)
        self._static = pb.createMultiBody(0, shape, physicsClientId=c)

        self._moving = -1
        if self.moving_obstacle:
            mo = m.moving_obstacle
            height = max(b.height for b in m.boxes) if m.boxes else m.wall_height
            self._moving_height = height
            mshape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[mo.size[0] / 2, mo.size[1] / 2, height / 2],
                                             physicsClientId=c)
            centre = mo.center_at(0.0)
            self._moving = pb.createMultiBody(0, mshape, basePosition=[centre[0], centre[1], height / 2],
                                              physicsClientId=c)

        # Implicit cylinders: pybullet otherwise turns URDF cylinders into convex meshes.
        self._robot = pb.loadURDF(str(self.urdf), basePosition=[0, 0, 1.0],
                                  flags=pb.URDF_USE_IMPLICIT_CYLINDER | pb.URDF_USE_INERTIA_FROM_FILE,
                                  physicsClientId=c)
        # pybullet places a base by its centre of mass; the URDF's base frame is at axle height.
        self._com_height = pb.getDynamicsInfo(self._robot, -1, physicsClientId=c)[3][2]
        names = {pb.getJointInfo(self._robot, j, physicsClientId=c)[1].decode(): j
                 for j in range(pb.getNumJoints(self._robot, physicsClientId=c))}
        missing = [n for n in WHEEL_JOINTS if n not in names]
        if missing:
            raise ValueError(f"robot model {self.urdf}: no joint named {missing[0]!r} "
                             f"(joints: {', '.join(sorted(names))})")
        self._wheels = (names[WHEEL_JOINTS[0]], names[WHEEL_JOINTS[1]])
        self._link_names = {pb.getJointInfo(self._robot, j, physicsClientId=c)[12].decode(): j
                            for j in names.values()}
        pb.changeDynamics(self._robot, -1, mass=self.map.robot.mass, physicsClientId=c)
        # The URDF's default joint motors would brake the wheels; the velocity motors below replace them.
        for j in names.values():
            pb.setJointMotorControl2(self._robot, j, pb.VELOCITY_CONTROL, targetVelocity=0, force=0,
                                     physicsClientId=c)

    def _check_robot_geometry(self) -> None:
        """Refuse a robot model whose geometry disagrees with ``map.robot`` (the planner and controller use it)."""
        c = self._client
        r = self.map.robot
        base = pb.getCollisionShapeData(self._robot, -1, physicsClientId=c)
        wheel = pb.getCollisionShapeData(self._robot, self._wheels[0], physicsClientId=c)
        found = {}
        # getCollisionShapeData dimensions: cylinder (length, radius, -), sphere (radius, radius, radius)
        if base and base[0][2] == pb.GEOM_CYLINDER:
            found["radius"] = base[0][3][1]
        if wheel and wheel[0][2] in (pb.GEOM_CYLINDER, pb.GEOM_SPHERE):
            found["wheel_radius"] = wheel[0][3][1] if wheel[0][2] == pb.GEOM_CYLINDER else wheel[0][3][0]
        y = [pb.getJointInfo(self._robot, j, physicsClientId=c)[14][1] for j in self._wheels]
        found["wheel_separation"] = y[0] - y[1]
        for key, value in found.items():
            want = getattr(r, key)
            if abs(value - want) > _GEOMETRY_TOL:
                raise ValueError(f"robot model {self.urdf}: {key} is {value:g} m but map {self.map.name!r} "
                                 f"says robot.{key} = {want:g} m")

    # ------------------------------------------------------------------------------------------------ episodes
    @property
    def time(self) -> float:
        """Simulated time [s] since the last :meth:`reset`."""
        return self._steps * self.map.time_step

    @property
    def command_period(self) -> float:
        """Time [s] one :meth:`step` advances the clock."""
        return self.steps_per_command * self.map.time_step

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
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"start pose must be three finite numbers (x, y, theta), got {pose.tolist()}")
        x, y, theta = pose
        w, h = self.map.arena_size
        radius = self.map.robot.radius
        if not (radius <= x <= w - radius and radius <= y <= h - radius):
            raise ValueError(f"start ({x:.3f}, {y:.3f}) is outside the arena of map {self.map.name!r} "
                             f"(the robot of radius {radius} m must fit in [0, {w}] x [0, {h}] m)")
        boxes = self.map.boxes + ((self.map.moving_obstacle.box_at(0.0),) if self.moving_obstacle else ())
        clearance = float(self.map.clearance(pose[None, :2], boxes=boxes)[0])
        if clearance < radius:
            raise ValueError(f"start ({x:.3f}, {y:.3f}) is inside an obstacle of map {self.map.name!r}: "
                             f"clearance {clearance:.3f} m < robot radius {radius} m")
        if seed is not None:
            self.seed = int(seed)
            self.rng = np.random.default_rng(self.seed)
        self._build()
        c = self._client
        # The base frame sits at axle height, so the wheels rest exactly on the ground.
        pb.resetBasePositionAndOrientation(self._robot, [x, y, self.map.robot.wheel_radius + self._com_height],
                                           pb.getQuaternionFromEuler([0.0, 0.0, theta]), physicsClientId=c)
        self._steps = 0
        self._contact_now = False
        self._contact_steps = 0
        self._scan_cache = None
        self._set_wheels(0.0, 0.0)

    def _set_wheels(self, v: float, omega: float) -> None:
        r = self.map.robot
        left, right = wheel_speeds(v, omega, r.wheel_radius, r.wheel_separation)
        pb.setJointMotorControlArray(self._robot, list(self._wheels), pb.VELOCITY_CONTROL,
                                     targetVelocities=[left, right], forces=[_MOTOR_FORCE, _MOTOR_FORCE],
                                     physicsClientId=self._client)
        self._command = (v, omega)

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
        if self._robot < 0:
            raise RuntimeError("World is closed")
        v, omega = float(v), float(omega)
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise ValueError(f"command must be finite, got v={v!r}, omega={omega!r}")
        r = self.map.robot
        v = min(max(v, -r.v_max), r.v_max)
        omega = min(max(omega, -r.omega_max), r.omega_max)
        if (v, omega) != self._command:
            self._set_wheels(v, omega)
        c = self._client
        robot, static, moving = self._robot, self._static, self._moving
        mo = self.map.moving_obstacle if moving >= 0 else None
        dt = self.map.time_step
        for _ in range(self.steps_per_command):
            if mo is not None:
                t_next = (self._steps + 1) * dt
                if mo.t_start <= t_next <= mo.t_end + dt:
                    centre = mo.center_at(t_next)
                    pb.resetBasePositionAndOrientation(moving, [centre[0], centre[1], self._moving_height / 2],
                                                       [0, 0, 0, 1], physicsClientId=c)
            pb.stepSimulation(physicsClientId=c)
            self._steps += 1
            touching = self._touching(pb.getContactPoints(robot, static, physicsClientId=c))
            if not touching and moving >= 0:
                touching = self._touching(pb.getContactPoints(robot, moving, physicsClientId=c))
            self._contact_now = touching
            self._contact_steps += touching
        return v, omega

    def advance_physics(self, n_steps: int) -> None:
        """Step physics ``n_steps`` times with the current wheel command and no contact checks or moving box
        (bare stepping, for benchmarks); the clock advances."""
        for _ in range(int(n_steps)):
            pb.stepSimulation(physicsClientId=self._client)
        self._steps += int(n_steps)

    @staticmethod
    def _touching(points) -> bool:
        # Bullet keeps manifold points up to a few mm apart; only penetration or touch counts as contact.
        return any(p[8] <= 0.0 for p in points)

    # ------------------------------------------------------------------------------------------------- sensors
    def pose(self) -> np.ndarray:
        """True pose (3,): x [m], y [m], theta [rad] in (-pi, pi]."""
        pos, orn = pb.getBasePositionAndOrientation(self._robot, physicsClientId=self._client)
        return np.array([pos[0], pos[1], pb.getEulerFromQuaternion(orn)[2]])

    def odometry(self) -> np.ndarray:
        """Odometry (5,): x, y [m], theta [rad], v [m/s], omega [rad/s], with Gaussian noise on v and omega.

        v is the base's true velocity projected on its heading and omega its yaw rate (pybullet's
        ``getBaseVelocity``), i.e. the motion the robot really makes, wheel slip included.
        """
        c = self._client
        pos, orn = pb.getBasePositionAndOrientation(self._robot, physicsClientId=c)
        lin, ang = pb.getBaseVelocity(self._robot, physicsClientId=c)
        theta = pb.getEulerFromQuaternion(orn)[2]
        v = lin[0] * math.cos(theta) + lin[1] * math.sin(theta)
        omega = ang[2]
        if self.odometry_noise > 0:
            nv, nw = self.rng.normal(0.0, self.odometry_noise, 2)
            v, omega = v + nv, omega + nw
        return np.array([pos[0], pos[1], theta, v, omega])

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
        c = self._client
        s = self.map.sensor
        pos, orn = pb.getBasePositionAndOrientation(self._robot, physicsClientId=c)
        theta = pb.getEulerFromQuaternion(orn)[2]
        ct, st = math.cos(theta), math.sin(theta)
        # ray directions in the world frame
        d = self._cos_sin @ np.array([[ct, st], [-st, ct]])
        r0 = self.map.robot.radius + _RAY_START_CLEARANCE
        r1 = max(s.range_max, r0 + 1e-3)
        starts = np.empty((self.n_rays, 3))
        starts[:, 0] = pos[0] + r0 * d[:, 0]
        starts[:, 1] = pos[1] + r0 * d[:, 1]
        starts[:, 2] = s.height
        ends = starts.copy()
        ends[:, :2] += (r1 - r0) * d
        # numpy arrays go to pybullet about twice as fast as nested lists
        hits = pb.rayTestBatch(starts, ends, numThreads=1, physicsClientId=c)
        ids_fraction = np.array([(h[0], h[2]) for h in hits])
        hit = ids_fraction[:, 0] >= 0
        fraction = ids_fraction[:, 1]
        ranges = np.where(hit, r0 + fraction * (r1 - r0), s.range_max)
        if self.depth_noise > 0:
            ranges = np.where(hit, ranges + self.rng.normal(0.0, self.depth_noise, self.n_rays), ranges)
        ranges = np.clip(ranges, s.range_min, s.range_max)
        self._scan_cache = (self._steps, ranges)
        return ranges.copy(), self.angles.copy()

    def obstacle_distance(self) -> tuple[float, float]:
        """The shortest range of the depth scan [m] and its bearing [rad, robot frame].

        With nothing in range the distance is ``range_max`` and the bearing 0 (straight ahead).
        """
        ranges, angles = self.depth_scan()
        i = int(np.argmin(ranges))
        if ranges[i] >= self.map.sensor.range_max:
            return float(self.map.sensor.range_max), 0.0
        return float(ranges[i]), float(angles[i])

    def in_contact(self) -> bool:
        """Whether the robot touched an obstacle, a wall or the moving box in the last physics step."""
        return self._contact_now

    def moving_box(self) -> Box | None:
        """Footprint of the moving obstacle now, or None without one."""
        if not self.moving_obstacle:
            return None
        return self.map.moving_obstacle.box_at(self.time)

    def wheel_velocities(self) -> np.ndarray:
        """Angular speeds (2,) [rad/s] of the left and right wheel joints."""
        states = pb.getJointStates(self._robot, list(self._wheels), physicsClientId=self._client)
        return np.array([s[1] for s in states])

    # --------------------------------------------------------------------------------------------- lifecycle
    def close(self) -> None:
        """Disconnect from pybullet; safe to call twice."""
        if self._client >= 0:
            try:
                pb.disconnect(physicsClientId=self._client)
            except pb.error:
                pass
            self._client = -1
            self._robot = -1

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
