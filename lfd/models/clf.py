"""CLF-DM (Khansari-Zadeh & Billard, RAS 2014): a learned control-Lyapunov function and the minimal run-time
correction of an unconstrained GMR field that makes the corrected field, in continuous time, provably reach the
target.

The Lyapunov function (WSAQF)
-----------------------------
A weighted sum of asymmetric quadratic functions of ``e = x − x*`` (target x*), in the scaled coordinates
``e / scale`` (scale: the data's RMS distance from the target):

    V(x) = eᵀP₀e + Σ_{l=1..L} ψ(s_l(e)),   s_l(e) = eᵀP_l(e − μ_l),

with symmetric ``P₀ ≻ 0`` and ``P_l ⪰ 0`` and centres ``μ_l`` (d,). The paper's switch is ``β_l s_l²`` with
``β_l = 1`` if ``s_l ≥ 0`` else 0, i.e. ``ψ(s) = max(0, s)²`` (``smooth`` δ = 0 here), whose derivative
``2 max(0, s)`` has a kink at s = 0. By default ψ is smoothed to ``ψ(s) = s³ / (s + δ)`` for s > 0 and 0
otherwise (δ = ``smooth``): C² (ψ' and ψ'' vanish at 0), convex, non-decreasing, ``≤ max(0, s)²`` and
``→ max(0, s)²`` as s grows. And the asymmetric terms are bounded by construction (a smooth reparametrisation,
:class:`WSAQF`'s ``max_asymmetry``, ``max_center``): ``tr P_l < max_asymmetry`` and ``|μ_l| < max_center`` in
scaled units, so V is not stiff where the data are (unbounded, the fit made P_l large and the corrected field
too stiff for a fixed-step integrator: ``docs/notes/lasa-benchmark.md``). V is C¹ (C² for δ > 0) with

    ∇V(x) = 2P₀e + Σ_l ψ'(s_l) (2P_l e − P_l μ_l).

What the fit must satisfy, and why it then is a Lyapunov candidate with a unique minimum at the target
(named constraints ``p0_positive``: λ_min(P₀) > 0, and ``pl_psd_l``: λ_min(P_l) ≥ 0, both true by construction:
``P₀ = L₀L₀ᵀ + η tr(L₀L₀ᵀ) I``, ``P_l = L_lL_lᵀ``):

1. ``V(x*) = 0`` and ``V(x) ≥ eᵀP₀e ≥ λ_min(P₀)|e|² > 0`` off the target: positive definite, radially unbounded,
   the target its unique (global) minimum.
2. No other stationary point. Where ``s_l > 0``: ``eᵀ(2P_l e − P_l μ_l) = eᵀP_l e + s_l > 0``, and ψ' ≥ 0
   (ψ' = 0 where ``s_l ≤ 0``); so

       eᵀ∇V(x) = 2eᵀP₀e + Σ_l ψ'(s_l)(eᵀP_l e + s_l) ≥ 2 λ_min(P₀) |e|²,

   V increases strictly along every ray from the target (its sublevel sets are star-shaped about it) and
   ``|∇V(x)| ≥ 2 λ_min(P₀) |e| > 0`` off the target: the correction below is finite everywhere.

The fit (:class:`WSAQF`) only shapes V to the demonstrations: it minimises the Khansari-Zadeh & Billard objective
over the cosines ``ψ_n = ∇V(x_n)ᵀẋ_n / (|∇V(x_n)| |ẋ_n|)``: ``ψ²`` where ψ > 0 (the demonstration climbs V), a
small reward ``−w ψ²`` where ψ < 0. Properties 1 and 2 hold for any parameters, so they hold after fitting
whatever the optimiser did; :meth:`WSAQF.constraints` reports both and the tests check them numerically
(V > 0 and eᵀ∇V > 0 on grids and random points).

The run-time correction (:class:`CLFDM`)
----------------------------------------
``f̂(x)`` is the unconstrained GMR of ẋ on x, blended near the target into the linear sink ``−λ e``:
``f̂ = α GMR(x) − (1 − α) λ e`` with ``α = 1 − exp(−|e|² / r₀²)`` (r₀ = ``blend_radius`` times the data's RMS
distance from the target). The demonstrations end at rest at the target, where the GMR's velocity is whatever
the last samples left (not zero, and rough at the scale of a millimetre in LASA): a fixed integration step there
chatters round a point instead of following the flow. Far from the data the GMR extrapolates its linear
pieces without bound, so its speed is also capped at ``speed_cap`` times the fastest demonstrated speed (a
continuous rescaling; the guarantee does not depend on f̂). Near the target V is ``eᵀP₀e`` to leading order
(``s_l ≈ −eᵀP_lμ_l`` is linear there, and ψ(s) = O(s²), O(s³) when smoothed), so ``∇Vᵀe ≈ 2V`` and the sink needs
no correction. The correction is the paper's, in continuous time:

    ẋ = f̂(x) + u(x),   u = −max(0, ∇Vᵀf̂ + ρ(x)) / |∇V|² ∇V,

the smallest (Euclidean) change of f̂ with ``∇Vᵀẋ ≤ −ρ(x)``: where the GMR already decreases V fast enough it is
used unchanged; elsewhere only its component along ∇V is changed, to ``V̇ = −ρ``. The paper takes
``ρ(x) = ρ₀ (1 − exp(−κ |e|))`` (``CLFDM(rho0=..., kappa=...)``): asymptotic stability, no rate. The default is a
variant, ``ρ(x) = λ(x) V(x)`` (λ(x) ≥ λ > 0 [1/s], continuous in x: along the demonstrations, near the target
and away from the data it may differ, :meth:`CLFDM.rate_at`; in the bounds below λ is the smallest,
``min_rate_``), which makes the stability exponential and gives the bounds below. With it, everywhere

    V̇ = ∇Vᵀ(f̂ + u) ≤ −λ V   ⇒   V(x(t)) ≤ V(x(0)) e^{−λt},
    |x(t) − x*|² ≤ V(x(0)) e^{−λt} / λ_min(P₀),

global exponential stability of the target, and a bound on the time to come within any distance r of it:
``t ≥ ln(V(x(0)) / (λ_min(P₀) r²)) / λ`` (:meth:`CLFDM.time_to_reach`). u is continuous (a continuous f̂ and ∇V,
∇V ≠ 0 off the target), so solutions exist; λ trades the guaranteed rate against how much the demonstrations'
own (GMR) motion is changed, which is why it may be larger away from the data, where there is no motion to keep.

The guarantee is of the continuous-time flow. The learned field's own behaviour is a plain integration of
:meth:`CLFDM.predict` (the LASA benchmark's ``clf_dm`` row, RK4 at a fixed step, where the bounded, smoothed WSAQF
keeps the field smooth enough for V to decrease at every step on the shapes tested); a fixed step can still
raise V where the corrected field is stiff, which is what the projecting integrator below guards against.

Reach from a whole workspace, by construction (:meth:`CLFDM.integrate`, :meth:`CLFDM.rate_to_reach`)
------------------------------------------------------------------------------------------------------
:meth:`CLFDM.integrate`, a discrete-time safeguard, is RK4 with every step held to the discrete form of the
guarantee,
``V(x_{k+1}) ≤ V(x_k) e^{−λh}`` (λ = :attr:`CLFDM.min_rate_`, h the step): a step that misses it (the correction
has a kink where it switches on, and where the WSAQF's level sets are elongated the corrected field is stiff for
a fixed step) is pulled back along its ray from the target onto the level ``V(x_k) e^{−λh}``; V grows strictly
along every ray (``eᵀ∇V > 0``, property 2), so that point exists, is unique, and bisection finds it from below.
By induction every sampled point satisfies ``V(x_k) ≤ V(x_0) e^{−λkh}``, whatever f̂, ρ and h; it reports how
often and how far it pulled (``integrate(..., pulls=True)``). With the two bounds
of property 1 in the data's units, ``c₁|e|² ≤ V(e)`` with ``c₁ = λ_min(P₀) / scale²``, and ``V ≤ V_max`` on a
box B of starts, where ``V_max`` is V's largest value at B's 2^d corners (V is convex: ``eᵀP₀e`` is, and so is
each ``ψ(s_l)``, a convex non-decreasing ψ of ``s_l``, a convex quadratic for ``P_l ⪰ 0``; a convex function's
maximum over a box is at a vertex), every trajectory from every start in B
satisfies ``c₁|x_k − x*|² ≤ V(x_k) ≤ V_max e^{−λkh}``. So it is within r of the target at every sample time
``kh ≥ T`` once

    λ ≥ λ_B(r, T) = ln(V_max / (c₁ r²)) / T,

a closed form over the whole box, not a sample of it (:meth:`CLFDM.rate_to_reach` with
:func:`box_corners`; :meth:`CLFDM.time_to_reach` gives the time per start for the rates a model has). The
bound is tight for the worst flow the guarantee admits (V̇ = −λV exactly at the farthest corner); the learned
f̂ usually gets home sooner. ``c₁ r²`` is V's least value on the sphere of radius r whenever every ``s_l ≤ 0``
along one of the two directions of P₀'s weakest axis there (so on the LASA fits probed): c₁ loses nothing then.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Sequence

import numpy as np
from scipy import optimize

from lfd.io import LfdFileError, atomic_write_npz, read_npz
from lfd.models.demos import fit_inputs
from lfd.models.gmm import GMMEstimator
from lfd.models.gmr import GMR
from lfd.models.mixture import GMMError, Mixture, single_threaded
from lfd.models.stable import StableDSError, check_data

__all__ = ["CLFDM", "CLFDMError", "CLFDM_SCHEMA", "WSAQF", "box_corners"]

CLFDM_SCHEMA = "lfd.clfdm/1"


class CLFDMError(ValueError):
    """Data or parameters a control-Lyapunov function cannot be fitted to."""


def box_corners(lo, hi) -> np.ndarray:
    """The 2^d corners (2^d, d) of the box ``lo ≤ x ≤ hi`` (d,): where a convex V is largest over the box."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if lo.shape != hi.shape or lo.ndim != 1 or not np.all(lo <= hi):
        raise CLFDMError(f"a box needs lo ≤ hi, both of shape (d,), got {lo.tolist()} and {hi.tolist()}")
    return np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(len(lo), -1).T


def _check_pairs(X, y, target):
    """The shared validation of :mod:`lfd.models.stable`, raising :class:`CLFDMError`."""

    try:
        return check_data(X, y, target)
    except StableDSError as exc:
        raise CLFDMError(str(exc)) from None


class WSAQF:
    """A weighted sum of asymmetric quadratic functions fitted so the demonstrations descend it.

    Parameters
    ----------
    n_asymmetric : int
        L, the number of asymmetric terms (0: a quadratic ``eᵀP₀e``).
    p_floor : float
        η: ``P₀ = L₀L₀ᵀ + η tr(L₀L₀ᵀ) I`` (λ_min(P₀) ≥ η tr(L₀L₀ᵀ) > 0).
    reward : float
        w of the objective (the reward for descending directions).
    max_iter : int
        L-BFGS iterations per start.
    n_starts : int
        Random starts of the (non-convex) fit besides the deterministic one; the best objective wins.
    max_samples : int
        The fit uses at most this many samples (evenly strided).
    random_state : int
    max_asymmetry : float or None
        Bound c on each ``tr P_l`` (scaled units: ``P_l = c L_lL_lᵀ / (1 + tr L_lL_lᵀ)``,
        so ``tr P_l < c``); None: unbounded (the paper's, and files saved before the bound existed).
    max_center : float or None
        Bound on each ``|μ_l|`` (scaled units, ``μ_l = R m / sqrt(1 + |m|²)``); None: unbounded.
    smooth : float
        δ of the switch ``ψ(s) = s³ / (s + δ)`` (s > 0; module docstring); 0: the paper's ``max(0, s)²``.

    Attributes
    ----------
    target_, scale_ : the target (d,) and the RMS distance of the data from it (V is built in ``e / scale_``)
    P0_ (d, d), P_ (L, d, d), centers_ (L, d) : in scaled coordinates
    objective_ : the final objective; ``violations_``: the fraction of training samples with ψ > 0
    """

    def __init__(
        self,
        n_asymmetric: int = 3,
        *,
        p_floor: float = 0.1,
        reward: float = 1e-3,
        max_iter: int = 300,
        n_starts: int = 2,
        max_samples: int = 1000,
        random_state: int = 0,
        max_asymmetry: float | None = 1.0,
        max_center: float | None = 2.0,
        smooth: float = 0.3,
    ):
        self.max_center = max_center
        self.n_asymmetric = n_asymmetric
        self.max_asymmetry = max_asymmetry
        self.smooth = smooth
        self.p_floor = p_floor
        self.reward = reward
        self.max_iter = max_iter
        self.n_starts = n_starts
        self.max_samples = max_samples
        self.random_state = random_state

    def _validate_params(self) -> None:
        for name in ("n_asymmetric", "n_starts"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise CLFDMError(f"{name} must be a non-negative integer, got {v!r}")
        for name in ("max_iter", "max_samples"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise CLFDMError(f"{name} must be a positive integer, got {v!r}")
        for name in ("p_floor", "reward", "smooth"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise CLFDMError(f"{name} must be a non-negative number, got {v!r}")
        if not self.p_floor > 0:
            raise CLFDMError("p_floor must be positive: it keeps P₀ positive definite")
        for name in ("max_asymmetry", "max_center"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v < math.inf):
                raise CLFDMError(f"{name} must be a positive number or None (unbounded), got {v!r}")

    # -------------------------------------------------------------- parameters <-> matrices
    def _unpack(self, theta, d):
        tril, eye = _tril_and_eye(d)
        m = len(tril[0])
        L0 = np.zeros((d, d))
        L0[tril] = theta[:m]
        P0 = L0 @ L0.T
        P0 = P0 + self.p_floor * np.trace(P0) * eye
        P0 = P0 / np.trace(P0)  # V's scale is free: fix it
        rest = theta[m:].reshape(self.n_asymmetric, m + d)
        Ls = np.zeros((self.n_asymmetric, d, d))
        Ls[:, tril[0], tril[1]] = rest[:, :m]
        P = Ls @ np.swapaxes(Ls, 1, 2)
        if self.max_asymmetry is not None:
            # tr P_l = c t / (1 + t) < c with t = tr(L_l L_lᵀ): bounded by construction, smooth in θ
            t = np.trace(P, axis1=1, axis2=2)
            P = P * (self.max_asymmetry / (1.0 + t))[:, None, None]
        mu = rest[:, m:]
        if self.max_center is not None:
            # |μ_l| = R |m| / sqrt(1 + |m|²) < R: the centres stay near the data (scaled units)
            mu = mu * (self.max_center / np.sqrt(1.0 + np.sum(mu * mu, axis=1, keepdims=True)))
        return P0, P, mu

    def _value(self, z, P0, P, mu):
        """V (n,) alone in scaled coordinates z (n, d): what the integration's level checks need."""
        s = np.einsum("nj,lij,ni->nl", z, P, z) - z @ np.einsum("lij,lj->li", P, mu).T  # (n, L)
        return np.einsum("ni,ij,nj->n", z, P0, z) + np.sum(_switch_value(s, float(self.smooth)), axis=1)

    def _terms(self) -> tuple:
        """The fitted arrays and what :meth:`_value` and :meth:`_value_grad` make of them at every call (P_l μ_l
        and its transposed view, δ), made once per set of fitted arrays: a fit, a load or arrays assigned anew
        (the cache is keyed by the arrays' identity)."""
        t = self.__dict__.get("_terms_cache")
        if t is None or t[0] is not self.P0_ or t[1] is not self.P_ or t[2] is not self.centers_ or t[3] != self.smooth:
            Pmu = np.einsum("lij,lj->li", self.P_, self.centers_)
            t = (self.P0_, self.P_, self.centers_, self.smooth, Pmu, Pmu.T, Pmu[None], float(self.smooth))
            self._terms_cache = t
        return t

    def _v(self, X: np.ndarray) -> np.ndarray:
        """V (n,) of positions X (n, d) [data units], unchecked: :meth:`__call__`'s arithmetic."""
        P0, P, _, _, _, PmuT, _, delta = self._terms()
        z = X - self.target_
        z /= self.scale_
        s = np.einsum("nj,lij,ni->nl", z, P, z)
        s -= z @ PmuT
        # ψ(s) of _switch_value, in place
        np.maximum(s, 0.0, out=s)
        if delta <= 0:
            s *= s
        else:
            s = np.divide(s**3, s + delta, out=s)
        V = np.einsum("ni,ij,nj->n", z, P0, z)
        V += s.sum(axis=1)
        return V

    def _v_grad(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """V (n,) and ∇V (n, d) [data units], unchecked: :meth:`value_and_gradient`'s arithmetic."""
        P0, P, _, _, Pmu, PmuT, Pmu_row, delta = self._terms()
        z = X - self.target_
        z /= self.scale_
        Pz = np.einsum("lij,nj->nli", P, z)  # (n, L, d)
        s = np.einsum("nli,ni->nl", Pz, z)
        s -= z @ PmuT
        psi, dpsi = _switch(s, delta)
        V = np.einsum("ni,ij,nj->n", z, P0, z)
        V += psi.sum(axis=1)
        Pz *= 2.0
        Pz -= Pmu_row
        G = 2.0 * z @ P0
        G += np.einsum("nl,nli->ni", dpsi, Pz)
        G /= self.scale_
        return V, G

    def _value_grad(self, z, P0, P, mu):
        """V (n,) and ∇V (n, d) in scaled coordinates z (n, d)."""
        Pz = np.einsum("lij,nj->nli", P, z)  # (n, L, d)
        Pmu = np.einsum("lij,lj->li", P, mu)  # (L, d)
        s = np.einsum("nli,ni->nl", Pz, z) - z @ Pmu.T  # (n, L)
        psi, dpsi = _switch(s, float(self.smooth))
        V = np.einsum("ni,ij,nj->n", z, P0, z) + np.sum(psi, axis=1)
        G = 2.0 * z @ P0 + np.einsum("nl,nli->ni", dpsi, 2.0 * Pz - Pmu[None])
        return V, G

    @single_threaded
    def fit(self, X, y, target=None) -> WSAQF:
        """Fit V to positions X (n, d) and velocities y (n, d)."""
        self._validate_params()
        X, y, target = _check_pairs(X, y, target)
        stride = max(1, int(math.ceil(len(X) / self.max_samples)))
        X, y = X[::stride], y[::stride]
        e = X - target
        scale = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
        if not scale > 0:
            raise CLFDMError("every sample is at the target: nothing to learn")
        z = e / scale
        speed = np.linalg.norm(y, axis=1)
        keep = (np.linalg.norm(z, axis=1) > 1e-6) & (speed > 1e-9 * max(speed.max(), 1e-300))
        if not keep.any():
            raise CLFDMError("no sample moves: the velocities are all zero")
        z, u = z[keep], y[keep] / speed[keep, None]
        d = z.shape[1]
        m = d * (d + 1) // 2
        eye = np.eye(d)[np.tril_indices(d)]
        w = float(self.reward)

        def objective(theta):
            P0, P, mu = self._unpack(theta, d)
            _, G = self._value_grad(z, P0, P, mu)
            psi = np.sum(G * u, axis=1) / np.maximum(np.linalg.norm(G, axis=1), 1e-300)
            return float(np.mean(np.where(psi > 0, psi * psi, -w * psi * psi)))

        rng = np.random.default_rng(self.random_state)
        L = self.n_asymmetric
        starts = []
        for k in range(self.n_starts + 1):
            # centres on demonstrated points (deterministic first start: evenly along the data), small P_l
            idx = (
                np.linspace(0, len(z) - 1, L + 2)[1:-1].astype(int)
                if k == 0
                else rng.choice(len(z), size=L, replace=len(z) < L)
            )
            c0 = z[idx]
            if self.max_center is not None:  # the parameters whose (squashed) centres are these points
                r = np.linalg.norm(c0, axis=1, keepdims=True)
                c0 = c0 * np.minimum(1.0, 0.9 * self.max_center / np.maximum(r, 1e-300))
                c0 = c0 / np.sqrt(self.max_center**2 - np.sum(c0 * c0, axis=1, keepdims=True))
            rest = np.hstack([np.tile(0.3 * eye, (L, 1)), c0]) if L else np.empty((0, m + d))
            starts.append(np.concatenate([eye, rest.ravel()]))
        best: tuple[float, np.ndarray] | None = None
        for theta0 in starts:
            res = optimize.minimize(objective, theta0, method="L-BFGS-B", options={"maxiter": int(self.max_iter)})
            theta = res.x if np.all(np.isfinite(res.x)) else theta0
            value = objective(theta)
            if best is None or value < best[0]:
                best = (value, theta)
        assert best is not None  # n_starts >= 0, so there is at least the first start
        self.objective_, theta = best
        self.target_ = target
        self.scale_ = scale
        self.P0_, self.P_, self.centers_ = self._unpack(theta, d)
        _, G = self._value_grad(z, self.P0_, self.P_, self.centers_)
        self.violations_ = float(np.mean(np.sum(G * u, axis=1) > 0))
        return self

    # -------------------------------------------------------------- use
    def _check_X(self, X) -> np.ndarray:
        if not hasattr(self, "P0_"):
            raise CLFDMError("this WSAQF is not fitted yet; call fit(X, y) first")
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.ndim != 2 or X.shape[1] != self.target_.shape[0]:
            raise CLFDMError(f"positions must have shape (n, {self.target_.shape[0]}), got {np.shape(X)}")
        return X

    def value_and_gradient(self, X) -> tuple[np.ndarray, np.ndarray]:
        """V(x) (n,) and ∇V(x) (n, d) in the data's units (V of ``(x − x*) / scale_``)."""
        return self._v_grad(self._check_X(X))

    def __call__(self, X) -> np.ndarray:
        """V(x) (n,)."""
        return self._v(self._check_X(X))

    def constraints(self) -> dict[str, dict]:
        """The conditions of the module docstring with their values (slack ≥ 0 when they hold)."""
        p0 = float(np.linalg.eigvalsh(self.P0_)[0])
        out = {"p0_positive": {"value": p0, "bound": 0.0, "slack": p0, "meaning": "λ_min(P₀) > 0"}}
        for l, P in enumerate(self.P_):
            v = float(np.linalg.eigvalsh(P)[0])
            out[f"pl_psd_{l}"] = {
                "value": v,
                "bound": 0.0,
                "slack": v + 1e-12 * max(1.0, np.abs(P).max()),
                "meaning": "λ_min(P_l) ≥ 0",
            }
        return out


class CLFDM:
    """Unconstrained GMR of ẋ on x, corrected at run time by a learned control-Lyapunov function (CLF-DM).

    Parameters
    ----------
    n_components : int
        K of the GMM over ``[x, ẋ]`` (the unconstrained state-driven GMR).
    n_asymmetric : int
        L of the :class:`WSAQF`.
    rate : float, optional
        λ [1/s] of ``V̇ ≤ −λV``. Default: ``rate_factor`` times the data's median ``|ẋ| / |x − x*|``.
    rate_factor : float
    far_rate, target_rate : float
        λ away from the demonstrations and near the target, as multiples of λ (1: one rate everywhere). The rate is

            λ(x) = λ_far − (λ_far − λ_data(x)) exp(−m(x)² / (2 · 2²)),
            λ_data(x) = λ + (λ_target − λ) exp(−|x − x*|² / r_t²),

        with m(x) the Mahalanobis distance of x to the nearest component of the GMM's position marginal and
        r_t = ``target_radius`` times the data's RMS distance from the target: λ_far beyond about two standard
        deviations of the data, λ_target close to the target (where the demonstrations come to rest and the GMR
        stalls short of it), λ along the demonstrations (where a large rate would change their motion most).
        Any positive continuous λ(x) ≥ min(λ, λ_far, λ_target) keeps the guarantee with that minimum as the rate.
    target_radius : float
    speed_cap : float
        The GMR's speed is capped at this multiple of the fastest demonstrated speed (inf: no cap).
    blend_radius : float
        r₀ of the blend into the linear sink, relative to the data's RMS distance from the target (0: none).
    wsaqf : dict, optional
        Further :class:`WSAQF` parameters.
    random_state : int
    columns : sequence of str, optional
        The position channels when :meth:`fit` is given demonstrations (default ``x``, ``y``).
    rho0 : float, optional
        ρ₀ [1/s, V being dimensionless] of the paper's decrease ``ρ(x) = ρ₀ (1 − exp(−κ |x − x*|))``
        (:meth:`decrease`). Default None: the exponential-rate variant ``ρ = λ(x) V(x)``, which the bounds of
        :meth:`rate_to_reach` and :meth:`time_to_reach` assume for the field itself (module docstring).
    kappa : float, optional
        κ [1/units of x] of the paper's ρ; default 1 / the data's RMS distance from the target.

    Attributes
    ----------
    gmr_ : lfd.models.gmr.GMR
    lyapunov_ : WSAQF
    rate_, far_rate_, target_rate_ : float
        λ along the data, away from it and near the target [1/s] (all may be changed after fitting: the guarantee
        holds for any positive values).
    fit_time_ : float
    info_ : dict
        What the model was fitted to: a fit from demonstrations records :func:`lfd.models.demos.dynamics_data`'s
        ``info`` (columns, units, target and where it came from, ...), a fit from arrays leaves it empty,
        :meth:`load` restores the ``info`` saved; :meth:`save` falls back to it.
    """

    info_: dict

    _PARAMS = (
        "n_components",
        "n_asymmetric",
        "rate",
        "rate_factor",
        "far_rate",
        "target_rate",
        "target_radius",
        "blend_radius",
        "speed_cap",
        "wsaqf",
        "random_state",
        "columns",
        "rho0",
        "kappa",
    )

    def __init__(
        self,
        n_components: int = 8,
        *,
        n_asymmetric: int = 3,
        rate: float | None = None,
        rate_factor: float = 0.5,
        far_rate: float = 1.0,
        target_rate: float = 1.0,
        target_radius: float = 0.15,
        blend_radius: float = 0.05,
        speed_cap: float = 1.5,
        wsaqf: dict | None = None,
        random_state: int = 0,
        columns: Sequence[str] | None = None,
        rho0: float | None = None,
        kappa: float | None = None,
    ):
        self.rho0 = rho0
        self.kappa = kappa
        self.n_components = n_components
        self.n_asymmetric = n_asymmetric
        self.rate = rate
        self.rate_factor = rate_factor
        self.far_rate = far_rate
        self.target_rate = target_rate
        self.target_radius = target_radius
        self.blend_radius = blend_radius
        self.speed_cap = speed_cap
        self.wsaqf = wsaqf
        self.random_state = random_state
        self.columns = columns

    def get_params(self, deep: bool = True) -> dict:
        return {name: getattr(self, name) for name in self._PARAMS}

    def set_params(self, **params) -> CLFDM:
        for name, value in params.items():
            if name not in self._PARAMS:
                raise CLFDMError(f"unknown parameter {name!r}; known: {', '.join(self._PARAMS)}")
            setattr(self, name, value)
        return self

    def __repr__(self) -> str:
        return f"CLFDM(n_components={self.n_components}, n_asymmetric={self.n_asymmetric})"

    def fit(self, X, y=None, target=None, *, columns: Sequence[str] | None = None) -> CLFDM:
        """Fit the GMR and the WSAQF to positions X (N, d) and velocities y (N, d) [units/s], or to demonstrations
        (as :meth:`lfd.models.stable.StableDS.fit`: positions from the channels ``columns``, velocities their time
        derivative, target their common end, all checked; :attr:`info_` records them).

        Parameters
        ----------
        target : array-like (d,), optional
            The attractor; default the origin for arrays, the demonstrations' common end for demonstrations.
        """
        X, y, target, info = fit_inputs(X, y, target, self.columns if columns is None else columns, CLFDMError)
        X, y, target = _check_pairs(X, y, target)
        k = self.n_components
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise CLFDMError(f"n_components must be a positive integer, got {k!r}")
        if not (isinstance(self.speed_cap, (int, float)) and self.speed_cap > 0):
            raise CLFDMError(f"speed_cap must be a positive number, got {self.speed_cap!r}")
        if not (isinstance(self.blend_radius, (int, float)) and 0 <= self.blend_radius < math.inf):
            raise CLFDMError(f"blend_radius must be a non-negative number, got {self.blend_radius!r}")
        if self.rate is not None and not (
            isinstance(self.rate, (int, float)) and self.rate > 0 and math.isfinite(self.rate)
        ):
            raise CLFDMError(f"rate must be a positive number of 1/s, got {self.rate!r}")
        for name in ("rho0", "kappa"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v < math.inf):
                raise CLFDMError(f"{name} must be a positive number or None, got {v!r}")
        t0 = time.perf_counter()
        d = X.shape[1]
        est = GMMEstimator(k, init="kmeans", random_state=self.random_state).fit(np.hstack([X, y]), time_column=None)
        self.gmr_ = GMR(est.mixture_, inputs=list(range(d)), outputs=list(range(d, 2 * d)))
        self.lyapunov_ = WSAQF(self.n_asymmetric, random_state=self.random_state, **dict(self.wsaqf or {})).fit(
            X, y, target
        )
        if self.rate is None:
            dist, speed = np.linalg.norm(X - target, axis=1), np.linalg.norm(y, axis=1)
            moving = (dist > 1e-9 * max(dist.max(), 1e-300)) & (speed > 0)
            self.rate_ = float(self.rate_factor * np.median(speed[moving] / dist[moving]))
        else:
            self.rate_ = float(self.rate)
        for name in ("far_rate", "target_rate", "target_radius"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise CLFDMError(f"{name} must be a positive number, got {v!r}")
        self.far_rate_ = float(self.far_rate * self.rate_)
        self.target_rate_ = float(self.target_rate * self.rate_)
        self._prepare()
        self.target_ = target
        self.max_speed_ = float(self.speed_cap * np.linalg.norm(y, axis=1).max())
        self.fit_time_ = time.perf_counter() - t0
        self.info_ = info
        return self

    def _prepare(self) -> None:
        """The GMM's position marginal, which :meth:`rate_at` measures the distance to the data with."""
        mix, d = self.gmr_.mixture, self.gmr_.n_inputs
        self._marginal_means = mix.means[:, :d]
        self._marginal_precisions = np.linalg.inv(mix.covariances[:, :d, :d])

    def _check_fitted(self):
        if not hasattr(self, "lyapunov_"):
            raise CLFDMError("this CLFDM is not fitted yet; call fit(X, y) first")

    def unconstrained(self, X) -> np.ndarray:
        """f̂(x) (n, d): the GMR velocity, speed-capped, blended into the sink ``−λ e`` near the target."""
        self._check_fitted()
        return self._unconstrained(np.atleast_2d(np.asarray(X, dtype=float)))

    def _unconstrained(self, X: np.ndarray) -> np.ndarray:
        """:meth:`unconstrained` of positions X (n, d) as floats (the GMR checks them)."""
        f = self.gmr_.predict_mean(X)
        # |f| as np.linalg.norm(f, axis=1, keepdims=True) makes it
        speed = f * f
        speed = np.sqrt(np.add.reduce(speed, axis=1, keepdims=True), out=speed[:, :1])
        np.maximum(speed, 1e-300, out=speed)
        np.divide(self.max_speed_, speed, out=speed)
        f *= np.minimum(1.0, speed, out=speed)
        r0 = self.blend_radius * self.lyapunov_.scale_
        if r0 > 0:
            e = X - self.target_
            alpha = e * e
            alpha = alpha.sum(axis=1)
            np.negative(alpha, out=alpha)
            alpha /= r0**2
            np.expm1(alpha, out=alpha)
            np.negative(alpha, out=alpha)
            alpha = alpha[:, None]
            f = alpha * f - (1.0 - alpha) * self.target_rate_ * e
        return f

    def predict(self, X) -> np.ndarray:
        """The corrected velocity ``f̂ + u`` (n, d) (module docstring)."""
        self._check_fitted()
        return self._predict(np.atleast_2d(np.asarray(X, dtype=float)))

    def _predict(self, X: np.ndarray) -> np.ndarray:
        """:meth:`predict` of positions X (n, d) as floats: the GMR checks them, the rest is unchecked."""
        f = self._unconstrained(X)
        V, G = self.lyapunov_._v_grad(X)
        excess = G * f
        excess = excess.sum(axis=1)
        excess += self._decrease(X, V)
        g2 = G * G
        g2 = g2.sum(axis=1)
        fix = np.where(excess > 0, excess / np.where(g2 > 0, g2, 1.0), 0.0)
        fix = fix[:, None] * G
        return np.subtract(f, fix, out=fix)

    def decrease(self, X, V=None) -> np.ndarray:
        """ρ(x) (n,) [1/s]: the least rate at which the corrected flow decreases V, ``V̇ ≤ −ρ(x)``.

        The paper's ``ρ₀ (1 − exp(−κ |x − x*|))`` when ``rho0`` is set (κ = ``kappa``, default 1 / the data's
        RMS distance from the target); otherwise the exponential-rate variant ``λ(x) V(x)`` (:meth:`rate_at`).
        ``V`` (n,), if given, is V at X (saves evaluating it again)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if self.rho0 is not None:
            kappa = 1.0 / self.lyapunov_.scale_ if self.kappa is None else float(self.kappa)
            return float(self.rho0) * -np.expm1(-kappa * np.linalg.norm(X - self.target_, axis=1))
        return self.rate_at(X) * (self.lyapunov_(X) if V is None else V)

    def _decrease(self, X: np.ndarray, V: np.ndarray) -> np.ndarray:
        """:meth:`decrease` of positions X (n, d) as floats and V (n,) float64 at X."""
        if self.rho0 is None and self.target_rate_ == self.rate_ and self.far_rate_ == self.rate_:
            # rate_at's λ(x) is rate_ everywhere: rate_ · V, the products of np.full(n, rate_) · V
            return self.rate_ * V
        return self.decrease(X, V)

    def rate_at(self, X) -> np.ndarray:
        """λ(x) (n,) [1/s]: ``rate_`` along the demonstrations, ``target_rate_`` near the target, ``far_rate_``
        away from the data (class docstring)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        lam = np.full(len(X), self.rate_)
        if self.target_rate_ != self.rate_:
            e = X - self.target_
            r_t = self.target_radius * self.lyapunov_.scale_
            lam = lam + (self.target_rate_ - self.rate_) * np.exp(-np.sum(e * e, axis=1) / r_t**2)
        if self.far_rate_ != self.rate_ or self.target_rate_ != self.rate_:
            delta = X[:, None, :] - self._marginal_means[None]
            m2 = np.einsum("nki,kij,nkj->nk", delta, self._marginal_precisions, delta).min(axis=1)
            lam = self.far_rate_ - (self.far_rate_ - lam) * np.exp(-m2 / 8.0)
        return lam

    @property
    def min_rate_(self) -> float:
        """The rate the guarantee holds with everywhere: the smallest of λ, λ_far, λ_target."""
        return min(self.rate_, self.far_rate_, self.target_rate_)

    def lyapunov_derivative(self, X) -> np.ndarray:
        """V̇ = ∇V(x)ᵀ ẋ along the corrected flow, (n,)."""
        _, G = self.lyapunov_.value_and_gradient(X)
        return np.sum(G * self.predict(X), axis=1)

    def rate_to_reach(self, X, radius: float, duration: float) -> float:
        """λ_B [1/s] of the module docstring: with ``min_rate_ ≥`` it, :meth:`integrate` brings every start in X
        (n, d) within ``radius`` of the target by ``duration`` seconds, ``max_x ln(V(x) / (c₁ r²)) / duration``
        (0 if every start is already inside). V is convex, so over a box its maximum is at a corner: pass
        :func:`box_corners` to cover the whole box."""
        if not (radius > 0 and duration > 0):
            raise CLFDMError(f"radius and duration must be positive, got {radius!r} and {duration!r}")
        return float(self._log_excess(X, radius).max() / duration)

    def time_to_reach(self, X, radius: float) -> np.ndarray:
        """The guaranteed time [s] (n,) after which :meth:`integrate` from X stays within ``radius`` of the
        target: ``ln(V(x₀) / (c₁ r²)) / λ`` with λ = ``min_rate_`` (0 where that is negative)."""
        return self._log_excess(X, radius) / self.min_rate_

    def _log_excess(self, X, radius: float) -> np.ndarray:
        """``max(0, ln(V(x) / (c₁ r²)))`` (n,), c₁ = λ_min(P₀) / scale² (V ≥ c₁|e|², in the data's units)."""
        self._check_fitted()
        V = self.lyapunov_(X)
        c1 = float(np.linalg.eigvalsh(self.lyapunov_.P0_)[0]) / self.lyapunov_.scale_**2
        return np.maximum(np.log(V / (c1 * radius**2)), 0.0)

    def set_rate(self, rate: float) -> CLFDM:
        """One rate λ [1/s] everywhere (along the data, near the target and away from it)."""
        if not (isinstance(rate, (int, float)) and rate > 0 and math.isfinite(rate)):
            raise CLFDMError(f"rate must be a positive number of 1/s, got {rate!r}")
        self.rate_ = self.far_rate_ = self.target_rate_ = float(rate)
        return self

    def integrate(self, starts, duration: float, dt: float, *, pulls: bool = False):
        """Trajectories (n_steps + 1, m, d) of the corrected flow from every start (m, d) at once, sampled
        every ``dt`` [s] for ``duration``: the projecting integrator, a discrete-time safeguard.

        RK4, with every step held to ``V(x_{k+1}) ≤ V(x_k) e^{−λ dt}`` (λ = ``min_rate_``): a step that misses
        it is pulled back along its ray from the target onto that level (module docstring), so
        ``V(x_k) ≤ V(x_0) e^{−λ k dt}`` on every returned sample, the bound :meth:`rate_to_reach` relies on,
        whatever the field. Plain RK4 of :meth:`predict` is the learned field's own behaviour; this is not.

        Parameters
        ----------
        pulls : bool
            Also return how far each step was pulled back: ``(trajectories, pull)`` with ``pull``
            (n_steps, m) the distance [units of x] the projection moved step k's end (0 where the RK4 step kept
            the level by itself).
        """
        self._check_fitted()
        x = np.array(np.atleast_2d(starts), dtype=float)
        n = int(math.ceil(duration / dt))
        out = np.empty((n + 1,) + x.shape)
        out[0] = x
        pull = np.zeros((n, len(x)))
        self.lyapunov_._check_X(x)  # a start of the wrong shape: V's error, as before the unchecked paths below
        f, V = self._predict, self.lyapunov_._v
        decay = math.exp(-self.min_rate_ * float(dt))
        v_now = V(x)
        for i in range(n):
            k1 = f(x)
            k2 = f(x + 0.5 * dt * k1)
            k3 = f(x + 0.5 * dt * k2)
            k4 = f(x + dt * k3)
            new = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            v_new = V(new)
            bad = ~(v_new <= v_now * decay)
            if bad.any():
                pulled = self._onto_level(new[bad], v_now[bad] * decay)
                pull[i, bad] = np.linalg.norm(pulled - new[bad], axis=1)
                new[bad] = pulled
                v_new[bad] = V(new[bad])
            x, v_now = new, v_new
            out[i + 1] = x
        return (out, pull) if pulls else out

    def _onto_level(self, X: np.ndarray, level: np.ndarray, n_bisect: int = 50) -> np.ndarray:
        """The points ``x* + c (x − x*)``, c ∈ (0, 1], on which V equals ``level`` (bisection on c)."""
        e = X - self.target_
        lo, hi = np.zeros(len(X)), np.ones(len(X))
        V, target = self.lyapunov_._v, self.target_
        c = np.empty(len(X))
        c_col, point = c[:, None], np.empty_like(e)
        for _ in range(n_bisect):
            np.add(lo, hi, out=c)
            c *= 0.5
            np.multiply(c_col, e, out=point)
            point += target
            above = V(point) > level
            np.copyto(hi, c, where=above)
            np.copyto(lo, c, where=~above)
        return self.target_ + lo[:, None] * e

    # -------------------------------------------------------------- io
    def save(self, path, info: dict | None = None):
        """Write to ``path`` (``.npz``, schema ``lfd.clfdm/1``) atomically: the GMM of the unconstrained field,
        the WSAQF, the rates and ``info`` (JSON; default :attr:`info_`).

        Every number is stored exactly (arrays as float64, scalars as JSON floats, which round-trip), so the
        loaded model predicts and integrates bit for bit as this one.
        """
        self._check_fitted()
        w, mix = self.lyapunov_, self.gmr_.mixture
        arrays = {
            "target_": self.target_,
            "weights": mix.weights,
            "means": mix.means,
            "covariances": mix.covariances,
            "columns": np.array(mix.columns, dtype=str),
            "P0_": w.P0_,
            "P_": w.P_,
            "centers_": w.centers_,
        }
        meta = {
            "params": self.get_params(),
            "wsaqf_params": {name: getattr(w, name) for name in _WSAQF_PARAMS},
            "rate": self.rate_,
            "far_rate": self.far_rate_,
            "target_rate": self.target_rate_,
            "max_speed": self.max_speed_,
            "scale": w.scale_,
            "objective": w.objective_,
            "violations": w.violations_,
            "fit_time": self.fit_time_,
            "info": dict(info or getattr(self, "info_", {}) or {}),
        }
        return atomic_write_npz(path, CLFDM_SCHEMA, arrays, meta)

    @classmethod
    def load(cls, path) -> CLFDM:
        """Read a model written by :meth:`save`; raises :class:`lfd.io.LfdFileError` (one line, naming the file
        and the field) for anything else, and for a WSAQF that is no longer a Lyapunov candidate (P₀ not
        symmetric positive definite, a P_l not symmetric positive semi-definite: properties 1 and 2 of the module
        docstring, on which the guarantee rests)."""
        arrays, meta = read_npz(path, CLFDM_SCHEMA)
        numeric = ("target_", "weights", "means", "covariances", "P0_", "P_", "centers_")
        for key in (*numeric, "columns"):
            if key not in arrays:
                raise LfdFileError(f"{path}: missing field {key!r}")
        for key in numeric:
            arr = arrays[key]
            if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr) or not np.all(np.isfinite(arr)):
                raise LfdFileError(f"{path}: field {key!r} is not finite real numbers")
        params, wparams = meta.get("params"), meta.get("wsaqf_params")
        for key, value in (("params", params), ("wsaqf_params", wparams), ("info", meta.get("info", {}))):
            if not isinstance(value, dict):
                raise LfdFileError(f"{path}: field __meta__.{key} must be a JSON object, got {value!r}")
        assert isinstance(params, dict) and isinstance(wparams, dict)
        scalars = {}
        for key in ("rate", "far_rate", "target_rate", "max_speed", "scale"):
            value = meta.get(key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 < value < math.inf):
                raise LfdFileError(f"{path}: field __meta__.{key} must be a positive number, got {value!r}")
            scalars[key] = float(value)
        if arrays["target_"].ndim != 1 or arrays["target_"].shape[0] < 1:
            raise LfdFileError(f"{path}: field 'target_' has shape {arrays['target_'].shape}, expected (d,)")
        d = arrays["target_"].shape[0]
        if arrays["means"].ndim != 2:
            raise LfdFileError(f"{path}: field 'means' has shape {arrays['means'].shape}, expected (K, {2 * d})")
        K = arrays["means"].shape[0]
        L = arrays["centers_"].shape[0] if arrays["centers_"].ndim == 2 else -1
        shapes = {
            "weights": (K,),
            "means": (K, 2 * d),
            "covariances": (K, 2 * d, 2 * d),
            "columns": (2 * d,),
            "P0_": (d, d),
            "P_": (L, d, d),
            "centers_": (L, d),
        }
        for key, shape in shapes.items():
            if arrays[key].shape != shape:
                raise LfdFileError(f"{path}: field {key!r} has shape {arrays[key].shape}, expected {shape}")
        if params.get("n_asymmetric", L) != L:
            raise LfdFileError(f"{path}: {L} asymmetric terms stored, the parameters say {params['n_asymmetric']}")
        try:
            model = cls(**{k: v for k, v in params.items() if k in cls._PARAMS})
            wsaqf = WSAQF(**{**_WSAQF_LEGACY, **{k: v for k, v in wparams.items() if k in _WSAQF_PARAMS}})
            wsaqf._validate_params()
            mixture = Mixture(
                arrays["weights"], arrays["means"], arrays["covariances"], [str(c) for c in arrays["columns"]]
            )
            # bit for bit the saved mixture's (the constructor renormalises the weights, which may move an ulp)
            mixture.weights = np.array(arrays["weights"], dtype=float)
            model.gmr_ = GMR(mixture, inputs=list(range(d)), outputs=list(range(d, 2 * d)))
        except (CLFDMError, GMMError, TypeError, ValueError) as exc:
            raise LfdFileError(f"{path}: not a valid CLF-DM model ({_one_line(exc)})") from None
        wsaqf.target_ = np.array(arrays["target_"], dtype=float)
        wsaqf.scale_ = scalars["scale"]
        wsaqf.P0_, wsaqf.P_, wsaqf.centers_ = (np.array(arrays[k], dtype=float) for k in ("P0_", "P_", "centers_"))
        wsaqf.objective_ = float(meta.get("objective", math.nan))
        wsaqf.violations_ = float(meta.get("violations", math.nan))
        for key, M in [("P0_", wsaqf.P0_[None])] + [(f"P_[{l}]", P[None]) for l, P in enumerate(wsaqf.P_)]:
            asym = float(np.abs(M - np.swapaxes(M, 1, 2)).max())
            if asym > 1e-12 * max(1.0, float(np.abs(M).max())):
                raise LfdFileError(f"{path}: field {key!r} is not symmetric (max asymmetry {asym:.3g})")
        # p0_positive must hold strictly (V ≥ λ_min(P₀)|e|² > 0), pl_psd_l with its rounding allowance
        broken = [
            (n, c)
            for n, c in wsaqf.constraints().items()
            if not (c["slack"] > 0 if n == "p0_positive" else c["slack"] >= 0)
        ]
        if broken:
            name, c = broken[0]
            raise LfdFileError(
                f"{path}: the stored Lyapunov function breaks {name} ({c['meaning']}; value {c['value']:.3g})"
            )
        model.lyapunov_ = wsaqf
        model.target_ = wsaqf.target_
        model.rate_, model.far_rate_, model.target_rate_ = scalars["rate"], scalars["far_rate"], scalars["target_rate"]
        model.max_speed_ = scalars["max_speed"]
        model.fit_time_ = float(meta.get("fit_time", math.nan))
        model.info_ = dict(meta.get("info", {}))
        model._prepare()
        return model


@functools.cache
def _tril_and_eye(d: int) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
    """``np.tril_indices(d)`` and ``np.eye(d)``, made once per d (the fit unpacks its parameters at every step)."""
    tril, eye = np.tril_indices(d), np.eye(d)
    for a in (*tril, eye):
        a.flags.writeable = False
    return tril, eye


def _switch_value(s: np.ndarray, delta: float) -> np.ndarray:
    """ψ(s) of :func:`_switch` alone."""
    sp = np.maximum(s, 0.0)
    return sp * sp if delta <= 0 else sp**3 / (sp + delta)


def _switch(s: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """The asymmetric terms' switch ψ(s) and ψ'(s): ``max(0, s)²`` (δ = 0), or ``s³ / (s + δ)`` for s > 0 and 0
    otherwise, which is C² at s = 0 (ψ' and ψ'' vanish there), convex, non-decreasing and ``≤ max(0, s)²``."""
    sp = np.maximum(s, 0.0)
    if delta <= 0:
        return sp * sp, 2.0 * sp
    u = sp + delta
    return sp**3 / u, sp * sp * (2.0 * sp + 3.0 * delta) / (u * u)


#: The :class:`WSAQF` parameters a saved CLF-DM keeps.
_WSAQF_PARAMS = (
    "n_asymmetric",
    "p_floor",
    "reward",
    "max_iter",
    "n_starts",
    "max_samples",
    "random_state",
    "max_asymmetry",
    "max_center",
    "smooth",
)
#: What a file written before a parameter existed was fitted and evaluated with (the parameter's old behaviour).
_WSAQF_LEGACY = {"max_asymmetry": None, "max_center": None, "smooth": 0.0}


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
