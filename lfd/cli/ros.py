"""``lfd ros``: the learned policy on a ROS 1 graph: ``sim``, ``drive``, ``try`` and ``demonstrate``.

``sim``, ``drive`` and ``demonstrate`` are nodes: they need a master (``ROS_MASTER_URI``, or ROS's default) and
take ROS remappings after their options (``odom:=/robot/odom``, ``__ns:=/robot``). They stop on SIGINT or SIGTERM
(the drive node commanding zero first). ``try`` starts a master of its own unless ``ROS_MASTER_URI`` is set, and
the nodes, and stops them all when it ends, whatever ends it.

Like the command groups (:func:`lfd.cli.main.build_parser`), each subcommand's module is named as a string and
imported when it runs (:func:`_module`): the parser imports nothing but :mod:`lfd.ros.names`, so each node loads
only what it runs (a sim node no policies, the demonstrator neither the simulator's policies nor the models).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import importlib
import json
import signal
import tempfile
import threading
import time
from collections.abc import Callable

import numpy as np

from lfd.ros import graph
from lfd.ros.graph import RosError, Say, rospy
from lfd.ros.names import (
    CLOCKS,
    COMMAND_TIMEOUT,
    CONDITIONS,
    DEFAULT_DEMOS,
    DEFAULT_POLICY,
    DEFAULT_STARTS,
    LOCALISATION,
    MAX_STARTS,
    OBSTACLES,
    POLICY_NAMES,
    REGIONS,
    WATCHDOG,
)
from lfd.world.maps import load_map


def _module(name: str):
    """``lfd.<name>``, imported when a subcommand needs it (see the module docstring)."""
    return importlib.import_module(f"lfd.{name}")


def _count(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argparse type: a whole number in [low, high]."""

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if n < low or (high is not None and n > high):
            raise argparse.ArgumentTypeError(f"{n} is not in [{low}, {high if high is not None else 'any'}]")
        return n

    return parse


def _on_signals(stop: Callable[[], None]) -> None:
    """SIGINT and SIGTERM call ``stop`` (a node's orderly end) instead of raising."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop())


@contextlib.contextmanager
def _sigterm_interrupts():
    """SIGTERM ends the command as Ctrl-C does (its ``finally`` blocks stop what it started)."""

    def interrupt(*_):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _settled() -> None:
    """A node set up (its imports, model, policy and connections): what exists now lives as long as the node, so
    the garbage collector's full passes, which would walk it all (a pause of milliseconds in a command period),
    leave it alone from now on."""
    gc.collect()
    gc.freeze()


def _shutdown(reason: str) -> None:
    if rospy.core.is_initialized():
        rospy.signal_shutdown(reason)


def cmd_sim(args) -> int:
    sim = _module("ros.sim")
    m = load_map(args.task)
    say = Say("lfd ros sim")
    node = sim.SimNode(
        m,
        clock=args.clock,
        odometry_noise=args.odometry_noise,
        depth_noise=args.depth_noise,
        say=say,
        command_timeout=args.command_timeout,
    )
    graph.init_node("lfd_sim", args.remap)
    node.connect()
    _on_signals(node.stop)
    _settled()
    first = None
    if args.start is not None or args.clock == "realtime":
        sr = m.start_region
        pose = args.start if args.start is not None else [(sr.xmin + sr.xmax) / 2, (sr.ymin + sr.ymax) / 2, 0.0]
        first = sim.Episode(0, np.asarray(pose, dtype=float), stop_at_goal=not args.no_stop_at_goal)
    say.info(f"{m.name} on {graph.master_uri()} as {rospy.get_name()}, clock {args.clock}")
    try:
        node.run(first)
    finally:
        _shutdown("lfd ros sim stopped")
    return 0


def _param(args, name: str, private: dict, default=None):
    """An option's value, else the node's private ROS parameter ``name`` (in ``private``), else ``default``."""
    value = getattr(args, name)
    return private.get(name, default) if value is None else value


def _drive_settings(args) -> dict:
    """The drive node's settings: each option given, else its private ROS parameter (``~task``, ``~model``, ...,
    read in one call to the master), else the default; a :class:`RosError` naming a missing or bad one."""
    private = rospy.get_param("~", {})
    private = private if isinstance(private, dict) else {}
    s = {
        "task": _param(args, "task", private),
        "model": _param(args, "model", private),
        "policy": _param(args, "policy", private, DEFAULT_POLICY),
        "obstacles": _param(args, "obstacles", private, OBSTACLES[0]),
        "localisation": _param(args, "localisation", private, LOCALISATION[0]),
        "watchdog": float(_param(args, "watchdog", private, WATCHDOG)),
        "rrd": _param(args, "rrd", private) or None,
    }
    for name in ("task", "model"):
        if not s[name]:
            raise RosError(f"--{name} (or ~{name}) is required: the map and the model to drive")
    if s["policy"] not in POLICY_NAMES:
        raise RosError(f"~policy must be one of {', '.join(POLICY_NAMES)}, got {s['policy']!r}")
    for name, known in (("obstacles", OBSTACLES), ("localisation", LOCALISATION)):
        if s[name] not in known:
            raise RosError(f"~{name} must be one of {', '.join(known)}, got {s[name]!r}")
    return s


def _policy_of(settings: dict, args, map) -> dict:
    """The :meth:`lfd.ros.drive.DriveNode.use` arguments of ``settings``: its model loaded and checked against
    ``map``."""
    model_path, kind = settings["model"], settings["policy"]
    mixture = _module("models.mixture").Mixture.load(model_path)
    _module("pipeline.rollouts").check_model(mixture, map, str(model_path), allow_other_map=args.allow_other_map)
    return dict(
        kind=kind,
        model=mixture,
        options={"obstacles": settings["obstacles"]} if kind == "stable" else {},
        obstacles=settings["obstacles"],
        localisation=settings["localisation"],
        rrd=settings["rrd"],
    )


@contextlib.contextmanager
def _naming_the_model(settings: dict):
    """A model the policy cannot use: one line naming the file and the policy."""
    try:
        yield
    except ValueError as exc:
        raise ValueError(
            f"{settings['model']}: the {settings['policy']}-driven policy cannot use this model: {exc}"
        ) from None


#: The settings a drive node takes anew between episodes (:meth:`lfd.ros.drive.DriveNode.use`); the map and the
#: watchdog are the node's for its life.
FOLLOWED = ("model", "policy", "obstacles", "localisation", "rrd")


def cmd_drive(args) -> int:
    drive = _module("ros.drive")
    say = Say("lfd ros drive")
    graph.init_node("lfd_drive", args.remap)
    settings = _drive_settings(args)
    m = load_map(settings["task"])
    use = _policy_of(settings, args, m)
    with _naming_the_model(settings):
        node = drive.DriveNode(m, use.pop("kind"), use.pop("model"), watchdog=settings["watchdog"], say=say, **use)
    current = {k: settings[k] for k in FOLLOWED}

    def follow() -> None:
        # a sim episode starts: settings changed on the master since (lfd ros try's next policy) apply to it
        try:
            now = _drive_settings(args)
            wanted = {k: now[k] for k in FOLLOWED}
            if wanted != current:
                with _naming_the_model(now):
                    node.use(**_policy_of(now, args, m))
                current.update(wanted)
                say.info(f"{wanted['policy']} policy of {wanted['model']} from this episode on")
        except (OSError, ValueError) as exc:  # (RosError is a ValueError)
            say.warning(f"{exc}: keeping the {current['policy']} policy of {current['model']}")

    node.before_episode = follow
    node.connect()
    done = threading.Event()
    _on_signals(done.set)
    _settled()
    say.info(
        f"{settings['policy']} policy of {settings['model']} on {m.name}, as {rospy.get_name()} on {graph.master_uri()}"
    )
    try:
        while not done.wait(0.2) and not rospy.is_shutdown():
            pass
    finally:
        node.stop()
        time.sleep(0.2)  # the zero command leaves before the connections close
        _shutdown("lfd ros drive stopped")
    return 0


def cmd_try(args) -> int:
    with _sigterm_interrupts():
        summary = _try(args)
    summary.pop("rollouts")
    print(json.dumps(summary, indent=2))
    return 0


def _try(args) -> dict:
    return _module("ros.session").try_command(
        args.task,
        args.model,
        policy=args.policy,
        n_starts=args.starts,
        seed=args.seed,
        conditions=args.conditions,
        regions=args.regions,
        clock=args.clock,
        obstacles=args.obstacles,
        localisation=args.localisation,
        allow_other_map=args.allow_other_map,
        traces_out=args.traces,
        rrd=args.rrd,
        port=args.port,
        own_master=args.own_master,
        namespace=args.namespace,
    )


def cmd_demonstrate(args) -> int:
    with _sigterm_interrupts():
        summary = _demonstrate(args)
    print(json.dumps(summary, indent=2))
    return 0


def _demonstrate(args) -> dict:
    demonstrate = _module("ros.demonstrate")
    say = Say("lfd ros demonstrate")
    m = load_map(args.task)
    demos, skipped = demonstrate.draws(m, args.n, args.seed)
    graph.init_node("lfd_demonstrator", args.remap)
    node = demonstrate.Demonstrator(m, demos, say=say)
    node.connect()
    logs = tempfile.TemporaryDirectory(prefix="lfd-ros-demonstrate-")
    group = _module("ros.launch").ProcessGroup(logs.name)
    bag = None
    try:
        if args.bag:
            bag = demonstrate.record_bag(group, args.bag)
        node.wait_ready(recorder=bag is not None)
        report = node.run()
        files = [str(demonstrate.stop_bag(group, bag, args.bag))] if bag is not None else []
    finally:
        group.stop()
        logs.cleanup()
    return {"task": m.name, "n": args.n, "seed": args.seed, "skipped": skipped, "files": files, "demos": report}


def _remaps(p: argparse.ArgumentParser) -> None:
    p.add_argument("remap", nargs="*", metavar="NAME:=NEW", help="ROS remappings (odom:=/robot/odom, __ns:=/robot)")


def add_parsers(add: Callable[..., argparse.ArgumentParser]) -> None:
    """Add ``ros`` and its subcommands: ``add(name, **kwargs)`` returns a new subparser."""
    ros = add(
        "ros",
        description="The learned policy on a ROS 1 graph (Noetic, from Debian: "
        "apt-get install ros-core python3-rospy ...): the simulated Turtlebot as a node, the policy as a node, "
        "both run from new starts in lockstep, and the costmap demonstrator over ROS.",
    )
    sub = ros.add_subparsers(dest="ros_command", required=True, metavar="SUBCOMMAND")

    p = sub.add_parser(
        "sim",
        help="the pybullet world as a robot: /odom, /scan, /tf, /clock out, /cmd_vel in",
        description="Publish the simulated Turtlebot's odom, scan, /tf and /clock and drive it by cmd_vel; "
        "episodes start at --start, on initialpose (RViz) or on lfd/start, and end at the goal, a contact or "
        "the time limit (reported on lfd/episode).",
    )
    p.add_argument("--task", required=True, help="map name in params/ or a map YAML file")
    p.add_argument(
        "--clock",
        choices=CLOCKS,
        default="realtime",
        help="realtime: a command period per period of the wall clock; lockstep: every period waits for its "
        "command (deterministic, as fast as the nodes go)",
    )
    p.add_argument(
        "--start",
        type=float,
        nargs=3,
        metavar=("X", "Y", "THETA"),
        default=None,
        help="start an episode there at once (realtime default: the start region's centre, heading 0)",
    )
    p.add_argument("--no-stop-at-goal", action="store_true", help="the first episode does not end at the goal")
    p.add_argument(
        "--odometry-noise",
        type=float,
        default=None,
        help="std of v [m/s] and ω [rad/s] noise (default the map's demonstration noise)",
    )
    p.add_argument("--depth-noise", type=float, default=None, help="std of each range [m] (default the map's)")
    p.add_argument(
        "--command-timeout",
        type=float,
        default=COMMAND_TIMEOUT,
        help=f"realtime: stop the robot after this many seconds without cmd_vel (default {COMMAND_TIMEOUT})",
    )
    _remaps(p)
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser(
        "drive",
        help="a learned policy as a node: odom and scan in, cmd_vel out",
        description="Drive a robot with a learned policy: odom and scan in, cmd_vel out at the command rate; "
        "options or the node's private parameters (~task, ~model, ~policy, ~obstacles, ~localisation, ~watchdog, "
        "~rrd); the parameters no option fixes, but for ~task and ~watchdog, are read again at each start of a sim "
        "node's episode.",
    )
    p.add_argument("--task", default=None, help="the robot's map (goal, limits, sensor)")
    p.add_argument("--model", default=None, help="model .npz written by 'lfd fit'")
    p.add_argument("--policy", choices=POLICY_NAMES, default=None, help=f"default {DEFAULT_POLICY}")
    p.add_argument(
        "--obstacles",
        choices=OBSTACLES,
        default=None,
        help="the moving obstacles tracked from the scan, or the map's (for the stable policy its boxes too)",
    )
    p.add_argument(
        "--localisation", choices=LOCALISATION, default=None, help="the pose under odometry noise (default particles)"
    )
    p.add_argument(
        "--watchdog",
        type=float,
        default=None,
        help=f"seconds without odom or scan before zero velocity (default {WATCHDOG})",
    )
    p.add_argument("--allow-other-map", action="store_true", help="run a model fitted on another map")
    p.add_argument("--rrd", default=None, help="log the run to this rerun recording (.rrd), written at the end")
    _remaps(p)
    p.set_defaults(func=cmd_drive)

    p = sub.add_parser(
        "try",
        help="a master, the sim and drive nodes, N starts in lockstep; a JSON summary as lfd rollout's",
        description="Start a master on 127.0.0.1 at a free port (or use ROS_MASTER_URI), the sim and drive nodes "
        "as processes of their own, run --starts starts per region and condition, print the summary in the form "
        "of 'lfd rollout''s, and stop every process it started.",
    )
    p.add_argument("--task", required=True, help="map name or file")
    p.add_argument("--model", required=True, help="model .npz written by 'lfd fit'")
    p.add_argument("--policy", choices=POLICY_NAMES, default=DEFAULT_POLICY, help=f"default {DEFAULT_POLICY}")
    p.add_argument(
        "--starts",
        type=_count(1, MAX_STARTS),
        default=DEFAULT_STARTS,
        help=f"starts per start region (default {DEFAULT_STARTS}, at most {MAX_STARTS})",
    )
    p.add_argument("--seed", type=_count(0), default=0, help="seed of the starts and noise (default 0)")
    p.add_argument("--regions", nargs="+", default=list(REGIONS), choices=REGIONS, help="start regions (default both)")
    p.add_argument("--conditions", nargs="+", default=["static"], choices=CONDITIONS, help="default static")
    p.add_argument("--clock", choices=CLOCKS, default="lockstep", help="the sim node's clock (default lockstep)")
    p.add_argument(
        "--obstacles",
        choices=OBSTACLES,
        default=OBSTACLES[0],
        help="the moving obstacles tracked from the scan, or the map's (for the stable policy its boxes too)",
    )
    p.add_argument(
        "--localisation",
        choices=LOCALISATION,
        default=LOCALISATION[0],
        help="the pose under odometry noise (default particles), as lfd rollout's",
    )
    p.add_argument("--allow-other-map", action="store_true", help="run a model fitted on another map")
    p.add_argument("--traces", default=None, help="write every trace to this .npz (as lfd rollout --traces)")
    p.add_argument("--rrd", default=None, help="the drive node logs the episodes to this rerun recording (.rrd)")
    p.add_argument("--port", type=_count(1, 65535), default=None, help="the own master's port (default a free one)")
    p.add_argument("--own-master", action="store_true", help="start a master even when ROS_MASTER_URI is set")
    p.add_argument("--namespace", default="/", help="the nodes' namespace (to run beside another session)")
    p.set_defaults(func=cmd_try)

    p = sub.add_parser(
        "demonstrate",
        help="the costmap demonstrator as a node driving the sim node, recorded with rosbag",
        description="Give --n demonstrations (lfd demos' draws from --seed) to a running sim node over ROS, "
        "recorded into --bag with rosbag record (odom, scan, cmd_vel, a goal per demonstration, /tf); then "
        "'lfd import BAG --split goal --map TASK' and 'lfd fit'.",
    )
    p.add_argument("--task", required=True, help="map name or file (the sim node's)")
    p.add_argument("--n", type=_count(1), default=DEFAULT_DEMOS, help=f"demonstrations (default {DEFAULT_DEMOS})")
    p.add_argument("--seed", type=_count(0), default=0, help="seed of the demonstrations' draws (default 0)")
    p.add_argument("--bag", default=None, help="record the session into this ROS 1 .bag with rosbag record")
    _remaps(p)
    p.set_defaults(func=cmd_demonstrate)
