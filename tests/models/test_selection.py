"""Model selection's warm-started folds against the from-scratch reference, and its EM against scikit-learn's."""

import warnings

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from synthetic import make_demos

from lfd.data.matrix import build_data_matrix
from lfd.data.preprocess import preprocess_demos
from lfd.models.gmm import GMMEstimator
from lfd.models.selection import refit, select_n_components


def synthetic_data(task, seed):
    demos = make_demos(task, n_demos=6, seed=seed, noise=0.002)
    processed = preprocess_demos(demos, n_samples=60, filter="savgol")
    return build_data_matrix(processed, ("t", "position", "velocity", "goal_delta"))


@pytest.mark.parametrize("k", [2, 5, 9])
def test_fold_em_is_scikit_learns_em(k):
    """From the same start, the vectorised EM of the folds ends where scikit-learn's GaussianMixture does."""
    data = synthetic_data(2, 0)
    start = GMMEstimator(k, max_iter=3).fit(data).mixture_
    X = data.X[data.demo_index != 0]
    ours = refit(start, X, reg_covar=1e-6, tol=1e-3, max_iter=100)
    prec = np.linalg.inv(start.covariances)
    prec = 0.5 * (prec + prec.transpose(0, 2, 1))
    peer = GaussianMixture(
        k,
        covariance_type="full",
        tol=1e-3,
        reg_covar=1e-6,
        max_iter=100,
        weights_init=start.weights,
        means_init=start.means,
        precisions_init=prec,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        peer.fit(X)
    np.testing.assert_allclose(ours.weights, peer.weights_, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(ours.means, peer.means_, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(ours.covariances, peer.covariances_, rtol=1e-7, atol=1e-12)


@pytest.mark.parametrize("task", [1, 2])
def test_warm_started_selection_matches_the_from_scratch_one(task):
    """Same K chosen, and the held-out RMSE curve close to the from-scratch one where the rule decides.

    Past the elbow (K >= the chosen K) the curve is flat and a fold's optimum hardly depends on where EM starts:
    the two curves agree within 1.5 % (measured: <= 0.6 % on simulator demonstrations, <= 0.5 % here) against
    the rule's 2 %. Below the elbow the curve falls steeply and a fold has distinct optima (two components
    sharing a turn or not); started from the full-data fit, a fold may settle in another one than from its own
    k-bins start: up to 6 % there (measured up to 5.6 %), where no choice is made. The full-data fits (BIC) are
    the same.
    """
    data = synthetic_data(task, 0)
    ks = range(2, 9)
    warm = select_n_components(data, ks, warm_start=True)
    cold = select_n_components(data, ks)
    assert warm.chosen == cold.chosen
    rel = np.abs(warm.heldout_rmse / cold.heldout_rmse - 1)
    assert np.all(rel[warm.k_values >= warm.chosen] <= 0.015) and np.all(rel <= 0.06)
    np.testing.assert_array_equal(warm.bic, cold.bic)


def test_warm_fold_is_the_refit_of_the_full_fit():
    """One fold recomputed by hand: the full-data fit, EM on the other demos from it, GMR of position on t."""
    from lfd.models.gmr import GMR

    data = synthetic_data(1, 1)
    sel = select_n_components(data, [3], n_folds=None, warm_start=True)
    # The selection's full-data fit is the vectorised EM from k-bins: GMMEstimator's fit to rounding, which
    # the second EM carries on at ~1e-12.
    full = GMMEstimator(3).fit(data).mixture_
    train = data.demo_index != 2
    mix = refit(full, data.X[train], reg_covar=1e-6, tol=1e-3, max_iter=100)
    held = data.X[~train]
    mean, _ = GMR(mix, "t", "position").predict(held[:, [0]])
    assert sel.fold_rmse[0, 2] == pytest.approx(np.sqrt(np.mean(np.sum((mean - held[:, 1:3]) ** 2, axis=1))), rel=1e-9)
    assert sel.fold_loglik[0, 2] == pytest.approx(mix.score(held), rel=1e-9)


@pytest.mark.parametrize("task", [1, 2])
def test_vectorised_folds_are_the_scikit_learn_reference(task):
    """The default folds (own k-bins start, vectorised EM) give scikit-learn's fits to rounding: every curve
    within 1e-9, hence the same K."""
    data = synthetic_data(task, 1)
    ks = range(2, 9)
    ours = select_n_components(data, ks)
    peer = select_n_components(data, ks, fold_em="sklearn")
    assert ours.chosen == peer.chosen and ours.best_k == peer.best_k
    for name in ("bic", "fold_rmse", "fold_loglik"):
        np.testing.assert_allclose(getattr(ours, name), getattr(peer, name), rtol=1e-9, err_msg=name)


def test_unknown_fold_em_is_named():
    with pytest.raises(Exception, match="unknown fold_em 'fast'"):
        select_n_components(synthetic_data(1, 0), [2, 3], fold_em="fast")


def test_a_constant_column_is_refused_as_gmmestimator_refuses_it():
    data = synthetic_data(1, 0)
    data.X[:, -1] = 0.5
    with pytest.raises(Exception, match="is constant"):
        select_n_components(data, [2, 3])
