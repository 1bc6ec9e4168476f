"""lfd.studies.lasa_benchmark: the swept error area against geometry, and every lfd method on a small synthetic
shape."""

import numpy as np
import pytest

from lfd.studies import lasa_benchmark as B


def test_swept_error_area_of_parallel_and_crossing_paths():
    t = np.linspace(0, 1, 11)
    demo = np.column_stack([3 * t, np.zeros_like(t)])
    # a copy shifted by 0.5 sweeps a 3 × 0.5 rectangle
    assert B.swept_error_area(demo + [0, 0.5], demo) == pytest.approx(1.5)
    assert B.swept_error_area(demo, demo) == 0.0
    # two segments crossing in an X enclose 0.5 (two triangles of 0.25); the step's two triangles count 1.0, an
    # upper bound, where the signed (shoelace) area of the crossed quadrilateral would cancel to 0
    a = np.array([[0.0, 0.0], [1.0, 1.0]])
    b = np.array([[0.0, 1.0], [1.0, 0.0]])
    assert B.swept_error_area(a, b) == pytest.approx(1.0)
    # in 3-D the same rectangle, tilted
    demo3 = np.column_stack([demo, np.zeros_like(t)])
    assert B.swept_error_area(demo3 + [0, 0.3, 0.4], demo3) == pytest.approx(1.5)
    with pytest.raises(ValueError, match="one shape"):
        B.swept_error_area(demo[:5], demo)


def synthetic_shape(n_demos=3, n=120):
    """A LASA-like pattern: arcs into the origin, slowing down at the end."""
    positions, velocities, times = [], [], []
    for k in range(n_demos):
        t = np.linspace(0, 2.0, n)
        s = 1 - (1 - t / 2.0) ** 2  # progress, zero speed at the end
        ang = (0.9 + 0.05 * k) * np.pi * (1 - s)
        p = np.column_stack([30 * (np.cos(ang) - 1) * (1 - s) + 0.0, 30 * np.sin(ang) * (1 - s)])
        positions.append(p)
        velocities.append(np.gradient(p, t, axis=0))
        times.append(t)
    return B.Shape("arcs", positions, velocities, times)


@pytest.mark.parametrize("method", ["time_gmr", "state_gmr", "seds", "lpv", "clf_dm"])
def test_each_method_runs_and_the_stable_ones_reach_the_target(method):
    shape = synthetic_shape()
    options = {"n_components": 3}
    if method in ("seds", "lpv"):
        options["max_iter"] = 100
    if method == "clf_dm":
        options.update(wsaqf={"max_iter": 100, "n_starts": 0})
    rep = B.fit_method(method, shape, **options)
    result = B.evaluate_shape(shape, rep, n_random=20)
    assert np.isfinite(result["swept_area"]) and result["position_rmse"] < shape.extent
    if method in ("seds", "lpv", "clf_dm"):
        assert result["demo_reach"] == 1.0 and result["random_reach"] == 1.0
    assert (rep.field is None) == (method == "time_gmr")


def test_unknown_method_and_summary():
    with pytest.raises(ValueError, match="unknown method"):
        B.fit_method("nope", synthetic_shape())
    rows = [
        {
            "shape": "a",
            "method": "m",
            "swept_area": 1.0,
            "position_rmse": 1.0,
            "dtw": 1.0,
            "velocity_rmse": 1.0,
            "demo_reach": 1.0,
            "random_reach": 1.0,
            "fit_time": 0.1,
        },
        {
            "shape": "Multi_Models_1",
            "method": "m",
            "swept_area": 9.0,
            "position_rmse": 1.0,
            "dtw": 1.0,
            "velocity_rmse": 1.0,
            "demo_reach": 0.0,
            "random_reach": 1.0,
            "fit_time": 0.1,
        },
    ]
    table = B.summary_table(rows, single_pattern_only=True)
    assert table["m"]["n_shapes"] == 1 and table["m"]["median_swept_area"] == 1.0
    assert B.summary_table(rows)["m"]["worst_shape"] == "Multi_Models_1"


def test_clf_dm_takes_the_evaluations_rule_and_its_rate_is_the_bound_over_the_workspace():
    """run_benchmark tells CLF-DM the evaluation's horizon, tolerance and workspace; its one rate is then λ_B of
    that box (lfd.models.clf), and its guaranteed time from every workspace corner is within the horizon."""
    from lfd.models.clf import box_corners

    shape = synthetic_shape()
    options = {"clf_dm": {"n_components": 3, "wsaqf": {"max_iter": 100, "n_starts": 0}}}
    rows, fitted = B.run_benchmark(
        [shape],
        ["clf_dm"],
        method_options=options,
        horizon=4.0,
        n_random=10,
        reach_tolerance=0.02,
        workspace_margin=0.2,
    )
    model = fitted[("arcs", "clf_dm")][0].model
    corners = box_corners(*B.workspace_box(shape, 0.2))
    assert np.all(corners.min(axis=0) < np.vstack(shape.positions).min(axis=0))
    radius = 0.99 * 0.02 * shape.extent
    assert (
        model.rate_
        == model.far_rate_
        == model.target_rate_
        == pytest.approx(model.rate_to_reach(corners, radius, 4.0 * shape.duration))
    )
    assert model.time_to_reach(corners, radius).max() == pytest.approx(4.0 * shape.duration)
    assert rows[0]["demo_reach"] == 1.0 and rows[0]["random_reach"] == 1.0
    # a longer horizon asks for a proportionally smaller rate
    longer = B.fit_method("clf_dm", shape, horizon=8.0, reach_tolerance=0.02, workspace_margin=0.2, **options["clf_dm"])
    assert longer.model.rate_ == pytest.approx(model.rate_ / 2)


def test_time_home_against_a_flow_with_a_known_arrival():
    """A reproduction that moves every start straight to the target at a constant fraction per second
    (x(t) = x₀ max(0, 1 − t/τ)) enters the ball of radius tol for good at t = τ(1 − tol/|x₀|); one that stops
    halfway is never home."""
    shape = synthetic_shape()
    tau = 1.5 * shape.duration

    def rollout(starts, duration, dt):
        t = np.arange(int(np.ceil(duration / dt)) + 1) * dt
        return np.asarray(starts)[None] * np.maximum(0.0, 1 - t / tau)[:, None, None]

    rep = B.Reproducer(rollout=rollout, velocity=lambda X, t: -X / tau, field=lambda X: -X / tau, fit_time=0.0)
    res = B.evaluate_shape(shape, rep, horizon=3.0, n_random=20, step=shape.duration / 2000)
    tol = B.REACH_TOLERANCE * shape.extent
    starts = np.array([p[0] for p in shape.positions])
    expected = tau * (1 - tol / np.linalg.norm(starts, axis=1)).max() / shape.duration
    assert res["demo_time_home"] == pytest.approx(expected, abs=1e-3) and res["demo_reach"] == 1.0
    assert 0 < res["random_time_home"] <= 1.5 and res["random_reach"] == 1.0
    stuck = B.Reproducer(
        rollout=lambda s, d, dt: np.repeat(0.5 * np.asarray(s)[None], int(np.ceil(d / dt)) + 1, 0),
        velocity=rep.velocity,
        field=None,
        fit_time=0.0,
    )
    assert B.evaluate_shape(shape, stuck, n_random=5)["random_time_home"] == np.inf


@pytest.mark.parametrize("name", ["Sshape", "NShape"])
def test_clf_dm_field_alone_decreases_v_under_plain_rk4(name):
    """Issue 21's headline: CLF-DM's corrected field, fitted to real LASA demonstrations with the benchmark's rule
    (its rate from the workspace bound) and integrated by the benchmark's plain RK4 at its step, with no
    projection, decreases V at every step from every start of a grid over the workspace box, and brings each
    home. Cheap: the 7 demonstrations at every 4th sample, one WSAQF start of 100 iterations."""
    full = B.lasa_shapes([name])[0]
    shape = B.Shape(
        name, [p[::4] for p in full.positions], [v[::4] for v in full.velocities], [t[::4] for t in full.times]
    )
    rep = B.fit_method("clf_dm", shape, wsaqf={"max_iter": 100, "n_starts": 0})
    model = rep.model
    lo, hi = B.workspace_box(shape)
    starts = np.stack(np.meshgrid(*(np.linspace(a, b, 5) for a, b in zip(lo, hi))), axis=-1).reshape(-1, 2)
    paths = B.integrate_field(rep.field, starts, B.HORIZON * shape.duration, 5.0 * full.dt)
    V = np.stack([model.lyapunov_(x) for x in paths])  # (n_steps + 1, 25)
    assert np.all(V[0] > 0) and np.all(np.isfinite(V))
    assert np.all(V[1:] < V[:-1]), "a plain RK4 step of the corrected field raised V"
    assert np.all(np.linalg.norm(paths[-1] - shape.target, axis=1) <= B.REACH_TOLERANCE * shape.extent)
