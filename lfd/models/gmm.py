"""Gaussian mixture models of demonstrations (paper §3, §4.3): EM fitting and initialisation.

EM runs in scikit-learn's :class:`~sklearn.mixture.GaussianMixture` (full covariances, ``reg_covar`` added to every
covariance diagonal, stop when the mean log-likelihood changes by less than ``tol``); this module supplies the
initialisation -- scikit-learn's k-means, or the time-sliced k-bins of Calinon et al. (every demo cut into K equal
time bins, bin k of all demos starting component k) -- reads the per-iteration log-likelihood that scikit-learn
keeps in ``lower_bounds_`` (for a GaussianMixture the lower bound *is* the mean log-likelihood), and wraps the
result in a plain :class:`Mixture` that saves to ``.npz``.

Model selection over K lives in :mod:`lfd.models.selection`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np
from scipy.special import logsumexp
from sklearn.base import BaseEstimator, DensityMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

from lfd.data.matrix import DataMatrix
from lfd.models import incremental
from lfd.models.mixture import (
    SUMMARY_BINS,
    SUMMARY_CELLS_PER_BIN,
    GMMError,
    Mixture,
    SufficientStatistics,
    check_fit_data,
    is_demo_list,
    stack_demos,
    summarise,
    threadpools,
)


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
    scale = X.std(axis=0)
    Z = (X - X.mean(axis=0)) / np.where(scale > 0, scale, 1.0)
    k = resp.shape[1]
    labels = resp.argmax(axis=1)
    z2 = np.einsum("ij,ij->i", Z, Z)
    for _ in range(n_iter):
        counts = np.bincount(labels, minlength=k)
        centres = np.zeros((k, Z.shape[1]))
        np.add.at(centres, labels, Z)
        centres /= np.maximum(counts, 1)[:, None]
        dist = z2[:, None] - 2.0 * Z @ centres.T + np.einsum("ij,ij->i", centres, centres)[None, :]
        new = dist.argmin(axis=1)
        if np.array_equal(new, labels) or np.bincount(new, minlength=k).min() <= Z.shape[1]:
            break
        labels = new
    out = np.zeros_like(resp)
    out[np.arange(len(X)), labels] = 1.0
    return out


def _params_from_resp(X: np.ndarray, resp: np.ndarray, reg_covar: float):
    nk = resp.sum(axis=0) + 10 * np.finfo(float).eps
    means = resp.T @ X / nk[:, None]
    covs = np.empty((resp.shape[1], X.shape[1], X.shape[1]))
    for k in range(resp.shape[1]):
        diff = X - means[k]
        covs[k] = (resp[:, k, None] * diff).T @ diff / nk[k]
        covs[k].flat[:: X.shape[1] + 1] += reg_covar
    return nk / len(X), means, covs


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

        gm_kwargs = dict(
            n_components=k,
            covariance_type="full",
            tol=self.tol,
            reg_covar=self.reg_covar,
            max_iter=int(self.max_iter),
            random_state=self.random_state,
        )
        if self.init == "kbins":
            w0, m0, c0 = self._kbins_start(X, demo_index, time_column)
            inv_chol = np.linalg.inv(np.linalg.cholesky(c0))
            prec = inv_chol.transpose(0, 2, 1) @ inv_chol
            gm_kwargs.update(weights_init=w0, means_init=m0, precisions_init=0.5 * (prec + prec.transpose(0, 2, 1)))
        gm = GaussianMixture(**gm_kwargs)
        with warnings.catch_warnings(), threadpools().limit(limits=1):
            # Not converging within max_iter is reported through converged_, not as a warning per fit.
            warnings.simplefilter("ignore", ConvergenceWarning)
            gm.fit(X)
        info = dict(info or {})
        info.update(
            init=self.init,
            reg_covar=float(self.reg_covar),
            tol=float(self.tol),
            n_iter=int(gm.n_iter_),
            converged=bool(gm.converged_),
        )
        self.mixture_ = Mixture(gm.weights_, gm.means_, gm.covariances_, columns, info)
        self.log_likelihood_history_ = np.asarray(gm.lower_bounds_, dtype=float)
        self.n_iter_ = int(gm.n_iter_)
        self.converged_ = bool(gm.converged_)
        # The statistics of the final E-step and the summary of the rows: what partial_fit builds on instead of
        # the rows themselves.
        lj = self.mixture_._log_joint(X)
        ll = logsumexp(lj, axis=1)
        resp = np.exp(lj - ll[:, None])
        self.mixture_.statistics = SufficientStatistics.from_data(X, resp)
        t_col = None if time_column is None else int(time_column) % d
        t_range = [0.0, 1.0] if t_col is None else [float(X[:, t_col].min()), float(X[:, t_col].max())]
        n_bins = SUMMARY_BINS if t_col is not None else 1
        self.mixture_.summary = summarise(SufficientStatistics.of_rows(X), t_col, t_range, n_bins)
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
