"""DTW against a brute-force dynamic programme and an exhaustive search over warping paths."""

import numpy as np
import pytest

from lfd import metrics


def dtw_brute_force(a, b):
    """Textbook O(nm) double loop, no vectorisation: the oracle for the cost."""
    a = np.asarray(a, float).reshape(len(a), -1)
    b = np.asarray(b, float).reshape(len(b), -1)
    n, m = len(a), len(b)
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            cost = np.linalg.norm(a[i - 1] - b[j - 1])
            D[i, j] = cost + min(D[i - 1, j - 1], D[i - 1, j], D[i, j - 1])
    return D[n, m]


def all_warping_paths(n, m):
    """Every monotone path from (0, 0) to (n-1, m-1) with steps (1,0), (0,1), (1,1)."""

    def walk(i, j):
        if (i, j) == (n - 1, m - 1):
            yield [(i, j)]
            return
        for di, dj in ((1, 0), (0, 1), (1, 1)):
            if i + di < n and j + dj < m:
                for rest in walk(i + di, j + dj):
                    yield [(i, j)] + rest

    return walk(0, 0)


def check_path(path, n, m):
    assert tuple(path[0]) == (0, 0) and tuple(path[-1]) == (n - 1, m - 1)
    steps = np.diff(path, axis=0)
    assert np.all((steps >= 0) & (steps <= 1)) and np.all(steps.sum(axis=1) >= 1)


@pytest.mark.parametrize("seed", range(20))
def test_dtw_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    n, m, d = rng.integers(1, 12), rng.integers(1, 12), rng.integers(1, 4)
    a, b = rng.normal(size=(n, d)), rng.normal(size=(m, d))
    dist, path = metrics.dtw(a, b)
    assert dist == pytest.approx(dtw_brute_force(a, b), rel=1e-10, abs=1e-12)
    check_path(path, n, m)
    assert metrics.warping_path_cost(a, b, path) == pytest.approx(dist, rel=1e-10, abs=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_dtw_is_minimum_over_all_warping_paths(seed):
    rng = np.random.default_rng(100 + seed)
    n, m = rng.integers(2, 6), rng.integers(2, 6)
    a, b = rng.normal(size=n), rng.normal(size=m)
    best = min(metrics.warping_path_cost(a, b, np.array(p)) for p in all_warping_paths(n, m))
    dist, _ = metrics.dtw(a, b)
    assert dist == pytest.approx(best, rel=1e-12)


def test_dtw_invariants():
    rng = np.random.default_rng(7)
    a = rng.normal(size=(30, 2))
    dist, path = metrics.dtw(a, a)
    assert dist == 0.0 and np.array_equal(path, np.column_stack([np.arange(30)] * 2))
    b = rng.normal(size=(17, 2))
    assert metrics.dtw(a, b)[0] == pytest.approx(metrics.dtw(b, a)[0], rel=1e-12)
    # A signal sampled twice as often aligns with its decimation at zero cost.
    t = np.linspace(0, 1, 41)
    fast, slow = np.sin(4 * t), np.sin(4 * t[::2])
    assert metrics.dtw(fast, slow)[0] <= np.abs(fast[1::2] - slow[:-1]).sum() + 1e-12
    assert metrics.aligned_correlation(fast, slow, metrics.dtw(fast, slow)[1])[0] > 0.99


def test_dtw_bad_input():
    with pytest.raises(ValueError, match="dimension"):
        metrics.dtw(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="non-empty"):
        metrics.dtw(np.zeros(0), np.zeros(3))
    with pytest.raises(ValueError, match="non-finite"):
        metrics.dtw(np.array([0.0, np.nan]), np.zeros(3))


def test_path_metrics():
    square = np.array([[0, 0], [1, 0], [1, 1]], float)
    assert metrics.path_length(square) == pytest.approx(2.0)
    # The same path travelled at another speed has zero shape error.
    dense = metrics.resample_path(square, 57)
    assert metrics.path_rmse(dense, square) == pytest.approx(0.0, abs=1e-12)
    assert metrics.path_rmse(square + [0, 0.1], square) == pytest.approx(0.1)
    assert metrics.pearson(np.arange(5.0), 2 * np.arange(5.0) + 1) == pytest.approx(1.0)
