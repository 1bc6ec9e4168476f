"""lfd.policies.stable: the stable field drives a kinematic unicycle to the goal; the sensed obstacle's speed."""

import math

import numpy as np
import pytest
from synthetic import TASKS, make_demos

from lfd.pipeline.stages import fit_stable_from_demos
from lfd.policies.base import Observation
from lfd.policies.stable import StablePolicy, StableSettings
from lfd.policies.unicycle import integrate_unicycle


@pytest.fixture(scope="module")
def task1_model():
    return fit_stable_from_demos(
        make_demos(1, n_demos=4), 4, lyapunov="identity", max_iter=80, preprocess={"n_samples": 100}
    )


def drive(policy, start, steps=1200, dt=0.05, sense=None):
    pose = np.array(start, float)
    policy.reset(pose)
    v = w = 0.0
    for k in range(steps):
        d, b = sense(k * dt, pose) if sense else (np.inf, 0.0)
        v, w = policy.command(k * dt, np.array([*pose, v, w]), d, b)
        pose = integrate_unicycle(pose, [v], [w], dt)[-1]
        if np.hypot(*(pose[:2] - policy.goal)) < 0.15:
            return pose, k
    return pose, None


def test_stable_field_is_goal_relative_and_drives_the_unicycle_home(task1_model):
    goal = np.array(TASKS[1]["goal"])
    assert np.allclose(task1_model.target_, 0.0)
    policy = StablePolicy(task1_model, goal)
    rng = np.random.default_rng(0)
    for start in np.column_stack([rng.uniform(0.5, 2.5, 4), rng.uniform(2, 4, 4), rng.uniform(-0.7, 0.7, 4)]):
        _, k = drive(policy, start)
        assert k is not None, start
    # any goal: the same field translated
    policy = StablePolicy(task1_model, goal + [0.5, -1.0])
    assert drive(policy, (1.0, 1.0, 0.0))[1] is not None


def test_obstacle_speed_from_successive_ranges(task1_model):
    # A wall ahead (+x) approaches a robot standing still at 0.4 m/s: the range falls by 0.04 m per 0.1 s scan
    # (with the estimate switched on: by default sensed surfaces are static and moving ones come from tracks).
    policy = StablePolicy(task1_model, (5.0, 3.0), StableSettings(memory=0.0, max_obstacle_speed=0.5))
    speeds = []
    for k in range(10):
        t = 0.1 * k
        policy.command(t, np.array([1.0, 3.0, 0.0, 0.0, 0.0]), 2.0 - 0.4 * t, 0.0)
        speeds.append(policy.last_["obstacle_speed"])
    assert speeds[-1] == pytest.approx(0.4)
    # a range jump (another face became the nearest) gives no speed
    policy.command(1.0, np.array([1.0, 3.0, 0.0, 0.0, 0.0]), 0.9, 0.0)
    assert policy.last_["obstacle_speed"] == 0.0


def test_sensed_wall_ahead_stops_the_approach(task1_model):
    # Facing a wall 0.45 m ahead (Γ = 1) the commanded planar velocity has no component toward it.
    policy = StablePolicy(task1_model, (5.0, 3.0), StableSettings(safe_distance=0.45))
    policy.command(0.0, np.array([2.0, 3.0, 0.0, 0.0, 0.0]), 0.45, 0.0)
    assert policy.last_["modulated"] and policy.last_["u"][0] <= 1e-12
    with pytest.raises(ValueError, match=r"^StableSettings.safe_distance must be a positive number, got 0.0$"):
        StableSettings(safe_distance=0.0)
    with pytest.raises(ValueError, match=r"^StableSettings.memory_points must be a whole number >= 1, got 2.5$"):
        StableSettings(memory_points=2.5)
    with pytest.raises(ValueError, match=r"^StableSettings.side_angle must be in \[0, pi/2\) rad"):
        StableSettings(side_angle=2.0)
    with pytest.raises(ValueError, match="StableDS"):
        StablePolicy(object(), (5.0, 3.0))


def test_a_fitted_mixture_is_distilled_into_a_stable_field_that_drives_home(tmp_path):
    """``lfd fit``'s time-driven mixture is what ``--policy stable`` gets: the distilled field is Lyapunov-stable
    (every constraint holds), follows the GMR path's direction, and drives the unicycle home from anywhere."""
    from lfd import pipeline
    from lfd.models.gmr import GMR
    from lfd.policies.stable import stable_from_mixture

    demos = make_demos(1, n_demos=4)
    mixture = pipeline.fit_from_demos(demos, 4).mixture
    model = stable_from_mixture(mixture, max_iter=80)
    assert model.n_components == 4 and np.allclose(model.target_, 0.0)
    assert min(c["slack"] for c in model.constraints().values()) >= -1e-12
    grid = np.stack(np.meshgrid(np.linspace(-5, 5, 41), np.linspace(-5, 5, 41)), -1).reshape(-1, 2)
    grid = grid[np.linalg.norm(grid, axis=1) > 1e-9]
    assert np.all(model.lyapunov_derivative(grid) < 0)
    path = GMR(mixture, "t", ("goal_delta", "velocity")).predict_mean(
        np.linspace(0, mixture.info["duration"], 50)[:, None]
    )
    field = model.predict(-path[:, :2])
    speed = np.linalg.norm(field, axis=1) * np.linalg.norm(path[:, 2:], axis=1)
    cosine = np.sum(field * path[:, 2:], axis=1) / speed
    assert np.median(cosine) > 0.9
    goal = np.array(TASKS[1]["goal"])
    policy = StablePolicy(model, goal)
    for start in ([0.5, 4.0, 0.0], [2.5, 1.0, 1.5], [4.5, 4.5, -2.0]):
        assert drive(policy, start)[1] is not None, start
    with pytest.raises(ValueError, match="goal_delta"):
        stable_from_mixture(mixture.marginal(["t", "position", "velocity"]))


def test_known_moving_box_is_gone_round_and_its_sensed_face_is_not_remembered(task1_model):
    """With the map's moving box known, a robot heading at it never comes inside the box distance (the box moving
    toward it), and scan points on the box are not kept as walls (the box's footprint modulates instead)."""
    from lfd.world.maps import MovingObstacle

    box = MovingObstacle(size=(0.4, 0.4), start=(3.0, 1.6), velocity=(0.0, 0.25), t_start=0.0, t_end=8.0)
    policy = StablePolicy(task1_model, (5.0, 3.0), StableSettings(moving_distance=0.5, memory=2.0), moving_obstacle=box)
    pose = np.array([1.5, 3.0, 0.0])
    policy.reset(pose)
    v = w = 0.0
    gaps = []
    for k in range(600):
        t = 0.05 * k
        b = box.box_at(t)
        # a 360° "scan" of the box alone: nearest point on its footprint
        near = np.clip(pose[:2], [b.xmin, b.ymin], [b.xmax, b.ymax])
        d = float(np.hypot(*(pose[:2] - near)))
        bearing = math.atan2(near[1] - pose[1], near[0] - pose[0]) - pose[2]
        v, w = policy.command(t, np.array([*pose, v, w]), d, bearing)
        gaps.append(d)
        pose = integrate_unicycle(pose, [v], [w], 0.05)[-1]
        if np.hypot(*(pose[:2] - policy.goal)) < 0.15:
            break
    assert np.hypot(*(pose[:2] - policy.goal)) < 0.15
    assert min(gaps) > 0.177 and len(policy.remembered_points()) == 0


def test_unicycle_never_drives_into_the_wall_it_turns_away_from(task1_model):
    """Facing a wall at Γ = 1 the field is tangential, and v is capped so the heading's own approach is nil."""
    policy = StablePolicy(task1_model, (5.0, 3.0), StableSettings(safe_distance=0.45))
    # wall straight ahead (+x), heading 30° to the left of the wall normal: the unicycle would drive on
    v, _ = policy.command(0.0, np.array([2.0, 3.0, 0.5, 0.0, 0.0]), 0.45, -0.5)
    assert policy.last_["modulated"] and v <= 1e-12
    # far from the wall it drives
    policy.reset()
    assert policy.command(0.0, np.array([2.0, 3.0, 0.0, 0.0, 0.0]), 3.5, 0.0)[0] > 0


def test_map_boxes_mounted_on_the_border_take_their_reference_point_there():
    from lfd.policies.stable import reference_point
    from lfd.world.maps import Box, load_map

    m = load_map("task2")
    a, b = m.boxes
    np.testing.assert_allclose(reference_point(a, m.arena_size), [2.75, 6.0])  # hangs from the top wall
    np.testing.assert_allclose(reference_point(b, m.arena_size), [4.25, 0.0])  # stands on the bottom wall
    np.testing.assert_allclose(reference_point(Box(1, 2, 1, 2), m.arena_size), [1.5, 1.5])
    # a flow pushing straight into box A's left face, high or low, is sent down to the open end; its approach is
    # scaled by λ_n = 1 − 1/Γ (Γ = 0.4 m / 0.35 m)
    model = _ConstantField([1.0, 0.0])
    policy = StablePolicy.for_map(model, m, StableSettings(box_distance=0.35), obstacles="map")
    for y in (2.0, 4.5, 5.5):
        policy.command(0.0, np.array([2.1, y, 0.0, 0.0, 0.0]))
        assert policy.last_["modulated"] and policy.last_["u"][1] < 0
        assert policy.last_["u"][0] == pytest.approx(1 - 0.35 / 0.4)
    with pytest.raises(ValueError, match="obstacles"):
        StablePolicy.for_map(model, m, obstacles="psychic")


class _ConstantField:
    """A stand-in field of one constant velocity (the policy only calls ``predict_one``)."""

    n_features_in_ = 2

    def __init__(self, u):
        self.u = np.asarray(u, float)

    def predict(self, X):
        return np.tile(self.u, (len(np.atleast_2d(X)), 1))

    def predict_one(self, x):
        return self.u


# --------------------------------------------------------------------------------------------------------------
# Task 2 with the scan alone: the side to pass a sensed face, on a field fitted to recorded demonstrations


@pytest.fixture(scope="module")
def task2_field():
    """A stable field distilled from ``lfd fit``'s mixture of 10 recorded task-2 demonstrations (few samples and
    iterations to keep it quick). Beside box A's left face it flows into the face: the demonstrations went down
    round its lower end, the field's linear pieces go straight on toward the goal."""
    from lfd.data.sources import sim
    from lfd.pipeline.stages import fit_from_demos
    from lfd.policies.stable import stable_from_mixture
    from lfd.world.maps import load_map

    m = load_map("task2")
    mixture = fit_from_demos(sim.record(m, 10, 0), 10, n_samples=60).mixture
    return m, stable_from_mixture(mixture, max_iter=60)


def beside_box_a(m, policy, d, y):
    """One command for fresh robots at (2.5 − d, y) facing box A's left face, which the scan sees straight ahead."""
    n = len(y)
    odometry = np.column_stack([2.5 - d, y, np.zeros((n, 3))])
    policy.reset(n)
    v, w = policy.commands(Observation(0.0, odometry, d, 0.0))
    return v, w, policy.last_


def test_beside_a_sensed_face_the_field_goes_round_the_end_the_demonstrations_took_and_never_into_it(task2_field):
    m, model = task2_field
    assert model.reference_path_.shape == (200, 2)
    d, y = (a.ravel() for a in np.meshgrid(np.linspace(0.45, 1.3, 18), np.linspace(1.6, 5.2, 37)))
    policy = StablePolicy.for_map(model, m)
    _, _, info = beside_box_a(m, policy, d, y)
    u, f, gamma = info["u"], info["field"], d / policy.settings.safe_distance
    # never into the face (normal (−1, 0)): the approach is λ_n = 1 − 1/Γ of the field's, nil on the margin
    approach = f[:, 0]
    np.testing.assert_allclose(u[:, 0], np.where(approach > 0, (1 - 1 / gamma) * approach, approach), atol=1e-12)
    assert np.all(u[gamma == 1.0, 0] <= 1e-12)
    # along the face it goes down, toward the gap the demonstrations used, wherever the side is in full force
    # (a reading at the minimum range is blind: its point is a guess, whose reference does not lean)
    assert np.all(info["side"] == 1.0)
    sure = d > m.sensor.range_min
    full = gamma <= 2.0
    assert np.all(u[full, 1] <= 1e-12) and np.all(u[full & sure & (approach > 0), 1] < 0)
    # without the path (the symmetric modulation) the same field climbs the face in places, into the dead end
    symmetric = StablePolicy.for_map(model, m, path=False)
    u0 = beside_box_a(m, symmetric, d, y)[2]["u"]
    assert np.any(u0[full, 1] > 0.05)
    # with the map's boxes known (--obstacles map, nothing sensed) the same: down along the face, never into it
    mapped = StablePolicy.for_map(model, m, obstacles="map")
    mapped.reset(len(d))
    mapped.commands(Observation(0.0, np.column_stack([2.5 - d, y, np.zeros((len(d), 3))])))
    info_m = mapped.last_
    um, fm, gm = info_m["u"], info_m["field"][:, 0], d / mapped.settings.box_distance
    np.testing.assert_allclose(
        um[:, 0], np.where((fm > 0) & (gm < 1 + mapped.settings.cutoff), (1 - 1 / gm) * fm, fm), atol=1e-12
    )
    assert np.all(um[d <= 0.9, 1] <= 1e-12)
    # high up beside the face the straight-line nearest path point is the path's climb behind box A; the
    # robot's place on the path (tracked from the path's start) still says down
    path = model.reference_path_ + m.goal
    high = np.array([[2.0, y_, 0.0, 0.0, 0.0] for y_ in (4.6, 5.0, 5.4)])
    assert np.all(path[np.argmin(np.hypot(*(path[None] - high[:, None, :2]).T), axis=0), 0] > 3.0)
    assert np.all(beside_box_a(m, policy, np.full(3, 0.5), high[:, 1])[2]["side"] == 1.0)


def test_a_start_that_failed_beside_the_face_now_reaches_the_goal(task2_field):
    """Closed loop in pybullet, scan alone: from beside box A's upper half the symmetric modulation follows the
    field up the face into the dead end under the top wall and touches it (before the simulator's velocity
    drive, from lower starts, it stopped at the face); with the side from the learned path the robot goes down
    round the lower end of box A and on to the goal."""
    from lfd.evaluation.rollout import run_rollout

    m, model = task2_field
    start = [2.0, 4.2, 0.0]
    # 30 s: the side from the path reaches the goal in 25 s; without it the robot is in the dead end by then
    with_path = run_rollout(m, StablePolicy.for_map(model, m), start, reference=False, time_limit=30.0)
    assert with_path.outcome == "goal"
    symmetric = run_rollout(
        m,
        StablePolicy.for_map(model, m, path=False),
        start,
        reference=False,
        time_limit=30.0,
    )
    assert symmetric.outcome != "goal" and symmetric.column("x").max() < 2.5
    assert symmetric.column("y").max() > 5.0


def test_many_robots_at_once_are_each_robot_alone_bit_for_bit(task2_field):
    """``commands`` for n robots, some leaving early, equals n one-robot ``command`` calls bit for bit (v, ω, u),
    through the scan memory, blind readings, the side rule and the map's moving box."""
    import copy

    from lfd.policies.unicycle import unicycle_step

    m, model = task2_field
    policy = StablePolicy.for_map(model, m, moving_obstacle=m.moving_obstacle)
    rng = np.random.default_rng(5)
    n, steps = 7, 80
    start = np.column_stack([rng.uniform(1.6, 2.3, n), rng.uniform(1.5, 4.5, n), rng.uniform(-1, 1, n)])
    t0 = 18.0  # the moving box starts at 19 s
    alone = [copy.deepcopy(policy) for _ in range(n)]
    for p in alone:
        p.reset()
    policy.reset(start)
    pose = start.copy()
    vw = np.zeros((n, 2))
    leave = rng.integers(20, steps, n)
    leave[0] = steps - 1  # the last command: for nobody
    for k in range(steps):
        rows = np.flatnonzero(leave > k)
        t = t0 + 0.05 * k
        d = np.where(rng.uniform(size=n) < 0.2, np.inf, rng.choice([0.45, 0.6, 0.9, 1.5], n))[rows]
        b = rng.uniform(-0.497, 0.497, n)[rows]
        odo = np.column_stack([pose[rows], vw[rows]])
        v, w = policy.commands(Observation(t, odo, d, b, robots=rows))
        info = policy.last_
        for j, i in enumerate(rows):
            vi, wi = alone[i].command(t, odo[j], d[j], b[j])
            assert (vi, wi) == (v[j], w[j]) and alone[i].last_["u"] == tuple(info["u"][j]), (k, i)
        vw[rows] = np.column_stack([v, w])
        pose[rows] = unicycle_step(pose[rows], v, w, 0.05)
    with pytest.raises(ValueError, match="not among the 7 robots"):
        policy.commands(Observation(t0, np.zeros((1, 5)), [1.0], [0.0], robots=[99]))


def test_near_the_goal_a_surface_beyond_it_does_not_modulate_but_farther_out_it_does(task1_model):
    """A wall 1.13 m ahead: 0.2 m before the goal it lies beyond the ball round the goal through the robot and
    leaves the field as learned (the last stretch in need not pass it); 2.2 m before the goal it modulates."""
    goal = np.array([5.0, 3.0])
    for x, modulated in ((4.8, False), (2.8, True)):
        policy = StablePolicy(task1_model, goal)
        policy.command(0.0, np.array([x, 3.0, 0.0, 0.0, 0.0]), 1.13, 0.0)
        assert bool(np.ravel(policy.last_["modulated"])[0]) is modulated, x
        if not modulated:
            np.testing.assert_array_equal(policy.last_["u"], policy.last_["field"])
