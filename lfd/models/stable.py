"""A state-driven dynamical system learned from demonstrations whose continuous-time flow provably reaches the target
(the planar field itself, without obstacles; what a discrete integrator or a robot does with it is measured).

SEDS (Khansari-Zadeh & Billard, IEEE T-RO 2011), optionally with the learned quadratic Lyapunov function of
LPV-DS (Figueroa & Billard, CoRL 2018, "P-QLF").

The model
---------
For positions ``x`` (d,) and the target ``x*`` (d,), the velocity field is a mixture of linear systems

    f(x) = Σ_k h_k(x) A_k (x − x*),     h_k(x) = π_k N(x; μ_k, Σ_k) / Σ_j π_j N(x; μ_j, Σ_j),

with K gating Gaussians over positions and one matrix A_k (d, d) [1/s] per component. This is exactly the GMR
mean of SEDS: a GMM over ``[x, ẋ]`` conditioned on ``x`` gives ``Σ_k h_k (A_k x + b_k)`` with
``A_k = Σ_ẋx,k Σ_xx,k⁻¹`` and ``b_k = μ_ẋ,k − A_k μ_x,k``; SEDS's equality constraint ``b_k = −A_k x*`` is
eliminated here by writing the system in ``x − x*`` (any A_k is realised by a joint Gaussian with
``Σ_ẋx = A_k Σ_xx``, ``μ_ẋ = A_k (μ_x − x*)``, see :meth:`StableDS.to_mixture`).

The guarantee
-------------
Lyapunov candidate ``V(x) = (x − x*)ᵀ P (x − x*)`` with ``P = RᵀR ≻ 0`` (R upper triangular): ``P = I`` is SEDS,
a ``P`` learned from the data (below) is LPV-DS's P-QLF. Write ``e = x − x*``, ``y = R e`` and
``Ã_k = R A_k R⁻¹``. Along the flow

    V̇ = 2 eᵀ P ė = 2 yᵀ R ė = Σ_k h_k(x) 2 yᵀ Ã_k y = Σ_k h_k(x) yᵀ (Ã_k + Ã_kᵀ) y.

Constraint (named ``lyapunov_k``, one per component, tolerance ``margin``): ``λ_max(½(Ã_k + Ã_kᵀ)) ≤ −ε`` with
``ε = margin · rate_scale`` [1/s] (``rate_scale`` the data's median ``|ẋ| / |x − x*|``). Then for every x,
because the h_k are non-negative and sum to one,

    V̇ ≤ Σ_k h_k(x) (−2ε |y|²) = −2ε V(x)   ⇒   V(x(t)) ≤ V(x(0)) e^{−2εt},

so V̇ < 0 everywhere off the target, the target is the only equilibrium and every trajectory, from anywhere,
converges to it exponentially (global exponential stability; ``|x(t) − x*| ≤ √cond(P) |x(0) − x*| e^{−εt}``).
For P = I the constraint reads ``A_k + A_kᵀ ≼ −2ε I``: the T-RO paper's ``A_k + A_kᵀ ≺ 0`` with a margin.
What this covers: the exact flow ẋ = f(x) of this field, in continuous time, without obstacles. A numerical
integration of it (:meth:`StableDS.integrate`, RK4) inherits it only up to the step's error, and a robot driven
by it (:mod:`lfd.policies.stable`) is a different system.

Why the constraints hold after fitting: by default (``solver="lbfgs"``) every Ã_k is parameterised so that its
symmetric part is ``−L_k L_kᵀ − ε I`` (``_SEDSProblem``), which satisfies ``lyapunov_k`` for any parameters, and
L-BFGS-B solves the unconstrained problem; with ``solver="slsqp"`` SLSQP is started from a feasible point. Either
way the result is projected onto the constraint set once more before it is stored (:func:`project_lyapunov`: the
eigenvalues of the symmetric part of every Ã_k clipped to ``≤ −ε``, the skew part kept; this is the nearest
feasible matrix in the Frobenius norm). So the stored A_k satisfy every ``lyapunov_k`` exactly, whatever the
optimiser's own tolerance did; :meth:`StableDS.constraints` reports the slack of each, and the tests check V̇ < 0
numerically on fitted models.

Fitting
-------
All in scaled coordinates ``z = (x − x*) / s``, ``ż = ẋ / s`` (s: the RMS distance of the data from the target;
A_k is unchanged by this scaling).

1. Gating start: EM (scikit-learn) on ``[z, c ż]`` with ``c`` making positions and velocities of one size, as
   SEDS initialises: components then split where the flow turns, not only where the data lies. Its marginal
   over positions is the starting gating.
2. P (``lyapunov="learned"``): minimise the mean ``max(0, ψ_n + ψ_margin)²`` of the cosines
   ``ψ_n = ∇V(x_n)ᵀ ẋ_n / (|∇V(x_n)| |ẋ_n|)`` between the Lyapunov gradient and the demonstrated velocity
   (positive = the demonstration climbs V there), over ``P = LLᵀ + η tr(LLᵀ) I`` normalised to unit trace
   (``η = p_floor``: P stays positive definite with condition number at most ``(1 + d η)/ η``; named
   constraint ``p_positive``). L-BFGS, from P = I.
3. A_k start: with the gating fixed, least squares of ``ż ≈ Σ_k h_k A_k z`` (linear in the A_k, one solve),
   projected onto the constraint set.
4. SEDS: minimise the mean squared velocity error (SEDS-MSE), weighted by the inverse mean squared speed, over
   the A_k and, with ``optimize_gating=True``, the gating too (log-priors, means, Cholesky factors of the
   precisions with log diagonals) subject to every ``lyapunov_k``, by L-BFGS-B over the factored Ã_k (default)
   or by SLSQP over free Ã_k, with the analytic gradient of the objective (and, for SLSQP, of the constraints:
   ``dλ_max(S)/dÃ = v vᵀ`` for the top eigenvector v of the symmetric part S).
   Nothing here depends on d: demonstrations of any dimension.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np
from scipy import optimize
from scipy.special import logsumexp
from sklearn.mixture import GaussianMixture

from lfd.io import LfdFileError, atomic_write_npz, read_npz
from lfd.models.demos import fit_inputs
from lfd.models.mixture import Mixture, single_threaded

__all__ = ["STABLE_SCHEMA", "StableDS", "StableDSError", "project_lyapunov", "symmetric_max_eigenvalue"]

STABLE_SCHEMA = "lfd.stable/1"


class StableDSError(ValueError):
    """Data or parameters a stable dynamical system cannot be fitted to or built from."""


# --------------------------------------------------------------------------------------------- linear algebra
def symmetric_max_eigenvalue(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest eigenvalue (K,) of ½(A_k + A_kᵀ) for A (K, d, d), and its unit eigenvectors (K, d)."""
    S = 0.5 * (A + np.swapaxes(A, -1, -2))
    w, v = np.linalg.eigh(S)
    return w[..., -1], v[..., :, -1]


def project_lyapunov(A: np.ndarray, eps: float) -> np.ndarray:
    """Nearest matrices (Frobenius) to A (K, d, d) whose symmetric parts have every eigenvalue ≤ −eps.

    The skew part ½(A − Aᵀ) is kept (it does not enter ``yᵀ A y``); the symmetric part's eigenvalues are clipped.
    """
    S = 0.5 * (A + np.swapaxes(A, -1, -2))
    W = 0.5 * (A - np.swapaxes(A, -1, -2))
    w, v = np.linalg.eigh(S)
    w = np.minimum(w, -eps)
    return np.einsum("kij,kj,klj->kil", v, w, v) + W


def _logsumexp_columns(a: np.ndarray) -> np.ndarray:
    """``scipy.special.logsumexp(a, axis=0, keepdims=True)`` (1, n) of a real float array a (K, n), bit for bit.

    scipy's own operations in its order: the column's largest term left out of the sum of exponentials and added
    back by ``log1p`` (ties counted in ``m``, ``log1p(s / m) + log m + max``), and its direct
    ``log(sum(exp(a)))`` where that is not finite (a column of -inf, +inf or NaN); without its array-API dispatch
    and the passes that cannot change a real result (the sign of a sum of exponentials, and so its NaN mask, is
    never negative; s == 0 gives s / m == s for m >= 1, and m = 0 only in a NaN column, where s is NaN already):
    ~25 numpy calls and wrappers fewer a call, which is most of the cost for the few hundred points of a
    rollout step.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        a_max = a.max(axis=0, keepdims=True)
        top = a == a_max
        m = top.sum(axis=0, keepdims=True, dtype=float)
        s = np.exp(np.where(top, -np.inf, a) - a_max).sum(axis=0, keepdims=True)
        s /= m
        out = np.log1p(s)
        out += np.log(m)
        out += a_max
        finite = np.isfinite(out)
        if not finite.all():
            out = np.where(finite, out, np.log(np.exp(a).sum(axis=0, keepdims=True)))
    return out


# --------------------------------------------------------------------------------------------- the model
class StableDS:
    """SEDS / LPV-DS: a globally exponentially stable mixture of linear systems, learned from demonstrations.

    Parameters
    ----------
    n_components : int
        K, the number of linear systems (and gating Gaussians).
    lyapunov : {"identity", "learned"}
        ``"identity"``: V = |x − x*|², the T-RO 2011 SEDS condition. ``"learned"``: V = (x − x*)ᵀP(x − x*) with P
        fitted to the demonstrations first (LPV-DS's P-QLF), which lets the flow move away from the target in
        Euclidean distance where the demonstrations do.
    margin : float
        The constraints ask ``λ_max(½(Ã_k + Ã_kᵀ)) ≤ −margin · rate_scale``; the guaranteed decay rate of V is
        twice that [1/s]. Must be positive.
    optimize_gating : bool
        Optimise the gating Gaussians jointly with the A_k (SEDS); False keeps EM's gating (LPV-DS), a convex
        problem in the A_k.
    max_iter : int
        Iterations of the optimiser (``solver``).
    tol : float
        The optimiser's stopping tolerance on the (scaled) objective.
    reg_covar : float
        Added to the diagonal of the EM covariances (in scaled units).
    p_floor, psi_margin : float
        P-QLF: the floor η of P's spectrum (P's smallest eigenvalue is at least η / (1 + d η) of its trace) and
        the cosine margin of its loss.
    max_samples : int
        The fit uses at most this many samples (evenly strided); prediction and checks are not limited.
    random_state : int
        Seed of the EM start.
    solver : {"lbfgs", "slsqp"}
        ``"lbfgs"``: L-BFGS-B over Ã_k factored to satisfy the constraints by construction; ``"slsqp"``: SLSQP
        over free Ã_k with the constraints.
    columns : sequence of str, optional
        The position channels when :meth:`fit` is given demonstrations (default ``x``, ``y``).

    Attributes
    ----------
    target_ : ndarray (d,)
    priors_ : ndarray (K,)
    means_ : ndarray (K, d)
        Gating means [position units].
    covariances_ : ndarray (K, d, d)
        Gating covariances [position units²].
    A_ : ndarray (K, d, d)
        System matrices [1/s].
    P_ : ndarray (d, d)
        Lyapunov matrix (unit trace).
    eps_ : float
        The margin ε [1/s] of every constraint.
    rate_scale_ : float
    n_iter_ : int
    fit_time_ : float
        Seconds the fit took.
    loss_init_, loss_ : float
        Relative velocity MSE at the projected start and at the end.
    optimizer_message_ : str
    max_violation_before_projection_ : float
        How far SLSQP's result broke a ``lyapunov_k`` before the final projection (≤ 0: it did not).
    """

    #: What the model was fitted to: a fit from demonstrations records it (:func:`lfd.models.demos.dynamics_data`'s
    #: ``info``: columns, units, target and where it came from, ...), a fit from arrays leaves it empty, :meth:`load`
    #: restores the ``info`` saved; :meth:`save` falls back to it.
    info_: dict

    def __init__(
        self,
        n_components: int = 6,
        *,
        lyapunov: str = "learned",
        margin: float = 0.05,
        optimize_gating: bool = True,
        max_iter: int = 300,
        tol: float = 1e-7,
        reg_covar: float = 1e-4,
        p_floor: float = 0.02,
        psi_margin: float = 0.1,
        max_samples: int = 700,
        solver: str = "lbfgs",
        random_state: int = 0,
        columns: Sequence[str] | None = None,
    ):
        self.n_components = n_components
        self.lyapunov = lyapunov
        self.margin = margin
        self.optimize_gating = optimize_gating
        self.max_iter = max_iter
        self.tol = tol
        self.reg_covar = reg_covar
        self.p_floor = p_floor
        self.psi_margin = psi_margin
        self.max_samples = max_samples
        self.solver = solver
        self.random_state = random_state
        self.columns = columns

    # ------------------------------------------------------------------ scikit-learn protocol
    _PARAMS = (
        "n_components",
        "lyapunov",
        "margin",
        "optimize_gating",
        "max_iter",
        "tol",
        "reg_covar",
        "p_floor",
        "psi_margin",
        "max_samples",
        "solver",
        "random_state",
        "columns",
    )

    def get_params(self, deep: bool = True) -> dict:
        return {name: getattr(self, name) for name in self._PARAMS}

    def set_params(self, **params) -> StableDS:
        for name, value in params.items():
            if name not in self._PARAMS:
                raise StableDSError(f"unknown parameter {name!r}; known: {', '.join(self._PARAMS)}")
            setattr(self, name, value)
        return self

    def __repr__(self) -> str:
        return f"StableDS(n_components={self.n_components}, lyapunov={self.lyapunov!r})"

    def _validate_params(self) -> None:
        k = self.n_components
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise StableDSError(f"n_components must be a positive integer, got {k!r}")
        if self.solver not in ("lbfgs", "slsqp"):
            raise StableDSError(f"solver must be 'lbfgs' or 'slsqp', got {self.solver!r}")
        if self.lyapunov not in ("identity", "learned"):
            raise StableDSError(f"lyapunov must be 'identity' or 'learned', got {self.lyapunov!r}")
        for name in ("margin", "tol", "reg_covar", "p_floor"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise StableDSError(f"{name} must be a positive number, got {value!r}")
        for name in ("max_iter", "max_samples"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise StableDSError(f"{name} must be a positive integer, got {value!r}")

    # ------------------------------------------------------------------ fit
    @single_threaded
    def fit(self, X, y=None, target=None, *, columns: Sequence[str] | None = None) -> StableDS:
        """Learn the field from positions X (N, d) and their velocities y (N, d) [units/s], or from demonstrations.

        Parameters
        ----------
        X : array-like (N, d), or demonstrations
            Positions; or a list of :class:`lfd.data.Demonstration`, a :class:`~lfd.data.RawDemos` or
            :class:`~lfd.data.ProcessedDemos` set, whose positions (the channels ``columns``), velocities
            (their time derivative on each demonstration's own time) and target come from
            :func:`lfd.models.demos.dynamics_data`, which checks that they end at one point (an error) and at rest
            (a :class:`lfd.models.demos.NotAtRestWarning`), and whose ``info`` becomes :attr:`info_`.
        y : array-like (N, d)
            Velocities for position arrays; None with demonstrations.
        target : array-like (d,), optional
            The attractor x*; default the origin for arrays (data given relative to the target), the
            demonstrations' common end for demonstrations.
        columns : sequence of str, optional
            The position channels of demonstrations; default the ``columns`` parameter, else ``x``, ``y``.
        """
        self._validate_params()
        X, y, target, info = fit_inputs(X, y, target, self.columns if columns is None else columns, StableDSError)
        X, y, target = check_data(X, y, target)
        t0 = time.perf_counter()
        stride = max(1, int(math.ceil(len(X) / self.max_samples)))
        X, y = X[::stride], y[::stride]
        if len(X) < self.n_components:
            raise StableDSError(f"{len(X)} samples (after striding) for {self.n_components} components")
        d = X.shape[1]
        e = X - target
        scale = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
        if not scale > 0:
            raise StableDSError("every sample is at the target: nothing to learn")
        z, zd = e / scale, y / scale
        dist, speed = np.linalg.norm(z, axis=1), np.linalg.norm(zd, axis=1)
        moving = (dist > 1e-9) & (speed > 1e-12)
        if not moving.any():
            raise StableDSError("no sample moves away from the target: the velocities are all zero")
        self.rate_scale_ = float(np.median(speed[moving] / dist[moving]))
        eps = float(self.margin * self.rate_scale_)

        P = _fit_lyapunov_matrix(z, zd, self.p_floor, self.psi_margin) if self.lyapunov == "learned" else np.eye(d)
        R = np.linalg.cholesky(P).T  # P = RᵀR, R upper triangular
        Rinv = np.linalg.inv(R)
        yz, yzd = z @ R.T, zd @ R.T  # coordinates in which V = |y|²
        W = Rinv.T @ Rinv  # the loss stays the velocity error in z: |R⁻¹ (ŷ̇ − ẏ)|²
        weight = 1.0 / float(np.mean(np.sum(zd * zd, axis=1)))

        priors, means, covs = _em_gating(yz, yzd, self.n_components, self.reg_covar, self.random_state)
        gating = _Gating.from_moments(priors, means, covs)
        A0 = project_lyapunov(_least_squares_A(gating.responsibilities(yz), yz, yzd, W), eps)
        factored = self.solver == "lbfgs"
        problem = _SEDSProblem(yz, yzd, W, weight, gating, eps, self.optimize_gating, factored)
        theta0 = problem.pack(A0, gating)
        self.loss_init_ = float(problem.loss(theta0))
        if factored:
            res = optimize.minimize(
                problem.loss,
                theta0,
                jac=problem.gradient,
                method="L-BFGS-B",
                options={"maxiter": int(self.max_iter), "ftol": float(self.tol), "gtol": 1e-9},
            )
        else:
            res = optimize.minimize(
                problem.loss,
                theta0,
                jac=problem.gradient,
                method="SLSQP",
                constraints=[{"type": "ineq", "fun": problem.slack, "jac": problem.slack_jacobian}],
                options={"maxiter": int(self.max_iter), "ftol": float(self.tol)},
            )
        theta = res.x if np.all(np.isfinite(res.x)) else theta0
        A_tilde, gating = problem.unpack(theta)
        self.max_violation_before_projection_ = float((symmetric_max_eigenvalue(A_tilde)[0] + eps).max())
        A_tilde = project_lyapunov(A_tilde, eps)
        self.loss_ = float(problem.loss(problem.pack(A_tilde, gating)))
        if not self.loss_ <= self.loss_init_:  # SLSQP may stop worse than its feasible start
            A_tilde, gating = project_lyapunov(A0, eps), problem.unpack(theta0)[1]
            self.loss_ = self.loss_init_

        # Back to the data's units: x − x* = s R⁻¹ y.
        self.target_ = target
        self.scale_ = scale
        self.P_ = P
        self.eps_ = eps
        self.A_ = np.einsum("ij,kjl,lm->kim", Rinv, A_tilde, R)
        self.priors_ = gating.priors()
        self.means_ = target + scale * gating.means @ Rinv.T
        cov_y = gating.covariances()
        self.covariances_ = scale**2 * np.einsum("ij,kjl,ml->kim", Rinv, cov_y, Rinv)
        self.n_iter_ = int(res.nit)
        self.optimizer_message_ = str(res.message)
        self.fit_time_ = time.perf_counter() - t0
        self.info_ = info
        self._prepare()
        return self

    # ------------------------------------------------------------------ use
    def _prepare(self) -> None:
        self._gating = _Gating.from_moments(self.priors_, self.means_, self.covariances_)
        self._R = np.linalg.cholesky(self.P_).T
        g = self._gating
        self._logit0 = g.w + np.log(np.abs(np.diagonal(g.U, axis1=1, axis2=2))).sum(axis=1)
        # predict's constants: the views its products were made with (the same strides, so the same BLAS calls)
        self._logit0_col = self._logit0[:, None]
        self._means_col = g.means[:, None, :]
        self._U_T = np.swapaxes(g.U, 1, 2)
        self._A_T = np.swapaxes(self.A_, 1, 2)
        # predict_row's numbers as lists of floats
        self._row = (self.target_.tolist(), g.means.tolist(), g.U.tolist(), self._logit0.tolist(), self.A_.tolist())

    def predict_one(self, x) -> np.ndarray:
        """:meth:`predict` for one position (d,) without validation: the control loop's fast path."""
        g = self._gating
        u = np.matmul(g.U, (x - g.means)[:, :, None])[:, :, 0]
        ell = self._logit0 - 0.5 * np.sum(u * u, axis=1)
        h = np.exp(ell - ell.max())
        return (h / h.sum()) @ np.matmul(self.A_, x - self.target_)

    def predict_rows(self, X) -> np.ndarray:
        """:meth:`predict` (n, d) without validation, in elementwise arithmetic only (loops over components and
        dimensions, no ``matmul``): each row's velocity depends on that row alone, bit for bit, whatever n is.
        The batched control loop needs that; it equals :meth:`predict` to rounding."""
        X = np.asarray(X, float)
        g = self._gating
        K, d = g.means.shape
        e = [X[:, j] - self.target_[j] for j in range(d)]
        # every component at once, (K, n) arrays, with the operations of a loop over the components in its
        # order; the sums over the components stay one by one from 0
        delta = [X[:, j] - g.means[:, j, None] for j in range(d)]
        q = 0.0
        for i in range(d):
            ui = 0.0
            for j in range(i, d):  # U is upper triangular
                ui = ui + g.U[:, i, j, None] * delta[j]
            q = q + ui * ui
        logits = self._logit0[:, None] - 0.5 * q
        top = logits[0]
        for k in range(1, K):
            top = np.maximum(top, logits[k])
        h = np.exp(logits - top)
        total = 0.0
        for k in range(K):
            total = total + h[k]
        out = np.empty((len(X), d))
        for i in range(d):
            Ae = 0.0
            for j in range(d):
                Ae = Ae + self.A_[:, i, j, None] * e[j]
            hAe = h * Ae
            o = 0.0
            for k in range(K):
                o = o + hAe[k]
            out[:, i] = o / total
        return out

    def predict_row(self, x) -> list[float]:
        """:meth:`predict_rows` of one position (d floats), on Python floats: the same operations in the same
        order, so the same velocity bit for bit (the one-robot control step). No validation."""
        target, means, Us, logit0, As = self._row
        d = len(x)
        if d == 2:
            return self._predict_row2(x[0], x[1])
        e = [x[j] - target[j] for j in range(d)]
        logits = []
        for mean, U, l0 in zip(means, Us, logit0):
            delta = [x[j] - mean[j] for j in range(d)]
            q = 0.0
            for i in range(d):
                ui = 0.0
                for j in range(i, d):
                    ui = ui + U[i][j] * delta[j]
                q = q + ui * ui
            logits.append(l0 - 0.5 * q)
        top = logits[0]
        for ell in logits[1:]:
            top = top if top > ell else ell  # np.maximum's choice on a tie
        total = 0.0
        out = [0.0] * d
        for h, A in zip(np.exp([ell - top for ell in logits]).tolist(), As):
            total = total + h
            for i in range(d):
                Ae = 0.0
                for j in range(d):
                    Ae = Ae + A[i][j] * e[j]
                out[i] = out[i] + h * Ae
        return [o / total for o in out]

    def _predict_row2(self, x0: float, x1: float) -> list[float]:
        """:meth:`predict_row` in the plane, its loops written out (every sum still starts from 0.0)."""
        (t0, t1), means, Us, logit0, As = self._row
        e0, e1 = x0 - t0, x1 - t1
        logits = []
        for (m0, m1), ((u00, u01), (_, u11)), l0 in zip(means, Us, logit0):
            d0, d1 = x0 - m0, x1 - m1
            ui = (0.0 + u00 * d0) + u01 * d1
            q = 0.0 + ui * ui
            ui = 0.0 + u11 * d1
            logits.append(l0 - 0.5 * (q + ui * ui))
        top = logits[0]
        for ell in logits[1:]:
            top = top if top > ell else ell
        total = out0 = out1 = 0.0
        for h, ((a00, a01), (a10, a11)) in zip(np.exp([ell - top for ell in logits]).tolist(), As):
            total = total + h
            out0 = out0 + h * ((0.0 + a00 * e0) + a01 * e1)
            out1 = out1 + h * ((0.0 + a10 * e0) + a11 * e1)
        return [out0 / total, out1 / total]

    def _check_fitted(self) -> None:
        if not hasattr(self, "A_"):
            raise StableDSError("this StableDS is not fitted yet; call fit(X, y) first")

    def _check_X(self, X) -> tuple[np.ndarray, bool]:
        self._check_fitted()
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        if X.ndim < 2:
            X = np.atleast_2d(X)
        d = self.target_.shape[0]
        if X.ndim != 2 or X.shape[1] != d:
            raise StableDSError(f"positions must have shape (n, {d}) or ({d},), got {np.shape(X)}")
        if not np.isfinite(X).all():
            raise StableDSError("positions hold non-finite values")
        return X, single

    @property
    def n_features_in_(self) -> int:
        self._check_fitted()
        return int(self.target_.shape[0])

    def responsibilities(self, X) -> np.ndarray:
        """Gating h_k(x), shape (n, K)."""
        X, _ = self._check_X(X)
        return self._responsibilities_t(X).T

    def _responsibilities_t(self, X: np.ndarray) -> np.ndarray:
        """h (K, n) of checked positions: :meth:`_Gating.responsibilities`' operations with the per-model
        constants made once (:meth:`_prepare`)."""
        u = np.matmul(X[None, :, :] - self._means_col, self._U_T)
        u *= u
        ell = self._logit0_col - 0.5 * u.sum(axis=2)
        ell -= _logsumexp_columns(ell)
        return np.exp(ell, out=ell)

    def predict(self, X) -> np.ndarray:
        """Velocities f(x) [units/s], shape (n, d) for X (n, d), or (d,) for one position."""
        X, single = self._check_X(X)
        e = X - self.target_
        h = self._responsibilities_t(X)
        out = (h[:, :, None] * np.matmul(e[None], self._A_T)).sum(axis=0)
        return out[0] if single else out

    def lyapunov_function(self, X) -> np.ndarray:
        """V(x) = (x − x*)ᵀ P (x − x*), shape (n,)."""
        X, single = self._check_X(X)
        e = X - self.target_
        v = np.einsum("ni,ij,nj->n", e, self.P_, e)
        return v[0] if single else v

    def lyapunov_derivative(self, X) -> np.ndarray:
        """V̇(x) = 2 (x − x*)ᵀ P f(x) along the learned flow, shape (n,)."""
        X, single = self._check_X(X)
        e = X - self.target_
        v = 2.0 * np.einsum("ni,ij,nj->n", e, self.P_, self.predict(X))
        return v[0] if single else v

    def constraints(self) -> dict[str, dict]:
        """Every named constraint with its value, bound and slack (≥ 0 when it holds)."""
        self._check_fitted()
        A_tilde = np.einsum("ij,kjl,lm->kim", self._R, self.A_, np.linalg.inv(self._R))
        lam, _ = symmetric_max_eigenvalue(A_tilde)
        out = {
            f"lyapunov_{k}": {
                "value": float(lam[k]),
                "bound": -self.eps_,
                "slack": float(-self.eps_ - lam[k]),
                "meaning": "λ_max(½(Ã_k + Ã_kᵀ)) ≤ −ε, Ã_k = R A_k R⁻¹, P = RᵀR",
            }
            for k in range(len(lam))
        }
        p_min = float(np.linalg.eigvalsh(self.P_)[0])
        out["p_positive"] = {"value": p_min, "bound": 0.0, "slack": p_min, "meaning": "λ_min(P) > 0"}
        return out

    @property
    def min_rate_(self) -> float:
        """The rate [1/s] the guarantee holds with everywhere, ``V̇ ≤ −min_rate_ · V`` (so
        ``V(x(t)) ≤ V(x(0)) e^{−min_rate_ t}``): ``2 ε`` (module docstring); the name and meaning of
        :attr:`lfd.models.clf.CLFDM.min_rate_`."""
        self._check_fitted()
        return 2.0 * self.eps_

    def time_to_reach(self, X, radius: float) -> np.ndarray:
        """The guaranteed time [s] (n,) after which the flow from X (n, d) stays within ``radius`` [position units]
        of the target: ``ln(V(x₀) / (λ_min(P) r²)) / min_rate_`` (0 where that is negative), from
        ``λ_min(P) |x − x*|² ≤ V(x)`` and ``V(x(t)) ≤ V(x₀) e^{−min_rate_ t}``. A bound for the exact flow, as
        :meth:`lfd.models.clf.CLFDM.time_to_reach`; :meth:`integrate`'s fixed RK4 step is not held to it."""
        X, single = self._check_X(X)
        if not (isinstance(radius, (int, float, np.floating)) and radius > 0 and math.isfinite(radius)):
            raise StableDSError(f"radius must be a positive number, got {radius!r}")
        e = X - self.target_
        V = np.einsum("ni,ij,nj->n", e, self.P_, e)
        p_min = float(np.linalg.eigvalsh(self.P_)[0])
        with np.errstate(divide="ignore"):  # a start at the target: log 0 = -inf, clipped to 0
            t = np.maximum(np.log(V / (p_min * radius**2)), 0.0) / self.min_rate_
        return t[0] if single else t

    @single_threaded
    def integrate(self, starts, duration: float, dt: float, *, stop_radius: float = 0.0) -> np.ndarray:
        """Trajectories from many starts at once by classical Runge-Kutta (RK4).

        Parameters
        ----------
        starts : array-like (m, d)
        duration, dt : float
            Seconds integrated and the step [s].
        stop_radius : float
            A trajectory within this distance of the target stops there (and stays put).

        Returns
        -------
        ndarray (n_steps + 1, m, d)
        """
        X, _ = self._check_X(starts)
        if not (dt > 0 and duration >= 0 and math.isfinite(duration)):
            raise StableDSError(f"need dt > 0 and a finite duration >= 0, got dt={dt!r}, duration={duration!r}")
        n = int(math.ceil(duration / dt))
        out = np.empty((n + 1, len(X), X.shape[1]))
        out[0] = X
        x = X.copy()
        active = np.ones(len(X), bool)
        f = self.predict
        for i in range(n):
            if stop_radius > 0:
                active &= np.linalg.norm(x - self.target_, axis=1) > stop_radius
                if not active.any():
                    out[i + 1 :] = x
                    break
            xa = x[active]
            k1 = f(xa)
            k2 = f(xa + 0.5 * dt * k1)
            k3 = f(xa + 0.5 * dt * k2)
            k4 = f(xa + dt * k3)
            x[active] = xa + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            out[i + 1] = x
        return out

    def to_mixture(self, columns: Sequence[str] | None = None):
        """The SEDS GMM over ``[x, ẋ]`` whose GMR of ẋ on x is this field (an :class:`lfd.models.mixture.Mixture`).

        ``Σ_ẋx = A Σ_xx``, ``μ_ẋ = A (μ_x − x*)`` and ``Σ_ẋẋ = A Σ_xx Aᵀ + σ² I`` (σ² a small velocity noise).
        """

        self._check_fitted()
        d = self.target_.shape[0]
        mu_v = np.einsum("kij,kj->ki", self.A_, self.means_ - self.target_)
        cxv = np.einsum("kij,kjl->kil", self.covariances_, np.swapaxes(self.A_, 1, 2))
        noise = 1e-3 * self.rate_scale_**2 * self.scale_**2 * np.eye(d)
        cvv = np.einsum("kij,kjl,kml->kim", self.A_, self.covariances_, self.A_) + noise
        cov = np.block([[self.covariances_, cxv], [np.swapaxes(cxv, 1, 2), cvv]])
        return Mixture(self.priors_, np.hstack([self.means_, mu_v]), cov, columns)

    # ------------------------------------------------------------------ io
    def save(self, path, info: dict | None = None):
        """Write to ``path`` (``.npz``, schema ``lfd.stable/1``) atomically."""
        self._check_fitted()
        arrays = {name: getattr(self, name) for name in _FITTED_ARRAYS}
        meta = {
            "params": self.get_params(),
            "eps": self.eps_,
            "rate_scale": self.rate_scale_,
            "scale": self.scale_,
            "info": dict(info or getattr(self, "info_", {}) or {}),
        }
        return atomic_write_npz(path, STABLE_SCHEMA, arrays, meta)

    @classmethod
    def load(cls, path) -> StableDS:
        """Read a model written by :meth:`save`; raises :class:`lfd.io.LfdFileError` for anything else."""
        arrays, meta = read_npz(path, STABLE_SCHEMA)
        for key in _FITTED_ARRAYS:
            if key not in arrays:
                raise LfdFileError(f"{path}: missing field {key!r}")
            if not np.issubdtype(arrays[key].dtype, np.number) or not np.all(np.isfinite(arrays[key])):
                raise LfdFileError(f"{path}: field {key!r} is not finite numbers")
        try:
            model = cls(**{k: v for k, v in meta.get("params", {}).items() if k in cls._PARAMS})
            K, d = arrays["means_"].shape
            shapes = {"target_": (d,), "priors_": (K,), "covariances_": (K, d, d), "A_": (K, d, d), "P_": (d, d)}
            for key, shape in shapes.items():
                if arrays[key].shape != shape:
                    raise LfdFileError(f"{path}: field {key!r} has shape {arrays[key].shape}, expected {shape}")
            for key in _FITTED_ARRAYS:
                setattr(model, key, np.asarray(arrays[key], dtype=float))
            model.eps_ = float(meta["eps"])
            model.rate_scale_ = float(meta["rate_scale"])
            model.scale_ = float(meta["scale"])
            model.info_ = dict(meta.get("info", {}))
            model._prepare()
        except (KeyError, TypeError, ValueError, np.linalg.LinAlgError) as exc:
            if isinstance(exc, LfdFileError):
                raise
            raise LfdFileError(f"{path}: not a valid stable model ({exc})") from None
        slack = min(c["slack"] for c in model.constraints().values())
        if slack < -1e-9 * max(1.0, model.rate_scale_):
            raise LfdFileError(f"{path}: the stored model breaks its stability constraints (slack {slack:.3g})")
        return model


_FITTED_ARRAYS = ("target_", "priors_", "means_", "covariances_", "A_", "P_")


def check_data(X, y, target):
    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=float)
    if X.ndim != 2 or X.shape[0] < 2 or X.shape[1] < 1:
        raise StableDSError(f"positions X must have shape (n >= 2, d >= 1), got {X.shape}")
    if y.shape != X.shape:
        raise StableDSError(f"velocities y must have the shape of X {X.shape}, got {y.shape}")
    for name, arr in (("positions X", X), ("velocities y", y)):
        if not np.all(np.isfinite(arr)):
            raise StableDSError(f"{name} hold non-finite values")
    target = np.zeros(X.shape[1]) if target is None else np.asarray(target, dtype=float).reshape(-1)
    if target.shape != (X.shape[1],) or not np.all(np.isfinite(target)):
        raise StableDSError(f"target must be {X.shape[1]} finite numbers, got {np.asarray(target).tolist()}")
    return X, y, target


# --------------------------------------------------------------------------------------------- pieces of the fit
class _Gating:
    """K Gaussians over positions parametrised for optimisation: log-priors w, means μ, precision Cholesky U
    (upper triangular, Λ = UᵀU) with log diagonal θ."""

    def __init__(self, w, means, U):
        self.w = np.asarray(w, float)
        self.means = np.asarray(means, float)
        self.U = np.asarray(U, float)

    @classmethod
    def from_moments(cls, priors, means, covs):
        prec = np.linalg.inv(covs)
        U = np.swapaxes(np.linalg.cholesky(prec), 1, 2)  # Λ = L Lᵀ = Uᵀ U with U = Lᵀ
        return cls(np.log(np.maximum(priors, 1e-300)), means, U)

    def priors(self) -> np.ndarray:
        return np.exp(self.w - logsumexp(self.w))

    def covariances(self) -> np.ndarray:
        prec = np.einsum("kji,kjl->kil", self.U, self.U)
        return np.linalg.inv(prec)

    def logits(self, X) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ℓ (K, n) up to a constant, the centred points δ (K, n, d) and u = U δ (K, n, d)."""
        delta = X[None, :, :] - self.means[:, None, :]
        u = np.matmul(delta, np.swapaxes(self.U, 1, 2))
        logdet = np.log(np.abs(np.diagonal(self.U, axis1=1, axis2=2))).sum(axis=1)
        return (self.w + logdet)[:, None] - 0.5 * np.sum(u * u, axis=2), delta, u

    def responsibilities(self, X) -> np.ndarray:
        ell = self.logits(X)[0]
        return np.exp(ell - _logsumexp_columns(ell)).T


def _em_gating(z, zd, K, reg_covar, seed):
    """EM on [z, c ż] (c: positions and velocities of one size); the position marginal."""

    c = float(np.sqrt(np.mean(np.sum(z * z, axis=1)) / max(np.mean(np.sum(zd * zd, axis=1)), 1e-300)))
    data = np.hstack([z, c * zd])
    gm = GaussianMixture(K, covariance_type="full", reg_covar=reg_covar, random_state=seed, max_iter=200, n_init=1).fit(
        data
    )
    d = z.shape[1]
    return gm.weights_, gm.means_[:, :d], gm.covariances_[:, :d, :d] + reg_covar * np.eye(d)


def _least_squares_A(h, z, zd, W, ridge: float = 1e-6):
    """argmin Σ_n |Σ_k h_nk A_k z_n − ż_n|²_W (+ ridge): the A_k (K, d, d) with the gating fixed.

    W does not change the minimiser (every output row of the A_k sees the same features), so it is plain least
    squares on the features h_nk z_n.
    """
    n, d = z.shape
    K = h.shape[1]
    phi = (h[:, :, None] * z[:, None, :]).reshape(n, K * d)
    G = phi.T @ phi
    G += ridge * np.trace(G) / (K * d) * np.eye(K * d)
    coef = np.linalg.solve(G, phi.T @ zd)  # (K d, d): column i holds row i of every A_k
    return coef.reshape(K, d, d).transpose(0, 2, 1)


class _SEDSProblem:
    """The SEDS-MSE objective and its gradient over a flat parameter vector, and the ``lyapunov_k`` constraints.

    ``factored=False``: the Ã_k entries are free and :meth:`slack` gives the constraints to SLSQP.
    ``factored=True``: ``Ã_k = (S_k − S_kᵀ) − L_k L_kᵀ − ε I`` with S_k strictly upper and L_k lower triangular, so
    ``½(Ã_k + Ã_kᵀ) = −L_k L_kᵀ − ε I ≼ −ε I``: every ``lyapunov_k`` holds for any parameter vector, and the
    constrained problem is an unconstrained one over (S, L) for L-BFGS. Both use d² numbers per component.
    """

    #: :meth:`_evaluate`'s last result (A, gating, h, g, We, delta, u, loss), for the parameter bytes ``_cache_key``.
    _cache: tuple

    def __init__(self, y, yd, W, weight, gating: _Gating, eps, optimize_gating, factored):
        self.y, self.yd, self.W = y, yd, W
        self.weight = weight
        self.eps = eps
        self.optimize_gating = optimize_gating
        self.factored = factored
        self.K, self.d = gating.means.shape
        self.fixed = gating
        self.triu = np.triu_indices(self.d)
        self.tril = np.tril_indices(self.d)
        self.strict = np.triu_indices(self.d, 1)
        self.diag = np.arange(self.d)
        self._cache_key = None

    # Ã as d² numbers per component
    def _encode_A(self, A) -> np.ndarray:
        if not self.factored:
            return A.ravel()
        d = self.d
        sym = 0.5 * (A + np.swapaxes(A, 1, 2))
        M = -(sym + self.eps * np.eye(d))  # ≽ 0 for a feasible A
        w, v = np.linalg.eigh(M)
        L = np.linalg.cholesky(np.einsum("kij,kj,klj->kil", v, np.maximum(w, 0.0), v) + 1e-12 * np.eye(d))
        S = 0.5 * (A - np.swapaxes(A, 1, 2))
        return np.concatenate([L[:, self.tril[0], self.tril[1]], S[:, self.strict[0], self.strict[1]]], axis=1).ravel()

    def _decode_A(self, a) -> np.ndarray:
        K, d = self.K, self.d
        if not self.factored:
            return a.reshape(K, d, d)
        a = a.reshape(K, d * d)
        n_l = len(self.tril[0])
        L = np.zeros((K, d, d))
        L[:, self.tril[0], self.tril[1]] = a[:, :n_l]
        S = np.zeros((K, d, d))
        S[:, self.strict[0], self.strict[1]] = a[:, n_l:]
        return S - np.swapaxes(S, 1, 2) - np.matmul(L, np.swapaxes(L, 1, 2)) - self.eps * np.eye(d)

    def _chain_A(self, a, grad_A) -> np.ndarray:
        """∂loss/∂a from ∂loss/∂Ã (K, d, d)."""
        if not self.factored:
            return grad_A.ravel()
        K, d = self.K, self.d
        a = a.reshape(K, d * d)
        n_l = len(self.tril[0])
        L = np.zeros((K, d, d))
        L[:, self.tril[0], self.tril[1]] = a[:, :n_l]
        gL = -np.matmul(grad_A + np.swapaxes(grad_A, 1, 2), L)
        gS = grad_A - np.swapaxes(grad_A, 1, 2)
        return np.concatenate(
            [gL[:, self.tril[0], self.tril[1]], gS[:, self.strict[0], self.strict[1]]], axis=1
        ).ravel()

    # layout: Ã (K d²) [, w (K), means (K d), U upper-triangular entries (K d(d+1)/2), diagonal in log]
    def pack(self, A, gating: _Gating) -> np.ndarray:
        parts = [self._encode_A(A)]
        if self.optimize_gating:
            U = gating.U.copy()
            U[:, self.diag, self.diag] = np.log(np.abs(U[:, self.diag, self.diag]))
            parts += [gating.w, gating.means.ravel(), U[:, self.triu[0], self.triu[1]].ravel()]
        return np.concatenate(parts)

    def unpack(self, theta) -> tuple[np.ndarray, _Gating]:
        K, d = self.K, self.d
        A = self._decode_A(theta[: K * d * d])
        if not self.optimize_gating:
            return A, self.fixed
        i = K * d * d
        w = theta[i : i + K]
        means = theta[i + K : i + K + K * d].reshape(K, d)
        U = np.zeros((K, d, d))
        U[:, self.triu[0], self.triu[1]] = theta[i + K + K * d :].reshape(K, -1)
        U[:, self.diag, self.diag] = np.exp(np.clip(U[:, self.diag, self.diag], -30.0, 30.0))
        return A, _Gating(w, means, U)

    def _evaluate(self, theta):
        key = theta.tobytes()
        if self._cache_key == key:
            return self._cache
        A, gating = self.unpack(theta)
        ell, delta, u = gating.logits(self.y)  # (K, n), (K, n, d), (K, n, d)
        h = np.exp(ell - _logsumexp_columns(ell))  # (K, n)
        g = np.matmul(self.y[None], np.swapaxes(A, 1, 2))  # A_k y_n, (K, n, d)
        err = np.sum(h[:, :, None] * g, axis=0) - self.yd
        We = err @ self.W
        loss = self.weight * float(np.mean(np.sum(err * We, axis=1)))
        self._cache_key, self._cache = key, (A, gating, h, g, We, delta, u, loss)
        return self._cache

    def loss(self, theta) -> float:
        return self._evaluate(theta)[-1]

    def gradient(self, theta) -> np.ndarray:
        A, gating, h, g, We, delta, u, _ = self._evaluate(theta)
        n = len(self.y)
        G = (2.0 * self.weight / n) * We  # ∂loss/∂ŷ̇_n, (n, d)
        hG = h[:, :, None] * G[None]  # (K, n, d)
        grad_A = self._chain_A(
            theta[: self.K * self.d * self.d], np.matmul(np.swapaxes(hG, 1, 2), self.y)
        )  # Σ_n h_nk G_n y_nᵀ
        if not self.optimize_gating:
            return grad_A
        q = np.sum(g * G[None], axis=2)  # ∂loss/∂h_nk, (K, n)
        s = h * (q - np.sum(h * q, axis=0, keepdims=True))  # ∂loss/∂ℓ_nk
        grad_w = s.sum(axis=1)
        su = s[:, :, None] * u
        grad_mu = np.matmul(gating.U.transpose(0, 2, 1), su.sum(axis=1)[:, :, None])[:, :, 0]
        grad_U = -np.matmul(np.swapaxes(su, 1, 2), delta)  # −Σ_n s_nk u_nk δ_nkᵀ
        diag_U = gating.U[:, self.diag, self.diag]
        # ℓ has + log U_ii; U_ii = exp(θ_ii)
        grad_U[:, self.diag, self.diag] = grad_U[:, self.diag, self.diag] * diag_U + grad_w[:, None]
        return np.concatenate([grad_A, grad_w, grad_mu.ravel(), grad_U[:, self.triu[0], self.triu[1]].ravel()])

    def slack(self, theta) -> np.ndarray:
        """−ε − λ_max(½(Ã_k + Ã_kᵀ)) per component: ``lyapunov_k`` holds where it is ≥ 0."""
        return -self.eps - symmetric_max_eigenvalue(self._decode_A(theta[: self.K * self.d * self.d]))[0]

    def slack_jacobian(self, theta) -> np.ndarray:
        """For the direct parametrisation: ∂λ_max/∂Ã_k = v_k v_kᵀ."""
        K, d = self.K, self.d
        _, v = symmetric_max_eigenvalue(self._decode_A(theta[: K * d * d]))
        jac = np.zeros((K, len(theta)))
        for k in range(K):  # K rows, each a d×d block
            jac[k, k * d * d : (k + 1) * d * d] = -np.outer(v[k], v[k]).ravel()
        return jac


def _fit_lyapunov_matrix(z, zd, floor, psi_margin) -> np.ndarray:
    """P-QLF: the unit-trace P ≻ 0 whose gradient field 2Pz disagrees least with the demonstrated velocities."""
    d = z.shape[1]
    if d == 1:
        return np.ones((1, 1))
    keep = (np.linalg.norm(z, axis=1) > 1e-9) & (np.linalg.norm(zd, axis=1) > 1e-12)
    z, zd = z[keep], zd[keep]
    zd_unit = zd / np.linalg.norm(zd, axis=1, keepdims=True)
    tril = np.tril_indices(d)

    def matrix(p):
        L = np.zeros((d, d))
        L[tril] = p
        M = L @ L.T
        M = M + floor * np.trace(M) * np.eye(d)
        return M / np.trace(M)

    def loss(p):
        P = matrix(p)
        grad = z @ P
        psi = np.sum(grad * zd_unit, axis=1) / np.linalg.norm(grad, axis=1)
        return float(np.mean(np.maximum(psi + psi_margin, 0.0) ** 2))

    p0 = np.eye(d)[tril]
    best = optimize.minimize(loss, p0, method="L-BFGS-B")
    P = matrix(best.x) if best.fun <= loss(p0) else np.eye(d) / d
    return P / np.trace(P)
