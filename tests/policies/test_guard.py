"""Every policy's obstacle term: on a grid of states beside a box and a wall, no policy commands motion into a
sensed point whose gap to the body is below the guard's margin, nor toward one closer than the robot's radius
faster than the barrier allows (lfd.policies.guard); the depth camera's blind zone stops forward motion."""

import math

import numpy as np
import pytest

from lfd.policies import registry
from lfd.policies.base import Observation
from lfd.policies.guard import Guard, SensedGuard, approach_limit
from lfd.policies.stable import stable_from_mixture
from lfd.studies.new_layouts import LAYOUT_SETTINGS
from lfd.world.maps import load_map
from lfd.world.perception.field import nearest_reading
from lfd.world.perception.tracking import Tracks
from lfd.world.sim import MultiRobotWorld


@pytest.fixture(scope="module")
def models():
    from lfd.bench.control import synthetic_mixture

    m = load_map("task1_lidar")
    mixture = synthetic_mixture(load_map("task1"), 6)
    return m, mixture, stable_from_mixture(mixture, max_iter=40)


def grid_states(m):
    """Poses near the box's lower end and the bottom wall, every heading: gaps 0.005-0.3 m."""
    xs = np.linspace(2.6, 3.9, 8)
    ys = np.linspace(0.19, 1.25, 7)
    th = np.linspace(-math.pi, math.pi, 8, endpoint=False)
    gx, gy, gt = np.meshgrid(xs, ys, th, indexing="ij")
    poses = np.column_stack([gx.ravel(), gy.ravel(), gt.ravel()])
    free = m.clearance(poses[:, :2]) >= m.robot.radius + 0.005
    return poses[free]


def policies(models):
    m, mixture, stable = models
    yield "time", registry.make_policy("time", mixture, m)
    yield "state", registry.make_policy("state", mixture, m)
    yield "stable", registry.make_policy("stable", stable, m)
    for kind, settings in LAYOUT_SETTINGS.items():
        yield f"layout-{kind}", registry.make_policy(kind, mixture, m, settings)


def test_no_policy_commands_motion_into_a_sensed_obstacle(models):
    m = models[0]
    poses = grid_states(m)
    assert len(poses) > 200
    with MultiRobotWorld(m, poses, range(len(poses))) as world:
        scan = world.depth_scan()
        angles = world.angles
    odo = np.column_stack([poses, np.zeros((len(poses), 2))])
    r = m.robot.radius
    guard = Guard(radius=r, sensor=m.sensor)
    ahead = np.cos(angles)[None, :]
    seen = scan < m.sensor.range_max
    for name, policy in policies(models):
        policy.reset(len(poses))
        # t = 1 s into the episode: the time-driven policy's phase and the stable policy's memory are running
        d, bearing = nearest_reading(m, scan, angles)
        v, _ = policy.commands(Observation(1.0, odo, d, bearing, scan=scan, scan_angles=angles))
        approach = v[:, None] * ahead  # how fast the robot's own motion closes on each sensed point [m/s]
        gap = scan - r
        into = seen & (gap <= guard.margin) & (approach > 1e-12)
        assert not into.any(), f"{name}: moves into a point {gap[into].min():.3f} m from its body"
        close = seen & (gap < r)
        allowed = guard.rate * np.maximum(gap - guard.margin, 0.0)
        too_fast = close & (approach > allowed + 1e-9)
        assert not too_fast.any(), f"{name}: closes on a point {gap[too_fast].min():.3f} m off faster than allowed"
        assert v.max() > 0.05, f"{name}: stands still everywhere"  # the law still drives where it is free
    # without the guard the learned laws do drive into what they sense from some of these states
    unguarded = registry.make_policy("state", models[1], m, registry.policy_class("state").Settings(guard=Guard(False)))
    unguarded.reset(len(poses))
    d, bearing = nearest_reading(m, scan, angles)
    v, _ = unguarded.commands(Observation(1.0, odo, d, bearing, scan=scan, scan_angles=angles))
    assert (seen & (scan - r <= guard.margin) & (v[:, None] * ahead > 1e-12)).any()


def test_a_tracked_footprint_is_guarded_too():
    guard = SensedGuard(Guard(radius=0.177))
    guard.reset(2)
    z = np.zeros((2, 1, 2))
    tracks = Tracks(
        np.array([[[2.3, 1.0]], [[2.3, 1.0]]]), z, np.full((2, 1, 2), 0.2), z, z, np.array([[True], [False]])
    )
    odo = np.array([[1.9, 1.0, 0.0, 0.0, 0.0], [1.9, 1.0, 0.0, 0.0, 0.0]])
    v = guard.limit(0.0, np.arange(2), odo, np.full(2, 0.5), tracks=tracks)
    # the footprint's face at x = 2.1 is 0.023 m from the body (below the margin): robot 0 may not drive at it
    assert v[0] == 0.0 and v[1] == 0.5


def test_an_empty_memory_holds_no_points():
    """Empty slots are no points (at the world's origin): a robot there, facing it, that never had a scan, or whose
    only points a later scan saw through, drives as asked."""
    guard = SensedGuard(Guard(radius=0.177))
    guard.reset(1)
    odo = np.array([[0.3, 0.3, -2.3, 0.0, 0.0]])  # 0.25 m from (0, 0), heading at it
    assert guard.limit(1.0, [0], odo, [0.7])[0] == 0.7
    assert np.isinf(guard.nearest(1.0, [0], odo)[0][0]) and guard.idle(0)


def test_blind_readings_stop_forward_motion_and_the_memory_keeps_what_left_the_view():
    m = load_map("task1")  # the depth camera: 57°, nothing nearer than 0.45 m
    g = Guard(radius=m.robot.radius, sensor=m.sensor)
    guard = SensedGuard(g)
    guard.reset(1)
    angles = np.linspace(-m.sensor.fov / 2, m.sensor.fov / 2, m.sensor.n_rays)
    odo = np.array([[2.0, 3.0, 0.0, 0.0, 0.0]])
    blind = np.full((1, len(angles)), m.sensor.range_max)
    blind[0, 30:34] = m.sensor.range_min  # something nearer than 0.45 m straight ahead
    assert guard.limit(0.0, [0], odo, [0.5], blind, angles)[0] == 0.0
    # a wall 0.6 m ahead, seen, then out of view (the robot turned 90°): still guarded when turning back
    guard.reset(1)
    wall = np.full((1, len(angles)), 0.6 / np.cos(angles))
    guard.limit(0.0, [0], odo, [0.5], wall, angles)
    away = odo.copy()
    away[0, 2] = math.pi / 2
    nothing = np.full((1, len(angles)), m.sensor.range_max)
    assert guard.limit(0.1, [0], away, [0.5], nothing, angles)[0] == 0.5
    back = odo.copy()
    back[0, 0] = 2.0 + 0.6 - m.robot.radius - 0.02  # 2 cm from the wall's points, none of them in this scan
    assert guard.limit(0.2, [0], back, [0.5], nothing, angles)[0] == 0.0


def test_readings_the_map_does_not_explain_are_guarded_but_not_remembered():
    """What the static map does not explain may move: the guard stops at it while it is in the scan, and forgets
    it once it left the scan (a point kept where a box was would hold the robot in its wake)."""
    m = load_map("task1")
    guard = SensedGuard(Guard(radius=m.robot.radius, sensor=m.sensor))
    angles = np.linspace(-m.sensor.fov / 2, m.sensor.fov / 2, m.sensor.n_rays)
    odo = np.array([[2.0, 3.0, 0.0, 0.0, 0.0]])
    wall = np.full((1, len(angles)), 0.6 / np.cos(angles))
    nothing = np.full((1, len(angles)), m.sensor.range_max)
    away, back = odo.copy(), odo.copy()
    away[0, 2] = math.pi / 2
    back[0, 0] = 2.0 + 0.6 - m.robot.radius - 0.02  # 2 cm from where the face was
    for unexplained, remembered in ((np.zeros(wall.shape, bool), True), (np.ones(wall.shape, bool), False)):
        guard.reset(1)
        v = guard.limit(0.0, [0], odo, [1.0], wall, angles, unexplained=unexplained)[0]
        assert v == pytest.approx(2.0 * (0.6 - m.robot.radius - 0.03), rel=1e-3)  # in the scan: guarded either way
        guard.limit(0.1, [0], away, [0.5], nothing, angles, unexplained=np.zeros(wall.shape, bool))
        assert (guard.limit(0.2, [0], back, [0.5], nothing, angles)[0] == 0.0) == remembered
    with pytest.raises(ValueError, match=r"^unexplained must be booleans shaped like the scan \(1, 64\)"):
        Observation(0.0, odo, 1.0, 0.0, scan=wall, scan_angles=angles, unexplained=np.ones((1, 3), bool))
    with pytest.raises(ValueError, match=r"^unexplained needs the scan it marks$"):
        Observation(0.0, odo, 1.0, 0.0, unexplained=np.ones((1, 64), bool))


def test_the_barrier_is_the_closed_form_and_settings_are_checked():
    g = Guard(radius=0.2, margin=0.05, rate=2.0)
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 3], [0.0, 0.0, math.pi]])
    points = np.array([[[0.5, 0.0]]] * 3)
    limit = approach_limit(poses, points, np.ones((3, 1), bool), g)
    room = 2.0 * (0.5 - 0.2 - 0.05)
    np.testing.assert_allclose(limit, [room, room / math.cos(math.pi / 3), np.inf])
    with pytest.raises(ValueError, match=r"^Guard.rate must be positive, got 0$"):
        Guard(rate=0)
    with pytest.raises(ValueError, match=r"^Guard.memory_points must be a whole number >= 1, got 0$"):
        Guard(memory_points=0)
