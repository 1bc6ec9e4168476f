"""Gaussian mixture models of demonstrations (paper §3, §4.3): EM fitting and initialisation.

EM is scikit-learn's for full covariances (:class:`~sklearn.mixture.GaussianMixture`: ``reg_covar`` added to every
covariance diagonal, stop when the mean log-likelihood changes by less than ``tol``), bit for bit: :func:`em` makes
the same floating-point operations in the same order (the same LAPACK calls, the same matrix products, numpy's
summation order and scikit-learn's log-sum-exp as elementwise passes), with every component in one array operation
where scikit-learn loops over them; scikit-learn's estimator is the oracle it is tested against (the same
iterations and parameters from the same start). This module also supplies the initialisation -- scikit-learn's
k-means, or the time-sliced k-bins of Calinon et al. (every demo cut into K equal time bins, bin k of all demos
starting component k) -- and wraps the result in a plain :class:`Mixture` that saves to ``.npz``.

Model selection over K lives in :mod:`lfd.models.selection`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np
from scipy.linalg import lapack
from scipy.special import logsumexp
from sklearn.base import BaseEstimator, DensityMixin
from sklearn.cluster import KMeans

from lfd.data.matrix import DataMatrix
from lfd.models import incremental
from lfd.models.mixture import (
    SUMMARY_BINS,
    SUMMARY_CELLS_PER_BIN,
    GMMError,
    Mixture,
    check_fit_data,
    is_demo_list,
    rowwise,
    stack_demos,
    threadpools,
)
from lfd.models.summary import summarise_rows


def kbins_responsibilities(
    X: np.ndarray, n_components: int, demo_index: np.ndarray | None = None, time_column: int | None = 0
) -> np.ndarray:
    """Hard assignments of the k-bins initialisation, shape (n, K).

    Every demo's time span is cut into ``n_components`` equal bins; row i goes to the bin of its time. Without a
    time column the rows of each demo are split into equal consecutive chunks in their stored order.
    """
    X = np.asarray(X, dtype=float)
    n = len(X)
    demo_index = np.zeros(n, dtype=int) if demo_index is None else np.asarray(demo_index)
    _, inv = np.unique(demo_index, return_inverse=True)
    n_demos = int(inv.max()) + 1
    if time_column is not None:
        key = X[:, time_column]
    else:
        order = np.lexsort((np.arange(n), inv))
        key = np.empty(n)
        starts = np.searchsorted(inv[order], np.arange(n_demos))
        key[order] = np.arange(n) - starts[inv[order]]
    lo = np.full(n_demos, np.inf)
    hi = np.full(n_demos, -np.inf)
    np.minimum.at(lo, inv, key)
    np.maximum.at(hi, inv, key)
    span = np.where(hi > lo, hi - lo, 1.0)
    frac = (key - lo[inv]) / span[inv]
    label = np.minimum((frac * n_components).astype(int), n_components - 1)
    resp = np.zeros((n, n_components))
    resp[np.arange(n), label] = 1.0
    return resp


def refine_assignments(X: np.ndarray, resp: np.ndarray, n_iter: int) -> np.ndarray:
    """Lloyd (k-means) steps on standardised data, started from hard assignments ``resp`` (n, K).

    k-bins cuts every demo at the same phase, which puts a bin edge in the middle of a fast turn whatever the
    data do; a few Lloyd steps from the bin means move those edges to where the data cluster, keep the
    deterministic, time-ordered start, and cut the EM iterations that follow (``python -m lfd bench learn``).
    A step that would leave a component with no more rows than dimensions (a singular covariance) is not
    taken: the steps stop there.
    Returns hard assignments of the same shape.
    """
    X = np.asarray(X, dtype=float)
    if n_iter <= 0:
        return resp
    centred = X - X.mean(axis=0)
    scale = np.sqrt(np.sum(centred * centred, axis=0) / len(X))  # X.std(axis=0), the same operations
    Z = centred / np.where(scale > 0, scale, 1.0)
    k, d = resp.shape[1], Z.shape[1]
    labels = resp.argmax(axis=1)
    z2 = np.repeat(np.einsum("ij,ij->i", Z, Z), k).reshape(-1, k)  # |z|² in every column: flat passes below
    twice, flat, cols = 2.0 * Z, Z.ravel(), np.tile(np.arange(d), len(Z))
    for _ in range(n_iter):
        counts = np.bincount(labels, minlength=k)
        # sums in row order, as np.add.at adds them: one bincount over (component, column) pairs
        pairs = np.repeat(labels * d, d)
        pairs += cols
        centres: np.ndarray = np.bincount(pairs, weights=flat, minlength=k * d).reshape(k, d)
        centres /= np.maximum(counts, 1)[:, None]
        dist = twice @ centres.T  # |z|² − 2 z·c + |c|², the product of 2 Z (exact) as (2 Z) @ cᵀ
        np.subtract(z2, dist, out=dist)
        rowwise(np.add, dist[None], np.einsum("ij,ij->i", centres, centres)[None], out=dist[None])
        new = dist.argmin(axis=1)
        if np.array_equal(new, labels) or np.bincount(new, minlength=k).min() <= Z.shape[1]:
            break
        labels = new
    out = np.zeros_like(resp)
    out[np.arange(len(X)), labels] = 1.0
    return out


def precision_cholesky(covariances: np.ndarray) -> np.ndarray:
    """scikit-learn's precision Cholesky factors P_k (K, D, D) of covariances Σ_k (K, D, D): upper triangular
    with P_k P_kᵀ = Σ_k⁻¹, the transposed inverse of Σ_k's lower Cholesky factor, by the LAPACK calls scikit-learn
    makes (``potrf`` of the lower half, ``trtrs`` against the identity), so the same numbers bit for bit. A
    covariance that is not positive definite is refused in one line."""
    k, d, _ = covariances.shape
    out = np.empty((k, d, d))
    eye = np.eye(d)
    for j in range(k):
        chol, info = lapack.dpotrf(covariances[j], lower=1, clean=1)
        if info == 0:
            inv, info = lapack.dtrtrs(chol, eye, lower=1)
        if info != 0:
            raise GMMError(f"EM with K={k}: a component's covariance became singular; raise reg_covar")
        out[j] = inv.T
    return out


def precisions_init(covariances: np.ndarray) -> np.ndarray:
    """The precision matrices (K, D, D) of a start's covariances (K, D, D), symmetrised, as :meth:`GMMEstimator.fit`
    hands a k-bins start to EM: ``GaussianMixture(precisions_init=precisions_init(c0))`` fits the same model bit for
    bit (what the tests and ``lfd bench learn`` compare with)."""
    inv_chol = np.linalg.inv(np.linalg.cholesky(covariances))
    prec = inv_chol.transpose(0, 2, 1) @ inv_chol
    return 0.5 * (prec + prec.transpose(0, 2, 1))


def precision_cholesky_of_precisions(precisions: np.ndarray) -> np.ndarray:
    """scikit-learn's precision Cholesky factors (K, D, D) of precision matrices (K, D, D) given as a start
    (``GaussianMixture(precisions_init=...)``): the lower Cholesky factor of each matrix with its rows and columns
    reversed, reversed back, by the same LAPACK call and stacked as scikit-learn stacks them (each factor in
    Fortran order: the products with it round as scikit-learn's do)."""
    factors = []
    for precision in precisions:
        chol, info = lapack.dpotrf(np.flip(np.flip(precision, axis=1), axis=0), lower=1, clean=1)
        if info != 0:
            raise GMMError(f"EM with K={len(precisions)}: a start's precision matrix is not positive definite")
        factors.append(np.flip(np.flip(chol, axis=1), axis=0))
    return np.stack(factors)


def ordered_sum(terms: np.ndarray) -> np.ndarray:
    """The sum over the first axis of ``terms`` (n, ...) in the order ``np.sum`` adds a contiguous last axis of
    n terms (one by one below 8 terms, else eight running sums combined pairwise and the rest added one by one:
    numpy's pairwise summation up to its block of 128 terms), bit for bit, as elementwise passes: a reduction
    over a short contiguous axis costs numpy a loop per row."""
    n = len(terms)
    if n > 128:  # numpy's blocks of 128: the sum itself, over a contiguous copy
        return np.sum(np.ascontiguousarray(np.moveaxis(terms, 0, -1)), axis=-1)
    if n < 8:
        out = terms[0].copy()
        for j in range(1, n):
            out += terms[j]
        return out
    r = [terms[j] for j in range(8)]
    i = 8
    while i < n - n % 8:
        r = [r[j] + terms[i + j] for j in range(8)]
        i += 8
    out = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    for j in range(i, n):
        out += terms[j]
    return out


#: exp(x) is exactly 0 below about -745.13 (half the smallest subnormal): terms under this are not computed.
EXP_ZERO_BELOW = -750.0


def exp_or_zero(x: np.ndarray) -> np.ndarray:
    """``np.exp(x)``, the same numbers, with exp taken only where it does not underflow to 0 (and at NaN): a
    responsibility of a far component is exactly 0 already, and libm's underflow path is its slowest."""
    out = np.zeros_like(x)
    return np.exp(x, out=out, where=~(x < EXP_ZERO_BELOW))


def log_sum_exp(a: np.ndarray) -> np.ndarray:
    """The log-sum-exp over the first axis of ``a`` (K, N) by scikit-learn's operations
    (``sklearn.utils._array_api._logsumexp``, after scipy's: the largest term left out of the sum and added back
    by ``log1p``, the sum divided by how many tie for largest), bit for bit, as elementwise passes over rows."""
    top = a[0].copy()
    for row in a[1:]:
        np.maximum(top, row, out=top)
    at_top = a == top
    e = a - np.where(np.isfinite(top), top, 0.0)
    np.copyto(e, -np.inf, where=at_top)
    s = ordered_sum(exp_or_zero(e))
    if np.count_nonzero(at_top) == a.shape[1]:
        # one largest term in every row: dividing by 1 and adding log 1 = 0 change no number (s >= 0)
        return np.log1p(s) + top
    ties = at_top[0].astype(float)
    for row in at_top[1:]:
        ties += row
    s = np.where(s == 0, s, s / ties)
    return np.log1p(s) + np.log(ties) + top


def e_step(X: np.ndarray, weights: np.ndarray, means: np.ndarray, prec_chol: np.ndarray):
    """scikit-learn's E-step for full covariances, bit for bit: the log-likelihood of every row (N,) and the log
    responsibilities, transposed (K, N), under the mixture with precision Cholesky factors ``prec_chol`` (K, D, D).

    The same operations (``y = X P_k − μ_k P_k`` by the same matrix products, ``Σ_j y_j²``, :func:`log_sum_exp`),
    with the components on the first axis: the sums over D and over K become elementwise passes."""
    d = X.shape[1]
    k = len(weights)
    log_det = np.sum(np.log(prec_chol.reshape(k, -1)[:, :: d + 1]), axis=1)
    y = np.matmul(X[None], prec_chol)  # (K, N, D): one product per component, each the one scikit-learn makes
    rowwise(np.subtract, y, np.matmul(means[:, None, :], prec_chol)[:, 0], out=y)  # μ_k P_k as scikit-learn's products
    y *= y
    weighted = ordered_sum(np.moveaxis(y, 2, 0))  # (K, N)
    weighted += d * math.log(2 * math.pi)
    weighted *= -0.5
    weighted += log_det[:, None]
    weighted += np.log(weights)[:, None]
    log_norm = log_sum_exp(weighted)
    with np.errstate(under="ignore"):
        weighted -= log_norm
    return log_norm, weighted


def gaussian_parameters(X: np.ndarray, resp: np.ndarray, reg_covar: float, resp_t: np.ndarray | None = None):
    """scikit-learn's Gaussian parameters for full covariances from responsibilities ``resp`` (N, K), C-ordered,
    bit for bit: counts (K,) with ``10 eps`` added, means (K, D) and covariances (K, D, D) with ``reg_covar``
    added to every variance. The K products ``(r_k ∘ (X − μ_k))ᵀ (X − μ_k)`` in one batched call on operands
    laid out as scikit-learn's are (rows in C or Fortran order). ``resp_t``: the same numbers transposed (K, N)
    and C-ordered, when at hand."""
    n, d = X.shape
    k = resp.shape[1]
    resp_t = np.ascontiguousarray(resp.T) if resp_t is None else resp_t
    nk = np.sum(resp, axis=0) + 10 * np.finfo(float).eps
    means = (resp.T @ X) / nk[:, None]
    if X.flags.c_contiguous:
        diff = rowwise(np.subtract, X[None], means, out=np.empty((k, n, d)))
        # each responsibility repeated D times: an elementwise product without numpy's inner loop over D
        repeated = np.repeat(resp_t, d, axis=1).reshape(k, n, d)
        scaled = np.multiply(diff, repeated, out=repeated).transpose(0, 2, 1)
    else:  # Fortran order (em copies any other layout)
        diff = np.subtract(X[None], means[:, None, :], out=np.empty((k, d, n)).transpose(0, 2, 1))
        scaled = np.multiply(diff.transpose(0, 2, 1), resp_t[:, None, :], out=np.empty((k, d, n)))
    covariances = np.matmul(scaled, diff)
    covariances /= nk[:, None, None]
    covariances[:, np.arange(d), np.arange(d)] += reg_covar
    return nk, means, covariances


def m_step(X: np.ndarray, resp: np.ndarray, reg_covar: float, resp_t: np.ndarray | None = None):
    """scikit-learn's M-step for full covariances: weights (K,), means (K, D) and covariances (K, D, D) from
    responsibilities ``resp`` (N, K) (:func:`gaussian_parameters`, the counts normalised)."""
    nk, means, covariances = gaussian_parameters(X, resp, reg_covar, resp_t)
    return nk / np.sum(nk), means, covariances


def em(
    X: np.ndarray,
    weights,
    means,
    covariances=None,
    *,
    precisions=None,
    reg_covar: float,
    tol: float,
    max_iter: int,
) -> dict:
    """EM for a full-covariance Gaussian mixture from the given start: scikit-learn's ``GaussianMixture`` step
    for step and bit for bit (the same E-step, M-step, LAPACK calls and stopping rule: the mean log-likelihood of
    an E-step changes by less than ``tol``), with every component in one array operation where scikit-learn loops
    over them and without its validation and dispatch in every step (``tests/models/test_gmm.py`` checks the
    equality, ``lfd bench learn`` the speed).

    Parameters
    ----------
    X : ndarray, shape (N, D)
        Rows in C or Fortran order, as scikit-learn's products read them (another layout is copied to C order
        first, where scikit-learn would read it as it is).
    weights : (K,), means : (K, D)
        The start.
    covariances : ndarray (K, D, D), optional
        The start's covariances, or instead
    precisions : ndarray (K, D, D), optional
        its precision matrices (scikit-learn's ``precisions_init``).

    Returns
    -------
    dict
        ``weights`` (K,), ``means`` (K, D), ``covariances`` (K, D, D), ``precisions_cholesky`` (K, D, D);
        ``history``: the mean log-likelihood per row of the parameters entering every iteration (scikit-learn's
        ``lower_bounds_``); ``n_iter``, ``converged``.
    """
    X = np.asarray(X, dtype=float)
    if not (X.flags.c_contiguous or X.flags.f_contiguous):
        X = np.ascontiguousarray(X)
    weights = np.asarray(weights, dtype=float)
    means = np.asarray(means, dtype=float)
    if (covariances is None) == (precisions is None):
        raise GMMError("EM needs the start's covariances or its precisions, one of them")
    if precisions is not None:
        prec_chol = precision_cholesky_of_precisions(np.asarray(precisions, dtype=float))
    else:
        covariances = np.asarray(covariances, dtype=float)
        prec_chol = precision_cholesky(covariances)
    history: list[float] = []
    lower_bound, converged, n_iter = -np.inf, False, 0
    for n_iter in range(1, int(max_iter) + 1):
        log_norm, log_resp_t = e_step(X, weights, means, prec_chol)
        previous, lower_bound = lower_bound, float(np.mean(log_norm))
        history.append(lower_bound)
        resp_t = exp_or_zero(log_resp_t)
        weights, means, covariances = m_step(X, np.ascontiguousarray(resp_t.T), reg_covar, resp_t)
        prec_chol = precision_cholesky(covariances)
        if abs(lower_bound - previous) < tol:
            converged = True
            break
    return dict(
        weights=weights,
        means=means,
        covariances=covariances,
        precisions_cholesky=prec_chol,
        history=np.array(history),
        n_iter=n_iter,
        converged=converged,
    )


def _params_from_resp(X: np.ndarray, resp: np.ndarray, reg_covar: float):
    """The start of hard (or soft) assignments ``resp`` (N, K): weights nk / N, means, covariances, as
    scikit-learn's ``GaussianMixture`` initialises from its k-means labels."""
    if not (X.flags.c_contiguous or X.flags.f_contiguous):
        X = np.ascontiguousarray(X)
    nk, means, covariances = gaussian_parameters(X, resp, reg_covar)
    return nk / len(X), means, covariances


class GMMEstimator(DensityMixin, BaseEstimator):
    """EM fit of a full-covariance Gaussian mixture, a scikit-learn estimator.

    ``get_params``/``set_params``, :func:`sklearn.base.clone`, Pipelines and ``GridSearchCV`` work as for any
    estimator; fit data of several demonstrations with their ``demo_index`` (GridSearchCV slices it with the
    rows: ``GridSearchCV(GMMEstimator(), {"n_components": [...]}, cv=GroupKFold(5)).fit(X, groups=demo,
    demo_index=demo)``), and ``score`` is the mean log-likelihood per sample.

    Parameters
    ----------
    n_components : int
        K >= 1.
    init : {"kbins", "kmeans"}
        ``"kbins"``: equal time bins per demo (needs a time column or ordered rows); ``"kmeans"``: scikit-learn's
        k-means initialisation with ``random_state``.
    reg_covar : float
        Added to every covariance diagonal [units of the data squared]; keeps components over collinear columns
        (position and goal delta are exactly collinear, d_goal = g - x) positive definite.
    tol : float
        EM stops when the mean log-likelihood per sample changes by less than this (scikit-learn's default 1e-3).
    max_iter : int
        Upper bound on EM iterations.
    random_state : int
        Seed of the k-means initialisation.
    kbins_refine : int
        Lloyd steps on the k-bins assignment before EM (:func:`refine_assignments`); 0 is plain k-bins.

    Attributes
    ----------
    mixture_ : Mixture
    log_likelihood_history_ : ndarray, shape (n_iter_,)
        Mean log-likelihood per sample of the parameters entering every EM iteration (the first entry is that of
        the initialisation). EM guarantees it never decreases for the plain M-step; ``reg_covar`` added to
        every covariance makes each step a slightly different one, so it can dip by about that much.
    log_likelihood_ : float
        Mean log-likelihood per sample of the final parameters on the training data.
    n_iter_ : int
    converged_ : bool
    bic_ : float
        BIC of the final model on the training data.
    """

    def __init__(
        self,
        n_components: int = 6,
        *,
        init: str = "kbins",
        reg_covar: float = 1e-6,
        tol: float = 1e-3,
        max_iter: int = 100,
        random_state: int | None = 0,
        kbins_refine: int = 5,
    ):
        self.n_components = n_components
        self.kbins_refine = kbins_refine
        self.init = init
        self.reg_covar = reg_covar
        self.tol = tol
        self.max_iter = max_iter
        self.random_state = random_state

    def _validate_params(self) -> None:
        k = self.n_components
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise GMMError(f"n_components must be an integer >= 1, got {k!r}")
        if self.init not in ("kbins", "kmeans"):
            raise GMMError(f"init must be 'kbins' or 'kmeans', got {self.init!r}")
        if not (self.reg_covar >= 0 and np.isfinite(self.reg_covar)):
            raise GMMError(f"reg_covar must be a finite number >= 0, got {self.reg_covar!r}")
        if not (self.tol >= 0):
            raise GMMError(f"tol must be >= 0, got {self.tol!r}")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, (int, np.integer)) or self.max_iter < 1:
            raise GMMError(f"max_iter must be an integer >= 1, got {self.max_iter!r}")
        r = self.kbins_refine
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 0:
            raise GMMError(f"kbins_refine must be an integer >= 0, got {r!r}")

    def fit(
        self,
        X,
        demo_index=None,
        time_column: int | str | None = None,
        columns: Sequence[str] | None = None,
        info: dict | None = None,
    ) -> GMMEstimator:
        """Fit to data.

        Parameters
        ----------
        X : ndarray (N, D), list of per-demo ndarrays (N_i, D), or DataMatrix
            A list stacks the demos and numbers them for ``demo_index``; a DataMatrix supplies ``demo_index``,
            ``columns`` and its time column ``t``.
        demo_index : ndarray of int, shape (N,), optional
            Demo of every row, for the k-bins initialisation (all rows one demo when omitted). In the second
            position, where scikit-learn passes ``y`` (None for a density).
        time_column : int, str or None
            Column holding time for k-bins, by index or by name in ``columns``. Never guessed: by default the
            column named ``"t"`` when ``columns`` has one, else none, and k-bins splits each demo's rows in their
            stored order.
        columns : sequence of str, optional
            Column names, kept in the mixture and used in error messages.
        info : dict, optional
            Metadata stored in ``mixture_.info``.

        Returns
        -------
        self
        """
        self._validate_params()
        if isinstance(X, DataMatrix):
            demo_index = X.demo_index if demo_index is None else demo_index
            columns = X.columns if columns is None else columns
            X = X.X
        elif is_demo_list(X):
            X, demo_index = stack_demos(X, demo_index)
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] < 1:
            raise GMMError(f"data must be a 2-D array (n_samples, n_features), got shape {X.shape}")
        if columns is not None:
            columns = tuple(columns)
        if time_column is None and columns is not None and "t" in columns:
            time_column = columns.index("t")
        elif isinstance(time_column, str):
            if columns is None or time_column not in columns:
                raise GMMError(f"time_column {time_column!r} is not among the columns {list(columns or [])}")
            time_column = columns.index(time_column)
        n, d = X.shape
        if columns is not None and len(columns) != d:
            raise GMMError(f"{len(columns)} column names for {d} data columns")
        k = int(self.n_components)
        check_fit_data(X, k, columns)
        if demo_index is not None:
            demo_index = np.asarray(demo_index)
            if demo_index.shape != (n,):
                raise GMMError(f"demo_index must have shape ({n},), got {demo_index.shape}")
        if time_column is not None and not -d <= time_column < d:
            raise GMMError(f"time_column {time_column} out of range for {d} columns")

        with threadpools().limit(limits=1):
            if self.init == "kbins":
                # the start as scikit-learn's GaussianMixture(precisions_init=...) takes it: the same fit
                w0, m0, c0 = self._kbins_start(X, demo_index, time_column)
                start = dict(precisions=precisions_init(c0))
            else:
                w0, m0, c0 = self._kmeans_start(X)
                start = dict(covariances=c0)
            fit = em(X, w0, m0, **start, reg_covar=self.reg_covar, tol=self.tol, max_iter=int(self.max_iter))
        info = dict(info or {})
        info.update(
            init=self.init,
            reg_covar=float(self.reg_covar),
            tol=float(self.tol),
            n_iter=int(fit["n_iter"]),
            converged=bool(fit["converged"]),
        )
        self.mixture_ = Mixture(fit["weights"], fit["means"], fit["covariances"], columns, info)
        self.log_likelihood_history_ = fit["history"]
        self.n_iter_ = int(fit["n_iter"])
        self.converged_ = bool(fit["converged"])
        # The statistics of the final E-step and the summary of the rows: what partial_fit builds on instead of
        # the rows themselves.
        lj = self.mixture_._log_joint(X)
        # scipy's logsumexp by the same operations, without its dispatch (the same numbers: finite terms)
        ll = log_sum_exp(lj.T) if np.isfinite(lj).all() else logsumexp(lj, axis=1)
        self.mixture_.defer_statistics(X, lj, ll)
        t_col = None if time_column is None else int(time_column) % d
        t_range = [0.0, 1.0] if t_col is None else [float(X[:, t_col].min()), float(X[:, t_col].max())]
        n_bins = SUMMARY_BINS if t_col is not None else 1
        self.mixture_.defer_summary(functools.partial(summarise_rows, np.array(X, dtype=float), t_col, t_range, n_bins))
        self.mixture_.info["summary"] = dict(
            n_bins=n_bins, t_range=t_range, time_column=t_col, cells_per_bin=SUMMARY_CELLS_PER_BIN
        )
        self.log_likelihood_ = float(ll.mean())
        self.bic_ = float(-2.0 * ll.sum() + self.mixture_.n_parameters * math.log(n))
        self.mixture_.info.update(log_likelihood=self.log_likelihood_)
        return self

    def _kbins_start(self, X: np.ndarray, demo_index, time_column) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The k-bins start (weights (K,), means (K, D), covariances (K, D, D)) of :meth:`fit` on checked data."""
        k = int(self.n_components)
        resp = kbins_responsibilities(X, k, demo_index, time_column)
        counts = resp.sum(axis=0)
        if np.any(counts == 0):
            raise GMMError(
                f"k-bins initialisation: time bin(s) {np.flatnonzero(counts == 0).tolist()} hold no "
                f"rows; too few samples per demo for {k} components"
            )
        resp = refine_assignments(X, resp, int(self.kbins_refine))
        w0, m0, c0 = _params_from_resp(X, resp, self.reg_covar)
        try:
            np.linalg.cholesky(c0)
        except np.linalg.LinAlgError:
            raise GMMError("k-bins initialisation gave a singular covariance; raise reg_covar") from None
        return w0, m0, c0

    def initial_parameters(
        self, X, demo_index=None, time_column: int | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The start :meth:`fit` runs EM from on rows ``X`` (N, D): weights (K,), means (K, D) and covariances
        (K, D, D) of this estimator's ``init`` (k-bins with ``demo_index`` and ``time_column`` as in :meth:`fit`,
        or k-means). What a reference EM needs to start from the same place (``lfd bench learn``, the tests)."""
        self._validate_params()
        X = np.asarray(X, dtype=float)
        check_fit_data(X, int(self.n_components))
        with threadpools().limit(limits=1):
            if self.init == "kbins":
                return self._kbins_start(X, demo_index, time_column)
            return self._kmeans_start(X)

    def _kmeans_start(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """scikit-learn's default start (``GaussianMixture(init_params="kmeans")``): one k-means run seeded by
        ``random_state``, its labels as hard responsibilities, the M-step of those."""
        k = int(self.n_components)
        labels = KMeans(n_clusters=k, n_init=1, random_state=self.random_state).fit(X).labels_
        resp = np.zeros((len(X), k))
        resp[np.arange(len(X)), labels] = 1.0
        return _params_from_resp(X, resp, self.reg_covar)

    def score_samples(self, X) -> np.ndarray:
        """Log-likelihood (N,) of every row under the fitted mixture."""
        return self.mixture_.log_likelihood(X)

    def score(self, X, y=None) -> float:
        """Mean log-likelihood per row (higher is better: GridSearchCV's default scoring)."""
        return float(np.mean(self.score_samples(X)))

    def partial_fit(
        self,
        X,
        demo_index=None,
        *,
        method: str = "em",
        forgetting: float = 1.0,
        novelty: bool = True,
        merge: bool = True,
        columns: Sequence[str] | None = None,
        **thresholds,
    ) -> GMMEstimator:
        """Update the fitted model with new data only, from its sufficient statistics (paper §6, future work i).

        The first call on an estimator that has no model yet is :meth:`fit`. Otherwise the update is
        :func:`lfd.models.incremental.update`: ``method="em"`` is incremental EM (Neal & Hinton 1998) over the
        model's summary of its old data and the new demos, ``"direct"`` holds the old statistics fixed (Calinon &
        Billard's direct update), ``"generative"`` refits on samples drawn from the current model plus the new
        data (Calinon & Billard 2007). A model without statistics (a file from before they were stored) is
        refused. No new rows leave the model untouched.

        Parameters
        ----------
        X : ndarray, shape (N, D), or DataMatrix
            New processed rows, on the model's columns and time axis (``t`` over ``0 .. info["duration"]``).
        demo_index : ndarray of int, shape (N,), optional
            Demo of every row (a DataMatrix supplies it); each demo is one block of the incremental EM and is
            tested for novelty on its own.
        method : {"em", "direct", "generative"}
        forgetting : float
            Factor in (0, 1] applied to the old statistics before the new data enter; 1 keeps everything.
        novelty : bool
            Add components where a new demo is poorly explained (:func:`lfd.models.incremental.novelty_test`).
        merge : bool
            Merge components that become redundant (:func:`lfd.models.incremental.redundant_pairs`).
        **thresholds
            ``novelty_alpha``, ``novelty_fraction``, ``novelty_floor``, ``merge_threshold``: see
            :func:`lfd.models.incremental.update`.

        Returns
        -------
        self
            ``mixture_`` is the updated model (with its statistics); ``update_report_`` says what the update did;
            ``log_likelihood_history_`` is the free energy after every sweep, ``n_iter_`` the sweeps,
            ``log_likelihood_`` the mean log-likelihood of the new rows under the updated model. ``bic_`` is
            NaN after an update: it needs all the data.
        """
        if not hasattr(self, "mixture_"):
            return self.fit(X, demo_index, columns=columns)

        self._validate_params()
        if isinstance(X, DataMatrix):
            demo_index = X.demo_index if demo_index is None else demo_index
            columns = X.columns if columns is None else columns
            X = X.X
        mixture, report = incremental.update(
            self.mixture_,
            X,
            demo_index,
            columns=columns,
            method=method,
            forgetting=forgetting,
            novelty=novelty,
            merge=merge,
            reg_covar=self.reg_covar,
            tol=self.tol,
            max_iter=int(self.max_iter),
            random_state=self.random_state,
            **thresholds,
        )
        self.mixture_ = mixture
        self.update_report_ = report
        if report.n_rows:
            self.log_likelihood_history_ = np.asarray(report.bound_history, dtype=float)
            self.n_iter_ = report.n_sweeps
            self.converged_ = report.converged
            self.log_likelihood_ = report.log_likelihood
            self.bic_ = float("nan")
        return self
