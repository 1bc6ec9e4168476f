"""Success maps over the free space: the grid's starts, its file, its cells, and its agreement with the published
50-start figures on the demonstrations' start region."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from lfd.evaluation import rollout
from lfd.evaluation.grid import NOT_RUN, OUTCOMES, GridResult, evaluate_grid, free_space_grid
from lfd.io import LfdFileError
from lfd.policies.base import Policy
from lfd.world.maps import load_map

ROOT = Path(__file__).resolve().parents[2]


class GoTo(Policy):
    """Turns toward the goal and drives at it: robots with a clear line reach it, those behind the box touch it,
    and those left of x = 1 m stand still until the time is up."""

    def __init__(self, goal):
        self.goal = np.asarray(goal, dtype=float)
        self.reset()

    def commands(self, observation):
        x, y, theta = observation.odometry[:, :3].T
        err = np.angle(np.exp(1j * (np.arctan2(self.goal[1] - y, self.goal[0] - x) - theta)))
        v = np.where((np.abs(err) < 0.3) & (x > 1.0), 0.5, 0.0)
        return v, np.where(x > 1.0, np.clip(3.0 * err, -2.0, 2.0), 0.0)


def test_the_grid_covers_the_free_space_and_numbers_its_starts():
    m = load_map("task1")
    grid = free_space_grid(m, 0.5, 4)
    centres = grid.centres
    assert np.all(m.clearance(centres) > m.robot.radius)
    # every cell centre of the arena where the robot fits is in, on the 0.5 m lattice from (0.25, 0.25)
    all_centres, _, _ = m.grid_centres(0.5)
    assert len(grid.cells) == np.count_nonzero(m.clearance(all_centres) > m.robot.radius) < 144
    np.testing.assert_allclose(grid.headings, [-math.pi, -math.pi / 2, 0.0, math.pi / 2])
    starts = grid.starts()
    assert starts.shape == (grid.n_starts, 3) == (4 * len(grid.cells), 3)
    np.testing.assert_array_equal(starts[9], [*centres[2], grid.headings[1]])  # start i: cell i // H, heading i % H
    np.testing.assert_array_equal(grid.starts([9, 2]), starts[[9, 2]])
    region = free_space_grid(m, 0.5, [0.0], region=m.start_region)
    assert region.n_starts == 16 and np.all(m.start_region.contains(region.centres))
    for bad in (0.0, float("nan"), 7.0):
        with pytest.raises(ValueError, match="grid spacing"):
            free_space_grid(m, bad, 4)
    with pytest.raises(ValueError, match="headings"):
        free_space_grid(m, 0.5, 0)


def test_cells_and_the_file_round_trip(tmp_path):
    """Per cell the success share, outcome mix, time to goal and clearance as the
    runs have them; the moving box's start footprint is not run; the file reads back the same, refuses pickles
    and broken fields."""
    m = load_map("task1")
    grid = free_space_grid(m, 1.0, 2)
    policies = {"ahead": lambda condition: GoTo(m.goal)}
    result = evaluate_grid(m, policies, grid, conditions=("static", "moving"), chunk_size=7, time_limit=6.0)
    static = result.runs["ahead", "static"]["outcome"]
    # the same as one evaluate call over all starts
    _, alone = rollout.evaluate(m, GoTo(m.goal), grid.starts(), reference=False, time_limit=6.0)
    np.testing.assert_array_equal(static, [OUTCOMES.index(r.outcome) for r in alone])
    np.testing.assert_array_equal(result.runs["ahead", "static"]["time_to_goal"], [r.time_to_goal for r in alone])
    assert set(static.tolist()) == {0, 1, 2}
    moving = result.runs["ahead", "moving"]["outcome"]
    box = m.moving_obstacle.box_at(0.0)
    blocked = np.repeat(m.clearance(grid.centres, boxes=m.boxes + (box,)) <= m.robot.radius, 2)
    assert blocked.any() and np.array_equal(moving == NOT_RUN, blocked)
    success = result.cell_map("ahead", "static")
    assert success.shape == grid.shape and np.isnan(success).sum() == 36 - len(grid.cells)
    cell = result.cell_of(grid.centres[5])
    iy, ix = grid.cells[cell]
    assert success[iy, ix] == np.mean(static[2 * cell : 2 * cell + 2] == 0)
    assert result.success_share("ahead") == np.mean(static == 0)
    assert result.summary()["ahead/moving"]["starts"] == np.count_nonzero(~blocked)

    result.extra["start_region"] = np.array([0.5, 2.5, 2.0, 4.0])
    path = result.save(tmp_path / "grid.npz")
    back = GridResult.load(path)
    assert back.map_name == "task1" and list(back.runs) == list(result.runs)
    for key, run in result.runs.items():
        for name, values in run.items():
            np.testing.assert_array_equal(back.runs[key][name], values)
    contact = result.cell_map("ahead", "moving", "contact")
    np.testing.assert_array_equal(back.cell_map("ahead", "moving", "contact"), contact)
    np.testing.assert_array_equal(back.extra["start_region"], result.extra["start_region"])

    with np.load(path, allow_pickle=False) as f:
        arrays = dict(f)
    broken = {**arrays, "run0_outcome": arrays["run0_outcome"][:-1]}
    np.savez(tmp_path / "short.npz", **broken)
    with pytest.raises(LfdFileError, match="run0_outcome"):
        GridResult.load(tmp_path / "short.npz")
    np.savez(tmp_path / "pickle.npz", **{**arrays, "cells": np.array([object()], dtype=object)})
    with pytest.raises(LfdFileError):
        GridResult.load(tmp_path / "pickle.npz")


def test_on_the_start_region_the_grid_agrees_with_the_published_50_start_figures():
    """The published run task1-K6-s0's model, rebuilt by the stages its notebooks call (EM's log-likelihood and BIC
    are its published ones bit for bit, which proves it is that model; tests/sweep/test_published_results.py
    proves its published 50 demo-region starts are what the code gives); its grid over the demonstrations' start
    region, at the headings of those starts (within 45 degrees of +x), succeeds as often as the published 50
    starts, within sampling error (a two-proportion test at the 0.1 % level), for every policy. The grid is as
    coarse as keeps it the size of the 50-start sample: 0.5 m cells, 16 of them, 3 headings each."""
    from lfd import pipeline
    from lfd.data import RawDemos
    from lfd.pipeline.grid import success_grid

    with open(ROOT / "docs" / "results" / "runs.csv", newline="") as fh:
        published = {r["name"]: r for r in csv.DictReader(fh)}["task1-K6-s0"]
    m = load_map("task1")
    train, _ = pipeline.record_demos(m, n_demos=10, seed=0, n_heldout=3)
    # n_folds only scores K; the model is EM's on all demonstrations, the same whatever the folds
    fitted = pipeline.fit(pipeline.preprocess(RawDemos(train)), n_components=6, n_folds=2, seed=0)
    assert fitted.estimator.log_likelihood_ == float(published["03_gmm_encoding.log_likelihood"])
    assert fitted.estimator.bic_ == float(published["03_gmm_encoding.bic"])
    headings = np.array([-math.pi / 4, 0.0, math.pi / 4])
    grid = success_grid(
        m, fitted.mixture, spacing=0.5, headings=headings, region=m.start_region, reference=False, seed=0
    )
    n_grid = grid.grid.n_starts
    assert n_grid == 16 * 3
    for policy in ("time", "state", "stable"):
        static = f"06_generalization.policies.{policy}.conditions.static/demo."
        assert float(published[static + "n"]) == 50, policy
        p50, p_grid = float(published[static + "success_rate"]), grid.success_share(policy)
        pooled = (50 * p50 + n_grid * p_grid) / (50 + n_grid)
        sd = math.sqrt(pooled * (1 - pooled) * (1 / 50 + 1 / n_grid))
        assert abs(p_grid - p50) <= 3.29 * sd, (policy, p50, p_grid)
