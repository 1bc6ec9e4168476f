"""Incremental learning: sufficient statistics, incremental EM, the generative update, novelty, merging, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.mixture import GaussianMixture
from synthetic import make_demo, make_demos

from lfd.data.matrix import build_data_matrix
from lfd.data.preprocess import preprocess_demos, rescale_time
from lfd.io import LfdFileError, atomic_write_npz
from lfd.models import incremental as inc
from lfd.models import summary as summaries
from lfd.models.gmm import GMMEstimator, kbins_responsibilities
from lfd.models.gmr import GMR
from lfd.models.mixture import GMMError, Mixture, SufficientStatistics

VARIABLES = ("t", "position", "velocity", "obstacle_distance", "goal_delta")
N_SAMPLES = 60


def _processed(demos, duration):
    """Each demo preprocessed on its own, then put on the time base ``duration`` (what an update expects)."""
    return [rescale_time(preprocess_demos([d], n_samples=N_SAMPLES, filter="savgol")[0], duration) for d in demos]


@pytest.fixture(scope="module")
def task1():
    """Twelve task-1 demos on one time base: DataMatrix of 9 training and 3 held-out demos."""
    demos = make_demos(1, n_demos=12, seed=40, noise=0.002)
    data = build_data_matrix(preprocess_demos(demos, n_samples=N_SAMPLES, filter="savgol"), VARIABLES)
    return data.subset(range(9)), data.subset(range(9, 12))


@pytest.fixture(scope="module")
def model(task1):
    return GMMEstimator(4).fit(task1[0]).mixture_


def _reference_m_step(X, resp, reg_covar):
    """The batch M-step written out per component (paper eq. 7)."""
    nk = resp.sum(axis=0)
    means = np.array([(resp[:, k, None] * X).sum(axis=0) / nk[k] for k in range(resp.shape[1])])
    covs = np.array(
        [
            (resp[:, k, None] * (X - means[k])).T @ (X - means[k]) / nk[k] + reg_covar * np.eye(X.shape[1])
            for k in range(resp.shape[1])
        ]
    )
    return nk / nk.sum(), means, covs


# --------------------------------------------------------------------------------------------- statistics
def test_statistics_reproduce_the_batch_m_step(task1, model):
    X = task1[0].X
    resp = np.random.default_rng(0).dirichlet(np.ones(5), size=len(X))
    for got, want in zip(SufficientStatistics.from_data(X, resp).m_step(1e-6), _reference_m_step(X, resp, 1e-6)):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-10)
    # A fitted model keeps the statistics of its final E-step, and the summary adds up to the same rows.
    stats = model.statistics
    expect = SufficientStatistics.from_data(X, model.responsibilities(X))
    for name in ("counts", "sums", "outer"):
        np.testing.assert_allclose(getattr(stats, name), getattr(expect, name), rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(
            getattr(model.summary, name).sum(axis=0), getattr(stats, name).sum(axis=0), rtol=1e-12
        )
    assert stats.total == pytest.approx(len(X))
    spec = model.info["summary"]
    assert model.summary.n_groups <= min(spec["n_bins"] * spec["cells_per_bin"], len(X))
    # The M-step of the kept statistics is one more EM step from a converged fit: it barely moves the model.
    w, m, c = stats.m_step(1e-6)
    assert np.abs(m - model.means).max() < 0.05 and np.abs(w - model.weights).max() < 0.01


@pytest.mark.parametrize("rows_per_bin", [6, 50])
def test_summary_keeps_rows_up_to_its_cells_per_bin_and_merges_by_ward_beyond(monkeypatch, rows_per_bin):
    """Lossless while a time bin holds no more rows than cells_per_bin; beyond, the greedy agglomeration of all
    bins at once (rows, and weighted cells) makes the same cells as scipy's Ward linkage bin by bin, and the
    totals are kept."""

    rng = np.random.default_rng(3)
    n = 20 * rows_per_bin
    X = np.column_stack([np.repeat(np.arange(20) + 0.5, rows_per_bin), rng.normal(size=(n, 3))])  # 20 bins
    rows = SufficientStatistics.of_rows(X)
    kept = summaries.summarise(rows, 0, [0.0, 20.0], 20, cells_per_bin=rows_per_bin)
    assert kept.n_groups == n
    np.testing.assert_allclose(np.sort(kept.sums, axis=0), np.sort(X, axis=0))
    cap = rows_per_bin // 2
    padded = summaries.summarise(rows, 0, [0.0, 20.0], 20, cells_per_bin=cap)  # all bins at once
    weighted = SufficientStatistics(np.ones(n) * 2.0, 2.0 * X, 2.0 * rows.outer)
    slow = summaries.summarise(weighted, 0, [0.0, 20.0], 20, cells_per_bin=cap)  # weighted cells, the same loop
    monkeypatch.setattr(summaries, "WARD_PADDED_WIDTH", 0)
    fast = summaries.summarise(rows, 0, [0.0, 20.0], 20, cells_per_bin=cap)  # scipy's linkage, bin by bin
    assert fast.n_groups == slow.n_groups == padded.n_groups == 20 * cap
    key = lambda c: np.lexsort(c.means.T[::-1])
    np.testing.assert_allclose(fast.means[key(fast)], slow.means[key(slow)], atol=1e-12)
    np.testing.assert_allclose(fast.means[key(fast)], padded.means[key(padded)], atol=1e-12)
    for name in ("counts", "sums", "outer"):
        np.testing.assert_allclose(getattr(fast, name).sum(axis=0), getattr(rows, name).sum(axis=0), rtol=1e-12)
    # Every bin keeps its own rows: no cell mixes two bins.
    t = X[:, 0]
    assert np.all(np.abs(fast.outer[:, 0, 0] / fast.counts - fast.means[:, 0] ** 2) < 1e-9 * t.max() ** 2)


def test_a_fits_summary_and_statistics_are_made_when_first_asked_for_from_the_rows_as_they_were():
    """The fit keeps a copy of its rows and agglomerates them the first time the summary is needed, and makes the
    statistics of its final E-step when they are first needed: changing the caller's array afterwards changes
    nothing, and each is made once."""
    rng = np.random.default_rng(4)
    X = np.column_stack([np.tile(np.linspace(0.0, 10.0, 60), 12), rng.normal(size=(720, 2))])
    demo = np.repeat(np.arange(12), 60)
    rows = X.copy()
    model = GMMEstimator(3).fit(X, demo, time_column=0).mixture_
    X[:] = 0.0
    stats = model.statistics
    expected = SufficientStatistics.from_data(rows, model.responsibilities(rows))
    for name in ("counts", "sums", "outer"):
        np.testing.assert_array_equal(getattr(stats, name), getattr(expected, name))
    assert model.statistics is stats
    summary = model.summary
    spec = model.info["summary"]
    expected = summaries.summarise(SufficientStatistics.of_rows(rows), 0, spec["t_range"], spec["n_bins"])
    for name in ("counts", "sums", "outer"):
        np.testing.assert_array_equal(getattr(summary, name), getattr(expected, name))
    assert model.summary is summary and summary.n_groups < len(rows)


def test_grown_summary_is_the_batch_summary_while_it_holds_every_row(task1):
    """With at most cells_per_bin demos and one row per bin, the summary of a model grown one demo at a time holds
    exactly the rows, whatever the order: the update revisits the same data a batch fit sees."""
    train = task1[0]
    batch = GMMEstimator(3).fit(train.subset(range(5))).mixture_.summary
    for order in ([0, 1, 2, 3, 4], [4, 2, 0, 3, 1]):
        est = GMMEstimator(3)
        for i in order:
            est.partial_fit(train.subset([i]), novelty=False, merge=False)
        grown = est.mixture_.summary
        assert grown.n_groups == batch.n_groups == 5 * N_SAMPLES
        key = lambda c: np.lexsort(c.sums.T[::-1])
        np.testing.assert_allclose(grown.sums[key(grown)], batch.sums[key(batch)], rtol=1e-12, atol=1e-12)


def test_statistics_of_a_union_are_the_sum_of_its_parts(task1, model):
    X = task1[0].X
    resp = model.responsibilities(X)
    cut = len(X) // 3
    whole = SufficientStatistics.from_data(X, resp)
    parts = SufficientStatistics.from_data(X[:cut], resp[:cut]) + SufficientStatistics.from_data(X[cut:], resp[cut:])
    for name in ("counts", "sums", "outer"):
        np.testing.assert_allclose(getattr(parts, name), getattr(whole, name), rtol=1e-12, atol=1e-12)
    # Rows as their own groups, grouped by component (hard), give the statistics of the hard assignment.
    labels = resp.argmax(axis=1)
    hard = SufficientStatistics.of_rows(X).grouped(labels)
    np.testing.assert_allclose(
        hard.outer, SufficientStatistics.from_data(X, np.eye(4)[labels]).outer, rtol=1e-12, atol=1e-12
    )
    scaled = whole.scaled(0.25)
    np.testing.assert_allclose(scaled.m_step(1e-6)[2], whole.m_step(1e-6)[2], rtol=1e-9)  # M-step scale-free
    with pytest.raises(GMMError, match="negative count"):
        SufficientStatistics(-np.ones(2), np.zeros((2, 3)), np.zeros((2, 3, 3)))
    with pytest.raises(GMMError, match="cannot be added"):
        whole + SufficientStatistics.zeros(3, X.shape[1])


def test_responsibilities_sum_to_one_for_rows_and_cells(task1, model):
    X = task1[1].X
    resp, stats, entropy = inc.block_posterior(model, X)
    np.testing.assert_allclose(resp.sum(axis=1), 1.0, rtol=1e-12)
    assert entropy >= 0 and stats.total == pytest.approx(len(X))
    cell_resp, cell_stats, _ = inc.block_posterior(model, model.summary)
    np.testing.assert_allclose(cell_resp.sum(axis=1), 1.0, rtol=1e-12)
    assert cell_stats.total == pytest.approx(model.summary.total)
    # A cell of one row is that row.
    single = inc.block_posterior(model, SufficientStatistics.of_rows(X))[0]
    np.testing.assert_allclose(single, resp, atol=1e-9)


# --------------------------------------------------------------------------------------------- EM
def test_incremental_em_over_demos_converges_to_the_batch_em_optimum(task1):
    data = task1[0].subset(range(4))
    X = data.X
    resp0 = kbins_responsibilities(X, 3, data.demo_index, 0)
    start = inc.mixture_from_statistics(SufficientStatistics.from_data(X, resp0), 1e-6, data.columns)
    result = inc.em_on_blocks(start, [data.demo(i) for i in range(data.n_demos)], tol=1e-10, max_iter=2000)
    prec = np.linalg.inv(start.covariances)
    batch = GaussianMixture(
        3,
        covariance_type="full",
        reg_covar=1e-6,
        tol=1e-10,
        max_iter=2000,
        weights_init=start.weights,
        means_init=start.means,
        precisions_init=0.5 * (prec + prec.transpose(0, 2, 1)),
    ).fit(X)
    assert result.converged and batch.converged_
    np.testing.assert_allclose(result.mixture.weights, batch.weights_, atol=1e-6)
    np.testing.assert_allclose(result.mixture.means, batch.means_, atol=1e-5)
    np.testing.assert_allclose(result.mixture.covariances, batch.covariances_, atol=1e-6)
    h = result.bound_history
    assert np.all(np.diff(h) >= -1e-9 * np.abs(h[1:]))
    # At convergence every q is the posterior: the free energy is the log-likelihood (less the regulariser's
    # penalty, which the bound includes).
    mix = result.mixture
    penalty = 0.5e-6 * sum(mix.statistics.counts[k] * np.trace(np.linalg.inv(mix.covariances[k])) for k in range(3))
    assert h[-1] == pytest.approx(mix.log_likelihood(X).sum() - penalty, rel=1e-8)


def test_update_free_energy_never_decreases(task1, model):
    new = task1[1]
    for method in inc.METHODS:
        est = GMMEstimator(4)
        est.mixture_ = model
        est.partial_fit(new, method=method, forgetting=0.7)
        h = est.log_likelihood_history_
        assert 2 <= len(h) <= est.n_iter_ + 1, method
        assert np.all(np.diff(h) >= -1e-9 * np.abs(h[1:])), method
        assert est.mixture_.statistics.n_components == est.mixture_.n_components


def test_update_with_no_new_rows_changes_nothing(task1, model):
    est = GMMEstimator(4)
    est.mixture_ = model
    empty = np.empty((0, model.n_features))
    for method in inc.METHODS:
        est.partial_fit(empty, method=method, forgetting=0.5)
        assert est.mixture_ is model and est.update_report_.n_rows == 0
    assert "updates" not in model.info


def test_counts_follow_the_forgetting_factor(task1, model):
    new = task1[1]
    for method in ("em", "direct"):
        mix, report = inc.update(
            model, new.X, new.demo_index, method=method, forgetting=0.5, novelty=False, merge=False
        )
        assert mix.statistics.total == pytest.approx(0.5 * model.statistics.total + len(new.X), rel=1e-9)
        assert mix.summary.total == pytest.approx(mix.statistics.total, rel=1e-9)
        np.testing.assert_allclose(mix.summary.sums.sum(axis=0), mix.statistics.sums.sum(axis=0), rtol=1e-9)
        # The model is the M-step of what it keeps.
        np.testing.assert_allclose(mix.means, mix.statistics.m_step(1e-6)[1], rtol=1e-12)
        assert report.n_demos == 3 and mix.info["updates"][-1]["forgetting"] == 0.5
    mix, report = inc.update(
        model, new.X, new.demo_index, method="generative", forgetting=0.5, novelty=False, merge=False
    )
    assert report.n_generated == round(0.5 * model.statistics.total)
    assert mix.statistics.total == pytest.approx(report.n_generated + len(new.X), rel=1e-9)


def test_forgetting_on_novelty_applies_only_to_a_poorly_explained_demo(task1, model):
    new = task1[1].subset([0])
    kept, report = inc.update(model, new.X, forgetting=0.1, forget="on_novelty", novelty=False, merge=False)
    assert report.forgetting == 1.0 and kept.statistics.total == pytest.approx(model.statistics.total + len(new.X))
    odd = new.X.copy()
    odd[:, 2] += 3.0  # the same demo 3 m aside: poorly explained
    moved, report = inc.update(model, odd, forgetting=0.1, forget="on_novelty", novelty=False, merge=False)
    assert report.forgetting == 0.1
    assert moved.statistics.total == pytest.approx(0.1 * model.statistics.total + len(odd))
    with pytest.raises(GMMError, match="forget must be one of"):
        inc.update(model, new.X, forget="sometimes")


def test_generative_update_matches_the_batch_fit_in_expectation():
    """Two well-separated clusters: the generative update's means over R seeds against the batch fit on all rows.

    With hard assignments the samples of component k are n_k draws from N(mu_k, Sigma_k) fitted on the old rows,
    so the updated mean is unbiased for the batch mean of old and new rows, with standard error
    sqrt(diag Sigma_k / n_k) * n_k / (n_k + m_k) per update (m_k new rows) and that over sqrt(R) for the average:
    4 standard errors is the tolerance (a false alarm once in ~16,000 per coordinate).
    """
    rng = np.random.default_rng(3)
    centres = np.array([[0.0, 0.0], [8.0, 3.0]])
    old = np.vstack([c + rng.normal(size=(300, 2)) @ np.diag([1.0, 0.5]) for c in centres])
    new = np.vstack([c + 0.5 + rng.normal(size=(60, 2)) @ np.diag([1.0, 0.5]) for c in centres])
    model = GMMEstimator(2, init="kmeans").fit(old).mixture_
    batch = GMMEstimator(2, init="kmeans").fit(np.vstack([old, new])).mixture_
    order = np.argsort(model.means[:, 0])
    batch_means = batch.means[np.argsort(batch.means[:, 0])]
    R = 20
    means = []
    for seed in range(R):
        mix, report = inc.update(model, new, method="generative", novelty=False, merge=False, random_state=seed)
        means.append(mix.means[np.argsort(mix.means[:, 0])])
        assert report.n_generated == len(old)
    means = np.array(means)
    n_k = model.weights[order] * len(old)
    se = (
        np.sqrt(np.diagonal(model.covariances[order], axis1=1, axis2=2) / n_k[:, None])
        * (n_k / (n_k + 60))[:, None]
        / np.sqrt(R)
    )
    assert np.all(np.abs(means.mean(axis=0) - batch_means) < 4 * se), (means.mean(axis=0) - batch_means) / se
    # ... and single updates do scatter by about that standard error, so the test could fail.
    assert means.std(axis=0).max() > 0.3 * se.max() * np.sqrt(R)


# --------------------------------------------------------------------------------------------- novelty, merging
def test_novelty_adds_components_for_an_out_of_distribution_demo_only(model):
    duration = model.statistics.sums[:, 0].sum() / model.statistics.total * 2  # t is uniform on 0 .. duration
    in_dist = build_data_matrix(_processed([make_demo(1, 901, noise=0.002)], duration), VARIABLES).X
    moved = build_data_matrix(_processed([make_demo(3, 902, noise=0.002)], duration), VARIABLES).X
    found = inc.novelty_test(model, np.vstack([in_dist, moved]), np.repeat([0, 1], N_SAMPLES))
    assert found.fraction[0] <= inc.NOVELTY_FRACTION < 0.9 < found.fraction[1]
    assert found.novel.tolist() == [False, True]
    same, report = inc.update(model, in_dist)
    assert report.added == 0 and same.n_components == model.n_components
    grown, report = inc.update(model, moved)
    # As many new components as the model spends on the unexplained share of its time span.
    lo, hi = model.info["summary"]["t_range"]
    width = np.median([np.sqrt(12 * c[0, 0]) for c in model.covariances])
    assert report.added == round(report.novelty_fraction[0] * (hi - lo) / width) >= 1
    assert grown.n_components == model.n_components + report.added - report.merged
    # The new components model the top gap the moved box opened: the new demo is explained far better.
    fixed, _ = inc.update(model, moved, novelty=False)
    assert grown.score(moved) > fixed.score(moved) + 5.0
    assert grown.means[:, 2].max() > 4.5 > model.means[:, 2].max()


def test_bhattacharyya_distance_against_the_closed_form_and_merge_threshold():
    def one_d(m1, v1, m2, v2):
        return 0.25 * np.log(0.25 * (v1 / v2 + v2 / v1 + 2)) + 0.25 * (m1 - m2) ** 2 / (v1 + v2)

    mix = Mixture([0.3, 0.3, 0.4], [[0.0], [0.8], [1.9]], [[[1.0]], [[1.0]], [[2.5]]])
    dist = inc.bhattacharyya_distances(mix)
    assert dist[0, 1] == pytest.approx(one_d(0.0, 1.0, 0.8, 1.0)) == pytest.approx(0.08)
    assert dist[1, 2] == pytest.approx(one_d(0.8, 1.0, 1.9, 2.5))
    np.testing.assert_allclose(dist, dist.T)
    # 0.08 < 0.1 merges; 0.8 -> 1.9 with the wider component is further.
    assert [(i, j) for _, i, j in inc.redundant_pairs(mix)] == [(0, 1)]
    apart = Mixture([0.5, 0.5], [[0.0], [1.0]], [[[1.0]], [[1.0]]])  # 1/8 = 0.125 > 0.1
    assert inc.redundant_pairs(apart) == []


def test_merging_removes_a_duplicated_component_only(task1, model):
    assert inc.redundant_pairs(model) == []
    stats = model.statistics
    dup = SufficientStatistics.concatenate([stats, stats.select([0])])
    dup = SufficientStatistics(
        np.r_[stats.counts[0] / 2, stats.counts[1:], stats.counts[0] / 2],
        np.vstack([stats.sums[:1] / 2, stats.sums[1:], stats.sums[:1] / 2]),
        np.concatenate([stats.outer[:1] / 2, stats.outer[1:], stats.outer[:1] / 2]),
    )
    doubled = inc.mixture_from_statistics(dup, 1e-6, model.columns, model.info)
    doubled.summary = model.summary
    assert [(i, j) for _, i, j in inc.redundant_pairs(doubled)] == [(0, 4)]
    new = task1[1]
    merged, report = inc.update(doubled, new.X, new.demo_index, novelty=False)
    assert report.merged == 1 and merged.n_components == model.n_components
    kept, report = inc.update(doubled, new.X, new.demo_index, novelty=False, merge=False)
    assert report.merged == 0 and kept.n_components == model.n_components + 1


# --------------------------------------------------------------------------------------------- growth vs batch
def test_one_demo_at_a_time_ends_within_one_percent_of_the_batch_fit():
    """10 demos added one at a time against the batch fit on the same 10 (5 seeds, 2 orders), 5-seed means.

    GMR position error: within 1 % of the batch fit's, and the order moves it by less than that. Held-out
    log-likelihood: EM's local optima move it by about 1 % between batch fits that differ only in their start
    (k-bins without Lloyd steps, k-means with three seeds), so the bound is 1 % or that spread, whichever is
    larger; both numbers are in the note.
    """

    def scores(mix, held):
        mean, _ = GMR(mix, ["t"], ["x", "y"]).predict(held.X[:, [0]])
        return mix.score(held.X), np.sqrt(np.mean(np.sum((mean - held.X[:, 1:3]) ** 2, axis=1)))

    batch, others, grown = [], [], {0: [], 1: []}
    for seed in range(5):
        demos = make_demos(1, n_demos=13, seed=100 * seed, noise=0.002)
        duration = preprocess_demos(demos[:1], n_samples=N_SAMPLES, filter="savgol")[0].duration
        data = build_data_matrix(_processed(demos, duration), VARIABLES)
        train, held = data.subset(range(10)), data.subset(range(10, 13))
        batch.append(scores(GMMEstimator(4).fit(train).mixture_, held))
        others.append(
            [
                scores(est.fit(train).mixture_, held)
                for est in [GMMEstimator(4, kbins_refine=0)]
                + [GMMEstimator(4, init="kmeans", random_state=s) for s in range(3)]
            ]
        )
        for o in grown:
            est = GMMEstimator(4)
            for i in np.random.default_rng(o).permutation(10) if o else range(10):
                est.partial_fit(train.subset([i]), novelty=False, merge=False)
            grown[o].append(scores(est.mixture_, held))
    batch = np.mean(batch, axis=0)
    runs = np.array([np.mean(grown[o], axis=0) for o in grown])
    rel = np.abs(runs - batch) / np.abs(batch)
    batch_spread = np.max(np.abs(np.mean(others, axis=0) - batch) / np.abs(batch), axis=0)
    assert np.all(rel[:, 1] < 0.01) and np.ptp(runs[:, 1]) / batch[1] < 0.01, rel
    assert np.all(rel[:, 0] <= max(0.01, batch_spread[0])), (rel, batch_spread)
    assert np.ptp(runs[:, 0]) / abs(batch[0]) <= max(0.01, batch_spread[0])


# --------------------------------------------------------------------------------------------- files, bad input
def test_model_file_keeps_statistics_and_summary(tmp_path, model):
    back = Mixture.load(model.save(tmp_path / "model.npz"))
    for name in ("counts", "sums", "outer"):
        np.testing.assert_array_equal(getattr(back.statistics, name), getattr(model.statistics, name))
        np.testing.assert_array_equal(getattr(back.summary, name), getattr(model.summary, name))
    assert back.info["summary"] == model.info["summary"]
    # Files from before the statistics load, without them; half a set of fields is refused.
    old = atomic_write_npz(
        tmp_path / "old.npz",
        "lfd.mixture/1",
        {
            "weights": model.weights,
            "means": model.means,
            "covariances": model.covariances,
            "columns": np.array(model.columns),
        },
    )
    assert Mixture.load(old).statistics is None and Mixture.load(old).summary is None
    half = atomic_write_npz(
        tmp_path / "half.npz",
        "lfd.mixture/1",
        {
            "weights": model.weights,
            "means": model.means,
            "covariances": model.covariances,
            "columns": np.array(model.columns),
            "stat_counts": model.statistics.counts,
            "stat_sums": model.statistics.sums,
        },
    )
    with pytest.raises(LfdFileError, match="half.npz: missing field 'stat_outer'"):
        Mixture.load(half)
    wrong = atomic_write_npz(
        tmp_path / "wrong.npz",
        "lfd.mixture/1",
        {
            "weights": model.weights,
            "means": model.means,
            "covariances": model.covariances,
            "columns": np.array(model.columns),
            "stat_counts": model.statistics.counts[:2],
            "stat_sums": model.statistics.sums[:2],
            "stat_outer": model.statistics.outer[:2],
        },
    )
    with pytest.raises(LfdFileError, match="wrong.npz: statistics are for 2 components"):
        Mixture.load(wrong)


def test_update_bad_input(task1, model):
    new = task1[1]
    bare = Mixture(model.weights, model.means, model.covariances, model.columns)
    with pytest.raises(GMMError, match="the model has no sufficient statistics"):
        inc.update(bare, new.X)
    no_summary = Mixture(model.weights, model.means, model.covariances, model.columns, statistics=model.statistics)
    with pytest.raises(GMMError, match="no summary of its data.*use method 'direct'"):
        inc.update(no_summary, new.X)
    assert inc.update(no_summary, new.X, method="direct")[1].n_rows == len(new.X)
    with pytest.raises(
        GMMError,
        match=r"new data have columns \(t, x, y, vx, vy, obstacle_distance, goal_dy, "
        r"goal_dx\), the model has \(t, x, y",
    ):
        inc.update(model, new.X, columns=new.columns[:-2] + ("goal_dy", "goal_dx"))
    with pytest.raises(GMMError, match=r"new data must have shape \(n, 8\)"):
        inc.update(model, new.X[:, :5])
    bad = new.X.copy()
    bad[3, 1] = np.inf
    with pytest.raises(GMMError, match="row 3 has a non-finite value \\(inf\\) in 'x'"):
        inc.update(model, bad)
    for kwargs, message in (
        (dict(method="online"), "update method must be one of em, direct, generative"),
        (dict(forgetting=0.0), r"forgetting must be a number in \(0, 1\]"),
        (dict(forgetting=1.5), r"forgetting must be a number in \(0, 1\]"),
        (dict(merge_threshold=-1), "merge_threshold must be a number > 0"),
        (dict(first_assignment="k-means"), "first_assignment must be"),
    ):
        with pytest.raises(GMMError, match=message):
            inc.update(model, new.X, **kwargs)
    # A model that records its time base refuses demos on another one.
    timed = Mixture(
        model.weights,
        model.means,
        model.covariances,
        model.columns,
        dict(model.info, duration=float(new.X[:, 0].max())),
        model.statistics,
        model.summary,
    )
    inc.update(timed, new.X, new.demo_index)
    stretched = new.X.copy()
    stretched[:, 0] *= 1.1
    with pytest.raises(
        GMMError,
        match=r"new demo 0 runs t = 0 \.\. [\d.]+ s, the model's time base is 0 \.\. "
        r"[\d.]+ s \(info\['duration'\]\); preprocess new demos onto the model's",
    ):
        inc.update(timed, stretched, new.demo_index)


def test_partial_fit_first_call_fits(task1):
    train = task1[0]
    est = GMMEstimator(3).partial_fit(train.subset([0]))
    ref = GMMEstimator(3).fit(train.subset([0]))
    np.testing.assert_array_equal(est.mixture_.means, ref.mixture_.means)
    est.partial_fit(train.subset([1, 2]))
    assert est.update_report_.n_demos == 2 and np.isnan(est.bic_)
    assert est.mixture_.statistics.total == pytest.approx(3 * N_SAMPLES)


# --------------------------------------------------------------------------------------------- pipeline, CLI
@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """A model file fitted by ``lfd fit`` on five task-1 demos, and files of new demos."""
    from lfd.cli.pipeline import fit_command
    from lfd.data import RawDemos

    folder = tmp_path_factory.mktemp("update")
    old = RawDemos(make_demos(1, n_demos=5, seed=60, noise=0.002)).save(folder / "old.npz")
    new = RawDemos(make_demos(1, n_demos=2, seed=70, noise=0.002)).save(folder / "new.npz")
    moved = RawDemos(make_demos(3, n_demos=2, seed=80, noise=0.002)).save(folder / "moved.npz")
    fit_command(old, folder / "model.npz", n_components=3, n_folds=2, n_samples=N_SAMPLES)
    return folder, folder / "model.npz", new, moved


def test_new_demos_are_preprocessed_onto_the_models_time_base(fitted):
    from lfd import pipeline

    _, model_path, new, _ = fitted
    model = Mixture.load(model_path)
    demos = make_demos(1, n_demos=2, seed=70, noise=0.002)
    processed = pipeline.preprocess_onto(model, demos)
    own = pipeline.preprocess(demos, n_samples=N_SAMPLES)  # what a fit of them alone would use
    for p in processed:
        assert p["t"][0] == 0.0 and p["t"][-1] == pytest.approx(model.info["duration"], rel=1e-12)
        assert len(p["t"]) == model.info["n_samples"] == N_SAMPLES
    assert abs(own[0].meta["common_duration"] - model.info["duration"]) > 0.01  # so the choice matters
    # Resampled over each demo's own trimmed span, only the time axis differs from the demos' own processing.
    np.testing.assert_allclose(processed[0].values, own[0].values, atol=1e-12)
    bare = Mixture(model.weights, model.means, model.covariances, model.columns, {"variables": ["t"]})
    with pytest.raises(ValueError, match="records no duration or n_samples"):
        pipeline.preprocess_onto(bare, demos)


def test_update_command_adds_demos_to_the_model_file(fitted, tmp_path):
    from lfd.cli.pipeline import update_command

    _, model_path, new, moved = fitted
    model = Mixture.load(model_path)
    summary = update_command(model_path, new, tmp_path / "m2.npz", forgetting=0.5, forget="always")
    m2 = Mixture.load(summary["out"])
    assert summary["n_new_demos"] == 2 and summary["added"] == 0 and m2.n_components == model.n_components
    assert m2.statistics.total == pytest.approx(0.5 * model.statistics.total + 2 * N_SAMPLES)
    assert m2.info["n_demos"] == 7 and m2.info["updates"][-1]["forgetting"] == 0.5
    assert m2.info["duration"] == model.info["duration"]
    summary = update_command(summary["out"], moved, tmp_path / "m3.npz")
    m3 = Mixture.load(summary["out"])
    assert summary["added"] >= 1 and m3.n_components == model.n_components + summary["added"] - summary["merged"]
    assert m3.info["map_names"] == ["task1", "task3"] and len(m3.info["updates"]) == 2


def test_lfd_update_bad_input_is_one_line_and_writes_nothing(fitted, tmp_path, capsys):
    from lfd.cli.main import main
    from lfd.data import RawDemos

    folder, model_path, new, _ = fitted
    model = Mixture.load(model_path)
    old_file = Mixture(model.weights, model.means, model.covariances, model.columns, model.info).save(
        tmp_path / "old_model.npz"
    )
    raw = RawDemos.load(new)
    d = raw[0]
    in_mm = RawDemos(
        [d.replace(units=tuple("mm" if n == "x" else u for n, u in zip(d.names, d.units)))], raw.meta
    ).save(tmp_path / "mm.npz")
    renamed = RawDemos([d.replace(names=tuple("px" if n == "x" else n for n in d.names))], raw.meta).save(
        tmp_path / "px.npz"
    )
    out = tmp_path / "out.npz"
    cases = [
        (["--model", old_file, "--demos", new], "the model keeps no sufficient statistics"),
        (["--model", model_path, "--demos", in_mm], "channel 'x' is in 'mm', the Turtlebot layout wants 'm'"),
        (["--model", model_path, "--demos", renamed], "has no channel 'x' of the Turtlebot layout"),
        (["--model", model_path, "--demos", new, "--forgetting", "0"], "--forgetting: 0.0 is below the minimum"),
        (["--model", model_path, "--demos", new, "--method", "online"], "invalid choice: 'online'"),
        (["--model", model_path, "--demos", new, "--forget", "never"], "invalid choice: 'never'"),
        (["--model", tmp_path / "none.npz", "--demos", new], "none.npz: no such file"),
    ]
    for argv, needle in cases:
        code = main(["update", *map(str, argv), "--out", str(out)])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and err[0].startswith("lfd update: error: "), err
        assert needle in err[0], err[0]
        assert not out.exists() and not list(tmp_path.glob(".out.npz*"))
    assert (
        main(
            [
                "update",
                "--model",
                str(model_path),
                "--demos",
                str(new),
                "--out",
                str(out),
                "--forgetting",
                "0.5",
                "--forget",
                "on_novelty",
            ]
        )
        == 0
    )
    updated = Mixture.load(out)
    # The new demos come from the model's own map: nothing novel, so nothing is forgotten.
    assert updated.statistics is not None and updated.info["updates"][-1]["forgetting"] == 1.0


def test_moved_box_map_change():
    from lfd.studies.incremental import moved_box
    from lfd.world.maps import MapError, load_map

    task1 = load_map("task1")
    moved = moved_box(task1, [0.0, -1.0])
    assert moved.name == "task1_moved" and moved.boxes[0].ymin == 0.0 and moved.boxes[0].ymax == 5.0
    assert moved.boxes[0].xmin == task1.boxes[0].xmin and task1.boxes[0].ymin == 1.0  # the original stays
    with pytest.raises(MapError, match="no obstacle 3 to move"):
        moved_box(task1, [0.0, -1.0], index=3)
    with pytest.raises(MapError, match="overlaps the start region"):
        moved_box(task1, [-1.5, 0.0])
    with pytest.raises(MapError, match="covers the goal"):
        moved_box(task1, [1.7, -1.0])
