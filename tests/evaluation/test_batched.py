"""Batched closed-loop evaluation: many robots in one pybullet world give, start by start, the rollouts of one robot
at a time, bit for bit (outcome, time to goal, every trace value)."""

import numpy as np
import pytest
from helpers import Constant

from lfd.evaluation import conditions, rollout
from lfd.policies import registry
from lfd.world.maps import load_map


@pytest.fixture(scope="module")
def model(request):
    """The map of the test's ``model`` parameter (``indirect``) and a mixture fitted on five of its demos."""
    from lfd.data.sources import sim
    from lfd.pipeline.stages import fit_from_demos

    m = load_map(request.param)
    demos = sim.record(m, 5, 1)
    return m, fit_from_demos(demos, 6 if m.name == "task1" else 8, n_samples=60).mixture


def assert_same_rollouts(batched, single):
    assert len(batched) == len(single)
    for a, b in zip(batched, single):
        assert a.outcome == b.outcome
        np.testing.assert_array_equal(a.trace, b.trace)
        assert a.info == b.info
    assert rollout.summarize(batched) == rollout.summarize(single)


@pytest.fixture(scope="module")
def stable_model(model):
    from lfd.policies.stable import stable_from_mixture

    return stable_from_mixture(model[1], max_iter=60)


# task 1's box moves from 4 s on (task 2's from 19 s, past these runs' 8 s)
@pytest.mark.parametrize("model", ["task1"], indirect=True)
@pytest.mark.parametrize("condition", ["moving+noise"])
def test_batched_equals_one_at_a_time_for_the_stable_policy_that_knows_the_box(model, stable_model, condition):
    """Every policy under every condition is run batched against one robot at a time by
    test_conditions_at_once_equal_each_run_alone; this adds the stable policy given the map's moving box, with its
    per-robot memory (remembered scan points, last range), on a batch of a demo and a wide start, with the moving
    box and noise (the particle filters, the scan's noise) at once."""
    m, _ = model
    starts = np.vstack([conditions.sample_starts(m, 1, "demo", seed=3), conditions.sample_starts(m, 1, "wide", seed=4)])
    policy = registry.make_policy("stable", stable_model, m, moving_obstacle=m.moving_obstacle)
    assert hasattr(policy, "commands")
    # 8 s: past the moving box's start (4 s), not to the goal; every robot runs the whole batch long
    kw = dict(seed=5, condition=condition, reference=False, time_limit=8.0)
    _, batched = rollout.evaluate(m, policy, starts, **kw)
    _, single = rollout.evaluate(m, policy, starts, batch_size=1, **kw)
    assert_same_rollouts(batched, single)


def test_every_outcome_in_one_batch():
    """Robots that reach the goal, touch a wall or run out of time leave the batch at their own step; the others
    carry on as if alone (also for a policy without a batched ``commands``)."""
    m = load_map("task1")
    near_goal = [m.goal[0] - 0.2, m.goal[1], 0.0]  # 0.2 m behind the goal, driving at it
    at_wall = [0.4, 3.0, np.pi]  # facing the left wall
    free = [1.0, 4.5, np.pi / 2]  # driving up the open side
    starts = np.array([near_goal, at_wall, free])
    kw = dict(condition="static", reference=False, time_limit=3.0)
    _, batched = rollout.evaluate(m, Constant(0.3, 0.0), starts, **kw)
    _, single = rollout.evaluate(m, Constant(0.3, 0.0), starts, batch_size=1, **kw)
    assert [r.outcome for r in batched] == ["goal", "contact", "timeout"]
    assert_same_rollouts(batched, single)
    lengths = [len(r.trace) for r in batched]
    assert lengths[0] < lengths[1] < lengths[2] == 61  # 3 s at 20 Hz, plus the final row
    assert all(r.trace[-1, 7] == 0.0 for r in batched)  # every run ends at rest in its trace


# every policy once, on both maps between them (the stable one, with the most per-robot memory, on task 1, whose
# box moves within the runs)
@pytest.mark.parametrize(
    "model, kind", [("task2", "time"), ("task1", "state"), ("task1", "stable")], indirect=["model"]
)
def test_conditions_at_once_equal_each_run_alone(model, kind, request):
    """evaluate_conditions puts the static and noise runs in one world and the moving-box runs in another, one
    policy call per period for all: every rollout is the one its own run gives, one robot at a time. The runs
    cover every condition (:data:`names.CONDITIONS`) and both regions, so this is also ``evaluate``'s batch
    (one run: ``evaluate_conditions`` of it) against one robot at a time for every policy and condition; the
    noise run has two starts, whose noise streams are (seed, 0) and (seed, 1) of their own run."""
    m, mixture = model
    source = request.getfixturevalue("stable_model") if kind == "stable" else mixture
    policy = registry.make_policy(kind, source, m)
    demo, wide = conditions.sample_starts(m, 2, "demo", seed=3), conditions.sample_starts(m, 1, "wide", seed=4)
    runs = [("static", demo[:1]), ("noise", demo), ("moving", wide), ("moving+noise", demo[1:])]
    # 8 s: task 1's box moves from 4 s on and is tracked
    kw = dict(seed=5, reference=False, time_limit=8.0)
    together = rollout.evaluate_conditions(m, policy, runs, **kw)
    assert len(together) == len(runs)
    for (condition, starts), (summary, rollouts) in zip(runs, together):
        alone_summary, alone = rollout.evaluate(m, policy, starts, condition=condition, batch_size=1, **kw)
        assert_same_rollouts(rollouts, alone)
        assert summary == alone_summary
    # the noise runs did get noise and dead reckoning: their estimate leaves the true pose
    est = together[1][1][0].trace
    assert np.abs(est[:, 4:7] - est[:, 1:4]).max() > 1e-3
    np.testing.assert_array_equal(together[0][1][0].trace[:, 4:7], together[0][1][0].trace[:, 1:4])


@pytest.mark.parametrize("model", ["task1"], indirect=True)
def test_closed_loop_runs_the_plan_as_its_runs_alone(model):
    """pipeline.closed_loop evaluates a whole plan at once; each (condition, region) as evaluate alone."""
    from lfd import pipeline

    m, mixture = model
    plan = [("static", "demo", 2), ("moving", "demo", 1), ("noise", "demo", 2)]
    results = pipeline.closed_loop(m, mixture, plan, policy="time", seed=2, time_limit=8.0)
    assert list(results) == [(c, r) for c, r, _ in plan]
    policy = registry.make_policy("time", mixture, m)
    for condition, region, n in plan:
        starts = conditions.sample_starts(m, n, region, seed=pipeline.start_seed(2, region))
        summary, alone = rollout.evaluate(m, policy, starts, seed=2, condition=condition, time_limit=8.0)
        assert_same_rollouts(results[condition, region][1], alone)
        assert results[condition, region][0] == summary


@pytest.mark.parametrize("model", ["task1"], indirect=True)
def test_policies_sharing_the_simulations_drive_as_alone(model):
    """pipeline.closed_loops runs several policies' robots in the same worlds, closed_loop_models several
    mixtures', evaluate_starts_of several policies' chosen starts: each policy's rollouts are those it gives
    alone (its robots numbered as alone, their own noise streams)."""
    from lfd import pipeline

    m, mixture = model
    plan = [("static", "demo", 1), ("moving+noise", "demo", 1)]
    kw = dict(seed=2, time_limit=2.0)
    together = pipeline.closed_loops(m, mixture, plan, policies=["time", "state"], **kw)
    assert list(together) == ["time", "state"]
    for policy in ("time", "state"):
        alone = pipeline.closed_loop(m, mixture, plan, policy=policy, **kw)
        for key in alone:
            assert_same_rollouts(together[policy][key][1], alone[key][1])
    (first, second) = pipeline.closed_loop_models(m, [mixture, mixture], plan, **kw)
    for key in first:
        assert_same_rollouts(first[key][1], together["time"][key][1])
        assert_same_rollouts(second[key][1], together["time"][key][1])
    starts = conditions.sample_starts(m, 3, "wide", seed=1)
    time_policy, state_policy = (registry.make_policy(p, mixture, m) for p in ("time", "state"))
    jobs = [(time_policy, starts[:2], [4, 0]), (state_policy, starts[1:], [0, 7])]
    for (policy, st, idx), runs in zip(jobs, rollout.evaluate_starts_of(m, jobs, seed=3, time_limit=2.0)):
        assert_same_rollouts(runs, rollout.evaluate_starts(m, policy, st, idx, seed=3, time_limit=2.0))
