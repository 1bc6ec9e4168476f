"""Map files: the shipped maps load with the numbers of docs/architecture.md; every bad field is a one-line error
naming it."""

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from lfd.world.maps import (
    PARAMS_DIR,
    Box,
    MapError,
    available_maps,
    load_map,
    map_reference,
    resolve_map,
    with_sensor,
)


def test_shipped_maps_have_design_numbers():
    t1, t2 = load_map("task1"), load_map("task2")
    assert t1.boxes == (Box(3.0, 3.5, 1.0, 6.0, 0.5),)
    assert np.allclose(t1.goal, [5.0, 3.0]) and np.allclose(t2.goal, [5.3, 3.0])
    assert len(t2.boxes) == 2
    assert (t2.start_region.xmin, t2.start_region.xmax, t2.start_region.ymin, t2.start_region.ymax) == (
        0.5,
        2.0,
        2.0,
        3.5,
    )
    for m in (t1, t2):
        assert m.arena_size == (6.0, 6.0)
        assert m.robot.radius == 0.177 and m.robot.wheel_separation == 0.23 and m.robot.wheel_radius == 0.035
        assert m.robot.v_max == 0.7 and math.isclose(m.robot.omega_max, math.pi)
        assert math.isclose(m.sensor.fov, math.radians(57)) and (m.sensor.range_min, m.sensor.range_max) == (0.45, 4.0)
        assert m.sensor.rate == 10.0 and m.command_rate == 20.0 and m.goal_tolerance == 0.15
    assert {"task1", "task2"} <= set(available_maps())


def test_clearance_is_signed_distance_to_boxes_and_walls():
    m = load_map("task1")
    pts = np.array([[1.0, 3.0], [3.25, 3.0], [3.25, 0.5], [2.0, 0.1], [3.75, 0.5]])
    # 1 m from the left wall; 0.25 m deep in the box; gap centre 0.5 m from floor and box; near the bottom wall.
    assert np.allclose(m.clearance(pts), [1.0, -0.25, 0.5, 0.1, 0.5])
    # Brute force: distance to a dense sampling of the box outline agrees outside the box.
    rng = np.random.default_rng(0)
    p = rng.uniform([0.2, 0.2], [5.8, 5.8], size=(200, 2))
    b = m.boxes[0]
    s = np.linspace(0, 1, 2001)
    outline = np.concatenate(
        [
            np.c_[b.xmin + (b.xmax - b.xmin) * s, np.full_like(s, b.ymin)],
            np.c_[b.xmin + (b.xmax - b.xmin) * s, np.full_like(s, b.ymax)],
            np.c_[np.full_like(s, b.xmin), b.ymin + (b.ymax - b.ymin) * s],
            np.c_[np.full_like(s, b.xmax), b.ymin + (b.ymax - b.ymin) * s],
        ]
    )
    brute = np.min(np.linalg.norm(p[:, None] - outline[None], axis=2), axis=1)
    outside = ~b.contains(p)
    assert np.allclose(b.signed_distance(p)[outside], brute[outside], atol=2e-3)
    assert np.all(b.signed_distance(p)[~outside] <= 0)


def test_occupancy_grid_inflation_grows_obstacles():
    m = load_map("task1")
    g0, origin = m.occupancy_grid(0.05)
    g1, _ = m.occupancy_grid(0.05, inflation=m.robot.radius)
    assert g0.shape == (120, 120) and np.allclose(origin, [0.025, 0.025])
    assert np.all(g1[g0]) and g1.sum() > g0.sum()
    # A cell in the middle of the box is occupied, one in the gap is free even inflated.
    assert g0[int(3.0 / 0.05), int(3.25 / 0.05)] and not g1[int(0.5 / 0.05), int(3.25 / 0.05)]


def _write(tmp_path, data, name="mymap"):
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _base():
    with open(PARAMS_DIR / "task1.yaml") as fh:
        return yaml.safe_load(fh)


def test_user_map_loads_by_name_from_a_params_dir(tmp_path):
    data = _base()
    data["name"] = "mymap"
    data["obstacles"] = [{"xmin": 2.0, "xmax": 2.5, "ymin": 0.0, "ymax": 4.0}]
    data["start_region"] = {"xmin": 0.5, "xmax": 1.5, "ymin": 1.0, "ymax": 5.0}
    _write(tmp_path, data)
    m = load_map("mymap", params_dir=tmp_path)
    assert m.name == "mymap" and m.boxes[0].height == 0.5


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda d: d.update(colour="red"), "'colour'"),
        (lambda d: d["robot"].update(wheel_count=3), "'robot.wheel_count'"),
        (lambda d: d.pop("goal"), "'goal'"),
        (lambda d: d["arena"].pop("width"), "'arena.width'"),
        (lambda d: d["arena"].update(width=-6.0), "'arena.width'"),
        (lambda d: d["robot"].update(radius=-0.1), "'robot.radius'"),
        (lambda d: d["obstacles"][0].update(xmax=2.9), "'obstacles[0].xmax'"),
        (lambda d: d.update(goal=[3.2, 3.0]), "'goal'"),
        (lambda d: d.update(goal=[7.0, 3.0]), "'goal'"),
        (lambda d: d.update(start_region={"xmin": 2.5, "xmax": 3.2, "ymin": 2.0, "ymax": 4.0}), "'start_region'"),
        (lambda d: d.update(start_region={"xmin": -1.0, "xmax": 1.0, "ymin": 2.0, "ymax": 4.0}), "'start_region'"),
        (lambda d: d["sensor"].update(range_max=0.3), "'sensor.range_max'"),
        (lambda d: d["sensor"].update(n_rays=10.5), "'sensor.n_rays'"),
        (lambda d: d["goal"].append(1.0), "'goal'"),
        (lambda d: d["simulation"].update(command_rate=30.0), "'simulation.command_rate'"),
        (lambda d: d["demonstration"].update(idle_before=[3.0, 1.0]), "'demonstration.idle_before'"),
        (lambda d: d["sensor"].update(full_circle="yes"), "'sensor.full_circle'"),
        (lambda d: d["obstacles"][0].update(xmin="a"), "'obstacles[0].xmin'"),
    ],
)
def test_bad_field_is_one_line_error_naming_file_and_field(tmp_path, mutate, field):
    data = _base()
    mutate(data)
    path = _write(tmp_path, data)
    with pytest.raises(MapError) as err:
        load_map(path)
    message = str(err.value)
    assert "\n" not in message
    assert str(path) in message and field in message


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(MapError, match="no such map file"):
        load_map("nomap", params_dir=tmp_path)
    bad = tmp_path / "broken.yaml"
    bad.write_text("arena: [1, 2\n")
    with pytest.raises(MapError, match="not valid YAML"):
        load_map(bad)
    listy = tmp_path / "listy.yaml"
    listy.write_text("- 1\n- 2\n")
    with pytest.raises(MapError, match="mapping"):
        load_map(listy)
    with pytest.raises(MapError, match="plain map name"):
        load_map("../etc/passwd")


def test_a_map_name_is_found_in_the_working_folder(tmp_path, monkeypatch):
    """A user's own map: ``--task mymap`` finds ``./params/mymap.yaml`` or ``./mymap.yaml`` after the repository's."""
    repo = tmp_path / "repo"
    repo.mkdir()
    work = tmp_path / "work"
    (work / "params").mkdir(parents=True)
    text = (PARAMS_DIR / "task1.yaml").read_text()
    (work / "params" / "mymap.yaml").write_text(text)
    (work / "other.yaml").write_text(text)
    monkeypatch.chdir(work)
    assert resolve_map("mymap", repo).resolve() == (work / "params" / "mymap.yaml").resolve()
    assert resolve_map("other", repo).resolve() == (work / "other.yaml").resolve()
    assert load_map("mymap", params_dir=repo).boxes == load_map(PARAMS_DIR / "task1.yaml").boxes
    with pytest.raises(MapError) as err:
        resolve_map("absent", repo)
    message = str(err.value)
    assert "\n" not in message and "no such map file" in message
    for place in (repo / "absent.yaml", Path("params") / "absent.yaml", Path("absent.yaml")):
        assert str(place) in message


def test_with_sensor_gives_the_kind_that_a_map_file_extending_another_gives():
    """``with_sensor(task1, "lidar")`` is ``task1_lidar`` but for the name: the model check still sees task1."""
    m = with_sensor(load_map("task1"), "lidar")
    lidar = load_map("task1_lidar")
    assert m.name == "task1" and m.sensor == lidar.sensor and m.boxes == lidar.boxes
    assert with_sensor(m, "depth").sensor.label == load_map("task1").sensor.label  # the kind's defaults
    with pytest.raises(ValueError, match=r"^unknown sensor kind 'sonar'; choose from 'depth', 'lidar'$"):
        with_sensor(m, "sonar")


def test_a_file_names_a_project_map_by_its_name_and_any_other_by_its_path(tmp_path):
    m = load_map("task1")
    assert map_reference(m) == "task1" and map_reference(load_map("task1_lidar")) == "task1_lidar"
    # the same file's map with another sensor, and copies of project maps elsewhere, are named by their file
    assert map_reference(with_sensor(m, "lidar")) == str(Path(m.source).resolve())
    shutil.copy(m.source, tmp_path / "task1.yaml")
    assert map_reference(load_map(tmp_path / "task1.yaml")) == str((tmp_path / "task1.yaml").resolve())
    for ref in ("task1", str((tmp_path / "task1.yaml").resolve())):
        again = load_map(ref)
        assert (again.name, again.sensor, again.boxes, again.robot) == (m.name, m.sensor, m.boxes, m.robot)
