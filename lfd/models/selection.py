"""Model selection over the number of components K: BIC and demonstration-wise cross-validation on the GMR
reconstruction error. (The fit from raw demonstrations, with the pipeline's defaults, is
:func:`lfd.pipeline.stages.fit`.)

Lives apart from :mod:`lfd.models.gmm` because it scores models through :mod:`lfd.models.gmr`, which builds on
the mixture: gmm <- gmr <- selection keeps the import graph one-way.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from lfd.data.matrix import DataMatrix
from lfd.models.gmm import GMMEstimator
from lfd.models.gmr import GMR
from lfd.models.mixture import LOG_2PI, GMMError, Mixture, check_fit_data, is_demo_list, single_threaded, stack_demos

__all__ = ["Selection", "select_n_components"]


# --------------------------------------------------------------------------------------------- selection
@dataclass
class Selection:
    """Model-selection curves over K.

    Attributes
    ----------
    k_values : ndarray of int, shape (M,)
    method : str
        ``"cv"`` (held-out GMR reconstruction RMSE), ``"cv_loglik"`` (held-out log-likelihood) or ``"bic"``.
    rule : str
        ``"best"``, ``"within"`` (smallest K within ``tolerance`` of the best, relative) or ``"1se"`` (smallest K
        within one standard error of the best).
    scores, score_std : ndarray, shape (M,)
        The curve the choice is made on and its spread across folds (0 for BIC); lower is better for RMSE and
        BIC, higher for log-likelihood.
    chosen : int
        K picked by the rule; ``best_k`` is the plain optimum.
    bic : ndarray, shape (M,)
        BIC of the model fitted on all data.
    heldout_loglik, heldout_loglik_std : ndarray, shape (M,)
        Mean log-likelihood per held-out row [nats], mean and std over folds.
    heldout_rmse, heldout_rmse_std : ndarray, shape (M,)
        Root-mean-square distance [units of the target, m for position] between the time-GMR mean and the
        held-out demos, mean and std over folds.
    fold_loglik, fold_rmse : ndarray, shape (M, n_folds)
    folds : list of list of int
        Demo indices held out in each fold.
    """

    k_values: np.ndarray
    method: str
    rule: str
    tolerance: float
    scores: np.ndarray
    score_std: np.ndarray
    chosen: int
    best_k: int
    bic: np.ndarray
    heldout_loglik: np.ndarray
    heldout_loglik_std: np.ndarray
    heldout_rmse: np.ndarray
    heldout_rmse_std: np.ndarray
    fold_loglik: np.ndarray
    fold_rmse: np.ndarray
    folds: list = field(default_factory=list)
    inputs: tuple = ("t",)
    target: tuple = ("position",)

    def to_dict(self) -> dict:
        """JSON-serialisable summary (lists of floats)."""
        out = {}
        for key, value in self.__dict__.items():
            out[key] = value.tolist() if isinstance(value, np.ndarray) else value
        out["inputs"], out["target"] = list(self.inputs), list(self.target)
        return out


def _as_data_matrix(data, columns, demo_index) -> DataMatrix:
    """A DataMatrix as is; a plain array with ``columns`` and ``demo_index``, or a list of per-demo arrays with
    ``columns``, as one."""
    if isinstance(data, DataMatrix):
        return data
    if is_demo_list(data):
        data, demo_index = stack_demos(data, demo_index)
    X = np.asarray(data, dtype=float)
    if X.ndim != 2:
        raise GMMError(f"data must be a DataMatrix, a 2-D array or a list of per-demo 2-D arrays, got shape {X.shape}")
    if columns is None or len(columns) != X.shape[1]:
        raise GMMError(
            f"a plain array of {X.shape[1]} columns needs columns= naming each of them, got "
            f"{None if columns is None else list(columns)}"
        )
    if demo_index is None or np.shape(demo_index) != (len(X),):
        raise GMMError(f"a plain array needs demo_index= of shape ({len(X)},) (folds hold out whole demos)")
    return DataMatrix(X, tuple(columns), np.unique(np.asarray(demo_index), return_inverse=True)[1])


def demo_folds(n_demos: int, n_folds: int | None, random_state) -> list[list[int]]:
    if n_demos < 2:
        raise GMMError(f"cross-validation over demonstrations needs at least 2 demos, got {n_demos}")
    if n_folds is None or n_folds >= n_demos:
        return [[i] for i in range(n_demos)]
    if n_folds < 2:
        raise GMMError(f"n_folds must be >= 2, got {n_folds}")
    perm = np.random.default_rng(random_state).permutation(n_demos)
    return [sorted(int(i) for i in part) for part in np.array_split(perm, n_folds)]


def apply_rule(loss: np.ndarray, se: np.ndarray, k_values: np.ndarray, rule: str, tolerance: float) -> int:
    best = int(np.argmin(loss))
    if rule == "best":
        return int(k_values[best])
    if rule == "within":
        limit = loss[best] + tolerance * abs(loss[best])
    elif rule == "1se":
        limit = loss[best] + se[best]
    else:
        raise GMMError(f"unknown selection rule {rule!r}; use 'within', '1se' or 'best'")
    ok = np.flatnonzero(loss <= limit)
    return int(k_values[ok[np.argmin(k_values[ok])]])


def refit(mixture: Mixture, X: np.ndarray, *, reg_covar: float, tol: float, max_iter: int) -> Mixture:
    """EM on ``X`` (n, D) started from ``mixture``: scikit-learn's EM for full covariances, step for step.

    The same E-step (log-densities through the precision Cholesky factors, log-sum-exp), M-step (weights,
    means, covariances plus ``reg_covar``, then the precision factors) and stopping rule (the mean
    log-likelihood of an E-step changes by less than ``tol``) as :class:`sklearn.mixture.GaussianMixture`, with
    every component handled in one array operation instead of a Python loop over them; the results agree with
    scikit-learn's to rounding (``tests/models/test_selection.py``). Model selection runs this for every fold.

    Three rearrangements keep it cheap without changing the numbers beyond rounding: the rows are centred on
    their mean first (EM is translation-equivariant and ``reg_covar`` is added to variances, so nothing
    changes but the cancellation in the next steps), which lets both the Mahalanobis distances and the
    covariances come from matrix products with the rows' outer products ``x_n x_nᵀ`` (``<x xᵀ, P_k> −
    2 xᵀP_kμ_k + μ_kᵀP_kμ_k`` and ``Σ_k = Σ_n r_nk x_n x_nᵀ / N_k − μ_k μ_kᵀ``); and the responsibilities reuse the
    exponentials of the log-sum-exp instead of a second ``exp``.
    """
    n, d = X.shape
    k = mixture.n_components
    shift = X.mean(axis=0)
    X = X - shift
    outer = (X[:, :, None] * X[:, None, :]).reshape(n, d * d)
    weights, means = mixture.weights, mixture.means - shift
    prec_chol = np.swapaxes(np.linalg.inv(np.linalg.cholesky(mixture.covariances)), 1, 2)
    diag = np.arange(d)
    lower_bound = -np.inf
    for _ in range(int(max_iter)):
        # E-step: (x - mu_k)^T P_k (x - mu_k) = <x x^T, P_k> - 2 x^T P_k mu_k + mu_k^T P_k mu_k, two products
        # for all components (the centred rows keep the cancellation at rounding: tests/models/test_selection.py)
        precision = prec_chol @ np.swapaxes(prec_chol, 1, 2)
        p_mu = np.einsum("kde,ke->kd", precision, means)
        maha = outer @ precision.reshape(k, d * d).T - 2.0 * (X @ p_mu.T) + np.einsum("kd,kd->k", means, p_mu)
        log_det = np.log(prec_chol[:, diag, diag]).sum(axis=1)
        weighted = -0.5 * (d * LOG_2PI + maha) + log_det + np.log(weights)
        top = weighted.max(axis=1, keepdims=True)
        scaled = np.exp(weighted - top)
        total = scaled.sum(axis=1, keepdims=True)
        resp = scaled / total
        previous, lower_bound = lower_bound, float((np.log(total) + top).mean())
        # M-step
        nk = resp.sum(axis=0) + 10 * np.finfo(float).eps
        means = resp.T @ X / nk[:, None]
        covariances = (resp.T @ outer).reshape(k, d, d) / nk[:, None, None] - means[:, :, None] * means[:, None, :]
        covariances[:, diag, diag] += reg_covar
        weights = nk / nk.sum()
        try:
            prec_chol = np.swapaxes(np.linalg.inv(np.linalg.cholesky(covariances)), 1, 2)
        except np.linalg.LinAlgError:
            raise GMMError(f"EM with K={k}: a component's covariance became singular; raise reg_covar") from None
        if abs(lower_bound - previous) < tol:
            break
    return Mixture(weights, means + shift, covariances, mixture.columns)


@single_threaded
def select_n_components(
    data,
    k_values: Iterable[int],
    *,
    columns: Sequence[str] | None = None,
    demo_index=None,
    method: str = "cv",
    n_folds: int | None = None,
    rule: str | None = None,
    tolerance: float = 0.02,
    inputs: Sequence[str] = ("t",),
    target: Sequence[str] = ("position",),
    init: str = "kbins",
    reg_covar: float = 1e-6,
    tol: float = 1e-3,
    max_iter: int = 100,
    random_state: int = 0,
    warm_start: bool = False,
    fold_em: str = "lfd",
) -> Selection:
    """Score every K by BIC and by demo-wise cross-validation and pick one.

    Parameters
    ----------
    data : DataMatrix, ndarray (N, D) or list of per-demo ndarrays (N_i, D)
        The rows of all demos; folds never split a demo. A plain array needs ``columns`` and ``demo_index``, a
        list needs ``columns`` (each array is one demo).
    columns : sequence of str, optional
        Names of the columns of a plain array or list; ``inputs`` and ``target`` name some of them (the time
        column is the one named ``"t"``, never a guess).
    demo_index : ndarray of int (N,), optional
        Demo of every row of a plain array.
    k_values : iterable of int
        Candidate numbers of components (the pipeline's range: ``k_min .. k_max`` of :mod:`lfd.pipeline.stages`).
    method : {"cv", "cv_loglik", "bic"}
        Curve the choice is made on. ``"cv"``: held-out reconstruction RMSE of the GMR mean of ``target`` given
        ``inputs`` (time), lower is better. ``"cv_loglik"``: held-out mean log-likelihood. ``"bic"``: BIC of the
        model on all data. All three curves are computed and returned whatever the method.
    n_folds : int, optional
        Number of folds over demos; leave-one-demo-out when omitted or >= the number of demos.
    rule : {"within", "1se", "best"}, optional
        Parsimony rule; default ``"within"`` for ``"cv"`` and ``"best"`` otherwise. Likelihood and BIC keep
        improving with K on smooth demonstrations (``docs/architecture.md``) while the reconstruction error
        flattens, so the default picks the smallest K whose held-out RMSE is within ``tolerance`` (2 %) of the best.
    tolerance : float
        Relative tolerance of ``"within"``.
    inputs, target : sequence of str
        Variables or columns of the GMR used for the reconstruction error.
    warm_start : bool
        Start the EM of every fold from the model of the same K fitted on all demos (the BIC fit, which the
        selection needs anyway) instead of from the fold's own k-bins start: faster (``lfd bench selection``), but
        an approximation: a fold may settle in another optimum, and the 2 % rule can then pick another K when a K
        sits on its edge (measured: ``docs/notes/model-selection.md``). Off by default: every fold fitted from its
        own start.
    fold_em : {"lfd", "sklearn"}
        EM of a fold fitted from its own k-bins start: ``"lfd"`` runs scikit-learn's EM step for step with every
        component in one array operation (:func:`refit`; the same numbers to rounding, so the same K);
        ``"sklearn"`` fits :class:`GMMEstimator` (scikit-learn's ``GaussianMixture``) on every fold, the
        reference that tests and ``lfd bench selection`` compare to. ``init="kmeans"`` always uses the latter.

    Returns
    -------
    Selection

    Warns
    -----
    UserWarning
        When the chosen K is the smallest or the largest of ``k_values``: the best may lie outside the range.
    """
    data = _as_data_matrix(data, columns, demo_index)
    if method not in ("cv", "cv_loglik", "bic"):
        raise GMMError(f"unknown selection method {method!r}; use 'cv', 'cv_loglik' or 'bic'")
    if fold_em not in ("lfd", "sklearn"):
        raise GMMError(f"unknown fold_em {fold_em!r}; use 'lfd' or 'sklearn'")
    rule = rule or ("within" if method == "cv" else "best")
    if rule not in ("within", "1se", "best"):
        raise GMMError(f"unknown selection rule {rule!r}; use 'within', '1se' or 'best'")
    k_values = np.array(sorted({int(k) for k in k_values}), dtype=int)
    if k_values.size == 0 or k_values[0] < 1:
        raise GMMError(f"k_values must be integers >= 1, got {k_values.tolist()}")
    try:
        in_idx = data.index(inputs)
        out_idx = data.index(target)
    except (KeyError, ValueError) as exc:
        raise GMMError(
            f"inputs {list(inputs)} / target {list(target)} do not name columns of the data "
            f"{list(data.columns)} ({exc}); pass inputs= and target="
        ) from None
    folds = demo_folds(data.n_demos, n_folds, random_state)
    lengths = np.bincount(data.demo_index, minlength=data.n_demos)
    smallest_train = min(len(data.X) - lengths[f].sum() for f in folds)
    if smallest_train < k_values[-1]:
        raise GMMError(f"K={k_values[-1]} needs at least {k_values[-1]} training rows, a fold has {smallest_train}")

    def estimator(k) -> GMMEstimator:
        return GMMEstimator(
            int(k), init=init, reg_covar=reg_covar, tol=tol, max_iter=max_iter, random_state=random_state
        )

    m, f = len(k_values), len(folds)
    bic = np.empty(m)
    fold_ll = np.empty((m, f))
    fold_rmse = np.empty((m, f))
    time_column = data.columns.index("t") if "t" in data.columns else None
    fast = init == "kbins" and fold_em == "lfd"
    if fast:
        check_fit_data(data.X, k_values[-1], data.columns)  # what GMMEstimator.fit would refuse

    def fit(k, rows):
        if not fast:
            return (
                estimator(k)
                .fit(data.X[rows], data.demo_index[rows], columns=data.columns, time_column=time_column)
                .mixture_
            )
        # The rows' own k-bins start and scikit-learn's EM step for step, vectorised over components: the
        # reference's numbers to rounding, without GaussianMixture's per-component loops and the statistics a
        # fitted estimator keeps for partial_fit.
        start = Mixture(*estimator(k)._kbins_start(data.X[rows], data.demo_index[rows], time_column), data.columns)
        return refit(start, data.X[rows], reg_covar=reg_covar, tol=tol, max_iter=max_iter)

    everything = np.arange(len(data.X))
    fold_rows = [(np.flatnonzero(~h), np.flatnonzero(h)) for h in (np.isin(data.demo_index, f) for f in folds)]
    for a, k in enumerate(k_values):
        full = fit(k, everything)
        bic[a] = full.bic(data.X)
        for b, (train, test) in enumerate(fold_rows):
            if warm_start:
                mix = refit(full, data.X[train], reg_covar=reg_covar, tol=tol, max_iter=max_iter)
            else:
                mix = fit(k, train)
            fold_ll[a, b] = mix.score(data.X[test])
            mean, _ = GMR(mix, in_idx, out_idx).predict(data.X[test][:, in_idx])
            fold_rmse[a, b] = math.sqrt(np.mean(np.sum((mean - data.X[test][:, out_idx]) ** 2, axis=1)))
    ll, ll_std = fold_ll.mean(axis=1), fold_ll.std(axis=1)
    rmse, rmse_std = fold_rmse.mean(axis=1), fold_rmse.std(axis=1)
    se = np.sqrt(1.0 / f)
    if method == "cv":
        scores, std, loss, loss_se = rmse, rmse_std, rmse, rmse_std * se
    elif method == "cv_loglik":
        scores, std, loss, loss_se = ll, ll_std, -ll, ll_std * se
    else:
        scores, std, loss, loss_se = bic, np.zeros(m), bic, np.zeros(m)
    chosen = apply_rule(loss, loss_se, k_values, rule, tolerance)
    if len(k_values) > 1 and chosen in (k_values[0], k_values[-1]):
        edge = "smallest" if chosen == k_values[0] else "largest"
        warnings.warn(
            f"chosen K={chosen} is the {edge} of k_values {k_values[0]}..{k_values[-1]} ({method}, rule "
            f"{rule!r}); the best K may lie outside the range: widen it",
            UserWarning,
            stacklevel=2,
        )
    return Selection(
        k_values=k_values,
        method=method,
        rule=rule,
        tolerance=float(tolerance),
        scores=scores,
        score_std=std,
        chosen=chosen,
        best_k=int(k_values[np.argmin(loss)]),
        bic=bic,
        heldout_loglik=ll,
        heldout_loglik_std=ll_std,
        heldout_rmse=rmse,
        heldout_rmse_std=rmse_std,
        fold_loglik=fold_ll,
        fold_rmse=fold_rmse,
        folds=folds,
        inputs=tuple(inputs),
        target=tuple(target),
    )
