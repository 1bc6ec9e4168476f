"""Gaussian mixture regression (paper §3.1, §4.3, eqs. 10-15): condition a mixture
(:class:`lfd.models.mixture.Mixture`) on any inputs.

For component k with blocks (i = inputs, o = outputs) the conditional is linear-Gaussian,

    mu_k(x) = mu_o,k + A_k (x - mu_i,k),   A_k = S_oi,k S_ii,k^-1,   S_k|i = S_oo,k - A_k S_io,k,

and the responsibilities are h_k(x) ~ w_k N(x; mu_i,k, S_ii,k). The mixture of conditionals is approximated by one
Gaussian with mean sum_k h_k mu_k(x) and covariance sum_k h_k (S_k|i + mu_k mu_k^T) - mean mean^T.

Everything that does not depend on the query is computed once in :class:`GMR`: whitening matrices and
log-normalisers of the input marginals, the regressors A_k and offsets, the conditional covariances. A batch is then
a few small matrix products and elementwise passes, in blocks of queries:

- the log-densities log w_k N(x; mu_i,k, S_ii,k) are quadratic in x, so they are one product of a fixed (K, nb)
  matrix with the basis [1, x_j, x_j x_l] of the centred inputs; responsibilities follow by a softmax shifted by
  the largest log-normaliser, which bounds every log-density (no overflow, no max over the components); a block
  where some query's densities all but underflow (a sum below 1e-280) is redone shifted by each query's max
  (log space, so no query underflows to 0 / 0);
- because mu_k(x) is affine in x, sum_k h_k mu_k is one product of a fixed matrix with the features
  h_k * [1, x_j], and the covariance sum_k h_k (S_k|i + mu_k mu_k^T) - mean mean^T one product of a fixed matrix
  with the features h_k * [1, x_j, x_j x_l] stacked on the products mean_a mean_c, written straight into the
  (n, d_out, d_out) result (as the means into theirs: no transposing copies).

Both expanded forms lose precision in corner cases (queries far out or very narrow components for the first,
component means spread by much less than their size for the second); there the code switches to the direct forms
(x - mu)^T S^-1 (x - mu) and sum_k h_k (S_k|i + d_k d_k^T), d_k = mu_k(x) - mean, for the block or rows concerned.
:meth:`GMR.predict_one` always uses the direct forms; it serves the 20 Hz control loop.
"""

from __future__ import annotations

import functools
import math
import threading

import numpy as np

from lfd.models.mixture import LOG_2PI, GMMError, Mixture

__all__ = ["GMR", "GMRError", "einsum_sum", "float_path_matches", "numpy_sum"]

# Inputs beyond this distance from the data centre, in units of the input scale, are refused: squared
# distances and features would overflow. Closer queries, however far outside the data, give finite results.
_MAX_RANGE = 1e100
# Queries per block in batch prediction.
_CHUNK = 2048
# Smallest sum of the shifted densities of a query taken as is (see GMR._features).
_SHIFT_FLOOR = 1e-280
# The rounding allowance of the expanded log-densities (GMR._quadratic)
_EIGHT_EPS = 8 * np.finfo(float).eps
# predict's block buffers, per thread and shape: fresh buffers of a block's size cost more in page faults than the
# block's arithmetic, so a batch reuses those of the last few batches (their contents are never returned).
_BUFFERS = threading.local()
_KEPT_BUFFERS = 4


class GMRError(GMMError):
    """Bad GMR inputs/outputs or query."""


class GMR:
    """Conditional of a Gaussian mixture: outputs given inputs, one Gaussian per query.

    Parameters
    ----------
    mixture : Mixture
    inputs, outputs : str, int or sequence of them
        Column names, variable names (``"position"`` -> x, y) or dimension indices. ``outputs`` defaults to every
        dimension not in ``inputs``. The two must not overlap.

    Attributes
    ----------
    input_index, output_index : list of int
        Dimensions of the mixture used as inputs and outputs, in the order of the query and result columns.
    input_columns, output_columns : tuple of str

    Examples
    --------
    Time-driven retrieval ``GMR(m, "t", ("position", "velocity", "goal_delta"))``; state-driven
    ``GMR(m, ("obstacle_distance", "goal_delta"), "velocity")``.
    """

    def __init__(self, mixture: Mixture, inputs, outputs=None):
        if not isinstance(mixture, Mixture):
            raise GMRError(f"GMR needs an lfd.models.mixture.Mixture, got {type(mixture).__name__}")
        self.mixture = mixture
        try:
            i = mixture.index(inputs)
            o = [d for d in range(mixture.n_features) if d not in i] if outputs is None else mixture.index(outputs)
        except GMRError:
            raise
        except GMMError as exc:
            raise GMRError(str(exc)) from None
        if not i:
            raise GMRError("GMR needs at least one input dimension")
        if not o:
            raise GMRError("GMR needs at least one output dimension")
        if len(set(i)) != len(i) or len(set(o)) != len(o):
            raise GMRError(f"repeated dimensions in inputs {i} or outputs {o}")
        both = sorted(set(i) & set(o))
        if both:
            raise GMRError(f"dimension(s) {[mixture.columns[d] for d in both]} are both input and output")
        self.input_index, self.output_index = i, o
        self.input_columns = tuple(mixture.columns[d] for d in i)
        self.output_columns = tuple(mixture.columns[d] for d in o)
        self._precompute()

    @property
    def n_inputs(self) -> int:
        return len(self.input_index)

    @property
    def n_outputs(self) -> int:
        return len(self.output_index)

    def output_slice(self, name: str) -> list[int]:
        """Positions in the result columns of an output variable or column, e.g. ``"velocity"`` -> [2, 3]."""
        idx = self.mixture.index(name)
        missing = [self.mixture.columns[d] for d in idx if d not in self.output_index]
        if missing:
            raise GMRError(f"{name!r} is not among the outputs {self.output_columns}")
        return [self.output_index.index(d) for d in idx]

    # ------------------------------------------------------------------------------------------ precompute
    def _precompute(self) -> None:
        m = self.mixture
        i, o = np.array(self.input_index), np.array(self.output_index)
        K, di, do = m.n_components, len(i), len(o)
        S = m.covariances
        s_ii = S[:, i][:, :, i]
        s_oi = S[:, o][:, :, i]
        s_oo = S[:, o][:, :, o]
        mu_i, mu_o = m.means[:, i], m.means[:, o]
        # The input marginal is whitened by its eigenbasis, clipped at a relative 1e-15 so that a marginal that
        # is singular to machine precision still gives finite (if very peaked) densities.
        lam, vec = np.linalg.eigh(s_ii)
        lam = np.maximum(lam, lam.max(axis=1, keepdims=True) * 1e-15 + np.finfo(float).tiny)
        white = vec.transpose(0, 2, 1) / np.sqrt(lam)[:, :, None]  # W_k with W_k S_ii W_k^T = I
        prec = vec @ (vec.transpose(0, 2, 1) / lam[:, :, None])  # S_ii^-1
        A = s_oi @ prec  # (K, do, di)
        cond = s_oo - A @ s_oi.transpose(0, 2, 1)
        cond = 0.5 * (cond + cond.transpose(0, 2, 1))
        lognorm = np.log(np.maximum(m.weights, 1e-300)) - 0.5 * (di * LOG_2PI + np.log(lam).sum(axis=1))
        # Centre inputs and outputs on the mixture means so that the expanded second moments below carry only
        # the spread of the data, not its absolute position.
        x_c = m.weights @ mu_i
        y_c = m.weights @ mu_o
        b = mu_o - np.einsum("koi,ki->ko", A, mu_i - x_c) - y_c  # mu_k(x) - y_c = b_k + A_k (x - x_c)
        self._K, self._di, self._do = K, di, do
        self._mu_i, self._white, self._lognorm = mu_i, white, lognorm
        self._half_prec = -0.5 * white[:, 0, 0] ** 2 if di == 1 else None
        self._A, self._A2, self._b, self._cond = A, A.reshape(K * do, di), b, cond
        self._cond_flat = cond.reshape(K, do * do)
        self._x_c, self._y_c = x_c, y_c
        self._x_c_col, self._y_c_col = x_c[:, None], y_c[:, None]
        # predict_row's numbers as floats, per component: mu_i,k, W_k's rows, log-normaliser, A_k's rows, b_k, the
        # conditional's rows; einsum sums W_k d_k over j in two lanes where W_k's rows are contiguous, else (W from
        # eigh's transposed eigenvectors: its columns are) one by one
        self._rows = list(zip(mu_i.tolist(), white.tolist(), lognorm.tolist(), A.tolist(), b.tolist(), cond.tolist()))
        self._lanes_over_j = bool(white.strides[2] == white.itemsize or di == 1)
        self._x_c_list, self._y_c_list = x_c.tolist(), y_c.tolist()
        self._x_scale = float(
            np.sqrt(np.max(np.diagonal(s_ii, axis1=1, axis2=2))) + np.max(np.abs(mu_i - x_c)) + 1e-300
        )
        self._lo = float(x_c.min() - _MAX_RANGE * self._x_scale)
        self._hi = float(x_c.max() + _MAX_RANGE * self._x_scale)
        # A lower bound of the smallest eigenvalue of any mixture of conditionals: decides when the expanded
        # second moment is precise enough.
        self._cond_floor = float(max(np.linalg.eigvalsh(cond).min(), 0.0))
        self._cond_trace = np.trace(cond, axis1=1, axis2=2)
        self._b_norm = np.linalg.norm(b, axis=1)
        self._A_norm = np.linalg.norm(A, axis=(1, 2))  # Frobenius, bounds the 2-norm
        # Moments of the mixture of conditionals as sums over basis functions of the centred input,
        # [1, x_j, x_j x_l (j <= l)]: sum_k h_k m_k = sum_f (h * f) @ Pm[f] and
        # sum_k h_k (S_k|i + m_k m_k^T) = sum_f (h * f) @ Ps[f], each a (K, .) matrix fixed per model.
        pairs = [(j, l) for j in range(di) for l in range(j, di)]
        # The log-densities of the input marginals are quadratic in the same basis: log w_k N(x) = Q_k . basis.
        u = mu_i - x_c
        lu = np.einsum("kij,kj->ki", prec, u)
        Q = np.empty((K, 1 + di + len(pairs)))
        Q[:, 0] = lognorm - 0.5 * np.einsum("ki,ki->k", u, lu)
        Q[:, 1 : 1 + di] = lu
        for q, (j, l) in enumerate(pairs):
            Q[:, 1 + di + q] = -0.5 * prec[:, j, j] if j == l else -prec[:, j, l]
        # Shifted by the largest log-normaliser, an upper bound of every log-density (the quadratic form is >= 0):
        # exp never overflows, and the max over the components is not needed unless every one underflows.
        Q_shifted = Q.copy()
        Q_shifted[:, 0] -= lognorm.max()
        self._Q, self._Q_shifted, self._Q_abs = Q, Q_shifted, np.maximum(np.abs(Q), np.abs(Q_shifted))
        Pm = np.zeros((1 + di + len(pairs), K, do))
        Ps = np.zeros((1 + di + len(pairs), K, do, do))
        Pm[0] = b
        Ps[0] = cond + b[:, :, None] * b[:, None, :]
        for j in range(di):
            a = A[:, :, j]
            Pm[1 + j] = a
            Ps[1 + j] = a[:, :, None] * b[:, None, :] + b[:, :, None] * a[:, None, :]
        for q, (j, l) in enumerate(pairs):
            aj, al = A[:, :, j], A[:, :, l]
            outer = aj[:, :, None] * al[:, None, :]
            Ps[1 + di + q] = outer + outer.transpose(0, 2, 1) if j != l else outer
        self._pairs = pairs
        # the rows of basis that x_j x_l, l = j .. di - 1, fill (pairs are in that order)
        self._pair_rows = [(j, 1 + di + pairs.index((j, j)), 1 + di + pairs.index((j, j)) + di - j) for j in range(di)]
        self._nb = len(Pm)
        # The means' matrix, (do, (1 + di) K): column block f = basis function f (the mean is affine in x).
        self._Pm_all = np.ascontiguousarray(Pm[: 1 + di].transpose(2, 0, 1).reshape(do, (1 + di) * K))
        # predict's covariance is one product of [features; mean_a mean_c] with a fixed matrix, written straight
        # into the (n, do * do) result: the second moment minus the outer product of the mean. The products
        # mean_a mean_(a+s mod do), shift s = 0 .. do // 2, hold every pair (a, c) once (the last do // 2 of them
        # twice when do is even, and those are left out), and they come from one multiplication of two strided
        # views of the mean rows followed by their first do - 1 rows again.
        self._n_shift = do // 2 + 1
        cyclic = [(a, (a + s) % do) for s in range(self._n_shift) for a in range(do)][: do * (do + 1) // 2]
        self._cov_map = np.zeros((self._nb * K + len(cyclic), do * do))
        self._cov_map[: self._nb * K] = Ps.reshape(self._nb * K, do * do)
        for r, (a, c) in enumerate(cyclic):
            self._cov_map[self._nb * K + r, [a * do + c, c * do + a]] = -1.0
        # means = [1; mean] @ [y_c; I]: the centre added and the result transposed in one product
        self._mean_map = np.vstack([y_c[None, :], np.eye(do)])

    # ------------------------------------------------------------------------------------------ queries
    def _check_queries(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        if X.ndim == 0 and self._di == 1:
            X = X.reshape(1, 1)
        elif X.ndim == 1:
            if X.shape[0] != self._di:
                if self._di == 1:
                    X = X[:, None]
                else:
                    raise GMRError(
                        f"query must have {self._di} values ({', '.join(self.input_columns)}), got {X.shape[0]}"
                    )
            else:
                X = X[None, :]
        if X.ndim != 2 or X.shape[1] != self._di:
            raise GMRError(
                f"queries must have shape (n, {self._di}) for inputs {self.input_columns}, got {np.shape(X)}"
            )
        # min and max are NaN if any value is: one test for both errors, the rows looked for only on failure
        if X.size and not (self._lo <= X.min() and X.max() <= self._hi):
            if not np.all(np.isfinite(X)):
                row = int(np.argmax(~np.all(np.isfinite(X), axis=1)))
                raise GMRError(f"query row {row} is not finite: {X[row].tolist()}")
            row = int(np.argmax(np.any((self._lo > X) | (self._hi < X), axis=1)))
            raise GMRError(f"query row {row} {X[row].tolist()} is more than 1e100 input scales from the data")
        return X

    def responsibilities(self, X) -> np.ndarray:
        """Posterior weights h_k(x) of the components, shape (n, K), computed in log space."""
        return self._resp_t(self._check_queries(X)).T.copy()

    def _resp_t(self, X: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Responsibilities transposed, shape (K, n): with the samples on the fast axis the reductions over the
        few components are plain elementwise operations on long rows."""
        # No clipping needed: _check_queries bounds |x - x_c| by 1e100 input scales and the whitening is at most
        # ~3e7 / scale, so squared distances stay below ~1e216 and every log-density is finite.
        if self._half_prec is not None:  # one input
            z2 = np.subtract(X[:, 0], self._mu_i[:, :1], out=out)
            z2 *= z2
            z2 *= self._half_prec[:, None]
        else:
            z = self._white @ (X.T[None, :, :] - self._mu_i[:, :, None])  # (K, di, n)
            z2 = np.einsum("kin,kin->kn", z, z, out=out)
            z2 *= -0.5
        z2 += self._lognorm[:, None]
        z2 -= z2.max(axis=0)
        np.exp(z2, out=z2)
        z2 /= z2.sum(axis=0)
        return z2

    def _precision_checks(self, X: np.ndarray) -> tuple[bool, bool]:
        """Which expanded forms are precise enough for these queries.

        Returns ``quadratic``: the log-densities Q @ basis, whose rounding error grows with |x|^2 / sigma^2, may be
        used (else the direct (x - mu)^T S^-1 (x - mu)); ``check_rows``: some row's second moment could be large
        enough against the smallest conditional variance that its covariance must be checked (and maybe redone
        in the centred form)."""
        m = self._spread(X)
        # sum_k h_k (tr S_k|i + |m_k(x)|^2) <= max_k (tr S_k|i + (|b_k| + ||A_k|| |x - x_c|)^2)
        bound = float(np.max(self._cond_trace + (self._b_norm + self._A_norm * m * math.sqrt(self._di)) ** 2))
        return self._quadratic(m), bound > 1e9 * self._cond_floor

    def _spread(self, X: np.ndarray) -> float:
        """The largest |x_j - x_c,j| of the queries (0 for none)."""
        return float(np.maximum(X.max(axis=0) - self._x_c, self._x_c - X.min(axis=0)).max()) if len(X) else 0.0

    def _quadratic(self, m: float) -> bool:
        """``quadratic`` of :meth:`_precision_checks` for queries within m of the centre."""
        mags = np.empty(self._nb)
        mags[0] = 1.0
        mags[1 : 1 + self._di] = m
        mags[1 + self._di :] = m * m
        return bool(_EIGHT_EPS * float((self._Q_abs @ mags).max()) < 1e-9)

    def _features(self, X: np.ndarray, second: bool, quadratic: bool, work: dict | None = None) -> np.ndarray:
        """h_k(x) times the basis functions [1, x_j, x_j x_l] of the centred inputs, stacked: (nb * K, n).

        Filled in place in buffers (``work``: reused across the blocks of one call, see :meth:`_work`): fresh
        large temporaries cost more in page faults than the arithmetic."""
        K, n, di = self._K, len(X), self._di
        nb = self._nb if second else 1 + di
        work = self._work(n) if work is None else work
        basis = work["basis"][:, :n]  # row 0 holds ones
        np.subtract(X.T, self._x_c_col, out=basis[1 : 1 + di])
        for j, a, b in self._pair_rows:  # x_j x_l for every l >= j at once
            np.multiply(basis[1 + j], basis[1 + j : 1 + di], out=basis[a:b])
        F = work["F"][: nb * K, :n]
        if quadratic:
            h = np.matmul(self._Q_shifted, basis, out=F[:K])
            np.exp(h, out=h)
            total = np.add.reduce(h, axis=0, out=work["total"][:n])
            # Below 1e-280 a component that matters could be subnormal (or all of them 0): shift by the max.
            if np.minimum.reduce(total) < _SHIFT_FLOOR:
                h = np.matmul(self._Q, basis, out=F[:K])
                h -= h.max(axis=0)
                np.exp(h, out=h)
                total = np.add.reduce(h, axis=0, out=work["total"][:n])
            np.divide(1.0, total, out=total)
            h *= total
        else:
            h = self._resp_t(X, out=F[:K])
        # h times every basis function f >= 1 at once, into the rows f K .. (f + 1) K - 1 (a view: the rows split)
        np.multiply(h, basis[1:nb, None, :], out=F[K:].reshape(nb - 1, K, n))
        return F

    def _mean_work(self, n: int) -> dict:
        """:meth:`_work`'s buffers for the means of one block of n queries: the basis, the mean's features (the
        first (1 + d_in) K rows of ``F``, the same C layout) and the sums."""
        basis = np.empty((self._nb, n))
        basis[0] = 1.0
        return dict(basis=basis, F=np.empty(((1 + self._di) * self._K, n)), total=np.empty(n))

    def _work(self, n: int) -> dict:
        """Buffers for blocks of up to n queries, this thread's for the shape if it has them."""
        key = (self._nb, self._K, self._do, n)
        kept = _BUFFERS.__dict__.setdefault("work", {})
        work = kept.get(key)
        if work is None:
            if len(kept) >= _KEPT_BUFFERS:
                del kept[next(iter(kept))]
            work = kept[key] = self._new_work(n)
        return work

    def _new_work(self, n: int) -> dict:
        K, do = self._K, self._do
        basis = np.empty((self._nb, n))
        basis[0] = 1.0
        means = np.empty((2 * do, n))  # [1, mean (do rows), mean's first do - 1 rows]
        means[0] = 1.0
        # rows: features (nb * K), then the products of the mean's components (see _precompute)
        return dict(basis=basis, F=np.empty((self._nb * K + self._n_shift * do, n)), total=np.empty(n), means=means)

    def predict(self, X) -> tuple[np.ndarray, np.ndarray]:
        """Mean and covariance of the outputs for a batch of queries.

        Parameters
        ----------
        X : array_like, shape (n, d_in) or (d_in,)
            Input values in :attr:`input_columns` order (for one input, shape (n,) is read as n queries).

        Returns
        -------
        means : ndarray, shape (n, d_out)
        covariances : ndarray, shape (n, d_out, d_out)
            Symmetric positive definite. A single query of shape (d_in,) gives n = 1; see :meth:`predict_one`.
        """
        X = self._check_queries(X)
        n, do = len(X), self._do
        means = np.empty((n, do))
        covs = np.empty((n, do, do))
        quadratic, check_rows = self._precision_checks(X)
        # Blocks keep the temporaries small enough to stay in cache, in buffers reused from block to block.
        work = self._work(min(n, _CHUNK))
        for a in range(0, n, _CHUNK):
            b = min(a + _CHUNK, n)
            self._predict_chunk(X[a:b], means[a:b], covs[a:b], quadratic, check_rows, work)
        return means, covs

    def _predict_chunk(
        self, X: np.ndarray, means: np.ndarray, covs: np.ndarray, quadratic: bool, check_rows: bool, work: dict
    ) -> None:
        n, do, K = len(X), self._do, self._K
        F = self._features(X, True, quadratic, work)
        nf = self._nb * K
        rows = work["means"]
        mean = np.matmul(self._Pm_all, F[: (1 + self._di) * K], out=rows[1 : 1 + do, :n])
        rows[1 + do :, :n] = mean[: do - 1]
        # mean_a and mean_(a+s): the rows from 1 + a, with a step of 0 rows per shift s for the first factor and
        # of one row for the second; their product goes below the features in F.
        step = rows.strides[0]
        first = np.ndarray((self._n_shift, do, n), float, rows, step, (0, step, 8))
        second = np.ndarray((self._n_shift, do, n), float, rows, step, (step, step, 8))
        everything = work["F"][:, :n]
        np.multiply(first, second, out=everything[nf : nf + self._n_shift * do].reshape(self._n_shift, do, n))
        # The expanded form subtracts two numbers of size |m|^2 (in the product below); its rounding error (a few
        # eps |m|^2) must stay well below the smallest conditional variance, else those rows are redone in the
        # centred form.
        flat = covs.reshape(n, do * do)
        np.matmul(everything[: len(self._cov_map)].T, self._cov_map, out=flat)
        np.matmul(rows[: 1 + do, :n].T, self._mean_map, out=means)
        # Entries (a, c) and (c, a) come from equal columns of the product: equal bit for bit unless the BLAS
        # kernel adds up some columns in another order, which a check made once per shape tells.
        if not _product_symmetric(len(self._cov_map), do):
            for a in range(do - 1):
                covs[:, a + 1 :, a] = covs[:, a, a + 1 :]
        if check_rows:
            second_moment = np.einsum("naa->n", covs) + np.einsum("an,an->n", mean, mean)
            risky = second_moment > 1e9 * self._cond_floor
            if risky.any():
                covs[risky] = self._centred_cov(X[risky], F[:K, risky].T)

    def predict_mean(self, X) -> np.ndarray:
        """Means only, shape (n, d_out)."""
        X = self._check_queries(X)
        n = len(X)
        if 0 < n <= _CHUNK:
            # one block (a rollout's step): what the loop below does for it, with buffers of the mean's size
            mean = self._Pm_all @ self._features(X, False, self._quadratic(self._spread(X)), self._mean_work(n))
            mean += self._y_c_col
            return mean.T.copy()
        means = np.empty((len(X), self._do))
        quadratic, _ = self._precision_checks(X)
        work = self._work(min(len(X), _CHUNK))
        for a in range(0, len(X), _CHUNK):
            mean = self._Pm_all @ self._features(X[a : a + _CHUNK], False, quadratic, work)
            mean += self._y_c[:, None]
            means[a : a + _CHUNK] = mean.T
        return means

    def _centred_cov(self, X: np.ndarray, h: np.ndarray) -> np.ndarray:
        comp = ((X - self._x_c) @ self._A2.T).reshape(len(X), self._K, self._do) + self._b
        mean = np.einsum("nk,nko->no", h, comp)
        d = comp - mean[:, None, :]
        cov = np.einsum("nk,nko,nkp->nop", h, d, d)
        cov += (h @ self._cond_flat).reshape(len(X), self._do, self._do)
        return 0.5 * (cov + cov.transpose(0, 2, 1))

    def predict_rows(self, X) -> tuple[np.ndarray, np.ndarray]:
        """Mean (n, d_out) and covariance (n, d_out, d_out) of each query row by the direct (centred) forms.

        For the batched control loop: every row's result is the same, bit for bit, whichever other rows are in
        the batch (no BLAS product, whose rounding can depend on the batch size, and no batch-wide choice of
        form as in :meth:`predict`). Agrees with :meth:`predict_one` to rounding.

        Parameters
        ----------
        X : array_like, shape (n, d_in)
        """
        X = self._check_queries(X)
        d = X[:, None, :] - self._mu_i  # (n, K, di)
        z = np.einsum("kij,nkj->nki", self._white, d)
        logp = self._lognorm - 0.5 * np.einsum("nki,nki->nk", z, z)
        logp -= logp.max(axis=1, keepdims=True)
        h = np.exp(logp)
        h /= h.sum(axis=1, keepdims=True)
        comp = np.einsum("koi,ni->nko", self._A, X - self._x_c) + self._b  # (n, K, do)
        mean = np.einsum("nk,nko->no", h, comp)
        dev = comp - mean[:, None, :]
        cov = np.einsum("nk,nko,nkp->nop", h, dev, dev) + np.einsum("nk,kop->nop", h, self._cond)
        cov = 0.5 * (cov + cov.transpose(0, 2, 1))
        return mean + self._y_c, cov

    def predict_row(self, x) -> tuple[list[float], list[list[float]]]:
        """:meth:`predict_rows` of one query (d_in floats): mean (d_out,) and covariance (d_out, d_out) as lists of
        floats, the same numbers bit for bit, for the one-robot control step: the same operations on floats,
        every sum in the order numpy's ``einsum`` and ``sum`` add a batch of one (:func:`_row_function`); where
        a self-check finds this build of numpy adding otherwise, the batch of one itself. No checks: the caller
        passes finite floats."""
        if not float_path_matches():
            mean, cov = self.predict_rows(np.asarray(x, dtype=float)[None])
            return mean[0].tolist(), cov[0].tolist()
        return self._predict_row_unchecked(x)

    def _predict_row_unchecked(self, x) -> tuple[list[float], list[list[float]]]:
        row = _row_function(self._di, self._do, self._lanes_over_j)
        return row([float(v) for v in x], self._rows, self._x_c_list, self._y_c_list)

    def predict_one(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Fast path for one query (the control loop): mean (d_out,) and covariance (d_out, d_out).

        Same result as ``predict`` for one row, computed in the centred form with a handful of small array
        operations.

        Parameters
        ----------
        x : float or array_like, shape (d_in,)
        """
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape[0] != self._di:
            raise GMRError(f"query must have {self._di} values ({', '.join(self.input_columns)}), got {x.shape[0]}")
        if self._di == 1:
            xf = x[0]
            if not self._lo <= xf <= self._hi:  # also catches NaN
                self._check_queries(x)  # raises the descriptive error
            logp = xf - self._mu_i[:, 0]
            logp *= logp
            logp *= self._half_prec
            logp += self._lognorm
            comp = self._A[:, :, 0] * (xf - self._x_c[0])
        else:
            if not (x.min() >= self._lo and x.max() <= self._hi):
                self._check_queries(x)
            z = np.einsum("kij,kj->ki", self._white, x - self._mu_i)
            logp = self._lognorm - 0.5 * np.einsum("ki,ki->k", z, z)
            comp = (self._A2 @ (x - self._x_c)).reshape(self._K, self._do)
        logp -= logp.max()
        h = np.exp(logp, out=logp)
        h /= h.sum()
        comp += self._b
        mean = h @ comp
        comp -= mean
        cov = (h @ self._cond_flat).reshape(self._do, self._do)
        cov += (comp.T * h) @ comp
        cov += cov.T
        cov *= 0.5
        mean += self._y_c
        return mean, cov


def einsum_sum(terms: list):
    """The sum of ``terms`` (floats or arrays alike, the products of one contraction) in the order numpy's
    ``einsum`` reduces a contiguous axis of them: two SIMD lanes (even and odd terms, each accumulated from 0,
    eight terms a round in the order 6, 4, 2, 0), then lane 0 + lane 1, added to the zero output. The order of
    numpy's x86-64 build (SSE2, no fused multiply-add); :func:`float_path_matches` checks it."""
    n = len(terms)
    lane0 = lane1 = 0.0
    i = 0
    while n - i >= 8:
        for j in (6, 4, 2, 0):
            lane0 = terms[i + j] + lane0
            lane1 = terms[i + j + 1] + lane1
        i += 8
    while i < n:
        lane0 = terms[i] + lane0
        lane1 = (terms[i + 1] if i + 1 < n else 0.0) + lane1
        i += 2
    return 0.0 + (lane0 + lane1)


def numpy_sum(terms: list) -> float:
    """``np.sum`` of a contiguous array of these floats, in numpy's order: one by one below 8 terms, else eight
    running sums combined pairwise and the rest added one by one (numpy's pairwise summation, up to 128 terms)."""
    n = len(terms)
    if n > 128:
        return float(np.sum(np.array(terms)))
    if n < 8:
        out = terms[0]
        for t in terms[1:]:
            out = out + t
        return out
    r = terms[:8]
    i = 8
    while i < n - n % 8:
        r = [r[j] + terms[i + j] for j in range(8)]
        i += 8
    out = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    for t in terms[i:]:
        out = out + t
    return out


def _lanes_source(terms: list[str]) -> str:
    """Source of :func:`einsum_sum` of the terms (expressions), unrolled. The zeros that start each lane are
    left out: they change nothing but the sign of a zero, and the final ``0.0 +`` makes every zero +0.0 as
    theirs does."""
    lanes: list[str | None] = [None, None]

    def add(lane: int, term: str) -> None:
        lanes[lane] = term if lanes[lane] is None else f"({term} + {lanes[lane]})"

    n, i = len(terms), 0
    while n - i >= 8:
        for j in (6, 4, 2, 0):
            add(0, terms[i + j])
            add(1, terms[i + j + 1])
        i += 8
    while i < n:
        add(0, terms[i])
        if i + 1 < n:
            add(1, terms[i + 1])
        i += 2
    return f"(0.0 + {lanes[0]})" if lanes[1] is None else f"(0.0 + ({lanes[0]} + {lanes[1]}))"


def _ordered_source(terms: list[str]) -> str:
    """Source of ``((0 + t_0) + t_1) + ...``, how ``einsum`` sums over an axis that is not its innermost loop,
    unrolled (the leading 0.0 as a final + 0.0: the same number)."""
    return "((" + " + ".join(terms) + ") + 0.0)"


@functools.cache
def _row_function(di: int, do: int, lanes_over_j: bool):
    """:meth:`GMR.predict_row` for d_in = ``di`` inputs and d_out = ``do`` outputs as straight-line float
    arithmetic per component, generated once per shape: every sum written out in the order of
    :meth:`GMR.predict_rows`'s ``einsum`` (:func:`einsum_sum`, or one by one from 0), a few times faster than loops
    over the dimensions in Python or numpy calls on arrays of K. Arguments: the query (di floats),
    ``GMR._rows``, the input and output centres as lists."""
    over_j = _lanes_source if lanes_over_j else _ordered_source
    outs, pairs = range(do), [(o, p) for o in range(do) for p in range(do)]
    src = ["def row(x, rows, x_c, y_c):"]
    src += [f"    x{i} = x[{i}]; xc{i} = x{i} - x_c[{i}]" for i in range(di)]
    src += ["    logp = []; comp = []", "    for mu, W, ln, A, b, _ in rows:"]
    src += ["        " + "; ".join(f"d{j} = x{j} - mu[{j}]" for j in range(di))]
    src += [f"        w = W[{i}]; z{i} = " + over_j([f"w[{j}] * d{j}" for j in range(di)]) for i in range(di)]
    src += ["        logp.append(ln - 0.5 * " + _lanes_source([f"z{i} * z{i}" for i in range(di)]) + ")"]
    regression = _lanes_source([f"a[{i}] * xc{i}" for i in range(di)])
    src += [f"        a = A[{o}]; c{o} = {regression} + b[{o}]" for o in outs]
    src += ["        comp.append((" + "".join(f"c{o}, " for o in outs) + "))"]
    src += ["    top = max(logp)", "    h = exp([v - top for v in logp]).tolist()", "    total = numpy_sum(h)"]
    src += ["    h = [v / total for v in h]"]
    if do == 1:  # einsum reduces a single output over the components in two lanes
        src += ["    m0 = einsum_sum([hk * c[0] for hk, c in zip(h, comp)])", "    cl = []"]
    else:
        src += ["    " + "; ".join(f"m{o} = 0.0" for o in outs), "    for hk, c in zip(h, comp):"]
        src += ["        " + "; ".join(f"m{o} = m{o} + hk * c[{o}]" for o in outs)]
        src += ["    " + "; ".join(f"g{o}{p} = 0.0" for o, p in pairs)]
    src += ["    " + "; ".join(f"s{o}{p} = 0.0" for o, p in pairs), "    for hk, c, row in zip(h, comp, rows):"]
    src += ["        C = row[5]; " + "; ".join(f"e{o} = c[{o}] - m{o}; he{o} = hk * e{o}" for o in outs)]
    src += [f"        s{o}{p} = s{o}{p} + he{o} * e{p}" for o, p in pairs]
    if do == 1:
        src += ["        cl.append(hk * C[0][0])", "    g00 = einsum_sum(cl)"]
    else:
        src += [f"        g{o}{p} = g{o}{p} + hk * C[{o}][{p}]" for o, p in pairs]
    src += [f"    v{o}{p} = s{o}{p} + g{o}{p}" for o, p in pairs]
    cov = ", ".join("[" + ", ".join(f"0.5 * (v{o}{p} + v{p}{o})" for p in outs) + "]" for o in outs)
    src += ["    return [" + ", ".join(f"m{o} + y_c[{o}]" for o in outs) + "], [" + cov + "]"]
    namespace = {"exp": np.exp, "numpy_sum": numpy_sum, "einsum_sum": einsum_sum}
    exec("\n".join(src), namespace)  # our own template: no outside input
    return namespace["row"]


@functools.cache
def _product_symmetric(n_rows: int, do: int) -> bool:
    """Whether ``F.T @ M`` (F of ``n_rows`` rows in a buffer of :data:`_CHUNK` columns, as in
    :meth:`GMR._predict_chunk`) gives equal results in the columns (a, c) and (c, a) of a matrix M of do x do
    symmetric blocks, for a few batch sizes up to a block."""
    rng = np.random.default_rng(0)
    m = rng.normal(size=(n_rows, do, do))
    m = (m + m.transpose(0, 2, 1)).reshape(n_rows, do * do)
    buffer = rng.normal(size=(n_rows, _CHUNK))
    for n in (1, 3, 67, _CHUNK):
        out = np.matmul(buffer[:, :n].T, m).reshape(n, do, do)
        if not np.array_equal(out, out.transpose(0, 2, 1)):
            return False
    return True


@functools.cache
def float_path_matches() -> bool:
    """Whether :meth:`GMR.predict_row` gives :meth:`GMR.predict_rows`'s numbers on this build of numpy: checked once,
    on mixtures of one to ten components with one to three inputs and one or two outputs."""
    rng = np.random.default_rng(0)
    for k, d in ((1, 2), (3, 3), (4, 4), (10, 5)):
        a = rng.normal(size=(k, d, d))
        mixture = Mixture(np.full(k, 1.0 / k), rng.normal(size=(k, d)), a @ a.transpose(0, 2, 1) + np.eye(d))
        for inputs in ([0], list(range(1, d)), list(range(min(3, d - 1)))):
            gmr = GMR(mixture, inputs)
            for x in rng.normal(size=(3, len(inputs))):
                mean, cov = gmr.predict_rows(x[None])
                if gmr._predict_row_unchecked(x) != (mean[0].tolist(), cov[0].tolist()):
                    return False
    return True
