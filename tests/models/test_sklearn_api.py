"""The learning API a scikit-learn user expects: clone, GridSearchCV over K with demo-grouped folds, fit on a list
of per-demo arrays, model selection on plain arrays, the time column never guessed, the main names at lfd."""

import warnings

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.model_selection import GridSearchCV, GroupKFold

from lfd.models.gmm import GMMEstimator
from lfd.models.mixture import GMMError
from lfd.models.selection import select_n_components


def _demos(n=6, rows=40, seed=0):
    """Per-demo arrays (t, x, y): a noisy arc, each demo a little different."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        t = np.linspace(0, 1, rows)
        a = rng.uniform(0.8, 1.2)
        out.append(np.column_stack([t, np.cos(np.pi * t) * a, np.sin(np.pi * t) * a + rng.normal(0, 0.01, rows)]))
    return out


def test_clone_and_params():
    est = GMMEstimator(4, tol=1e-4, init="kmeans", random_state=3)
    copy = clone(est)
    assert copy is not est and copy.get_params() == est.get_params()
    assert copy.set_params(n_components=7).n_components == 7 and est.n_components == 4
    assert set(est.get_params()) == {
        "n_components",
        "init",
        "reg_covar",
        "tol",
        "max_iter",
        "random_state",
        "kbins_refine",
    }


def test_grid_search_over_k_with_demo_grouped_folds():
    demos = _demos()
    X = np.vstack(demos)
    demo = np.repeat(np.arange(len(demos)), [len(d) for d in demos])
    cv = GroupKFold(n_splits=3)
    grid = GridSearchCV(GMMEstimator(), {"n_components": [1, 2, 4]}, cv=cv)
    grid.fit(X, groups=demo, demo_index=demo)
    assert grid.best_params_["n_components"] in (2, 4) and hasattr(grid.best_estimator_, "mixture_")
    # the same numbers by hand: each fold's held-out mean log-likelihood, training demos keeping their index
    for k, score in zip([1, 2, 4], grid.cv_results_["mean_test_score"]):
        folds = []
        for train, test in cv.split(X, groups=demo):
            est = GMMEstimator(k).fit(X[train], demo[train])
            assert set(demo[test]).isdisjoint(demo[train])  # whole demos held out
            folds.append(est.mixture_.log_likelihood(X[test]).mean())
        assert score == pytest.approx(np.mean(folds), rel=1e-10)


def test_fit_on_a_list_of_per_demo_arrays_equals_the_stacked_fit():
    demos = _demos(4)
    demo = np.repeat(np.arange(4), [len(d) for d in demos])
    a = GMMEstimator(3).fit(demos, columns=("t", "x", "y")).mixture_
    b = GMMEstimator(3).fit(np.vstack(demos), demo, columns=("t", "x", "y")).mixture_
    np.testing.assert_array_equal(a.means, b.means)
    np.testing.assert_array_equal(a.covariances, b.covariances)
    with pytest.raises(GMMError, match="per-demo arrays differ in columns"):
        GMMEstimator(2).fit([demos[0], demos[1][:, :2]])


def test_the_time_column_is_never_guessed():
    # state data (x, vx) that runs from x = 10 down to 0: k-bins must follow the rows' order, not column 0
    rows = []
    for i in range(4):
        s = np.linspace(0, 1, 80)
        rows.append(np.column_stack([10 * (1 - s) + 0.01 * i, -10 + 0.5 * np.sin(6 * s) + 0.01 * i]))
    mix = GMMEstimator(3, kbins_refine=0, max_iter=1).fit(rows, columns=("x", "vx")).mixture_
    assert mix.means[0, 0] > 7 and mix.means[-1, 0] < 3  # component 0 starts where the demos start
    guessed = GMMEstimator(3, kbins_refine=0, max_iter=1).fit(rows, time_column=0).mixture_
    assert guessed.means[0, 0] < 3  # what taking column 0 as time would have done
    named = GMMEstimator(3, kbins_refine=0, max_iter=1).fit(rows, time_column="x", columns=("x", "vx")).mixture_
    np.testing.assert_array_equal(named.means, guessed.means)
    with pytest.raises(GMMError, match="time_column 'u' is not among the columns"):
        GMMEstimator(3).fit(rows, time_column="u", columns=("x", "vx"))


def test_select_n_components_on_plain_arrays_with_column_names():
    demos = _demos(4)
    X = np.vstack(demos)
    demo = np.repeat(np.arange(4), [len(d) for d in demos])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the best K lies inside 1..6: no edge warning
        by_list = select_n_components(demos, range(1, 7), columns=("t", "x", "y"), inputs=("t",), target=("x", "y"))
    by_array = select_n_components(
        X, range(1, 7), columns=("t", "x", "y"), demo_index=demo, inputs=("t",), target=("x", "y")
    )
    np.testing.assert_array_equal(by_list.heldout_rmse, by_array.heldout_rmse)
    assert 1 < by_list.chosen < 6
    with pytest.warns(UserWarning, match=r"chosen K=2 is the largest of k_values 1..2"):
        select_n_components(X, [1, 2], columns=("t", "x", "y"), demo_index=demo, target=("x", "y"))
    with pytest.raises(GMMError, match="needs columns= naming each of them"):
        select_n_components(X, [1, 2], demo_index=demo)
    with pytest.raises(GMMError, match="needs demo_index="):
        select_n_components(X, [1, 2], columns=("t", "x", "y"))
    with pytest.raises(GMMError, match=r"inputs \['t'\] / target \['position'\] do not name columns"):
        select_n_components(X[:, 1:], [1, 2], columns=("x", "y"), demo_index=demo)


def test_main_names_at_the_top():
    import lfd

    for name in (
        "GMMEstimator",
        "Mixture",
        "GMR",
        "select_n_components",
        "RawDemos",
        "ProcessedDemos",
        "Demonstration",
        "load_map",
    ):
        assert getattr(lfd, name) is not None and name in lfd.__all__
    with pytest.raises(AttributeError):
        _ = lfd.no_such_name


def test_data_matrix_names_every_column():
    from lfd.data.matrix import DataMatrix
    from lfd.data.preprocess import PreprocessError

    with pytest.raises(PreprocessError, match=r"2 column names \['t', 'x'\] for 4 columns"):
        DataMatrix(np.zeros((5, 4)), ("t", "x"), np.zeros(5, dtype=int))
    with pytest.raises(PreprocessError, match=r"demo_index must have shape \(5,\)"):
        DataMatrix(np.zeros((5, 2)), ("t", "x"), np.zeros(4, dtype=int))
