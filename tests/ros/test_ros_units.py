"""The pieces of lfd.ros that need no master: the messages and their conversions (against the simulator's own
values), the sim node's start requests, and the environment's reach of Debian's rospy."""

import io
import math
import subprocess
import sys

import numpy as np
import pytest

from lfd.evaluation import names as evaluation_names
from lfd.evaluation import onboard
from lfd.optional import SYSTEM_SITE
from lfd.pipeline.parameters import DEFAULTS, PARAMS
from lfd.policies.registry import POLICIES
from lfd.ros import graph, names
from lfd.ros.sim import Episode
from lfd.world.maps import load_map
from lfd.world.sim import MultiRobotWorld

pytestmark = pytest.mark.ros


def wire(msg):
    """``msg`` as a subscriber gets it: serialized and read back (a LaserScan's ranges become float32)."""
    buff = io.BytesIO()
    msg.serialize(buff)
    return type(msg)().deserialize(buff.getvalue())


@pytest.fixture(scope="module")
def ros():
    missing = graph.ros_available()
    if missing is not None:
        pytest.skip(missing)


def test_rospy_is_reached_after_the_environment_and_only_when_asked(ros):
    code = (
        "import sys, lfd, lfd.cli.ros, lfd.ros.sim, lfd.ros.launch\n"
        "assert 'rospy' not in sys.modules and '/usr/lib/python3/dist-packages' not in sys.path\n"
        "from lfd.ros import graph\n"
        "graph.rospy.Time\n"
        "import numpy, yaml\n"
        "site = max(i for i, p in enumerate(sys.path) if p.endswith('site-packages'))\n"
        "debian = sys.path.index('/usr/lib/python3/dist-packages')\n"
        "print(graph.rospy.__file__, numpy.__file__, yaml.__file__, debian, site)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[0].startswith(SYSTEM_SITE)
    assert not out[1].startswith(SYSTEM_SITE) and not out[2].startswith(SYSTEM_SITE)
    assert int(out[3]) > int(out[4])  # after the environment's site-packages


def test_stamps_are_exact_nanoseconds(ros):
    for ns in (0, 1, 999_999_999, 1_000_000_000, 1_798_157_675_463_610_641):
        assert graph.nanoseconds(graph.stamp(ns)) == ns
    # an episode's time comes back from the difference of two stamps, to the nanosecond
    t0 = 12 * graph.NS
    for k in range(0, 1200, 7):
        t = k * 5 * 0.01  # the simulator's clock: steps times the time step
        assert abs((t0 + graph.seconds_ns(t) - t0) / graph.NS - t) < 1e-12


def test_odometry_and_scan_messages_carry_the_simulators_values(ros):
    m = load_map("task1")
    starts = np.array([[1.0, 3.0, 0.3], [2.9, 0.6, -2.0], [2.0, 3.0, math.pi]])
    with MultiRobotWorld(m, starts, [0, 1, 2]) as world:
        world.step(np.full(3, 0.4), np.array([0.5, -0.2, 1.0]))
        odo = world.odometry()
        scans = world.depth_scan()
        nearest = world.obstacle_distance()
        angles = world.angles
    for i in range(3):
        ns, back = graph.odometry_of(wire(graph.odometry_msg(5 * graph.NS + 50_000_000, odo[i], "odom", "b")))
        assert ns == 5 * graph.NS + 50_000_000
        np.testing.assert_array_equal(back[[0, 1, 3, 4]], odo[i, [0, 1, 3, 4]])
        assert abs(back[2] - odo[i, 2]) < 1e-15
        msg = wire(graph.scan_msg(ns, scans[i], angles, m, "camera_depth_frame"))
        # REP 117: nothing within range_max is +inf, nearer than range_min -inf
        r = np.asarray(msg.ranges)
        assert np.all(np.isposinf(r) == (scans[i] >= m.sensor.range_max))
        assert np.all(np.isneginf(r) == (scans[i] <= m.sensor.range_min))
        ranges, back_angles = graph.scan_ranges(msg, m)
        np.testing.assert_allclose(ranges, scans[i], rtol=1e-7, atol=0)  # float32 on the wire
        np.testing.assert_allclose(back_angles, angles, rtol=0, atol=1e-6)
        _, d, b = graph.nearest_of(msg, m)
        assert abs(d - nearest[0][i]) <= 1e-7 * nearest[0][i] and abs(b - nearest[1][i]) < 1e-6
        # what the drive node reads is what lfd.ros.graph's through_odometry and through_scan predict, bit for bit
        np.testing.assert_array_equal(graph.through_odometry(odo[i])[0], back)
        np.testing.assert_array_equal(graph.through_scan(m, scans[i][None])[0], ranges)


def test_an_empty_scan_reads_nothing(ros):
    m = load_map("task1")
    msg = graph.scan_msg(0, np.full(64, m.sensor.range_max), np.linspace(-0.5, 0.5, 64), m, "f")
    assert graph.nearest_of(msg, m)[1:] == (m.sensor.range_max, 0.0)
    msg.ranges = [float("nan")] * 64
    assert graph.nearest_of(msg, m)[1:] == (m.sensor.range_max, 0.0)


@pytest.mark.parametrize(
    "payload, message",
    [
        ({"pose": [1.0, 2.0]}, "'pose' must be three finite numbers (x, y, theta), got [1.0, 2.0]"),
        ({"pose": [1.0, 2.0, float("nan")]}, "'pose' must be three finite numbers"),
        ({"pose": "home"}, "'pose' must be three finite numbers (x, y, theta), got 'home'"),
        ({"pose": [1, 2, 0], "condition": "fog"}, "'condition' must be one of static, moving, noise, moving+noise"),
        ({"pose": [1, 2, 0], "time_limit": -1}, "'time_limit' must be a positive number of seconds, got -1"),
        ({"pose": [1, 2, 0], "seed": 1.5}, "'seed' must be a whole number >= 0, got 1.5"),
        ({"pose": [1, 2, 0], "index": True}, "'index' must be a whole number, got True"),
    ],
)
def test_a_bad_start_request_is_one_line_naming_the_topic_and_field(payload, message):
    with pytest.raises(graph.RosError) as exc:
        Episode.from_payload(payload, 0, "/lfd/start")
    assert str(exc.value).startswith(f"/lfd/start: {message}")


def test_a_start_request_is_read_whole():
    ep = Episode.from_payload(
        {"pose": [1, 2.5, 0.1], "index": 4, "seed": 7, "condition": "noise", "stop_at_goal": False, "tag": 3}, 0, "t"
    )
    assert ep.index == 4 and ep.seed == 7 and ep.condition == "noise" and not ep.stop_at_goal and ep.tag == "3"
    np.testing.assert_array_equal(ep.pose, [1.0, 2.5, 0.1])
    assert Episode.from_payload({"pose": [0, 0, 0]}, 9, "t").index == 9


def test_the_parsers_names_are_the_packages():
    assert tuple(POLICIES) == names.POLICY_NAMES
    assert (evaluation_names.CONDITIONS, evaluation_names.REGIONS) == (names.CONDITIONS, names.REGIONS)
    assert (onboard.OBSTACLES, onboard.LOCALISATION) == (names.OBSTACLES, names.LOCALISATION)
    assert (DEFAULTS["obstacles"], DEFAULTS["localisation"]) == (names.OBSTACLES[0], names.LOCALISATION[0])
    defaults = (DEFAULTS["policy"], DEFAULTS["n_starts"], DEFAULTS["n_demos"])
    assert defaults == (names.DEFAULT_POLICY, names.DEFAULT_STARTS, names.DEFAULT_DEMOS)
    assert PARAMS["n_starts"].problem(names.MAX_STARTS) is None
    assert PARAMS["n_starts"].problem(names.MAX_STARTS + 1) is not None
