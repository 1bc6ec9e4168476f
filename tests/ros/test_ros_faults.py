"""Faults on a real ROS graph: the watchdogs (a killed drive node stops the simulated robot within 0.6 s of its
last command, a killed sim node makes the drive node command zero), ``lfd ros try`` leaving no process behind on
SIGTERM or when a node dies, and bad input as one line: no master, a model of another map, a port in use, a topic
of another type, a goal that cannot be reached."""

import os
import signal
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from lfd.cli.main import main
from lfd.models.mixture import Mixture
from lfd.ros import graph
from lfd.ros.drive import DriveNode
from lfd.ros.session import DRIVE, SIM, Session
from lfd.world.maps import load_map

try:
    import psutil
except ImportError:  # the tests read /proc instead
    psutil = None

pytestmark = pytest.mark.ros


#: What reading a process that just ended raises.
GONE = (OSError,) + ((psutil.Error,) if psutil is not None else ())


def descendants(pid: int) -> list[int]:
    """Every process below ``pid``."""
    if psutil is not None:
        try:
            return [p.pid for p in psutil.Process(pid).children(recursive=True)]
        except psutil.NoSuchProcess:
            return []
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parents[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    out, todo = [], [pid]
    while todo:
        kids = [p for p, parent in parents.items() if parent == todo.pop()]
        out += kids
        todo += kids
    return out


def cmdline(pid: int) -> str:
    """The command line of ``pid`` ('' once it is gone)."""
    try:
        if psutil is not None:
            return " ".join(psutil.Process(pid).cmdline())
        return Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " ")
    except GONE:
        return ""


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie does not)."""
    if psutil is not None:
        try:
            return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            return False
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


class Listener:
    """Records the Twists on ``cmd_vel`` (arrival [monotonic s], v, ω), the Odometry on ``odom`` (arrival, stamp
    [ns], v, ω), the arrivals of the scans and the stamps of the episodes' starts (by tag) of a namespace."""

    def __init__(self, ns: str):
        rospy = graph.rospy
        self.lock = threading.Lock()
        self.cmds, self.odom, self.scans, self.starts = [], [], [], {}
        self.subs = [
            rospy.Subscriber(f"{ns}/lfd/episode", graph.std_msgs.String, self._episode),
            rospy.Subscriber(f"{ns}/cmd_vel", graph.geometry_msgs.Twist, self._cmd, tcp_nodelay=True),
            rospy.Subscriber(f"{ns}/odom", graph.nav_msgs.Odometry, self._odom, tcp_nodelay=True),
            rospy.Subscriber(f"{ns}/scan", graph.sensor_msgs.LaserScan, self._scan, tcp_nodelay=True),
        ]

    def _cmd(self, msg):
        with self.lock:
            self.cmds.append((time.monotonic(), msg.linear.x, msg.angular.z))

    def _episode(self, msg):
        payload = graph.payload_of(msg)
        if payload.get("event") == "start":
            with self.lock:
                self.starts[payload.get("tag")] = payload["stamp"]

    def _scan(self, msg):
        with self.lock:
            self.scans.append(time.monotonic())

    def _odom(self, msg):
        ns, odo = graph.odometry_of(msg)
        with self.lock:
            self.odom.append((time.monotonic(), ns, odo[3], odo[4]))

    def wait(self, ready, what: str, timeout: float = 60.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                value = ready(self)
            if value:
                return value
            time.sleep(0.02)
        raise AssertionError(what)

    def close(self):
        for s in self.subs:
            s.unregister()


def moving(tag: str):
    """Whether the robot moves in the episode ``tag``."""

    def ready(listener) -> bool:
        t0 = listener.starts.get(tag)
        return t0 is not None and sum(o[1] >= t0 for o in listener.odom) > 5 and listener.odom[-1][2] > 0.1

    return ready


def test_the_watchdogs_stop_the_robot_when_a_node_dies(ros_master, tmp_path, task1_model):
    ns = "/watchdog"
    sim_args = ["sim", "--task", "task1", "--clock", "realtime"]
    with Session(master=ros_master, namespace=ns, log_dir=tmp_path) as session:
        listener = Listener(ns)
        session.start_node(SIM, sim_args)
        # the drive node takes its settings from its private ROS parameters
        for name, value in (("task", "task1"), ("model", str(task1_model)), ("policy", "time")):
            graph.rospy.set_param(f"{ns}/{DRIVE}/{name}", value)
        drive = session.start_node(DRIVE, ["drive"])
        session.wait_ready()
        start = {"pose": [1.0, 3.0, 0.0], "stop_at_goal": True}

        # the sim node dies: the drive node commands zero once odometry has been silent for 0.5 s
        session.send({**start, "index": 1, "tag": "killed-sim"})
        listener.wait(moving("killed-sim"), "the robot never moved")
        listener.wait(lambda lst: lst.cmds and lst.cmds[-1][1] > 0.1, "no command")
        killed = time.monotonic()
        session.stop_node(SIM, kill=True)
        zero = listener.wait(
            lambda lst: next((c for c in lst.cmds if c[0] > killed and c[1] == 0.0 and c[2] == 0.0), None),
            "the drive node never commanded zero",
            5.0,
        )
        silent = min(listener.odom[-1][0], listener.scans[-1])
        # the watchdog's deadline is 0.5 s after the older of the last odometry and the last scan (both came
        # before the kill); the slack is the scheduling of a loaded machine, not the watchdog's
        assert zero[0] - silent >= 0.5 - 0.02
        assert zero[0] - killed <= 0.5 + 0.5, zero[0] - killed
        # (the warning follows the zero command)
        listener.wait(lambda _: "zero velocity" in drive.log.read_text(), "no warning of the drive node", 5.0)
        assert f"time policy of {task1_model} on task1" in drive.log.read_text()

        # a new sim node, the same drive node: the drive node dies, the sim holds its last command for 0.6 s,
        # then stops the robot
        sim = session.start_node(SIM, sim_args)
        session.wait_ready()
        with listener.lock:  # (the new sim's clock starts again)
            listener.cmds, listener.odom, listener.scans, listener.starts = [], [], [], {}
        session.send({**start, "index": 2, "tag": "killed-drive"})
        listener.wait(moving("killed-drive"), "the robot never moved again")
        session.stop_node(DRIVE, kill=True)
        killed = listener.odom[-1][1]
        # 1.2 s of the sim's clock (a loaded machine's sim falls behind the wall clock rather than skip periods)
        listener.wait(lambda lst: lst.odom[-1][1] > killed + 1.2e9, "the sim stopped publishing")
        session.send({"stop": True})
        end = session._wait(lambda: session._ends.pop("killed-drive", None), "no end of the episode", 30.0)
        # (a drive node starved of the CPU for 0.6 s on a loaded machine trips the watchdog earlier too)
        last, stopped = end["watchdog"][-1]
        assert (end["stamp"] + last * 1e9 <= killed + 1e3) and (end["stamp"] + stopped * 1e9 > killed - 0.6e9)
        # the last command held for 0.6 s of the sim's clock (the periods are its own), then zero
        assert abs(stopped - last - 0.6) < 1e-9
        t0 = end["stamp"]
        odom = np.array([[(ns_ - t0) / 1e9, v, w] for _, ns_, v, w in listener.odom if ns_ >= t0])
        held = odom[(odom[:, 0] > last) & (odom[:, 0] <= stopped)]  # on the last command
        after = odom[odom[:, 0] >= stopped + 0.25]
        assert held[:, 1].max() > 0.1 and len(after) > 5
        assert np.abs(after[:, 1]).max() < 0.01 and np.abs(after[:, 2]).max() < 0.01
        assert "stopping the robot" in sim.log.read_text()
        listener.close()
        pids = session.group.pids()
    assert not [p for p in pids if alive(p)]


def started_by(pid: int, before: set[int], names=("rosmaster", "ros sim", "ros drive")) -> list[int]:
    """The processes below ``pid`` that are not in ``before`` and run one of ``names``."""
    return [k for k in descendants(pid) if k not in before and any(n in cmdline(k) for n in names)]


def wait_for(find, what: str, timeout: float = 120.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = find()
        if found:
            return found
        time.sleep(0.02)
    raise AssertionError(what)


@pytest.mark.parametrize("how", ["SIGTERM", "node death"])
def test_lfd_ros_try_stops_everything_it_started(ros_master, capsys, task1_model, how):
    """``lfd ros try`` (in this process) gets SIGTERM, or its drive node is killed, as soon as its nodes run (still
    starting: they have no handlers of their own yet): one line, and no process left."""
    me = os.getpid()
    before = set(descendants(me))
    done = threading.Event()
    seen = []

    def strike():
        seen.extend(wait_for(lambda: len(k := started_by(me, before)) >= 2 and k, "lfd ros try started no nodes"))
        if how == "node death":
            os.kill(next(k for k in seen if "ros drive" in cmdline(k)), signal.SIGKILL)
        # SIGTERM only while 'lfd ros try' handles it (its one start, in real time, lasts 20 s)
        elif not done.is_set() and signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, None, original):
            os.kill(me, signal.SIGTERM)

    original = signal.getsignal(signal.SIGTERM)
    thread = threading.Thread(target=strike, daemon=True)
    thread.start()
    args = ["ros", "try", "--task", "task1", "--model", str(task1_model), "--starts", "1", "--regions", "demo"]
    try:
        with warnings.catch_warnings():  # (rospy's own, which pytest would show)
            warnings.simplefilter("ignore", DeprecationWarning)
            code = main([*args, "--clock", "realtime", "--namespace", f"/try_{how.replace(' ', '_')}"])
    finally:
        done.set()
    thread.join(5)
    err = capsys.readouterr().err.splitlines()
    if how == "SIGTERM":
        assert code == 130 and err == ["lfd ros try: interrupted"], err
    else:
        assert code == 2 and len(err) == 1, err
        assert err[0].startswith("lfd ros try: error: lfd_drive was killed by signal 9"), err
    assert len(seen) >= 2 and not [k for k in descendants(me) if k not in before]


def test_bad_input_is_one_line(ros_master, tmp_path, task1_model, capsys, monkeypatch):
    port = int(ros_master.rsplit(":", 1)[1])
    before = set(descendants(os.getpid()))
    base = ["ros", "try", "--task", "task1", "--model", str(task1_model), "--starts", "1", "--regions", "demo"]
    # a master that is not there
    monkeypatch.setenv("ROS_MASTER_URI", f"http://127.0.0.1:{graph.free_port()}")
    assert main(base) == 2
    monkeypatch.setenv("ROS_MASTER_URI", ros_master)
    # a model of another map, a port in use: refused before anything starts
    assert main(["ros", "try", "--task", "task2", "--model", str(task1_model), "--starts", "1"]) == 2
    assert main([*base, "--own-master", "--port", str(port)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3, err
    assert not [k for k in descendants(os.getpid()) if k not in before]  # nothing started, nothing left
    assert err[0].startswith("lfd ros try: error: no ROS master at http://127.0.0.1:") and "roscore" in err[0]
    assert "fitted on demonstrations of task1, not of task2" in err[1]
    assert err[2] == (
        f"lfd ros try: error: port {port} is in use (another master? another 'lfd ros try'?): leave out --port for "
        f"a free one, or set ROS_MASTER_URI=http://127.0.0.1:{port} to use the master there"
    )

    # a topic of another type, a goal off the map or in an obstacle
    graph.init_node("lfd_test", anonymous=True)
    wrong = graph.publisher("/odom", graph.std_msgs.String, latch=True, queue=1)
    deadline = time.monotonic() + 10
    while "/odom" not in graph.topic_types() and time.monotonic() < deadline:
        time.sleep(0.05)
    m = load_map("task1")
    node = DriveNode(m, "time", Mixture.load(task1_model))
    with pytest.raises(
        graph.RosError, match=r"^topic /odom is published as std_msgs/String, expected nav_msgs/Odometry$"
    ):
        node.connect()
    wrong.unregister()
    for x, y in ((7.0, 3.0), (3.25, 3.0), (3.6, 3.0)):
        node._on_goal(graph.pose_stamped(0, "map", x, y))
    err = capsys.readouterr().err.splitlines()
    assert err == [
        "lfd ros drive: warning: /move_base_simple/goal: goal (7.000, 3.000) is outside map 'task1''s arena: ignored",
        "lfd ros drive: warning: /move_base_simple/goal: goal (3.250, 3.000) is unreachable: inside an obstacle, "
        "closer than the robot's radius 0.177 m: ignored",
        "lfd ros drive: warning: /move_base_simple/goal: goal (3.600, 3.000) is unreachable: 0.100 m from an "
        "obstacle, closer than the robot's radius 0.177 m: ignored",
    ]
    assert np.array_equal(node.policy.goal, m.goal)
