"""The incremental study's held-out log-likelihood: over the columns the data actually vary in."""

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from lfd import pipeline
from lfd.data.matrix import build_data_matrix, independent_columns
from lfd.models.gmm import GMMEstimator
from lfd.studies.incremental import heldout_scores, scored_columns
from tests.synthetic import make_demos


def test_independent_columns_drops_exact_affine_repeats():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 200))
    X = np.column_stack([a, b, 3.0 - a, np.full(200, 2.0), a + 1e-3 * rng.normal(size=200), 2 * a - b + 5])
    # 3 - a and 2a - b + 5 are affine in (a, b); the constant carries nothing; a + small noise is independent.
    assert independent_columns(X) == [0, 1, 4]
    with pytest.raises(ValueError, match="2-D"):
        independent_columns(a)


@pytest.fixture(scope="module")
def split():
    raw = make_demos(task=1, n_demos=7, seed=3)
    processed = pipeline.preprocess(raw, n_samples=40)
    variables = ["t", "position", "velocity", "obstacle_distance", "goal_delta"]
    return build_data_matrix(processed[:5], variables), build_data_matrix(processed[5:], variables)


def test_the_goal_delta_is_not_scored_twice(split):
    _, held = split
    assert scored_columns(held) == ["t", "x", "y", "vx", "vy", "obstacle_distance"]


def test_the_score_is_the_marginal_density_and_does_not_depend_on_the_regularisation(split):
    train, held = split
    names = scored_columns(held)
    idx = held.index(names)
    scores, full = [], []
    for reg in (1e-6, 1e-8):
        mixture = GMMEstimator(1, reg_covar=reg, random_state=0).fit(train).mixture_
        loglik, _ = heldout_scores(mixture, held)
        # One component: the marginal density is the Gaussian over the kept columns (closed form).
        oracle = multivariate_normal(mixture.means[0, idx], mixture.covariances[0][np.ix_(idx, idx)])
        assert loglik == pytest.approx(oracle.logpdf(held.X[:, idx]).mean(), rel=1e-9)
        scores.append(loglik)
        full.append(mixture.score(held.X))
    # The full matrix's score moves with reg_covar by ~ln(100)/2 nats per repeated direction; the marginal's not.
    assert full[1] - full[0] > 3.0
    assert abs(scores[1] - scores[0]) < 1e-3
