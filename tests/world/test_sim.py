"""The pybullet world: robot model, both drives, depth scan, contacts, noise, determinism, moving obstacle.

Oracles: the closed-form unicycle arc and first-order response for the drives, a slab-method ray/box
intersection of this file and pybullet's own ``rayTestBatch`` for the depth scan, the map's analytic clearance
for contacts.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from lfd.world.drive import DRIVE_TIME_CONSTANT, wheel_speeds
from lfd.world.maps import load_map
from lfd.world.sim import DRIVES, WHEEL_JOINTS, World


@pytest.fixture(scope="module")
def task1():
    return load_map("task1")


@pytest.fixture(scope="module", params=DRIVES)
def world(task1, request):
    with World(task1, drive=request.param) as w:
        yield w


def unicycle(pose, v, omega, t):
    """Exact pose after driving at constant (v, omega) for t seconds."""
    x, y, th = pose
    if abs(omega) < 1e-12:
        return np.array([x + v * t * math.cos(th), y + v * t * math.sin(th), th])
    th1 = th + omega * t
    return np.array(
        [x + v / omega * (math.sin(th1) - math.sin(th)), y - v / omega * (math.cos(th1) - math.cos(th)), th1]
    )


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def ray_box_oracle(origin, directions, boxes, range_max):
    """Distance along each unit direction (n, 2) from origin (2,) to the first of the axis-aligned boxes."""
    best = np.full(len(directions), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for b in boxes:
            inv = 1.0 / directions
            t1 = (np.array([b.xmin, b.ymin]) - origin) * inv
            t2 = (np.array([b.xmax, b.ymax]) - origin) * inv
            t_near = np.nanmax(np.minimum(t1, t2), axis=1)
            t_far = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (t_far >= t_near) & (t_far > 0)
            best = np.where(hit & (t_near > 0), np.minimum(best, t_near), best)
    return np.minimum(best, range_max)


def test_robot_model_must_match_the_map_and_name_its_wheels(task1, tmp_path):
    from lfd.world.sim import URDF_PATH

    bigger = dataclasses.replace(task1, robot=dataclasses.replace(task1.robot, radius=0.2))
    with pytest.raises(ValueError, match="radius"):
        World(bigger, drive="wheels")
    wider = dataclasses.replace(task1, robot=dataclasses.replace(task1.robot, wheel_separation=0.3))
    with pytest.raises(ValueError, match="wheel_separation"):
        World(wider, drive="wheels")
    renamed = tmp_path / "robot.urdf"
    renamed.write_text(URDF_PATH.read_text().replace(WHEEL_JOINTS[0], "left_wheel_hinge"))
    with pytest.raises(ValueError, match=f"no joint named '{WHEEL_JOINTS[0]}'"):
        World(task1, urdf=renamed, drive="wheels")
    with pytest.raises(ValueError, match="drive must be one of 'velocity', 'wheels', got 'tracks'"):
        World(task1, drive="tracks")
    # the velocity drive's body is built from the map's robot: a bigger robot touches the wall sooner
    for m in (task1, bigger):
        with World(m, drive="velocity") as w:
            w.reset([0.3, 3.0, math.pi])
            while not w.had_contact:
                w.step(0.1, 0.0)
            assert w.pose()[0] == pytest.approx(m.robot.radius, abs=0.006)


def test_wheel_speeds_invert_the_differential_drive():
    left, right = wheel_speeds(0.4, 1.2, 0.035, 0.23)
    assert math.isclose(0.035 * (left + right) / 2, 0.4)
    assert math.isclose(0.035 * (right - left) / 0.23, 1.2)


@pytest.mark.parametrize("v, omega", [(0.4, 0.0), (0.3, 0.8), (0.0, 1.5), (0.5, -0.6)])
def test_drive_follows_the_unicycle_arc(world, v, omega):
    world.reset([1.5, 3.0, 0.3])
    for _ in range(10):  # let the wheels spin up (a few physics steps) before comparing
        world.step(v, omega)
    start = world.pose()
    n = 40  # 2 s
    for _ in range(n):
        world.step(v, omega)
    expected = unicycle(start, v, omega, n * world.command_period)
    pose = world.pose()
    assert np.hypot(*(pose[:2] - expected[:2])) < 0.015
    assert abs(wrap(pose[2] - expected[2])) < 0.01 + 0.005 * abs(omega) * n * world.command_period
    odom = world.odometry()
    np.testing.assert_allclose(odom[:3], pose)
    assert abs(odom[3] - v) < 0.01 and abs(odom[4] - omega) < 0.01
    assert not world.had_contact
    if world.drive == "velocity":  # exact arcs once the response has settled (12.5 time constants)
        assert np.hypot(*(pose[:2] - expected[:2])) < 1e-4 and abs(wrap(pose[2] - expected[2])) < 1e-5


def test_velocity_drive_is_a_first_order_response(task1):
    """From rest, v(t) = v_c (1 - exp(-t / tau)) at every physics step, and the path is the integral of the arcs."""
    with World(task1, drive="velocity") as w:
        w.reset([1.0, 3.0, 0.0])
        t, v = [], []
        for _ in range(4):
            w.step(0.5, 1.0)
            t.append(w.time)
            v.append(w.odometry()[3:])
        expected = np.outer(1 - np.exp(-np.array(t) / DRIVE_TIME_CONSTANT), [0.5, 1.0])
        np.testing.assert_allclose(v, expected, rtol=1e-12)
        # the heading is the sum of the per-step turns omega_k dt
        steps = np.arange(1, int(round(t[-1] / task1.time_step)) + 1) * task1.time_step
        turn = np.sum(1.0 * (1 - np.exp(-steps / DRIVE_TIME_CONSTANT)) * task1.time_step)
        assert w.pose()[2] == pytest.approx(turn, rel=1e-12)


def test_the_two_drives_agree(task1):
    """The velocity drive stands in for the wheeled multibody: on the same commands (smooth random drives of 6 s,
    v 0.1-0.4 m/s, turns up to 2 rad/s, ~1.5 m, nothing touched) the two stay within 5 cm and 0.06 rad of each
    other all the way (4 such drives, tau 0.04 s: worst 4.0 cm, 0.042 rad)."""
    for seed in (0, 2):
        rng = np.random.default_rng(seed)
        n = 120
        knots = np.column_stack([rng.uniform(0.1, 0.4, 7), rng.uniform(-2.0, 2.0, 7)])
        commands = np.column_stack([np.interp(np.arange(n), np.linspace(0, n, 7), knots[:, i]) for i in range(2)])
        poses = {}
        for drive in DRIVES:
            with World(task1, drive=drive) as w:
                w.reset([1.5, 3.0, 0.0])
                poses[drive] = np.array([(w.step(*c), w.pose())[1] for c in commands])
                assert not w.had_contact
        gap = poses["velocity"] - poses["wheels"]
        assert np.hypot(gap[:, 0], gap[:, 1]).max() < 0.05
        assert np.abs(wrap(gap[:, 2])).max() < 0.06


def test_commands_are_clipped_to_the_robot_limits(world, task1):
    world.reset([3.0 - 1.2, 3.0, 0.0])
    applied = [world.step(5.0, 10.0) for _ in range(20)]
    assert applied[-1] == (task1.robot.v_max, task1.robot.omega_max)
    _, _, _, v, omega = world.odometry()
    assert abs(v - task1.robot.v_max) < 0.02 and abs(omega - task1.robot.omega_max) < 0.05
    assert world.step(-5.0, -10.0) == (-task1.robot.v_max, -task1.robot.omega_max)
    with pytest.raises(ValueError, match="finite"):
        world.step(float("nan"), 0.0)


def test_clock_advances_one_command_period_per_step(world, task1):
    world.reset([1.0, 3.0, 0.0])
    for _ in range(7):
        world.step(0.0, 0.0)
    assert world.steps_per_command * task1.time_step == pytest.approx(1 / task1.command_rate)
    assert world.time == pytest.approx(7 / task1.command_rate)
    world.reset([1.0, 3.0, 0.0])
    assert world.time == 0.0


@pytest.mark.parametrize("pose", [(1.0, 3.0, 0.0), (2.0, 0.6, 0.7), (4.6, 5.0, -2.5), (0.3, 3.0, math.pi)])
def test_depth_scan_matches_ray_box_geometry(world, task1, pose):
    world.reset(pose)
    ranges, angles = world.depth_scan()
    assert ranges.shape == angles.shape == (task1.sensor.n_rays,)
    np.testing.assert_allclose(angles[[0, -1]], [-task1.sensor.fov / 2, task1.sensor.fov / 2])
    d = np.column_stack([np.cos(pose[2] + angles), np.sin(pose[2] + angles)])
    expected = ray_box_oracle(np.array(pose[:2]), d, task1.boxes + task1.walls, task1.sensor.range_max)
    expected = np.clip(expected, task1.sensor.range_min, task1.sensor.range_max)
    np.testing.assert_allclose(ranges, expected, atol=2e-3)
    dist, bearing = world.obstacle_distance()
    assert dist == pytest.approx(ranges.min())
    assert bearing == pytest.approx(angles[np.argmin(ranges)])


def test_full_circle_scan_and_ray_count(task1):
    with World(task1, full_circle=True, n_rays=72) as w:
        pose = (1.0, 2.0, 0.4)
        w.reset(pose)
        ranges, angles = w.depth_scan()
        assert ranges.shape == (72,)
        np.testing.assert_allclose(np.diff(angles), 2 * np.pi / 72)
        d = np.column_stack([np.cos(pose[2] + angles), np.sin(pose[2] + angles)])
        expected = np.clip(ray_box_oracle(np.array(pose[:2]), d, task1.boxes + task1.walls, 4.0), 0.45, 4.0)
        np.testing.assert_allclose(ranges, expected, atol=2e-3)
        # the nearest wall is the left one, 1.0 m away, straight behind-left of the heading
        dist, bearing = w.obstacle_distance()
        assert dist == pytest.approx(1.0, abs=0.02)
        assert abs(wrap(pose[2] + bearing - math.pi)) <= np.pi / 72 + 1e-9


@pytest.mark.parametrize("task", ["task1", "task2"])
def test_depth_scan_is_what_pybullet_ray_casts_see(task):
    """The analytic scan against pybullet's own rayTestBatch on the same scene (walls, boxes, the moving box where
    pybullet has it), 300 random free poses x 64 rays: the same hits, ranges equal to 1e-6 m except on rays that
    graze a box (pybullet's convex ray cast reports hits up to ~1 mm outside a face or corner; there the hit point
    of either lies within 2 mm of the other's box outline)."""
    import pybullet as pb

    from lfd.world import scan, sim

    m = load_map(task)
    rng = np.random.default_rng(0)
    with sim.MultiRobotWorld(m, [[1.0, 2.5, 0.0]], [0], moving_obstacle=True) as w:
        for _ in range(int(round((m.moving_obstacle.t_start + 2.0) * m.command_rate))):
            w.step(0.0, 0.0)
        boxes = m.boxes + m.walls + (w.moving_box(),)
        poses = rng.uniform([0, 0, -np.pi], [*m.arena_size, np.pi], (3000, 3))
        poses = poses[m.clearance(poses[:, :2], boxes=boxes[: len(m.boxes)] + boxes[-1:]) > m.robot.radius + 0.01][:300]
        ours, hit = scan.cast_rays(m, w._scan_boxes_now(), poses, w._cos_sin)
        # the segments the scan stands for, cast by pybullet
        world_angle = poses[:, 2:] + w.angles
        u = np.stack([np.cos(world_angle), np.sin(world_angle)], axis=-1)
        r0, r1 = m.robot.radius + scan.RAY_START_CLEARANCE, m.sensor.range_max
        z = np.full(u.shape[:2] + (1,), m.sensor.height)
        a = np.concatenate([poses[:, None, :2] + r0 * u, z], axis=-1).reshape(-1, 3)
        b = np.concatenate([poses[:, None, :2] + r1 * u, z], axis=-1).reshape(-1, 3)
        res = [
            r
            for i in range(0, len(a), 4096)
            for r in pb.rayTestBatch(
                a[i : i + 4096],
                b[i : i + 4096],
                numThreads=1,
                collisionFilterMask=sim._OBSTACLES,
                physicsClientId=w._client,
            )
        ]
    pb_hit = np.array([r[0] >= 0 for r in res]).reshape(hit.shape)
    pb_range = np.where(pb_hit, r0 + np.array([r[2] for r in res]).reshape(hit.shape) * (r1 - r0), r1)
    assert hit.sum() > 0.8 * hit.size
    differ = np.abs(pb_range - ours) > 1e-6
    assert differ.mean() < 0.005
    ours_xy = poses[:, None, :2] + ours[..., None] * u
    pb_xy = np.array([r[3][:2] for r in res]).reshape(hit.shape + (2,))
    outline = np.min([np.abs(bx.signed_distance(pb_xy[differ & pb_hit])) for bx in boxes], axis=0)
    assert outline.max() < 2e-3
    outline = np.min([np.abs(bx.signed_distance(ours_xy[differ & hit])) for bx in boxes], axis=0)
    assert outline.max() < 1e-9


def test_contact_is_detected_when_driving_into_a_wall(world, task1):
    world.reset([0.6, 3.0, math.pi])
    clearance = []
    while not world.in_contact() and world.time < 5.0:
        world.step(0.3, 0.0)
        clearance.append(task1.clearance(world.pose()[None, :2])[0] - task1.robot.radius)
    assert world.in_contact() and world.had_contact and world.contact_steps >= 1
    # contact comes when the footprint reaches the wall, not before
    assert abs(clearance[-1]) < 0.01 and min(clearance[:-1]) > -0.01
    world.reset([0.6, 3.0, 0.0])
    for _ in range(20):
        world.step(0.3, 0.0)
    assert not world.had_contact and world.contact_steps == 0


def test_reset_refuses_impossible_starts(world):
    with pytest.raises(ValueError, match="inside an obstacle"):
        world.reset([3.2, 3.0, 0.0])
    with pytest.raises(ValueError, match="inside an obstacle"):
        world.reset([2.9, 3.0, 0.0])  # 0.1 m from the box: the robot's footprint overlaps it
    with pytest.raises(ValueError, match="outside the arena"):
        world.reset([-1.0, 3.0, 0.0])
    with pytest.raises(ValueError, match="outside the arena"):
        world.reset([0.1, 3.0, 0.0])
    with pytest.raises(ValueError, match="three finite numbers"):
        world.reset([1.0, float("nan"), 0.0])


def run_commands(world, seed):
    world.reset([1.0, 3.0, 0.2], seed=seed)
    out = []
    for k in range(30):
        world.step(0.4, 0.5 * math.sin(k / 5))
        if k % 2 == 0:
            out.append(np.concatenate([world.odometry(), world.depth_scan()[0]]))
    return np.array(out)


def test_same_seed_same_run_bit_for_bit(task1):
    with (
        World(task1, odometry_noise=0.02, depth_noise=0.01) as a,
        World(task1, odometry_noise=0.02, depth_noise=0.01) as b,
    ):
        first = run_commands(a, seed=3)
        run_commands(a, seed=4)
        # a second world, and the first one after other runs, give the same bits
        np.testing.assert_array_equal(run_commands(b, seed=3), first)
        np.testing.assert_array_equal(run_commands(a, seed=3), first)
        assert not np.array_equal(run_commands(a, seed=5), first)


def test_odometry_noise_has_the_requested_spread(task1):
    with World(task1, seed=1, odometry_noise=0.05) as w:
        w.reset([1.0, 3.0, 0.0])
        w.step(0.0, 0.0)
        readings = np.array([w.odometry() for _ in range(2000)])
    # the robot stands still: v and omega are pure noise, the pose is the true one
    assert np.std(readings[:, 3]) == pytest.approx(0.05, rel=0.1)
    assert np.std(readings[:, 4]) == pytest.approx(0.05, rel=0.1)
    assert np.ptp(readings[:, :3], axis=0).max() == 0.0


def test_moving_obstacle_moves_on_schedule_and_is_sensed(task1):
    mo = task1.moving_obstacle
    with World(task1, moving_obstacle=True) as w:
        # robot above the box, looking down at its top face
        w.reset([mo.start[0], mo.start[1] + 1.5, -math.pi / 2])
        assert w.moving_box() == mo.box_at(0.0)
        d0, _ = w.obstacle_distance()
        assert d0 == pytest.approx(1.5 - mo.size[1] / 2, abs=2e-3)
        n = int(round((mo.t_start + 2.0) * task1.command_rate))
        for _ in range(n):
            w.step(0.0, 0.0)
        box = w.moving_box()
        assert box == mo.box_at(w.time)
        moved = 2.0 * mo.velocity[1]
        d1, _ = w.obstacle_distance()
        assert d1 == pytest.approx(d0 - moved, abs=5e-3)
        assert not w.had_contact
    with World(task1) as w:
        assert w.moving_box() is None
    no_box = dataclasses.replace(task1, moving_obstacle=None)
    with pytest.raises(ValueError, match="no moving_obstacle"):
        World(no_box, moving_obstacle=True)


# ------------------------------------------------------------------------------------------------ many robots
def drive(world_or_starts, task1, commands, idx=None, moving=False, drive=None):
    """Poses (steps, n, 3) of robots from ``starts`` driven by ``commands`` (steps, n, 2) in one world."""
    from lfd.world.sim import MultiRobotWorld

    starts = np.asarray(world_or_starts)
    with MultiRobotWorld(task1, starts, range(len(starts)), moving_obstacle=moving, drive=drive) as w:
        out = []
        for c in commands:
            w.step(c[:, 0], c[:, 1])
            out.append(w.poses())
        return np.array(out), w.contact_steps


@pytest.mark.parametrize("drive_model", DRIVES)
def test_robots_in_one_world_move_bit_for_bit_as_alone(task1, drive_model):
    """Physics of robots sharing a world, with the moving box, equals each robot's physics alone (and a World's),
    bit for bit, even for robots standing on top of each other."""
    rng = np.random.default_rng(4)
    # three overlapping robots driving about, one driving into the bottom wall, one standing in the box's way
    starts = np.array([[1.0, 3.0, 0.2], [1.0, 3.0, 0.2], [1.05, 3.02, -0.4], [2.0, 0.6, -np.pi / 2], [4.2, 1.2, 1.6]])
    n = 120
    commands = np.column_stack([rng.uniform(0, 0.7, n), rng.uniform(-2, 2, n)])
    commands = np.repeat(commands[:, None, :], len(starts), axis=1) * rng.uniform(0.5, 1.0, (1, len(starts), 1))
    commands[:, 3] = (0.3, 0.0)
    commands[:, 4] = (0.0, 0.0)
    together, contacts = drive(starts, task1, commands, moving=True, drive=drive_model)
    for i, start in enumerate(starts):
        alone, alone_contacts = drive(start[None], task1, commands[:, i : i + 1], moving=True, drive=drive_model)
        np.testing.assert_array_equal(together[:, i], alone[:, 0])
        assert contacts[i] == alone_contacts[0]
    with World(task1, moving_obstacle=True, drive=drive_model) as w:
        w.reset(starts[4])
        single = np.array([(w.step(*c), w.pose())[1] for c in commands[:, 4]])
    np.testing.assert_array_equal(together[:, 4], single)
    assert contacts[3] > 0 and contacts[4] > 0 and contacts[0] == 0  # walls and the moving box are still hit


def test_robots_do_not_see_or_touch_each_other(task1):
    from lfd.world.sim import MultiRobotWorld

    # the second robot stands 0.6 m straight ahead of the first, inside its field of view
    starts = np.array([[1.0, 3.0, 0.0], [1.6, 3.0, 0.0], [1.0, 3.0, 0.0]])
    with MultiRobotWorld(task1, starts, [0, 1, 2]) as w, World(task1) as alone:
        alone.reset(starts[0])
        scans = w.depth_scan()
        np.testing.assert_array_equal(scans[0], alone.depth_scan()[0])
        np.testing.assert_array_equal(scans[0], scans[2])
        assert scans[0].min() > 1.5  # the box at x = 3.0 m, not the robot at 0.6 m
        for _ in range(20):  # drive the first robot through the second
            w.step([0.5, 0.0, 0.0], [0.0, 0.0, 0.0])
        assert not w.had_contact.any()
        assert w.poses()[0, 0] > 1.4
        w.retire(np.array([True, False, False]))
        np.testing.assert_array_equal(w.active, [1, 2])
        assert w.poses().shape == (2, 3) and w.depth_scan().shape == (2, task1.sensor.n_rays)
        with pytest.raises(ValueError, match="start 1: .*inside an obstacle"):
            w.reset([[1.0, 3.0, 0.0], [3.2, 3.0, 0.0]], [0, 1])


def test_each_robot_draws_its_own_noise(task1):
    """A robot's noisy readings depend on its seed only, not on the robots beside it."""
    from lfd.world.sim import MultiRobotWorld

    starts = np.array([[1.0, 3.0, 0.0], [2.0, 0.6, 0.5]])
    kw = dict(odometry_noise=0.05, depth_noise=0.05)
    with MultiRobotWorld(task1, starts, [7, 8], **kw) as both, MultiRobotWorld(task1, starts[1:], [8], **kw) as one:
        for _ in range(3):
            both.step([0.3, 0.3], [0.1, 0.1])
            one.step([0.3], [0.1])
            np.testing.assert_array_equal(both.odometry()[1], one.odometry()[0])
            np.testing.assert_array_equal(both.depth_scan()[1], one.depth_scan()[0])


def test_noise_per_robot(task1):
    """Robots with and without noise in one world read exactly what each reads in a world of its own setting."""
    from lfd.world.sim import MultiRobotWorld

    starts = np.array([[1.0, 3.0, 0.0], [2.0, 0.6, 0.5], [1.5, 4.0, 0.2]])
    odo, depth = [0.05, 0.0, 0.02], [0.0, 0.0, 0.05]
    with MultiRobotWorld(task1, starts, [7, 8, 9], odometry_noise=odo, depth_noise=depth) as mixed:
        alone = [
            MultiRobotWorld(task1, starts[i : i + 1], [7 + i], odometry_noise=odo[i], depth_noise=depth[i])
            for i in range(3)
        ]
        try:
            for _ in range(3):
                mixed.step([0.3] * 3, [0.1] * 3)
                for w in alone:
                    w.step([0.3], [0.1])
                odometry, scans = mixed.odometry(), mixed.depth_scan()
                for i, w in enumerate(alone):
                    np.testing.assert_array_equal(odometry[i], w.odometry()[0])
                    np.testing.assert_array_equal(scans[i], w.depth_scan()[0])
            # same commands from rest, so the same true speed: only the noisy robots read another
            assert odometry[0, 3] != odometry[1, 3] and odometry[2, 3] != odometry[1, 3]
        finally:
            for w in alone:
                w.close()
        np.testing.assert_array_equal(mixed.odometry_noise, odo)
        with pytest.raises(ValueError, match=r"depth_noise must be one standard deviation or one per start \(2\)"):
            mixed.reset(starts[:2], [1, 2], odometry_noise=0.0)
        with pytest.raises(ValueError, match="odometry_noise must be a finite non-negative .* -0.1 \\(start 1\\)"):
            mixed.reset(starts[:2], [1, 2], odometry_noise=[0.0, -0.1], depth_noise=0.0)
