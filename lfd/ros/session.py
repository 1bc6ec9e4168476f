"""``lfd ros try``: a ROS graph of lfd's nodes, N starts run through it, a summary in ``lfd rollout``'s form.

A :class:`Session` is a master (its own, ``rosmaster`` on 127.0.0.1 at a free port, or the one ``ROS_MASTER_URI``
names), the nodes it starts (separate processes in one process group, :mod:`lfd.ros.launch`), and this process
as the coordinator node: it sends each start on ``lfd/start`` and collects the sim node's ``end`` of each episode
and the drive node's statistics. Closing it (also on an error, Ctrl-C, SIGTERM, or a node that died: one line
saying which) stops every process it started.

:func:`try_command` runs a task's starts in lockstep through a sim and a drive node: the same starts, noise
streams and model as ``lfd rollout`` (:func:`lfd.pipeline.stages.closed_loop`), so the outcomes are its own; the
paths agree to the float32 rounding of the LaserScan (``docs/notes/ros.md``).
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lfd.evaluation.conditions import noise_seeds, sample_starts
from lfd.evaluation.names import CONDITIONS, REGIONS
from lfd.evaluation.onboard import check_localisation, check_obstacles
from lfd.evaluation.rollout import rollout_from_trace, save_traces, summarize
from lfd.io import prepare_output
from lfd.models.mixture import Mixture
from lfd.pipeline.rollouts import check_model, closed_loop_header, start_seed
from lfd.ros import graph
from lfd.ros.drive import build_policy
from lfd.ros.graph import RosError, Say, rospy
from lfd.ros.launch import ProcessGroup, node_command, start_master
from lfd.ros.names import DRIVE, SIM
from lfd.world.maps import load_map
from lfd.world.references import reference_lengths

__all__ = ["Session", "try_command", "percentiles"]

#: Seconds between two pings of the sim node while :meth:`Session.wait_ready` waits for the nodes to connect.
POLL_EVERY = 0.1


def percentiles(values, qs=(50, 99)) -> dict | None:
    """``{"p50": ..., "p99": ..., "n": ...}`` of ``values`` (None when there are none)."""
    v = np.asarray(list(values), dtype=float)
    if len(v) == 0:
        return None
    out = {f"p{q}": float(np.percentile(v, q)) for q in qs}
    out["n"] = int(len(v))
    return out


def _join(ns: str, name: str) -> str:
    return f"{ns.rstrip('/')}/{name}" if ns not in ("", "/") else f"/{name}"


class Session:
    """A master, the nodes started in it, and this process as the coordinator (a context manager).

    Parameters
    ----------
    master : str, optional
        A master's URI to use; None: ``ROS_MASTER_URI`` when it is set, else a master of the session's own.
    own_master : bool
        Start a master of its own even when ``ROS_MASTER_URI`` is set.
    port : int, optional
        The own master's port (default: a free one); a port in use is refused.
    namespace : str
        Where the session's nodes and topics live ("/" default); ``/clock`` is remapped into it
        when it is not "/", so sessions in other namespaces of one master do not mix.
    log_dir : path, optional
        The processes' output (default: a temporary folder, removed at close unless a process failed).
    say : Say, optional
    """

    def __init__(
        self,
        *,
        master: str | None = None,
        own_master: bool = False,
        port: int | None = None,
        namespace: str = "/",
        log_dir: str | os.PathLike | None = None,
        say: Say | None = None,
    ):
        self.namespace = "/" + namespace.strip("/") if namespace.strip("/") else "/"
        self.say = say or Say("lfd ros try")
        self._tmp = None
        if log_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="lfd-ros-")
            log_dir = self._tmp.name
        self.log_dir = Path(log_dir)
        env_uri = os.environ.get("ROS_MASTER_URI")
        self.own = master is None and (own_master or not env_uri)
        self.port = port
        self.uri = master or (None if self.own else env_uri)
        self.group = ProcessGroup(self.log_dir / "logs")
        self.nodes: dict[str, object] = {}
        self._cv = threading.Condition()
        self._ends: dict[int, dict] = {}
        self._stats: dict[int, dict] = {}
        self._pongs: list[dict] = []
        self._pings = 0
        self._opened = False

    # ------------------------------------------------------------------------------------------------ lifecycle
    def open(self) -> Session:
        if self.own:
            port = graph.free_port() if self.port is None else int(self.port)
            if not graph.port_free(port):
                raise RosError(
                    f"port {port} is in use (another master? another 'lfd ros try'?): leave out --port for a free "
                    f"one, or set ROS_MASTER_URI=http://127.0.0.1:{port} to use the master there"
                )
            self.uri = start_master(self.group, port)
        else:
            graph.check_master(self.uri)
            for name in (SIM, DRIVE):
                node = _join(self.namespace, name)
                if graph.node_alive(node, self.uri):
                    raise RosError(
                        f"the master at {self.uri} already runs {node} (another 'lfd ros try'?): pass --namespace "
                        "to run beside it"
                    )
        os.environ["ROS_MASTER_URI"] = self.uri
        if self.uri.startswith("http://127.0.0.1"):
            os.environ.setdefault("ROS_IP", "127.0.0.1")
        self.group.env.update(ROS_MASTER_URI=self.uri, ROS_NAMESPACE=self.namespace)
        if "ROS_IP" in os.environ:
            self.group.env["ROS_IP"] = os.environ["ROS_IP"]
        graph.init_node("lfd_try", anonymous=True)
        if rospy.get_param("/use_sim_time", None) is not True:
            rospy.set_param("/use_sim_time", True)
        ns = self.namespace
        self.topics = {name: _join(ns, name) for name in ("lfd/start", "lfd/episode", "lfd/drive_stats")}
        self._pub_start = rospy.Publisher(self.topics["lfd/start"], graph.std_msgs.String, queue_size=50)
        self._subs = [
            rospy.Subscriber(self.topics["lfd/episode"], graph.std_msgs.String, self._on_episode, queue_size=100),
            rospy.Subscriber(self.topics["lfd/drive_stats"], graph.std_msgs.String, self._on_stats, queue_size=100),
        ]
        self._opened = True
        return self

    def remaps(self) -> list[str]:
        """The remappings a session's node gets: ``/clock`` into the namespace when it is not "/" (two clocks on
        one topic would make one of them; ``/tf`` stays global, frames being the robot's own)."""
        return [] if self.namespace == "/" else [f"/clock:={_join(self.namespace, 'clock')}"]

    def close(self) -> None:
        """Stop every process the session started (nodes, then the master) and unsubscribe."""
        for sub in getattr(self, "_subs", []):
            sub.unregister()
        if getattr(self, "_pub_start", None) is not None:
            self._pub_start.unregister()
        self._subs, self._pub_start = [], None
        failed = any(c.popen.poll() not in (None, 0) for c in self.group.children)
        nodes = [c for c in self.group.children if c.name != "rosmaster"]
        for child in nodes:
            self.group.stop_child(child)
        self.group.stop()
        if self._tmp is not None and not failed:
            self._tmp.cleanup()

    def __enter__(self) -> Session:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # -------------------------------------------------------------------------------------------------- nodes
    def start_node(self, name: str, args: Sequence[str], *, lasting: bool = True):
        """Start ``lfd ros <args>`` as node ``name`` of the session (its namespace, remappings); one running
        already with the same arguments is kept, one with others stopped first."""
        argv = node_command(*args, f"__name:={name}", *self.remaps())
        running = self.nodes.get(name)
        if running is not None:
            if running.argv == argv and running.popen.poll() is None:
                return running
            self.stop_node(name)
        child = self.group.start(name, argv, lasting=lasting)
        self.nodes[name] = child
        return child

    def set_params(self, name: str, params: dict) -> None:
        """Set the private ROS parameters of node ``name`` of the session (``<namespace>/<name>/<key>``)."""
        rospy.set_param(_join(self.namespace, name), params)

    def next_index(self) -> int:
        """A new episode index (unique in the session)."""
        self._index = getattr(self, "_index", -1) + 1
        return self._index

    def stop_node(self, name: str, *, kill: bool = False) -> int:
        """Stop node ``name`` (SIGTERM: it commands zero and leaves; ``kill``: SIGKILL); its exit code."""
        child = self.nodes.pop(name)
        code = self.group.stop_child(child, 9 if kill else 15)
        self.group.children.remove(child)
        return code

    # --------------------------------------------------------------------------------------------- messages
    def _on_episode(self, msg) -> None:
        try:
            payload = graph.payload_of(msg)
        except RosError:
            return
        with self._cv:
            if payload.get("event") == "end" and payload.get("tag") is not None:
                self._ends[payload["tag"]] = payload
            elif payload.get("event") == "pong":
                self._pongs.append(payload)
            self._cv.notify_all()

    def _on_stats(self, msg) -> None:
        try:
            payload = graph.payload_of(msg)
        except RosError:
            return
        with self._cv:
            self._stats[int(payload["index"])] = payload
            self._cv.notify_all()

    def send(self, payload: dict) -> None:
        """Publish ``payload`` on the sim's ``lfd/start``."""
        self._pub_start.publish(graph.string_msg(payload))

    def _wait(self, ready, what: str, timeout: float, poll=None, every: float = POLL_EVERY):
        """Wait until ``ready()`` (under the lock) is truthy; :class:`RosError` when a node dies or on timeout.
        ``poll`` is called at most once every ``every`` seconds: each answer wakes the wait, and a poll per answer
        would keep the nodes busy answering while the one being waited for starts up."""
        with self._cv:
            return graph.wait_polled(
                self._cv,
                ready,
                timeout=timeout,
                timed_out=f"{what} within {timeout:g} s (logs: {self.group.log_dir})",
                check=self.group.check,
                poll=poll,
                every=every,
            )

    def wait_ready(self, *, drive: bool = True, subscribers: int = 0, timeout: float = 120.0) -> dict:
        """Ping the sim node until its publishers reach who they should: the drive node (odom, scan, episode;
        its ``cmd_vel`` reaching the sim) and this coordinator, plus ``subscribers`` more on odom and scan (a
        bag recorder); returns the last pong's links. (A lockstep period's command that goes out before the sim
        hears ``cmd_vel`` is lost, and the drive node answers each stamp once: the sim would wait for good. So
        the drive node's own publisher must write to the sim too: the sim's side of a connection can count it
        before the drive's does.)"""
        need = {"odom": subscribers + drive, "scan": subscribers + drive, "episode": 1 + drive, "cmd_vel": drive}
        # only the answers to this call's pings count: an older one may tell of a node that has gone since
        self._pongs.clear()
        sent: set[str] = set()

        def ping():
            self._pings += 1
            key = f"{os.getpid()}:{id(self)}:{self._pings}"
            sent.add(key)
            self.send({"ping": key})

        sim, cmd_vel = _join(self.namespace, SIM), _join(self.namespace, "cmd_vel")

        def ok():
            for pong in self._pongs:
                if pong.get("ping") in sent and all(pong["links"].get(k, 0) >= n for k, n in need.items()):
                    if not drive or (
                        self._subs[1].get_num_connections() >= 1
                        and sim in graph.writes_to(_join(self.namespace, DRIVE), cmd_vel, self.uri)
                    ):
                        return pong["links"]
            self._pongs.clear()
            return None

        return self._wait(
            ok,
            f"the nodes of {self.namespace} did not connect (is {_join(self.namespace, SIM)} up?)",
            timeout,
            poll=ping,
        )

    def run_episode(self, payload: dict, *, timeout: float = 300.0, stats: bool = True) -> dict:
        """Send one start (``payload``, with its ``index``; a tag of the session's is added) and wait for its end;
        the end's payload, with the drive node's statistics under ``"stats"`` when ``stats``."""
        index = int(payload["index"])
        tag = f"{os.getpid()}:{id(self)}:{index}"
        self.send({**payload, "tag": tag})
        end = self._wait(lambda: self._ends.pop(tag, None), f"no end of episode {index} from the sim node", timeout)
        if stats:
            try:
                end["stats"] = self._wait(lambda: self._stats.pop(index, None), "no statistics from the drive", 10.0)
            except RosError:
                end["stats"] = None
        return end


def _summary_latency(ends: list[dict]) -> dict:
    stats = [e["stats"] for e in ends if e.get("stats")]
    return {
        "latency_ms": percentiles(x for s in stats for x in s["latency_ms"]),
        "scan_latency_ms": percentiles(x for s in stats for x in s["scan_latency_ms"]),
        "policy_step_ms": percentiles(x for s in stats for x in s["step_ms"]),
    }


def try_command(
    task: str,
    model_path: str | os.PathLike,
    *,
    policy: str = "time",
    n_starts: int = 10,
    seed: int = 0,
    conditions: Sequence[str] = ("static",),
    regions: Sequence[str] = ("demo",),
    clock: str = "lockstep",
    obstacles: str = "sensed",
    localisation: str = "particles",
    allow_other_map: bool = False,
    traces_out: str | os.PathLike | None = None,
    rrd: str | os.PathLike | None = None,
    reference: bool = True,
    session: Session | None = None,
    port: int | None = None,
    own_master: bool = False,
    namespace: str = "/",
    say: Say | None = None,
) -> dict:
    """``lfd ros try``: ``n_starts`` starts per region and condition through a sim node (``clock``) and a drive
    node (``policy`` of the model at ``model_path``), started in ``session`` (default: a new :class:`Session`).

    The starts, noise seeds, what the robot knows (``obstacles``, ``localisation``: the drive node's on-board
    perception) and summary are ``lfd rollout``'s (:func:`lfd.cli.pipeline.rollout_command`; the pose-estimate
    and tracking errors are the drive node's own and not in it); the summary adds ``ros``: the master, the clock,
    the wall time of the episodes and the drive node's latencies [ms] (``latency_ms``: from the arrival of a
    period's last input to its command's publish; ``scan_latency_ms``: from the scan's arrival, in the periods
    that have one; ``policy_step_ms``: the on-board step alone, perception and policy). ``rrd``: the drive node
    logs the episodes (paths, commands) to this rerun recording, written when the node stops.

    Returns
    -------
    dict
        JSON-ready, with ``rollouts`` (not JSON: the :class:`lfd.evaluation.rollout.Rollout` of every episode by
        (condition, region)) popped by the CLI.
    """
    m = load_map(task)
    mixture = Mixture.load(model_path)
    check_model(mixture, m, str(model_path), allow_other_map=allow_other_map)
    check_localisation(localisation)
    check_obstacles(obstacles)
    options = {"obstacles": obstacles} if policy == "stable" else {}
    if policy != "stable":  # (the stable policy's distillation is the drive node's to do, and to refuse)
        try:  # a model the policy cannot use fails here, naming the file, before any process starts
            build_policy(policy, mixture, m, options)
        except ValueError as exc:
            raise ValueError(f"{model_path}: the {policy}-driven policy cannot use this model: {exc}") from None
    for c in conditions:
        if c not in CONDITIONS:
            raise ValueError(f"unknown condition {c!r}; choose from {', '.join(CONDITIONS)}")
        if "moving" in c and m.moving_obstacle is None:
            raise ValueError(f"map {m.name!r} has no moving_obstacle for the {c} condition")
    for r in regions:
        if r not in REGIONS:
            raise ValueError(f"unknown start region {r!r}; choose from {', '.join(REGIONS)}")
    for out in (traces_out, rrd):
        if out is not None:
            prepare_output(out)
    starts = {r: sample_starts(m, n_starts, r, seed=start_seed(seed, r)) for r in dict.fromkeys(regions)}
    task_arg = str(task)
    own = session is None
    session = session or Session(own_master=own_master, port=port, namespace=namespace, say=say)
    sim_args = ["sim", "--task", task_arg, "--clock", clock]
    # the rest of the drive node's settings are its private parameters, which it reads again at each episode's
    # start: a session's drive node drives one call's policy after another's without a new process
    drive_args = ["drive", "--task", task_arg] + (["--allow-other-map"] if allow_other_map else [])
    drive_params = {
        "model": str(Path(model_path).resolve()),
        "policy": policy,
        "obstacles": obstacles,
        "localisation": localisation,
        "rrd": "" if rrd is None else str(Path(rrd).resolve()),
    }
    results: dict = {}
    ends: list[dict] = []
    try:
        if own:
            session.open()
        session.set_params(DRIVE, drive_params)
        session.start_node(SIM, sim_args)
        session.start_node(DRIVE, drive_args)
        session.wait_ready()
        t0 = time.perf_counter()
        for condition in dict.fromkeys(conditions):
            for region, xy in starts.items():
                seeds = noise_seeds(seed, np.arange(len(xy)))
                runs = []
                for start, noise_seed in zip(xy, seeds):
                    end = session.run_episode(
                        {
                            "index": session.next_index(),
                            "pose": start.tolist(),
                            "seed": int(noise_seed),
                            "condition": condition,
                            "stop_at_goal": True,
                        }
                    )
                    if end["outcome"] not in ("goal", "contact", "timeout"):
                        raise RosError(f"episode {end['index']} ended {end['outcome']}: {end.get('error', '')}")
                    ends.append(end)
                    runs.append(end)
                results[condition, region] = runs
        wall = time.perf_counter() - t0
    finally:
        if own:  # (a session given keeps its nodes: the next call with the same sim reuses it)
            session.close()
    summary = closed_loop_header(
        m, model_path, [policy], seed=seed, n_starts=n_starts, obstacles=obstacles, localisation=localisation
    )
    summary["results"][policy] = {}
    rollouts = {}
    for (condition, region), runs in results.items():
        xy = starts[region]
        refs = reference_lengths(m, xy[:, :2]) if reference else np.full(len(xy), np.nan)
        moving = "moving" in condition
        done = [
            rollout_from_trace(
                m,
                e["start"],
                e["trace"],
                e["outcome"],
                e["contact_steps"],
                reference_length=ref,
                moving_obstacle=moving,
            )
            for e, ref in zip(runs, refs)
        ]
        rollouts[condition, region] = done
        summary["results"][policy].setdefault(condition, {})[region] = summarize(done)
    summary["ros"] = {
        "master": session.uri,
        "clock": clock,
        "episodes": len(ends),
        "wall_s": wall,
        "rollouts_per_s": len(ends) / wall if wall > 0 else None,
        **_summary_latency(ends),
    }
    if traces_out is not None:
        from_traces = {(policy, c, r): runs for (c, r), runs in rollouts.items()}
        save_traces(traces_out, from_traces, meta={k: v for k, v in summary.items() if k != "results"})
        summary["traces"] = str(traces_out)
    summary["rollouts"] = rollouts
    return summary
