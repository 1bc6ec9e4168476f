"""The closed-loop engine of the velocity drive (contacts and scans in numpy, noise drawn in blocks) against a frozen
copy of the engine it replaced (pybullet bodies and contact points, the unpruned scan, noise robot by robot):
every outcome, contact count and trace value the same."""

import numpy as np
import pytest

from lfd.bench import rollout_baseline
from lfd.evaluation import rollout
from lfd.policies.base import Policy
from lfd.world.maps import load_map


class Swerve(Policy):
    """Drives on, turning away from the nearest reading when it is close: robots graze walls and box corners,
    touch them, meet the moving box, or time out, and their commands follow every (noisy) scan."""

    def commands(self, observation):
        near = observation.obstacle_distance < 0.9
        t = observation.t + np.arange(observation.n)
        w = np.where(near, -1.5 * np.sign(observation.obstacle_bearing + 1e-3), 0.6 * np.sin(0.4 * t))
        return np.full(observation.n, 0.55), w


@pytest.mark.parametrize("task, condition", [("task1", "static"), ("task2", "moving+noise")])
def test_the_engine_gives_the_rollouts_of_the_engine_before(task, condition):
    m = load_map(task)
    rng = np.random.default_rng(4)
    xy = rng.uniform(0.3, 5.7, (200, 2))
    boxes = m.boxes + (m.moving_obstacle.box_at(0.0),)
    xy = xy[m.clearance(xy, boxes=boxes) > m.robot.radius + 0.05][:24]
    starts = np.column_stack([xy, rng.uniform(-np.pi, np.pi, len(xy))])
    kw = dict(seed=3, condition=condition, time_limit=25.0)
    policy = Swerve()
    _, ours = rollout.evaluate(m, policy, starts, reference=False, **kw)
    before = rollout_baseline.evaluate(m, policy, starts, **kw)
    outcomes = [r.outcome for r in ours]
    assert outcomes == [r.outcome for r in before]
    assert {"contact", "timeout"} <= set(outcomes)
    for a, b in zip(ours, before):
        np.testing.assert_array_equal(a.trace, b.trace)
        assert a.info == b.info
