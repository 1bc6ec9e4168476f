"""The Gaussian mixture and its sufficient statistics (what a fitted model is, saved and loaded)."""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack
from scipy.special import logsumexp
from threadpoolctl import ThreadpoolController

from lfd.data.channels import resolve_columns
from lfd.io import LfdFileError, atomic_write_npz, read_npz

#: log(2π), the constant of every Gaussian log-density in models/.
LOG_2PI = math.log(2 * math.pi)

MIXTURE_SCHEMA = "lfd.mixture/1"


class GMMError(ValueError):
    """Data or parameters a mixture cannot be fitted to or built from."""


# --------------------------------------------------------------------------------------------- statistics
#: Time bins of the summary a model keeps of its data (:func:`lfd.models.summary.summarise`).
SUMMARY_BINS = 100
#: Cells per time bin of that summary: up to this many demos (with one row per bin) it holds the rows themselves.
SUMMARY_CELLS_PER_BIN = 8


@dataclass(frozen=True)
class SufficientStatistics:
    """What the M-step needs of the data, and all that an incremental update keeps of the data it has seen.

    Statistics of C groups of rows (components, or the cells of a summary): for responsibilities r (N, C) of data
    X (N, D), ``counts`` N_c = sum_i r_ic, ``sums`` S_c = sum_i r_ic x_i and ``outer`` Q_c = sum_i r_ic x_i x_i^T.
    They add over disjoint sets of rows, scale with a forgetting factor, and give the M-step of EM
    (:meth:`m_step`) without the rows themselves. See :mod:`lfd.models.incremental`.

    Attributes
    ----------
    counts : ndarray, shape (C,)
        Soft row counts, >= 0 [rows; effective rows once forgetting has scaled them].
    sums : ndarray, shape (C, D)
        [units of the data x rows]
    outer : ndarray, shape (C, D, D)
        Symmetric [units of the data squared x rows].
    """

    counts: np.ndarray
    sums: np.ndarray
    outer: np.ndarray

    def __post_init__(self):
        counts = np.array(self.counts, dtype=float)
        sums = np.array(self.sums, dtype=float)
        outer = np.array(self.outer, dtype=float)
        if counts.ndim != 1 or sums.ndim != 2 or sums.shape[0] != counts.shape[0]:
            raise GMMError(f"statistics: counts (C,) and sums (C, D) disagree: {counts.shape} and {sums.shape}")
        c, d = sums.shape
        if outer.shape != (c, d, d):
            raise GMMError(f"statistics: outer products must have shape ({c}, {d}, {d}), got {outer.shape}")
        for name, arr in (("counts", counts), ("sums", sums), ("outer products", outer)):
            if not np.all(np.isfinite(arr)):
                raise GMMError(f"statistics: {name} hold non-finite values")
        if np.any(counts < 0):
            raise GMMError(f"statistics: negative count(s) {counts[counts < 0].tolist()}")
        for name, arr in (("counts", counts), ("sums", sums), ("outer", outer)):
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @classmethod
    def _trusted(cls, counts, sums, outer) -> SufficientStatistics:
        """Build from arrays known to be valid (results of arithmetic on valid statistics), unchecked: the
        incremental EM makes thousands of these."""
        out = object.__new__(cls)
        for name, arr in (("counts", counts), ("sums", sums), ("outer", outer)):
            arr = np.asarray(arr, dtype=float)
            arr.flags.writeable = False
            object.__setattr__(out, name, arr)
        return out

    @classmethod
    def from_data(cls, X, resp) -> SufficientStatistics:
        """Statistics of rows X (N, D) under responsibilities ``resp`` (N, C)."""
        X = np.asarray(X, dtype=float)
        resp = np.asarray(resp, dtype=float)
        n, d = X.shape
        c = resp.shape[1]
        # One matrix product for all C outer-product sums: row i of the left factor is r_i1 x_i, ..., r_iC x_i.
        outer = (resp[:, :, None] * X[:, None, :]).reshape(n, c * d).T @ X
        return cls._trusted(resp.sum(axis=0), resp.T @ X, outer.reshape(c, d, d))

    @classmethod
    def of_rows(cls, X) -> SufficientStatistics:
        """Every row its own group: counts 1, sums x_i, outer x_i x_i^T."""
        X = np.asarray(X, dtype=float)
        return cls(np.ones(len(X)), X, X[:, :, None] * X[:, None, :])

    @classmethod
    def zeros(cls, n_groups: int, n_features: int) -> SufficientStatistics:
        return cls(np.zeros(n_groups), np.zeros((n_groups, n_features)), np.zeros((n_groups, n_features, n_features)))

    @classmethod
    def concatenate(cls, parts: Sequence[SufficientStatistics]) -> SufficientStatistics:
        """The groups of all ``parts`` side by side."""
        return cls(
            np.concatenate([p.counts for p in parts]),
            np.concatenate([p.sums for p in parts]),
            np.concatenate([p.outer for p in parts]),
        )

    @property
    def n_groups(self) -> int:
        return self.counts.shape[0]

    n_components = n_groups

    @property
    def n_features(self) -> int:
        return self.sums.shape[1]

    @property
    def total(self) -> float:
        """Sum of the counts: the (effective) number of rows seen."""
        return float(self.counts.sum())

    @property
    def means(self) -> np.ndarray:
        """Mean of every group, shape (C, D) (zero for an empty group)."""
        return self.sums / np.maximum(self.counts, 1e-300)[:, None]

    def __add__(self, other: SufficientStatistics) -> SufficientStatistics:
        if not isinstance(other, SufficientStatistics):
            return NotImplemented
        if other.sums.shape != self.sums.shape:
            raise GMMError(f"statistics of shapes {self.sums.shape} and {other.sums.shape} cannot be added")
        return SufficientStatistics._trusted(
            self.counts + other.counts, self.sums + other.sums, self.outer + other.outer
        )

    def scaled(self, factor: float) -> SufficientStatistics:
        """Every statistic times ``factor`` (a forgetting factor in (0, 1])."""
        return SufficientStatistics._trusted(factor * self.counts, factor * self.sums, factor * self.outer)

    def select(self, index) -> SufficientStatistics:
        """The groups ``index`` (a boolean mask or integer indices)."""
        return SufficientStatistics._trusted(self.counts[index], self.sums[index], self.outer[index])

    def weighted(self, resp) -> SufficientStatistics:
        """Statistics of K groups from these C groups shared out by ``resp`` (C, K)."""
        resp = np.asarray(resp, dtype=float)
        return SufficientStatistics._trusted(
            resp.T @ self.counts, resp.T @ self.sums, np.tensordot(resp, self.outer, axes=(0, 0))
        )

    def grouped(self, keys) -> SufficientStatistics:
        """Groups with equal ``keys`` (C,) summed into one, in the order of the sorted keys."""
        if self.n_groups == 0:
            return self
        _, inverse = np.unique(np.asarray(keys), return_inverse=True)
        order = np.argsort(inverse, kind="stable")
        starts = np.flatnonzero(np.r_[True, np.diff(inverse[order]) != 0])
        return SufficientStatistics._trusted(
            *(np.add.reduceat(arr[order], starts, axis=0) for arr in (self.counts, self.sums, self.outer))
        )

    def m_step(self, reg_covar: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Weights (C,), means (C, D) and covariances (C, D, D) maximising the expected complete-data likelihood.

        The same arithmetic as scikit-learn's M-step (``10 eps`` added to every count, ``reg_covar`` to every
        covariance diagonal): sum_i r_ic (x_i - mu_c)(x_i - mu_c)^T is expanded as
        Q_c - S_c mu_c^T - mu_c S_c^T + N_c mu_c mu_c^T.
        """
        nk = self.counts + 10 * np.finfo(float).eps
        means = self.sums / nk[:, None]
        cross = self.sums[:, :, None] * means[:, None, :]
        scatter = (
            self.outer
            - cross
            - cross.transpose(0, 2, 1)
            + self.counts[:, None, None] * means[:, :, None] * means[:, None, :]
        )
        covs = scatter / nk[:, None, None]
        covs = 0.5 * (covs + covs.transpose(0, 2, 1))
        diag = np.arange(self.n_features)
        covs[:, diag, diag] += reg_covar
        return nk / nk.sum(), means, covs


# --------------------------------------------------------------------------------------------- Mixture
class Mixture:
    """A Gaussian mixture over named columns.

    Parameters
    ----------
    weights : array_like, shape (K,)
        Component priors, non-negative, summing to 1 (renormalised when within 1e-6 of it).
    means : array_like, shape (K, D)
    covariances : array_like, shape (K, D, D)
        Symmetric positive definite.
    columns : sequence of str, optional
        Names of the D dimensions (see :data:`lfd.data.channels.VARIABLES`); ``x0 .. x{D-1}`` when omitted.
    info : dict, optional
        JSON-serialisable metadata kept with the model (preprocessing, time horizon, selection scores).
    statistics : SufficientStatistics, optional
        The sufficient statistics of the data the model was fitted to (K components, D features), which
        :meth:`GMMEstimator.partial_fit` updates with new data; ``None`` for a model that cannot be updated.
    summary : SufficientStatistics, optional
        A finer summary of the same data (C cells over D features, :func:`lfd.models.summary.summarise`), which
        the incremental EM revisits; ``info["summary"]`` records its time bins.
    """

    def __init__(
        self,
        weights,
        means,
        covariances,
        columns: Sequence[str] | None = None,
        info: dict | None = None,
        statistics: SufficientStatistics | None = None,
        summary: SufficientStatistics | None = None,
    ):
        weights = np.array(weights, dtype=float)
        means = np.array(means, dtype=float)
        covariances = np.array(covariances, dtype=float)
        if means.ndim != 2 or means.shape[0] < 1 or means.shape[1] < 1:
            raise GMMError(f"means must have shape (K >= 1, D >= 1), got {means.shape}")
        k, d = means.shape
        if weights.shape != (k,):
            raise GMMError(f"weights must have shape ({k},), got {weights.shape}")
        if covariances.shape != (k, d, d):
            raise GMMError(f"covariances must have shape ({k}, {d}, {d}), got {covariances.shape}")
        for name, arr in (("weights", weights), ("means", means), ("covariances", covariances)):
            if not np.all(np.isfinite(arr)):
                raise GMMError(f"{name} hold non-finite values")
        if np.any(weights < 0) or abs(weights.sum() - 1.0) > 1e-6:
            raise GMMError(f"weights must be non-negative and sum to 1, got sum {weights.sum():.9g}")
        asym = np.abs(covariances - covariances.transpose(0, 2, 1)).max()
        if asym > 1e-8 * max(1.0, np.abs(covariances).max()):
            raise GMMError(f"covariances are not symmetric (max asymmetry {asym:.3g})")
        covariances = 0.5 * (covariances + covariances.transpose(0, 2, 1))
        try:
            self._chol = np.linalg.cholesky(covariances)
        except np.linalg.LinAlgError:
            bad = [i for i in range(k) if np.linalg.eigvalsh(covariances[i]).min() <= 0]
            raise GMMError(f"covariance of component(s) {bad} is not positive definite") from None
        if columns is None:
            columns = tuple(f"x{i}" for i in range(d))
        columns = tuple(str(c) for c in columns)
        if len(columns) != d or len(set(columns)) != d:
            raise GMMError(f"columns must be {d} distinct names, got {columns}")
        self.weights = weights / weights.sum()
        self.means = means
        self.covariances = covariances
        self.columns = columns
        self.info = dict(info or {})
        if statistics is not None and statistics.sums.shape != (k, d):
            raise GMMError(
                f"statistics are for {statistics.n_components} components x {statistics.n_features} "
                f"features, the mixture has {k} x {d}"
            )
        self._statistics = statistics
        # the rows, log-joint and log-likelihood of a final E-step whose statistics are made on first use
        self._statistics_rows: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        if summary is not None and summary.n_features != d:
            raise GMMError(f"summary cells have {summary.n_features} features, the mixture has {d}")
        self._summary: SufficientStatistics | None = summary
        # what makes the summary on first use (defer_summary)
        self._make_summary: Callable[[], SufficientStatistics] | None = None

    @property
    def statistics(self) -> SufficientStatistics | None:
        """The sufficient statistics of the model's data (see the class docstring); those of an E-step
        registered by :meth:`defer_statistics` are made here, the first time they are asked for."""
        if self._statistics_rows is not None:
            X, log_joint, log_norm = self._statistics_rows
            resp = np.exp(log_joint - log_norm[:, None])
            self._statistics, self._statistics_rows = SufficientStatistics.from_data(X, resp), None
        return self._statistics

    @statistics.setter
    def statistics(self, value: SufficientStatistics | None) -> None:
        self._statistics, self._statistics_rows = value, None

    def defer_statistics(self, X: np.ndarray, log_joint: np.ndarray, log_norm: np.ndarray) -> None:
        """Register the statistics of rows ``X`` (N, D) under the responsibilities ``exp(log_joint − log_norm)``
        (log_joint (N, K) as :meth:`_log_joint` gives it, log_norm (N,) its log-sum-exp), made (from a copy of
        the rows) when first asked for: a model that is only fitted and queried never pays for them."""
        X = np.array(X, dtype=float)
        n, k = np.shape(log_joint)
        if X.shape != (n, self.n_features) or k != self.n_components or np.shape(log_norm) != (n,):
            raise GMMError(f"statistics rows {X.shape}, log-joint {np.shape(log_joint)} do not fit this mixture")
        self._statistics, self._statistics_rows = None, (X, log_joint, log_norm)

    @property
    def summary(self) -> SufficientStatistics | None:
        """The summary of the model's data (see the class docstring); one registered by :meth:`defer_summary`
        is built here, the first time it is asked for."""
        if self._make_summary is not None:
            self._summary, self._make_summary = self._make_summary(), None
        return self._summary

    @summary.setter
    def summary(self, value: SufficientStatistics | None) -> None:
        self._summary, self._make_summary = value, None

    def defer_summary(self, make: Callable[[], SufficientStatistics]) -> None:
        """Register ``make``, which returns the summary of the model's data (cells over the mixture's D features),
        called when the summary is first asked for (:meth:`save`, an incremental update): a model that is only
        fitted and queried never pays for the agglomeration. The estimator passes it
        (:func:`lfd.models.summary.summarise` of its rows), so that a process that only loads and queries mixtures
        does not import the agglomeration's scipy.cluster."""
        self._summary, self._make_summary = None, make

    @property
    def n_components(self) -> int:
        return self.means.shape[0]

    @property
    def n_features(self) -> int:
        return self.means.shape[1]

    @property
    def n_parameters(self) -> int:
        """Free parameters: K-1 weights, K*D means, K*D*(D+1)/2 covariance entries (as scikit-learn counts)."""
        k, d = self.means.shape
        return int(k - 1 + k * d + k * d * (d + 1) // 2)

    def __repr__(self) -> str:
        return f"Mixture(n_components={self.n_components}, columns={self.columns})"

    def index(self, names: str | int | Iterable[str | int]) -> list[int]:
        """Dimension indices of column names, variable names (``"position"`` -> x, y) or integers."""
        if isinstance(names, (str, int, np.integer)):
            names = [names]
        out: list[int] = []
        for name in names:
            if isinstance(name, (int, np.integer)) and not isinstance(name, bool):
                if not -self.n_features <= name < self.n_features:
                    raise GMMError(f"dimension index {name} out of range for {self.n_features} dimensions")
                out.append(int(name) % self.n_features)
            else:
                try:
                    out.extend(self.columns.index(c) for c in resolve_columns(str(name), self.columns))
                except ValueError:
                    raise GMMError(
                        f"unknown variable or column {name!r}; the model has columns {', '.join(self.columns)}"
                    ) from None
        return out

    def marginal(self, names) -> Mixture:
        """The mixture over a subset of dimensions (without statistics)."""
        idx = self.index(names)
        return Mixture(
            self.weights,
            self.means[:, idx],
            self.covariances[:, idx][:, :, idx],
            [self.columns[i] for i in idx],
            self.info,
        )

    def _check_X(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        if X.ndim == 1:
            X = X[None, :]
        if X.ndim != 2 or X.shape[1] != self.n_features:
            raise GMMError(f"data must have shape (n, {self.n_features}), got {X.shape}")
        check_finite(X, self.columns)
        return X

    def _log_joint(self, X: np.ndarray) -> np.ndarray:
        """log w_k + log N(x; mu_k, S_k), shape (n, K)."""
        n, d = X.shape
        out = np.empty((n, self.n_components))
        # every component's differences in one pass (each laid out as X) while that is small
        diff = None
        if X.size * self.n_components <= 1 << 20:
            if X.flags.c_contiguous:
                diff = rowwise(np.subtract, X[None], self.means, out=np.empty((self.n_components, *X.shape)))
            else:
                diff = X[None] - self.means[:, None, :]
        for k in range(self.n_components):  # K is small; each step is vectorised over the samples
            z = _solve_lower(self._chol[k], (X - self.means[k] if diff is None else diff[k]).T)
            logdet = 2.0 * np.log(np.diag(self._chol[k])).sum()
            out[:, k] = -0.5 * (np.einsum("ij,ij->j", z, z) + d * LOG_2PI + logdet)
        return out + np.log(np.maximum(self.weights, 1e-300))

    def log_likelihood(self, X) -> np.ndarray:
        """Per-sample log density, shape (n,), of data X (n, D) or one sample (D,)."""
        return logsumexp(self._log_joint(self._check_X(X)), axis=1)

    def score(self, X) -> float:
        """Mean log density per sample."""
        return float(self.log_likelihood(X).mean())

    def responsibilities(self, X) -> np.ndarray:
        """Posterior probability of every component for every sample, shape (n, K), computed in log space."""
        lj = self._log_joint(self._check_X(X))
        return np.exp(lj - logsumexp(lj, axis=1, keepdims=True))

    def bic(self, X) -> float:
        """Bayesian information criterion -2 log L + p log n (lower is better), as scikit-learn defines it."""
        X = self._check_X(X)
        return float(-2.0 * self.log_likelihood(X).sum() + self.n_parameters * math.log(len(X)))

    def save(self, path: str | os.PathLike) -> os.PathLike:
        """Write the model to ``path`` (``.npz``, schema ``lfd.mixture/1``) atomically.

        The sufficient statistics and the summary, when the model has them, are the optional fields
        ``stat_counts``, ``stat_sums``, ``stat_outer`` and ``summary_counts``, ``summary_sums``,
        ``summary_outer``; files without them (older ones) load with ``statistics=None`` and ``summary=None``.
        """
        arrays = {
            "weights": self.weights,
            "means": self.means,
            "covariances": self.covariances,
            "columns": np.array(self.columns, dtype=str),
        }
        for prefix, stats in (("stat", self.statistics), ("summary", self.summary)):
            if stats is not None:
                arrays.update({f"{prefix}_{name}": getattr(stats, name) for name in _STAT_FIELDS})
        return atomic_write_npz(path, MIXTURE_SCHEMA, arrays, {"info": self.info})

    @classmethod
    def load(cls, path: str | os.PathLike) -> Mixture:
        """Read a model written by :meth:`save`; raises :class:`lfd.io.LfdFileError` for anything else."""
        arrays, meta = read_npz(path, MIXTURE_SCHEMA)
        for key in ("weights", "means", "covariances", "columns"):
            if key not in arrays:
                raise LfdFileError(f"{path}: missing field {key!r}")
        for key in ("weights", "means", "covariances"):
            if not np.issubdtype(arrays[key].dtype, np.number):
                raise LfdFileError(f"{path}: field {key!r} is not numeric (dtype {arrays[key].dtype})")
        info = meta.get("info", {})
        if not isinstance(info, dict):
            raise LfdFileError(f"{path}: field __meta__.info must be a JSON object, got {type(info).__name__}")
        try:
            stats, summary = (_read_statistics(arrays, prefix, path) for prefix in ("stat", "summary"))
            return cls(
                arrays["weights"],
                arrays["means"],
                arrays["covariances"],
                [str(c) for c in np.atleast_1d(arrays["columns"])],
                info,
                stats,
                summary,
            )
        except GMMError as exc:
            raise LfdFileError(f"{path}: {exc}") from None


def _read_statistics(arrays: dict, prefix: str, path) -> SufficientStatistics | None:
    """The optional statistics fields ``{prefix}_counts/sums/outer`` of a model file, or None."""
    keys = [f"{prefix}_{name}" for name in _STAT_FIELDS]
    present = [key for key in keys if key in arrays]
    if not present:
        return None
    if len(present) < len(keys):
        missing = next(key for key in keys if key not in arrays)
        raise LfdFileError(f"{path}: missing field {missing!r} (statistics are stored in three fields)")
    for key in keys:
        if not np.issubdtype(arrays[key].dtype, np.number):
            raise LfdFileError(f"{path}: field {key!r} is not numeric (dtype {arrays[key].dtype})")
    try:
        return SufficientStatistics(*(arrays[key] for key in keys))
    except GMMError as exc:
        raise LfdFileError(f"{path}: fields {prefix}_*: {exc}") from None


_STAT_FIELDS = ("counts", "sums", "outer")


def check_finite(X: np.ndarray, columns: Sequence[str] | None = None) -> None:
    bad = ~np.isfinite(X)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        name = columns[col] if columns is not None and col < len(columns) else f"column {col}"
        raise GMMError(f"data row {row} has a non-finite value ({X[row, col]}) in {name!r}")


# --------------------------------------------------------------------------------------------- EM
def is_demo_list(data) -> bool:
    """Whether ``data`` is a non-empty list or tuple of 2-D arrays, one per demonstration."""
    return isinstance(data, (list, tuple)) and bool(data) and all(np.ndim(a) == 2 for a in data)


def stack_demos(demos, demo_index=None) -> tuple[np.ndarray, np.ndarray]:
    """Per-demo arrays (N_i, D) stacked into rows (N, D) and, unless given, the demo of every row (N,)."""
    if len({np.shape(a)[1] for a in demos}) > 1:
        raise GMMError(f"per-demo arrays differ in columns: {[np.shape(a)[1] for a in demos]}")
    if demo_index is None:
        demo_index = np.repeat(np.arange(len(demos)), [len(a) for a in demos])
    return np.vstack([np.asarray(a, dtype=float) for a in demos]), demo_index


def check_fit_data(X: np.ndarray, n_components: int, columns: Sequence[str] | None = None) -> None:
    """Refuse data a mixture of ``n_components`` cannot be fitted to: non-finite values, fewer rows than
    components (or than 2), a constant column (a degenerate Gaussian). One-line :class:`GMMError`."""
    check_finite(X, columns)
    n, k = len(X), int(n_components)
    if n < max(k, 2):
        raise GMMError(f"{n} data rows are fewer than needed for {k} components (at least {max(k, 2)})")
    spread = X.max(axis=0) - X.min(axis=0)
    const = np.flatnonzero(spread <= 1e-12 * np.maximum(1.0, np.abs(X).max(axis=0)))
    if const.size:
        name = columns[const[0]] if columns is not None else f"column {const[0]}"
        raise GMMError(
            f"data column {name!r} is constant ({X[0, const[0]]:g}); drop it, a Gaussian over it is degenerate"
        )


@functools.cache
def _row_block(n: int, d: int) -> int:
    """Rows per block of :func:`rowwise`: about 2000 numbers, a divisor of ``n`` when one is near."""
    cap = max(1, min(n, 2048 // d))
    return next((b for b in range(cap, cap // 2, -1) if n % b == 0), cap)


def rowwise(op, a: np.ndarray, rows: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``op(a, rows[:, None, :], out=out)`` for a binary ufunc ``op``, C-ordered ``a`` (K or 1, N, D) and ``out``
    (K, N, D), ``rows`` (K, D): the same elementwise results as numpy's broadcast, taken over blocks of rows
    against ``rows`` tiled as many times, so that numpy's inner loop runs over ~2000 numbers instead of D."""
    k, n, d = out.shape
    block = _row_block(n, d)
    full = n - n % block
    tiled = np.tile(rows, (1, block))
    if full:
        shape = (k, full // block, block * d)
        op(a[:, :full].reshape(len(a), *shape[1:]), tiled[:, None, :], out=out[:, :full].reshape(shape))
    if full < n:
        rest = (n - full) * d
        op(a[:, full:].reshape(len(a), rest), tiled[:, :rest], out=out[:, full:].reshape(k, rest))
    return out


def _solve_lower(chol: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``scipy.linalg.solve_triangular(chol, b, lower=True, check_finite=False)`` by the LAPACK call it makes
    (the same numbers), without its validation: ~60 us a call, as much as the solve of a few thousand rows."""
    if chol.flags.f_contiguous:
        x, info = lapack.dtrtrs(chol, b, lower=1)
    else:  # scipy solves the transposed system, trtrs reading Fortran order
        x, info = lapack.dtrtrs(chol.T, b, lower=0, trans=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular matrix: resolution failed at diagonal {info - 1}")
    return x


@functools.cache
def threadpools() -> ThreadpoolController:
    # Made once: inspecting the loaded BLAS/OpenMP libraries costs ~1 ms, as much as a few EM iterations.
    return ThreadpoolController()


def single_threaded(func):
    """Run ``func`` with BLAS/OpenMP limited to one thread.

    Threads only cost on matrices of this size (N x D with D <= 10): with two busy cores, oversubscribed BLAS made
    model selection 10-20x slower. Parallelism belongs to the sweep's processes instead.
    """

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with threadpools().limit(limits=1):
            return func(*args, **kwargs)

    return wrapper
