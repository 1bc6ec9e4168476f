"""Issue 9's closed loop from real-looking data: simulator demonstrations written as ROS bags by rosbags' own
writers, with realistic streams (odom 30 Hz, scan 10 Hz, cmd_vel 20 Hz, +-3 ms jitter, 0-5 ms latency, 2 % of the
messages dropped, an odom -> map offset), imported back and fed as channels (RawDemos) to the
pipeline's stages give a time-driven policy that reaches the goal from >= 95 % of new starts on task1 and task2.
A map_server map of task1's geometry (PGM written here) with the same bag imported into its frame gives the same
success as params/task1.yaml.

Kept small for the suite (6 demos, 10 + 10 starts, both regions); the full-size figures (10 demos, 50 + 50
starts) are in the issue note.
"""

import numpy as np
import pytest
from helpers import side_file, task1_ros_map

from lfd import pipeline
from lfd.data import RawDemos, rosmap
from lfd.data.sources import rosbag, sim
from lfd.world.maps import load_map

N_DEMOS, N_STARTS = 6, 10
STREAMS = dict(jitter=0.003, latency=0.005, drop=0.02, odom_offset=(1.0, -0.5, 0.3), seed=1)


def _success(map, raw, task):
    processed = pipeline.preprocess(raw)
    fit = pipeline.fit(processed, n_components=pipeline.PAPER_K[task])
    plan = [("static", "demo", N_STARTS), ("static", "wide", N_STARTS)]
    results = pipeline.closed_loop(map, fit.mixture, plan, policy="time", seed=0)
    return {region: summary["success_rate"] for (_, region), (summary, _) in results.items()}


@pytest.mark.parametrize("task, bag", [("task1", "demos.bag"), ("task2", "demos_mcap")])
def test_a_time_driven_policy_from_imported_bags_reaches_the_goal(tmp_path, task, bag):
    m = load_map(task)
    path = rosbag.write_bag(tmp_path / bag, sim.record(m, N_DEMOS, 0), map=m, **STREAMS)
    raw = rosbag.read_bags([path], map=m)
    assert isinstance(raw, RawDemos) and len(raw) == N_DEMOS
    success = _success(m, raw, task)
    assert success["demo"] >= 0.95 and success["wide"] >= 0.95, success
    if task != "task1":
        return
    # The same bag in the frame of a map_server map made from task1: the same success on that map.
    ros_yaml = task1_ros_map(tmp_path)
    converted = rosmap.convert_ros_map(
        ros_yaml, tmp_path / "task1_ros_lfd.yaml", side_file=side_file(tmp_path), name="task1_ros"
    )
    shifted = rosbag.read_bags([path], map=converted, shift=rosmap.frame_shift(ros_yaml))
    np.testing.assert_allclose(
        shifted[0].channels(["x", "y"]) - raw[0].channels(["x", "y"]),
        np.broadcast_to(rosmap.frame_shift(ros_yaml)[:2], (len(raw[0]), 2)),
        atol=1e-9,
    )
    assert _success(converted, shifted, "task1") == success
