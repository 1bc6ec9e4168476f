"""GMM: EM against scikit-learn and an independent numpy EM, k-bins, the Mixture file, model selection, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import multivariate_normal
from sklearn.mixture import GaussianMixture
from synthetic import make_demos

from lfd.data.matrix import build_data_matrix
from lfd.data.preprocess import preprocess_demos
from lfd.io import LfdFileError, atomic_write_npz
from lfd.models.gmm import (
    GMMEstimator,
    em,
    exp_or_zero,
    kbins_responsibilities,
    log_sum_exp,
    ordered_sum,
    precisions_init,
    refine_assignments,
)
from lfd.models.gmr import GMR
from lfd.models.mixture import GMMError, Mixture, rowwise, threadpools
from lfd.models.selection import select_n_components


@pytest.fixture(scope="module")
def demos():
    return make_demos(1, n_demos=5, seed=20, noise=0.002)


@pytest.fixture(scope="module")
def data(demos):
    return build_data_matrix(preprocess_demos(demos, n_samples=80, filter="savgol"), ("t", "position", "goal_delta"))


def _reference_em(X, weights, means, covs, reg_covar, n_iter):
    """Textbook EM (paper eqs. 6-7) in plain numpy; returns the mean log-likelihood entering every iteration."""
    history = []
    for _ in range(n_iter):
        dens = np.column_stack([w * multivariate_normal(m, c).pdf(X) for w, m, c in zip(weights, means, covs)])
        history.append(np.log(dens.sum(axis=1)).mean())
        resp = dens / dens.sum(axis=1, keepdims=True)
        nk = resp.sum(axis=0)
        weights = nk / len(X)
        means = resp.T @ X / nk[:, None]
        covs = np.array(
            [
                (resp[:, k, None] * (X - means[k])).T @ (X - means[k]) / nk[k] + reg_covar * np.eye(X.shape[1])
                for k in range(len(nk))
            ]
        )
    return np.array(history), weights, means, covs


def test_em_history_matches_independent_em_from_the_kbins_start(data):
    est = GMMEstimator(4, init="kbins", tol=1e-6, max_iter=12, kbins_refine=0).fit(data)
    resp = kbins_responsibilities(data.X, 4, data.demo_index, 0)
    nk = resp.sum(axis=0)
    means0 = resp.T @ data.X / nk[:, None]
    covs0 = np.array(
        [
            (resp[:, k, None] * (data.X - means0[k])).T @ (data.X - means0[k]) / nk[k] + 1e-6 * np.eye(5)
            for k in range(4)
        ]
    )
    history, w, m, c = _reference_em(data.X, nk / len(data.X), means0, covs0, 1e-6, est.n_iter_)
    np.testing.assert_allclose(est.log_likelihood_history_, history, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(est.mixture_.weights, w, atol=1e-7)
    np.testing.assert_allclose(est.mixture_.means, m, atol=1e-6)
    np.testing.assert_allclose(est.mixture_.covariances, c, atol=1e-6)


def test_em_likelihood_is_monotone_and_converges(data):
    for init in ("kbins", "kmeans"):
        est = GMMEstimator(6, init=init).fit(data)
        h = est.log_likelihood_history_
        assert est.converged_ and len(h) == est.n_iter_ >= 2
        assert np.all(np.diff(h) >= -1e-9 * np.abs(h[1:]))
        assert abs(h[-1] - h[-2]) < est.tol
        assert est.log_likelihood_ >= h[-1] - 1e-9
        assert est.mixture_.columns == data.columns


@pytest.mark.parametrize("order", ["C", "F"])
@pytest.mark.parametrize("k", [1, 3, 6])
def test_em_is_scikit_learns_em_from_the_same_start_bit_for_bit(data, k, order):
    """lfd's EM against scikit-learn's GaussianMixture started from the same k-bins parameters, on rows in either
    layout with exactly collinear columns (goal delta = goal − position): every iteration's log-likelihood, the
    iteration count and the final parameters are scikit-learn's bit for bit, and so the model (the published fits
    come from scikit-learn's EM)."""
    X = np.asarray(data.X, order=order)
    est = GMMEstimator(k, init="kbins", tol=1e-4, max_iter=200).fit(X, data.demo_index, time_column=0)
    w0, m0, c0 = est.initial_parameters(X, data.demo_index, 0)
    peer = GaussianMixture(
        k,
        covariance_type="full",
        reg_covar=1e-6,
        tol=1e-4,
        max_iter=200,
        weights_init=w0,
        means_init=m0,
        precisions_init=precisions_init(c0),
    )
    with threadpools().limit(limits=1):  # threads only cost at this size, on a shared machine a lot
        peer.fit(X)
        fit = em(X, w0, m0, precisions=precisions_init(c0), reg_covar=1e-6, tol=1e-4, max_iter=200)
    assert est.n_iter_ == peer.n_iter_ and est.converged_ == peer.converged_
    assert est.log_likelihood_history_.tolist() == peer.lower_bounds_
    for name in ("weights", "means", "covariances", "precisions_cholesky"):
        np.testing.assert_array_equal(fit[name], getattr(peer, name + "_"))
    ref = Mixture(peer.weights_, peer.means_, peer.covariances_)
    for name in ("weights", "means", "covariances"):
        np.testing.assert_array_equal(getattr(est.mixture_, name), getattr(ref, name))
    assert est.log_likelihood_ == float(ref.log_likelihood(X).mean())  # scipy's logsumexp, the same numbers
    h = est.log_likelihood_history_
    assert np.all(np.diff(h) >= -1e-9 * np.abs(h[1:]))  # EM never lowers the likelihood (to reg_covar's dip)


def test_kmeans_init_is_scikit_learns_default_bit_for_bit(data):
    est = GMMEstimator(5, init="kmeans", random_state=3).fit(data.X)
    with threadpools().limit(limits=1):
        ref = GaussianMixture(5, covariance_type="full", reg_covar=1e-6, tol=1e-3, random_state=3).fit(data.X)
    np.testing.assert_array_equal(est.mixture_.means, ref.means_)
    peer = Mixture(ref.weights_, ref.means_, ref.covariances_)
    np.testing.assert_array_equal(est.mixture_.covariances, peer.covariances)
    assert est.log_likelihood_history_.tolist() == ref.lower_bounds_
    assert est.bic_ == pytest.approx(ref.bic(data.X), rel=1e-10)


def test_em_pieces_repeat_numpys_and_scipys_arithmetic():
    """The EM's passes give the numbers of the reductions they stand for, bit for bit: ``np.sum`` over a
    contiguous last axis (one by one, then numpy's eight running sums), scipy's ``logsumexp`` (ties, -inf),
    ``np.exp`` (NaN, -inf, the underflow edge), a broadcast difference over rows (row counts with and without a
    block that divides them)."""
    rng = np.random.default_rng(5)
    for n in (1, 2, 7, 8, 9, 16, 17, 31, 129):
        a = rng.standard_normal((3, 50, n)) * np.exp(rng.uniform(-20, 20, (3, 50, n)))
        np.testing.assert_array_equal(ordered_sum(np.moveaxis(a, 2, 0)), np.sum(a, axis=2))
    a = rng.standard_normal((500, 6)) * 300.0
    a[::7, 0] = a[::7, 3]  # ties
    a[::11, 2] = -np.inf
    np.testing.assert_array_equal(log_sum_exp(a.T), logsumexp(a, axis=1))
    edges = [np.nan, -np.inf, 0.0, -745.2, -745.1, -744.5, -750.0, -750.1, -1e300]
    x = np.concatenate([edges, rng.uniform(-800, 5, 99)])
    np.testing.assert_array_equal(exp_or_zero(x), np.exp(x))
    for n in (1, 97, 400, 1000, 4099):
        y, rows = rng.standard_normal((3, n, 5)), rng.standard_normal((3, 5))
        np.testing.assert_array_equal(rowwise(np.subtract, y, rows, out=np.empty_like(y)), y - rows[:, None, :])


def test_fit_is_deterministic(data):
    a = GMMEstimator(5, init="kmeans", random_state=7).fit(data).mixture_
    b = GMMEstimator(5, init="kmeans", random_state=7).fit(data).mixture_
    np.testing.assert_array_equal(a.means, b.means)


def test_kbins_refinement_is_lloyd_from_the_bin_means(data):
    X = data.X
    start = kbins_responsibilities(X, 5, data.demo_index, 0)
    assert refine_assignments(X, start, 0) is start
    # Independent oracle: Lloyd's algorithm written out with loops over components, on standardised data.
    Z = (X - X.mean(axis=0)) / X.std(axis=0)
    labels = start.argmax(axis=1)
    for _ in range(3):
        centres = np.array([Z[labels == j].mean(axis=0) for j in range(5)])
        new = np.array([np.argmin([np.sum((z - c) ** 2) for c in centres]) for z in Z])
        if np.array_equal(new, labels):
            break
        labels = new
    refined = refine_assignments(X, start, 3)
    np.testing.assert_array_equal(refined.argmax(axis=1), labels)
    assert np.all(refined.sum(axis=1) == 1.0) and np.all(refined.sum(axis=0) > X.shape[1])
    # The fit from the refined start is still a converged EM fit, no worse than from the plain bins.
    plain = GMMEstimator(5, kbins_refine=0).fit(data)
    lloyd = GMMEstimator(5, kbins_refine=5).fit(data)
    assert lloyd.converged_ and np.all(np.diff(lloyd.log_likelihood_history_) >= -1e-9)
    assert lloyd.log_likelihood_ >= plain.log_likelihood_ - 0.05 * abs(plain.log_likelihood_)
    with pytest.raises(GMMError, match="kbins_refine must be an integer >= 0"):
        GMMEstimator(5, kbins_refine=-1).fit(data)


def test_kbins_splits_every_demo_into_equal_time_bins():
    t = np.concatenate([np.linspace(0, 10, 40), np.linspace(0, 10, 40), np.linspace(2, 6, 17)])
    demo_index = np.repeat([0, 1, 2], [40, 40, 17])
    X = np.column_stack([t, np.random.default_rng(0).normal(size=len(t))])
    labels = kbins_responsibilities(X, 4, demo_index, 0).argmax(axis=1)
    for k in range(3):
        rows = demo_index == k
        tk, lk = t[rows], labels[rows]
        frac = (tk - tk.min()) / (tk.max() - tk.min())
        np.testing.assert_array_equal(lk, np.minimum((frac * 4).astype(int), 3))
    # without a time column the stored order is split into equal chunks
    labels = kbins_responsibilities(X[::-1], 4, demo_index[::-1], None).argmax(axis=1)[::-1]
    assert np.all(np.diff(labels[:40]) <= 0) and set(labels[:40]) == {0, 1, 2, 3}


def test_mixture_densities_against_scipy():
    rng = np.random.default_rng(5)
    a = rng.normal(size=(3, 4, 4))
    mix = Mixture([0.2, 0.5, 0.3], rng.normal(size=(3, 4)), a @ a.transpose(0, 2, 1) + 0.1 * np.eye(4))
    X = rng.normal(size=(50, 4))
    dens = sum(w * multivariate_normal(m, c).pdf(X) for w, m, c in zip(mix.weights, mix.means, mix.covariances))
    np.testing.assert_allclose(mix.log_likelihood(X), np.log(dens), rtol=1e-10)
    np.testing.assert_allclose(mix.responsibilities(X).sum(axis=1), 1.0)
    assert mix.bic(X) == pytest.approx(-2 * np.log(dens).sum() + mix.n_parameters * math.log(50))
    marg = mix.marginal([2, 0])
    np.testing.assert_allclose(marg.covariances[1], mix.covariances[1][np.ix_([2, 0], [2, 0])])


def test_mixture_save_load_roundtrip(tmp_path, data):
    mix = GMMEstimator(3).fit(data, info={"duration": 12.5}).mixture_
    path = mix.save(tmp_path / "model.npz")
    back = Mixture.load(path)
    np.testing.assert_array_equal(back.covariances, mix.covariances)
    assert back.columns == mix.columns and back.info["duration"] == 12.5
    assert back.index("goal_delta") == [3, 4] and back.index(["t", -1]) == [0, 4]


def test_mixture_file_errors(tmp_path):
    other = atomic_write_npz(tmp_path / "demos.npz", "lfd.demos/1", {"starts": np.zeros((1, 3))})
    with pytest.raises(LfdFileError, match="schema is 'lfd.demos/1', expected 'lfd.mixture/1'"):
        Mixture.load(other)
    partial = atomic_write_npz(tmp_path / "partial.npz", "lfd.mixture/1", {"weights": np.ones(1)})
    with pytest.raises(LfdFileError, match="missing field 'means'"):
        Mixture.load(partial)
    bad = atomic_write_npz(
        tmp_path / "bad.npz",
        "lfd.mixture/1",
        {
            "weights": np.ones(1),
            "means": np.zeros((1, 2)),
            "covariances": -np.eye(2)[None],
            "columns": np.array(["a", "b"]),
        },
    )
    with pytest.raises(LfdFileError, match="bad.npz: covariance of component.*not positive definite"):
        Mixture.load(bad)
    with pytest.raises(LfdFileError, match="no such file"):
        Mixture.load(tmp_path / "missing.npz")


def test_mixture_rejects_bad_parameters():
    with pytest.raises(GMMError, match="sum to 1"):
        Mixture([0.5, 0.6], np.zeros((2, 1)), np.ones((2, 1, 1)))
    with pytest.raises(GMMError, match="shape"):
        Mixture([1.0], np.zeros((1, 2)), np.ones((1, 3, 3)))
    with pytest.raises(GMMError, match="unknown variable or column 'velocity'"):
        Mixture([1.0], np.zeros((1, 2)), np.eye(2)[None], ["x", "y"]).index("velocity")


def test_fit_bad_input(data):
    X = data.X.copy()
    X[7, 2] = np.nan
    with pytest.raises(GMMError, match="row 7 has a non-finite value \\(nan\\) in 'y'"):
        GMMEstimator(2).fit(X, columns=data.columns)
    with pytest.raises(GMMError, match="fewer than needed for 5 components"):
        GMMEstimator(5).fit(data.X[:4])
    for k in (0, -1, 2.5, True, "3"):
        with pytest.raises(GMMError, match="n_components must be an integer >= 1"):
            GMMEstimator(k).fit(data.X)
    X = data.X.copy()
    X[:, 3] = 1.5
    with pytest.raises(GMMError, match="column 'goal_dx' is constant"):
        GMMEstimator(2).fit(X, columns=data.columns)
    with pytest.raises(GMMError, match="init must be"):
        GMMEstimator(2, init="random").fit(data.X)
    with pytest.raises(GMMError, match="time bin"):
        GMMEstimator(10).fit(data.X[:10], np.zeros(10, int) + np.arange(10) % 5)


def test_selection_holds_out_whole_demos(data):
    sel = select_n_components(data, [1, 2, 3], n_folds=None)
    assert [sorted(f) for f in sel.folds] == [[k] for k in range(data.n_demos)]
    assert sel.fold_rmse.shape == (3, data.n_demos) and sel.bic.shape == (3,)
    assert sel.chosen in (1, 2, 3) and sel.method == "cv" and sel.rule == "within"
    np.testing.assert_allclose(sel.scores, sel.heldout_rmse)
    # independent recomputation of one fold: fit without demo 2, GMR position given t on demo 2
    train = data.subset([0, 1, 3, 4])
    mix = GMMEstimator(2).fit(train).mixture_
    held = data.demo(2)
    mean, _ = GMR(mix, "t", "position").predict(held[:, [0]])
    rmse = np.sqrt(np.mean(np.sum((mean - held[:, 1:3]) ** 2, axis=1)))
    assert sel.fold_rmse[1, 2] == pytest.approx(rmse, rel=1e-9)
    assert sel.fold_loglik[1, 2] == pytest.approx(mix.score(held), rel=1e-9)
    assert sel.to_dict()["k_values"] == [1, 2, 3]


def test_selection_methods_and_rules(data):
    sel = select_n_components(data, [1, 2, 3], n_folds=2, method="bic")
    assert sel.chosen == int(sel.k_values[np.argmin(sel.bic)]) and sel.rule == "best"
    assert sorted(sum(sel.folds, [])) == list(range(data.n_demos)) and len(sel.folds) == 2
    sel = select_n_components(data, [1, 3], n_folds=2, method="cv_loglik")
    assert sel.chosen == int(sel.k_values[np.argmax(sel.heldout_loglik)])
    loose = select_n_components(data, [1, 2, 3], n_folds=2, rule="within", tolerance=10.0)
    assert loose.chosen == 1
    with pytest.raises(GMMError, match="unknown selection method"):
        select_n_components(data, [1, 2], method="aic")
    with pytest.raises(GMMError, match="unknown selection rule"):
        select_n_components(data, [1, 2], rule="elbow")
    with pytest.raises(GMMError, match="k_values must be integers >= 1"):
        select_n_components(data, [0, 1])
