"""The whole loop through a real ROS master, per task: 6 demonstrations given by the costmap demonstrator node to
the lockstep sim node and recorded with ``rosbag record``, imported (``lfd import``), fitted (``lfd fit``), then
driven by ``lfd ros drive`` from 10 new starts (``lfd ros try``'s episodes) with the time-driven and the stable
policy. Every outcome is ``lfd rollout``'s on the same model, starts and seed, and at least 95 % reach the goal.

The paths cannot be ``lfd rollout``'s bit for bit: a LaserScan carries float32 ranges, Odometry the heading as a
quaternion. The time-driven policy's paths are within 1e-5 m of lfd rollout's. The stable policy's need not be:
where it turns on the spot at full rate beside an obstacle (task 2), it amplifies the encoding's 1e-7 m into
centimetres (its outcomes stay the same); its paths are, bit for bit, those of the rollout engine run on the world
as the messages give it (:class:`lfd.ros.drive.ThroughMessages`), so the graph adds nothing but the encoding.
"""

import json
import re

import numpy as np
import pytest

from lfd.cli.data import import_command
from lfd.cli.pipeline import fit_command, rollout_command
from lfd.evaluation.conditions import condition_settings, noise_seeds, sample_starts
from lfd.evaluation.rollout import TRACE_FIELDS, run_in_world
from lfd.models.mixture import Mixture
from lfd.pipeline.stages import start_seed
from lfd.ros.drive import ThroughMessages, build_policy
from lfd.ros.session import SIM, Session, try_command
from lfd.world.maps import load_map
from lfd.world.sim import MultiRobotWorld

pytestmark = pytest.mark.ros

#: The paper's K per task.
K = {"task1": 6, "task2": 10}
#: Largest difference [m] allowed between a time-driven path on the graph and lfd rollout's: the float32 scan's
#: relative rounding of 6e-8 moved the measured runs' paths by at most 3e-8 m.
PATH_TOLERANCE = 1e-5
#: The trace columns the graph and the engine share (the sim node does not know a policy's phase).
SHARED = [TRACE_FIELDS.index(c) for c in ("t", "x", "y", "theta", "v_cmd", "omega_cmd", "clearance")]


def rollout_traces(path):
    """Per start of lfd rollout's traces file: (outcome, trace)."""
    with np.load(path, allow_pickle=False) as f:
        key = next(k for k in f.files if k.endswith("__trace"))
        trace, outcomes = f[key], f[key.replace("__trace", "__outcomes")]
    return [(str(o), trace[trace[:, 0] == i][:, 1:]) for i, o in enumerate(outcomes)]


@pytest.mark.parametrize("task", ["task1", "task2"])
def test_the_loop_through_ros_drives_as_lfd_rollout(ros_master, tmp_path, task):
    ns = f"/loop_{task}"
    bag = tmp_path / "demos.bag"
    with Session(master=ros_master, namespace=ns, log_dir=tmp_path) as session:
        session.start_node(SIM, ["sim", "--task", task, "--clock", "lockstep"])
        demonstrator = session.start_node(
            "lfd_demonstrator",
            ["demonstrate", "--task", task, "--n", "6", "--seed", "0", "--bag", str(bag)],
            lasting=False,
        )
        session._wait(lambda: demonstrator.popen.poll() is not None, "the demonstrations did not end", 300.0)
        assert demonstrator.popen.returncode == 0, demonstrator.last_line()
        out = demonstrator.log.read_text()
        given = json.loads(out[re.search(r"^\{$", out, re.M).start() :])  # its JSON, after any line of the node
        assert [d["outcome"] for d in given["demos"]] == ["goal"] * 6
        assert given["files"] == [str(bag)]

        imported = import_command(
            [str(bag)],
            str(tmp_path / "demos.npz"),
            odom_topic=f"{ns}/odom",
            cmd_vel_topic=f"{ns}/cmd_vel_stamped",
            scan_topic=f"{ns}/scan",
            goal_topics=[f"{ns}/move_base_simple/goal"],
            map=task,
            split="goal",
        )
        assert imported["n_demos"] == 6
        model = tmp_path / "model.npz"
        fit_command(tmp_path / "demos.npz", model, n_components=K[task], seed=0)

        m = load_map(task)
        starts = sample_starts(m, 10, "demo", seed=start_seed(0, "demo"))
        seeds = noise_seeds(0, np.arange(len(starts)))
        rrd = tmp_path / "time.rrd"
        for policy in ("time", "stable"):
            ros = try_command(
                task,
                model,
                policy=policy,
                n_starts=10,
                seed=0,
                regions=("demo",),
                reference=False,
                session=session,
                rrd=rrd if policy == "time" else None,
            )
            ref = rollout_command(
                task, model, n_starts=10, seed=0, policy=policy, regions=("demo",), traces_out=tmp_path / "t.npz"
            )
            mine = ros["results"][policy]["static"]["demo"]
            theirs = ref["results"][policy]["static"]["demo"]
            runs = ros["rollouts"]["static", "demo"]
            assert [r.outcome for r in runs] == [o for o, _ in rollout_traces(tmp_path / "t.npz")]
            assert mine["failed_starts"] == theirs["failed_starts"]
            assert mine["success_rate"] == theirs["success_rate"] >= 0.95, (policy, mine["failed_starts"])

            latency = ros["ros"]["latency_ms"]
            assert latency["n"] == sum(len(r.trace) - 1 for r in runs)
            if policy == "time":
                # its paths are lfd rollout's to the float32 rounding of the scan
                xy = [TRACE_FIELDS.index("x"), TRACE_FIELDS.index("y")]
                for run, (_, trace) in zip(runs, rollout_traces(tmp_path / "t.npz")):
                    assert run.trace.shape == trace.shape
                    np.testing.assert_allclose(run.trace[:, xy], trace[:, xy], rtol=0, atol=PATH_TOLERANCE)
                if task == "task1":
                    # (in the same drive node: the same arguments, its recording too)
                    moving_noise_is_the_engine(session, task, model, rrd)
                continue
            # the stable policy's paths are, bit for bit, the engine's with the messages' encoding in between
            inner = build_policy(policy, Mixture.load(model), m, {"obstacles": "sensed"})
            with MultiRobotWorld(m, starts, seeds) as world:
                encoded = run_in_world(ThroughMessages(world), inner, seeds=seeds)
            for run, same in zip(runs, encoded):
                assert run.trace.shape == same.trace.shape
                np.testing.assert_array_equal(run.trace[:, SHARED], same.trace[:, SHARED])
            # the drive node closed (wrote) the time policy's recording when the stable policy's episodes began
            assert rrd.stat().st_size > 0


def moving_noise_is_the_engine(session, task, model, rrd):
    """The moving box with noise: the drive node localises with its particle filter and tracks the box on board,
    as lfd rollout's robots do, and the graph is again the engine with the messages' encoding."""
    m = load_map(task)
    cond = "moving+noise"
    ros = try_command(
        task,
        model,
        policy="time",
        n_starts=1,
        seed=0,
        conditions=(cond,),
        regions=("demo",),
        reference=False,
        session=session,
        rrd=rrd,
    )
    ref = rollout_command(task, model, n_starts=1, seed=0, policy="time", conditions=(cond,), regions=("demo",))
    runs = ros["rollouts"][cond, "demo"]
    assert (
        ros["results"]["time"][cond]["demo"]["failed_starts"] == ref["results"]["time"][cond]["demo"]["failed_starts"]
    )
    st = condition_settings(cond)
    inner = build_policy("time", Mixture.load(model), m)
    one = sample_starts(m, 1, "demo", seed=start_seed(0, "demo"))  # (not starts[:1]: n sets the draw)
    seeds = noise_seeds(0, np.arange(1))
    with MultiRobotWorld(m, one, seeds, **st) as world:
        encoded = run_in_world(ThroughMessages(world), inner, seeds=seeds)
    for run, same in zip(runs, encoded):
        assert run.outcome == same.outcome and run.trace.shape == same.trace.shape
        np.testing.assert_array_equal(run.trace[:, SHARED], same.trace[:, SHARED])
