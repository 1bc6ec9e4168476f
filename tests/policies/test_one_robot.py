"""A policy's one-robot ``command`` (its law on Python floats) against the batched path with a batch of one
(``Policy.command``: ``commands`` of an Observation of one row): the same commands, ``last_`` and state, bit for
bit, over closed-loop runs, for every policy and the settings that change its arithmetic."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from lfd.bench.control import synthetic_mixture
from lfd.policies.base import Policy
from lfd.policies.guard import Guard
from lfd.policies.stable import StablePolicy, StableSettings, stable_from_mixture
from lfd.policies.state_driven import StateDrivenPolicy, StateDrivenSettings
from lfd.policies.time_driven import TimeDrivenPolicy, TimeDrivenSettings
from lfd.policies.unicycle import unicycle_step
from lfd.world.maps import load_map


@pytest.fixture(scope="module")
def task():
    m = load_map("task2")
    mixture = synthetic_mixture(m, 6)
    return m, mixture, stable_from_mixture(mixture, n_samples=60, max_iter=40)


def scan(k: int, pose) -> tuple[float, float]:
    """A made-up depth reading that changes every step: nothing seen now and then, readings at and below the
    sensor's minimum range, bearings across the field of view."""
    if k % 11 == 5:
        return math.inf, 0.0
    d = 0.3 + 0.5 * (1.0 + math.sin(0.37 * k + pose[0]))
    return d, 0.45 * math.sin(0.23 * k)


def run_both_ways(policy: Policy, starts, steps: int, t0: float = 0.0) -> int:
    """Drive one robot from each start with the float path and a copy with the batch of one; every command,
    ``last_`` and the state they leave must agree. Returns how many steps were compared."""
    compared = 0
    for start in starts:
        fast, batch = copy.deepcopy(policy), copy.deepcopy(policy)
        fast.reset(np.asarray(start))
        batch.reset(np.asarray(start))
        pose, vw = np.array(start, float), np.zeros(2)
        for k in range(steps):
            t = t0 + 0.05 * k
            d, b = scan(k, pose)
            odo = np.array([*pose, *vw])
            got = fast.command(t, odo, d, b)
            want = Policy.command(batch, t, odo, d, b)
            assert got == want and type(got[0]) is float, (k, got, want)
            assert fast.last_ == batch.last_, k
            vw = np.array(got)
            pose = unicycle_step(pose[None], vw[:1], vw[1:], 0.05)[0]
            compared += 1
        # the robot's state (phase, memory, the guard's odometer) ends the same too
        for name, value in [*vars(fast).items(), *(("guard." + k, v) for k, v in vars(fast._guard).items())]:
            if isinstance(value, np.ndarray):
                other = getattr(batch._guard, name[6:]) if name.startswith("guard.") else getattr(batch, name)
                np.testing.assert_array_equal(value, other, err_msg=name)
    return compared


STARTS = [(1.0, 2.5, 0.3), (2.0, 4.0, -2.5)]


@pytest.mark.parametrize(
    "settings",
    [
        TimeDrivenSettings(),
        TimeDrivenSettings(phase="clock"),
        TimeDrivenSettings(retrieval="live"),
        TimeDrivenSettings(variables=("position", "velocity"), horizon=0.05),
        TimeDrivenSettings(obstacle_sigmas=-1.0, obstacle_weight=200.0),
        TimeDrivenSettings(guard=Guard(boxes=load_map("task2").boxes)),
    ],
    ids=["default", "clock", "live", "position+velocity", "obstacle-always", "guard-knows-boxes"],
)
def test_time_driven(task, settings):
    m, mixture, _ = task
    assert run_both_ways(TimeDrivenPolicy.for_map(mixture, m, settings), STARTS, 120) == 240


@pytest.mark.parametrize(
    "settings",
    [
        StateDrivenSettings(),
        StateDrivenSettings(inputs=("position",), tube_weight=0.0),
        StateDrivenSettings(inputs=("position", "obstacle_distance"), obstacle_weight=5.0, input_floor=0.0),
        StateDrivenSettings(obstacle_weight=5.0, obstacle_sigmas=-3.0, min_flow=0.0),
    ],
    ids=["default", "position-no-tube", "obstacle-gmr", "obstacle-always"],
)
def test_state_driven(task, settings):
    m, mixture, _ = task
    assert run_both_ways(StateDrivenPolicy.for_map(mixture, m, settings), STARTS, 120) == 240


@pytest.mark.parametrize("variant", ["sensed", "map-and-moving-box", "no-path", "no-sensor", "reactive"])
def test_stable(task, variant):
    m, _, model = task
    if variant == "sensed":
        policy = StablePolicy.for_map(model, m)
    elif variant == "map-and-moving-box":
        policy = StablePolicy.for_map(model, m, obstacles="map", moving_obstacle=m.moving_obstacle)
    elif variant == "no-path":
        policy = StablePolicy.for_map(model, m, path=False)
    elif variant == "no-sensor":
        policy = StablePolicy(model, m.goal)
    else:
        policy = StablePolicy.for_map(model, m, StableSettings(reactivity=2.0, memory=0.0, min_speed=0.0))
    t0 = m.moving_obstacle.t_start - 2.0 if m.moving_obstacle is not None else 0.0  # the box moves mid-run
    assert run_both_ways(policy, STARTS, 150, t0) == 300


def test_inputs_the_float_path_does_not_take_go_the_general_way(task):
    """Odometry as a list, a time as an int, NumPy scalars: the float path; a NaN distance, a row of the wrong
    length, no robot: the general path, which gives the same numbers or the same one-line error."""
    m, mixture, _ = task
    policy = StateDrivenPolicy.for_map(mixture, m)
    odo = np.array([1.0, 2.5, 0.3, 0.1, 0.0])
    want = Policy.command(copy.deepcopy(policy), 2.0, odo, 0.8, 0.1)
    fresh = copy.deepcopy(policy)
    assert policy.command(2, odo.tolist(), np.float64(0.8), np.float32(0.1)) == Policy.command(
        fresh, 2.0, odo, 0.8, np.float32(0.1)
    )
    assert policy.command(2.0, odo, 0.8, 0.1) == want
    nan = policy.command(2.0, odo, math.nan, 0.1)
    assert nan == Policy.command(copy.deepcopy(policy), 2.0, odo, math.nan, 0.1)
    with pytest.raises(ValueError, match=r"odometry must be rows \(n, 5\)"):
        policy.command(2.0, odo[:3])
    with pytest.raises(ValueError, match="finite number of seconds"):
        policy.command(math.inf, odo)
    policy.reset(0)
    with pytest.raises(ValueError, match="not among the 0 robots"):
        policy.command(2.0, odo)
