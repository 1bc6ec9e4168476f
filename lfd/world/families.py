"""Map families: a map file that gives ranges instead of values, and the concrete layouts a seed draws from it.

A family file is a map file (:mod:`lfd.world.maps`) with a ``family`` section, in which

- ``goal`` is ``[x, y]`` where either coordinate may be a ``[min, max]`` range;
- an obstacle is either a fixed map box (``{xmin, xmax, ymin, ymax, height, yaw}``) or
  ``{center: [x, y], size: [sx, sy], yaw: a, height: h}`` where any of x, y, sx, sy, a may be a range
  (``size`` along the box's own axes before the turn by ``yaw`` [rad]);
- ``start_region`` is a fixed map box or ``{center: [x, y], size: [sx, sy]}`` with ranges;
- everything else (arena, robot, sensor, simulation, demonstration, moving obstacle) is as in a map file.

``family`` holds ``seed`` (default seed of the draws), ``max_draws`` (attempts allowed per layout),
``min_passage`` [m] (the narrowest gap the route may take: a layout whose start region reaches the goal only
through a narrower one is redrawn) and ``same_route`` (a layout must be passed on the same side of every box as
the nominal layout, every range at its middle: a family is one skill, not several).

Every draw is validated like a map file (:func:`lfd.world.maps.map_from_dict`: goal and start region free of the
obstacles, inside the arena, ...), then its start region must reach the goal on the demonstrator's costmap
inflated to ``min_passage / 2``, then the route must match; a failed draw is redrawn and counted by reason.

Frames (:func:`layout_frames`): ``world`` (the arena and its walls, which do not move), ``start`` (the demo's
start position), ``goal``, per box ``box{i}`` (its centre and turn) with ``box{i}_lo`` / ``box{i}_hi`` at the
two ends of its longer axis, turned with it (the end a route goes around moves with the box's length, its centre
only half as much), and ``goal_box{i}``, the goal turned to face away from the end of box i the route goes
around (the direction the robot arrives from).
"""

from __future__ import annotations

import copy
import math
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lfd.io import LfdFileError, load_yaml
from lfd.world.demonstrator import Costmap, DemonstrationError, plan_path, record_demonstrations
from lfd.world.maps import Map, MapError, map_from_dict, resolve_map

FAMILY_KEYS = {"seed", "max_draws", "min_passage", "same_route"}


class FamilyError(MapError):
    """A family file that is malformed, or from which no valid layout can be drawn."""


@dataclass(frozen=True)
class Range:
    """A closed interval [lo, hi]; lo == hi is a fixed value."""

    lo: float
    hi: float

    @property
    def mid(self) -> float:
        return 0.5 * (self.lo + self.hi)

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.lo, self.hi)) if self.hi > self.lo else self.lo


def _fail(source: str, field: str, message: str) -> FamilyError:
    return FamilyError(f"{source}: field {field!r}: {message}")


def _range(value, source: str, field: str, *, positive: bool = False) -> Range:
    """A number (fixed) or a [min, max] list as a :class:`Range`."""
    if isinstance(value, (list, tuple)):
        if len(value) == 0:
            raise _fail(source, field, "empty range []")
        if len(value) != 2:
            raise _fail(source, field, f"a range is [min, max], got {list(value)!r}")
        lo, hi = (_number(v, source, f"{field}[{i}]") for i, v in enumerate(value))
        if lo > hi:
            raise _fail(source, field, f"empty range [{lo}, {hi}] (min above max)")
    else:
        lo = hi = _number(value, source, field)
    if positive and lo <= 0:
        raise _fail(
            source,
            field,
            f"must be positive, got {lo}" if lo == hi else f"must be positive, the range [{lo}, {hi}] reaches {lo}",
        )
    return Range(lo, hi)


def _number(value, source: str, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(source, field, f"must be a finite number or a [min, max] range, got {value!r}")
    return float(value)


def _pair(value, source: str, field: str, **kw) -> tuple[Range, Range]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise _fail(source, field, f"must be [x, y] (each a number or a [min, max] range), got {value!r}")
    return tuple(_range(v, source, f"{field}[{i}]", **kw) for i, v in enumerate(value))


@dataclass(frozen=True)
class _BoxSpec:
    """A box with ranges: centre, size (own axes), yaw, height."""

    center: tuple[Range, Range]
    size: tuple[Range, Range]
    yaw: Range
    height: float | None

    def draw(self, rng, mid: bool) -> dict:
        pick = (lambda r: r.mid) if mid else (lambda r: r.draw(rng))
        (cx, cy), (sx, sy), yaw = (pick(r) for r in self.center), (pick(r) for r in self.size), pick(self.yaw)
        out = {"xmin": cx - sx / 2, "xmax": cx + sx / 2, "ymin": cy - sy / 2, "ymax": cy + sy / 2}
        if self.height is not None:
            out["height"] = self.height
        if yaw != 0.0:
            out["yaw"] = yaw
        return out


def _box_spec(value, source: str, field: str, *, obstacle: bool) -> _BoxSpec | dict:
    """A ranged box, or the fixed map box as given (validated later with the map)."""
    if not isinstance(value, dict):
        raise _fail(source, field, f"must be a mapping, got {value!r}")
    if "center" not in value and "size" not in value:
        return value
    allowed = {"center", "size"} | ({"yaw", "height"} if obstacle else set())
    unknown = sorted(set(map(str, value)) - allowed)
    if unknown:
        raise _fail(source, f"{field}.{unknown[0]}", f"unknown key (known: {', '.join(sorted(allowed))})")
    for key in ("center", "size"):
        if key not in value:
            raise _fail(source, f"{field}.{key}", "missing")
    height = value.get("height")
    if height is not None:
        height = _number(height, source, f"{field}.height")
    return _BoxSpec(
        _pair(value["center"], source, f"{field}.center"),
        _pair(value["size"], source, f"{field}.size", positive=True),
        _range(value.get("yaw", 0.0), source, f"{field}.yaw"),
        height,
    )


@dataclass
class Layout:
    """One concrete layout drawn from a family.

    Attributes
    ----------
    index : int
        Position in the draw.
    map : Map
        The validated map.
    data : dict
        The map-file fields it was built from (JSON/YAML-ready).
    attempts : int
        Draws it took (1 when the first was valid).
    """

    index: int
    map: Map
    data: dict
    attempts: int = 1


@dataclass
class Family:
    """A map family: the template of a map file with ranges, and how layouts are drawn and checked.

    Use :func:`load_family` to read one; :meth:`draw` to get layouts.
    """

    name: str
    source: str
    template: dict
    goal: tuple[Range, Range]
    obstacles: list
    start_region: object
    seed: int = 0
    max_draws: int = 500
    min_passage: float = 0.0
    same_route: bool = True
    _nominal: tuple | None = field(default=None, repr=False)

    def _concrete(self, rng, mid: bool = False) -> dict:
        pick = (lambda r: r.mid) if mid else (lambda r: r.draw(rng))
        data = copy.deepcopy(self.template)
        data["goal"] = [pick(r) for r in self.goal]
        data["obstacles"] = [o.draw(rng, mid) if isinstance(o, _BoxSpec) else dict(o) for o in self.obstacles]
        sr = self.start_region
        if isinstance(sr, _BoxSpec):
            box = sr.draw(rng, mid)
            data["start_region"] = {k: box[k] for k in ("xmin", "xmax", "ymin", "ymax")}
        return data

    def nominal(self) -> tuple[Map, tuple]:
        """The layout with every range at its middle, and its route signature (the reference of same_route).

        Raises
        ------
        FamilyError
            If that layout is not valid itself (same_route then has no reference).
        """
        if self._nominal is None:
            data = self._concrete(None, mid=True)
            data["name"] = f"{self.name}-nominal"
            try:
                m = map_from_dict(data, f"{self.source}, nominal layout")
            except MapError as exc:
                raise FamilyError(
                    f"{exc} (the nominal layout, every range at its middle, must be a valid map "
                    f"for same_route; set family.same_route: false otherwise)"
                ) from None
            reason, signature = check_layout(m, min_passage=self.min_passage)
            if reason:
                raise FamilyError(
                    f"{self.source}: the nominal layout (every range at its middle) is not valid: "
                    f"{reason} (same_route needs it; set family.same_route: false otherwise)"
                )
            self._nominal = (m, signature)
        return self._nominal

    def draw(self, n: int, seed: int | None = None) -> tuple[list[Layout], dict]:
        """``n`` valid layouts from ``np.random.default_rng(seed)`` (default the family's seed).

        Layout i is the same whatever ``n``. Returns the layouts and a report: ``draws`` (total attempts),
        ``redraws`` (invalid ones) and ``reasons`` (count per kind of failure).

        Raises
        ------
        FamilyError
            When a layout takes more than ``max_draws`` attempts (no valid layout can be drawn, it seems).
        """
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise ValueError(f"number of layouts must be a positive whole number, got {n!r}")
        seed = self.seed if seed is None else int(seed)
        rng = np.random.default_rng(seed)
        reference = self.nominal()[1] if self.same_route else None
        layouts, reasons, last = [], Counter(), {}
        for i in range(int(n)):
            for attempt in range(1, self.max_draws + 1):
                data = self._concrete(rng)
                data["name"] = f"{self.name}-s{seed}-{i}"
                try:
                    m = map_from_dict(data, f"{self.source}, layout {i}")
                except MapError as exc:
                    kind, message = "map", str(exc).split(": ", 1)[-1]
                else:
                    message, signature = check_layout(m, min_passage=self.min_passage)
                    kind = "passage" if message else None
                    if kind is None and reference is not None and signature != reference:
                        kind, message = "route", f"route {signature} differs from the nominal {reference}"
                if kind is None:
                    layouts.append(Layout(i, m, data, attempt))
                    break
                reasons[kind] += 1
                last[kind] = message
            else:
                detail = "; ".join(f"{k}: {c} (last: {last[k]})" for k, c in reasons.most_common())
                raise FamilyError(
                    f"{self.source}: no valid layout in {self.max_draws} draws (layout {i}, "
                    f"seed {seed}); failures {detail}"
                )
        report = {
            "family": self.name,
            "seed": seed,
            "n_layouts": len(layouts),
            "draws": int(sum(l.attempts for l in layouts)),
            "redraws": int(sum(l.attempts - 1 for l in layouts)),
            "reasons": dict(reasons),
        }
        return layouts, report


def _read_yaml(path: Path) -> dict:
    try:
        data = load_yaml(path)
    except LfdFileError as exc:
        raise FamilyError(str(exc)) from None
    if not isinstance(data, dict):
        raise FamilyError(f"{path}: must hold a mapping of fields, got {type(data).__name__}")
    return data


def is_family(name_or_path: str | os.PathLike, params_dir: str | os.PathLike | None = None) -> bool:
    """Whether a map name or file is a family (has a ``family`` section)."""
    try:
        path = resolve_map(name_or_path, params_dir)
        return path.is_file() and "family" in _read_yaml(path)
    except (MapError, OSError):
        return False


def load_family(name_or_path: str | os.PathLike, params_dir: str | os.PathLike | None = None) -> Family:
    """Read and validate a family file (by name in ``params/`` or path).

    Everything a single draw cannot get wrong is checked here, with one-line errors naming the file and field:
    the family section, ranges that are empty (min above max) or not numbers, sizes that can reach zero. The
    nominal layout is built too when ``same_route`` is on, so a family whose middle is impossible fails now.
    """
    path = resolve_map(name_or_path, params_dir)
    source = str(path)
    if not path.is_file():
        raise FamilyError(f"{source}: no such family file")
    data = _read_yaml(path)
    fam = data.get("family")
    if not isinstance(fam, dict):
        raise FamilyError(
            f"{source}: field 'family': must be a mapping ({', '.join(sorted(FAMILY_KEYS))}); "
            f"without it the file is a plain map"
        )
    unknown = sorted(set(map(str, fam)) - FAMILY_KEYS)
    if unknown:
        raise _fail(source, f"family.{unknown[0]}", f"unknown key (known: {', '.join(sorted(FAMILY_KEYS))})")
    seed = fam.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _fail(source, "family.seed", f"must be a whole number >= 0, got {seed!r}")
    max_draws = fam.get("max_draws", 500)
    if isinstance(max_draws, bool) or not isinstance(max_draws, int) or max_draws < 1:
        raise _fail(source, "family.max_draws", f"must be a whole number >= 1, got {max_draws!r}")
    min_passage = _number(fam.get("min_passage", 0.0), source, "family.min_passage")
    if min_passage < 0:
        raise _fail(source, "family.min_passage", f"must not be negative, got {min_passage}")
    same_route = fam.get("same_route", True)
    if not isinstance(same_route, bool):
        raise _fail(source, "family.same_route", f"must be true or false, got {same_route!r}")
    for key in ("goal", "obstacles", "start_region"):
        if key not in data:
            raise _fail(source, key, "missing")
    obstacles = data["obstacles"] or []
    if not isinstance(obstacles, list):
        raise _fail(source, "obstacles", f"must be a list of boxes, got {type(obstacles).__name__}")
    template = {k: v for k, v in data.items() if k not in ("family", "goal", "obstacles", "start_region")}
    family = Family(
        name=str(data.get("name", path.stem)),
        source=source,
        template=template,
        goal=_pair(data["goal"], source, "goal"),
        obstacles=[_box_spec(o, source, f"obstacles[{i}]", obstacle=True) for i, o in enumerate(obstacles)],
        start_region=_box_spec(data["start_region"], source, "start_region", obstacle=False),
        seed=seed,
        max_draws=max_draws,
        min_passage=min_passage,
        same_route=same_route,
    )
    if not isinstance(family.start_region, _BoxSpec):
        family.template["start_region"] = family.start_region
    if same_route:
        family.nominal()
    return family


# --------------------------------------------------------------------------------------------- checks
def route_signature(map: Map, path: np.ndarray) -> tuple:
    """Which side of every box a path passes: per box, the crossings of the line along its longer axis.

    Each crossing is (end, direction): ``end`` -1/+1 for the low/high end of the box along that axis (the side of
    the centre it crosses on), ``direction`` the sign of the crossing. A crossing followed by one back over the
    same end cancels (a path that wanders over the line and returns has not gone around the box).
    """
    path = np.asarray(path, dtype=float)
    out = []
    for box in map.boxes:
        local = box._local(path)
        long_axis = 0 if box.half_extents[0] >= box.half_extents[1] else 1
        a, b = local[:, long_axis], local[:, 1 - long_axis]
        stack: list[tuple[int, int]] = []
        side = b >= 0
        for k in np.flatnonzero(side[:-1] != side[1:]):
            f = b[k] / (b[k] - b[k + 1])
            crossing = (int(np.sign(a[k] + f * (a[k + 1] - a[k]))), int(np.sign(b[k + 1] - b[k])))
            if stack and stack[-1] == (crossing[0], -crossing[1]):
                stack.pop()
            else:
                stack.append(crossing)
        out.append(tuple(stack))
    return tuple(out)


def check_layout(map: Map, *, min_passage: float = 0.0) -> tuple[str | None, tuple]:
    """Whether the start region reaches the goal through gaps at least ``min_passage`` [m] wide.

    Returns
    -------
    reason : str or None
        Why the layout is not valid, or None.
    signature : tuple
        :func:`route_signature` of the planner's grid path from the start region's centre (or its free cell
        nearest the centre), empty when invalid. The demonstrator's own costmap (inflated by the robot radius
        and a cell only) must give the same route, else it would demonstrate a narrower way.
    """

    inflation = max(map.robot.radius + map.demo.grid_resolution, 0.5 * min_passage)
    cm = Costmap(map, inflation=inflation)
    try:
        dist = cm.cost_to_goal(map.goal).ravel()
    except DemonstrationError:
        return f"goal within {inflation:.3f} m of an obstacle or wall", ()
    centres, _, _ = map.grid_centres(cm.resolution)
    inside = map.start_region.contains(centres)
    free = inside & ~cm.grid.ravel()
    if not free.any():
        return f"no cell of the start region is {inflation:.3f} m clear of the obstacles", ()
    if not np.all(np.isfinite(dist[free])):
        return f"part of the start region has no path to the goal {2 * inflation:.3f} m wide", ()
    centre = map.start_region.center
    cells = np.flatnonzero(free)
    start = centres[cells[np.argmin(np.linalg.norm(centres[cells] - centre, axis=1))]]
    signature = route_signature(map, plan_path(map, start, costmap=cm, smoothing=0.0))
    # The demonstrator plans on its own, less inflated costmap: it must take the same way, not a narrower gap.
    demonstrator = Costmap(map)
    if demonstrator.inflation < inflation:
        try:
            own = route_signature(map, plan_path(map, start, costmap=demonstrator, smoothing=0.0))
        except DemonstrationError as exc:
            return f"the demonstrator finds no path ({exc})", ()
        if own != signature:
            return f"the demonstrator's route {own} takes a gap narrower than {2 * inflation:.3f} m", ()
    return None, signature


# --------------------------------------------------------------------------------------------- frames
def _frame(origin, yaw: float = 0.0) -> dict:
    c, s = math.cos(yaw), math.sin(yaw)
    return {"origin": [float(origin[0]), float(origin[1])], "rotation": [[c, -s], [s, c]]}


def layout_frames(map: Map, start=None, route: tuple | None = None) -> dict[str, dict]:
    """The task frames of a layout as ``name -> {"origin": [x, y], "rotation": 2x2}`` (JSON-ready).

    ``start`` (x, y[, theta]) adds the ``start`` frame at that position (axes of the world: a start heading is
    where the robot happens to face, not a direction the skill turns with).

    ``goal_box{i}`` is the goal turned so that its x axis points from the end of box i the route goes around to
    the goal: the direction the robot arrives from rotates with the layout, and a goal frame without it cannot
    tell a goal below the usual ones from one at the usual height (the approach velocity is a vector, the same
    in every unturned frame). ``route`` is the layout's :func:`route_signature` (planned from the start region's
    centre when not given); boxes the route does not go around get no such frame.
    """
    frames = {"world": _frame((0.0, 0.0))}
    if start is not None:
        frames["start"] = _frame(np.asarray(start, dtype=float)[:2])
    frames["goal"] = _frame(map.goal)
    for i, box in enumerate(map.boxes):
        c = box.center
        frames[f"box{i}"] = _frame(c, box.yaw)
        hx, hy = box.half_extents
        axis = np.array([hx, 0.0]) if hx >= hy else np.array([0.0, hy])
        cy, sy = math.cos(box.yaw), math.sin(box.yaw)
        offset = np.array([[cy, -sy], [sy, cy]]) @ axis
        frames[f"box{i}_lo"] = _frame(c - offset, box.yaw)
        frames[f"box{i}_hi"] = _frame(c + offset, box.yaw)
    if route is None:
        route = check_layout(map)[1]
    goal = np.asarray(map.goal, dtype=float)
    for i, crossings in enumerate(route):
        if crossings and i < len(map.boxes):
            end = np.asarray(frames[f"box{i}_{'lo' if crossings[-1][0] < 0 else 'hi'}"]["origin"])
            frames[f"goal_box{i}"] = _frame(goal, math.atan2(goal[1] - end[1], goal[0] - end[0]))
    return frames


# --------------------------------------------------------------------------------------------- demos
def record_family_demos(
    family: Family, n_layouts: int, n_per_layout: int, seed: int | None = None, *, odometry_noise: float | None = None
) -> tuple[list, list[Layout], dict]:
    """Draw ``n_layouts`` layouts and record ``n_per_layout`` demonstrations in each.

    Every demo carries ``info["frames"]`` (:func:`layout_frames` with its start) and ``info["layout"]``
    (family, seed, index and the concrete map fields). Layout i's demos use the seed ``(seed, i)``.

    Returns
    -------
    demos : list of lfd.world.demonstrator.Recording
        In layout order (:func:`lfd.data.sources.sim.record_family` gives them as demonstrations).
    layouts : list of Layout
    report : dict
        The draw report of :meth:`Family.draw` plus ``demo_retries``.
    """

    layouts, report = family.draw(n_layouts, seed)
    demos = []
    retries = 0
    for layout in layouts:
        layout_seed = int(np.random.SeedSequence([report["seed"], layout.index]).generate_state(1)[0])
        recorded = record_demonstrations(
            layout.map, n_per_layout, layout_seed, odometry_noise=odometry_noise, costmap=Costmap(layout.map)
        )
        route = check_layout(layout.map, min_passage=family.min_passage)[1]
        for demo in recorded:
            retries += int(demo.info.get("retries", 0))
            demo.info["frames"] = layout_frames(layout.map, demo.start, route)
            demo.info["layout"] = {
                "family": family.name,
                "seed": report["seed"],
                "index": layout.index,
                "map": layout.data,
            }
        demos.extend(recorded)
    report = dict(report, demo_retries=retries)
    return demos, layouts, report
