"""ROS bags: simulator demos exported with rosbags' own writers and imported back, and every bad bag's error.

Round-trip tolerances (stated in the issue note): with no jitter the import is exact (1e-12 m, rad, s; ranges to
float32, 1e-6 m). With realistic streams (odom 30 Hz, scan 10 Hz, cmd_vel 20 Hz, stamps jittered by +-3 ms, bag
times 0-5 ms late, 2 % of messages dropped, an odom -> map offset) every imported sample matches one original:
time within 2 x jitter, x, y within 5 mm, theta within 0.015 rad, v within 0.01 m/s, omega within 0.03 rad/s,
obstacle distance and bearing within 1e-6, the goal delta within 5 mm, commands exact in value.
"""

import math

import numpy as np
import pytest

from lfd.data import RawDemos
from lfd.data.sources import rosbag, sim
from lfd.data.sources.rosbag import BagError, Topics
from lfd.world.maps import load_map

JITTER = 0.003
OFFSET = (1.0, -0.5, 0.3)


@pytest.fixture(scope="module")
def task1():
    return load_map("task1")


@pytest.fixture(scope="module")
def demos(task1):
    return sim.record(task1, 2, 0)


def _match(original, imported):
    """Index of the original sample nearest in time to each imported one."""
    return np.abs(original.time[None, :] - imported.time[:, None]).argmin(axis=1)


def _errors(a, b):
    idx = _match(a, b)
    err = {n: float(np.abs(a[n][idx] - b[n]).max()) for n in ("t",) + a.names}
    ca, cb = a.streams["commands"], b.streams["commands"]
    cidx = _match(ca, cb)
    err["commands"] = float(np.abs(ca.values[cidx] - cb.values).max())
    err["command_t"] = float(np.abs(ca.time[cidx] - cb.time).max())
    return idx, cidx, err


def test_exact_round_trip_without_jitter(tmp_path, demos, task1):
    path = rosbag.write_bag(tmp_path / "demos_db3", demos, format="db3", map=task1, odom_offset=OFFSET)
    back = rosbag.read_bags([path])
    assert len(back) == len(demos) and back[0].frame == "map"  # the map -> odom offset was undone
    for a, b in zip(demos, back):
        assert len(a) == len(b) and len(a.streams["commands"]) == len(b.streams["commands"])
        np.testing.assert_allclose(b.values[:, :5], a.values[:, :5], atol=1e-12)
        np.testing.assert_allclose(b.channels(["goal_dx", "goal_dy"]), a.channels(["goal_dx", "goal_dy"]), atol=1e-12)
        np.testing.assert_allclose(
            b.channels(["obstacle_distance", "obstacle_bearing"]),
            a.channels(["obstacle_distance", "obstacle_bearing"]),
            atol=1e-6,
        )
        np.testing.assert_allclose(b.time, a.time, atol=1e-6)
        np.testing.assert_array_equal(b.streams["commands"].values, a.streams["commands"].values)
        assert b.meta["goal"] == pytest.approx(list(task1.goal))


@pytest.mark.parametrize("name", ["demos.bag", "demos_mcap"])
def test_realistic_streams_round_trip_within_tolerances(tmp_path, demos, task1, name):
    path = rosbag.write_bag(
        tmp_path / name, demos, map=task1, jitter=JITTER, latency=0.005, drop=0.02, odom_offset=OFFSET, seed=1
    )
    back = rosbag.read_bags([path] if name.endswith(".bag") else [path / f"{name}.mcap"])  # the .mcap file too
    assert isinstance(back, RawDemos) and len(back) == len(demos)
    dropped = 0
    for a, b in zip(demos, back):
        idx, cidx, err = _errors(a, b)
        assert len(set(idx)) == len(idx) and len(set(cidx)) == len(cidx)  # one original per imported sample
        assert 0.9 * len(a) <= len(b) < len(a) + 1
        dropped += len(a) - len(b)
        assert err["t"] <= 2 * JITTER + 1e-6
        assert err["x"] <= 5e-3 and err["y"] <= 5e-3 and err["goal_dx"] <= 5e-3 and err["goal_dy"] <= 5e-3
        assert err["theta"] <= 0.015 and err["v"] <= 0.01 and err["omega"] <= 0.03
        assert err["obstacle_distance"] <= 1e-6 and err["obstacle_bearing"] <= 1e-6
        assert err["commands"] == 0.0 and err["command_t"] <= 2 * JITTER + 0.005 + 1e-6
    assert dropped > 0  # the drops happened and were survived


def test_split_at_idle_periods_and_one_demo_per_bag(tmp_path, demos, task1):
    path = rosbag.write_bag(tmp_path / "demos.bag", demos, map=task1, pause=0.5)
    by_idle = rosbag.read_bags([path], split="idle", idle_split=1.5, goal=task1.goal)
    assert len(by_idle) == len(demos)
    t_start = by_idle[0].meta["t0"]  # no jitter: the first demo's first sample
    for i, (a, b) in enumerate(zip(demos, by_idle)):
        # the moving part is all there, the idle ends are cut somewhere in the idle time between demos
        start = t_start + sum(d.duration + 0.5 for d in demos[:i])
        moving = a.time[np.abs(a["v"]) > 0.02]
        assert b.meta["t0"] <= start + moving[0] and b.meta["t0"] + b.duration >= start + moving[-1]
        assert np.ptp(b["x"]) == pytest.approx(np.ptp(a["x"]), abs=1e-9)
    whole = rosbag.read_bags([path], split="none")
    assert len(whole) == 1 and whole[0].duration > sum(d.duration for d in demos)


def test_twist_stamped_and_shift(tmp_path, demos):
    path = rosbag.write_bag(tmp_path / "stamped.bag", demos[:1], cmd_vel_stamped=True, jitter=JITTER, seed=2)
    back = rosbag.read_bags([path], shift=(0.25, -1.0))
    _, _, err = _errors(demos[0], back[0])
    assert err["commands"] == 0.0 and err["command_t"] <= 2 * JITTER + 1e-6  # the stamp, not the bag time
    np.testing.assert_allclose(back[0]["x"][0], demos[0]["x"][0] + 0.25, atol=5e-3)
    np.testing.assert_allclose(back[0].meta["goal"][1], demos[0]["goal_dy"][0] + demos[0]["y"][0] - 1.0, atol=1e-9)
    assert back[0].frame == "map"  # the exporter's /tf_static map -> odom (identity here) is there


def _depth_bag(path, encoding, ranges_m, bearing):
    """Odometry, cmd_vel and depth images whose band holds one close pixel at ``bearing``."""
    from rosbags.rosbag1 import Writer

    store = rosbag.typestore(1)
    T = store.types
    w, h, fov = 64, 10, math.radians(57.0)
    fx = (w / 2) / math.tan(fov / 2)
    u = np.arange(w) + 0.5 - w / 2
    col = int(np.argmin(np.abs(np.arctan2(-u, fx) - bearing)))
    with Writer(path) as writer:
        conns = {
            t: writer.add_connection(t, ty, typestore=store)
            for t, ty in (("/odom", rosbag.ODOMETRY), ("/camera/depth", rosbag.IMAGE), ("/cmd_vel", rosbag.TWIST))
        }
        for k, r in enumerate(ranges_m):
            ts = 100.0 + 0.1 * k
            odom = T[rosbag.ODOMETRY](
                header=rosbag._header(store, 1, ts, "odom"),
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=0.1 * k, y=0.0, z=0.0),
                        orientation=rosbag._quat(store, 0.0),
                    ),
                    covariance=np.zeros(36),
                ),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T[rosbag.TWIST](linear=rosbag._vec(store, 1.0), angular=rosbag._vec(store)),
                    covariance=np.zeros(36),
                ),
            )
            z = np.full((h, w), 3.0)
            z[4:6, col] = r / math.sqrt(1 + (u[col] / fx) ** 2)  # planar range r at that column
            z[0, :] = 0.2  # the floor, outside the band: ignored
            z[5, 0] = np.nan if encoding == "32FC1" else 0.0  # invalid pixels are skipped
            data = z.astype("<f4") if encoding == "32FC1" else np.nan_to_num(z * 1000).round().astype("<u2")
            img = T[rosbag.IMAGE](
                header=rosbag._header(store, 1, ts, "camera"),
                height=h,
                width=w,
                encoding=encoding,
                is_bigendian=0,
                step=w * data.itemsize,
                data=np.frombuffer(data.tobytes(), dtype=np.uint8),
            )
            cmd = T[rosbag.TWIST](linear=rosbag._vec(store, 1.0), angular=rosbag._vec(store))
            for topic, msg, ty in (
                ("/odom", odom, rosbag.ODOMETRY),
                ("/camera/depth", img, rosbag.IMAGE),
                ("/cmd_vel", cmd, rosbag.TWIST),
            ):
                writer.write(conns[topic], int(ts * 1e9), store.serialize_ros1(msg, ty))
    return path


@pytest.mark.parametrize("encoding, atol", [("32FC1", 1e-6), ("16UC1", 2e-3)])
def test_depth_image_band_minimum(tmp_path, encoding, atol):
    ranges = np.array([1.5, 1.2, 0.9, 0.8, 1.0])
    path = _depth_bag(tmp_path / "depth.bag", encoding, ranges, bearing=0.2)
    demo = rosbag.read_bags([path], topics=Topics(depth="/camera/depth"), goal=(5.0, 0.0))[0]
    np.testing.assert_allclose(demo["obstacle_distance"], ranges, atol=atol)
    assert np.all(np.abs(demo["obstacle_bearing"] - 0.2) < 0.01)  # within one column of the camera
    np.testing.assert_allclose(demo["goal_dx"], 5.0 - 0.1 * np.arange(5), atol=1e-12)
    assert demo.frame == "odom"  # no map -> odom transform in this bag


def _truncated(src, dst):
    data = src.read_bytes()
    dst.write_bytes(data[: len(data) // 2])
    return dst


def test_every_bad_bag_is_a_one_line_error(tmp_path, demos):
    from rosbags.rosbag1 import Writer

    one = demos[:1]
    good = rosbag.write_bag(tmp_path / "good.bag", one)
    mcap = rosbag.write_bag(tmp_path / "good_mcap", one)
    cases = {
        "missing topic": (
            rosbag.write_bag(tmp_path / "noscan.bag", one, topics=Topics(scan="/front_scan")),
            {},
            r"no topic '/scan' \(the bag has: /cmd_vel \[geometry_msgs/msg/Twist\], "
            r"/front_scan \[sensor_msgs/msg/LaserScan\], .*\); set --scan-topic",
        ),
        "wrong type": (
            rosbag.write_bag(tmp_path / "swapped.bag", one, topics=Topics(odom="/scan", scan="/odom")),
            {},
            "topic '/odom' has type sensor_msgs/msg/LaserScan, expected nav_msgs/msg/Odometry",
        ),
        "backwards": (
            rosbag.write_bag(tmp_path / "back.bag", one, jitter=0.01, latency=0.2, seed=0),
            {},
            "topic '/odom': time stamp goes backwards at message",
        ),
        "gap": (
            good,
            {"max_gap": 0.05},
            r"demo 0: topic '/scan' has a gap of 0.100 s after .* longer than "
            r"max_gap=0.05 s",
        ),
        "truncated bag": (
            _truncated(good, tmp_path / "trunc.bag"),
            {},
            r"trunc.bag: not a readable ROS 1 bag \(empty, truncated or corrupt",
        ),
        "truncated mcap": (
            _truncated(mcap / "good_mcap.mcap", tmp_path / "trunc.mcap"),
            {},
            r"trunc.mcap: not a readable ROS 2 bag \(empty, truncated or corrupt",
        ),
        "empty file": (
            (tmp_path / "empty.bag").touch() or tmp_path / "empty.bag",
            {},
            "empty.bag: not a readable ROS 1 bag",
        ),
        "unsupported": (
            (tmp_path / "demo.txt").touch() or tmp_path / "demo.txt",
            {},
            r"unsupported format '.txt'; bags are ROS 1 .bag, ROS 2 .db3 or .mcap",
        ),
        "no such file": (tmp_path / "nope.bag", {}, "nope.bag: no such file"),
        "folder without metadata": (
            (tmp_path / "folder").mkdir() or tmp_path / "folder",
            {},
            "a folder without metadata.yaml is not a ROS 2 bag",
        ),
        "no goal": (
            rosbag.write_bag(tmp_path / "nogoal.bag", one, topics=Topics(goals=("/my_goal",))),
            {},
            r"no goal: no message on /move_base_simple/goal or /goal_pose before it; pass a map",
        ),
        "depth encoding": (
            good,
            {"topics": Topics(depth="/scan")},
            "topic '/scan' has type sensor_msgs/msg/LaserScan, expected sensor_msgs/msg/Image",
        ),
    }
    store = rosbag.typestore(1)
    with Writer(tmp_path / "nomsg.bag") as w:
        w.add_connection("/odom", rosbag.ODOMETRY, typestore=store)
    cases["no messages"] = (tmp_path / "nomsg.bag", {}, "the bag holds no messages")
    for what, (path, kwargs, message) in cases.items():
        with pytest.raises(BagError, match=message) as info:
            rosbag.read_bags([path], **kwargs)
        assert "\n" not in str(info.value), what
        assert str(path) in str(info.value), what


def test_export_refuses_bad_requests_and_writes_nothing(tmp_path, demos):
    with pytest.raises(ValueError, match="a ROS 1 bag is a .bag file"):
        rosbag.write_bag(tmp_path / "x.mcap.bag", demos, format="mcap")
    with pytest.raises(ValueError, match=r"drop must be a fraction in \[0, 1\)"):
        rosbag.write_bag(tmp_path / "x.bag", demos, drop=1.5)
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagError, match="exists already"):
        rosbag.write_bag(tmp_path / "exists", demos)
    with pytest.raises(KeyError, match="no channel 'theta'"):
        lasa_like = RawDemos(
            [demos[0].replace(values=demos[0].channels(["x", "y"]), names=["x", "y"], units=["m", "m"], streams={})]
        )
        rosbag.write_bag(tmp_path / "x.bag", lasa_like)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exists"]


def test_raycast_against_an_independent_sampling(task1):
    origins = np.array([[1.0, 3.0], [2.9, 0.5], [4.0, 5.5]])
    angles = np.linspace(-np.pi, np.pi, 37)[None, :].repeat(3, axis=0)
    boxes = (*task1.boxes, *task1.walls)
    d = rosbag.raycast(origins, angles, boxes, 10.0)
    # march along each ray in 1 mm steps until the map's clearance turns negative
    steps = np.arange(0, 10.0, 1e-3)
    for i, o in enumerate(origins):
        for j, a in enumerate(angles[i]):
            pts = o + steps[:, None] * [math.cos(a), math.sin(a)]
            inside = np.flatnonzero(task1.clearance(pts) <= 0)
            assert d[i, j] == pytest.approx(steps[inside[0]] if len(inside) else 10.0, abs=2e-3)
