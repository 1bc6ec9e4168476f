"""A ROS map_server map (YAML + PGM occupancy grid) as an lfd map file.

map_server's YAML gives ``image`` (a PGM beside it), ``resolution`` [m/cell], ``origin`` [x, y, yaw] (the pose of
the lower-left pixel in the ROS map frame), ``negate``, ``occupied_thresh`` and ``free_thresh``. A pixel's
occupancy is ``(255 - value) / 255`` (``value / 255`` with ``negate: 1``); above ``occupied_thresh`` it is
occupied, below ``free_thresh`` free, and in between unknown, which counts as occupied unless
``unknown="free"`` (a robot should not plan through what it has not seen). Occupied cells are merged into
axis-aligned boxes (runs along each row, stacked while rows repeat them) for pybullet.

lfd maps put the arena's lower-left corner at (0, 0): the lfd frame is the ROS map frame shifted by ``-origin``
(:func:`frame_shift`); goal and start region are given in the ROS map frame, as read in rviz, and shifted here.
The lfd map (arena, boxes, goal, start region, and optional robot/sensor/simulation/demonstration sections from
a side file) is written as YAML and validated by :func:`lfd.world.maps.load_map` before it is renamed into place.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np
import yaml

from lfd.io import atomic_write_text
from lfd.world.maps import Map, MapError, load_map, map_from_dict

__all__ = ["read_pgm", "read_ros_map", "occupied_boxes", "frame_shift", "lfd_map_fields", "convert_ros_map"]

_SIDE_KEYS = {"name", "goal", "start_region", "robot", "sensor", "simulation", "demonstration", "moving_obstacle"}
_YAML_KEYS = {"image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode"}


def read_pgm(path: str | os.PathLike) -> np.ndarray:
    """A binary (P5) or ASCII (P2) PGM image as an array (rows top to bottom), uint8 or uint16."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise MapError(f"{path}: no such image file") from None
    if data[:2] not in (b"P5", b"P2"):
        raise MapError(f"{path}: not a PGM image (magic {data[:2]!r}); map_server maps here must be PGM (P5 or P2)")
    tokens, pos = [], 0
    while len(tokens) < 4:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            pos = data.find(b"\n", pos) + 1 or len(data)
            continue
        start = pos
        while pos < len(data) and not data[pos : pos + 1].isspace():
            pos += 1
        if start == pos:
            raise MapError(f"{path}: truncated PGM header")
        tokens.append(data[start:pos])
    magic = tokens[0]
    try:
        width, height, maxval = (int(t) for t in tokens[1:])
    except ValueError:
        raise MapError(f"{path}: PGM header {b' '.join(tokens).decode(errors='replace')!r} is malformed") from None
    if width < 1 or height < 1 or not 0 < maxval < 65536:
        raise MapError(f"{path}: PGM size {width} x {height} with maxval {maxval} is invalid")
    dtype = np.dtype(np.uint8 if maxval < 256 else ">u2")
    if magic == b"P5":
        body = data[pos + 1 :]
        need = width * height * dtype.itemsize
        if len(body) < need:
            raise MapError(f"{path}: PGM holds {len(body)} bytes of pixels, {width} x {height} needs {need}")
        img = np.frombuffer(body[:need], dtype=dtype).reshape(height, width)
    else:
        values = data[pos:].split()
        if len(values) < width * height:
            raise MapError(f"{path}: PGM holds {len(values)} pixels, {width} x {height} needs {width * height}")
        img = np.array(values[: width * height], dtype=np.int64).reshape(height, width)
    return (img.astype(np.float64) * (255.0 / maxval)).round().astype(np.uint8)


def _number(data: dict, key: str, source: str, default=None) -> float:
    if key not in data:
        if default is None:
            raise MapError(f"{source}: field {key!r}: missing")
        return default
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MapError(f"{source}: field {key!r}: must be a finite number, got {value!r}")
    return float(value)


def read_ros_map(yaml_path: str | os.PathLike, *, unknown: str = "occupied") -> tuple[np.ndarray, float, np.ndarray]:
    """Read a map_server map.

    Returns
    -------
    occupied : ndarray of bool, shape (ny, nx)
        Row 0 is the bottom row (y = origin y), column 0 the left one.
    resolution : float
        Cell size [m].
    origin : ndarray, shape (2,)
        ROS map-frame position [m] of the lower-left corner of cell (0, 0).

    Raises
    ------
    MapError
        One line naming the file and field: unreadable YAML, missing or bad fields, a rotated origin, thresholds
        out of order, a missing or malformed image.
    """
    path = Path(yaml_path)
    source = str(path)
    if unknown not in ("occupied", "free"):
        raise ValueError(f"unknown must be 'occupied' or 'free', got {unknown!r}")
    try:
        with open(path) as fh:
            data = yaml.safe_load(fh)
    except FileNotFoundError:
        raise MapError(f"{source}: no such map_server YAML file") from None
    except yaml.YAMLError as exc:
        raise MapError(f"{source}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise MapError(f"{source}: must hold map_server's fields (image, resolution, origin, ...)")
    unknown_keys = sorted(set(map(str, data)) - _YAML_KEYS)
    if unknown_keys:
        raise MapError(f"{source}: field {unknown_keys[0]!r}: unknown key (known: {', '.join(sorted(_YAML_KEYS))})")
    if not isinstance(data.get("image"), str) or not data["image"]:
        raise MapError(f"{source}: field 'image': missing or not a file name")
    resolution = _number(data, "resolution", source)
    if resolution <= 0:
        raise MapError(f"{source}: field 'resolution': must be positive, got {resolution}")
    origin = data.get("origin")
    if not isinstance(origin, list) or len(origin) != 3:
        raise MapError(f"{source}: field 'origin': must be [x, y, yaw], got {origin!r}")
    ox, oy, oyaw = (_number({"v": v}, "v", f"{source}: origin[{i}]") for i, v in enumerate(origin))
    if abs(oyaw) > 1e-9:
        raise MapError(f"{source}: field 'origin': yaw {oyaw} is not supported (lfd maps are axis-aligned)")
    negate = data.get("negate", 0)
    if negate not in (0, 1) or isinstance(negate, bool):
        raise MapError(f"{source}: field 'negate': must be 0 or 1, got {negate!r}")
    occupied_thresh = _number(data, "occupied_thresh", source, 0.65)
    free_thresh = _number(data, "free_thresh", source, 0.196)
    if not 0 <= free_thresh <= occupied_thresh <= 1:
        raise MapError(
            f"{source}: fields 'free_thresh' {free_thresh} and 'occupied_thresh' {occupied_thresh} "
            f"must satisfy 0 <= free_thresh <= occupied_thresh <= 1"
        )
    if data.get("mode", "trinary") not in ("trinary", "scale"):
        raise MapError(f"{source}: field 'mode': {data['mode']!r} is not supported (trinary or scale)")
    image = Path(data["image"])
    image = image if image.is_absolute() else path.parent / image
    pixels = read_pgm(image).astype(float) / 255.0
    p = pixels if negate else 1.0 - pixels
    occupied = p > occupied_thresh
    if unknown == "occupied":
        occupied |= p >= free_thresh
    return occupied[::-1].copy(), resolution, np.array([ox, oy])


def occupied_boxes(occupied: np.ndarray, resolution: float) -> list[tuple[float, float, float, float]]:
    """Occupied cells (ny, nx; row 0 at the bottom) merged into boxes (xmin, xmax, ymin, ymax) [m] from the grid's
    lower-left corner: runs of cells along each row, a run extended upward while the next row has the same run."""
    occ = np.asarray(occupied, dtype=bool)
    open_runs: dict[tuple[int, int], int] = {}  # (j0, j1) -> first row
    boxes = []
    for i in range(occ.shape[0] + 1):
        row = occ[i] if i < occ.shape[0] else np.zeros(occ.shape[1], dtype=bool)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], row.astype(np.int8), [0]])))
        runs = set(zip(edges[::2].tolist(), edges[1::2].tolist()))
        for run in [r for r in open_runs if r not in runs]:
            i0 = open_runs.pop(run)
            boxes.append(tuple(round(v * resolution, 9) for v in (run[0], run[1], i0, i)))
        for run in runs:
            open_runs.setdefault(run, i)
    return sorted(boxes, key=lambda b: (b[2], b[0]))


def frame_shift(yaml_path: str | os.PathLike) -> np.ndarray:
    """What to add to a ROS map-frame position [m] to get the lfd map's: ``-origin``."""
    return -read_ros_map(yaml_path)[2]


def _region(value, source: str) -> dict:
    if isinstance(value, dict):
        return value
    if isinstance(value, (list, tuple)) and len(value) == 4:
        return dict(zip(("xmin", "xmax", "ymin", "ymax"), value))
    raise MapError(f"{source}: field 'start_region': must be xmin, xmax, ymin, ymax, got {value!r}")


def lfd_map_fields(
    yaml_path: str | os.PathLike,
    *,
    goal=None,
    start_region=None,
    side_file=None,
    name=None,
    unknown: str = "occupied",
    box_height: float = 0.5,
) -> dict:
    """The fields of an lfd map file (``params/<name>.yaml``) for a map_server map.

    ``goal`` (x, y) and ``start_region`` (xmin, xmax, ymin, ymax) are in the ROS map frame [m]; given here they
    override the side file's (a YAML with ``goal``, ``start_region`` and optionally ``name``, ``robot``,
    ``sensor``, ``simulation``, ``demonstration``, ``moving_obstacle`` sections as in lfd map files; positions in
    the ROS map frame too).
    """
    occupied, resolution, origin = read_ros_map(yaml_path, unknown=unknown)
    side: dict = {}
    if side_file is not None:
        try:
            with open(side_file) as fh:
                side = yaml.safe_load(fh) or {}
        except FileNotFoundError:
            raise MapError(f"{side_file}: no such side file") from None
        except yaml.YAMLError as exc:
            raise MapError(f"{side_file}: not valid YAML ({str(exc).splitlines()[0]})") from None
        if not isinstance(side, dict):
            raise MapError(f"{side_file}: must be a mapping with goal and start_region")
        bad = sorted(set(map(str, side)) - _SIDE_KEYS)
        if bad:
            raise MapError(f"{side_file}: field {bad[0]!r}: unknown key (known: {', '.join(sorted(_SIDE_KEYS))})")
    source = str(side_file or "command line")
    goal = side.get("goal") if goal is None else list(goal)
    region = side.get("start_region") if start_region is None else list(start_region)
    if goal is None:
        raise MapError(f"{yaml_path}: no goal: pass --goal X Y or a side file with 'goal'")
    if region is None:
        raise MapError(
            f"{yaml_path}: no start region: pass --start-region XMIN XMAX YMIN YMAX or a side file with 'start_region'"
        )
    if not isinstance(goal, (list, tuple)) or len(goal) != 2:
        raise MapError(f"{source}: field 'goal': must be [x, y], got {goal!r}")
    region = _region(region, source)
    shift = [float(-origin[0]), float(-origin[1])]
    fields: dict = {
        "name": name or side.get("name") or Path(yaml_path).stem,
        "arena": {
            "width": round(occupied.shape[1] * resolution, 9),
            "height": round(occupied.shape[0] * resolution, 9),
        },
        "obstacles": [
            {"xmin": b[0], "xmax": b[1], "ymin": b[2], "ymax": b[3], "height": box_height}
            for b in occupied_boxes(occupied, resolution)
        ],
    }
    try:
        fields["goal"] = [round(float(goal[0]) + shift[0], 9), round(float(goal[1]) + shift[1], 9)]
        fields["start_region"] = {
            k: round(float(region[k]) + shift[0 if k[0] == "x" else 1], 9) for k in ("xmin", "xmax", "ymin", "ymax")
        }
    except (KeyError, TypeError, ValueError):
        raise MapError(f"{source}: goal {goal!r} or start_region {region!r} is not numbers") from None
    for key in ("robot", "sensor", "simulation", "demonstration"):
        if key in side:
            fields[key] = side[key]
    if side.get("moving_obstacle") is not None:
        mov = dict(side["moving_obstacle"])
        if isinstance(mov.get("start"), list) and len(mov["start"]) == 2:
            mov["start"] = [round(float(mov["start"][0]) + shift[0], 9), round(float(mov["start"][1]) + shift[1], 9)]
        fields["moving_obstacle"] = mov
    return fields


def convert_ros_map(yaml_path: str | os.PathLike, out: str | os.PathLike, **kwargs) -> Map:
    """Write the lfd map of a map_server map to ``out`` (validated by :func:`lfd.world.maps.load_map` first, then
    renamed into place) and return it. Arguments as :func:`lfd_map_fields`."""
    out = Path(out)
    if out.suffix not in (".yaml", ".yml"):
        raise MapError(f"{out}: an lfd map file must end in .yaml")
    fields = lfd_map_fields(yaml_path, **kwargs)
    origin = read_ros_map(yaml_path)[2]
    text = (
        f"# lfd map from the map_server map {yaml_path}: the ROS map frame shifted by {(-origin).tolist()} m\n"
        + yaml.safe_dump(fields, sort_keys=False)
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    # validated through the lfd loader before anything is in place, errors naming the map_server file
    fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=".yaml", dir=out.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        load_map(tmp)
    except MapError as exc:
        raise MapError(str(exc).replace(tmp, f"{out} (from {yaml_path})")) from None
    finally:
        os.unlink(tmp)
    atomic_write_text(out, text)
    # From the text, not the file: inside lfd.io.all_or_nothing the file is in place only when the command ends.
    return map_from_dict(yaml.safe_load(text), str(out), default_name=out.stem)
