"""The demonstrator as a batched policy: for every robot of a closed-loop batch, the commands a PathFollower of its
own gives on the same sensed poses (the oracle), and no motion where the planner has no path."""

import numpy as np

from lfd.evaluation import rollout
from lfd.policies.demonstrator import DemonstratorPolicy
from lfd.world.demonstrator import Costmap, PathFollower, plan_path
from lfd.world.maps import load_map


def test_the_batch_commands_what_a_follower_per_robot_commands():
    m = load_map("task2")
    costmap = Costmap(m)
    starts = np.array(
        [
            [1.0, 2.5, 0.0],
            [1.0, 2.5, np.pi],  # the same plan, another heading
            [5.5, 1.0, np.pi / 2],
            [3.5, 5.5, -np.pi / 2],
            [2.5 - m.robot.radius - 0.01, 3.0, 0.0],  # within the costmap's inflation of box A: no plan
        ]
    )
    policy = DemonstratorPolicy(m, costmap=costmap)
    _, runs = rollout.evaluate(m, policy, starts, reference=False, condition="noise", time_limit=30.0)
    assert policy.planned.tolist() == [True, True, True, True, False]
    assert [r.outcome for r in runs[:4]] == ["goal"] * 4 and runs[4].outcome == "timeout"
    for start, run in zip(starts[:4], runs[:4]):
        follower = PathFollower(
            plan_path(m, start[:2], costmap=costmap),
            v_max=m.robot.v_max,
            omega_max=m.robot.omega_max,
            dt=1.0 / m.command_rate,
        )
        # every command row but the last (the run's end, at rest), from the pose the robot sensed then
        sensed, commands = run.columns(["x_est", "y_est", "theta_est"]), run.columns(["v_cmd", "omega_cmd"])
        expected = np.array([follower.command(pose) for pose in sensed[:-1]])
        np.testing.assert_allclose(commands[:-1], expected, rtol=0, atol=1e-9)
    assert np.all(runs[4].columns(["v_cmd", "omega_cmd"]) == 0.0)
