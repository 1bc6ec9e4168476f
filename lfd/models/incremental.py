"""Incremental learning: add demonstrations to a Gaussian mixture without the data it was fitted on.

The paper's future work (i). Besides its parameters a model keeps the :class:`~lfd.models.mixture.SufficientStatistics`
of the data it has seen -- per component the soft count N_k, the sum S_k of the rows and the sum Q_k of their outer
products, all the M-step of EM needs -- and a finer *summary* of the same kind: the rows grouped into cells, at
most :data:`~lfd.models.mixture.SUMMARY_CELLS_PER_BIN` (8) in each of :data:`~lfd.models.mixture.SUMMARY_BINS` (100)
time bins over the model's time span, the closest rows of a bin merged by Ward's criterion, each cell's count, sum
and outer-product sum (:func:`~lfd.models.summary.summarise`). Neither grows with the number of demonstrations; the
rows themselves are never needed again. The cells depend on the data alone, not on a model, so they do not go stale
as the components move (the summary tried before it: ``docs/notes/incremental-learning.md``).

Updates
-------
``"em"`` (default)
    Incremental EM (Neal & Hinton 1998, "A view of the EM algorithm that justifies incremental, sparse, and other
    variants") over blocks: the summary's cells (each cell's rows share one posterior, as in the compressed
    sub-clusters of Bradley, Fayyad & Reina 1998, "Scaling EM clustering to large databases") and one block per
    new demonstration. A sweep visits every block -- an E-step on it, then an M-step on the statistics of all
    blocks -- and neither step lowers the free energy F(q, theta) = sum_b E_q_b[log p(x_b, z | theta)] + H(q_b);
    sweeps stop when F changes by less than ``tol`` per row. So the old data are re-assigned to the components as
    they move, through their summary. EM is also run from a second start, k-bins (with Lloyd steps, as
    :class:`~lfd.models.gmm.GMMEstimator` starts) over the summary's cells and the new rows, and the run with the
    higher bound is kept: a model grown from its first demonstrations can sit in a poorer local optimum than a
    fit on everything, and the summary is what lets it start over without the data. The restart runs when the
    new rows make up at least :data:`RESTART_FRACTION` (10 %) of all rows after forgetting: a smaller addition
    moves the optimum little, and the warm start is already next to it (and a restart would double the cost).
``"direct"``
    Calinon & Billard's direct update (HRI 2007, "Incremental learning of gestures by imitation in a humanoid
    robot"): the old data's posterior is assumed unchanged, i.e. the per-component statistics are a frozen block;
    only the new demonstrations are visited.
``"generative"``
    Calinon & Billard's generative update: draw as many samples from the current model as it has seen (its total
    count times the forgetting factor) and run EM on them together with the new demos, started from the current
    model. Samples are drawn with ``reg_covar`` taken off every covariance, so that refitting does not add it
    again at every update.

The new demonstrations' rows are first assigned to components by time alone (the posterior under the mixture's
marginal over ``t``), as k-bins assigns rows at fit time: a model learnt from one or two demonstrations is so thin
across the path that the full posterior would hand a new demonstration's rows to components of other phases.
The sweeps that follow use the full posterior.

Forgetting
----------
A factor lambda in (0, 1]: every update multiplies the old statistics and summary by lambda before the new rows
enter, so a demonstration added u updates ago counts lambda^u times as much as a new one (per update, not per
demonstration: demos given in one update weigh alike). lambda = 1 keeps everything; with lambda < 1 the model
keeps about 1 / (1 - lambda) updates' worth of data and follows a changed world.

``forget="on_novelty"`` applies lambda only at an update that brings a poorly explained demo (the novelty test
below): a changed world is forgotten once, when it shows, and the demos of the new world that follow keep equal
weights instead of decaying like lambda^u (with lambda = 0.1 at every update the model of a new map is mostly its
last demo).

New components (:func:`novelty_test`)
-------------------------------------
A row is *explained* when some component k has it inside its 1 - ``alpha`` ellipsoid,
(x - mu_k)^T (Sigma_k + F)^{-1} (x - mu_k) <= chi2_D^{-1}(1 - alpha), with ``alpha`` = :data:`NOVELTY_ALPHA`
(1e-3: a row drawn from a component fails with probability 1e-3). F = diag((``floor`` s_d)^2) adds
:data:`NOVELTY_FLOOR` (20 %) of the mixture's overall standard deviation s_d in every dimension d: components
learnt from one demonstration are thin across the path, and without the floor the next demonstration of the same
new skill would count as novel wherever it runs a few centimetres aside (the floors compared:
``docs/notes/incremental-learning.md``). A new demonstration is *poorly explained*
when more than :data:`NOVELTY_FRACTION` (10 %) of its rows are unexplained; the unexplained rows of the poorly
explained demos then seed new components, cut into equal time bins (as k-bins cuts demos), before EM: as many as
the model spends on that much of its time span (the fraction of the span over the median time width of a
component, sqrt(12) sigma_t; round(K * fraction) for a model without ``t``), at least one.

Merging (:func:`redundant_pairs`)
---------------------------------
Two components are redundant when their Bhattacharyya distance is below :data:`MERGE_THRESHOLD` = 0.1, i.e.
their Bhattacharyya coefficient (the overlap integral of the square-rooted densities) exceeds exp(-0.1) = 0.90;
for equal covariances that is means less than 0.9 Mahalanobis units apart. They are merged by adding their
statistics -- exactly the moment-matched Gaussian of the two -- and EM runs on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.stats import chi2

from lfd.models.mixture import (
    LOG_2PI,
    SUMMARY_BINS,
    SUMMARY_CELLS_PER_BIN,
    GMMError,
    Mixture,
    SufficientStatistics,
    check_finite,
    single_threaded,
)
from lfd.models.summary import summarise

__all__ = [
    "NOVELTY_ALPHA",
    "NOVELTY_FLOOR",
    "NOVELTY_FRACTION",
    "MERGE_THRESHOLD",
    "RESTART_FRACTION",
    "METHODS",
    "BlockEM",
    "Novelty",
    "UpdateReport",
    "cell_log_joint",
    "block_posterior",
    "expected_log_likelihood",
    "mixture_from_statistics",
    "em_on_blocks",
    "sample",
    "novelty_test",
    "bhattacharyya_distances",
    "redundant_pairs",
    "update",
]

#: Tail probability of the chi-square test of :func:`novelty_test` (a row outside every component's 99.9 %
#: ellipsoid is unexplained).
NOVELTY_ALPHA = 1e-3
#: Fraction of the mixture's overall standard deviation added in quadrature to every component in the novelty test.
NOVELTY_FLOOR = 0.2
#: A demonstration with more than this fraction of unexplained rows gets new components.
NOVELTY_FRACTION = 0.1
#: Components closer than this Bhattacharyya distance are merged (coefficient above exp(-0.1) = 0.90).
MERGE_THRESHOLD = 0.1
METHODS = ("em", "direct", "generative")
#: When the forgetting factor applies: at every update, or only at one that brings a poorly explained demo.
FORGET = ("always", "on_novelty")
#: Lloyd steps of the k-bins restart (as GMMEstimator's kbins_refine).
LLOYD_STEPS = 5
#: The k-bins restart runs when the new rows are at least this fraction of all rows (after forgetting).
RESTART_FRACTION = 0.1
#: Components whose count falls below this fraction of the total are numerically empty and are dropped.
_EMPTY = 1e-9


# --------------------------------------------------------------------------------------------- EM on blocks
@dataclass(frozen=True)
class _Gaussians:
    """Mixture parameters in the form the E-step needs, built without :class:`Mixture`'s checks (the EM loop
    makes one per block visit): weights (K,), means (K, D), covariances (K, D, D), inverse Cholesky factors
    L^{-1} (K, D, D), precisions (K, D, D) and log-determinants (K,)."""

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    inv_chol: np.ndarray
    precisions: np.ndarray
    logdet: np.ndarray

    @classmethod
    def build(cls, weights, means, covariances, chol=None) -> _Gaussians:
        if chol is None:
            try:
                chol = np.linalg.cholesky(covariances)
            except np.linalg.LinAlgError:
                raise GMMError(
                    "the M-step of the update gave a covariance that is not positive definite; raise reg_covar"
                ) from None
        inv_chol = np.linalg.inv(chol)  # one batched call; per-component triangular solves cost more here
        return cls(
            weights,
            means,
            covariances,
            inv_chol,
            inv_chol.transpose(0, 2, 1) @ inv_chol,
            2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1),
        )

    @classmethod
    def of(cls, mixture: Mixture) -> _Gaussians:
        return cls.build(mixture.weights, mixture.means, mixture.covariances, mixture._chol)

    @classmethod
    def from_statistics(cls, stats: SufficientStatistics, reg_covar: float) -> _Gaussians:
        return cls.build(*stats.m_step(reg_covar))

    def marginal(self, cols: list) -> _Gaussians:
        return _Gaussians.build(self.weights, self.means[:, cols], self.covariances[:, cols][:, :, cols])

    @property
    def log_weights(self) -> np.ndarray:
        return np.log(np.maximum(self.weights, 1e-300))

    def mahalanobis(self, X: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distances (x_i - mu_k)^T Sigma_k^{-1} (x_i - mu_k), shape (n, K), computed as
        |L^{-1} (x - mu)|^2."""
        z = (X[None, :, :] - self.means[:, None, :]) @ self.inv_chol.transpose(0, 2, 1)  # (K, n, D)
        return np.einsum("knd,knd->nk", z, z)

    def row_log_joint(self, X: np.ndarray) -> np.ndarray:
        """log w_k + log N(x_i; mu_k, Sigma_k), shape (n, K)."""
        return self.log_weights - 0.5 * (self.mahalanobis(X) + self.means.shape[1] * LOG_2PI + self.logdet)

    def cell_log_joint(self, cells: SufficientStatistics) -> np.ndarray:
        # (m - mu)^T P (m - mu) + tr(P C) = tr(P E) - 2 m^T P mu + mu^T P mu with E = Q / N the cell's second
        # moment: one matrix product over all cells and components.
        d = self.means.shape[1]
        second = cells.outer / np.maximum(cells.counts, 1e-300)[:, None, None]
        p_mu = np.einsum("kde,ke->kd", self.precisions, self.means)
        quad = (
            second.reshape(cells.n_groups, d * d) @ self.precisions.reshape(-1, d * d).T
            - 2.0 * cells.means @ p_mu.T
            + np.einsum("kd,kd->k", self.means, p_mu)
        )
        return self.log_weights - 0.5 * (quad + d * LOG_2PI + self.logdet)

    def to_mixture(self, columns, info, statistics=None) -> Mixture:
        return Mixture(self.weights, self.means, self.covariances, columns, info, statistics=statistics)


def cell_log_joint(cells: SufficientStatistics, mixture: Mixture) -> np.ndarray:
    """Mean over each cell's rows of log w_k + log N(x; mu_k, Sigma_k), shape (C, K).

    For a cell with mean m and covariance C (from its statistics) that is
    log w_k - 1/2 (D log 2 pi + log|Sigma_k| + (m - mu_k)^T Sigma_k^{-1} (m - mu_k) + tr(Sigma_k^{-1} C));
    for a single row (C = 0) the ordinary log joint.
    """
    return _Gaussians.of(mixture).cell_log_joint(cells)


def _logsumexp_rows(a: np.ndarray) -> np.ndarray:
    """log sum_k exp(a_ik), shape (n, 1): scipy's logsumexp costs more than the E-step of a small block."""
    top = a.max(axis=1, keepdims=True)
    return top + np.log(np.exp(a - top).sum(axis=1, keepdims=True))


def _posterior(params: _Gaussians, block) -> tuple[np.ndarray, SufficientStatistics, float]:
    if isinstance(block, SufficientStatistics):
        lj, weight = params.cell_log_joint(block), block.counts
    else:
        lj, weight = params.row_log_joint(block), None
    log_resp = lj - _logsumexp_rows(lj)
    resp = np.exp(log_resp)
    entropy = -(resp * log_resp).sum(axis=1)
    if weight is None:
        return resp, SufficientStatistics.from_data(block, resp), float(entropy.sum())
    return resp, block.weighted(resp), float(weight @ entropy)


def block_posterior(mixture: Mixture, block) -> tuple[np.ndarray, SufficientStatistics, float]:
    """E-step of one block: rows (n, D) or cells (SufficientStatistics).

    Returns the responsibilities (n or C, K), the block's statistics under them and the entropy of its posterior
    summed over its rows [nats] (a cell's rows share one posterior, so a cell counts its entropy once per row).
    """
    return _posterior(_Gaussians.of(mixture), block)


def _expected_log_likelihood(stats: SufficientStatistics, params: _Gaussians) -> float:
    n, s, q = stats.counts, stats.sums, stats.outer
    mu = params.means
    cross = s[:, :, None] * mu[:, None, :]
    scatter = q - cross - cross.transpose(0, 2, 1) + n[:, None, None] * mu[:, :, None] * mu[:, None, :]
    trace = np.einsum("kde,ked->k", params.precisions, scatter)
    d = mu.shape[1]
    return float(np.sum(n * params.log_weights - 0.5 * n * (d * LOG_2PI + params.logdet) - 0.5 * trace))


def expected_log_likelihood(stats: SufficientStatistics, mixture: Mixture) -> float:
    """E_q[log p(x, z | theta)] summed over the rows behind ``stats``, from the statistics alone [nats].

    sum_k N_k log w_k - N_k/2 (D log 2 pi + log|Sigma_k|) - 1/2 tr(Sigma_k^{-1} M_k), with M_k the scatter about
    mu_k, Q_k - S_k mu_k^T - mu_k S_k^T + N_k mu_k mu_k^T.
    """
    return _expected_log_likelihood(stats, _Gaussians.of(mixture))


def mixture_from_statistics(
    stats: SufficientStatistics, reg_covar: float, columns: Sequence[str], info: dict | None = None
) -> Mixture:
    """The M-step: the mixture whose parameters maximise the expected likelihood of ``stats`` (kept with it)."""
    weights, means, covs = stats.m_step(reg_covar)
    try:
        return Mixture(weights, means, covs, columns, info, statistics=stats)
    except GMMError as exc:
        raise GMMError(f"the M-step of the update gave an invalid model ({exc}); raise reg_covar") from None


@dataclass
class BlockEM:
    """Result of :func:`em_on_blocks`.

    Attributes
    ----------
    mixture : Mixture
        The M-step of the prior plus every block's statistics; ``mixture.statistics`` is that sum.
    block_statistics : list of SufficientStatistics
        Each block's statistics at its last E-step.
    bound_history : ndarray, shape (n_sweeps + 1,)
        After the first E-step and after every sweep [nats]: the free energy (up to the constant entropy of the
        prior's rows) less the penalty reg_covar/2 sum_k N_k tr(Sigma_k^{-1}) that makes the regularised M-step
        its maximiser; non-decreasing in practice (the E-step maximises the free energy, not the penalty).
    n_sweeps : int
    converged : bool
    """

    mixture: Mixture
    block_statistics: list
    bound_history: np.ndarray
    n_sweeps: int
    converged: bool


def em_on_blocks(
    mixture: Mixture,
    blocks: Sequence,
    prior: SufficientStatistics | None = None,
    *,
    reg_covar: float = 1e-6,
    tol: float = 1e-3,
    max_iter: int = 100,
    init_columns: Sequence | None = None,
) -> BlockEM:
    """Incremental EM (Neal & Hinton 1998) over ``blocks``, with frozen ``prior`` statistics.

    Every block is first given its posterior under ``mixture``; a sweep then visits the blocks in order, each
    visit an E-step on that block followed by an M-step on the prior plus all blocks. It stops when the free
    energy changes by less than ``tol`` per row of the blocks, or after ``max_iter`` sweeps. With no prior and
    blocks of rows, the fixed points are those of batch EM on all the rows. (Not limited to one BLAS thread
    itself: :func:`update` is, once for all its EM runs.)

    Parameters
    ----------
    mixture : Mixture
        Starting parameters, K components over D columns.
    blocks : sequence of ndarray (n_b, D) or SufficientStatistics (cells)
    prior : SufficientStatistics, optional
        Statistics of rows that are not revisited (K x D).
    init_columns : sequence, optional
        Per block, None or the columns whose marginal gives that block its first posterior (e.g. ``[0]`` for
        time) instead of the full posterior. Any first posterior is allowed; the sweeps never lower F.
    """
    k, d = mixture.n_components, mixture.n_features
    prior = SufficientStatistics.zeros(k, d) if prior is None else prior
    init_columns = [None] * len(blocks) if init_columns is None else list(init_columns)
    n_rows = sum(b.total if isinstance(b, SufficientStatistics) else len(b) for b in blocks)
    if n_rows == 0:
        raise GMMError("incremental EM needs at least one row")
    params = _Gaussians.of(mixture)
    stats, entropy = [], []
    for block, cols in zip(blocks, init_columns):
        if cols is None or isinstance(block, SufficientStatistics):
            _, s, h = _posterior(params, block)
        else:
            resp, _, h = _posterior(params.marginal(list(cols)), block[:, list(cols)])
            s = SufficientStatistics.from_data(block, resp)
        stats.append(s)
        entropy.append(h)

    def total():
        return SufficientStatistics._trusted(
            *(sum((getattr(s, name) for s in stats), getattr(prior, name)) for name in ("counts", "sums", "outer"))
        )

    def bound(stats_, params_):
        # The free energy less the regulariser's penalty reg/2 sum_k N_k tr(Sigma_k^{-1}): the objective whose
        # maximiser over theta is the M-step with reg_covar on the diagonal.
        penalty = 0.5 * reg_covar * stats_.counts @ np.trace(params_.precisions, axis1=1, axis2=2)
        return _expected_log_likelihood(stats_, params_) + sum(entropy) - penalty

    history = [bound(total(), params)]
    params = _Gaussians.from_statistics(total(), reg_covar)
    converged = False
    sweeps = 0
    for sweeps in range(1, int(max_iter) + 1):
        # Neal & Hinton's incremental variant: an M-step after the E-step of every block.
        for b, block in enumerate(blocks):
            _, stats[b], entropy[b] = _posterior(params, block)
            current = total()
            params = _Gaussians.from_statistics(current, reg_covar)
        history.append(bound(current, params))
        if abs(history[-1] - history[-2]) < tol * n_rows:
            converged = True
            break
    final = mixture_from_statistics(total(), reg_covar, mixture.columns, mixture.info)
    return BlockEM(final, stats, np.array(history), sweeps, converged)


# --------------------------------------------------------------------------------------------- sampling
def sample(mixture: Mixture, n: int, rng: np.random.Generator, deflate: float = 0.0) -> np.ndarray:
    """``n`` rows (n, D) drawn from the mixture (component counts multinomial in the weights), each component's
    covariance less ``deflate`` on its diagonal (clipped to stay positive semi-definite)."""
    counts = rng.multinomial(int(n), mixture.weights)
    rows = []
    for k, c in enumerate(counts):
        if not c:
            continue
        vals, vecs = np.linalg.eigh(mixture.covariances[k] - deflate * np.eye(mixture.n_features))
        root = vecs * np.sqrt(np.maximum(vals, 0.0))
        rows.append(mixture.means[k] + rng.standard_normal((c, mixture.n_features)) @ root.T)
    return np.vstack(rows) if rows else np.empty((0, mixture.n_features))


# --------------------------------------------------------------------------------------------- novelty
@dataclass
class Novelty:
    """Result of :func:`novelty_test`.

    Attributes
    ----------
    unexplained : ndarray of bool, shape (N,)
        Rows outside every component's ellipsoid.
    fraction : ndarray, shape (n_demos,)
        Fraction of each demo's rows that are unexplained (demos in the order of their first row).
    novel : ndarray of bool, shape (n_demos,)
        Demos whose fraction exceeds the threshold.
    threshold : float
        The chi-square quantile the squared Mahalanobis distance is compared with.
    demos : ndarray of int
        The demo labels, in the order of ``fraction``.
    """

    unexplained: np.ndarray
    fraction: np.ndarray
    novel: np.ndarray
    threshold: float
    demos: np.ndarray


def _overall_std(mixture: Mixture) -> np.ndarray:
    """Standard deviation of the mixture as a whole in every dimension, shape (D,)."""
    w, mu = mixture.weights, mixture.means
    mean = w @ mu
    second = np.einsum("k,kd->d", w, np.diagonal(mixture.covariances, axis1=1, axis2=2) + mu**2)
    return np.sqrt(np.maximum(second - mean**2, 0.0))


def _demo_groups(demo_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Demo labels in the order of their first row, and every row's position in that order."""
    labels, first, inverse = np.unique(demo_index, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return labels[order], rank[inverse]


def novelty_test(
    mixture: Mixture,
    X: np.ndarray,
    demo_index: np.ndarray | None = None,
    *,
    alpha: float = NOVELTY_ALPHA,
    floor: float = NOVELTY_FLOOR,
    fraction: float = NOVELTY_FRACTION,
) -> Novelty:
    """Which rows no component explains, and which demos are poorly explained (see the module docstring)."""
    X = np.asarray(X, dtype=float)
    demo_index = np.zeros(len(X), dtype=int) if demo_index is None else np.asarray(demo_index)
    d = mixture.n_features
    threshold = float(chi2.ppf(1.0 - alpha, d))
    floor_cov = np.diag((floor * _overall_std(mixture)) ** 2)
    widened = _Gaussians.build(mixture.weights, mixture.means, mixture.covariances + floor_cov)
    unexplained = widened.mahalanobis(X).min(axis=1) > threshold
    labels, group = _demo_groups(demo_index)
    frac = np.bincount(group, weights=unexplained, minlength=len(labels)) / np.bincount(group, minlength=len(labels))
    return Novelty(unexplained, frac, frac > fraction, threshold, labels)


def _n_new_components(mixture: Mixture, fraction: float, t_range) -> int:
    """How many components the unexplained ``fraction`` of a demo deserves: as many as the model spends on that
    much time -- the fraction of the time span over the typical time width of a component, sqrt(12) times its
    standard deviation in t (a component over an interval of width w has sigma = w / sqrt(12)); without ``t``,
    that fraction of K."""
    if "t" not in mixture.columns:
        return max(1, int(round(mixture.n_components * fraction)))
    t = mixture.columns.index("t")
    width = float(np.median(np.sqrt(12.0 * mixture.covariances[:, t, t])))
    return max(1, int(round(fraction * (float(t_range[1]) - float(t_range[0])) / width)))


def _add_components(
    mixture: Mixture, prior_counts: np.ndarray, rows: np.ndarray, n_new: int, floor: float, reg_covar: float
) -> Mixture:
    """The mixture with ``n_new`` components seeded from ``rows`` (equal time bins), weighted by row counts
    against the old components' ``prior_counts``."""
    t_col = mixture.columns.index("t") if "t" in mixture.columns else None
    order = np.argsort(rows[:, t_col], kind="stable") if t_col is not None else np.arange(len(rows))
    chunks = [rows[idx] for idx in np.array_split(order, min(n_new, len(rows)))]
    floor_cov = np.diag((floor * _overall_std(mixture)) ** 2) + reg_covar * np.eye(mixture.n_features)
    means = np.array([c.mean(axis=0) for c in chunks])
    covs = np.array(
        [(np.cov(c.T, bias=True).reshape(mixture.n_features, -1) if len(c) > 1 else 0.0) + floor_cov for c in chunks]
    )
    counts = np.concatenate([prior_counts, [len(c) for c in chunks]])
    return Mixture(
        counts / counts.sum(),
        np.vstack([mixture.means, means]),
        np.concatenate([mixture.covariances, covs]),
        mixture.columns,
        mixture.info,
    )


# --------------------------------------------------------------------------------------------- merging
def bhattacharyya_distances(mixture: Mixture) -> np.ndarray:
    """Bhattacharyya distance between every pair of components, shape (K, K), zero on the diagonal.

    D_B = 1/8 dmu^T S^{-1} dmu + 1/2 log(|S| / sqrt(|S_i| |S_j|)), S = (S_i + S_j) / 2.
    """
    mu, cov = mixture.means, mixture.covariances
    pooled = 0.5 * (cov[:, None] + cov[None, :])
    diff = mu[:, None] - mu[None, :]
    maha = np.einsum("ijd,ijd->ij", diff, np.linalg.solve(pooled, diff[..., None])[..., 0])
    logdet = np.linalg.slogdet(pooled)[1]
    own = 2.0 * np.log(np.diagonal(mixture._chol, axis1=1, axis2=2)).sum(axis=1)
    dist = maha / 8.0 + 0.5 * (logdet - 0.5 * (own[:, None] + own[None, :]))
    np.fill_diagonal(dist, 0.0)
    return np.maximum(dist, 0.0)


def redundant_pairs(mixture: Mixture, threshold: float = MERGE_THRESHOLD) -> list[tuple[float, int, int]]:
    """Pairs (distance, i, j), i < j, whose Bhattacharyya distance is below ``threshold``, closest first."""
    dist = bhattacharyya_distances(mixture)
    i, j = np.triu_indices(mixture.n_components, k=1)
    close = dist[i, j] < threshold
    return sorted(zip(dist[i, j][close].tolist(), i[close].tolist(), j[close].tolist()))


def _kbins_start(blocks: Sequence, mixture: Mixture, reg_covar: float) -> Mixture:
    """The M-step of a k-bins assignment of every block's rows or cells: K equal bins of their time span, by
    the time of each row or cell mean (every demo is on the same time base, so this is k-bins over demos)."""
    t_col = mixture.columns.index("t")
    cells = SufficientStatistics.concatenate(
        [b if isinstance(b, SufficientStatistics) else SufficientStatistics.of_rows(b) for b in blocks]
    )
    t = cells.means[:, t_col]
    k = mixture.n_components
    span = t.max() - t.min()
    label = np.minimum(((t - t.min()) / (span if span > 0 else 1.0) * k).astype(int), k - 1)
    label = _weighted_lloyd(cells.means, cells.counts, label, k, LLOYD_STEPS)
    return mixture_from_statistics(cells.weighted(np.eye(k)[label]), reg_covar, mixture.columns, mixture.info)


def _weighted_lloyd(points: np.ndarray, weights: np.ndarray, labels: np.ndarray, k: int, n_iter: int) -> np.ndarray:
    """Lloyd steps on standardised ``points`` (C, D) weighted by ``weights`` (C,), as
    :func:`lfd.models.gmm.refine_assignments` does on rows; a step that would leave a component with no more
    weight than dimensions is not taken."""
    w = weights / weights.sum()
    mean = w @ points
    scale = np.sqrt(w @ (points - mean) ** 2)
    Z = (points - mean) / np.where(scale > 0, scale, 1.0)
    for _ in range(n_iter):
        mass = np.bincount(labels, weights=weights, minlength=k)
        centres = np.zeros((k, Z.shape[1]))
        np.add.at(centres, labels, weights[:, None] * Z)
        centres /= np.maximum(mass, 1e-300)[:, None]
        new = (
            np.einsum("ij,ij->i", Z, Z)[:, None]
            - 2.0 * Z @ centres.T
            + np.einsum("ij,ij->i", centres, centres)[None, :]
        ).argmin(axis=1)
        if np.array_equal(new, labels) or np.bincount(new, weights=weights, minlength=k).min() <= Z.shape[1]:
            break
        labels = new
    return labels


def _merge_rows(stats: SufficientStatistics, i: int, j: int) -> SufficientStatistics:
    """Statistics with component j added into component i and removed."""
    keep = [k for k in range(stats.n_components) if k != j]

    def merged(arr):
        out = np.array(arr)
        out[i] = arr[i] + arr[j]
        return out[keep]

    return SufficientStatistics(merged(stats.counts), merged(stats.sums), merged(stats.outer))


# --------------------------------------------------------------------------------------------- update
@dataclass
class UpdateReport:
    """What :func:`update` did.

    Attributes
    ----------
    method : str
    forgetting : float
    n_rows, n_demos : int
        New rows and demonstrations.
    n_components_before, n_components_after : int
    added, merged, dropped : int
        Components added by the novelty test, merges done, numerically empty components removed.
    novelty_fraction : list of float
        Per new demo, the fraction of rows no component explained (empty when the test was off).
    n_generated : int
        Samples drawn from the old model (generative update).
    n_sweeps : int
        EM sweeps (summed over the EM runs between merges).
    converged : bool
    bound_history : list of float
        Free energy after every sweep of the last EM run [nats], up to a constant.
    log_likelihood : float
        Mean log-likelihood of the new rows under the updated model [nats per row].
    restarted : bool
        The k-bins restart reached the higher bound and was kept.
    """

    method: str
    forgetting: float
    n_rows: int
    n_demos: int
    n_components_before: int
    n_components_after: int
    added: int = 0
    merged: int = 0
    dropped: int = 0
    novelty_fraction: list = field(default_factory=list)
    n_generated: int = 0
    n_sweeps: int = 0
    converged: bool = True
    bound_history: list = field(default_factory=list)
    log_likelihood: float = float("nan")
    restarted: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


def _positive(name: str, value, upper: float | None = None) -> None:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) and value > 0
    if not ok or not np.isfinite(value) or (upper is not None and value > upper):
        bound = f"in (0, {upper:g}]" if upper is not None else "> 0"
        raise GMMError(f"{name} must be a number {bound}, got {value!r}")


def _check_update_args(mixture: Mixture, X, demo_index, columns, method: str) -> tuple[np.ndarray, np.ndarray]:
    if method not in METHODS:
        raise GMMError(f"update method must be one of {', '.join(METHODS)}, got {method!r}")
    if mixture.statistics is None:
        raise GMMError(
            "the model has no sufficient statistics (saved before models kept them, or built by hand), "
            "so it cannot be updated; refit it on its demonstrations with 'lfd fit'"
        )
    if method == "em" and mixture.summary is None:
        raise GMMError(
            "the model has statistics but no summary of its data, which the 'em' update revisits; "
            "use method 'direct' or 'generative'"
        )
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != mixture.n_features:
        raise GMMError(
            f"new data must have shape (n, {mixture.n_features}) for the model's columns "
            f"({', '.join(mixture.columns)}); got shape {X.shape}"
        )
    if columns is not None and tuple(columns) != mixture.columns:
        raise GMMError(f"new data have columns ({', '.join(columns)}), the model has ({', '.join(mixture.columns)})")
    check_finite(X, mixture.columns)
    demo_index = np.zeros(len(X), dtype=int) if demo_index is None else np.asarray(demo_index)
    if demo_index.shape != (len(X),):
        raise GMMError(f"demo_index must have shape ({len(X)},), got {demo_index.shape}")
    duration = mixture.info.get("duration")
    if duration and "t" in mixture.columns and len(X):
        # Every demo must run 0 .. duration: new demos are resampled onto the model's time base, not a new one.
        t = X[:, mixture.columns.index("t")]
        labels, group = _demo_groups(demo_index)
        lo = np.full(len(labels), np.inf)
        hi = np.full(len(labels), -np.inf)
        np.minimum.at(lo, group, t)
        np.maximum.at(hi, group, t)
        off = np.flatnonzero((np.abs(lo) > 1e-6 * duration) | (np.abs(hi - duration) > 1e-6 * duration))
        if off.size:
            b = off[0]
            raise GMMError(
                f"new demo {labels[b]} runs t = {lo[b]:.6g} .. {hi[b]:.6g} s, the model's time base is "
                f"0 .. {duration:.6g} s (info['duration']); preprocess new demos onto the model's "
                f"duration"
            )
    return X, demo_index


def _summary_bins(mixture: Mixture, X: np.ndarray) -> tuple[int | None, list, int, int]:
    """Time column, time range, number of bins and cells per bin of the model's summary (``info["summary"]``)."""
    spec = mixture.info.get("summary") or {}
    t_col = mixture.columns.index("t") if "t" in mixture.columns else None
    t_col = spec.get("time_column", t_col)
    t_range = spec.get("t_range") or (
        [0.0, float(mixture.info["duration"])]
        if mixture.info.get("duration")
        else [float(X[:, t_col].min()), float(X[:, t_col].max())]
        if t_col is not None
        else [0.0, 1.0]
    )
    n_bins = int(spec.get("n_bins", SUMMARY_BINS if t_col is not None else 1))
    return t_col, t_range, n_bins, int(spec.get("cells_per_bin", SUMMARY_CELLS_PER_BIN))


@single_threaded
def update(
    mixture: Mixture,
    X,
    demo_index=None,
    *,
    columns: Sequence[str] | None = None,
    method: str = "em",
    forgetting: float = 1.0,
    novelty: bool = True,
    merge: bool = True,
    reg_covar: float = 1e-6,
    tol: float = 1e-3,
    max_iter: int = 100,
    random_state=0,
    novelty_alpha: float = NOVELTY_ALPHA,
    novelty_fraction: float = NOVELTY_FRACTION,
    novelty_floor: float = NOVELTY_FLOOR,
    merge_threshold: float = MERGE_THRESHOLD,
    first_assignment: str = "time",
    restart_fraction: float = RESTART_FRACTION,
    forget: str = "always",
) -> tuple[Mixture, UpdateReport]:
    """A mixture updated with new rows, from its statistics and summary alone (see the module docstring).

    Parameters
    ----------
    mixture : Mixture
        The current model, with ``statistics`` (and, for ``"em"``, ``summary``).
    X : ndarray, shape (N, D)
        New rows on the model's columns (and, when the model records ``info["duration"]``, on its time axis:
        every demo's ``t`` runs 0 .. duration).
    demo_index : ndarray of int, shape (N,), optional
        Demo of every row; all rows one demo when omitted.
    columns : sequence of str, optional
        Column names of X, checked against the model's.
    method : {"em", "direct", "generative"}
    forgetting : float
        lambda in (0, 1], applied to the old statistics.
    novelty, merge : bool
        Add components for poorly explained demos; merge redundant components.
    reg_covar, tol, max_iter
        As :class:`~lfd.models.gmm.GMMEstimator`: covariance regulariser, free-energy change per row below which
        EM stops, maximum number of sweeps.
    random_state : int or None
        Seed of the samples of the generative update.
    novelty_alpha, novelty_fraction, novelty_floor, merge_threshold : float
        Thresholds of :func:`novelty_test` and :func:`redundant_pairs`.
    first_assignment : {"time", "posterior"}
        How the new rows are first assigned: by the marginal over ``t`` (when the model has it) or by the full
        posterior.
    forget : {"always", "on_novelty"}
        When ``forgetting`` applies: at every update, or only when some new demo fails the novelty test (tested
        even with ``novelty`` off); ``report.forgetting`` is the factor applied.
    restart_fraction : float
        Also run EM from a k-bins start over the summary and the new rows, and keep the run with the higher bound,
        when the new rows are at least this fraction of all rows after forgetting ("em" and "generative", models
        with ``t``; 0 restarts always, anything above 1 never).

    Returns
    -------
    mixture : Mixture
        The M-step of the updated statistics, which it keeps, with the updated summary; ``info["updates"]``
        gains a record of this update and ``info["n_demos"]`` (when present) counts the new demos. With no new
        rows the model is returned as it is.
    report : UpdateReport
    """
    X, demo_index = _check_update_args(mixture, X, demo_index, columns, method)
    assert mixture.statistics is not None  # _check_update_args raised otherwise
    _positive("forgetting", forgetting, 1.0)
    for name, value, upper in (
        ("novelty_alpha", novelty_alpha, 1.0),
        ("novelty_fraction", novelty_fraction, 1.0),
        ("novelty_floor", novelty_floor, None),
        ("merge_threshold", merge_threshold, None),
    ):
        _positive(name, value, upper)
    if not (isinstance(restart_fraction, (int, float, np.integer, np.floating)) and restart_fraction >= 0):
        raise GMMError(f"restart_fraction must be a number >= 0, got {restart_fraction!r}")
    if forget not in FORGET:
        raise GMMError(f"forget must be one of {', '.join(FORGET)}, got {forget!r}")
    if first_assignment not in ("time", "posterior"):
        raise GMMError(f"first_assignment must be 'time' or 'posterior', got {first_assignment!r}")
    k0, d = mixture.n_components, mixture.n_features
    labels, group = _demo_groups(demo_index)
    report = UpdateReport(
        method=method,
        forgetting=float(forgetting),
        n_rows=len(X),
        n_demos=len(labels),
        n_components_before=k0,
        n_components_after=k0,
    )
    if len(X) == 0:
        return mixture, report
    found = None
    if novelty or forget == "on_novelty":
        found = novelty_test(
            mixture, X, demo_index, alpha=novelty_alpha, floor=novelty_floor, fraction=novelty_fraction
        )
    if forget == "on_novelty" and found is not None and not found.novel.any():
        forgetting = 1.0  # nothing new: the world has not changed, keep what was learnt
    report.forgetting = float(forgetting)
    new_blocks = [X[group == b] for b in range(len(labels))]
    prior = None
    old_blocks: list  # the old data as statistics (em, direct) or as sampled rows (generative)
    if method == "em":
        assert mixture.summary is not None  # _check_update_args raised otherwise
        old_blocks = [mixture.summary.scaled(forgetting)]
        old_total = old_blocks[0].total
    elif method == "direct":
        old_blocks = []
        prior = mixture.statistics.scaled(forgetting)
        old_total = prior.total
    else:
        report.n_generated = int(round(forgetting * mixture.statistics.total))
        old_blocks = [sample(mixture, report.n_generated, np.random.default_rng(random_state), deflate=reg_covar)]
        old_total = report.n_generated
    start = mixture
    if novelty:
        assert found is not None  # tested above
        report.novelty_fraction = found.fraction.tolist()
        if found.novel.any():
            rows = X[found.unexplained & found.novel[group]]
            n_new = _n_new_components(mixture, float(found.fraction[found.novel].mean()), _summary_bins(mixture, X)[1])
            start = _add_components(mixture, mixture.weights * old_total, rows, n_new, novelty_floor, reg_covar)
            report.added = start.n_components - k0
            if prior is not None:
                prior = SufficientStatistics.concatenate([prior, SufficientStatistics.zeros(report.added, d)])
    blocks = old_blocks + new_blocks
    t_first = [mixture.columns.index("t")] if first_assignment == "time" and "t" in mixture.columns else None
    init_columns = [None] * len(old_blocks) + [t_first] * len(new_blocks)
    fit_kw: dict[str, Any] = dict(reg_covar=reg_covar, tol=tol, max_iter=max_iter, init_columns=init_columns)
    result = em_on_blocks(start, blocks, prior, **fit_kw)
    report.n_sweeps = result.n_sweeps
    while merge and result.mixture.n_components > 1:
        pairs = redundant_pairs(result.mixture, merge_threshold)
        if not pairs:
            break
        _, i, j = pairs[0]
        prior = None if prior is None else _merge_rows(prior, i, j)
        assert result.mixture.statistics is not None  # an M-step's mixture keeps its statistics
        start = mixture_from_statistics(
            _merge_rows(result.mixture.statistics, i, j), reg_covar, mixture.columns, mixture.info
        )
        result = em_on_blocks(start, blocks, prior, **fit_kw)
        report.merged += 1
        report.n_sweeps += result.n_sweeps
    if prior is None and "t" in mixture.columns and len(X) >= restart_fraction * (old_total + len(X)):
        other = em_on_blocks(_kbins_start(blocks, result.mixture, reg_covar), blocks, None, **fit_kw)
        report.n_sweeps += other.n_sweeps
        if other.bound_history[-1] > result.bound_history[-1]:
            result = other
            report.restarted = True
    final = result.mixture
    assert final.statistics is not None  # an M-step's mixture keeps its statistics
    keep = final.statistics.counts > _EMPTY * final.statistics.total
    if not keep.all():
        report.dropped = int((~keep).sum())
        final = mixture_from_statistics(final.statistics.select(keep), reg_covar, mixture.columns, mixture.info)

    # The summary of everything seen, under the final model: old cells (or samples) and the new rows, regrouped.
    t_col, t_range, n_bins, per_bin = _summary_bins(mixture, X)
    if method == "generative":
        old_cells = [SufficientStatistics.of_rows(old_blocks[0])]
    elif mixture.summary is not None:
        old_cells = [mixture.summary.scaled(forgetting)]
    else:
        old_cells = []
    cells = SufficientStatistics.concatenate(old_cells + [SufficientStatistics.of_rows(X)])
    final_params = _Gaussians.of(final)
    final.summary = summarise(cells, t_col, t_range, n_bins, per_bin)

    info = dict(mixture.info)
    if "n_demos" in info:
        info["n_demos"] = int(info["n_demos"]) + len(labels)
    info["summary"] = dict(n_bins=n_bins, t_range=list(t_range), time_column=t_col, cells_per_bin=per_bin)
    report.n_components_after = final.n_components
    report.converged = result.converged
    report.bound_history = result.bound_history.tolist()
    report.log_likelihood = float(_logsumexp_rows(final_params.row_log_joint(X)).mean())
    info["updates"] = list(info.get("updates", [])) + [
        dict(
            method=method,
            forgetting=float(forgetting),
            n_demos=len(labels),
            n_rows=len(X),
            added=report.added,
            merged=report.merged,
            dropped=report.dropped,
            n_components=final.n_components,
        )
    ]
    final.info = info
    return final, report
