"""GMR against closed-form Gaussian conditioning and the ``gmr`` package; robustness; the paper's variance claim."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from gmr import GMM
from synthetic import make_demos

from lfd.data.matrix import build_data_matrix
from lfd.data.preprocess import preprocess_demos
from lfd.models.gmm import GMMEstimator
from lfd.models.gmr import GMR, GMRError, float_path_matches
from lfd.models.mixture import Mixture


def _spd(rng, k, d, cond=None):
    """k random SPD matrices; with ``cond`` their eigenvalues span 1 .. 1/cond (badly conditioned)."""
    q, _ = np.linalg.qr(rng.normal(size=(k, d, d)))
    if cond is None:
        a = rng.normal(size=(k, d, d))
        return a @ a.transpose(0, 2, 1) + 0.05 * np.eye(d)
    lam = np.logspace(0, -np.log10(cond), d)[None, :] * rng.uniform(0.5, 2.0, (k, 1))
    return q @ (lam[:, :, None] * q.transpose(0, 2, 1))


def _random_mixture(seed, k=10, d=5, cond=None):
    rng = np.random.default_rng(seed)
    return Mixture(rng.dirichlet(np.ones(k)), rng.normal(size=(k, d)) * 2, _spd(rng, k, d, cond))


def _peer(mix):
    return GMM(n_components=mix.n_components, priors=mix.weights, means=mix.means, covariances=mix.covariances)


@pytest.mark.parametrize("inputs", [[0], [3], [1, 4], [0, 2, 3]])
def test_single_gaussian_closed_form(inputs):
    rng = np.random.default_rng(len(inputs))
    mu, cov = rng.normal(size=5), _spd(rng, 1, 5)[0]
    outputs = [d for d in range(5) if d not in inputs]
    gmr = GMR(Mixture([1.0], mu[None], cov[None]), inputs)
    assert gmr.output_index == outputs
    X = rng.normal(size=(20, len(inputs)))
    s_ii, s_oi, s_oo = cov[np.ix_(inputs, inputs)], cov[np.ix_(outputs, inputs)], cov[np.ix_(outputs, outputs)]
    expected_mean = mu[outputs] + np.linalg.solve(s_ii, (X - mu[inputs]).T).T @ s_oi.T
    expected_cov = s_oo - s_oi @ np.linalg.solve(s_ii, s_oi.T)
    mean, covs = gmr.predict(X)
    np.testing.assert_allclose(mean, expected_mean, atol=1e-10)
    np.testing.assert_allclose(covs, np.broadcast_to(expected_cov, covs.shape), atol=1e-10)
    one_mean, one_cov = gmr.predict_one(X[3])
    np.testing.assert_allclose(one_mean, expected_mean[3], atol=1e-10)
    np.testing.assert_allclose(one_cov, expected_cov, atol=1e-10)


@pytest.mark.parametrize("cond", [None, 1e6, 1e10])
@pytest.mark.parametrize("inputs", [[0], [2, 4]])
def test_against_gmr_package(cond, inputs):
    mix = _random_mixture(int(np.log10(cond or 1)) + len(inputs), cond=cond)
    peer = _peer(mix)
    ours = GMR(mix, inputs)
    rng = np.random.default_rng(0)
    X = np.vstack([rng.normal(size=(300, len(inputs))) * 3, rng.normal(size=(5, len(inputs))) * 40])
    mean, cov = ours.predict(X)
    np.testing.assert_allclose(mean, peer.predict(inputs, X), rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(ours.predict_mean(X), mean, rtol=1e-9, atol=1e-9)
    for i in list(range(0, 300, 37)) + [301, 304]:
        mvn = peer.condition(inputs, X[i]).to_mvn()
        scale = np.abs(mvn.covariance).max()
        np.testing.assert_allclose(mean[i], mvn.mean, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(cov[i], mvn.covariance, rtol=1e-6, atol=1e-9 * scale)
        one_mean, one_cov = ours.predict_one(X[i])
        np.testing.assert_allclose(one_mean, mvn.mean, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(one_cov, mvn.covariance, rtol=1e-6, atol=1e-9 * scale)


@pytest.mark.parametrize("cond", [None, 1e10])
def test_covariances_symmetric_positive_definite(cond):
    mix = _random_mixture(11, cond=cond)
    gmr = GMR(mix, [1], [0, 2, 3])
    X = np.concatenate([np.linspace(-30, 30, 2001), [1e3, -1e5, 1e8]])[:, None]
    mean, cov = gmr.predict(X)
    np.testing.assert_array_equal(cov, cov.transpose(0, 2, 1))
    assert np.linalg.eigvalsh(cov).min() > 0
    assert np.isfinite(mean).all() and np.isfinite(cov).all()


def test_no_nan_far_from_the_data():
    # narrow components: far queries underflow every density to 0 unless responsibilities stay in log space
    mix = Mixture([0.5, 0.5], [[0.0, 0.0], [1.0, 2.0]], [np.eye(2) * 1e-4, np.eye(2) * 1e-4])
    gmr = GMR(mix, [0], [1])
    queries = np.array([[0.5], [40.0], [-1e6], [1e6], [1e50], [-1e90]])
    h = gmr.responsibilities(queries)
    assert np.isfinite(h).all()
    np.testing.assert_allclose(h.sum(axis=1), 1.0)
    mean, cov = gmr.predict(queries)
    assert np.isfinite(mean).all() and np.isfinite(cov).all() and (cov > 0).all()
    assert mean[0, 0] == pytest.approx(1.0)  # halfway: both components equally responsible
    np.testing.assert_allclose(mean[1:4, 0], [2.0, 0.0, 2.0])  # the nearer component takes over
    # at 1e50 the two means are no longer distinguishable in float64: any convex combination is right
    assert np.all((mean[4:, 0] >= 0.0) & (mean[4:, 0] <= 2.0))
    for q in queries:
        m1, c1 = gmr.predict_one(q)
        assert np.isfinite(m1).all() and np.isfinite(c1).all()


def test_bad_queries_and_dimensions():
    mix = _random_mixture(3, k=3, d=4)
    gmr = GMR(mix, [0, 1])
    with pytest.raises(GMRError, match="query row 1 is not finite"):
        gmr.predict([[0.0, 0.0], [np.nan, 1.0]])
    with pytest.raises(GMRError, match="not finite"):
        gmr.predict_one([np.inf, 0.0])
    with pytest.raises(GMRError, match="must have 2 values"):
        gmr.predict_one([0.0, 1.0, 2.0])
    with pytest.raises(GMRError, match="shape \\(n, 2\\)"):
        gmr.predict(np.zeros((3, 3)))
    with pytest.raises(GMRError, match="1e100 input scales"):
        gmr.predict([[1e300, 0.0]])
    with pytest.raises(GMRError, match="both input and output"):
        GMR(mix, [0, 1], [1, 2])
    with pytest.raises(GMRError, match="at least one output"):
        GMR(mix, [0, 1, 2, 3])
    with pytest.raises(GMRError, match="unknown variable or column 'velocity'"):
        GMR(mix, "velocity")


@pytest.fixture(scope="module")
def task_model():
    demos = make_demos(1, n_demos=6, seed=40, noise=0.002)
    data = build_data_matrix(preprocess_demos(demos, n_samples=100, filter="savgol"))
    return data, GMMEstimator(6).fit(data).mixture_


def test_names_and_output_slices(task_model):
    data, mix = task_model
    gmr = GMR(mix, "t", ("position", "velocity", "goal_delta"))
    assert gmr.output_columns == ("x", "y", "vx", "vy", "goal_dx", "goal_dy")
    assert gmr.output_slice("velocity") == [2, 3] and gmr.output_slice("goal_dy") == [5]
    mean, cov = gmr.predict(np.linspace(0, data.X[:, 0].max(), 50))
    assert mean.shape == (50, 6) and cov.shape == (50, 6, 6)
    m1, c1 = gmr.predict_one(7.0)
    m2, c2 = gmr.predict([[7.0]])
    np.testing.assert_allclose(m1, m2[0], atol=1e-12)
    np.testing.assert_allclose(c1, c2[0], atol=1e-12)
    state = GMR(mix, ("obstacle_distance", "goal_delta"), "velocity")
    mean, cov = state.predict(data.X[:40][:, data.index(("obstacle_distance", "goal_delta"))])
    assert mean.shape == (40, 2) and np.isfinite(cov).all()


def test_variance_at_the_start_exceeds_the_goal(task_model):
    # the paper's Fig. 7 claim: starts are spread out, the goal is strict
    data, mix = task_model
    gmr = GMR(mix, "t", "position")
    t_end = data.X[:, 0].max()
    _, cov = gmr.predict([[0.0], [t_end]])
    start_var, goal_var = np.trace(cov[0]), np.trace(cov[1])
    assert start_var > 20 * goal_var
    # and the retrieved path ends at the goal
    mean, _ = gmr.predict([[t_end]])
    np.testing.assert_allclose(mean[0], [5.0, 3.0], atol=0.1)


def test_learning_figures(task_model, tmp_path):
    from lfd.models.selection import select_n_components
    from lfd.viz.learning import plot_em_convergence, plot_gmm_gmr, plot_model_selection

    data, mix = task_model
    fig = plot_gmm_gmr(data, mix, ("position",), n_query=40)
    assert len(fig.axes) == 4 and len(fig.axes[0].patches) == mix.n_components
    est = GMMEstimator(3).fit(data)
    assert len(plot_em_convergence({"k-bins": est, "raw": est.log_likelihood_history_}).axes) == 1
    sel = select_n_components(data.subset([0, 1, 2]), [1, 2], n_folds=None)
    fig = plot_model_selection(sel, paper_k=6)
    fig.savefig(tmp_path / "selection.png", dpi=40)
    assert (tmp_path / "selection.png").stat().st_size > 0


def test_one_query_on_floats_is_a_batch_of_one_bit_for_bit():
    """GMR.predict_row (the one-robot control step, float arithmetic in einsum's summation order) against
    predict_rows of the same query alone, on mixtures of 1 to 12 components with 1 to 4 inputs and 1 to 3
    outputs: the same numbers, and the float path is the one taken (numpy's summation order as this build has it)."""
    assert float_path_matches()
    rng = np.random.default_rng(8)
    for k, d in ((1, 2), (2, 3), (6, 5), (10, 5), (12, 7)):
        a = rng.normal(size=(k, d, d))
        covariances = a @ a.transpose(0, 2, 1) + 1e-2 * np.eye(d)
        mix = Mixture(rng.dirichlet(np.ones(k)), rng.normal(size=(k, d)) * 3, covariances)
        for inputs in ([0], [0, 1][: d - 1], list(range(1, d)), list(range(min(4, d - 1)))):
            gmr = GMR(mix, inputs)
            for x in mix.means[rng.integers(0, k, 4)][:, inputs] + rng.normal(size=(4, len(inputs))):
                mean, cov = gmr.predict_rows(x[None])
                assert gmr.predict_row(x.tolist()) == (mean[0].tolist(), cov[0].tolist()), (k, d, inputs)


@pytest.mark.parametrize("n_out", [1, 2, 3, 4, 5, 6])
def test_covariance_product_for_every_output_count(n_out, monkeypatch):
    # the products mean_a mean_c come in a cyclic order whose last pairs repeat for an even count
    mix = _random_mixture(20 + n_out, k=4, d=n_out + 1)
    gmr = GMR(mix, [0])
    X = np.random.default_rng(n_out).normal(size=(50, 1)) * 3
    mean, cov = gmr.predict(X)
    ref_mean, ref_cov = gmr.predict_rows(X)
    scale = np.abs(ref_cov).max()
    np.testing.assert_allclose(mean, ref_mean, rtol=1e-12, atol=1e-12 * np.abs(ref_mean).max())
    np.testing.assert_allclose(cov, ref_cov, rtol=1e-9, atol=1e-12 * scale)
    np.testing.assert_array_equal(cov, cov.transpose(0, 2, 1))
    # with a BLAS that sums equal columns differently, the lower triangle is copied from the upper one
    monkeypatch.setattr("lfd.models.gmr._product_symmetric", lambda rows, do: False)
    np.testing.assert_array_equal(gmr.predict(X)[1], cov)


def _smallest_shifted_total(gmr, X):
    """The smallest sum over the components of a query's densities shifted by the largest log-normaliser."""
    work = gmr._work(len(X))
    gmr._features(X, False, True, work)
    return np.exp(gmr._Q_shifted @ work["basis"][:, : len(X)]).sum(axis=0).min()


@pytest.mark.parametrize(("inputs", "far"), [([0], 18.0), ([1, 3], 8.0)])
def test_fixed_shift_agrees_with_the_max_shift(inputs, far, monkeypatch):
    # narrow components, queries from the data's middle to where every shifted density is below 1e-230 (but
    # above the fallback's floor)
    base = _random_mixture(7, k=8, d=5)
    gmr = GMR(Mixture(base.weights, base.means, base.covariances * 0.02), inputs)
    line = np.linspace(-far, far, 41)[:, None] * np.ones(len(inputs))
    X = np.vstack([np.random.default_rng(2).normal(size=(200, len(inputs))) * 3, line])
    assert 1e-280 < _smallest_shifted_total(gmr, X) < 1e-230
    mean, cov = gmr.predict(X)
    monkeypatch.setattr("lfd.models.gmr._SHIFT_FLOOR", np.inf)  # every block shifted by each query's max
    ref_mean, ref_cov = gmr.predict(X)
    np.testing.assert_allclose(mean, ref_mean, rtol=0, atol=1e-14 * np.abs(ref_mean).max())
    np.testing.assert_allclose(cov, ref_cov, rtol=1e-10, atol=1e-14 * np.abs(ref_cov).max())


def test_fixed_shift_falls_back_far_from_the_data():
    # one block with queries near the data and queries where the densities shifted by the largest normaliser
    # all underflow: the block is redone shifted by each query's max, and agrees with the direct forms
    mix = Mixture([0.3, 0.7], [[0.0, 0.0, 1.0], [1.0, 2.0, -1.0]], _spd(np.random.default_rng(4), 2, 3) * 1e-2)
    gmr = GMR(mix, [0])
    X = np.array([[0.3], [0.6], [5.0], [-8.0], [30.0], [1e4]])
    assert _smallest_shifted_total(gmr, X) < 1e-280
    mean, cov = gmr.predict(X)
    ref_mean, ref_cov = gmr.predict_rows(X)
    np.testing.assert_allclose(mean, ref_mean, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(cov, ref_cov, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(gmr.predict_mean(X), mean, rtol=1e-12, atol=1e-12)


def test_batches_reuse_block_buffers_but_never_share_results():
    """Two models of one shape and threads at once: every batch is its own, as computed alone in a fresh process's
    order (the block buffers a thread keeps are scratch, never returned)."""
    g1 = GMR(_random_mixture(3, k=4, d=3), [0])
    g2 = GMR(_random_mixture(4, k=4, d=3), [0])
    rng = np.random.default_rng(5)
    X = [rng.normal(size=(3000, 1)) for _ in range(8)]  # two blocks each
    alone = [(g1 if i % 2 else g2).predict_rows(x) for i, x in enumerate(X)]
    first = g1.predict(X[1])
    g2.predict(X[0])  # same shape: the same buffers
    for got, want in zip(first, alone[1]):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    with ThreadPoolExecutor(4) as pool:
        out = list(pool.map(lambda i: (g1 if i % 2 else g2).predict(X[i]), range(8)))
    for (m, c), (m0, c0) in zip(out, alone):
        np.testing.assert_allclose(m, m0, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(c, c0, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(g1.predict(X[3])[1], out[3][1])  # the same numbers as in its thread
