"""``lfd ros demonstrate``: the costmap demonstrator as a node driving the sim node, recorded with ``rosbag``.

The demonstrations are ``lfd demos``' (:func:`lfd.world.demonstrator.record_demonstrations`): the same draws from
``--seed`` (start in the map's start region, heading, idle time before and after, noise seed; a start with no path
is skipped and counted as a retry), the same planner and path follower. What differs is where the robot is: the
sim node of the graph, which the demonstrator drives over ``cmd_vel`` from the ``odom`` it publishes, so the
recording is a robot's: ``odom``, ``scan``, ``cmd_vel``, ``/tf``, ``/tf_static`` and a ``move_base_simple/goal``
at each demonstration's start (``lfd import --split goal`` cuts the bag there). Each command also goes out as a
geometry_msgs/TwistStamped on ``cmd_vel_stamped``, stamped with the odometry it answers: a bag times a Twist by
the recorder's clock when it arrived, and in lockstep that clock (the sim's, over another connection) can lag a
period behind, giving two commands one time; import the stamped copy (``--cmd-vel-topic cmd_vel_stamped``).

Each demonstration is one episode of the sim node that does not stop at the goal: the robot stands still for the
idle time, drives, arrives, stands still again; then the next start ends it. With ``bag`` the node runs
``rosbag record`` on those topics for the whole session and closes the bag at the end.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lfd.ros import graph
from lfd.ros.graph import NS, RosError, Say, rospy
from lfd.ros.launch import ProcessGroup
from lfd.world.demonstrator import Costmap, DemonstrationError, PathFollower, draw_attempt, plan_path
from lfd.world.maps import Map

__all__ = ["Draw", "draws", "Demonstrator", "RECORDED"]

#: Topics ``rosbag record`` keeps (relative ones in the demonstrator's namespace).
RECORDED = ("odom", "scan", "cmd_vel", "cmd_vel_stamped", "move_base_simple/goal", "/tf", "/tf_static")


@dataclass(frozen=True)
class Draw:
    """One demonstration to give: start (3,), idle seconds before and after, noise seed, planned path (n, 2)."""

    start: np.ndarray
    idle_before: float
    idle_after: float
    noise_seed: int
    path: np.ndarray


def draws(map: Map, n: int, seed: int, *, heading_spread: float = math.pi / 4, max_retries: int = 10):
    """``n`` demonstrations drawn as :func:`lfd.world.demonstrator.record_demonstrations` draws them (one
    ``default_rng(seed)`` stream, a start without a path skipped); the number of skipped starts."""
    rng = np.random.default_rng(seed)
    cm = Costmap(map)
    out: list[Draw] = []
    skipped = 0
    while len(out) < n:
        start, idle_before, idle_after, noise_seed = draw_attempt(rng, map, heading_spread)
        try:
            path = plan_path(map, start[:2], costmap=cm)
        except DemonstrationError as exc:
            skipped += 1
            if skipped > max_retries:
                raise DemonstrationError(f"more than {max_retries} starts without a path; the last: {exc}") from None
            continue
        out.append(Draw(start, idle_before, idle_after, noise_seed, path))
    return out, skipped


class Demonstrator:
    """The demonstrator node: give each :class:`Draw` to the sim node and drive it (see the module docstring).

    Parameters
    ----------
    map : Map
    demos : list of Draw
    cruise_speed : float
        The path follower's [m/s].
    say : Say, optional
    """

    def __init__(self, map: Map, demos: list[Draw], *, cruise_speed: float = 0.5, say: Say | None = None):
        self.map = map
        self.demos = list(demos)
        self.cruise_speed = float(cruise_speed)
        self.say = say or Say("lfd ros demonstrate")
        self.period_ns = int(round(NS / map.command_rate))
        self._odom: queue.Queue = queue.Queue()
        self._cv = threading.Condition()
        self._events: dict = {}
        self._pongs: list[dict] = []
        self._stopping = False

    def connect(self) -> None:
        Pub = rospy.Publisher
        self.pub_cmd = Pub("cmd_vel", graph.geometry_msgs.Twist, queue_size=10, tcp_nodelay=True)
        self.pub_stamped = Pub("cmd_vel_stamped", graph.geometry_msgs.TwistStamped, queue_size=10)
        self.pub_goal = Pub("move_base_simple/goal", graph.geometry_msgs.PoseStamped, queue_size=5, latch=True)
        self.pub_start = Pub("lfd/start", graph.std_msgs.String, queue_size=20)
        rospy.Subscriber("odom", graph.nav_msgs.Odometry, self._on_odom, queue_size=50, tcp_nodelay=True)
        rospy.Subscriber("lfd/episode", graph.std_msgs.String, self._on_episode, queue_size=50, tcp_nodelay=True)

    def _on_odom(self, msg) -> None:
        self._odom.put(graph.odometry_of(msg))

    def _on_episode(self, msg) -> None:
        try:
            payload = graph.payload_of(msg)
        except RosError:
            return
        with self._cv:
            event = payload.get("event")
            if event == "pong":
                self._pongs.append(payload["links"])
            elif event in ("start", "end"):
                self._events[event, payload.get("index")] = payload
            self._cv.notify_all()

    def stop(self) -> None:
        with self._cv:
            self._stopping = True
            self._cv.notify_all()
        self._odom.put(None)

    def _send(self, payload: dict) -> None:
        self.pub_start.publish(graph.string_msg(payload))

    def wait_ready(self, recorder: bool, timeout: float = 60.0) -> None:
        """Ping the sim node until its odometry reaches this node (and the recorder), its episodes this node, and
        this node's commands (and goals) the sim node (and the recorder)."""
        extra = 1 if recorder else 0

        def ready():
            links = next(
                (
                    p
                    for p in self._pongs
                    if p.get("odom", 0) >= 1 + extra and p.get("scan", 0) >= extra and p.get("episode", 0) >= 1
                ),
                None,
            )
            if (
                links is not None
                and self.pub_cmd.get_num_connections() >= 1 + extra
                and self.pub_goal.get_num_connections() >= extra
                and self.pub_stamped.get_num_connections() >= extra
            ):
                return True
            self._pongs.clear()
            return False

        with self._cv:
            graph.wait_polled(
                self._cv,
                ready,
                timeout=timeout,
                timed_out=f"the sim node (on {rospy.resolve_name('lfd/start')}) did not answer within {timeout:g} s: "
                "start one with 'lfd ros sim'",
                check=self._check_stopping,
                poll=lambda: self._send({"ping": True}),
                every=0.2,  # the demonstrator's pings: one per 0.2 s
            )

    def _check_stopping(self) -> None:
        if self._stopping:
            raise KeyboardInterrupt

    def _wait_event(self, key, timeout: float):
        with self._cv:
            return graph.wait_polled(
                self._cv,
                lambda: self._events.pop(key, None),
                timeout=timeout,
                timed_out=f"no {key[0]} of episode {key[1]} from the sim node within {timeout:g} s",
                check=self._check_stopping,
            )

    def run(self) -> list[dict]:
        """Give every demonstration; per demonstration its start, idle times, arrival time [s] and outcome."""
        m = self.map
        dt = self.period_ns / NS
        report = []
        for i, demo in enumerate(self.demos):
            limit = m.time_limit + demo.idle_before + demo.idle_after + 5.0
            self._send(
                {
                    "index": i,
                    "pose": demo.start.tolist(),
                    "seed": demo.noise_seed,
                    "stop_at_goal": False,
                    "time_limit": limit,
                }
            )
            start = self._wait_event(("start", i), 60.0)
            t0 = int(start["stamp"])
            self.pub_goal.publish(graph.pose_stamped(t0, "map", *m.goal))
            follower = PathFollower(
                demo.path, cruise_speed=self.cruise_speed, v_max=m.robot.v_max, omega_max=m.robot.omega_max, dt=dt
            )
            n_before = int(round(demo.idle_before / dt))
            n_after = int(round(demo.idle_after / dt))
            arrived = None
            outcome = "given"
            while True:
                with self._cv:
                    end = self._events.pop(("end", i), None)
                if end is not None:
                    outcome = end["outcome"]
                    self.say.warning(
                        f"demonstration {i} from ({demo.start[0]:.3f}, {demo.start[1]:.3f}) ended: {outcome} "
                        "(the bag holds it)"
                    )
                    break
                try:
                    item = self._odom.get(timeout=1.0)
                except queue.Empty:
                    continue
                if item is None:
                    raise KeyboardInterrupt
                ns, odo = item
                if ns < t0:
                    continue
                k = int(round((ns - t0) / self.period_ns))
                if arrived is not None and k - arrived >= n_after:
                    break
                if k < n_before:
                    v, w = 0.0, 0.0
                else:
                    v, w = follower.command(odo[:3])
                    if follower.arrived and arrived is None and v == 0.0 and w == 0.0:
                        arrived = k
                self.pub_cmd.publish(graph.twist_msg(v, w))
                self.pub_stamped.publish(graph.twist_stamped(ns, "base_footprint", v, w))
            report.append(
                {
                    "start": demo.start.tolist(),
                    "idle_before": demo.idle_before,
                    "idle_after": demo.idle_after,
                    "arrival_time": None if arrived is None else arrived * dt,
                    "outcome": outcome if outcome != "given" else "goal",
                }
            )
        self._send({"stop": True})
        if self.demos:
            self._wait_event(("end", len(self.demos) - 1), 60.0)
        return report


def record_bag(group: ProcessGroup, path: str | Path):
    """Start ``rosbag record`` of :data:`RECORDED` (resolved as this node resolves them, its ``/clock`` too: the
    recorder stamps by the sim's clock) into ``path`` as a process of ``group``; stop it with :func:`stop_bag`."""
    topics = [rospy.resolve_name(t) for t in RECORDED]
    clock = rospy.resolve_name("/clock")
    remap = [f"/clock:={clock}"] if clock != "/clock" else []
    return group.start("rosbag_record", ["rosbag", "record", "-O", str(path), "--tcpnodelay", *topics, *remap])


def stop_bag(group: ProcessGroup, child, path: str | Path, timeout: float = 30.0) -> Path:
    """Stop the recorder (SIGINT: it closes the bag) and return the bag, or a :class:`RosError` saying why not.

    ``rosbag record`` is a wrapper that hands SIGINT to the recorder and leaves without waiting for it; the bag is
    complete when the recorder has renamed ``<bag>.active`` to ``<bag>``."""
    group.stop_child(child, 2, timeout)
    path = Path(path)
    active = path.with_name(path.name + ".active")
    deadline = time.monotonic() + timeout
    while (active.exists() or not path.is_file()) and time.monotonic() < deadline:
        time.sleep(0.05)
    if active.exists() or not path.is_file():
        raise RosError(f"rosbag record did not write {path}: {child.last_line() or 'no output'}")
    return path
