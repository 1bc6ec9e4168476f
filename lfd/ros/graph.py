"""The ROS 1 graph as lfd's nodes see it: rospy and the message types, the master, stamps and conversions.

The only module that reaches ``rospy`` and the message packages (through :func:`lfd.optional.lazy`, which puts
Debian's :data:`lfd.optional.SYSTEM_SITE` on the path after the environment's packages on first use). The master
is queried over its XML-RPC API with the standard library, so checking for one costs no rospy import.

Conventions
-----------
Stamps are integer nanoseconds (``int``) wherever lfd computes with them: a float of seconds cannot hold a stamp
of a robot's clock (1.7e9 s) to the nanosecond, and an episode's time ``t`` is recovered exactly from the
difference of two stamps (:func:`stamp`, :func:`nanoseconds`).

Scans follow REP 117: ``+inf`` no return within ``range_max``, ``-inf`` something nearer than ``range_min``, NaN
an erroneous reading (ignored). :func:`scan_msg` writes the simulator's ranges that way and :func:`nearest_of`
reads them back into the shortest range and its bearing as :meth:`lfd.world.sim.MultiRobotWorld.obstacle_distance`
gives them (:func:`scan_ranges`: the whole scan); LaserScan carries float32 ranges and angles, so the two agree to
float32's rounding (~1e-7 relative). :func:`through_odometry` and :func:`through_scan` are what the messages make
of the simulator's values, computed without them.
"""

from __future__ import annotations

import json
import logging
import math
import os
import socket
import sys
import time
import warnings
import xmlrpc.client

import numpy as np

from lfd.data.sources.rosbag import yaw_from_quaternion
from lfd.metrics import clip
from lfd.optional import ROS_APT, lazy, require
from lfd.world.maps import Map
from lfd.world.scan import nearest_obstacle

rospy = lazy("rospy")
nav_msgs = lazy("nav_msgs.msg")
sensor_msgs = lazy("sensor_msgs.msg")
geometry_msgs = lazy("geometry_msgs.msg")
std_msgs = lazy("std_msgs.msg")
tf2_msgs = lazy("tf2_msgs.msg")
rosgraph_msgs = lazy("rosgraph_msgs.msg")

__all__ = [
    "RosError",
    "wait_polled",
    "DEFAULT_MASTER",
    "master_uri",
    "master_online",
    "check_master",
    "system_state",
    "topic_types",
    "node_alive",
    "writes_to",
    "free_port",
    "port_free",
    "ros_available",
    "init_node",
    "Say",
    "stamp",
    "nanoseconds",
    "NS",
]

#: Where rospy looks for a master when ROS_MASTER_URI is not set.
DEFAULT_MASTER = "http://localhost:11311"
NS = 1_000_000_000


class RosError(ValueError):
    """A ROS graph lfd cannot work with: no master, a node or topic that is missing or of another type, a port in
    use, a node that died. The message is one line naming the master, topic, node or port."""


def wait_polled(cv, ready, *, timeout: float, timed_out: str, check=None, poll=None, every: float = 0.1):
    """Wait on ``cv`` (a :class:`threading.Condition` the caller holds) until ``ready()`` is truthy; its value.

    ``check()`` runs at every wake before the deadline is looked at (it raises to end the wait: a node that died, a
    stop asked); past ``timeout`` [s], :class:`RosError` with ``timed_out``. ``poll()`` (a ping) is called with the
    lock released, at most once every ``every`` seconds: each answer wakes the wait, and a poll per answer would
    keep the nodes busy answering while the one waited for starts up. Without ``poll`` the wait wakes every 0.1 s.
    """
    deadline = time.monotonic() + timeout
    polled = -math.inf
    while True:
        value = ready()
        if value:
            return value
        if check is not None:
            check()
        now = time.monotonic()
        if now > deadline:
            raise RosError(timed_out)
        if poll is not None and now - polled >= every:
            polled = now
            cv.release()
            try:
                poll()
            finally:
                cv.acquire()
        cv.wait(0.1 if poll is None else max(0.0, polled + every - time.monotonic()))


# ----------------------------------------------------------------------------------------------------- the master
class _Transport(xmlrpc.client.Transport):
    def __init__(self, timeout: float):
        super().__init__()
        self._timeout = timeout

    def make_connection(self, host):
        conn = super().make_connection(host)
        conn.timeout = self._timeout
        return conn


def _proxy(uri: str, timeout: float) -> xmlrpc.client.ServerProxy:
    return xmlrpc.client.ServerProxy(uri, transport=_Transport(timeout))


def master_uri() -> str:
    """The master this process's nodes use: ``ROS_MASTER_URI``, else ROS's default."""
    return os.environ.get("ROS_MASTER_URI") or DEFAULT_MASTER


def _call(uri: str, method: str, *args, timeout: float = 2.0):
    code, message, value = getattr(_proxy(uri, timeout), method)("/lfd", *args)
    if code != 1:
        raise RosError(f"the master at {uri}: {method} failed: {message}")
    return value


def master_online(uri: str | None = None, timeout: float = 1.0) -> bool:
    """Whether a master answers at ``uri`` (default :func:`master_uri`) within ``timeout`` seconds."""
    try:
        _call(uri or master_uri(), "getPid", timeout=timeout)
        return True
    except (OSError, xmlrpc.client.Error, RosError):
        return False


def check_master(uri: str | None = None, timeout: float = 2.0) -> str:
    """The master's URI, or a :class:`RosError` naming it when none answers."""
    uri = uri or master_uri()
    if not master_online(uri, timeout):
        where = "ROS_MASTER_URI" if os.environ.get("ROS_MASTER_URI") else "ROS's default; ROS_MASTER_URI is not set"
        raise RosError(
            f"no ROS master at {uri} ({where}): start one (roscore), or use 'lfd ros try', which starts its own"
        )
    return uri


def system_state(uri: str | None = None) -> tuple[dict, dict]:
    """Publishers and subscribers of every topic on the master: two dicts topic -> list of node names."""
    pubs, subs, _ = _call(uri or master_uri(), "getSystemState")
    return {t: list(n) for t, n in pubs}, {t: list(n) for t, n in subs}


def topic_types(uri: str | None = None) -> dict[str, str]:
    """Topic -> message type (``pkg/Type``) of every published topic."""
    return dict(_call(uri or master_uri(), "getTopicTypes"))


def node_alive(node: str, uri: str | None = None, timeout: float = 1.0) -> bool:
    """Whether the node ``node`` (e.g. ``/lfd_sim``) is registered on the master and answers there."""
    try:
        api = _call(uri or master_uri(), "lookupNode", node, timeout=timeout)
        _call(api, "getPid", timeout=timeout)
        return True
    except (OSError, xmlrpc.client.Error, RosError):
        return False


def writes_to(node: str, topic: str, uri: str | None = None, timeout: float = 1.0) -> list[str]:
    """The nodes to which ``node``'s publisher of ``topic`` writes now (its connections, as the node's own
    ``getBusInfo`` lists them; empty when the node is not registered or does not answer)."""
    try:
        api = _call(uri or master_uri(), "lookupNode", node, timeout=timeout)
        info = _call(api, "getBusInfo", timeout=timeout)
    except (OSError, xmlrpc.client.Error, RosError):
        return []
    return [str(c[1]) for c in info if len(c) > 4 and c[4] == topic]


def port_free(port: int, host: str = "127.0.0.1") -> bool:
    """Whether nothing listens on ``host:port``."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, int(port)))
        except OSError:
            return False
    return True


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nothing listens on now (the kernel's choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def ros_available() -> str | None:
    """None when rospy and the message packages import, else the one line saying how to install them."""
    try:
        for name in ("rospy", "nav_msgs.msg", "sensor_msgs.msg", "geometry_msgs.msg", "tf2_msgs.msg", "rosbag"):
            require(name)
    except ImportError as exc:
        return str(exc).splitlines()[0] if str(exc) else f"ROS 1 is not installed: {ROS_APT}"
    return None


# -------------------------------------------------------------------------------------------------------- nodes
class Say:
    """One-line messages of a node on stderr, ``lfd ros <command>: warning: <what>``, also sent to ``/rosout``
    (rospy's own console copy is turned off, so each appears once)."""

    def __init__(self, prog: str):
        self.prog = prog

    def _rosout(self, level: str, text: str) -> None:
        if rospy.core.is_initialized():
            getattr(rospy, f"log{level}")(text)

    def info(self, text: str) -> None:
        print(f"{self.prog}: {text}", file=sys.stderr, flush=True)
        self._rosout("info", text)

    def warning(self, text: str) -> None:
        print(f"{self.prog}: warning: {text}", file=sys.stderr, flush=True)
        self._rosout("warn", text)


def init_node(name: str, remaps=(), *, anonymous: bool = False, timeout: float = 2.0) -> str:
    """Register this process as the node ``name`` with the master (:func:`check_master` first: rospy would wait
    for one forever), with ROS remappings ``remaps`` (``"odom:=/robot/odom"``, ``"__ns:=/robot"``). rospy's
    signal handlers stay off: lfd's nodes stop on SIGINT and SIGTERM themselves (a last zero command first).
    A process that is a node already (tests, ``lfd ros try``'s coordinator) keeps its name. Returns the node's
    name."""
    if rospy.core.is_initialized():
        return rospy.get_name()
    check_master(timeout=timeout)
    bad = [r for r in remaps if ":=" not in r]
    if bad:
        raise RosError(f"{bad[0]!r} is not a ROS remapping (name:=new_name)")
    # disable_rostime: lfd's nodes time everything by the stamps of the messages (and watchdogs by the wall
    # clock), so they do not subscribe to /clock, which would cost each of them a message per command period.
    rospy.init_node(name, argv=["lfd", *remaps], anonymous=anonymous, disable_signals=True, disable_rostime=True)
    # A node's threads (one per connection) hand each message on; Python's default 5 ms switch interval would
    # let a busy thread hold a waiting one for that long, in a loop whose period is 50 ms.
    sys.setswitchinterval(1e-4)
    for handler in list(logging_handlers()):
        if type(handler).__name__ == "RosStreamHandler":
            logging_handlers().remove(handler)
    return rospy.get_name()


def publisher(name: str, cls, *, latch: bool = False, queue: int | None = None):
    """A rospy Publisher of ``cls`` on ``name`` that writes to its subscribers' sockets in the publishing thread
    (``queue`` None, for the messages of every command period: rospy's queued publishing hands each message to
    another thread, a wait for the GIL on the way), or through a queue of ``queue`` messages."""
    with warnings.catch_warnings():
        # rospy warns about a publisher without a queue size: here that is the point
        warnings.simplefilter("ignore", SyntaxWarning)
        return rospy.Publisher(name, cls, queue_size=queue, latch=latch, tcp_nodelay=True)


def logging_handlers() -> list:
    """The handlers of rospy's ``rosout`` logger (its console copy and the ``/rosout`` publisher)."""
    return logging.getLogger("rosout").handlers


# ------------------------------------------------------------------------------------------------------- stamps
def stamp(ns: int):
    """A ``rospy.Time`` of ``ns`` nanoseconds (int), exactly."""
    secs, nsecs = divmod(int(ns), NS)
    return rospy.Time(secs, nsecs)


def nanoseconds(t) -> int:
    """The nanoseconds (int) of a ``rospy.Time`` or ``Duration``."""
    return int(t.secs) * NS + int(t.nsecs)


def seconds_ns(t: float) -> int:
    """Seconds (float) as whole nanoseconds, rounded to the nearest."""
    return int(round(float(t) * NS))


# ----------------------------------------------------------------------------------------------------- messages
def quaternion(yaw: float):
    half = 0.5 * float(yaw)
    return geometry_msgs.Quaternion(0.0, 0.0, math.sin(half), math.cos(half))


def _set_yaw(q, yaw: float) -> None:
    half = 0.5 * float(yaw)
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(half), math.cos(half)


def _set_stamp(header, ns: int) -> None:
    header.stamp.secs, header.stamp.nsecs = divmod(int(ns), NS)


def yaw_of(q) -> float:
    return float(yaw_from_quaternion(q.x, q.y, q.z, q.w))


def odometry_msg(ns: int, odometry, frame: str, child: str, msg=None):
    """nav_msgs/Odometry of one robot's odometry (5,): x, y [m], theta [rad], v [m/s], ω [rad/s] (body twist);
    ``msg`` (one of these, reused every period: a message costs more to build than to send) is filled instead
    of a new one."""
    x, y, theta, v, w = odometry.tolist() if isinstance(odometry, np.ndarray) else (float(a) for a in odometry)
    if msg is None:
        msg = nav_msgs.Odometry()
        msg.header.stamp = rospy.Time(0, 0)
    _set_stamp(msg.header, ns)
    msg.header.frame_id = frame
    msg.child_frame_id = child
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    _set_yaw(msg.pose.pose.orientation, theta)
    msg.twist.twist.linear.x = v
    msg.twist.twist.angular.z = w
    return msg


def odometry_of(msg) -> tuple[int, np.ndarray]:
    """Stamp [ns] and odometry (5,) of a nav_msgs/Odometry (the body twist's v and ω)."""
    p = msg.pose.pose
    t = msg.twist.twist
    odo = np.array([p.position.x, p.position.y, yaw_of(p.orientation), t.linear.x, t.angular.z], dtype=float)
    return nanoseconds(msg.header.stamp), odo


def scan_msg(ns: int, ranges: np.ndarray, angles: np.ndarray, map: Map, frame: str, msg=None):
    """sensor_msgs/LaserScan of one scan (n,) [m] at ``angles`` (n,) [rad, evenly spaced], REP 117's conventions:
    ranges at ``range_max`` (nothing hit) are ``+inf``, at ``range_min`` (clipped: nearer) ``-inf``; ``msg``
    reused as for :func:`odometry_msg`."""
    s = map.sensor
    r = np.asarray(ranges, dtype=float)
    out = np.where(r >= s.range_max, np.inf, np.where(r <= s.range_min, -np.inf, r))
    if msg is None:
        msg = sensor_msgs.LaserScan()
        msg.header.stamp = rospy.Time(0, 0)
    _set_stamp(msg.header, ns)
    msg.header.frame_id = frame
    msg.angle_min = float(angles[0])
    msg.angle_max = float(angles[-1])
    msg.angle_increment = float((angles[-1] - angles[0]) / (len(angles) - 1)) if len(angles) > 1 else 0.0
    msg.time_increment = 0.0
    msg.scan_time = 1.0 / s.rate
    msg.range_min = s.range_min
    msg.range_max = s.range_max
    msg.ranges = out.tolist()
    return msg


def scan_ranges(msg, map: Map) -> tuple[np.ndarray, np.ndarray]:
    """The ranges (n,) [m] and ray angles (n,) [rad] of a LaserScan as the simulator has them: ``-inf`` (nearer
    than range_min) read ``range_min``, ``+inf`` and NaN (nothing, erroneous) ``range_max``, the rest clipped to
    the map's sensor range."""
    s = map.sensor
    r = np.asarray(msg.ranges, dtype=float)
    r = np.where(r == -np.inf, s.range_min, np.where(np.isfinite(r), r, s.range_max))
    angles = float(msg.angle_min) + np.arange(len(r)) * float(msg.angle_increment)
    return clip(r, s.range_min, s.range_max, out=r), angles


def nearest_of(msg, map: Map) -> tuple[int, float, float]:
    """Stamp [ns], shortest range [m] and its bearing [rad] of a LaserScan (:func:`scan_ranges`); nothing in
    range: ``map.sensor.range_max`` and 0, as the simulator says it."""
    r, angles = scan_ranges(msg, map)
    if len(r) == 0:
        return nanoseconds(msg.header.stamp), float(map.sensor.range_max), 0.0
    d, b = nearest_obstacle(map, r[None, :], angles)
    return nanoseconds(msg.header.stamp), float(d[0]), float(b[0])


def through_odometry(odometry) -> np.ndarray:
    """Odometry rows (n, 5) as a drive node reads them after :func:`odometry_msg` and :func:`odometry_of`: the
    heading through the quaternion and back, the rest (float64 fields) unchanged."""
    odo = np.array(odometry, dtype=float, copy=True).reshape(-1, 5)
    for row in odo:
        half = 0.5 * float(row[2])
        row[2] = yaw_from_quaternion(0.0, 0.0, math.sin(half), math.cos(half))
    return odo


def through_scan(map: Map, ranges) -> np.ndarray:
    """Scans (n, n_rays) [m] as a drive node reads them after :func:`scan_msg` and :func:`scan_ranges`: float32
    ranges, REP 117's infinities back at the sensor's limits, clipped to its range."""
    s = map.sensor
    r = np.asarray(ranges, dtype=float)
    out = np.where(r >= s.range_max, s.range_max, np.where(r <= s.range_min, s.range_min, r.astype(np.float32)))
    return np.clip(out.astype(float), s.range_min, s.range_max)


def twist_msg(v: float, w: float, msg=None):
    msg = geometry_msgs.Twist() if msg is None else msg
    msg.linear.x = float(v)
    msg.angular.z = float(w)
    return msg


def twist_stamped(ns: int, frame: str, v: float, w: float):
    msg = geometry_msgs.TwistStamped()
    msg.header.stamp = stamp(ns)
    msg.header.frame_id = frame
    msg.twist = twist_msg(v, w)
    return msg


def twist_of(msg) -> tuple[float, float]:
    return float(msg.linear.x), float(msg.angular.z)


def transform(
    ns: int, parent: str, child: str, x: float = 0.0, y: float = 0.0, yaw: float = 0.0, z: float = 0.0, msg=None
):
    """geometry_msgs/TransformStamped: ``child`` in ``parent`` at (x, y, z) [m], turned by yaw [rad]; ``msg``
    reused as for :func:`odometry_msg`."""
    if msg is None:
        msg = geometry_msgs.TransformStamped()
        msg.header.stamp = rospy.Time(0, 0)
    _set_stamp(msg.header, ns)
    msg.header.frame_id = parent
    msg.child_frame_id = child
    msg.transform.translation.x, msg.transform.translation.y = float(x), float(y)
    msg.transform.translation.z = float(z)
    _set_yaw(msg.transform.rotation, yaw)
    return msg


def tf_msg(*transforms):
    return tf2_msgs.TFMessage(list(transforms))


def clock_msg(ns: int, msg=None):
    if msg is None:
        msg = rosgraph_msgs.Clock(rospy.Time(0, 0))
    msg.clock.secs, msg.clock.nsecs = divmod(int(ns), NS)
    return msg


def path_msg(ns: int, frame: str, xy: np.ndarray):
    """nav_msgs/Path through the points ``xy`` (n, 2) [m], each pose facing the next one."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    step = np.diff(xy, axis=0)
    heading = np.arctan2(step[:, 1], step[:, 0]) if len(step) else np.zeros(0)
    heading = np.append(heading, heading[-1] if len(heading) else 0.0)
    msg = nav_msgs.Path()
    msg.header.stamp = stamp(ns)
    msg.header.frame_id = frame
    for (x, y), yaw in zip(xy.tolist(), heading.tolist()):
        pose = geometry_msgs.PoseStamped()
        pose.header = msg.header
        pose.pose.position.x, pose.pose.position.y = x, y
        pose.pose.orientation = quaternion(yaw)
        msg.poses.append(pose)
    return msg


def pose_of(msg) -> np.ndarray:
    """x, y [m], yaw [rad] (3,) of a geometry_msgs/PoseStamped or PoseWithCovarianceStamped."""
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    return np.array([pose.position.x, pose.position.y, yaw_of(pose.orientation)], dtype=float)


def pose_stamped(ns: int, frame: str, x: float, y: float, yaw: float = 0.0):
    msg = geometry_msgs.PoseStamped()
    msg.header.stamp = stamp(ns)
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y = float(x), float(y)
    msg.pose.orientation = quaternion(yaw)
    return msg


def string_msg(payload: dict):
    """std_msgs/String holding ``payload`` as JSON (floats written exactly: Python's repr round-trips)."""
    return std_msgs.String(json.dumps(payload, allow_nan=True))


def payload_of(msg) -> dict:
    """The JSON object of a std_msgs/String, or a :class:`RosError` saying it is not one."""
    try:
        value = json.loads(msg.data)
    except json.JSONDecodeError as exc:
        raise RosError(f"not a JSON message: {exc}") from None
    if not isinstance(value, dict):
        raise RosError(f"not a JSON object: {msg.data[:60]!r}")
    return value


# Message classes by the name lfd's nodes use for them (resolved on first use).
def message_class(name: str):
    module, _, cls = name.partition("/")
    return getattr(
        {
            "nav_msgs": nav_msgs,
            "sensor_msgs": sensor_msgs,
            "geometry_msgs": geometry_msgs,
            "std_msgs": std_msgs,
            "tf2_msgs": tf2_msgs,
            "rosgraph_msgs": rosgraph_msgs,
        }[module],
        cls,
    )
