"""lfd.models.clf (CLF-DM): the WSAQF's guarantee for any parameters and on fitted ones, an oracle for its fit,
the minimal correction, V̇ ≤ −λV on grids and random points of fitted models, convergence within the bound."""

import copy

import numpy as np
import pytest
from helpers import curved_demos
from scipy.optimize import approx_fprime

from lfd.models.clf import CLFDM, WSAQF, CLFDMError, box_corners


def random_wsaqf(rng, d=2, L=3):
    w = WSAQF(L)
    theta = rng.normal(size=d * (d + 1) // 2 + L * (d * (d + 1) // 2 + d))
    w.P0_, w.P_, w.centers_ = w._unpack(theta, d)
    w.target_, w.scale_ = rng.normal(size=d), 2.0
    return w


@pytest.mark.parametrize("d", [2, 3])
def test_any_wsaqf_is_positive_definite_with_no_stationary_point_but_the_target(d):
    """The docstring's two properties hold for every parameter vector: V ≥ λ_min(P₀)|e|² and
    eᵀ∇V ≥ 2 λ_min(P₀)|e|² (in scaled units); and ∇V is V's gradient."""
    rng = np.random.default_rng(d)
    for _ in range(20):
        w = random_wsaqf(rng, d)
        X = w.target_ + rng.normal(scale=3.0, size=(500, d))
        V, G = w.value_and_gradient(X)
        e = (X - w.target_) / w.scale_
        lam = np.linalg.eigvalsh(w.P0_)[0]
        assert lam > 0 and min(c["slack"] for c in w.constraints().values()) >= 0
        assert np.all(lam * np.sum(e * e, axis=1) * (1 - 1e-12) <= V)
        assert np.all(np.sum(e * G * w.scale_, axis=1) >= 2 * lam * np.sum(e * e, axis=1) * (1 - 1e-9))
        assert w(w.target_[None])[0] == 0.0
        for x in X[:5]:
            num = approx_fprime(x, lambda p: w(p[None])[0], 1e-7)
            np.testing.assert_allclose(w.value_and_gradient(x[None])[1][0], num, rtol=1e-4, atol=1e-6)


def test_wsaqf_oracle_recovers_the_quadratic_of_a_gradient_flow():
    """Demonstrations of ẋ = −P* x descend V* = xᵀP*x steepest: with L = 0 the fit's P₀ is P* (unit trace)."""
    P_true = np.array([[3.0, 1.0], [1.0, 1.0]])
    rng = np.random.default_rng(0)
    X = rng.uniform(-2, 2, (300, 2))
    w = WSAQF(0, p_floor=1e-3, reward=0.5).fit(X, -X @ P_true)
    np.testing.assert_allclose(w.P0_, P_true / np.trace(P_true), atol=2e-3)
    assert w.violations_ == 0.0


@pytest.fixture(scope="module")
def fitted():
    X, V, starts = curved_demos(n_demos=4, n=120)
    return CLFDM(5, n_asymmetric=2, wsaqf={"max_iter": 150, "n_starts": 1}).fit(X, V), X, V, starts


def test_fitted_clf_dm_decreases_v_at_its_rate_everywhere(fitted):
    model, X, V, _ = fitted
    w = model.lyapunov_
    assert min(c["slack"] for c in w.constraints().values()) >= 0
    assert w.violations_ < 0.1  # V is shaped to the demonstrations: almost all descend it
    g = np.linspace(-6, 6, 121)
    grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    rng = np.random.default_rng(3)
    pts = np.vstack([grid, rng.normal(scale=0.05, size=(500, 2)), rng.uniform(-100, 100, (500, 2))])
    pts = pts[np.linalg.norm(pts, axis=1) > 1e-9]
    vdot = model.lyapunov_derivative(pts)
    assert np.all(vdot < 0)
    assert np.all(vdot <= -model.rate_ * w(pts) * (1 - 1e-9) + 1e-12)
    # a rate that varies over the state: V̇ ≤ −λ(x)V with λ(x) between its values, λ_target at the target,
    # λ along the data, λ_far far from it
    varied = copy.copy(model)
    varied.target_rate_, varied.far_rate_ = 4 * model.rate_, 2 * model.rate_
    lam = varied.rate_at(pts)
    assert np.all((lam >= model.rate_ * (1 - 1e-12)) & (lam <= 4 * model.rate_ * (1 + 1e-12)))
    far, at_target = varied.rate_at([[1e3, 1e3], [1e-9, 0.0]])
    assert far == pytest.approx(2 * model.rate_) and 0.95 * 4 * model.rate_ < at_target <= 4 * model.rate_
    assert np.median(varied.rate_at(X[np.linalg.norm(X, axis=1) > 2])) < 1.3 * model.rate_  # far rate: 2x
    assert np.all(varied.lyapunov_derivative(pts) <= -lam * w(pts) * (1 - 1e-9) + 1e-12)
    assert varied.min_rate_ == model.rate_


def test_correction_is_minimal(fitted):
    """Where the GMR already descends V fast enough it is used unchanged; elsewhere only its component along ∇V
    changes, to V̇ = −λV exactly."""
    model, X, _, _ = fitted
    rng = np.random.default_rng(4)
    pts = rng.uniform(-6, 6, (2000, 2))
    f, fc = model.unconstrained(pts), model.predict(pts)
    V, G = model.lyapunov_.value_and_gradient(pts)
    ok = np.sum(G * f, axis=1) <= -model.rate_ * V
    assert ok.any() and (~ok).any()
    np.testing.assert_array_equal(fc[ok], f[ok])
    delta = fc[~ok] - f[~ok]
    cross = delta[:, 0] * G[~ok, 1] - delta[:, 1] * G[~ok, 0]
    np.testing.assert_allclose(cross, 0, atol=1e-9 * np.abs(delta).max() * np.abs(G).max())
    np.testing.assert_allclose(np.sum(G[~ok] * fc[~ok], axis=1), -model.rate_ * V[~ok], rtol=1e-9)
    # on the demonstrations the correction is small: the learned V agrees with them
    on = np.linalg.norm(model.predict(X) - model.unconstrained(X), axis=1)
    assert np.median(on) < 0.05 * np.median(np.linalg.norm(model.unconstrained(X), axis=1))


def test_random_starts_converge_within_the_guaranteed_time(fitted):
    """CLFDM.integrate (RK4 held to V) from the demonstration starts and random ones: within the guaranteed time
    every trajectory is inside the radius, and V never rises along any of them."""
    model, _, _, starts = fitted
    rng = np.random.default_rng(5)
    x0 = np.vstack([starts, rng.uniform(-6, 6, (16, 2))])
    radius = 0.03
    T = float(model.time_to_reach(x0, radius).max())
    assert 0 < T < 200
    traj = model.integrate(x0, T, 0.05)
    assert np.all(np.linalg.norm(traj[-1], axis=1) <= radius)
    V = np.stack([model.lyapunov_(x) for x in traj])
    assert np.all(np.diff(V, axis=0) <= 1e-15)


def test_the_bound_over_a_box_brings_every_start_home_by_its_time(fitted):
    """The closed-form rate for a box (λ_B of the docstring): V's largest value over a dense grid of the box is at
    a corner (convexity), c₁|e|² ≤ V there, and with that one rate every trajectory of integrate, from the grid's
    worst-case start and from a coarser grid, keeps V(x_k) ≤ V(x₀)e^{−λkh} and is inside the ball by T."""
    model, X, _, _ = fitted
    model = copy.copy(model)
    lo, hi = X.min(axis=0) - 1.0, X.max(axis=0) + 1.0
    radius, T, dt = 0.05, 8.0, 0.1
    corners = box_corners(lo, hi)
    assert corners.shape == (4, 2) and {tuple(c) for c in corners} == {
        (a, b) for a in (lo[0], hi[0]) for b in (lo[1], hi[1])
    }
    rate = model.rate_to_reach(corners, radius, T)
    model.set_rate(rate)
    assert model.min_rate_ == rate > 0
    g = [np.linspace(a, b, 81) for a, b in zip(lo, hi)]
    grid = np.stack(np.meshgrid(*g), -1).reshape(-1, 2)
    V = model.lyapunov_(grid)
    assert V.max() <= model.lyapunov_(corners).max() * (1 + 1e-12)
    c1 = np.linalg.eigvalsh(model.lyapunov_.P0_)[0] / model.lyapunov_.scale_**2
    assert np.all(c1 * np.sum((grid - model.target_) ** 2, axis=1) <= V * (1 + 1e-12))
    worst = grid[np.argmax(V)]
    assert model.time_to_reach(worst[None], radius)[0] == pytest.approx(T)  # its time is the bound's
    starts = np.vstack([worst, grid.reshape(81, 81, 2)[::10, ::10].reshape(-1, 2)])
    traj = model.integrate(starts, T, dt)
    steps = np.arange(len(traj)) * dt
    Vt = np.stack([model.lyapunov_(x) for x in traj])
    assert np.all(Vt <= Vt[0] * np.exp(-rate * steps)[:, None] * (1 + 1e-12))
    dist = np.linalg.norm(traj - model.target_, axis=2)
    assert np.all(dist[steps >= T] < radius)
    # the rate is the least that guarantees the worst start: at a quarter of it, its guaranteed time exceeds T
    slow = copy.copy(model).set_rate(rate / 4)
    assert slow.time_to_reach(worst[None], radius)[0] > T


def test_a_step_that_raises_v_is_pulled_back_onto_the_guaranteed_level(fitted):
    model, _, _, _ = fitted
    rng = np.random.default_rng(6)
    X = rng.uniform(-6, 6, (50, 2))
    level = 0.3 * model.lyapunov_(X)
    Y = model._onto_level(X, level)
    np.testing.assert_allclose(model.lyapunov_(Y), level, rtol=1e-9)
    # on the ray from the target, between it and the point
    c = np.sum(Y * X, axis=1) / np.sum(X * X, axis=1)
    np.testing.assert_allclose(Y, c[:, None] * X, atol=1e-12)
    assert np.all((c > 0) & (c < 1))


def test_bad_input_is_named():
    with pytest.raises(CLFDMError, match="not fitted"):
        CLFDM().predict(np.zeros((1, 2)))
    with pytest.raises(CLFDMError, match="velocities"):
        CLFDM().fit(np.zeros((5, 2)), np.zeros((4, 2)))
    with pytest.raises(CLFDMError, match="rate"):
        CLFDM(rate=-1.0).fit(np.ones((5, 2)), np.ones((5, 2)))
    X, V, _ = curved_demos(n_demos=2, n=30)
    with pytest.raises(CLFDMError, match="far_rate"):
        CLFDM(3, far_rate=0.0, wsaqf={"max_iter": 5, "n_starts": 0}).fit(X, V)
    with pytest.raises(CLFDMError, match="p_floor"):
        WSAQF(p_floor=0.0).fit(np.ones((5, 2)), np.ones((5, 2)))
