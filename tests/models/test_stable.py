"""lfd.models.stable: the stability guarantee on fitted models, an oracle for the constrained fit, gradients, io."""

import numpy as np
import pytest
from helpers import curved_demos
from scipy.optimize import approx_fprime
from scipy.special import logsumexp

from lfd.io import LfdFileError
from lfd.models import stable as S
from lfd.models.stable import StableDS, StableDSError, project_lyapunov, symmetric_max_eigenvalue


def test_projection_is_feasible_and_nearest():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(4, 3, 3))
    eps = 0.2
    Ap = project_lyapunov(A, eps)
    assert np.all(symmetric_max_eigenvalue(Ap)[0] <= -eps + 1e-12)
    # the skew part is untouched; a feasible matrix is its own projection
    np.testing.assert_allclose(Ap - Ap.transpose(0, 2, 1), A - A.transpose(0, 2, 1), atol=1e-12)
    np.testing.assert_allclose(project_lyapunov(Ap, eps), Ap, atol=1e-12)
    # nearest: no random feasible perturbation of the projection is closer to A
    for _ in range(200):
        B = project_lyapunov(Ap + 0.3 * rng.normal(size=Ap.shape), eps)
        assert np.all(np.linalg.norm(B - A, axis=(1, 2)) >= np.linalg.norm(Ap - A, axis=(1, 2)) - 1e-9)


def test_logsumexp_columns_is_scipys_bit_for_bit():
    """The gating's log-sum-exp is scipy's operations without its dispatch: the same bits, ties, infinities and NaN
    included (the responsibilities, the SEDS fit and every rollout of a StableDS rest on it)."""
    rng = np.random.default_rng(5)
    for trial in range(400):
        K, n = int(rng.integers(1, 9)), int(rng.integers(1, 20))
        a = rng.normal(size=(K, n)) * 10.0 ** rng.uniform(-3, 3) - rng.uniform(0, 800)
        kind = trial % 6
        if kind == 1:  # ties, and a duplicated component
            a[rng.integers(0, K, n), np.arange(n)] = a.max(axis=0)
            a[-1] = a[0]
        elif kind == 2:  # -inf entries and whole -inf columns
            a[rng.random((K, n)) < 0.3] = -np.inf
            a[:, rng.random(n) < 0.3] = -np.inf
        elif kind == 3:
            a[rng.random((K, n)) < 0.1] = np.inf
        elif kind == 4:
            a[rng.random((K, n)) < 0.1] = np.nan
        elif kind == 5:
            a *= 1e300
        with np.errstate(all="ignore"):
            expected = logsumexp(a, axis=0, keepdims=True)
        got = S._logsumexp_columns(a)
        assert got.shape == expected.shape and got.tobytes() == expected.tobytes(), (trial, a)


@pytest.mark.parametrize("optimize_gating", [False, True])
@pytest.mark.parametrize("factored", [False, True])
@pytest.mark.parametrize("d", [1, 3])
def test_objective_gradient_matches_finite_differences(optimize_gating, factored, d):
    rng = np.random.default_rng(d)
    K, n = 3, 120
    y = rng.normal(size=(n, d))
    yd = -y @ rng.normal(size=(d, d)) + 0.1 * rng.normal(size=(n, d))
    gating = S._Gating.from_moments(
        np.ones(K) / K, rng.normal(size=(K, d)), np.array([0.5 * np.eye(d) + 0.1 * np.ones((d, d))] * K)
    )
    W = np.eye(d) + 0.2 * np.ones((d, d))
    problem = S._SEDSProblem(y, yd, W, 1.3, gating, 0.01, optimize_gating, factored)
    theta = problem.pack(project_lyapunov(rng.normal(size=(K, d, d)), 0.01), gating)
    theta = theta + 0.05 * rng.normal(size=theta.shape)
    num = approx_fprime(theta, problem.loss, 1e-6)
    np.testing.assert_allclose(problem.gradient(theta), num, rtol=0, atol=1e-5 * np.abs(num).max())
    if not factored:
        jac = np.array([approx_fprime(theta, lambda t: problem.slack(t)[k], 1e-7) for k in range(K)])
        np.testing.assert_allclose(problem.slack_jacobian(theta), jac, atol=1e-5)


@pytest.mark.parametrize("solver", ["lbfgs", "slsqp"])
def test_oracle_one_dimensional_unstable_data_lands_on_the_constraint(solver):
    # Data of ẋ = +0.5 x (it runs away): the unconstrained least-squares slope is +0.5, the loss is a convex
    # parabola in a, so the constrained optimum is the boundary a = −ε.
    x = np.linspace(-2, 2, 81)[:, None]
    x = x[np.abs(x[:, 0]) > 1e-9]
    model = StableDS(1, lyapunov="identity", solver=solver, optimize_gating=False).fit(x, 0.5 * x)
    assert model.A_[0, 0, 0] == pytest.approx(-model.eps_, abs=1e-6 * model.eps_ + 1e-9)
    assert model.eps_ == pytest.approx(model.margin * 0.5)  # rate_scale = |ẋ| / |x| = 0.5


@pytest.mark.parametrize("solver", ["lbfgs", "slsqp"])
def test_oracle_linear_case_is_the_frobenius_projection(solver):
    # Positions evenly on a circle have isotropic second moments, so the loss is ∝ |A − A_true|_F²: the
    # constrained optimum is the projection of A_true onto the constraint set. A_true is a rotation with an
    # unstable direction (its symmetric part has eigenvalues +0.3 and −1).
    ang = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    X = np.column_stack([np.cos(ang), np.sin(ang)]) * 2.0
    A_true = np.array([[0.3, -2.0], [2.0, -1.0]])
    model = StableDS(1, lyapunov="identity", solver=solver, optimize_gating=False, tol=1e-12, max_iter=2000).fit(
        X, X @ A_true.T
    )
    expected = project_lyapunov(A_true[None], model.eps_)[0]
    np.testing.assert_allclose(model.A_[0], expected, atol=1e-4)
    # a stable A_true is recovered exactly
    A_stable = np.array([[-0.8, -2.0], [2.0, -1.0]])
    model = StableDS(1, lyapunov="identity", solver=solver, optimize_gating=False, tol=1e-12).fit(X, X @ A_stable.T)
    np.testing.assert_allclose(model.A_[0], A_stable, atol=1e-5)


@pytest.fixture(scope="module")
def fitted():
    X, V, starts = curved_demos()
    return {lyap: StableDS(5, lyapunov=lyap, max_iter=200).fit(X, V) for lyap in ("identity", "learned")}, X, starts


@pytest.mark.parametrize("lyap", ["identity", "learned"])
def test_fitted_model_satisfies_every_constraint_and_vdot_is_negative(fitted, lyap):
    models, X, _ = fitted
    model = models[lyap]
    for name, c in model.constraints().items():
        assert c["slack"] >= -1e-12, (name, c)
    # dense grid well beyond the data, and random points near and far
    g = np.linspace(-8, 8, 161)
    grid = np.array(np.meshgrid(g, g)).reshape(2, -1).T
    rng = np.random.default_rng(3)
    pts = np.vstack(
        [grid, rng.normal(0, 3, (5000, 2)), rng.normal(0, 1e-3, (500, 2)), rng.uniform(-1e3, 1e3, (500, 2))]
    )
    pts = pts[np.linalg.norm(pts, axis=1) > 0]
    vdot = model.lyapunov_derivative(pts)
    V = model.lyapunov_function(pts)
    assert np.all(vdot < 0)
    # and the rate the constraints promise: V̇ ≤ −2 ε V
    assert np.all(vdot <= -2 * model.eps_ * V * (1 - 1e-9))
    assert model.predict(np.zeros(2)) == pytest.approx(np.zeros(2))
    for p in pts[::997]:
        np.testing.assert_allclose(model.predict_one(p), model.predict(p), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("lyap", ["identity", "learned"])
def test_trajectories_from_random_starts_converge(fitted, lyap):
    models, X, starts = fitted
    model = models[lyap]
    rng = np.random.default_rng(4)
    random_starts = rng.uniform(-6, 6, (100, 2))
    traj = model.integrate(np.vstack([starts, random_starts]), duration=40.0, dt=0.1)
    end = np.linalg.norm(traj[-1], axis=1)
    assert end.max() < 0.01 * np.ptp(X, axis=0).max()
    # V decreases monotonically along every trajectory (RK4 steps small against the dynamics)
    V = np.array([model.lyapunov_function(x) for x in traj[::5]])
    assert np.all(np.diff(V, axis=0) <= 1e-12)


def test_fit_reproduces_the_demonstrations(fitted):
    models, X, starts = fitted
    X_demo = X.reshape(5, 150, 2)
    for model in models.values():
        traj = model.integrate(starts, duration=149 * 0.05, dt=0.05)
        err = np.linalg.norm(traj.transpose(1, 0, 2) - X_demo, axis=2)
        assert np.median(err) < 0.25  # the demonstrations span 6 units
        assert model.loss_ < model.loss_init_


def test_any_dimension_three_d():
    X, V, starts = curved_demos(n_demos=4, n=100, d=3)
    model = StableDS(4, lyapunov="learned", max_iter=150).fit(X, V)
    rng = np.random.default_rng(5)
    pts = rng.normal(0, 3, (4000, 3))
    assert np.all(model.lyapunov_derivative(pts) < 0)
    traj = model.integrate(rng.uniform(-4, 4, (30, 3)), duration=40.0, dt=0.1)
    assert np.linalg.norm(traj[-1], axis=1).max() < 0.05


def test_target_other_than_origin_and_mixture_view(fitted):
    X, V, _ = curved_demos()
    target = np.array([1.5, -2.0])
    moved = StableDS(5, lyapunov="identity", max_iter=200).fit(X + target, V, target=target)
    base = fitted[0]["identity"]
    # the same field up to the optimiser path (EM and L-BFGS see shifted floats)
    np.testing.assert_allclose(moved.predict(X[::37] + target), base.predict(X[::37]), atol=0.05)
    # the SEDS GMM over [x, ẋ] gives the same field by GMR
    from lfd.models.gmr import GMR

    gmr = GMR(moved.to_mixture(), inputs=[0, 1], outputs=[2, 3])
    np.testing.assert_allclose(gmr.predict_mean(X[::37] + target), moved.predict(X[::37] + target), atol=1e-8)


def test_save_load_round_trip_and_tampering(fitted, tmp_path):
    model = fitted[0]["learned"]
    path = model.save(tmp_path / "ds.npz")
    loaded = StableDS.load(path)
    pts = np.random.default_rng(6).normal(0, 3, (50, 2))
    np.testing.assert_array_equal(loaded.predict(pts), model.predict(pts))
    assert loaded.get_params() == model.get_params()
    # a model whose A breaks its constraint is refused
    from lfd.io import atomic_write_npz, read_npz

    arrays, meta = read_npz(path, S.STABLE_SCHEMA)
    arrays["A_"] = arrays["A_"] + 5.0 * np.eye(2)
    atomic_write_npz(tmp_path / "bad.npz", S.STABLE_SCHEMA, arrays, meta)
    with pytest.raises(LfdFileError, match="stability constraints"):
        StableDS.load(tmp_path / "bad.npz")
    with pytest.raises(LfdFileError, match="schema"):
        from lfd.models.mixture import Mixture

        Mixture(np.ones(1), np.zeros((1, 2)), np.eye(2)[None]).save(tmp_path / "mix.npz")
        StableDS.load(tmp_path / "mix.npz")


@pytest.mark.parametrize(
    "kwargs, X, y, match",
    [
        ({"n_components": 0}, np.ones((10, 2)), np.ones((10, 2)), "n_components"),
        ({"lyapunov": "quartic"}, np.ones((10, 2)), np.ones((10, 2)), "lyapunov"),
        ({"margin": 0.0}, np.ones((10, 2)), np.ones((10, 2)), "margin"),
        ({"solver": "adam"}, np.ones((10, 2)), np.ones((10, 2)), "solver"),
        ({}, np.ones((10, 2)), np.ones((9, 2)), "shape of X"),
        ({}, np.full((10, 2), np.nan), np.ones((10, 2)), "non-finite"),
        ({}, np.zeros((10, 2)), np.zeros((10, 2)), "at the target"),
    ],
)
def test_bad_input_is_refused_with_a_clear_message(kwargs, X, y, match):
    with pytest.raises(StableDSError, match=match):
        StableDS(**{"n_components": 2, **kwargs}).fit(X, y)


def test_unfitted_and_wrong_dimension_queries():
    with pytest.raises(StableDSError, match="not fitted"):
        StableDS().predict(np.zeros(2))
    X, V, _ = curved_demos(n_demos=2, n=40)
    model = StableDS(2, max_iter=20).fit(X, V)
    with pytest.raises(StableDSError, match=r"shape \(n, 2\)"):
        model.predict(np.zeros(3))
