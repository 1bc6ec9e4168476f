"""The ROS tests' master: one rosmaster per test process (pytest-xdist worker), shared by its ROS tests.

rospy makes a process one node of one master for its life, so every ROS test of a process uses the same master,
each in a namespace of its own (:class:`lfd.ros.session.Session`). Without ROS 1 (Debian's packages) the tests
skip with one line naming the command that installs them (``make test`` runs it as root).
"""

import os

import pytest

from lfd.data.sources import sim
from lfd.pipeline.stages import fit_from_demos
from lfd.ros import graph, launch
from lfd.world.maps import load_map


@pytest.fixture(scope="session")
def ros_master(tmp_path_factory):
    """The URI of a master on 127.0.0.1 (ROS_MASTER_URI and ROS_IP set for the whole process)."""
    missing = graph.ros_available()
    if missing is not None:
        pytest.skip(missing)
    home = tmp_path_factory.mktemp("ros_home")
    saved = {k: os.environ.get(k) for k in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOME")}
    os.environ["ROS_HOME"] = str(home)
    os.environ["ROS_IP"] = "127.0.0.1"
    group = launch.ProcessGroup(home / "logs")
    try:
        uri = launch.start_master(group, graph.free_port())
        os.environ["ROS_MASTER_URI"] = uri
        yield uri
    finally:
        group.stop()
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


@pytest.fixture(scope="session")
def task1_model(tmp_path_factory):
    """A small time-driven model of task 1 (5 simulator demonstrations, K = 6) saved as a model file."""
    path = tmp_path_factory.mktemp("ros_model") / "task1.npz"
    fit_from_demos(sim.record(load_map("task1"), 5, 1), 6, n_samples=60).mixture.save(path)
    return path
