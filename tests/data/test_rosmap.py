"""map_server maps (YAML + PGM) as lfd maps: task1 rasterised, converted back, and its demonstrations."""

import numpy as np
import pytest
import yaml
from helpers import RES, side_file, task1_ros_map

from lfd.data import rosmap
from lfd.world.maps import MapError, load_map


def test_boxes_merge_runs_and_cover_exactly_the_occupied_cells():
    rng = np.random.default_rng(0)
    occ = rng.random((30, 40)) < 0.3
    occ[5:20, 10:25] = True
    boxes = rosmap.occupied_boxes(occ, RES)
    cover = np.zeros_like(occ, dtype=int)
    for xmin, xmax, ymin, ymax in boxes:
        cover[round(ymin / RES) : round(ymax / RES), round(xmin / RES) : round(xmax / RES)] += 1
    np.testing.assert_array_equal(cover, occ.astype(int))  # every occupied cell once, nothing else
    assert len(boxes) < occ.sum() / 2  # merged, not one per cell


@pytest.mark.parametrize("variant", [{}, {"ascii": True}, {"negate": 1}])
def test_task1_comes_back_as_task1(tmp_path, variant):
    m = rosmap.convert_ros_map(
        task1_ros_map(tmp_path, **variant), tmp_path / "t1.yaml", side_file=side_file(tmp_path), name="task1_ros"
    )
    task1 = load_map("task1")
    assert m.name == "task1_ros" and m.arena_size == (6.1, 6.1)
    shift = np.array([RES, RES])
    np.testing.assert_allclose(m.goal, task1.goal + shift)
    # free space in the lfd frame equals task1's shifted, away from cell-sized edges
    pts = np.random.default_rng(1).uniform(0.1, 5.9, (2000, 2))
    np.testing.assert_array_equal(m.is_free(pts + shift, 0.03), task1.is_free(pts, 0.03))
    assert (m.robot, m.sensor, m.demo, m.command_rate) == (task1.robot, task1.sensor, task1.demo, task1.command_rate)


def test_same_demonstrations_as_task1(tmp_path):
    from lfd.data.sources import sim

    m = rosmap.convert_ros_map(task1_ros_map(tmp_path), tmp_path / "t1.yaml", side_file=side_file(tmp_path))
    ours, theirs = sim.record(m, 2, 0), sim.record("task1", 2, 0)
    for a, b in zip(ours, theirs):  # same starts (shifted), every demo reaches the goal, the same way
        info_a, info_b = a.meta, b.meta
        assert info_a["retries"] == info_b["retries"] == 0
        assert info_a["final_distance"] < m.goal_tolerance and info_b["final_distance"] < m.goal_tolerance
        assert info_a["path_length"] == pytest.approx(info_b["path_length"], rel=0.02)
        np.testing.assert_allclose(a.channels(["x", "y"])[-1] - RES, b.channels(["x", "y"])[-1], atol=0.05)


def test_bad_maps_are_one_line_errors(tmp_path):
    good = task1_ros_map(tmp_path)
    side = side_file(tmp_path)
    data = yaml.safe_load(good.read_text())
    cases = [
        ({"origin": [0, 0, 0.5]}, "yaw 0.5 is not supported"),
        ({"origin": [0, 0]}, r"field 'origin': must be \[x, y, yaw\]"),
        ({"resolution": -1}, "field 'resolution': must be positive"),
        ({"resolution": "fine"}, "field 'resolution': must be a finite number"),
        ({"negate": 2}, "field 'negate': must be 0 or 1"),
        ({"free_thresh": 0.9}, "must satisfy 0 <= free_thresh <= occupied_thresh <= 1"),
        ({"image": "missing.pgm"}, "missing.pgm: no such image file"),
        ({"colour": 1}, "field 'colour': unknown key"),
        ({"mode": "raw"}, "field 'mode': 'raw' is not supported"),
    ]
    for change, message in cases:
        path = tmp_path / "bad.yaml"
        path.write_text(yaml.safe_dump({**data, **change}))
        with pytest.raises(MapError, match=message):
            rosmap.convert_ros_map(path, tmp_path / "out.yaml", side_file=side)
    (tmp_path / "task1.pgm").write_bytes(b"P5\n10 10\n255\n" + bytes(20))
    with pytest.raises(MapError, match="PGM holds 20 bytes of pixels, 10 x 10 needs 100"):
        rosmap.convert_ros_map(good, tmp_path / "out.yaml", side_file=side)
    (tmp_path / "task1.pgm").write_bytes(b"\x89PNG\r\n")
    with pytest.raises(MapError, match="not a PGM image"):
        rosmap.convert_ros_map(good, tmp_path / "out.yaml", side_file=side)
    task1_ros_map(tmp_path)
    with pytest.raises(MapError, match="no goal: pass --goal X Y or a side file"):
        rosmap.convert_ros_map(good, tmp_path / "out.yaml", start_region=[0.5, 2.5, 2.0, 4.0])
    # a goal inside the obstacle: lfd's own map validation, naming the output and the map_server file
    with pytest.raises(MapError, match=r"out.yaml \(from .*task1_ros.yaml\): field 'goal'"):
        rosmap.convert_ros_map(good, tmp_path / "out.yaml", goal=[3.2, 3.0], side_file=side)
    assert not (tmp_path / "out.yaml").exists() and not list(tmp_path.glob(".out.*"))
