"""Closed loop in pybullet and the paper's reference check, on a small model fitted to simulator demonstrations."""

import json

import numpy as np
import pytest
from helpers import Constant

from lfd.cli import pipeline as cli_pipeline
from lfd.evaluation import conditions, control_check, rollout
from lfd.io import read_npz
from lfd.policies import registry
from lfd.world.maps import load_map


@pytest.fixture(scope="module")
def task1():
    from lfd.data.sources import sim
    from lfd.pipeline.stages import fit_from_demos

    m = load_map("task1")
    demos = sim.record(m, 6, 0)
    return m, demos, fit_from_demos(demos, 5).mixture


@pytest.mark.parametrize("kind", ["time", "state"])
def test_rollout_from_a_demo_start_reaches_the_goal(task1, kind):
    m, demos, mixture = task1
    policy = registry.make_policy(kind, mixture, m)
    start = demos[1].meta["start"]
    r = rollout.run_rollout(m, policy, start, seed=0)
    assert r.success and r.outcome == "goal"
    assert np.hypot(*(r.trace[-1, 1:3] - m.goal)) <= m.goal_tolerance
    assert r.min_clearance > 0.05
    assert 0 < r.time_to_goal < m.time_limit
    # The demonstrator's planned path from the same start is the yardstick; the learned one is about as long.
    assert 0.8 < r.relative_path_length < 1.3
    # Trace: commands within the robot's limits, time increasing by the command period.
    v, w = r.column("v_cmd"), r.column("omega_cmd")
    assert np.all((v >= 0) & (v <= m.robot.v_max)) and np.all(np.abs(w) <= m.robot.omega_max)
    np.testing.assert_allclose(np.diff(r.column("t")), 1 / m.command_rate, atol=1e-9)


def test_impossible_starts_are_clear_errors(task1):
    m, _, mixture = task1
    policy = registry.make_policy("time", mixture, m)
    with pytest.raises(ValueError, match="inside an obstacle"):
        rollout.run_rollout(m, policy, [3.2, 3.0, 0.0])
    with pytest.raises(ValueError, match="outside the arena"):
        rollout.run_rollout(m, policy, [-1.0, 3.0, 0.0])
    with pytest.raises(ValueError, match="outside the arena"):
        rollout.run_rollout(m, policy, [0.1, 3.0, 0.0])  # the base would overlap the wall
    with pytest.raises(ValueError, match="unknown condition"):
        rollout.evaluate(m, policy, np.array([[1.0, 3.0, 0.0]]), condition="windy")
    with pytest.raises(ValueError, match="unknown start region"):
        conditions.sample_starts(m, 3, "everywhere")


def test_start_sampling():
    m = load_map("task1")
    demo = conditions.sample_starts(m, 40, "demo", seed=5)
    sr = m.start_region
    assert demo.shape == (40, 3) and np.all(sr.contains(demo[:, :2]))
    assert np.all(np.abs(demo[:, 2]) <= conditions.START_HEADING)
    np.testing.assert_array_equal(demo, conditions.sample_starts(m, 40, "demo", seed=5))
    wide = conditions.sample_starts(m, 200, "wide", seed=5)
    assert not np.any(sr.contains(wide[:, :2]))
    assert np.all(m.clearance(wide[:, :2]) > m.robot.radius + conditions.START_MARGIN)
    assert wide[:, 0].min() >= sr.xmin - conditions.WIDE_MARGIN and wide[:, 0].max() <= sr.xmax + conditions.WIDE_MARGIN
    assert wide[:, 1].min() >= sr.ymin - conditions.WIDE_MARGIN and wide[:, 1].max() <= sr.ymax + conditions.WIDE_MARGIN


def test_moving_box_contact_is_a_collision():
    """A robot standing in the box's way is hit: contact with the moving box ends the rollout as a collision."""
    m = load_map("task1")
    mo = m.moving_obstacle
    x = mo.start[0]
    y = mo.start[1] + mo.velocity[1] * 2.0 + mo.size[1] / 2 + m.robot.radius + 0.3  # reached ~3 s after t_start
    r = rollout.run_rollout(m, Constant(), [x, y, 0.0], moving_obstacle=True, time_limit=12.0, reference=False)
    assert r.outcome == "contact" and not r.success
    assert mo.t_start < r.trace[-1, 0] < mo.t_end
    still = rollout.run_rollout(m, Constant(), [x, y, 0.0], time_limit=3.0, reference=False)
    assert still.outcome == "timeout"


def test_noisy_odometry_drives_the_pose_estimate_off():
    m = load_map("task1")
    clean = rollout.run_rollout(m, Constant(0.3, 0.2), [1.0, 3.0, 0.0], time_limit=4.0, reference=False)
    np.testing.assert_allclose(clean.trace[:, 4:6], clean.trace[:, 1:3])
    noisy = rollout.run_rollout(
        m,
        Constant(0.3, 0.2),
        [1.0, 3.0, 0.0],
        time_limit=4.0,
        reference=False,
        odometry_noise=0.05,
        depth_noise=0.05,
        seed=1,
    )
    drift = np.hypot(*(noisy.trace[-1, 4:6] - noisy.trace[-1, 1:3]))
    assert 1e-3 < drift < 0.5


def test_same_seed_same_summary(task1):
    m, _, mixture = task1
    policy = registry.make_policy("time", mixture, m)
    starts = conditions.sample_starts(m, 2, "demo", seed=11)
    # 6 s: a third of the way, the particle filters and the noise well under way
    a, _ = rollout.evaluate(m, policy, starts, seed=3, condition="noise", reference=False, time_limit=6.0)
    b, _ = rollout.evaluate(m, policy, starts, seed=3, condition="noise", reference=False, time_limit=6.0)
    assert a == b


def test_rollout_command_json_and_traces(task1, tmp_path):
    m, _, mixture = task1
    model = mixture.save(tmp_path / "model.npz")
    traces = tmp_path / "traces.npz"
    summary = cli_pipeline.rollout_command(
        "task1",
        str(model),
        n_starts=1,
        seed=0,
        policy="both",
        conditions=["static"],
        regions=["demo"],
        traces_out=str(traces),
    )
    json.dumps(summary)
    for kind in ("time", "state"):
        s = summary["results"][kind]["static"]["demo"]
        assert s["n"] == 1 and 0 <= s["success_rate"] <= 1
        assert {"collisions", "timeouts", "min_clearance", "relative_path_length", "time_to_goal"} <= set(s)
    arrays, meta = read_npz(traces, "lfd.traces/1")
    assert meta["trace_fields"][1:] == list(rollout.TRACE_FIELDS)
    assert arrays["time__static__demo__trace"].shape[1] == len(rollout.TRACE_FIELDS) + 1


def test_rollout_grid_command_and_the_paths_of_a_cell(task1, tmp_path, capsys):
    """lfd rollout --grid writes the map's file, figure and recording; lfd view --cell runs one cell's rollouts
    again into the folder's recordings, ending as the map has them."""
    from lfd.cli.main import main
    from lfd.evaluation.grid import OUTCOMES, GridResult
    from lfd.viz import viewer

    m, demos, mixture = task1
    model = mixture.save(tmp_path / "model.npz")
    argv = ["rollout", "--task", "task1", "--model", str(model), "--grid", "2.0", "--headings", "1"]
    assert main(argv + ["--policy", "time", "--out", str(tmp_path / "maps" / "grid.npz")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["grid"] == {"spacing": 2.0, "headings": 1, "cells": 6, "starts": 6}
    assert set(summary["results"]) == {"time/static", "demonstrator/static"}
    result = GridResult.load(tmp_path / "maps" / "grid.npz")
    assert result.meta["model"] == str(model.resolve()) and (tmp_path / "maps" / "grid.png").is_file()
    assert result.meta["map_source"] == "task1"  # the project's map by name: the folder reads in any clone
    assert summary["results"]["time/static"]["success_share"] == result.success_share("time")
    contents = viewer.read_recording(tmp_path / "maps")
    assert {"world/grid/time/static", "world/grid/demonstrator/static"} <= set(contents.entities)

    x, y = result.grid.centres[3]
    assert main(["view", str(tmp_path / "maps"), "--cell", str(x + 0.4), str(y - 0.3), "--print-only"]) == 0
    assert "grid_cell.rrd" in capsys.readouterr().out
    contents = viewer.read_recording(tmp_path / "maps" / "recordings" / "grid_cell.rrd")
    ix, iy = result.grid.cells[3][::-1]
    ended = {
        e.split("/")[-2]
        for e in contents.entities
        if e.startswith(f"world/rollouts/grid/time/static/cell_{ix}_{iy}/") and e.endswith("/paths")
    }
    assert ended == {OUTCOMES[k] for k in result.runs["time", "static"]["outcome"][3:4]}
    assert contents.names == viewer.read_recording(tmp_path / "maps" / "recordings" / "grid.rrd").names


def test_reference_check_reproduces_the_recorded_controls(task1):
    """Paper §5.2: controls computed for a demonstration correlate with the recorded ones after DTW.

    Threshold 0.8: the law drives a unicycle along the same path at the same speed, so after alignment the speed
    and turn-rate profiles should agree up to the start transient and the difference between the
    demonstrator's pure pursuit and our heading gain (over 20 simulator demos of both tasks the lowest
    correlations seen were 0.89 for v and 0.92 for ω). A law that ignores the velocity target or turns the
    wrong way falls far below (checked here against the controls of another demo, played backward).
    """
    m, demos, mixture = task1
    res, arr = control_check.reference_check(demos[1], mixture, m.goal)
    assert res["corr_v"] > 0.8 and res["corr_omega"] > 0.8
    assert res["path_rmse"] < 0.25 and res["path_shape_rmse"] < 0.2
    assert res["n_computed"] == pytest.approx(2 * res["n_recorded"], abs=3)  # 20 Hz against 10 Hz
    from lfd import metrics

    wrong = arr["omega_rec"][::-1]
    _, path = metrics.dtw(arr["omega_cmd"], wrong)
    assert metrics.aligned_correlation(arr["omega_cmd"], wrong, path)[0] < res["corr_omega"] - 0.2


def test_control_figures_build(task1):
    from lfd.viz import control as figures_control

    m, demos, mixture = task1
    res, arr = control_check.reference_check(demos[1], mixture, m.goal)
    assert len(figures_control.controls_figure(res, arr).axes) == 4
    assert len(figures_control.integrated_path_figure(m, res, arr).axes) == 1
    r = rollout.run_rollout(m, Constant(0.3, 0.0), [1.0, 3.0, 0.0], time_limit=1.0, reference=False)
    fig = figures_control.closed_loop_figure(m, {"static, demo": [r], "moving, demo": [r]})
    assert len(fig.axes) == 2 and "0% of 1" in fig.axes[0].get_title()
