"""``lfd ros sim``: the pybullet world as a robot on a ROS graph.

Topics (names relative to the node's namespace; ``/clock`` and ``/tf`` global, as ROS has them)
-----------------------------------------------------------------------------------------------
out ``odom``          nav_msgs/Odometry: pose in ``odom`` (x, y, yaw as a quaternion), body twist v, ω; in the
                      noise conditions the pose is dead-reckoned from the noisy twist, as wheel odometry is (the
                      localisation and tracking run on board, in the drive node);
out ``scan``          sensor_msgs/LaserScan from the depth scan at the sensor rate (the map's ``sensor``: a
                      Kinect's 57° in ``n_rays`` rays, REP 117: ``+inf`` no return, ``-inf`` nearer than
                      ``range_min``), frame ``camera_depth_frame``, as depthimage_to_laserscan gives it on a
                      Turtlebot 2;
out ``/tf``           odom → base_footprint every command period; ``/tf_static`` map → odom (identity) and
                      base_footprint → camera_depth_frame (the sensor's height);
out ``/clock``        the simulated time (``/use_sim_time`` is set), one tick per command period;
out ``lfd/episode``   std_msgs/String, JSON, latched: ``start`` (index, start pose, stamp of t = 0, condition,
                      clock, the noise seed, odometry and depth noise, the moving box, physics steps per command
                      period) and ``end`` (index, outcome ``goal`` / ``contact`` / ``timeout`` /
                      ``interrupted``, contact steps, the trace in :data:`lfd.evaluation.rollout.TRACE_FIELDS`,
                      its pose-estimate and track columns NaN: those are the drive node's);
in  ``cmd_vel``       geometry_msgs/Twist, held for one command period;
in  ``initialpose``   geometry_msgs/PoseWithCovarianceStamped (RViz's "2D Pose Estimate"): a new episode there;
in  ``lfd/start``     std_msgs/String, JSON: a new episode ``{"pose": [x, y, theta], "index", "seed",
                      "condition", "stop_at_goal", "time_limit"}``, ``{"stop": true}`` or ``{"ping": ID}``
                      (answered by ``{"event": "pong", "ping": ID, "links": ...}`` on ``lfd/episode``).

Clocks
------
``realtime``  one command period per period of the wall clock; a command is held until the next one, and when
              none has come for :data:`COMMAND_TIMEOUT` (0.6 s, the Kobuki base's) the robot is stopped, with one
              warning; the robot stays where an episode ended, publishing, until the next start.
``lockstep``  every command period waits for the command that answers it (the first ``cmd_vel`` after the
              period's odometry), so a run does not depend on how fast anything is and goes as fast as the
              nodes can; nothing is published between episodes.

An episode is :func:`lfd.evaluation.rollout.run_in_world`, the loop of ``lfd rollout``, with the ROS graph as its
policy: each period publishes what the robot's hardware gives (the wheel odometry: the loop's dead reckoning,
and at sensor instants the scan the loop just took) and returns the ``cmd_vel`` it gets; it ends at the goal
(within ``goal_tolerance``; unless the start asked otherwise), at the first contact, at the time limit, or when a
new start or a stop comes.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from lfd.evaluation.conditions import NOISE
from lfd.evaluation.names import CONDITIONS
from lfd.evaluation.onboard import Onboard
from lfd.evaluation.rollout import TRACE_FIELDS, Rollout, run_in_world
from lfd.policies.base import Observation, Policy
from lfd.ros import graph
from lfd.ros.graph import NS, RosError, Say, rospy
from lfd.ros.names import CLOCKS, COMMAND_TIMEOUT
from lfd.world.maps import Map
from lfd.world.perception.tracking import no_tracks
from lfd.world.sim import MultiRobotWorld

__all__ = ["CLOCKS", "COMMAND_TIMEOUT", "Frames", "Episode", "SimNode"]

#: Seconds a lockstep period waits for its command before it says so (and waits on).
LOCKSTEP_PATIENCE = 10.0
#: Seconds after which a lockstep period without its command is published again.
LOCKSTEP_REPEAT = 1.0


@dataclass(frozen=True)
class Frames:
    """Frame ids of the sim's messages (a Turtlebot 2's)."""

    map: str = "map"
    odom: str = "odom"
    base: str = "base_footprint"
    scan: str = "camera_depth_frame"


@dataclass(frozen=True)
class Episode:
    """A start request: where, which noise stream, which condition, when it ends.

    Attributes
    ----------
    index : int
        Named in the episode's messages.
    pose : ndarray (3,)
        Start x, y [m], theta [rad].
    seed : int
        Seed of the sensor-noise stream (:func:`lfd.evaluation.conditions.noise_seeds` gives ``lfd rollout``'s).
    condition : str, optional
        One of :data:`lfd.evaluation.names.CONDITIONS` (its moving box and noise); None: the node's noise.
    stop_at_goal : bool
        End at the goal (``lfd rollout``'s rule); false: only at contact, the time limit, or the next start.
    time_limit : float, optional
        Seconds; default the map's.
    tag : str, optional
        Echoed in the episode's messages, for who asked (indices restart; tags need not).
    """

    index: int
    pose: np.ndarray
    seed: int = 0
    condition: str | None = None
    stop_at_goal: bool = True
    time_limit: float | None = None
    tag: str | None = None

    @classmethod
    def from_payload(cls, payload: dict, index: int, topic: str) -> Episode:
        """The request of a JSON start message; a :class:`RosError` naming the topic and the field."""
        pose = np.asarray(payload.get("pose", ()), dtype=float) if _numbers(payload.get("pose")) else None
        if pose is None or pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise RosError(f"{topic}: 'pose' must be three finite numbers (x, y, theta), got {payload.get('pose')!r}")
        condition = payload.get("condition")
        if condition is not None and condition not in CONDITIONS:
            raise RosError(f"{topic}: 'condition' must be one of {', '.join(CONDITIONS)}, got {condition!r}")
        limit = payload.get("time_limit")
        if limit is not None and not (_number(limit) and 0 < limit < math.inf):
            raise RosError(f"{topic}: 'time_limit' must be a positive number of seconds, got {limit!r}")
        seed = payload.get("seed", 0)
        if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
            raise RosError(f"{topic}: 'seed' must be a whole number >= 0, got {seed!r}")
        i = payload.get("index", index)
        if not (isinstance(i, int) and not isinstance(i, bool)):
            raise RosError(f"{topic}: 'index' must be a whole number, got {i!r}")
        tag = payload.get("tag")
        return cls(
            i, pose, seed, condition, bool(payload.get("stop_at_goal", True)), limit, None if tag is None else str(tag)
        )


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _numbers(x) -> bool:
    return isinstance(x, (list, tuple)) and all(_number(v) for v in x)


class EpisodeInterrupted(Exception):
    """A new start, a stop or the node's shutdown ended the running episode."""


#: Trace columns of what the robot knows, which the drive node computes on board (the sim's end message leaves
#: them NaN: its own loop only dead-reckons).
ON_BOARD = ("x_est", "y_est", "theta_est", "track_x", "track_y", "track_vx", "track_vy")


def _published_trace(trace: np.ndarray) -> np.ndarray:
    out = np.array(trace, dtype=float, copy=True)
    out[:, [TRACE_FIELDS.index(c) for c in ON_BOARD]] = np.nan
    return out


class _View:
    """The world as :func:`run_in_world` drives it, keeping the scan the loop reads: the sim publishes that
    scan, so the policy's observation on the graph is the rollout's (noise draws included)."""

    def __init__(self, world: MultiRobotWorld):
        self._world = world
        self.scan: np.ndarray | None = None
        self.scan_step = -1
        # what the loop reads every period, looked up once (the world was just reset: these stay for the episode)
        self.map, self.starts, self.angles = world.map, world.starts, world.angles
        self.moving_obstacle, self.command_period = world.moving_obstacle, world.command_period
        self.odometry_noise, self.depth_noise = world.odometry_noise, world.depth_noise
        self.odometry, self.poses, self.clearance = world.odometry, world.poses, world.clearance
        self.step, self.retire = world.step, world.retire

    @property
    def time(self) -> float:
        return self._world.time

    @property
    def active(self) -> np.ndarray:
        return self._world.active

    @property
    def had_contact(self) -> np.ndarray:
        return self._world.had_contact

    @property
    def contact_steps(self) -> np.ndarray:
        return self._world.contact_steps

    def __getattr__(self, name):
        return getattr(self._world, name)

    def depth_scan(self):
        ranges = self._world.depth_scan()
        self.scan = ranges[0].copy()
        self.scan_step = int(round(self._world.time / self._world.map.time_step))
        return ranges


class _Wheels(Onboard):
    """What the sim's own loop keeps on board: the wheel odometry (dead reckoning under noise), which it publishes.
    Sensing and tracking are the drive node's (their trace columns the sim leaves NaN): the scan is not weighed
    here, and no track is kept."""

    def __init__(self, map: Map, moving_obstacle: bool):
        super().__init__(map, localisation="dead_reckoning", obstacles="map", moving_obstacle=moving_obstacle)

    def sense(self, t, robots, odometry, ranges, angles):
        if self.unexplained.shape != (len(self.estimate), ranges.shape[1]):
            self.unexplained = np.zeros((len(self.estimate), ranges.shape[1]), bool)
        return odometry.copy()

    def tracks(self, t, robots):
        return no_tracks(len(robots), 1, "map")


class _Link(Policy):
    """The ROS graph as the episode's policy: publish the observation, return the command it gets back."""

    def __init__(self, node: SimNode, view: _View, episode: Episode):
        self.node, self.view, self.episode = node, view, episode
        self.last_ = {}

    def reset(self, robots=1) -> None:
        super().reset(robots)
        self.node._begin(self.episode)

    def commands(self, observation: Observation) -> tuple[np.ndarray, np.ndarray]:
        view = self.view
        step = int(round(view.time / view.map.time_step))
        scan = view.scan if view.scan_step == step else None
        v, w = self.node._period(observation.t, observation.odometry[0], scan)
        self.last_ = {}
        return np.array([v]), np.array([w])


class SimNode:
    """The simulated Turtlebot on the graph (the module docstring); :meth:`run` until :meth:`stop`.

    Parameters
    ----------
    map : Map
    clock : {"realtime", "lockstep"}
    odometry_noise, depth_noise : float, optional
        Noise std of a start that names no condition [m/s and rad/s; m]; None: the map's ``demonstration``
        noise.
    say : Say, optional
        Where warnings go.
    frames : Frames
    command_timeout : float
        Real time: seconds without a command before the robot stops.
    """

    def __init__(
        self,
        map: Map,
        *,
        clock: str = "realtime",
        odometry_noise: float | None = None,
        depth_noise: float | None = None,
        say: Say | None = None,
        frames: Frames = Frames(),
        command_timeout: float = COMMAND_TIMEOUT,
    ):
        if clock not in CLOCKS:
            raise ValueError(f"clock must be one of {', '.join(CLOCKS)}, got {clock!r}")
        self.map = map
        self.clock = clock
        self.noise = (
            map.demo.odometry_noise if odometry_noise is None else float(odometry_noise),
            map.demo.depth_noise if depth_noise is None else float(depth_noise),
        )
        self.say = say or Say("lfd ros sim")
        self.frames = frames
        self.command_timeout = float(command_timeout)
        self.dt = 1.0 / map.command_rate
        # the running episode's noise (odometry, depth), moving box and physics steps per command period
        self._episode_noise: tuple[float, float] = (0.0, 0.0)
        self._episode_moving = False
        self._steps_per_command = 0
        self._cv = threading.Condition()
        self._commands: collections.deque = collections.deque()
        self._latest: tuple[float, float] | None = None
        self._requests: collections.deque = collections.deque()
        self._stopping = False
        self._next_index = 0
        # ROS reads a clock at 0 as "no time yet" (rosbag waits for a valid one): the clock starts at 1 s
        self._clock_ns = NS
        self._wall0 = time.monotonic() - 1.0
        self._final: np.ndarray | None = None
        self._last_scan: np.ndarray | None = None
        self._last_odometry: np.ndarray | None = None
        self._angles = np.zeros(0)
        self._msgs: dict = {}
        self._worlds: dict[bool, MultiRobotWorld] = {}
        self._onboard: dict[bool, _Wheels] = {}
        self._current: dict = {}
        self.results: list[dict] = []

    # ------------------------------------------------------------------------------------------------ the graph
    def connect(self) -> None:
        """Advertise and subscribe (after :func:`lfd.ros.graph.init_node`); set ``/use_sim_time``."""
        rospy.set_param("/use_sim_time", True)
        rospy.set_param("lfd/clock", self.clock)
        pub = graph.publisher
        self.pub_clock = pub("/clock", graph.rosgraph_msgs.Clock)
        self.pub_odom = pub("odom", graph.nav_msgs.Odometry)
        self.pub_scan = pub("scan", graph.sensor_msgs.LaserScan)
        self.pub_tf = pub("/tf", graph.tf2_msgs.TFMessage)
        self.pub_static = pub("/tf_static", graph.tf2_msgs.TFMessage, latch=True, queue=1)
        self.pub_episode = pub("lfd/episode", graph.std_msgs.String, latch=True)
        self.sub_cmd = rospy.Subscriber(
            "cmd_vel", graph.geometry_msgs.Twist, self._on_cmd, queue_size=10, tcp_nodelay=True
        )
        rospy.Subscriber(
            "initialpose", graph.geometry_msgs.PoseWithCovarianceStamped, self._on_initialpose, queue_size=5
        )
        rospy.Subscriber("lfd/start", graph.std_msgs.String, self._on_start, queue_size=50, tcp_nodelay=True)
        f = self.frames
        self.pub_static.publish(
            graph.tf_msg(
                graph.transform(0, f.map, f.odom),
                graph.transform(0, f.base, f.scan, z=self.map.sensor.height),
            )
        )
        self.topics = {
            "cmd_vel": rospy.resolve_name("cmd_vel"),
            "odom": rospy.resolve_name("odom"),
            "start": rospy.resolve_name("lfd/start"),
        }

    def links(self) -> dict:
        """Connections of each publisher and subscriber (who is listening and talking)."""
        return {
            "odom": self.pub_odom.get_num_connections(),
            "scan": self.pub_scan.get_num_connections(),
            "episode": self.pub_episode.get_num_connections(),
            "clock": self.pub_clock.get_num_connections(),
            "cmd_vel": self.sub_cmd.get_num_connections(),
        }

    def _on_cmd(self, msg) -> None:
        with self._cv:
            cmd = graph.twist_of(msg)
            self._commands.append(cmd)
            self._latest = cmd
            self._cv.notify_all()

    def _request(self, item) -> None:
        with self._cv:
            self._requests.append(item)
            self._cv.notify_all()

    def _on_initialpose(self, msg) -> None:
        pose = graph.pose_of(msg)
        if not np.all(np.isfinite(pose)):
            self.say.warning(f"{rospy.resolve_name('initialpose')}: pose {pose.tolist()} is not finite: ignored")
            return
        with self._cv:
            index = self._next_index
        self._request(Episode(index, pose))

    def _on_start(self, msg) -> None:
        topic = self.topics["start"]
        try:
            payload = graph.payload_of(msg)
            if payload.get("ping"):
                # (the ping's value echoed: who asked tells its answers from older ones)
                self._publish({"event": "pong", "ping": payload["ping"], "links": self.links(), "clock": self.clock})
                return
            if payload.get("stop"):
                self._request("stop")
                return
            with self._cv:
                index = self._next_index
            self._request(Episode.from_payload(payload, index, topic))
        except RosError as exc:
            self.say.warning(f"{exc}: ignored" if str(exc).startswith(topic) else f"{topic}: {exc}: ignored")

    def _publish(self, payload: dict) -> None:
        self.pub_episode.publish(graph.string_msg(payload))

    # ------------------------------------------------------------------------------------------------ episodes
    def stop(self) -> None:
        """End the running episode and :meth:`run` (from a signal handler or another thread)."""
        with self._cv:
            self._stopping = True
            self._cv.notify_all()

    def _world(self, episode: Episode) -> tuple[_View, tuple[float, float]]:
        """The world of ``episode`` reset to its start (one world per moving box or not, reused), and its
        odometry and depth noise."""
        if episode.condition is None:
            moving, (odo, depth) = False, self.noise
        else:
            moving = "moving" in episode.condition
            noisy = "noise" in episode.condition
            odo, depth = (NOISE["odometry"], NOISE["depth"]) if noisy else (0.0, 0.0)
        if moving and self.map.moving_obstacle is None:
            raise ValueError(f"map {self.map.name!r} has no moving_obstacle for the {episode.condition} condition")
        starts, seeds = episode.pose[None, :], [episode.seed]
        world = self._worlds.get(moving)
        if world is None:
            world = MultiRobotWorld(
                self.map, starts, seeds, odometry_noise=odo, depth_noise=depth, moving_obstacle=moving
            )
            self._worlds[moving] = world
        else:
            world.reset(starts, seeds, odometry_noise=odo, depth_noise=depth)
        return _View(world), (float(odo), float(depth))

    def _wheels(self, moving: bool) -> _Wheels:
        """The loop's on-board odometry for a world with or without the moving box (one each, reused)."""
        if moving not in self._onboard:
            self._onboard[moving] = _Wheels(self.map, moving)
        return self._onboard[moving]

    def _begin(self, episode: Episode) -> None:
        """Announce the episode and fix the stamp of its t = 0."""
        with self._cv:
            self._commands.clear()
            self._latest = None
        if self.clock == "lockstep":
            # the next whole second: an episode's stamps read as its own time
            t0 = (self._clock_ns // NS + 1) * NS
        else:
            t0 = max(self._clock_ns, self._wall_ns())
        self._current = {
            "episode": episode,
            "t0": t0,
            "k": 0,
            "silent": 0,
            "heard": False,
            "stopped": False,
            "watchdog": [],
            "wall0": time.monotonic(),
            "late": 0,
        }
        self._publish(
            {
                "event": "start",
                "index": episode.index,
                "tag": episode.tag,
                "start": episode.pose.tolist(),
                "stamp": t0,
                "condition": episode.condition,
                "clock": self.clock,
                "command_period": self.dt,
                "stop_at_goal": episode.stop_at_goal,
                # what the drive node's on-board perception needs to be the rollout's (lfd.evaluation.onboard)
                "seed": episode.seed,
                "odometry_noise": self._episode_noise[0],
                "depth_noise": self._episode_noise[1],
                "moving_obstacle": self._episode_moving,
                "steps_per_command": self._steps_per_command,
            }
        )
        if self.clock == "realtime":
            # let the start reach the drive node before the episode's first odometry does (another connection)
            time.sleep(self.dt)
            self._current["wall0"] = time.monotonic()

    def _wall_ns(self) -> int:
        return int((time.monotonic() - self._wall0) * NS)

    def _send(self, ns: int, odometry: np.ndarray, scan: np.ndarray | None) -> None:
        """One period's messages: clock, tf, odometry, and the scan when one was taken.
        Each message is one object filled anew every period, and only for a topic that has subscribers."""
        f, m = self.frames, self._msgs
        self._clock_ns = ns
        if self.pub_clock.get_num_connections():
            m["clock"] = graph.clock_msg(ns, m.get("clock"))
            self.pub_clock.publish(m["clock"])
        x, y, theta = odometry[:3]
        if self.pub_tf.get_num_connections():
            m["tf"] = m.get("tf") or graph.tf_msg(graph.transform(ns, f.odom, f.base))
            graph.transform(ns, f.odom, f.base, x, y, theta, msg=m["tf"].transforms[0])
            self.pub_tf.publish(m["tf"])
        m["odom"] = graph.odometry_msg(ns, odometry, f.odom, f.base, msg=m.get("odom"))
        self.pub_odom.publish(m["odom"])
        # the scan last: a period with one is answered on its arrival (the time lfd bench ros measures)
        if scan is not None:
            m["scan"] = graph.scan_msg(ns, scan, self._angles, self.map, f.scan, msg=m.get("scan"))
            self.pub_scan.publish(m["scan"])
            self._last_scan = scan

    def _interrupted(self) -> bool:
        return self._stopping or bool(self._requests)

    def _period(self, t: float, odometry: np.ndarray, scan: np.ndarray | None) -> tuple[float, float]:
        """Publish the period at time ``t`` [s] of the episode and return its command (see the clocks)."""
        cur = self._current
        ns = cur["t0"] + graph.seconds_ns(t)
        self._last_odometry = odometry
        if self.clock == "lockstep":
            with self._cv:
                if self._interrupted():
                    raise EpisodeInterrupted
                self._commands.clear()
            self._send(ns, odometry, scan)
            start = last = time.monotonic()
            warned = False
            with self._cv:
                while not self._commands:
                    if self._interrupted():
                        raise EpisodeInterrupted
                    now = time.monotonic()
                    if now - last >= LOCKSTEP_REPEAT:
                        # a drive node that connected after this period went out (or lost it) gets it again;
                        # it answers each stamp once
                        self._cv.release()
                        try:
                            self._send(ns, odometry, scan)
                        finally:
                            self._cv.acquire()
                        last = now
                    if not warned and now - start >= LOCKSTEP_PATIENCE:
                        self.say.warning(self._no_commands(LOCKSTEP_PATIENCE))
                        warned = True
                    self._cv.wait(0.1)
                return self._commands.popleft()
        # real time: the period's messages, then the command latest at the end of the period
        self._send(ns, odometry, scan)
        cur["k"] += 1
        deadline = cur["wall0"] + cur["k"] * self.dt
        with self._cv:
            while not self._interrupted():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cv.wait(left)
            if self._interrupted():
                raise EpisodeInterrupted
            fresh = bool(self._commands)
            self._commands.clear()
            latest = self._latest
        if time.monotonic() - deadline > self.dt:  # fell behind: keep the pace from now on, not catch up
            cur["wall0"] = time.monotonic() - cur["k"] * self.dt
            cur["late"] += 1
        return self._realtime_command(t, fresh, latest)

    def _realtime_command(self, t: float, fresh: bool, latest) -> tuple[float, float]:
        cur = self._current
        if fresh:
            if cur["stopped"]:
                self.say.info(f"{self.topics['cmd_vel']}: commands again at t = {t:.2f} s")
            cur.update(silent=0, heard=True, stopped=False)
            return latest
        cur["silent"] += 1
        if not cur["heard"] or latest is None:
            return 0.0, 0.0
        if cur["silent"] * self.dt >= self.command_timeout - 1e-9:
            if not cur["stopped"]:
                cur["stopped"] = True
                last = t - cur["silent"] * self.dt  # the period the last command was for
                cur["watchdog"].append([last, t])
                self.say.warning(
                    f"no {self.topics['cmd_vel']} for {self.command_timeout:g} s (last at t = {last:.2f} s): "
                    "stopping the robot"
                )
            return 0.0, 0.0
        return latest

    def _no_commands(self, seconds: float) -> str:
        topic = self.topics["cmd_vel"]
        line = f"no {topic} for {seconds:g} s in lockstep: is a drive node running?"
        try:
            kind = graph.topic_types().get(topic)
        except (OSError, RosError):
            kind = None
        if kind is not None and kind != "geometry_msgs/Twist":
            line += f" ({topic} is published as {kind}, expected geometry_msgs/Twist)"
        return line

    def _episode(self, episode: Episode) -> dict:
        """Run one episode; the payload of its end message."""
        try:
            view, self._episode_noise = self._world(episode)
        except ValueError as exc:
            self.say.warning(f"{self.topics['start']}: episode {episode.index}: {exc}")
            return {"event": "end", "index": episode.index, "tag": episode.tag, "outcome": "refused", "error": str(exc)}
        self._angles = view.angles
        link = _Link(self, view, episode)
        try:
            # the loop's own perception is the wheel odometry alone (dead reckoning under noise, the map's moving
            # box for its trace): the robot's localisation and tracking are the drive node's
            self._episode_moving = bool(view.moving_obstacle)
            self._steps_per_command = int(view.steps_per_command)
            (run,) = run_in_world(
                view,
                link,
                time_limit=episode.time_limit,
                seeds=[episode.seed],
                localisation="dead_reckoning",
                obstacles="map",
                stop_at_goal=episode.stop_at_goal,
                onboard=self._wheels(bool(view.moving_obstacle)),
            )
        except EpisodeInterrupted:
            return {
                "event": "end",
                "index": episode.index,
                "tag": episode.tag,
                "outcome": "interrupted",
                "start": episode.pose.tolist(),
                "stamp": self._current.get("t0"),
                "watchdog": self._current.get("watchdog", []),
            }
        finally:
            if self._last_odometry is not None:
                self._final = self._last_odometry
        return self._end_payload(episode, run)

    def _end_payload(self, episode: Episode, run: Rollout) -> dict:
        cur = self._current
        last = run.trace[-1]
        est = [TRACE_FIELDS.index(c) for c in ("x_est", "y_est", "theta_est")]
        self._final = np.array([*last[est], 0.0, 0.0])
        return {
            "event": "end",
            "index": episode.index,
            "tag": episode.tag,
            "outcome": run.outcome,
            "start": episode.pose.tolist(),
            "contact_steps": int(run.info["contact_steps"]),
            "stamp": cur["t0"] + graph.seconds_ns(float(last[0])),
            "watchdog": cur["watchdog"],
            "late_periods": cur["late"],
            "trace_fields": list(TRACE_FIELDS),
            "trace": _published_trace(run.trace).tolist(),
        }

    def _next_request(self):
        """The next start (or "stop"), None at shutdown. Meanwhile real time publishes the robot at rest where
        the last episode left it, and lockstep the clock, unchanged (tools such as rosbag wait for a clock)."""
        idle_k = 0
        wall0 = time.monotonic()
        every = max(1, round(self.map.command_rate / self.map.sensor.rate))
        while True:
            with self._cv:
                if self._stopping:
                    return None
                if self._requests:
                    return self._requests.popleft()
            idle_k += 1
            if self.clock == "lockstep" or self._final is None:
                self.pub_clock.publish(graph.clock_msg(self._clock_ns))  # (not per period: a new one)
                pause = 0.25
            else:
                ns = max(self._clock_ns + int(round(self.dt * NS)), self._wall_ns())
                final = np.asarray(self._final, dtype=float).copy()
                final[3:] = 0.0
                self._send(ns, final, self._last_scan if idle_k % every == 0 else None)
                pause = self.dt
            with self._cv:
                left = wall0 + idle_k * pause - time.monotonic()
                if left > 0 and not self._requests and not self._stopping:
                    self._cv.wait(left)

    def run(self, first: Episode | None = None) -> None:
        """Episodes until :meth:`stop`: ``first`` at once (when given), then each start that comes."""
        if first is not None:
            self._request(first)
        try:
            while True:
                request = self._next_request()
                if request is None:
                    return
                if request == "stop":
                    continue
                with self._cv:
                    self._next_index = request.index + 1
                result = self._episode(request)
                self.results.append(result)
                self._publish(result)
        finally:
            for world in self._worlds.values():
                world.close()
