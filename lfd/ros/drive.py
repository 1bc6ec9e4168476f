"""``lfd ros drive``: a learned policy on a ROS graph, turning ``odom`` and ``scan`` into ``cmd_vel``.

The node runs what ``lfd rollout`` runs on board each robot: the very policy objects
(:func:`lfd.policies.registry.make_policy` of the model on the map: its goal, the robot's limits, the sensor) on
an :class:`lfd.evaluation.onboard.Onboard` of its own (localisation under odometry noise, the moving obstacles
tracked from the scan or, for studies, the map's), fed with the messages' odometry and whole scans: the
observation :func:`lfd.evaluation.rollout.evaluate` hands the policy, one robot at a time.

Topics (relative to the node's namespace)
-----------------------------------------
in  ``odom``                    nav_msgs/Odometry: the pose (x, y, yaw) and body twist (v, ω) of the robot's
                                (wheel) odometry; each one at least a command period after the last command asks
                                for the next; the localisation integrates the twist (the pose only where the
                                episode has no odometry noise, or with ``localisation="odometry"``);
in  ``scan``                    sensor_msgs/LaserScan: the whole scan (REP 117: ``-inf`` nearer than
                                ``range_min``, ``+inf`` and NaN nothing), weighed by the particle filter and the
                                tracker once, when it comes, and handed to the policy until the next;
in  ``move_base_simple/goal``   geometry_msgs/PoseStamped (RViz's "2D Nav Goal"): a new goal, and an episode
                                from the next odometry; one outside the arena or in an obstacle is refused;
in  ``lfd/episode``             the sim node's episodes (:mod:`lfd.ros.sim`): each start resets the policy and
                                the on-board perception at its start pose (with the episode's noise and noise
                                seed, whose perception stream :func:`lfd.evaluation.onboard.perception_seeds`
                                gives, and its moving box), its t = 0 the start's stamp; without a sim node (a
                                real robot) an episode starts at the first odometry and scan, and at each goal,
                                and reads the odometry's pose (no noise is known to it: localise upstream, e.g.
                                AMCL into the map's frame, ``docs/notes/ros.md``);
out ``cmd_vel``                 geometry_msgs/Twist, one per command period; zero at the goal, at shutdown, and
                                when odometry or scan stop for :data:`WATCHDOG` (0.5 s, one warning);
out ``lfd/path``                nav_msgs/Path (latched): the path the model retrieves (the GMR mean) for RViz;
out ``lfd/drive_stats``         std_msgs/String, JSON, after each episode: per command period the time from the
                                arrival of its last input (and of its scan) to the publish of its command, and
                                the on-board step alone (perception and policy) [ms].

Settings: the map is the node's for its life; the model, the policy, what the robot knows and the recording can
change between episodes (:meth:`DriveNode.use`): ``lfd ros drive`` re-reads those of its private ROS parameters
that no option fixes at each start of a sim node's episode, so one node drives ``lfd ros try``'s policies in turn.

Lockstep: when the sim node's episode says ``"clock": "lockstep"``, a period's command waits for the scan stamped
with its odometry when the map's sensor takes one then (the rollout's schedule: every ``command_rate /
sensor.rate`` periods from t = 0), and an odometry that does not follow the last one by a command period belongs
to the next episode, answered once its start has come. The sim does not move without a command there, so the
watchdog only warns. A sim episode's time is its period's, ``k`` command periods of the map's time steps (the
simulator's clock, exactly); a robot's own episodes time by the stamps.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lfd.evaluation.onboard import Onboard, check_localisation, check_obstacles, perception_seeds
from lfd.models.gmr import GMR
from lfd.policies.base import ROBOT_0, Observation, Policy
from lfd.policies.registry import make_policy
from lfd.ros import graph
from lfd.ros.graph import NS, RosError, Say, rospy
from lfd.ros.names import WATCHDOG
from lfd.viz.recording import Recorder
from lfd.world.maps import Map
from lfd.world.perception.field import nearest_reading
from lfd.world.scan import ray_angles

__all__ = ["WATCHDOG", "DriveNode", "ThroughMessages", "build_policy", "retrieved_path"]


def build_policy(kind: str, model, map: Map, options: dict | None = None) -> Policy:
    """The policy ``kind`` of ``model`` on ``map`` (``options``: :func:`lfd.policies.registry.make_policy`'s, such
    as the stable policy's ``obstacles``), as :func:`lfd.pipeline.stages.closed_loop` makes it for every condition:
    the moving obstacles come from the on-board tracks."""
    return make_policy(kind, model, map, **dict(options or {}))


class ThroughMessages:
    """A world (an :class:`lfd.world.sim.MultiRobotWorld`) as the drive node receives it through the sim node's
    messages: each odometry's heading through a quaternion and back (:func:`lfd.ros.graph.through_odometry`),
    each scan through a LaserScan's float32 ranges (:func:`lfd.ros.graph.through_scan`); everything else is the
    world's. :func:`lfd.evaluation.rollout.run_in_world` of it is, step for step and bit for bit, the lockstep
    episode on the graph (the drive node times a sim episode by its period, as the world does, and reads the
    map's ray angles): what is left between ``lfd ros try`` and ``lfd rollout`` is this encoding.

    The drive node reads the sim's wheel odometry, whose pose under noise is dead-reckoned; only the
    ``"odometry"`` localisation, a study of noise without drift, reads that pose (the rollout's is the true one).
    """

    def __init__(self, world):
        self._world = world

    def __getattr__(self, name):
        return getattr(self._world, name)

    def odometry(self) -> np.ndarray:
        return graph.through_odometry(self._world.odometry())

    def depth_scan(self) -> np.ndarray:
        return graph.through_scan(self._world.map, self._world.depth_scan())


def retrieved_path(policy: Policy, model, map: Map, n: int = 200) -> np.ndarray | None:
    """The path (n, 2) [m] the model retrieves: the stable policy's learned path, else the GMR mean of the
    position (or of the goal delta) over the model's time axis; None when the model has neither."""
    path = getattr(policy, "path", None)
    if path is not None:
        return np.asarray(path, dtype=float) + np.asarray(policy.goal, dtype=float)
    duration = getattr(model, "info", {}).get("duration")
    if not duration:
        return None
    t = np.linspace(0.0, float(duration), n)[:, None]
    for output, sign in (("position", 1.0), ("goal_delta", -1.0)):
        try:
            mean, _ = GMR(model, "t", (output,)).predict(t)
        except ValueError:
            continue
        return mean[:, :2] if sign > 0 else np.asarray(map.goal, dtype=float) - mean[:, :2]
    return None


@dataclass
class _Episode:
    index: int
    t0: int  # stamp [ns] of t = 0
    start: np.ndarray
    lockstep: bool
    policy: Policy
    own: bool  # started by the drive node itself (no sim node's episode)
    steps: int = 0  # the sim's physics steps per command period (0: time by the stamps)
    sensed: int | None = None  # stamp [ns] of the last scan the perception took
    ranges: np.ndarray | None = None  # that scan (n_rays,) [m], at ``angles``
    angles: np.ndarray | None = None
    nearest: tuple = (math.inf, 0.0)  # its shortest range [m] and bearing [rad]
    begun: float = field(default_factory=time.monotonic)
    last: int | None = None  # stamp [ns] of the last odometry answered
    done: bool = False
    log: list = field(default_factory=list)  # t, x, y, theta, v, omega per command
    latency: list = field(default_factory=list)
    scan_latency: list = field(default_factory=list)
    step: list = field(default_factory=list)


class DriveNode:
    """The policy node (the module docstring).

    Parameters
    ----------
    map : Map
        The robot's map: goal, limits, sensor, command rate.
    kind : str
        The policy's name (:data:`lfd.policies.registry.POLICIES`).
    model
        What the policy runs (a fitted mixture; for "stable" also a StableDS).
    options : dict, optional
        ``make_policy``'s keyword arguments.
    obstacles, localisation : str
        What the robot knows of the moving obstacles and how it localises under odometry noise
        (:mod:`lfd.evaluation.onboard`), as ``lfd rollout``'s options.
    watchdog : float
        Seconds of silence of odometry or scan before zero is commanded.
    say : Say, optional
    rrd : path, optional
        Write the run (each episode's path and commands) to this rerun recording, closed at shutdown (or when
        :meth:`use` names another).
    """

    def __init__(
        self,
        map: Map,
        kind: str,
        model,
        *,
        options: dict | None = None,
        obstacles: str = "sensed",
        localisation: str = "particles",
        watchdog: float = WATCHDOG,
        say: Say | None = None,
        rrd: str | Path | None = None,
    ):
        self.map = map
        self.pub_path = None
        self.rrd = None
        self.rrd_path: str | None = None
        self._perception: tuple | None = None
        self._lock = threading.RLock()
        self.use(kind, model, options=options, obstacles=obstacles, localisation=localisation, rrd=rrd)
        s = map.sensor
        #: The map's ray angles, exactly the simulator's (a scan of another ray count is read at its own angles).
        self.angles = ray_angles(map, s.full_circle, s.n_rays)
        self.watchdog = float(watchdog)
        self.say = say or Say("lfd ros drive")
        self.period_ns = int(round(NS / map.command_rate))
        self.sensor_every = max(1, int(round(map.command_rate / map.sensor.rate)))
        self._wake = threading.Condition(self._lock)
        self._odom: tuple | None = None  # arrival [s, monotonic], stamp [ns], odometry (5,)
        self._scan: tuple | None = None  # arrival, stamp, ranges (n_rays,) [m], angles (n_rays,) [rad]
        self._ep: _Episode | None = None
        self._own_episodes = True
        self._goal_pending = False
        self._tripped: str | None = None
        self._stopping = False
        self._scan_checked = False
        self._episodes = 0
        #: Called (without arguments, outside the node's lock) when a sim node's episode starts, before the node
        #: takes it: the place to :meth:`use` other settings from that episode on (``lfd ros drive`` re-reads its
        #: ROS parameters there).
        self.before_episode = None

    def use(
        self,
        kind: str,
        model,
        *,
        options: dict | None = None,
        obstacles: str = "sensed",
        localisation: str = "particles",
        rrd: str | Path | None = None,
    ) -> None:
        """Drive with the policy ``kind`` of ``model`` (``options``, ``obstacles``, ``localisation``, ``rrd`` as
        the constructor's) from the next episode on; a recording of other episodes is closed (written) when
        ``rrd`` names another file or none. The policy is built before anything changes: a model it cannot use
        raises ValueError and leaves the node as it was."""
        options = dict(options or {})
        perception = (check_localisation(localisation), check_obstacles(obstacles))
        policy = build_policy(kind, model, self.map, options)
        onboard = None
        if perception != self._perception:
            onboard = Onboard(self.map, localisation=perception[0], obstacles=perception[1])
        path = None if not rrd else str(rrd)
        recorder = Recorder(path, "lfd ros drive", self.map) if path is not None and path != self.rrd_path else None
        with self._lock:
            self.kind, self.model, self.options, self.policy = kind, model, options, policy
            if onboard is not None:
                self.onboard, self._perception = onboard, perception
            old = None
            if path != self.rrd_path:
                old, self.rrd, self.rrd_path = self.rrd, recorder, path
        if old is not None:
            old.close()
        self._publish_path(policy)

    # ------------------------------------------------------------------------------------------------ the graph
    def connect(self) -> None:
        """Check the topics' types, subscribe and advertise (after :func:`lfd.ros.graph.init_node`)."""
        names = {n: rospy.resolve_name(n) for n in ("odom", "scan", "cmd_vel", "lfd/episode")}
        self.topics = names
        types = graph.topic_types()
        for name, want in (("odom", "nav_msgs/Odometry"), ("scan", "sensor_msgs/LaserScan")):
            have = types.get(names[name])
            if have is not None and have != want:
                raise RosError(f"topic {names[name]} is published as {have}, expected {want}")
        # a sim node announces episodes; without one (a real robot) the node starts its own
        self._own_episodes = names["lfd/episode"] not in types
        rospy.Subscriber("odom", graph.nav_msgs.Odometry, self._on_odom, queue_size=10, tcp_nodelay=True)
        rospy.Subscriber("scan", graph.sensor_msgs.LaserScan, self._on_scan, queue_size=10, tcp_nodelay=True)
        rospy.Subscriber("lfd/episode", graph.std_msgs.String, self._on_episode, queue_size=20, tcp_nodelay=True)
        rospy.Subscriber("move_base_simple/goal", graph.geometry_msgs.PoseStamped, self._on_goal, queue_size=5)
        # advertised after subscribing: a coordinator that hears the statistics knows the node listens
        pub = graph.publisher
        self.pub_cmd = pub("cmd_vel", graph.geometry_msgs.Twist)
        self.pub_path = pub("lfd/path", graph.nav_msgs.Path, latch=True, queue=1)
        self.pub_stats = pub("lfd/drive_stats", graph.std_msgs.String, latch=True, queue=20)
        self._publish_path(self.policy)
        threading.Thread(target=self._watch, name="lfd-drive-watchdog", daemon=True).start()

    def _publish_path(self, policy: Policy) -> None:
        if self.pub_path is None:  # (not connected yet: connect publishes it)
            return
        xy = retrieved_path(policy, self.model, self.map)
        if xy is not None:
            self.pub_path.publish(graph.path_msg(0, "odom", xy))

    def _zero(self) -> None:
        self.pub_cmd.publish(graph.twist_msg(0.0, 0.0))

    # -------------------------------------------------------------------------------------------------- inputs
    def _on_odom(self, msg) -> None:
        arrival = time.monotonic()
        ns, odo = graph.odometry_of(msg)
        with self._lock:
            self._odom = (arrival, ns, odo)
            self._heard("odom")
            self._answer()

    def _on_scan(self, msg) -> None:
        arrival = time.monotonic()
        if not self._scan_checked:
            self._scan_checked = True
            self._check_scan(msg)
        ranges, angles = graph.scan_ranges(msg, self.map)
        if len(ranges) == len(self.angles):
            angles = self.angles
        ns = graph.nanoseconds(msg.header.stamp)
        with self._lock:
            self._scan = (arrival, ns, ranges, angles)
            self._heard("scan")
            self._answer()

    def _check_scan(self, msg) -> None:
        s = self.map.sensor
        n = len(msg.ranges)
        fov = float(msg.angle_max - msg.angle_min)
        if not s.full_circle and (n != s.n_rays or abs(fov - s.fov) > 0.02):
            self.say.warning(
                f"{self.topics['scan']}: {n} rays over {math.degrees(fov):.1f}° but map {self.map.name!r}'s sensor "
                f"has {s.n_rays} over {math.degrees(s.fov):.1f}°: the policy reads the scan as it comes"
            )

    def _heard(self, topic: str) -> None:
        # (the watchdog is not woken: it sleeps until the deadline it computed, finds it moved, and sleeps on)
        if self._tripped is not None:
            self.say.info(f"{self.topics[self._tripped]} again: driving")
            self._tripped = None
            self._wake.notify_all()

    def _on_episode(self, msg) -> None:
        try:
            payload = graph.payload_of(msg)
        except RosError as exc:
            self.say.warning(f"{self.topics['lfd/episode']}: {exc}: ignored")
            return
        event = payload.get("event")
        if event == "start" and self.before_episode is not None:
            self.before_episode()
        with self._lock:
            self._own_episodes = False
            if event == "start":
                self._begin(
                    int(payload["index"]),
                    int(payload["stamp"]),
                    np.asarray(payload["start"], dtype=float),
                    payload.get("clock") == "lockstep",
                    own=False,
                    perception=payload,
                )
            elif event == "end" and self._ep is not None and self._ep.index == payload.get("index"):
                self._end(payload.get("outcome", ""))

    def _on_goal(self, msg) -> None:
        x, y, _ = graph.pose_of(msg)
        m = self.map
        w, h = m.arena_size
        topic = rospy.resolve_name("move_base_simple/goal")
        if not (math.isfinite(x) and math.isfinite(y)) or not (0 <= x <= w and 0 <= y <= h):
            self.say.warning(f"{topic}: goal ({x:.3f}, {y:.3f}) is outside map {m.name!r}'s arena: ignored")
            return
        clearance = float(m.clearance(np.array([[x, y]]))[0])
        if clearance < m.robot.radius:
            where = "inside an obstacle" if clearance <= 0 else f"{clearance:.3f} m from an obstacle"
            self.say.warning(
                f"{topic}: goal ({x:.3f}, {y:.3f}) is unreachable: {where}, closer than the robot's radius "
                f"{m.robot.radius} m: ignored"
            )
            return
        with self._lock:
            if self._ep is not None and self._ep.lockstep and not self._ep.done:
                self.say.warning(f"{topic}: a new goal in a lockstep episode is ignored")
                return
        goal_map = dataclasses.replace(m, goal=(float(x), float(y)))
        model = self.policy.model if self.kind == "stable" else self.model
        policy = build_policy(self.kind, model, goal_map, self.options)
        with self._lock:
            self.policy = policy
            self.map = goal_map
            self._goal_pending = True
            if self._ep is not None and not self._ep.done:
                self._end("new goal")
        self._publish_path(policy)
        self.say.info(f"{topic}: goal ({x:.3f}, {y:.3f}): driving there from the next odometry")

    # ------------------------------------------------------------------------------------------------ episodes
    def _begin(self, index: int, t0: int, start: np.ndarray, lockstep: bool, own: bool, perception=None) -> None:
        """A new episode from ``start``; ``perception`` (a sim episode's start) names its noise seed, its odometry
        and depth noise and whether the moving box is there (a robot's own episode: none known, no noise)."""
        if self._ep is not None and not self._ep.done:
            self._end("")
        info = perception or {}
        starts = np.asarray(start, dtype=float)[None, :]
        policy = self.policy
        policy.reset(starts)
        self.onboard.moving_obstacle = bool(info.get("moving_obstacle", False))
        self.onboard.reset(
            starts,
            perception_seeds([int(info.get("seed", 0))]),
            odometry_noise=[float(info.get("odometry_noise", 0.0))],
            depth_noise=[float(info.get("depth_noise", 0.0))],
        )
        self._ep = _Episode(index, t0, start, lockstep, policy, own, steps=int(info.get("steps_per_command", 0)))
        self._episodes += 1
        self._wake.notify_all()
        self._answer()

    def _end(self, outcome: str) -> None:
        ep = self._ep
        if ep is None or ep.done:
            return
        ep.done = True
        if not ep.lockstep:
            self._zero()
        self.pub_stats.publish(
            graph.string_msg(
                {
                    "event": "stats",
                    "index": ep.index,
                    "outcome": outcome,
                    "latency_ms": ep.latency,
                    "scan_latency_ms": ep.scan_latency,
                    "step_ms": ep.step,
                }
            )
        )
        if self.rrd is not None and ep.log:
            log = np.asarray(ep.log)
            group = "ros/own" if ep.own else "ros"
            self.rrd.log_rollout(
                group, ep.index, log[:, 0], log[:, 1:4], outcome if outcome in ("goal", "contact", "timeout") else None
            )
            self.rrd.log_controls(log[:, 0], log[:, 4], log[:, 5])

    def _answer(self) -> None:
        """Command the robot if the latest odometry (and scan) make a period that has no command yet."""
        if self._stopping or self._odom is None:
            return
        arrival, ns, odo = self._odom
        ep = self._ep
        if (ep is None or ep.done) and self._own_episodes and self._scan is not None:
            if ep is None or self._goal_pending:
                self._goal_pending = False
                self._begin(self._episodes, ns, odo[:3].copy(), False, own=True)
                return
        if ep is None or ep.done or ns < ep.t0 or (ep.last is not None and ns <= ep.last):
            return
        scan = self._scan
        fresh_scan = scan is not None and scan[1] == ns
        if ep.lockstep:
            expected = ep.t0 if ep.last is None else ep.last + self.period_ns
            if abs(ns - expected) > self.period_ns // 2:
                return  # the next episode's: answered when its start comes
            k = int(round((ns - ep.t0) / self.period_ns))
            if k % self.sensor_every == 0 and not fresh_scan:
                return  # the scan of this period is on its way
        else:
            if scan is None:
                return
            if ep.last is not None and ns < ep.last + self.period_ns - self.period_ns // 4:
                return
        k = int(round((ns - ep.t0) / self.period_ns))
        # a sim episode's time as the simulator keeps it (k periods of whole physics steps), a robot's by stamps
        t = (k * ep.steps) * self.map.time_step if ep.steps else (ns - ep.t0) / NS
        c0 = time.perf_counter()
        onboard = self.onboard
        dt = ep.steps * self.map.time_step if ep.steps else 1.0 / self.map.command_rate
        new_scan = scan is not None and scan[1] >= ep.t0 and scan[1] != ep.sensed
        pose = onboard.localise(ROBOT_0, odo[None, :], dt, first=ep.last is None, sensing=new_scan)
        if new_scan:
            # a new scan: the particle filter and the tracker take it once, the policy has it until the next
            ep.sensed, ep.ranges, ep.angles = scan[1], scan[2], scan[3]
            d, b = nearest_reading(self.map, ep.ranges[None, :], ep.angles)
            ep.nearest = (float(d[0]), float(b[0]))
            pose = onboard.sense(t, ROBOT_0, pose, ep.ranges[None, :], ep.angles)
        if not ep.lockstep and np.hypot(*(pose[0, :2] - ep.policy.goal)) <= self.map.goal_tolerance:
            ep.last = ns
            self._end("goal")
            self.say.info(f"reached the goal at ({pose[0, 0]:.3f}, {pose[0, 1]:.3f})")
            return
        seen = ep.ranges is not None
        d, b = ep.nearest if seen else (self.map.sensor.range_max, 0.0)
        vs, ws = ep.policy.commands(
            Observation(
                t,
                pose,
                d,
                b,
                robots=ROBOT_0,
                tracks=onboard.tracks(t, ROBOT_0),
                scan=ep.ranges[None, :] if seen else None,
                scan_angles=ep.angles if seen else None,
                unexplained=onboard.unexplained[ROBOT_0] if seen else None,
            )
        )
        v, w = float(vs[0]), float(ws[0])
        c1 = time.perf_counter()
        self._twist = graph.twist_msg(v, w, getattr(self, "_twist", None))
        self.pub_cmd.publish(self._twist)
        done = time.monotonic()
        ep.last = ns
        ep.step.append((c1 - c0) * 1e3)
        ep.latency.append((done - max(arrival, scan[0] if fresh_scan else arrival)) * 1e3)
        if fresh_scan:
            ep.scan_latency.append((done - scan[0]) * 1e3)
        ep.log.append((t, pose[0, 0], pose[0, 1], pose[0, 2], v, w))

    # ------------------------------------------------------------------------------------------------ watchdog
    def _watch(self) -> None:
        """Zero and one warning when odometry or scan stay silent for :attr:`watchdog` seconds in an episode."""
        with self._lock:
            while not self._stopping:
                ep = self._ep
                if ep is None or ep.done or self._odom is None:
                    self._wake.wait(0.1)
                    continue
                since = {
                    "odom": max(self._odom[0], ep.begun),
                    "scan": max(self._scan[0] if self._scan is not None else ep.begun, ep.begun),
                }
                topic = min(since, key=since.get)
                due = since[topic] + self.watchdog
                now = time.monotonic()
                if now < due or self._tripped is not None:
                    self._wake.wait(max(due - now, 0.01) if self._tripped is None else 0.1)
                    continue
                self._tripped = topic
                if ep.lockstep:
                    self.say.warning(f"no {self.topics[topic]} for {now - since[topic]:.2f} s (lockstep: holding)")
                else:
                    self._zero()
                    self.say.warning(f"no {self.topics[topic]} for {now - since[topic]:.2f} s: zero velocity")

    def stop(self) -> None:
        """Command zero and stop answering (at shutdown); closes the recording."""
        with self._lock:
            self._stopping = True
            self._wake.notify_all()
            if self._ep is not None and not self._ep.done:
                self._end("shutdown")
        self._zero()
        if self.rrd is not None:
            self.rrd.close()
            self.rrd, self.rrd_path = None, None
