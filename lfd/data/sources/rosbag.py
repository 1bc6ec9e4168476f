"""ROS bags in and out: ROS 1 ``.bag`` and ROS 2 ``.db3`` / ``.mcap`` through the pure-Python ``rosbags`` package.

Import (:func:`read_bags`) turns a Turtlebot recording into :class:`~lfd.data.RawDemos` in the Turtlebot layout:

- ``/odom`` (nav_msgs/Odometry): pose (quaternion -> yaw) and body twist v, omega;
- ``/scan`` (sensor_msgs/LaserScan): the shortest valid range over the front sector and its bearing; or a depth
  image topic (sensor_msgs/Image, ``32FC1`` [m] or ``16UC1`` [mm]): the shortest range over a horizontal band of
  rows, each pixel's depth turned into a planar range and bearing by the pinhole model of a camera of ``depth_fov``;
- ``/cmd_vel`` (geometry_msgs/Twist at its bag time, or TwistStamped at its stamp): the ``commands`` stream;
- ``/tf``, ``/tf_static`` (tf2_msgs/TFMessage): the map -> odom transform where present (the latest one at each
  sample's time), so poses come out in the map frame; without it they stay in the odometry frame;
- the goal: ``/move_base_simple/goal`` or ``/goal_pose`` (geometry_msgs/PoseStamped), else the map file's goal or
  one given.

Samples are taken at the sensor's stamps (the scan or depth rate); odometry is interpolated onto them linearly
(yaw unwrapped). One bag may hold several demonstrations: ``split="goal"`` starts one at each goal message,
``split="idle"`` cuts at the middle of every idle period longer than ``idle_split`` seconds, ``split="none"``
keeps one per bag. Time starts at 0 at each demonstration's first sample (``meta["t0"]`` keeps the stamp).

Export (:func:`write_bag`) writes demonstrations or rollouts as such a recording, with rosbags' own writers: odom
at ``odom_rate`` (linear interpolation of the samples), a scan per sample, cmd_vel per command, a goal per demo,
odom -> base_link on /tf and a fixed map -> odom on /tf_static; optional stamp jitter, dropped messages and an odom
offset make the streams look like a robot's.

ROS 1 bags are read and written with the Noetic type store (the default store is ROS 2's), ROS 2 bags with Humble's;
bags with embedded definitions use those.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lfd.data.channels import TURTLEBOT, TURTLEBOT_COMMANDS
from lfd.data.demos import Channels, Demonstration, RawDemos
from lfd.io import LfdFileError
from lfd.metrics import wrap_angle
from lfd.optional import require

__all__ = [
    "BagError",
    "Topics",
    "FORMATS",
    "bag_format",
    "read_bag",
    "read_bags",
    "write_bag",
    "raycast",
    "yaw_from_quaternion",
]

ODOMETRY = "nav_msgs/msg/Odometry"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
IMAGE = "sensor_msgs/msg/Image"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"

#: Output formats of :func:`write_bag`: ROS 1 bag file; ROS 2 bag folder with an MCAP or SQLite file.
FORMATS = ("bag", "mcap", "db3")
#: Half-width of the default front sector [rad]: the simulator's Kinect-like 57 degree field of view.
FRONT_SECTOR = math.radians(57.0) / 2
_NS = 1_000_000_000


class BagError(LfdFileError):
    """A bag that cannot be imported: unsupported, empty, truncated, missing topics, wrong types, bad stamps."""


@dataclass(frozen=True)
class Topics:
    """Topic names read by :func:`read_bags`; ``depth`` set replaces the scan by a depth image topic."""

    odom: str = "/odom"
    cmd_vel: str = "/cmd_vel"
    scan: str = "/scan"
    depth: str | None = None
    tf: str = "/tf"
    tf_static: str = "/tf_static"
    goals: tuple[str, ...] = ("/move_base_simple/goal", "/goal_pose")


# --------------------------------------------------------------------------------------------------- helpers
def yaw_from_quaternion(x, y, z, w):
    """Yaw [rad] of quaternions (arrays or floats), in (-pi, pi]."""
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def typestore(ros: int):
    _module = require("rosbags.typesys")
    Stores, get_types_from_msg, get_typestore = _module.Stores, _module.get_types_from_msg, _module.get_typestore

    if ros == 1:
        store = get_typestore(Stores.ROS1_NOETIC)
        # Noetic's store has no tf2_msgs; its definition is one line
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_MESSAGE))
        return store
    return get_typestore(Stores.ROS2_HUMBLE)


def bag_format(path: str | os.PathLike) -> int:
    """1 for a ROS 1 ``.bag``, 2 for a ROS 2 ``.db3``/``.mcap`` file or bag folder; :class:`BagError` otherwise."""
    p = Path(path)
    if p.is_dir():
        if (p / "metadata.yaml").is_file():
            return 2
        raise BagError(f"{p}: a folder without metadata.yaml is not a ROS 2 bag")
    if not p.exists():
        raise BagError(f"{p}: no such file")
    if p.suffix == ".bag":
        return 1
    if p.suffix in (".db3", ".mcap"):
        return 2
    raise BagError(
        f"{p}: unsupported format {p.suffix or '(no suffix)'!r}; bags are ROS 1 .bag, ROS 2 .db3 or "
        f".mcap (or a ROS 2 bag folder)"
    )


def _stamp_ns(stamp) -> int:
    return int(stamp.sec) * _NS + int(stamp.nanosec)


@dataclass
class _Streams:
    """The messages of one bag, as arrays; times in ns (int64)."""

    odom_t: np.ndarray
    odom: np.ndarray  # (n, 5): x, y, yaw, v, omega in the odometry frame
    odom_frame: str
    sensor_t: np.ndarray
    sensor: np.ndarray  # (m, 2): obstacle distance [m], bearing [rad]
    cmd_t: np.ndarray
    cmd: np.ndarray  # (k, 2): v, omega
    tf_t: np.ndarray  # map -> odom transforms: (j,) ns and (j, 3) x, y, yaw
    tf: np.ndarray
    goal_t: np.ndarray
    goals: np.ndarray  # (g, 2) x, y
    goal_frames: list[str]
    counts: dict[str, int] = field(default_factory=dict)


def _topics_line(reader) -> str:
    return ", ".join(f"{name} [{info.msgtype}]" for name, info in sorted(reader.topics.items())) or "none"


def _connections(reader, path, topic: str, types: Sequence[str], required: bool, option: str):
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        if required:
            raise BagError(f"{path}: no topic {topic!r} (the bag has: {_topics_line(reader)}); set {option}")
        return []
    for c in conns:
        if c.msgtype not in types:
            raise BagError(f"{path}: topic {topic!r} has type {c.msgtype}, expected {' or '.join(types)}")
    return conns


def _check_order(path, topic: str, t: np.ndarray) -> None:
    back = np.nonzero(np.diff(t) < 0)[0]
    if len(back):
        i = int(back[0]) + 1
        raise BagError(
            f"{path}: topic {topic!r}: time stamp goes backwards at message {i} "
            f"({t[i] / _NS:.9f} s after {t[i - 1] / _NS:.9f} s)"
        )


def _scan_minima(scans: list, sector: tuple[float, float]) -> np.ndarray:
    """Shortest valid range in the sector and its bearing (m, 2) of m LaserScans; range_max and 0 if none.

    Scans of one geometry (the usual case) are stacked and reduced at once."""
    n = {len(m.ranges) for m in scans}
    if len(n) > 1:
        return np.vstack([_scan_minima([m], sector) for m in scans])
    ranges = np.stack([np.asarray(m.ranges, dtype=float) for m in scans]) if n != {0} else np.zeros((len(scans), 0))
    head = np.array([(m.angle_min, m.angle_increment, m.range_min, m.range_max) for m in scans])
    angles = head[:, :1] + head[:, 1:2] * np.arange(ranges.shape[1])[None, :]
    valid = (
        np.isfinite(ranges)
        & (ranges >= head[:, 2:3])
        & (ranges <= head[:, 3:4])
        & (angles >= sector[0] - 1e-6)
        & (angles <= sector[1] + 1e-6)
    )
    masked = np.where(valid, ranges, np.inf)
    i = masked.argmin(axis=1) if ranges.shape[1] else np.zeros(len(scans), dtype=int)
    rows = np.arange(len(scans))
    best = masked[rows, i] if ranges.shape[1] else np.full(len(scans), np.inf)
    seen = best < head[:, 3]
    return np.column_stack(
        [np.where(seen, best, head[:, 3]), np.where(seen, angles[rows, i] if ranges.shape[1] else 0.0, 0.0)]
    )


def _depth_minimum(msg, path, band: tuple[float, float], fov: float, range_max: float) -> tuple[float, float]:
    h, w = int(msg.height), int(msg.width)
    if msg.encoding == "32FC1":
        dtype, scale = np.dtype("<f4" if not msg.is_bigendian else ">f4"), 1.0
    elif msg.encoding == "16UC1":
        dtype, scale = np.dtype("<u2" if not msg.is_bigendian else ">u2"), 1e-3
    else:
        raise BagError(f"{path}: depth image encoding {msg.encoding!r}; only 32FC1 [m] and 16UC1 [mm] are read")
    data = np.asarray(msg.data, dtype=np.uint8)
    if h * int(msg.step) > data.size or int(msg.step) < w * dtype.itemsize:
        raise BagError(f"{path}: depth image of {w} x {h} with step {msg.step} holds only {data.size} bytes")
    rows = data[: h * int(msg.step)].reshape(h, int(msg.step))[:, : w * dtype.itemsize]
    depth = rows.copy().view(dtype).astype(float) * scale
    r0, r1 = int(math.floor(band[0] * h)), max(int(math.ceil(band[1] * h)), int(math.floor(band[0] * h)) + 1)
    z = depth[r0:r1]
    fx = (w / 2) / math.tan(fov / 2)
    u = np.arange(w) + 0.5 - w / 2
    lateral = np.sqrt(1.0 + (u / fx) ** 2)  # planar range over depth, per column
    rng = z * lateral
    valid = np.isfinite(rng) & (z > 0)
    if not valid.any():
        return float(range_max), 0.0
    flat = int(np.argmin(np.where(valid, rng, np.inf)))
    col = flat % w
    d = float(rng.flat[flat])
    if d >= range_max:
        return float(range_max), 0.0
    return d, float(math.atan2(-u[col], fx))


def _read_streams(path: Path, topics: Topics, *, sector, depth_band, depth_fov, range_max) -> _Streams:
    _module = require("rosbags.highlevel")
    AnyReader, AnyReaderError = _module.AnyReader, _module.AnyReaderError
    Reader1Error = require("rosbags.rosbag1").ReaderError
    Reader2Error = require("rosbags.rosbag2").ReaderError

    ros = bag_format(path)
    try:
        reader = AnyReader([path], default_typestore=typestore(ros))
        reader.open()
    except (AnyReaderError, Reader1Error, Reader2Error, OSError, ValueError, KeyError, EOFError) as exc:
        raise BagError(
            f"{path}: not a readable ROS {ros} bag (empty, truncated or corrupt: "
            f"{' '.join(str(exc).split()) or type(exc).__name__})"
        ) from None
    try:
        if not reader.connections or reader.message_count == 0:
            raise BagError(f"{path}: the bag holds no messages")
        odom_c = _connections(reader, path, topics.odom, (ODOMETRY,), True, "--odom-topic")
        cmd_c = _connections(reader, path, topics.cmd_vel, (TWIST, TWIST_STAMPED), True, "--cmd-vel-topic")
        if topics.depth:
            sensor_c = _connections(reader, path, topics.depth, (IMAGE,), True, "--depth-topic")
        else:
            sensor_c = _connections(reader, path, topics.scan, (LASER_SCAN,), True, "--scan-topic (or --depth-topic)")
        tf_c = _connections(reader, path, topics.tf, (TF_MESSAGE,), False, "") + _connections(
            reader, path, topics.tf_static, (TF_MESSAGE,), False, ""
        )
        goal_c = [c for g in topics.goals for c in _connections(reader, path, g, (POSE_STAMPED,), False, "")]
        wanted = {c.id: c for c in (*odom_c, *cmd_c, *sensor_c, *tf_c, *goal_c)}
        odom_t, odom, sensor_t, sensor, cmd_t, cmd, tf_t, tf, goal_t, goals, goal_frames = ([] for _ in range(11))
        odom_frames: set[str] = set()
        odom_ids = {c.id for c in odom_c}
        sensor_ids = {c.id for c in sensor_c}
        cmd_ids = {c.id for c in cmd_c}
        tf_ids = {c.id for c in tf_c}
        # no filter when every connection is wanted: rosbags then skips a per-message membership test
        selected = [] if len(wanted) == len(reader.connections) else list(wanted.values())
        scans = []
        for conn, bag_t, raw in reader.messages(connections=selected):
            msg = reader.deserialize(raw, conn.msgtype)
            cid = conn.id
            if cid in odom_ids:
                p, q, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
                odom_t.append(_stamp_ns(msg.header.stamp))
                odom.append((p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w), tw.linear.x, tw.angular.z))
                odom_frames.add(msg.header.frame_id)
            elif cid in sensor_ids:
                sensor_t.append(_stamp_ns(msg.header.stamp))
                if topics.depth:
                    sensor.append(_depth_minimum(msg, path, depth_band, depth_fov, range_max))
                else:
                    scans.append(msg)
            elif cid in cmd_ids:
                if conn.msgtype == TWIST_STAMPED:
                    cmd_t.append(_stamp_ns(msg.header.stamp))
                    msg = msg.twist
                else:
                    cmd_t.append(int(bag_t))
                cmd.append((msg.linear.x, msg.angular.z))
            elif cid in tf_ids:
                for tr in msg.transforms:
                    tr_frame, child = tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/")
                    if tr_frame == "map" and child == "odom":
                        r, q = tr.transform.translation, tr.transform.rotation
                        tf_t.append(_stamp_ns(tr.header.stamp))
                        tf.append((r.x, r.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)))
            else:
                goal_t.append(_stamp_ns(msg.header.stamp))
                goals.append((msg.pose.position.x, msg.pose.position.y))
                goal_frames.append(msg.header.frame_id.lstrip("/"))
    except BagError:
        raise
    except (AnyReaderError, Reader1Error, Reader2Error, OSError, ValueError, KeyError, EOFError, AssertionError) as exc:
        raise BagError(
            f"{path}: reading its messages failed (truncated or corrupt: "
            f"{' '.join(str(exc).split()) or type(exc).__name__})"
        ) from None
    finally:
        reader.close()
    if scans:
        sensor = _scan_minima(scans, sector)
    for topic, t, msgs in (
        (topics.odom, odom_t, odom),
        (topics.depth or topics.scan, sensor_t, sensor),
        (topics.cmd_vel, cmd_t, cmd),
    ):
        if len(msgs) == 0:
            raise BagError(f"{path}: topic {topic!r} has no messages")
    if len(odom_frames) > 1:
        raise BagError(f"{path}: topic {topics.odom!r} mixes frames {sorted(odom_frames)}")
    order = np.argsort(np.asarray(tf_t, dtype=np.int64), kind="stable")
    streams = _Streams(
        odom_t=np.asarray(odom_t, dtype=np.int64),
        odom=np.asarray(odom, dtype=float),
        odom_frame=odom_frames.pop().lstrip("/") or "odom",
        sensor_t=np.asarray(sensor_t, dtype=np.int64),
        sensor=np.asarray(sensor, dtype=float),
        cmd_t=np.asarray(cmd_t, dtype=np.int64),
        cmd=np.asarray(cmd, dtype=float),
        tf_t=np.asarray(tf_t, dtype=np.int64)[order],
        tf=np.asarray(tf, dtype=float).reshape(-1, 3)[order],
        goal_t=np.asarray(goal_t, dtype=np.int64),
        goals=np.asarray(goals, dtype=float).reshape(-1, 2),
        goal_frames=goal_frames,
    )
    for topic, t in (
        (topics.odom, streams.odom_t),
        (topics.depth or topics.scan, streams.sensor_t),
        (topics.cmd_vel, streams.cmd_t),
    ):
        _check_order(path, topic, t)
    return streams


def _compose(tf: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Poses (n, 3) in the odom frame expressed in the map frame through map -> odom transforms (n, 3)."""
    c, s = np.cos(tf[:, 2]), np.sin(tf[:, 2])
    x = tf[:, 0] + c * pose[:, 0] - s * pose[:, 1]
    y = tf[:, 1] + s * pose[:, 0] + c * pose[:, 1]
    return np.column_stack([x, y, wrap_angle(tf[:, 2] + pose[:, 2])])


def _interp_odom(t_ns: np.ndarray, odom_t: np.ndarray, odom: np.ndarray) -> np.ndarray:
    t = (t_ns - odom_t[0]).astype(float)
    ot = (odom_t - odom_t[0]).astype(float)
    cols = [
        np.interp(t, ot, odom[:, 0]),
        np.interp(t, ot, odom[:, 1]),
        wrap_angle(np.interp(t, ot, np.unwrap(odom[:, 2]))),
        np.interp(t, ot, odom[:, 3]),
        np.interp(t, ot, odom[:, 4]),
    ]
    return np.column_stack(cols)


def _segments(streams: _Streams, split: str, idle_split: float, idle_speed: float, idle_omega: float):
    """[start, stop) time windows [ns] of the demonstrations in one bag."""
    end = int(max(streams.sensor_t[-1], streams.odom_t[-1], streams.cmd_t[-1])) + 1
    if split == "goal" and len(streams.goal_t) > 0:
        starts = np.sort(streams.goal_t)
        return [(int(a), int(b)) for a, b in zip(starts, [*starts[1:], end])]
    start = int(min(streams.sensor_t[0], streams.odom_t[0]))
    if split in ("none", "goal"):
        return [(start, end)]
    # idle: cut at the middle of every idle run longer than idle_split; drop windows that never move
    t = streams.odom_t
    idle = (np.abs(streams.odom[:, 3]) < idle_speed) & (np.abs(streams.odom[:, 4]) < idle_omega)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], idle.astype(int), [0]])))
    cuts = []
    for a, b in zip(edges[::2], edges[1::2]):
        if a > 0 and b < len(t) and (t[b - 1] - t[a]) / _NS >= idle_split:
            cuts.append(int((t[a] + t[b - 1]) // 2))
    bounds = [start, *cuts, end]
    windows = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        inside = (t >= a) & (t < b)
        if np.any(inside & ~idle):
            windows.append((a, b))
    return windows


def _map_to_odom(streams: _Streams, t_ns: np.ndarray) -> np.ndarray | None:
    if len(streams.tf_t) == 0:
        return None
    i = np.clip(np.searchsorted(streams.tf_t, t_ns, side="right") - 1, 0, len(streams.tf_t) - 1)
    return streams.tf[i]


def _demo(
    path: Path,
    streams: _Streams,
    window,
    index: int,
    *,
    goal,
    max_gap: float,
    topics: Topics,
    map_name: str,
    shift: np.ndarray,
) -> Demonstration:
    a, b = window
    in_s = (streams.sensor_t >= a) & (streams.sensor_t < b)
    sensor_t = streams.sensor_t[in_s]
    sensor_topic = topics.depth or topics.scan
    # samples need odometry on both sides
    keep = (sensor_t >= streams.odom_t[0]) & (sensor_t <= streams.odom_t[-1])
    sensor_t, sensor = sensor_t[keep], streams.sensor[in_s][keep]
    label = f"{path}: demo {index}"
    if len(sensor_t) < 2:
        raise BagError(f"{label}: fewer than 2 {sensor_topic!r} messages with odometry around them")
    in_o = (streams.odom_t >= sensor_t[0]) & (streams.odom_t <= sensor_t[-1])
    for topic, t in ((sensor_topic, sensor_t), (topics.odom, streams.odom_t[in_o])):
        if len(t) > 1:
            gaps = np.diff(t) / _NS
            if gaps.max() > max_gap:
                i = int(np.argmax(gaps))
                raise BagError(
                    f"{label}: topic {topic!r} has a gap of {gaps[i]:.3f} s after "
                    f"{(t[i] - sensor_t[0]) / _NS:.3f} s, longer than max_gap={max_gap} s"
                )
    odom = _interp_odom(sensor_t, streams.odom_t, streams.odom)
    tf = _map_to_odom(streams, sensor_t)
    frame = streams.odom_frame
    if tf is not None:
        odom[:, :3] = _compose(tf, odom[:, :3])
        frame = "map"
    goal_xy = goal
    if goal_xy is None:
        before = np.flatnonzero(streams.goal_t <= b - 1)
        if len(before) == 0:
            raise BagError(
                f"{label}: no goal: no message on {' or '.join(topics.goals)} before it; pass a map "
                f"(--map) or --goal X Y"
            )
        g = int(before[np.argmax(streams.goal_t[before])])
        goal_xy = streams.goals[g]
        if streams.goal_frames[g] == streams.odom_frame and tf is not None:
            goal_xy = _compose(_map_to_odom(streams, streams.goal_t[g : g + 1]), np.array([[*goal_xy, 0.0]]))[0, :2]
        goal_xy = np.asarray(goal_xy, dtype=float) + shift
    goal_xy = np.asarray(goal_xy, dtype=float)
    odom[:, :2] += shift
    t0 = int(sensor_t[0])
    values = np.column_stack([odom, sensor, goal_xy[0] - odom[:, 0], goal_xy[1] - odom[:, 1]])
    in_c = (streams.cmd_t >= a) & (streams.cmd_t < b)
    if not in_c.any():
        raise BagError(f"{label}: no {topics.cmd_vel!r} messages in it")
    commands = Channels(
        (streams.cmd_t[in_c] - t0) / _NS, streams.cmd[in_c], TURTLEBOT_COMMANDS.names, TURTLEBOT_COMMANDS.units
    )
    return Demonstration(
        time=(sensor_t - t0) / _NS,
        values=values,
        names=TURTLEBOT.names,
        units=TURTLEBOT.units,
        frame=frame,
        meta={
            "source": "rosbag",
            "file": str(path),
            "t0": t0 / _NS,
            "seed": 0,
            "map_name": map_name,
            "start": [float(v) for v in odom[0, :3]],
            "goal": [float(v) for v in goal_xy],
            "bag_index": index,
        },
        streams={"commands": commands},
    )


def read_bag(path: str | os.PathLike, **kwargs) -> list[Demonstration]:
    """The demonstrations of one bag (see :func:`read_bags` for the arguments)."""
    return list(read_bags([path], **kwargs))


def read_bags(
    paths: Iterable[str | os.PathLike],
    *,
    topics: Topics | None = None,
    goal=None,
    map=None,
    split: str = "goal",
    idle_split: float = 2.0,
    idle_speed: float = 0.01,
    idle_omega: float = 0.05,
    max_gap: float = 0.5,
    sector: tuple[float, float] = (-FRONT_SECTOR, FRONT_SECTOR),
    depth_band: tuple[float, float] = (0.45, 0.55),
    depth_fov: float = math.radians(57.0),
    range_max: float = 4.0,
    shift=(0.0, 0.0),
) -> RawDemos:
    """Import bags as :class:`RawDemos` in the Turtlebot layout (ROS is SI: m, rad, s).

    Parameters
    ----------
    paths : paths
        ROS 1 ``.bag`` files, ROS 2 ``.db3``/``.mcap`` files or ROS 2 bag folders.
    topics : Topics, optional
        Topic names; defaults ``/odom``, ``/cmd_vel``, ``/scan``, ``/tf``, ``/tf_static`` and the two goal topics.
    goal : (2,) array-like, optional
        Goal [m, map frame]; overrides goal messages. ``map`` (an :class:`lfd.world.maps.Map`) gives its goal if
        neither.
    split : {"goal", "idle", "none"}
        How one bag is cut into demonstrations (module docstring).
    idle_split : float
        Shortest idle period [s] ``split="idle"`` cuts at; idle is ``|v| < idle_speed`` [m/s] and
        ``|omega| < idle_omega`` [rad/s].
    max_gap : float
        Longest gap [s] allowed between two odometry or sensor messages inside a demonstration.
    sector : (float, float)
        Bearings [rad, robot frame] of the scan's front sector.
    depth_band, depth_fov, range_max :
        Depth images: rows (fractions of the height, top to bottom) of the band, horizontal field of view [rad],
        and the range [m] reported when nothing valid is seen.
    shift : (2,) array-like
        Added to every map-frame position and goal message [m]: a map_server map's ``-origin``
        (:func:`lfd.data.rosmap.frame_shift`) puts them in the frame of the lfd map made from it.

    Raises
    ------
    BagError
        One line naming the file: unsupported format, empty or truncated bag, a missing topic (with the topics the
        bag has), a wrong message type, stamps going backwards, a gap longer than ``max_gap``, no goal.
    """
    topics = topics or Topics()
    if split not in ("goal", "idle", "none"):
        raise ValueError(f"split must be 'goal', 'idle' or 'none', got {split!r}")
    if not max_gap > 0:
        raise ValueError(f"max_gap must be positive, got {max_gap!r}")
    if goal is None and map is not None:
        goal = np.asarray(map.goal, dtype=float)
    map_name = map.name if map is not None else ""
    demos = []
    paths = [Path(p) for p in paths]
    if not paths:
        raise BagError("no bags given")
    for path in paths:
        streams = _read_streams(
            path, topics, sector=sector, depth_band=depth_band, depth_fov=depth_fov, range_max=range_max
        )
        for i, window in enumerate(_segments(streams, split, idle_split, idle_speed, idle_omega)):
            demos.append(
                _demo(
                    path,
                    streams,
                    window,
                    i,
                    goal=goal,
                    max_gap=max_gap,
                    topics=topics,
                    map_name=map_name,
                    shift=np.asarray(shift, dtype=float),
                )
            )
    if not demos:
        raise BagError(f"{paths[0]}: no demonstration found (split={split!r})")
    return RawDemos(demos, {"source": "rosbag", "files": [str(p) for p in paths], "split": split})


# ------------------------------------------------------------------------------------------------------ export
def raycast(origins: np.ndarray, angles: np.ndarray, boxes, range_max: float) -> np.ndarray:
    """Distance [m] (s, r) from each origin (s, 2) along each world-frame ray angle (s, r) to the first box.

    Slab method against every axis-aligned box (objects with xmin, xmax, ymin, ymax); ``range_max`` where nothing
    is hit within it, 0 for an origin inside a box.
    """
    d = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    d = np.where(np.abs(d) < 1e-12, 1e-12, d)
    best = np.full(angles.shape, float(range_max))
    o = np.asarray(origins, dtype=float)[:, None, :]
    for b in boxes:
        t1 = (np.array([b.xmin, b.ymin]) - o) / d
        t2 = (np.array([b.xmax, b.ymax]) - o) / d
        near = np.minimum(t1, t2).max(axis=-1)
        far = np.maximum(t1, t2).min(axis=-1)
        hit = far >= np.maximum(near, 0.0)
        best = np.where(hit, np.minimum(best, np.maximum(near, 0.0)), best)
    return best


@dataclass(frozen=True)
class _Sensor:
    fov: float = math.radians(57.0)
    n_rays: int = 64
    full_circle: bool = False
    range_min: float = 0.45
    range_max: float = 4.0

    @property
    def angles(self) -> np.ndarray:
        if self.full_circle:
            return -np.pi + 2 * np.pi * np.arange(self.n_rays) / self.n_rays
        return np.linspace(-self.fov / 2, self.fov / 2, self.n_rays)


def _scans(demo: Demonstration, sensor: _Sensor, boxes) -> np.ndarray:
    """Ranges (n, n_rays): the map's ray-cast floored at the recorded shortest range, which its ray reads."""
    angles = sensor.angles
    pose = demo.channels(["x", "y", "theta"])
    dist, bearing = demo["obstacle_distance"], demo["obstacle_bearing"]
    world = pose[:, 2:3] + angles[None, :]
    ranges = raycast(pose[:, :2], world, boxes, sensor.range_max) if boxes else np.full(world.shape, sensor.range_max)
    ranges = np.clip(np.maximum(ranges, dist[:, None]), sensor.range_min, sensor.range_max)
    nearest = np.argmin(np.abs(wrap_angle(angles[None, :] - bearing[:, None])), axis=1)
    seen = dist < sensor.range_max
    ranges[np.flatnonzero(seen), nearest[seen]] = dist[seen]
    return ranges


def _jittered(t: np.ndarray, rng, jitter: float, drop: float) -> tuple[np.ndarray, np.ndarray]:
    """Stamps with uniform jitter and the indices kept after dropping (never the first or last)."""
    stamps = t + (rng.uniform(-jitter, jitter, len(t)) if jitter > 0 else 0.0)
    keep = np.ones(len(t), dtype=bool)
    if drop > 0 and len(t) > 2:
        keep[1:-1] = rng.random(len(t) - 2) >= drop
    return stamps, np.flatnonzero(keep)


def _time(store, t_s: float):
    ns = int(round(t_s * _NS))
    return store.types["builtin_interfaces/msg/Time"](sec=ns // _NS, nanosec=ns % _NS)


def _header(store, ros: int, t_s: float, frame: str, seq: int = 0):
    H = store.types["std_msgs/msg/Header"]
    if ros == 1:
        return H(seq=seq, stamp=_time(store, t_s), frame_id=frame)
    return H(stamp=_time(store, t_s), frame_id=frame)


def _quat(store, yaw: float):
    return store.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _vec(store, x=0.0, y=0.0, z=0.0):
    return store.types["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def _transform(store, ros, t_s, parent, child, x, y, yaw):
    T = store.types
    return T["geometry_msgs/msg/TransformStamped"](
        header=_header(store, ros, t_s, parent),
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](translation=_vec(store, x, y), rotation=_quat(store, yaw)),
    )


def write_bag(
    path: str | os.PathLike,
    demos: Sequence[Demonstration],
    *,
    format: str | None = None,
    map=None,
    odom_rate: float = 30.0,
    jitter: float = 0.0,
    latency: float = 0.0,
    drop: float = 0.0,
    odom_offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
    seed: int = 0,
    start_time: float = 1_700_000_000.0,
    pause: float = 1.0,
    cmd_vel_stamped: bool = False,
    topics: Topics | None = None,
) -> Path:
    """Write demonstrations (Turtlebot channels) as one ROS bag, each demo after the previous one.

    Parameters
    ----------
    path : path
        ``.bag`` for ROS 1; otherwise the folder of a ROS 2 bag (``format`` ``"mcap"``, the default, or ``"db3"``).
    demos : sequence of Demonstration
        With x, y, theta, v, omega, obstacle_distance, obstacle_bearing, goal_dx, goal_dy; the ``commands`` stream
        (v, omega) is cmd_vel if present, else v and omega at the sample times.
    map : lfd.world.maps.Map, optional
        Its sensor's geometry (rays, field of view, ranges) shapes the scans, its boxes and walls are ray-cast.
    odom_rate : float
        Odometry rate [Hz] (the samples interpolated linearly).
    jitter, latency : float
        Uniform stamp jitter (+-jitter [s]) on every stamped message; bag (receive) times add a uniform
        0..latency [s].
    drop : float
        Fraction of odom, scan and cmd_vel messages dropped at random (never a demo's first or last).
    odom_offset : (x, y, yaw)
        The map -> odom transform on /tf_static; odometry is written in the odom frame.
    seed : int
        Seed of the jitter and drops.
    start_time, pause : float
        Stamp [s since the epoch] of the first demo; idle gap [s] between demos.

    Returns
    -------
    Path
        The bag written (atomically: in a temporary name, then renamed).
    """
    Writer1 = require("rosbags.rosbag1").Writer
    _module = require("rosbags.rosbag2")
    StoragePlugin, Writer2 = _module.StoragePlugin, _module.Writer

    path = Path(path)
    fmt = format or ("bag" if path.suffix == ".bag" else "mcap")
    if fmt not in FORMATS:
        raise ValueError(f"export format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if (fmt == "bag") != (path.suffix == ".bag"):
        raise ValueError(
            f"{path}: a ROS 1 bag is a .bag file and a ROS 2 bag ({fmt}) a folder; choose a name "
            f"{'ending in .bag' if fmt == 'bag' else 'without .bag'}"
        )
    if fmt != "bag" and path.exists():
        raise BagError(f"{path}: exists already; remove it or choose another name")
    for name, value in (("odom_rate", odom_rate),):
        if not value > 0:
            raise ValueError(f"{name} must be positive, got {value!r}")
    if not 0 <= drop < 1:
        raise ValueError(f"drop must be a fraction in [0, 1), got {drop!r}")
    for name, value in (("jitter", jitter), ("latency", latency), ("pause", pause)):
        if not value >= 0:
            raise ValueError(f"{name} must not be negative, got {value!r}")
    demos = list(demos)
    if not demos:
        raise ValueError("no demonstrations to export")
    for d in demos:
        for name in TURTLEBOT.names:
            d.index(name)  # KeyError naming the channel
    topics = topics or Topics(goals=("/move_base_simple/goal",) if fmt == "bag" else ("/goal_pose",))
    ros = 1 if fmt == "bag" else 2
    store = typestore(ros)
    sensor = (
        _Sensor()
        if map is None
        else _Sensor(
            map.sensor.fov, map.sensor.n_rays, map.sensor.full_circle, map.sensor.range_min, map.sensor.range_max
        )
    )
    boxes = () if map is None else (*map.boxes, *map.walls)
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    target = tmpdir / path.name
    try:
        if ros == 1:
            writer = Writer1(target)
        else:
            writer = Writer2(
                target, version=9, storage_plugin=StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
            )
        messages = []  # (bag time ns, topic, msgtype, message)
        conns = {}
        with writer:

            def add(topic, msgtype):
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, msgtype, typestore=store)

            add(topics.odom, ODOMETRY)
            add(topics.scan, LASER_SCAN)
            add(topics.cmd_vel, TWIST_STAMPED if cmd_vel_stamped else TWIST)
            add(topics.tf, TF_MESSAGE)
            add(topics.tf_static, TF_MESSAGE)
            add(topics.goals[0], POSE_STAMPED)
            ox, oy, oyaw = (float(v) for v in odom_offset)
            messages.append(
                (
                    start_time - 0.5,
                    topics.tf_static,
                    TF_MESSAGE,
                    store.types[TF_MESSAGE](
                        transforms=[_transform(store, ros, start_time - 0.5, "map", "odom", ox, oy, oyaw)]
                    ),
                )
            )
            t_base = start_time
            for demo in demos:
                messages.extend(
                    _demo_messages(
                        store,
                        ros,
                        demo,
                        t_base,
                        sensor,
                        boxes,
                        rng,
                        topics,
                        odom_rate=odom_rate,
                        jitter=jitter,
                        drop=drop,
                        offset=(ox, oy, oyaw),
                        stamped=cmd_vel_stamped,
                    )
                )
                t_base += demo.duration + pause
            lat = rng.uniform(0.0, latency, len(messages)) if latency > 0 else np.zeros(len(messages))
            bag_t = np.array([m[0] for m in messages]) + lat
            seqs: dict[str, int] = {}
            for i in np.argsort(bag_t, kind="stable"):
                _, topic, msgtype, msg = messages[i]
                if ros == 1 and hasattr(msg, "header"):
                    msg.header.seq = seqs[topic] = seqs.get(topic, -1) + 1
                data = store.serialize_ros1(msg, msgtype) if ros == 1 else store.serialize_cdr(msg, msgtype)
                writer.write(conns[topic], int(round(bag_t[i] * _NS)), data)
        os.replace(target, path) if ros == 1 else os.rename(target, path)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return path


def _demo_messages(
    store, ros, demo, t_base, sensor: _Sensor, boxes, rng, topics: Topics, *, odom_rate, jitter, drop, offset, stamped
):
    T = store.types
    out = []
    t = demo.time - demo.time[0]
    pose = demo.channels(["x", "y", "theta"])
    twist = demo.channels(["v", "omega"])
    goal = np.array([demo["goal_dx"][0] + pose[0, 0], demo["goal_dy"][0] + pose[0, 1]])
    # the goal arrives just before the first (jittered) sample, so a goal split starts the demo there
    t_goal = t_base - jitter - 1e-3
    out.append(
        (
            t_goal,
            topics.goals[0],
            POSE_STAMPED,
            T[POSE_STAMPED](
                header=_header(store, ros, t_goal, "map"),
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=goal[0], y=goal[1], z=0.0), orientation=_quat(store, 0.0)
                ),
            ),
        )
    )
    # odometry in the odom frame: inverse of map -> odom applied to the map-frame pose
    ox, oy, oyaw = offset
    c, s = math.cos(oyaw), math.sin(oyaw)
    # one message beyond each end, as a robot's odometry runs on, so every (jittered) sample has odometry around it
    to = np.arange(-1, int(math.floor(t[-1] * odom_rate + 1e-9)) + 2) / odom_rate
    px, py = np.interp(to, t, pose[:, 0]), np.interp(to, t, pose[:, 1])
    yaw = np.interp(to, t, np.unwrap(pose[:, 2]))
    v, w = np.interp(to, t, twist[:, 0]), np.interp(to, t, twist[:, 1])
    dx, dy = px - ox, py - oy
    qx, qy, qyaw = c * dx + s * dy, -s * dx + c * dy, wrap_angle(yaw - oyaw)
    cov = np.zeros(36)
    stamps, keep = _jittered(t_base + to, rng, jitter, drop)
    for i in keep:
        ts = float(stamps[i])
        out.append(
            (
                ts,
                topics.odom,
                ODOMETRY,
                T[ODOMETRY](
                    header=_header(store, ros, ts, "odom"),
                    child_frame_id="base_link",
                    pose=T["geometry_msgs/msg/PoseWithCovariance"](
                        pose=T["geometry_msgs/msg/Pose"](
                            position=T["geometry_msgs/msg/Point"](x=float(qx[i]), y=float(qy[i]), z=0.0),
                            orientation=_quat(store, float(qyaw[i])),
                        ),
                        covariance=cov,
                    ),
                    twist=T["geometry_msgs/msg/TwistWithCovariance"](
                        twist=T[TWIST](linear=_vec(store, v[i]), angular=_vec(store, 0.0, 0.0, w[i])), covariance=cov
                    ),
                ),
            )
        )
        out.append(
            (
                ts,
                topics.tf,
                TF_MESSAGE,
                T[TF_MESSAGE](transforms=[_transform(store, ros, ts, "odom", "base_link", qx[i], qy[i], qyaw[i])]),
            )
        )
    ranges = _scans(demo, sensor, boxes).astype(np.float32)
    angles = sensor.angles
    stamps, keep = _jittered(t_base + t, rng, jitter, drop)
    increment = float(angles[1] - angles[0]) if len(angles) > 1 else 0.0
    for i in keep:
        ts = float(stamps[i])
        out.append(
            (
                ts,
                topics.scan,
                LASER_SCAN,
                T[LASER_SCAN](
                    header=_header(store, ros, ts, "base_link"),
                    angle_min=float(angles[0]),
                    angle_max=float(angles[-1]),
                    angle_increment=increment,
                    time_increment=0.0,
                    scan_time=0.0,
                    range_min=float(sensor.range_min),
                    range_max=float(sensor.range_max),
                    ranges=ranges[i],
                    intensities=np.zeros(0, dtype=np.float32),
                ),
            )
        )
    if "commands" in demo.streams:
        cs = demo.streams["commands"]
        tc, vc = cs.time - demo.time[0], cs.channels(["v", "omega"])
    else:
        tc, vc = t, twist
    stamps, keep = _jittered(t_base + tc, rng, jitter, drop)
    for i in keep:
        ts = float(stamps[i])
        msg = T[TWIST](linear=_vec(store, vc[i, 0]), angular=_vec(store, 0.0, 0.0, vc[i, 1]))
        if stamped:
            msg = T[TWIST_STAMPED](header=_header(store, ros, ts, "base_link"), twist=msg)
        out.append((ts, topics.cmd_vel, TWIST_STAMPED if stamped else TWIST, msg))
    return out
