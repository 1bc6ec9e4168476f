"""lfd.stable_policy: the stable field drives a kinematic unicycle to the goal; the sensed obstacle's speed."""
import math

import numpy as np
import pytest

from lfd.control import integrate_unicycle
from lfd.stable_policy import StablePolicy, fit_stable_from_demos
from synthetic import TASKS, make_demos


@pytest.fixture(scope="module")
def task1_model():
    return fit_stable_from_demos(make_demos(1, n_demos=4), 4, lyapunov="identity", max_iter=80,
                                 preprocess={"n_samples": 100})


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
    # A wall ahead (+x) approaches a robot standing still at 0.4 m/s: the range falls by 0.04 m per 0.1 s scan.
    policy = StablePolicy(task1_model, (5.0, 3.0), memory=0.0)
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
    policy = StablePolicy(task1_model, (5.0, 3.0), safe_distance=0.45)
    policy.command(0.0, np.array([2.0, 3.0, 0.0, 0.0, 0.0]), 0.45, 0.0)
    assert policy.last_["modulated"] and policy.last_["u"][0] <= 1e-12
    with pytest.raises(ValueError, match="safe_distance"):
        StablePolicy(task1_model, (5.0, 3.0), safe_distance=0.0)
    with pytest.raises(ValueError, match="StableDS"):
        StablePolicy(object(), (5.0, 3.0))


def test_a_fitted_mixture_is_distilled_into_a_stable_field_that_drives_home(tmp_path):
    """``lfd fit``'s time-driven mixture is what ``--policy stable`` gets: the distilled field is Lyapunov-stable
    (every constraint holds), follows the GMR path's direction, and drives the unicycle home from anywhere."""
    from lfd import pipeline
    from lfd.models.gmr import GMR
    from lfd.stable_policy import stable_from_mixture

    demos = make_demos(1, n_demos=4)
    mixture = pipeline.fit_from_demos(demos, 4).mixture
    model = stable_from_mixture(mixture, max_iter=80)
    assert model.n_components == 4 and np.allclose(model.target_, 0.0)
    assert min(c["slack"] for c in model.constraints().values()) >= -1e-12
    grid = np.stack(np.meshgrid(np.linspace(-5, 5, 41), np.linspace(-5, 5, 41)), -1).reshape(-1, 2)
    grid = grid[np.linalg.norm(grid, axis=1) > 1e-9]
    assert np.all(model.lyapunov_derivative(grid) < 0)
    path = GMR(mixture, "t", ("goal_delta", "velocity")).predict_mean(
        np.linspace(0, mixture.info["duration"], 50)[:, None])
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
    from lfd.maps import MovingObstacle

    box = MovingObstacle(size=(0.4, 0.4), start=(3.0, 1.6), velocity=(0.0, 0.25), t_start=0.0, t_end=8.0)
    policy = StablePolicy(task1_model, (5.0, 3.0), moving_obstacle=box, box_distance=0.35, memory=2.0)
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
    policy = StablePolicy(task1_model, (5.0, 3.0), safe_distance=0.45)
    # wall straight ahead (+x), heading 30° to the left of the wall normal: the unicycle would drive on
    v, _ = policy.command(0.0, np.array([2.0, 3.0, 0.5, 0.0, 0.0]), 0.45, -0.5)
    assert policy.last_["modulated"] and v <= 1e-12
    # far from the wall it drives
    policy.reset()
    assert policy.command(0.0, np.array([2.0, 3.0, 0.0, 0.0, 0.0]), 3.5, 0.0)[0] > 0


def test_map_boxes_mounted_on_the_border_take_their_reference_point_there():
    from lfd.maps import Box, load_map
    from lfd.stable_policy import _reference_point

    m = load_map("task2")
    a, b = m.boxes
    np.testing.assert_allclose(_reference_point(a, m.arena_size), [2.75, 6.0])   # hangs from the top wall
    np.testing.assert_allclose(_reference_point(b, m.arena_size), [4.25, 0.0])   # stands on the bottom wall
    np.testing.assert_allclose(_reference_point(Box(1, 2, 1, 2), m.arena_size), [1.5, 1.5])
    # a flow pushing straight into box A's left face, high or low, is sent down to the open end; its approach is
    # scaled by λ_n = 1 − 1/Γ (Γ = 0.4 m / 0.35 m)
    model = _ConstantField([1.0, 0.0])
    policy = StablePolicy.for_map(model, m, obstacles="map", box_distance=0.35)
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
