"""lfd.policies.base and registry: the one policy interface (reset for n robots, commands from an observation),
its one-robot convenience, the observation's checks, and policies by name."""

import copy

import numpy as np
import pytest

from lfd.policies import registry
from lfd.policies.base import Observation, Policy
from lfd.policies.state_driven import StateDrivenPolicy, StateDrivenSettings
from lfd.policies.time_driven import TimeDrivenPolicy, TimeDrivenSettings
from lfd.policies.unicycle import unicycle_step


@pytest.fixture(scope="module")
def mixture_and_map():
    from lfd.bench.control import synthetic_mixture
    from lfd.world.maps import load_map

    m = load_map("task1")
    return synthetic_mixture(m, 6), m


@pytest.mark.parametrize("kind", ["time", "state"])
def test_a_batch_with_robots_leaving_is_each_robot_alone_bit_for_bit(mixture_and_map, kind):
    """``commands`` for the robots still running (``robots``) equals one-robot ``command`` calls, bit for bit:
    each robot's phase is kept apart inside the policy however the batch shrinks."""
    mixture, m = mixture_and_map
    policy = registry.make_policy(kind, mixture, m)
    rng = np.random.default_rng(3)
    n, steps = 6, 60
    pose = np.column_stack([rng.uniform(1.0, 2.5, n), rng.uniform(2.0, 4.0, n), rng.uniform(-1, 1, n)])
    alone = [copy.deepcopy(policy) for _ in range(n)]
    policy.reset(pose)
    assert policy.n_robots == n
    leave = rng.integers(10, steps, n)
    vw = np.zeros((n, 2))
    for k in range(steps):
        rows = np.flatnonzero(leave > k)
        t = 0.05 * k
        d = np.where(rng.uniform(size=n) < 0.3, np.inf, rng.uniform(0.3, 2.0, n))[rows]
        b = rng.uniform(-0.5, 0.5, n)[rows]
        odo = np.column_stack([pose[rows], vw[rows]])
        v, w = policy.commands(Observation(t, odo, d, b, robots=rows))
        batch_phase = policy.last_["phase"]
        for j, i in enumerate(rows):
            assert alone[i].command(t, odo[j], d[j], b[j]) == (v[j], w[j]), (k, i)
            assert alone[i].last_["phase"] == batch_phase[j]
        vw[rows] = np.column_stack([v, w])
        pose[rows] = unicycle_step(pose[rows], v, w, 0.05)
    if kind == "time":  # the progress phase did advance, at each robot's own rate
        assert len(set(np.round([a.last_["phase"] for a in alone], 9))) > 1


def test_reset_and_observation_are_checked(mixture_and_map):
    mixture, m = mixture_and_map
    policy = registry.make_policy("time", mixture, m)
    for robots, n in ((3, 3), (np.zeros((4, 3)), 4), (np.zeros(3), 1), (0, 0)):
        policy.reset(robots)
        assert policy.n_robots == n
    with pytest.raises(ValueError, match="number of robots or start poses"):
        policy.reset(np.zeros((2, 2)))
    policy.reset(2)
    odo = np.zeros((2, 5))
    with pytest.raises(ValueError, match=r"not among the 2 robots of the last reset"):
        policy.commands(Observation(0.0, odo, robots=[1, 2]))
    with pytest.raises(ValueError, match=r"odometry must be rows \(n, 5\)"):
        Observation(0.0, np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"obstacle_distance must be one value or one per robot \(2,\)"):
        Observation(0.0, odo, obstacle_distance=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="robots must be 2 robot indices"):
        Observation(0.0, odo, robots=[0])
    with pytest.raises(ValueError, match="finite number of seconds"):
        Observation(float("nan"), odo)
    obs = Observation(1.0, np.zeros(5), 0.7)  # one robot: a row, one distance
    assert obs.n == 1 and obs.obstacle_distance.tolist() == [0.7] and obs.robots.tolist() == [0]


def test_one_robot_command_is_the_batch_of_one(mixture_and_map):
    mixture, m = mixture_and_map
    a, b = (StateDrivenPolicy.for_map(mixture, m) for _ in range(2))
    odo = np.array([1.5, 3.0, 0.2, 0.1, 0.0])
    v, w = a.commands(Observation(2.0, odo[None], [0.8], [0.1]))
    assert b.command(2.0, odo, 0.8, 0.1) == (v[0], w[0])
    assert b.last_["u"] == tuple(a.last_["u"][0]) and b.last_["phase"] == 2.0


def test_the_registry_names_every_policy_and_builds_it_from_settings(mixture_and_map):
    mixture, m = mixture_and_map
    assert list(registry.POLICIES) == ["time", "state", "stable"]
    assert all(issubclass(cls, Policy) for cls in registry.POLICIES.values())
    policy = registry.make_policy("time", mixture, m, TimeDrivenSettings(horizon=0.5))
    assert type(policy) is TimeDrivenPolicy and policy.settings.horizon == 0.5
    assert registry.policy_class("state").Settings is StateDrivenSettings
    with pytest.raises(ValueError, match=r"unknown policy 'fast'; choose from 'time', 'state', 'stable'"):
        registry.make_policy("fast", mixture, m)
    with pytest.raises(ValueError, match="StateDrivenPolicy takes StateDrivenSettings, got TimeDrivenSettings"):
        registry.make_policy("state", mixture, m, TimeDrivenSettings())
    with pytest.raises(TypeError, match="abstract"):
        Policy()


def test_the_learned_obstacle_distance_is_read_within_the_demonstrations_view():
    """From a 360° scan the time- and state-driven policies read the nearest range within the Kinect's 57° (what
    the demonstrations measured), not the box behind the robot; a scan within the view reads as the observation's
    own nearest reading, so the depth camera's policies are unchanged."""
    from lfd.policies.base import OBSTACLE_VIEW, reading_within
    from lfd.world.maps import load_map
    from lfd.world.perception.field import nearest_reading

    for task in ("task1_lidar", "task1"):
        m = load_map(task)
        s = m.sensor
        angles = (
            -np.pi + 2 * np.pi * np.arange(s.n_rays) / s.n_rays
            if s.full_circle
            else np.linspace(-s.fov / 2, s.fov / 2, s.n_rays)
        )
        scan = np.full((2, len(angles)), s.range_max)
        scan[0, np.argmin(np.abs(np.abs(angles) - np.pi))] = 0.3  # right behind
        scan[0, np.argmin(np.abs(angles - 0.2))] = 1.2  # ahead, within the view
        d, b = nearest_reading(m, scan, angles)
        obs = Observation(0.0, np.zeros((2, 5)), d, b, scan=scan, scan_angles=angles)
        near, bearing = reading_within(obs, OBSTACLE_VIEW)
        if s.full_circle:
            assert near[0] == pytest.approx(1.2) and abs(bearing[0] - 0.2) < np.pi / 180 and d[0] == 0.3
            assert near[1] == s.range_max and bearing[1] == 0.0  # nothing in view: range_max at bearing 0
        else:
            assert np.array_equal(near, d) and np.array_equal(bearing, b)
    with pytest.raises(ValueError, match="obstacle_view"):
        TimeDrivenSettings(obstacle_view=0.0)
    with pytest.raises(ValueError, match="obstacle_view"):
        StateDrivenSettings(obstacle_view=-1.0)
