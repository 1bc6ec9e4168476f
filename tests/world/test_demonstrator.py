"""The demonstrator: costmap, planner, path follower and the recorded demonstrations (paper §4.1, §5.1)."""

from __future__ import annotations

import dataclasses
import heapq
import math

import numpy as np
import pytest

import lfd.world.demonstrator as demonstrate
from lfd.cli.pipeline import demos_command
from lfd.data import TURTLEBOT, RawDemos
from lfd.data.sources import sim
from lfd.world.demonstrator import (
    Costmap,
    DemonstrationError,
    path_length,
    plan_path,
    record_demonstration,
    record_demonstrations,
)
from lfd.world.maps import load_map
from lfd.world.sim import World

N_DEMOS = 5


@pytest.fixture(scope="module")
def maps():
    return {name: load_map(name) for name in ("task1", "task2")}


@pytest.fixture(scope="module")
def demos(maps):
    """Five demonstrations per task, recorded once for the module."""
    return {name: record_demonstrations(m, N_DEMOS, seed=0) for name, m in maps.items()}


def write_map(tmp_path, name, obstacles, **extra):
    lines = [f"name: {name}", "arena: {width: 6.0, height: 6.0}"]
    if obstacles:
        lines += ["obstacles:"] + [f"  - {{xmin: {b[0]}, xmax: {b[1]}, ymin: {b[2]}, ymax: {b[3]}}}" for b in obstacles]
    else:
        lines += ["obstacles: []"]
    lines += ["goal: [5.0, 3.0]", "start_region: {xmin: 0.5, xmax: 2.5, ymin: 2.0, ymax: 4.0}"]
    lines += [f"{k}: {v}" for k, v in extra.items()]
    path = tmp_path / f"{name}.yaml"
    path.write_text("\n".join(lines) + "\n")
    return load_map(path)


# ------------------------------------------------------------------------------------------- costmap, planner
def test_costmap_inflates_obstacles_and_cost_decays_away_from_them(maps):
    for m in maps.values():
        cm = Costmap(m)
        occupied, origin = m.occupancy_grid(cm.resolution, inflation=m.robot.radius)
        np.testing.assert_allclose(origin, cm.origin)
        assert cm.grid.shape == occupied.shape
        assert np.all(cm.grid[occupied])  # every cell the robot's disc would overlap is lethal
        assert np.all(np.isinf(cm.cost[cm.grid])) and np.all(np.isfinite(cm.cost[~cm.grid]))
        free = ~cm.grid
        order = np.argsort(cm.clearance[free])
        assert np.all(np.diff(cm.cost[free][order]) <= 1e-12)  # farther from obstacles, never dearer
        assert cm.cost[free].min() >= 1.0


def brute_force_dijkstra(cost, resolution, goal_cell):
    """Textbook heapq Dijkstra on the 8-connected grid, edge = length x mean cost of the two cells."""
    ny, nx = cost.shape
    dist = np.full(cost.shape, np.inf)
    dist[goal_cell] = 0.0
    heap = [(0.0, goal_cell)]
    while heap:
        d, (i, j) = heapq.heappop(heap)
        if d > dist[i, j]:
            continue
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                a, b = i + di, j + dj
                if (di or dj) and 0 <= a < ny and 0 <= b < nx and np.isfinite(cost[a, b]):
                    nd = d + resolution * math.hypot(di, dj) * 0.5 * (cost[i, j] + cost[a, b])
                    if nd < dist[a, b]:
                        dist[a, b] = nd
                        heapq.heappush(heap, (nd, (a, b)))
    return dist


@pytest.mark.parametrize("name", ["task1", "task2"])
def test_planner_cost_to_goal_matches_brute_force_dijkstra(maps, name):
    m = maps[name]
    cm = Costmap(m, resolution=0.2, inflation=m.robot.radius)
    expected = brute_force_dijkstra(cm.cost, cm.resolution, cm.cell(m.goal))
    np.testing.assert_allclose(cm.cost_to_goal(m.goal), expected, rtol=1e-12)


def test_raw_path_on_an_empty_map_has_the_octile_length(tmp_path):
    m = write_map(tmp_path, "empty", [], demonstration="{cost_weight: 0.0}")
    cm = Costmap(m)
    start, goal = np.array([1.025, 2.025]), np.array([4.025, 3.025])  # cell centres
    raw = plan_path(m, start, goal, costmap=cm, smoothing=0)
    di, dj = 20, 60
    octile = cm.resolution * (max(di, dj) + (math.sqrt(2) - 1) * min(di, dj))
    assert path_length(raw) == pytest.approx(octile)
    # the smoothed path is the straight line
    smooth = plan_path(m, start, goal, costmap=cm)
    assert path_length(smooth) == pytest.approx(np.hypot(*(goal - start)), rel=1e-6)


@pytest.mark.parametrize("name", ["task1", "task2"])
def test_both_maps_plan_clear_paths_from_the_start_region(maps, name):
    m = maps[name]
    cm = Costmap(m)
    r = m.start_region
    for start in [(r.xmin, r.ymin), (r.xmax, r.ymax), (r.xmin, r.ymax), (r.xmax, r.ymin), tuple(r.center)]:
        path = plan_path(m, start, costmap=cm)
        np.testing.assert_array_equal(path[0], start)
        np.testing.assert_array_equal(path[-1], m.goal)
        assert np.max(np.linalg.norm(np.diff(path, axis=0), axis=1)) <= 0.05 + 1e-9
        assert np.min(m.clearance(path)) > m.robot.radius + 0.02
        # the route goes through the gaps: below box A (and above box B on task 2)
        assert path[:, 1].min() < m.boxes[0].ymin
        if name == "task2":
            assert path[:, 1].max() > m.boxes[1].ymax
        raw = plan_path(m, start, costmap=cm, smoothing=0)
        assert path_length(path) <= path_length(raw) + 1e-9


def test_a_start_without_a_path_is_a_clear_error(tmp_path):
    walled = write_map(tmp_path, "walled", [(3.0, 3.5, 0.0, 6.0)])
    with pytest.raises(DemonstrationError, match=r"no path from start \(1\.000, 3\.000\)"):
        plan_path(walled, [1.0, 3.0])
    with pytest.raises(DemonstrationError, match=r"3 failed attempts .*max_retries=2.*no path"):
        record_demonstrations(walled, 2, seed=0, max_retries=2)


# ------------------------------------------------------------------------------------------------ recording
@pytest.mark.parametrize("name", ["task1", "task2"])
def test_demos_reach_the_goal_without_contact(maps, demos, name):
    m = maps[name]
    assert len(demos[name]) == N_DEMOS
    for d in demos[name]:
        assert d.map_name == name and d.seed == 0
        assert list(d.samples) == ["t", *TURTLEBOT.names] and list(d.commands) == ["t", "v", "omega"]
        assert len({len(v) for v in d.samples.values()}) == 1 and len({len(v) for v in d.commands.values()}) == 1
        xy = np.column_stack([d.samples["x"], d.samples["y"]])
        assert np.hypot(*(xy[-1] - m.goal)) <= m.goal_tolerance
        assert d.info["final_distance"] <= m.goal_tolerance
        assert np.min(m.clearance(xy)) - m.robot.radius > 0.05
        assert d.info["min_clearance"] > 0
        # the start region holds the start; the recorded motion, not the plan, is stored
        assert m.start_region.contains(d.start[None, :2])[0]
        np.testing.assert_allclose([d.samples[n][0] for n in ("x", "y", "theta")], d.start, atol=1e-3)
        assert d.info["path_length"] > np.hypot(*(m.goal - d.start[:2]))


@pytest.mark.parametrize("name", ["task1", "task2"])
def test_rates_idle_ends_and_goal_delta_columns(maps, demos, name):
    m = maps[name]
    for d in demos[name]:
        s, c = d.samples, d.commands
        np.testing.assert_allclose(np.diff(s["t"]), 1 / m.sensor.rate, atol=1e-9)
        np.testing.assert_allclose(np.diff(c["t"]), 1 / m.command_rate, atol=1e-9)
        assert c["t"][-1] < s["t"][-1] <= c["t"][-1] + 1 / m.command_rate + 1e-9
        np.testing.assert_allclose(s["goal_dx"], m.goal[0] - s["x"])
        np.testing.assert_allclose(s["goal_dy"], m.goal[1] - s["y"])
        lo, hi = m.demo.idle_before
        assert lo <= d.info["idle_before"] <= hi and m.demo.idle_after[0] <= d.info["idle_after"] <= hi
        before = s["t"] < d.info["idle_before"] - 1e-9
        after = s["t"] > d.info["arrival_time"] + 0.2  # the base settles within a few physics steps of the stop
        # stationary ends, sensors still logging
        assert before.sum() >= round(lo * m.sensor.rate)
        assert after.sum() >= round((m.demo.idle_after[0] - 0.2) * m.sensor.rate)
        assert np.all(np.abs(s["v"][before | after]) < 1e-3) and np.all(np.abs(s["omega"][before | after]) < 1e-3)
        assert np.ptp(s["x"][before]) < 1e-3 and np.ptp(s["x"][after]) < 1e-3
        idle_commands = c["t"] < d.info["idle_before"] - 1e-9
        assert np.all(c["v"][idle_commands] == 0) and np.all(c["omega"][idle_commands] == 0)
        assert np.max(np.abs(s["v"])) <= m.robot.v_max + 0.02
        assert np.all((s["obstacle_distance"] >= m.sensor.range_min) & (s["obstacle_distance"] <= m.sensor.range_max))
        assert np.all(np.abs(s["obstacle_bearing"]) <= m.sensor.fov / 2 + 1e-9)


@pytest.mark.parametrize("name", ["task1", "task2"])
def test_goal_delta_x_falls_nearly_monotonically_to_zero(demos, name):
    for d in demos[name]:
        dx = d.samples["goal_dx"]
        assert dx[0] > 2.0 and abs(dx[-1]) < 0.15
        # the costmap pushes starts close to box A away from its face first: a little x is given back, no more
        back = np.clip(np.diff(dx), 0, None)
        assert np.max(back) < 0.03 and np.sum(back) < 0.1 * dx[0]


def test_goal_delta_y_grows_then_falls_on_task1(demos):
    # §5.1: the detour through the gap below the obstacle takes the robot away from the goal's y first
    for d in demos["task1"]:
        dy = d.samples["goal_dy"]
        k = int(np.argmax(dy))
        assert dy[k] > 2.0 and abs(dy[-1]) < 0.15
        assert 0 < k < len(dy) - 1
        assert np.min(np.diff(dy[: k + 1])) > -0.02 and np.max(np.diff(dy[k:])) < 0.02


def test_goal_delta_y_rises_falls_and_rises_on_task2(demos):
    # task 2 goes below box A (goal_dy > 0), then above box B (goal_dy < 0), then back down to the goal
    for d in demos["task2"]:
        dy = d.samples["goal_dy"]
        k_max = int(np.argmax(dy))
        k_min = int(np.argmin(dy))
        assert 0 < k_max < k_min < len(dy) - 1
        assert dy[k_max] > 1.5 and dy[k_min] < -1.5 and abs(dy[-1]) < 0.15
        assert np.min(np.diff(dy[: k_max + 1])) > -0.02
        assert np.max(np.diff(dy[k_max : k_min + 1])) < 0.02
        assert np.min(np.diff(dy[k_min:])) > -0.02


def test_same_seed_same_demos_bit_for_bit(demos, maps):
    # demo 0 of a batch does not depend on the batch size or on earlier runs in the process
    again = record_demonstrations(maps["task1"], 1, seed=0)[0]
    first = demos["task1"][0]
    for name in first.samples:
        np.testing.assert_array_equal(again.samples[name], first.samples[name])
    for name in first.commands:
        np.testing.assert_array_equal(again.commands[name], first.commands[name])
    np.testing.assert_array_equal(again.start, first.start)
    assert again.info == first.info
    starts = np.array([d.start for d in demos["task1"]])
    assert len(np.unique(starts[:, 0])) == N_DEMOS


def test_failed_attempts_are_retried_with_the_next_start_and_counted(maps, monkeypatch):
    calls = []
    real = demonstrate.record_demonstration

    def flaky(world, start, **kw):
        calls.append(np.asarray(start).copy())
        if len(calls) == 1:
            raise DemonstrationError("simulated failure")
        return real(world, start, **kw)

    monkeypatch.setattr(demonstrate, "record_demonstration", flaky)
    out = record_demonstrations(maps["task1"], 1, seed=0)
    assert len(calls) == 2 and not np.array_equal(calls[0], calls[1])
    assert out[0].info["retries"] == 1 and out[0].info["failures"] == ["simulated failure"]
    np.testing.assert_array_equal(out[0].start, calls[1])


def test_a_run_that_touches_an_obstacle_is_refused(maps, tmp_path):
    m = maps["task1"]
    # plan on a map without the obstacle, drive in the real one: straight into the box
    blind = Costmap(dataclasses.replace(m, boxes=()))
    with World(m) as world, pytest.raises(DemonstrationError, match="touched an obstacle"):
        record_demonstration(world, [2.0, 3.0, 0.0], costmap=blind)


def test_a_run_out_of_time_is_refused(maps):
    m = dataclasses.replace(maps["task1"], time_limit=1.0)
    with World(m) as world, pytest.raises(DemonstrationError, match="time_limit"):
        record_demonstration(world, [1.0, 3.0, 0.0])


def test_recordings_save_and_load_as_demonstrations(demos, tmp_path):
    path = RawDemos([sim.from_recording(r) for r in demos["task2"]]).save(tmp_path / "demos.npz")
    for a, b in zip(RawDemos.load(path), demos["task2"]):
        for name, values in b.samples.items():
            np.testing.assert_array_equal(a[name], values)
        np.testing.assert_array_equal(a.streams["commands"].time, b.commands["t"])
        np.testing.assert_array_equal(a.streams["commands"]["omega"], b.commands["omega"])
        assert a.meta == {**b.info, "seed": b.seed, "map_name": b.map_name, "start": b.start.tolist()}


def test_demos_command_writes_demos_and_figure(tmp_path):
    summary = demos_command("task1", tmp_path / "out", n_demos=2, seed=3, n_heldout=0)
    assert summary["retries"] == 0 and summary["n"] == 2 and len(summary["demos"]) == 2
    loaded = RawDemos.load(tmp_path / "out" / "demos.npz")
    assert len(loaded) == 2 and loaded.meta["task"] == "task1" and loaded.meta["seed"] == 3
    assert loaded.layout == TURTLEBOT and loaded[1].meta["seed"] == 3
    png = (tmp_path / "out" / "demos.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["demos.npz", "demos.png"]


def test_draw_map_draws_every_box(maps):
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    from lfd.viz.demos import draw_map

    m = maps["task2"]
    ax = Figure().subplots()
    draw_map(ax, m)
    rects = [p for p in ax.patches if isinstance(p, Rectangle)]
    assert len(rects) == len(m.walls) + len(m.boxes) + 1  # + the start region
    assert ax.get_xlim() == (-m.wall_thickness, m.arena_size[0] + m.wall_thickness)
