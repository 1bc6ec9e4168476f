"""Map families: ranges drawn into layouts validated like maps, redraws counted, one-line errors for bad files;
rotated boxes; route signatures; layout frames; demonstrations across layouts."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from helpers import TINY

from lfd.world.families import (
    FamilyError,
    check_layout,
    is_family,
    layout_frames,
    load_family,
    record_family_demos,
    route_signature,
)
from lfd.world.maps import Box, MapError, load_map, map_from_dict


def _write(tmp_path, data, name="fam"):
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


# --------------------------------------------------------------------------------------------- shipped families
@pytest.mark.parametrize("family, task", [("task1_family", "task1"), ("task2_family", "task2")])
def test_shipped_family_is_centred_on_its_task(family, task):
    fam = load_family(family)
    nominal, signature = fam.nominal()
    base = load_map(task)
    np.testing.assert_allclose(nominal.goal, base.goal)
    for a, b in zip(nominal.boxes, base.boxes):
        # the nominal box is the task's, lengthened into the wall it touches (so that shifts keep it there)
        assert (a.xmin, a.xmax) == pytest.approx((b.xmin, b.xmax))
        assert a.contains(b.center[None])[0]
    assert signature == route_signature(base, _task_path(base))
    assert is_family(family) and not is_family(task)


def _task_path(m):
    from lfd.world.demonstrator import plan_path

    return plan_path(m, m.start_region.center, smoothing=0.0)


def test_draws_are_seeded_valid_and_counted():
    fam = load_family("task2_family")
    layouts, report = fam.draw(4, seed=11)
    again, _ = fam.draw(3, seed=11)
    for a, b in zip(layouts, again):  # layout i does not depend on n
        assert a.data == b.data
    other, _ = fam.draw(3, seed=12)
    assert other[0].data != layouts[0].data
    assert report["draws"] == sum(l.attempts for l in layouts)
    assert report["redraws"] == sum(report["reasons"].values()) == report["draws"] - len(layouts)
    reference = fam.nominal()[1]
    for layout in layouts:
        m = map_from_dict(layout.data, "check")  # valid as a map file
        gx, gy = m.goal
        assert 4.3 <= gx <= 6.3 and 2.0 <= gy <= 4.0
        for box, (cx, cy) in zip(m.boxes, [(2.75, 3.6), (4.25, 2.4)]):
            assert abs(box.center[0] - cx) <= 0.5 + 1e-9 and abs(box.center[1] - cy) <= 0.5 + 1e-9
            assert 4.3 - 1e-9 <= box.ymax - box.ymin <= 5.3 + 1e-9
        # an independent look at the passage: every free start cell reaches the goal on a costmap inflated by
        # half the minimum passage
        from lfd.world.demonstrator import Costmap

        cm = Costmap(m, inflation=0.5 * fam.min_passage)
        dist = cm.cost_to_goal(m.goal).ravel()
        centres, _, _ = m.grid_centres(cm.resolution)
        free = m.start_region.contains(centres) & ~cm.grid.ravel()
        assert free.any() and np.isfinite(dist[free]).all()
        assert check_layout(m, min_passage=fam.min_passage) == (None, reference)


def test_route_signature_tells_the_sides_of_a_box():
    m = load_map("task1")  # box x 3.0-3.5, y 1.0-6.0
    under = np.array([[1.0, 3.0], [3.25, 0.5], [5.0, 3.0]])
    over = np.array([[1.0, 3.0], [3.25, 6.5], [5.0, 3.0]])
    wander = np.array([[1.0, 3.0], [3.25, 0.5], [2.0, 0.5], [3.25, 0.4], [5.0, 3.0]])
    assert route_signature(m, under) == (((-1, 1),),)
    assert route_signature(m, over) == (((1, 1),),)
    assert route_signature(m, wander) == route_signature(m, under)  # back and forth under the box cancels
    assert route_signature(m, np.array([[1.0, 3.0], [2.0, 3.0]])) == ((),)


# --------------------------------------------------------------------------------------------- rotated boxes
def _polygon_distance(points, corners):
    """Signed distance to a convex polygon by brute force: min over the edges, negative inside."""
    d = np.full(len(points), np.inf)
    inside = np.ones(len(points), bool)
    for a, b in zip(corners, np.roll(corners, -1, axis=0)):
        ab = b - a
        t = np.clip(((points - a) @ ab) / (ab @ ab), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(points - (a + t[:, None] * ab), axis=1))
        inside &= (ab[0] * (points[:, 1] - a[1]) - ab[1] * (points[:, 0] - a[0])) >= 0
    return np.where(inside, -d, d)


def test_rotated_box_geometry_against_its_polygon():
    box = Box(1.0, 3.0, 2.0, 2.5, yaw=0.6)
    pts = np.random.default_rng(0).uniform(0.0, 4.0, (2000, 2))
    np.testing.assert_allclose(box.signed_distance(pts), _polygon_distance(pts, box.corners), atol=1e-12)
    assert np.array_equal(box.contains(pts), _polygon_distance(pts, box.corners) <= 0)
    xmin, xmax, ymin, ymax = box.bounds
    assert xmin == pytest.approx(box.corners[:, 0].min()) and ymax == pytest.approx(box.corners[:, 1].max())
    np.testing.assert_allclose(np.linalg.norm(box.corners - box.center, axis=1), math.hypot(1.0, 0.25))


def test_rotated_box_in_the_simulator_and_the_grid(tmp_path):
    """A box turned by 45°: the depth ray straight ahead hits it where the geometry says, and the occupancy grid
    marks the turned footprint, not the unturned one."""
    from lfd.world.sim import MultiRobotWorld, World

    data = {
        "arena": {"width": 4.0, "height": 4.0},
        "obstacles": [{"xmin": 2.5, "xmax": 3.5, "ymin": 1.5, "ymax": 2.5, "yaw": math.pi / 4}],
        "goal": [3.6, 3.6],
        "start_region": {"xmin": 0.3, "xmax": 0.8, "ymin": 1.7, "ymax": 2.3},
        "sensor": {"n_rays": 1},
    }
    m = map_from_dict(data, "rotated")
    with World(m) as world:
        world.reset([1.0, 2.0, 0.0])
        distance, _ = world.obstacle_distance()
    # the turned square's left corner is at x = 3 - sqrt(2)/2 on the line y = 2
    assert distance == pytest.approx(3.0 - math.sqrt(0.5) - 1.0, abs=2e-3)
    # many robots in one world see and touch the turned box, not the unturned one: the first sees the corner as
    # the lone robot does, the second stands where the unturned square would touch it (0.05 m from its corner,
    # 0.207 m from the turned one), the third drives into the turned square's lower corner
    starts = [[1.0, 2.0, 0.0], [2.55, 1.45, 0.0], [3.0, 1.05, math.pi / 2]]
    with MultiRobotWorld(m, starts, [0, 1, 2]) as many:
        distances, _ = many.obstacle_distance()
        assert distances[0] == pytest.approx(distance, abs=1e-9)
        for _ in range(200):
            many.step([0.0, 0.0, 0.3], [0.0, 0.0, 0.0])
        assert list(many.had_contact) == [False, False, True]
    grid, origin = m.occupancy_grid(0.05)
    corner = np.floor((np.array([2.55, 1.55]) - origin) / 0.05 + 0.5).astype(int)  # inside unturned, outside turned
    tip = np.floor((np.array([2.35, 2.0]) - origin) / 0.05 + 0.5).astype(int)  # the other way round
    assert not grid[corner[1], corner[0]] and grid[tip[1], tip[0]]


# --------------------------------------------------------------------------------------------- frames
def test_layout_frames_follow_the_boxes():
    m = load_map("task2")
    frames = layout_frames(m, start=(1.0, 3.0, 0.4))
    assert set(frames) == {
        "world",
        "start",
        "goal",
        "box0",
        "box0_lo",
        "box0_hi",
        "box1",
        "box1_lo",
        "box1_hi",
        "goal_box0",
        "goal_box1",
    }
    np.testing.assert_allclose(frames["box0_lo"]["origin"], [2.75, 1.2])  # the gap end of box A
    np.testing.assert_allclose(frames["box1_hi"]["origin"], [4.25, 4.8])  # the gap end of box B
    # the goal turned to face away from the end each route goes around: under A (its lower end), over B (upper)
    for name, end in (("goal_box0", [2.75, 1.2]), ("goal_box1", [4.25, 4.8])):
        np.testing.assert_allclose(frames[name]["origin"], m.goal)
        away = (m.goal - np.array(end)) / np.linalg.norm(m.goal - np.array(end))
        np.testing.assert_allclose(np.array(frames[name]["rotation"])[:, 0], away, atol=1e-12)
    np.testing.assert_allclose(frames["start"]["origin"], [1.0, 3.0])
    np.testing.assert_allclose(frames["start"]["rotation"], np.eye(2))
    turned = map_from_dict(
        {
            "arena": {"width": 6.0, "height": 6.0},
            "obstacles": [{"xmin": 2.0, "xmax": 2.4, "ymin": 1.0, "ymax": 3.0, "yaw": 0.5}],
            "goal": [5.0, 5.0],
            "start_region": {"xmin": 0.3, "xmax": 0.8, "ymin": 4.0, "ymax": 4.5},
        },
        "turned",
    )
    f = layout_frames(turned)
    R = np.array(f["box0"]["rotation"])
    np.testing.assert_allclose(R, [[math.cos(0.5), -math.sin(0.5)], [math.sin(0.5), math.cos(0.5)]])
    np.testing.assert_allclose(f["box0_hi"]["origin"], turned.boxes[0].center + R @ [0.0, 1.0])


# --------------------------------------------------------------------------------------------- bad files
@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d["goal"].__setitem__(0, [2.6, 2.4]), "field 'goal[0]': empty range [2.6, 2.4]"),
        (lambda d: d["goal"].__setitem__(1, []), "field 'goal[1]': empty range []"),
        (lambda d: d["goal"].__setitem__(1, "high"), "field 'goal[1]': must be a finite number or a [min, max] range"),
        (
            lambda d: d["obstacles"][0]["size"].__setitem__(0, [-0.1, 0.3]),
            "field 'obstacles[0].size[0]': must be positive",
        ),
        (lambda d: d["obstacles"][0].__setitem__("colour", "red"), "field 'obstacles[0].colour': unknown key"),
        (lambda d: d["family"].__setitem__("seeds", 3), "field 'family.seeds': unknown key"),
        (lambda d: d["family"].__setitem__("min_passage", -1), "field 'family.min_passage': must not be negative"),
        (lambda d: d.pop("family"), "field 'family': must be a mapping"),
        (lambda d: d.pop("goal"), "field 'goal': missing"),
    ],
)
def test_bad_family_file_is_one_line_error(tmp_path, mutate, message):
    data = yaml.safe_load(yaml.safe_dump(TINY))
    mutate(data)
    with pytest.raises(FamilyError) as err:
        load_family(_write(tmp_path, data))
    text = str(err.value)
    assert message in text and "\n" not in text and str(tmp_path / "fam.yaml") in text


def test_impossible_layouts_are_one_line_errors(tmp_path):
    inside = yaml.safe_load(yaml.safe_dump(TINY))
    inside["goal"] = [[1.45, 1.55], [1.8, 2.2]]  # always inside the box
    inside["family"]["same_route"] = False
    with pytest.raises(
        FamilyError,
        match=r"no valid layout in 50 draws \(layout 0, seed 3\); failures map: 50 "
        r"\(last: field 'goal'",
    ):
        load_family(_write(tmp_path, inside)).draw(2)
    narrow = yaml.safe_load(yaml.safe_dump(TINY))
    narrow["family"]["min_passage"] = 2.0  # wider than any gap of the arena
    with pytest.raises(
        FamilyError, match=r"the nominal layout \(every range at its middle\) is not valid: goal within 1.000 m"
    ):
        load_family(_write(tmp_path, narrow, "narrow"))
    with pytest.raises(MapError, match="unknown key"):  # a family is not a map
        load_map(_write(tmp_path, TINY, "tiny"))


# --------------------------------------------------------------------------------------------- demonstrations
def test_demos_across_layouts_carry_their_frames(tmp_path):
    fam = load_family(_write(tmp_path, TINY))
    demos, layouts, report = record_family_demos(fam, 2, 1, seed=5)
    assert len(demos) == 2 and report["n_layouts"] == 2
    for demo, layout in zip(demos, layouts):
        frames = demo.info["frames"]
        assert demo.info["layout"]["index"] == layout.index and demo.info["layout"]["map"] == layout.data
        np.testing.assert_allclose(frames["goal"]["origin"], layout.map.goal)
        np.testing.assert_allclose(frames["start"]["origin"], demo.start[:2])
        np.testing.assert_allclose(frames["box0"]["origin"], layout.map.boxes[0].center)
        end = np.array([demo.samples["x"][-1], demo.samples["y"][-1]])
        assert np.hypot(*(end - layout.map.goal)) <= layout.map.goal_tolerance
    assert demos[0].info["layout"]["map"]["goal"] != demos[1].info["layout"]["map"]["goal"]
