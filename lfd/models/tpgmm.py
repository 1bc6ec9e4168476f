"""Task-parameterised Gaussian mixtures (Calinon, "A tutorial on task-parameterized movement learning and
retrieval", Intelligent Service Robotics 2016): one skill seen from several frames, multiplied for a new layout.

Frames
------
A frame is an (origin, rotation) pair: origin ``o`` (d,) [m] and rotation ``R`` (d, d), orthonormal with
determinant +1, whose columns are the frame's axes in world coordinates (in 2-D an angle [rad] may stand for
``R``). The columns of a data row come in three kinds:

- points (``x, y``): seen from the frame as ``Rᵀ (p − o)``;
- vectors (``vx, vy``; ``goal_dx, goal_dy``, a difference of two points): ``Rᵀ v``;
- invariant (``t``, ``obstacle_distance``, anything else): unchanged. Time in particular is left alone.

For the whole row ``ξ`` this is ``ξ⁽ʲ⁾ = Aⱼᵀ (ξ − bⱼ)`` with ``Aⱼ = blockdiag(1, Rⱼ, Rⱼ, ...)`` and ``bⱼ`` holding
``oⱼ`` in the point columns and 0 elsewhere.

Model and EM
------------
Component i has one prior ``πᵢ`` and, in every frame j, a Gaussian ``N(μᵢⱼ, Σᵢⱼ)`` over the rows seen from j.
EM runs in all frames at once: the E-step's responsibilities multiply the frames' densities,
``hₙᵢ ∝ πᵢ Πⱼ N(ξₙ⁽ʲ⁾; μᵢⱼ, Σᵢⱼ)``, and the M-step fits every frame's Gaussian with the shared ``h``. It starts from
k-bins along time (as :class:`lfd.models.gmm.GMMEstimator` does). This is EM for a GMM over the P frame views
stacked side by side with block-diagonal covariances, so the log-likelihood never decreases.

A new layout
------------
With the layout's frames the frame Gaussians go to world coordinates, ``mᵢⱼ = Aⱼ μᵢⱼ + bⱼ``,
``Sᵢⱼ = Aⱼ Σᵢⱼ Aⱼᵀ``, and their product is one Gaussian per component (information form):

    Σ̂ᵢ = (Σⱼ Sᵢⱼ⁻¹)⁻¹,     μ̂ᵢ = Σ̂ᵢ Σⱼ Sᵢⱼ⁻¹ mᵢⱼ.

:meth:`TaskParameterizedMixture.mixture_for` returns these as a plain :class:`lfd.models.mixture.Mixture` over the
world columns, so GMR (:class:`lfd.models.gmr.GMR`) on time (position, velocity, ... with covariances) or on the
state (velocity given goal delta and obstacle distance) and the §4.4 control law (:mod:`lfd.policies.base`) run on it
unchanged.

The invariant columns ``u`` (time) are the same numbers in every frame, so with shared responsibilities every
frame fits them the same marginal ``N(u; μᵤ, Σᵤᵤ)``, and the product above multiplies P copies of it: the
product's time variance is about P times smaller than the component's, and its time mean moves toward where
the frames agree. ``invariant="marginal"`` keeps the fitted marginal instead and multiplies only the frames'
conditionals given u, ``N(u; μᵤ, Σᵤᵤ) Πⱼ Nⱼ(ξ | u)`` (conditioning the product on u gives exactly the product of
the conditionals). EM itself counts time in every frame: counting it once there would let the P spatial views
outvote the clock and spread the components over time (``docs/notes/tp-gmm.md``).

Model selection (K and which frames, scored on held-out layouts) is :func:`select_tp_model`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.special import logsumexp

from lfd.data.channels import VARIABLES
from lfd.data.demos import Demonstration
from lfd.data.matrix import DataMatrix, build_data_matrix
from lfd.io import LfdFileError, atomic_write_npz, read_npz
from lfd.models.demos import is_demonstrations
from lfd.models.gmm import kbins_responsibilities, refine_assignments
from lfd.models.gmr import GMR
from lfd.models.mixture import LOG_2PI, GMMError, Mixture, single_threaded
from lfd.models.selection import apply_rule, demo_folds

__all__ = [
    "TPMIXTURE_SCHEMA",
    "TPGMMError",
    "Frame",
    "as_frame",
    "rotation_2d",
    "ColumnKinds",
    "column_kinds",
    "to_frames",
    "TaskParameterizedMixture",
    "TPGMMEstimator",
    "TPSelection",
    "select_tp_model",
    "demo_frames",
    "heldout_rmse",
]

TPMIXTURE_SCHEMA = "lfd.tpmixture/1"
INVARIANT_MODES = ("product", "marginal")
#: Variables whose columns are points or vectors; every other variable is invariant under a frame change.
POINT_VARIABLES = ("position",)
VECTOR_VARIABLES = ("velocity", "goal_delta")
#: Angles would need the frame's yaw added, not a rotation: refused rather than silently mistreated.
_ANGLE_COLUMNS = ("heading", "theta")


class TPGMMError(GMMError):
    """Bad frames, columns or data for a task-parameterised mixture."""


# --------------------------------------------------------------------------------------------- frames
class Frame(NamedTuple):
    """A coordinate frame: ``origin`` (d,) [m] and ``rotation`` (d, d) whose columns are its axes in the world."""

    origin: np.ndarray
    rotation: np.ndarray


def rotation_2d(angle: float) -> np.ndarray:
    """Rotation matrix (2, 2) of a counter-clockwise angle [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def as_frame(value, dim: int | None = None, label: str = "frame") -> Frame:
    """An (origin, rotation) pair as a validated :class:`Frame`.

    ``rotation`` may be a (d, d) matrix, a scalar angle [rad] when d = 2, or None for the identity. A mapping
    with keys ``origin`` and ``rotation`` is accepted too (the form stored with demonstrations).
    """
    if isinstance(value, Mapping):
        value = (value.get("origin"), value.get("rotation"))
    try:
        origin, rotation = value
    except (TypeError, ValueError):
        raise TPGMMError(f"{label}: a frame is an (origin, rotation) pair, got {value!r}") from None
    origin = np.array(origin, dtype=float).reshape(-1)
    d = origin.shape[0]
    if d < 1 or (dim is not None and d != dim):
        raise TPGMMError(
            f"{label}: origin must have {dim if dim is not None else '>= 1'} coordinates, got {origin.tolist()}"
        )
    if rotation is None:
        rotation = np.eye(d)
    elif np.ndim(rotation) == 0:
        if d != 2:
            raise TPGMMError(f"{label}: an angle stands for a rotation only in 2-D, the origin has {d} coordinates")
        rotation = rotation_2d(float(rotation))
    rotation = np.array(rotation, dtype=float)
    if rotation.shape != (d, d):
        raise TPGMMError(f"{label}: rotation must have shape ({d}, {d}), got {rotation.shape}")
    if not (np.all(np.isfinite(origin)) and np.all(np.isfinite(rotation))):
        raise TPGMMError(f"{label}: origin and rotation must be finite")
    if np.abs(rotation.T @ rotation - np.eye(d)).max() > 1e-6 or np.linalg.det(rotation) < 0:
        raise TPGMMError(
            f"{label}: rotation is not a rotation matrix (orthonormal, determinant +1): {rotation.tolist()}"
        )
    return Frame(origin, rotation)


def _frame_arrays(
    frames, names: Sequence[str] | None, dim: int, label: str
) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """Origins (P, d) and rotations (P, d, d) of one layout's frames, in ``names`` order.

    ``frames`` is a mapping name -> pair (extra names are ignored) or a sequence of pairs in ``names`` order.
    """
    if isinstance(frames, Mapping):
        if names is None:
            names = tuple(frames)
        missing = [n for n in names if n not in frames]
        if missing:
            raise TPGMMError(f"{label}: no frame named {missing[0]!r} (has {', '.join(map(str, frames))})")
        pairs = [frames[n] for n in names]
    else:
        pairs = list(frames)
        if names is None:
            names = tuple(f"frame{j}" for j in range(len(pairs)))
        if len(pairs) != len(names):
            raise TPGMMError(f"{label}: {len(pairs)} frames given, the model has {len(names)} ({', '.join(names)})")
    if not pairs:
        raise TPGMMError(f"{label}: no frames")
    parsed = [as_frame(p, dim, f"{label}, frame {n!r}") for n, p in zip(names, pairs)]
    return (np.array([f.origin for f in parsed]), np.array([f.rotation for f in parsed]), tuple(map(str, names)))


# --------------------------------------------------------------------------------------------- column kinds
@dataclass(frozen=True)
class ColumnKinds:
    """Which columns are points and which vectors (groups of ``dim`` column indices); the rest are invariant."""

    n_features: int
    dim: int
    points: tuple[tuple[int, ...], ...]
    vectors: tuple[tuple[int, ...], ...]

    @property
    def invariant(self) -> tuple[int, ...]:
        spatial = {i for g in self.points + self.vectors for i in g}
        return tuple(i for i in range(self.n_features) if i not in spatial)

    def transforms(self, origins: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A (..., D, D) and b (..., D) of frames with origins (..., d) and rotations (..., d, d)."""
        lead = origins.shape[:-1]
        A = np.zeros(lead + (self.n_features, self.n_features))
        b = np.zeros(lead + (self.n_features,))
        for i in self.invariant:
            A[..., i, i] = 1.0
        for g in self.points + self.vectors:
            A[..., np.array(g)[:, None], np.array(g)[None, :]] = rotations
        for g in self.points:
            b[..., list(g)] = origins
        return A, b


def column_kinds(
    columns: Sequence[str],
    points: Sequence[Sequence[str]] | None = None,
    vectors: Sequence[Sequence[str]] | None = None,
) -> ColumnKinds:
    """Point and vector column groups of a data matrix.

    By default from the variable names of :data:`lfd.data.channels.VARIABLES`: ``position`` is a point,
    ``velocity`` and ``goal_delta`` are vectors, every other column (``t``, ``obstacle_distance``, controls) is
    invariant. Give ``points``/``vectors`` (groups of column names, all of one length d) for other data, in any
    dimension.
    """
    columns = tuple(columns)
    if points is None and vectors is None:
        points = [VARIABLES[v] for v in POINT_VARIABLES if all(c in columns for c in VARIABLES[v])]
        vectors = [VARIABLES[v] for v in VECTOR_VARIABLES if all(c in columns for c in VARIABLES[v])]
        angles = [c for c in _ANGLE_COLUMNS if c in columns]
        if angles:
            raise TPGMMError(
                f"column {angles[0]!r} is an angle; a frame change rotates points and vectors only "
                f"(drop it, or give points/vectors explicitly)"
            )
    groups = {}
    for kind, spec in (("points", points or []), ("vectors", vectors or [])):
        out = []
        for g in spec:
            g = [g] if isinstance(g, str) else list(g)
            missing = [c for c in g if c not in columns]
            if missing:
                raise TPGMMError(f"{kind}: column {missing[0]!r} is not among {columns}")
            out.append(tuple(columns.index(c) for c in g))
        groups[kind] = tuple(out)
    spatial = groups["points"] + groups["vectors"]
    if not groups["points"]:
        raise TPGMMError(f"no point columns among {columns}: frames need a position to act on")
    dims = {len(g) for g in spatial}
    if len(dims) != 1:
        raise TPGMMError(f"point and vector groups must all have one dimension, got sizes {sorted(dims)}")
    flat = [i for g in spatial for i in g]
    if len(set(flat)) != len(flat):
        raise TPGMMError("a column belongs to more than one point/vector group")
    return ColumnKinds(len(columns), dims.pop(), groups["points"], groups["vectors"])


def to_frames(X: np.ndarray, kinds: ColumnKinds, origins: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Rows X (N, D) seen from P frames: (N, P, D), ``ξ⁽ʲ⁾ = Aⱼᵀ (ξ − bⱼ)``.

    ``origins``/``rotations`` are (P, d)/(P, d, d) for one layout, or (N, P, d)/(N, P, d, d) per row.
    """
    A, b = kinds.transforms(origins, rotations)
    if A.ndim == 3:
        return np.einsum("pji,npj->npi", A, X[:, None, :] - b[None])
    return np.einsum("npji,npj->npi", A, X[:, None, :] - b)


# --------------------------------------------------------------------------------------------- the model
def _gauss_logpdf(Y: np.ndarray, means: np.ndarray, chol: np.ndarray) -> np.ndarray:
    """log N(Y[n, p]; means[k, p], L Lᵀ) for rows Y (N, P, D), means (K, P, D), Cholesky factors (K, P, D, D):
    (K, P, N)."""
    d = Y.shape[-1]
    inv_chol_t = np.linalg.inv(chol).swapaxes(-1, -2)  # (K, P, D, D), K·P small
    # Whitened rows L⁻¹ (y − μ) as batched matrix products (einsum would not use BLAS here).
    z = Y.transpose(1, 0, 2)[None] @ inv_chol_t  # (K, P, N, D)
    z -= means[:, :, None, :] @ inv_chol_t
    logdet = 2.0 * np.log(np.diagonal(chol, axis1=2, axis2=3)).sum(axis=2)  # (K, P)
    return -0.5 * (np.square(z).sum(axis=-1) + d * LOG_2PI + logdet[:, :, None])


def _quadratic_features(U: np.ndarray, n_frames: int) -> np.ndarray:
    """Per-row basis of centred frame views U (N, P·D): [1, u, the products u_a u_b (a <= b) within each frame],
    shape (N, 1 + P·D + P·D(D+1)/2), in the order :func:`_quadratic_coefficients` uses."""
    n, pd = U.shape
    d = pd // n_frames
    a, b = np.triu_indices(d)
    V = U.reshape(n, n_frames, d)
    pairs = (V[:, :, a] * V[:, :, b]).reshape(n, -1)
    return np.hstack([np.ones((n, 1)), U, pairs])


def _quadratic_coefficients(weights: np.ndarray, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """Coefficients (K, nb) with log πᵢ + Σⱼ log N(uⱼ; μᵢⱼ, Σᵢⱼ) = features(u) · coefficients[i].

    Each log-density is quadratic in u: −½ uᵀΛu + (Λμ)ᵀu − ½ μᵀΛμ − ½ log|2πΣ|, with Λ = Σ⁻¹.
    """
    k, p, d = means.shape
    try:
        chol = np.linalg.cholesky(covs)
    except np.linalg.LinAlgError:
        raise TPGMMError(
            "EM gave a degenerate component (a covariance is not positive definite); raise reg_covar"
        ) from None
    inv_chol = np.linalg.inv(chol)
    prec = inv_chol.swapaxes(-1, -2) @ inv_chol  # (K, P, D, D)
    lin = (prec @ means[..., None])[..., 0]  # (K, P, D)
    logdet = 2.0 * np.log(np.diagonal(chol, axis1=2, axis2=3)).sum(axis=2)
    const = np.log(np.maximum(weights, 1e-300)) - 0.5 * ((lin * means).sum(axis=2) + logdet + d * LOG_2PI).sum(axis=1)
    a, b = np.triu_indices(d)
    quad = np.where(a == b, -0.5, -1.0) * prec[:, :, a, b]  # (K, P, d(d+1)/2)
    return np.hstack([const[:, None], lin.reshape(k, -1), quad.reshape(k, -1)])


class TaskParameterizedMixture:
    """A Gaussian mixture seen from P frames: shared priors, one Gaussian per component and frame.

    Parameters
    ----------
    weights : array_like, shape (K,)
    means : array_like, shape (K, P, D)
        Component means in every frame's coordinates.
    covariances : array_like, shape (K, P, D, D)
        Symmetric positive definite.
    columns : sequence of str
        Names of the D columns (world meaning; see :data:`lfd.data.channels.VARIABLES`).
    frame_names : sequence of str
        Names of the P frames (``start``, ``goal``, ``box0``, ...).
    points, vectors : sequence of sequences of str, optional
        Point and vector column groups (default from the column names, see :func:`column_kinds`).
    info : dict, optional
        JSON-serialisable metadata (``duration`` [s] of the time axis, preprocessing, selection).
    """

    def __init__(
        self,
        weights,
        means,
        covariances,
        columns: Sequence[str],
        frame_names: Sequence[str],
        *,
        points=None,
        vectors=None,
        info: dict | None = None,
    ):
        weights = np.array(weights, dtype=float)
        means = np.array(means, dtype=float)
        covariances = np.array(covariances, dtype=float)
        if means.ndim != 3 or min(means.shape) < 1:
            raise TPGMMError(f"means must have shape (K, P, D), got {means.shape}")
        k, p, d = means.shape
        if weights.shape != (k,):
            raise TPGMMError(f"weights must have shape ({k},), got {weights.shape}")
        if covariances.shape != (k, p, d, d):
            raise TPGMMError(f"covariances must have shape ({k}, {p}, {d}, {d}), got {covariances.shape}")
        for name, arr in (("weights", weights), ("means", means), ("covariances", covariances)):
            if not np.all(np.isfinite(arr)):
                raise TPGMMError(f"{name} hold non-finite values")
        if np.any(weights < 0) or abs(weights.sum() - 1.0) > 1e-6:
            raise TPGMMError(f"weights must be non-negative and sum to 1, got sum {weights.sum():.9g}")
        asym = np.abs(covariances - covariances.swapaxes(-1, -2)).max()
        if asym > 1e-8 * max(1.0, np.abs(covariances).max()):
            raise TPGMMError(f"covariances are not symmetric (max asymmetry {asym:.3g})")
        covariances = 0.5 * (covariances + covariances.swapaxes(-1, -2))
        try:
            self._chol = np.linalg.cholesky(covariances)
        except np.linalg.LinAlgError:
            bad = np.argwhere(np.linalg.eigvalsh(covariances).min(axis=-1) <= 0)[0]
            raise TPGMMError(f"covariance of component {bad[0]} in frame {bad[1]} is not positive definite") from None
        columns = tuple(str(c) for c in columns)
        frame_names = tuple(str(f) for f in frame_names)
        if len(columns) != d or len(set(columns)) != d:
            raise TPGMMError(f"columns must be {d} distinct names, got {columns}")
        if len(frame_names) != p or len(set(frame_names)) != p:
            raise TPGMMError(f"frame_names must be {p} distinct names, got {frame_names}")
        self.kinds = column_kinds(columns, points, vectors)
        self.weights = weights / weights.sum()
        self.means = means
        self.covariances = covariances
        self.columns = columns
        self.frame_names = frame_names
        self.info = dict(info or {})
        inv_chol = np.linalg.inv(self._chol)
        self._precisions = inv_chol.swapaxes(-1, -2) @ inv_chol  # (K, P, D, D)
        self._prec_means = np.einsum("kpij,kpj->kpi", self._precisions, means)
        # The invariant marginal N(u; μᵤ, Σᵤᵤ), the same in every frame (averaged against rounding).
        u = np.array(self.kinds.invariant, dtype=int)
        self._u = u
        self._u_mean = means[:, :, u].mean(axis=1)
        self._u_cov = covariances[:, :, u][:, :, :, u].mean(axis=1)

    # ------------------------------------------------------------------------------------------ properties
    @property
    def n_components(self) -> int:
        return self.means.shape[0]

    @property
    def n_frames(self) -> int:
        return self.means.shape[1]

    @property
    def n_features(self) -> int:
        return self.means.shape[2]

    @property
    def n_parameters(self) -> int:
        """Free parameters: K − 1 priors and, per component and frame, D means and D(D+1)/2 covariances."""
        k, p, d = self.means.shape
        return int(k - 1 + k * p * (d + d * (d + 1) // 2))

    def __repr__(self) -> str:
        return (
            f"TaskParameterizedMixture(n_components={self.n_components}, frames={self.frame_names}, "
            f"columns={self.columns})"
        )

    def _groups(self, which) -> list[list[str]]:
        return [[self.columns[i] for i in g] for g in which]

    # ------------------------------------------------------------------------------------------ frames
    def layout_arrays(self, frames, label: str = "layout") -> tuple[np.ndarray, np.ndarray]:
        """Origins (P, d) and rotations (P, d, d) of a layout's frames in :attr:`frame_names` order."""
        origins, rotations, _ = _frame_arrays(frames, self.frame_names, self.kinds.dim, label)
        return origins, rotations

    def frame_mixture(self, frame: str | int) -> Mixture:
        """The mixture as frame ``frame`` sees it (its own coordinates), e.g. to plot what it learned."""
        j = self.frame_names.index(frame) if isinstance(frame, str) else int(frame)
        return Mixture(self.weights, self.means[:, j], self.covariances[:, j], self.columns, self.info)

    def transformed(self, frames) -> list[Mixture]:
        """Every frame's mixture mapped to world coordinates for a layout (``mᵢⱼ``, ``Sᵢⱼ``), one per frame."""
        A, b = self.kinds.transforms(*self.layout_arrays(frames))  # (P, D, D), (P, D)
        means = (A @ self.means[..., None])[..., 0] + b
        covs = A @ self.covariances @ A.swapaxes(-1, -2)
        return [Mixture(self.weights, means[:, j], covs[:, j], self.columns, self.info) for j in range(self.n_frames)]

    def mixture_for(self, frames, invariant: str = "product") -> Mixture:
        """The product of the frames' Gaussians for a layout: one world-frame :class:`Mixture`.

        Parameters
        ----------
        frames : mapping name -> (origin, rotation), or sequence of pairs in :attr:`frame_names` order
            The layout's frames; names the model does not use are ignored.
        invariant : {"product", "marginal"}
            ``"product"``: the frames' Gaussians multiplied over every column, the tutorial's product.
            ``"marginal"``: each component keeps its fitted marginal over the invariant columns (time) and
            takes the product of the frames' conditionals given them (module docstring).

        Returns
        -------
        Mixture
            Over :attr:`columns`, with ``info`` of the model (its ``duration`` drives the time-driven policy).
        """
        if invariant not in INVARIANT_MODES:
            raise TPGMMError(f"invariant must be one of {INVARIANT_MODES}, got {invariant!r}")
        A, b = self.kinds.transforms(*self.layout_arrays(frames))
        # Sᵢⱼ⁻¹ = Aⱼ Σᵢⱼ⁻¹ Aⱼᵀ (A orthonormal); Sᵢⱼ⁻¹ mᵢⱼ = Aⱼ Σᵢⱼ⁻¹ μᵢⱼ + Sᵢⱼ⁻¹ bⱼ
        prec = A @ self._precisions @ A.swapaxes(-1, -2)  # (K, P, D, D), broadcast over K
        eta = (A @ self._prec_means[..., None] + prec @ b[:, :, None])[..., 0]
        lam, eta = prec.sum(axis=1), eta.sum(axis=1)
        lam = 0.5 * (lam + lam.swapaxes(-1, -2))
        u = self._u
        if invariant == "marginal" and self.n_frames > 1 and u.size:
            mean, cov = self._keep_invariant_marginal(lam, eta)
        else:
            cov = np.linalg.inv(lam)
            mean = np.einsum("kij,kj->ki", cov, eta)
        cov = 0.5 * (cov + cov.swapaxes(-1, -2))
        info = dict(self.info, frames=list(self.frame_names), invariant=invariant)
        return Mixture(self.weights, mean, cov, self.columns, info)

    def _keep_invariant_marginal(self, lam: np.ndarray, eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean (K, D) and covariance (K, D, D) of ``N(u; μᵤ, Σᵤᵤ) · Πⱼ Nⱼ(ξ | u)`` from the product's
        information form (Λ, η).

        Conditioning the product on u gives the product of the frames' conditionals exactly (factors in u alone
        cancel): precision Λ_ξξ and mean ``c + B (u − μᵤ)`` with ``B = −Λ_ξξ⁻¹ Λ_ξu``,
        ``c = Λ_ξξ⁻¹ (η_ξ − Λ_ξu μᵤ)``. Joined to the invariant marginal as fitted, the component keeps its place
        in time; the plain product's marginal over u would be pulled toward where the frames agree.
        """
        u = self._u
        s = np.array([i for i in range(self.n_features) if i not in set(u.tolist())], dtype=int)
        l_ss = lam[:, s[:, None], s[None, :]]
        l_su = lam[:, s[:, None], u[None, :]]
        cond_cov = np.linalg.inv(l_ss)
        B = -cond_cov @ l_su  # (K, |s|, |u|)
        c = np.einsum("kij,kj->ki", cond_cov, eta[:, s] - np.einsum("kij,kj->ki", l_su, self._u_mean))
        mean = np.empty_like(eta)
        mean[:, u], mean[:, s] = self._u_mean, c
        cov = np.empty_like(lam)
        s_uu = self._u_cov
        s_su = B @ s_uu
        cov[:, u[:, None], u[None, :]] = s_uu
        cov[:, s[:, None], u[None, :]] = s_su
        cov[:, u[:, None], s[None, :]] = s_su.swapaxes(-1, -2)
        cov[:, s[:, None], s[None, :]] = cond_cov + s_su @ B.swapaxes(-1, -2)
        return mean, cov

    def gmr(self, frames, inputs="t", outputs=None) -> GMR:
        """GMR on the layout's product mixture: time-driven by default, or e.g.
        ``gmr(frames, ("goal_delta", "obstacle_distance"), "velocity")`` for the state-driven policy."""
        return GMR(self.mixture_for(frames), inputs, outputs)

    def select_frames(self, names: Sequence[str]) -> TaskParameterizedMixture:
        """The model restricted to some of its frames (their blocks as fitted; refit to learn without the rest)."""
        idx = [self.frame_names.index(n) for n in names]
        return TaskParameterizedMixture(
            self.weights,
            self.means[:, idx],
            self.covariances[:, idx],
            self.columns,
            [self.frame_names[j] for j in idx],
            points=self._groups(self.kinds.points),
            vectors=self._groups(self.kinds.vectors),
            info=self.info,
        )

    # ------------------------------------------------------------------------------------------ densities
    def _log_joint(self, Y: np.ndarray) -> np.ndarray:
        """log πᵢ + Σⱼ log N(ξ⁽ʲ⁾; μᵢⱼ, Σᵢⱼ) for frame views Y (N, P, D): (N, K)."""
        out = _gauss_logpdf(Y, self.means, self._chol).sum(axis=1).T
        return out + np.log(np.maximum(self.weights, 1e-300))

    def log_likelihood(self, Y: np.ndarray) -> np.ndarray:
        """Per-row log density (N,) of frame views Y (N, P, D) (see :func:`to_frames`)."""
        return logsumexp(self._log_joint(np.asarray(Y, dtype=float)), axis=1)

    # ------------------------------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> os.PathLike:
        """Write the model to ``path`` (``.npz``, schema ``lfd.tpmixture/1``) atomically."""
        meta = {
            "info": self.info,
            "points": self._groups(self.kinds.points),
            "vectors": self._groups(self.kinds.vectors),
        }
        return atomic_write_npz(
            path,
            TPMIXTURE_SCHEMA,
            {
                "weights": self.weights,
                "means": self.means,
                "covariances": self.covariances,
                "columns": np.array(self.columns, dtype=str),
                "frame_names": np.array(self.frame_names, dtype=str),
            },
            meta,
        )

    @classmethod
    def load(cls, path: str | os.PathLike) -> TaskParameterizedMixture:
        """Read a model written by :meth:`save`; raises :class:`lfd.io.LfdFileError` for anything else."""
        arrays, meta = read_npz(path, TPMIXTURE_SCHEMA)
        for key in ("weights", "means", "covariances", "columns", "frame_names"):
            if key not in arrays:
                raise LfdFileError(f"{path}: missing field {key!r}")
        for key in ("weights", "means", "covariances"):
            if not np.issubdtype(arrays[key].dtype, np.number):
                raise LfdFileError(f"{path}: field {key!r} is not numeric (dtype {arrays[key].dtype})")
        for key in ("points", "vectors"):
            groups = meta.get(key)
            if not isinstance(groups, list) or not all(
                isinstance(g, list) and all(isinstance(c, str) for c in g) for g in groups
            ):
                raise LfdFileError(f"{path}: field {key!r} must be a list of column-name lists, got {groups!r}")
        try:
            return cls(
                arrays["weights"],
                arrays["means"],
                arrays["covariances"],
                [str(c) for c in np.atleast_1d(arrays["columns"])],
                [str(f) for f in np.atleast_1d(arrays["frame_names"])],
                points=meta["points"],
                vectors=meta["vectors"],
                info=meta.get("info", {}),
            )
        except GMMError as exc:
            raise LfdFileError(f"{path}: {exc}") from None


# --------------------------------------------------------------------------------------------- EM
def _demo_layout_arrays(frames, n_demos: int, names, dim: int) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """Per-demo frames -> origins (n_demos, P, d), rotations (n_demos, P, d, d), frame names."""
    frames = list(frames)
    if len(frames) != n_demos:
        raise TPGMMError(f"frames are given for {len(frames)} demos, the data has {n_demos}")
    if names is None:
        first = frames[0]
        if not isinstance(first, Mapping):
            raise TPGMMError("frame_names are needed when the frames are not given as name -> pair mappings")
        names = tuple(first)
    origins, rotations = [], []
    for i, f in enumerate(frames):
        o, r, names = _frame_arrays(f, names, dim, f"demo {i}")
        origins.append(o)
        rotations.append(r)
    return np.array(origins), np.array(rotations), names


class TPGMMEstimator:
    """EM fit of a task-parameterised GMM in all frames at once, scikit-learn style.

    Parameters
    ----------
    n_components : int
        K >= 1.
    reg_covar : float
        Added to every frame covariance's diagonal [units of the data squared].
    tol : float
        EM stops when the mean log-likelihood per row changes by less than this.
    max_iter : int
    kbins_refine : int
        Lloyd steps on the k-bins start (:func:`lfd.models.gmm.refine_assignments`), on all frame views.

    Attributes
    ----------
    model_ : TaskParameterizedMixture
    log_likelihood_history_ : ndarray (n_iter_,)
        Mean log-likelihood per row of the parameters entering every iteration; non-decreasing.
    log_likelihood_ : float
    n_iter_ : int
    converged_ : bool
    """

    def __init__(
        self,
        n_components: int = 6,
        *,
        reg_covar: float = 1e-6,
        tol: float = 1e-3,
        max_iter: int = 100,
        kbins_refine: int = 5,
    ):
        self.n_components = n_components
        self.reg_covar = reg_covar
        self.tol = tol
        self.max_iter = max_iter
        self.kbins_refine = kbins_refine

    def _validate_params(self) -> None:
        for name in ("n_components", "max_iter"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise TPGMMError(f"{name} must be an integer >= 1, got {v!r}")
        if not (self.reg_covar >= 0 and np.isfinite(self.reg_covar)):
            raise TPGMMError(f"reg_covar must be a finite number >= 0, got {self.reg_covar!r}")
        if not (self.tol >= 0):
            raise TPGMMError(f"tol must be >= 0, got {self.tol!r}")
        r = self.kbins_refine
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 0:
            raise TPGMMError(f"kbins_refine must be an integer >= 0, got {r!r}")

    @single_threaded
    def fit(
        self,
        data,
        frames=None,
        *,
        demo_index=None,
        columns: Sequence[str] | None = None,
        frame_names: Sequence[str] | None = None,
        points=None,
        vectors=None,
        info: dict | None = None,
        variables: Sequence[str] = ("t", "position", "velocity"),
    ) -> TPGMMEstimator:
        """Fit to world-frame rows and the frames of each row's demonstration, or to demonstrations.

        Parameters
        ----------
        data : DataMatrix, ndarray (N, D) with ``demo_index`` and ``columns``, or demonstrations
            Demonstrations (a sequence of :class:`lfd.data.Demonstration`, a ``RawDemos`` or ``ProcessedDemos``
            set; preprocessed ones, e.g. by :func:`lfd.pipeline.preprocess`, as raw ones keep their idle ends)
            become the rows of ``variables`` (:func:`lfd.data.matrix.build_data_matrix`, each demo on its own
            time axis), and their frames default to the ones each carries (:func:`demo_frames`, recorded by
            ``lfd demos --task FAMILY --layouts N``).
        frames : sequence over demos of (mapping name -> (origin, rotation)) or of pair sequences
            Demo k's layout frames (constant over the demo); None with demonstrations that carry them.
        frame_names : sequence of str, optional
            Which frames to use, in order; default every frame of the first demo's mapping.
        points, vectors : optional
            Column groups (:func:`column_kinds`).
        variables : sequence of str
            With demonstrations: the data matrix's variables.

        Returns
        -------
        self
        """
        self._validate_params()
        if is_demonstrations(data):
            given = [data] if isinstance(data, Demonstration) else list(data)
            if frames is None:
                frames = [demo_frames(d) for d in given]
            data = build_data_matrix(given, tuple(variables), equal_length=False)
        if frames is None:
            raise TPGMMError("frames must be given for data rows (only demonstrations carry their own)")
        if isinstance(data, DataMatrix):
            demo_index = data.demo_index if demo_index is None else demo_index
            columns = data.columns if columns is None else columns
            X = data.X
        else:
            X = data
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] < 1:
            raise TPGMMError(f"data must be a 2-D array (n_samples, n_features), got shape {X.shape}")
        n, d = X.shape
        if columns is None or len(columns) != d:
            raise TPGMMError(f"columns must name the {d} data columns, got {columns!r}")
        columns = tuple(columns)
        if not np.all(np.isfinite(X)):
            row, col = np.argwhere(~np.isfinite(X))[0]
            raise TPGMMError(f"data row {row} has a non-finite value ({X[row, col]}) in {columns[col]!r}")
        demo_index = np.zeros(n, dtype=int) if demo_index is None else np.asarray(demo_index)
        if demo_index.shape != (n,):
            raise TPGMMError(f"demo_index must have shape ({n},), got {demo_index.shape}")
        demos, inv = np.unique(demo_index, return_inverse=True)
        kinds = column_kinds(columns, points, vectors)
        origins, rotations, names = _demo_layout_arrays(frames, len(demos), frame_names, kinds.dim)
        k = int(self.n_components)
        if n < max(k, 2):
            raise TPGMMError(f"{n} data rows are fewer than needed for {k} components (at least {max(k, 2)})")
        Y = to_frames(X, kinds, origins[inv], rotations[inv])  # (N, P, D)
        P = Y.shape[1]
        time_col = columns.index("t") if "t" in columns else None
        resp = kbins_responsibilities(X, k, demo_index, time_col)
        empty = np.flatnonzero(resp.sum(axis=0) == 0)
        if empty.size:
            raise TPGMMError(
                f"k-bins initialisation: time bin(s) {empty.tolist()} hold no rows; too few samples "
                f"per demo for {k} components"
            )
        resp = refine_assignments(Y.reshape(n, P * d), resp, int(self.kbins_refine))
        points = [[columns[i] for i in g] for g in kinds.points]
        vectors = [[columns[i] for i in g] for g in kinds.vectors]

        # EM runs on the frame views centred on their means (shifted back at the end): the log-densities are
        # then one product of fixed per-row features with per-model coefficients, and stay precise.
        centre = Y.mean(axis=0)  # (P, D)
        flat = (Y - centre).reshape(n, P * d)
        features = _quadratic_features(flat, P)

        def m_step(r):
            nk = r.sum(axis=0) + 10 * np.finfo(float).eps
            means = (r.T @ flat) / nk[:, None]  # (K, P·D)
            covs = np.empty((k, P, d, d))
            for i in range(k):  # K is small; each product is batched over the frames
                diff = (flat - means[i]).reshape(n, P, d).transpose(1, 0, 2)  # (P, N, D)
                covs[i] = diff.swapaxes(1, 2) @ (diff * r[None, :, i : i + 1]) / nk[i]
            covs[:, :, np.arange(d), np.arange(d)] += self.reg_covar
            return nk / nk.sum(), means.reshape(k, P, d), covs

        params = m_step(resp)
        history = []
        converged = False
        for _ in range(int(self.max_iter)):
            lj = features @ _quadratic_coefficients(*params).T
            ll = logsumexp(lj, axis=1, keepdims=True)
            history.append(float(ll.mean()))
            if len(history) > 1 and abs(history[-1] - history[-2]) < self.tol:
                converged = True
                break
            params = m_step(np.exp(lj - ll))
        weights, means, covs = params
        model = TaskParameterizedMixture(weights, means + centre, covs, columns, names, points=points, vectors=vectors)
        info = dict(info or {})
        info.update(
            reg_covar=float(self.reg_covar),
            tol=float(self.tol),
            n_iter=len(history),
            converged=converged,
            frame_names=list(names),
        )
        ll = model.log_likelihood(Y)
        self.log_likelihood_ = float(ll.mean())
        info.update(log_likelihood=self.log_likelihood_)
        model.info = info
        self.model_ = model
        self.log_likelihood_history_ = np.array(history)
        self.n_iter_ = len(history)
        self.converged_ = converged
        return self


# --------------------------------------------------------------------------------------------- demos
def demo_frames(demo) -> dict[str, Frame]:
    """The layout frames a demonstration (:class:`lfd.data.Demonstration`) carries in ``demo.meta["frames"]`` (see
    :mod:`lfd.world.families`)."""
    stored = demo.meta.get("frames")
    if not isinstance(stored, Mapping) or not stored:
        raise TPGMMError(
            f"demo (seed {demo.meta.get('seed', '?')}) carries no layout frames in meta['frames']; "
            f"record it with a map family (lfd demos --task FAMILY --layouts N)"
        )
    return {str(name): as_frame(value, label=f"demo frame {name!r}") for name, value in stored.items()}


def heldout_rmse(model: TaskParameterizedMixture, data: DataMatrix, frames, target=("position",)) -> float:
    """RMS distance [m] between the time-GMR mean of ``target`` in each demo's own layout and the demo."""
    t_idx, y_idx = data.index("t"), data.index(target)
    cols = [data.columns[i] for i in y_idx]
    sq, count = 0.0, 0
    for k in range(data.n_demos):
        rows = data.demo(k)
        mean = GMR(model.mixture_for(frames[k]), "t", cols).predict_mean(rows[:, t_idx])
        sq += float(np.sum((mean - rows[:, y_idx]) ** 2))
        count += len(rows)
    return math.sqrt(sq / count)


# --------------------------------------------------------------------------------------------- selection
@dataclass
class TPSelection:
    """Choice of the frames and of K on held-out layouts.

    Attributes
    ----------
    frames : tuple of str
        Frames chosen (greedy forward selection at ``k_frames`` components).
    n_components : int
        K chosen with those frames by the parsimony rule (smallest K within ``tolerance`` of the best).
    frame_steps : list of dict
        Every frame set scored: ``frames``, ``rmse`` (mean over folds [m]), ``rmse_std``.
    k_values : list of int
    k_rmse, k_rmse_std : list of float
        Held-out RMSE [m] against K with the chosen frames.
    folds : list of list
        Layouts held out in each fold.
    """

    frames: tuple
    n_components: int
    k_frames: int
    frame_steps: list
    k_values: list
    k_rmse: list
    k_rmse_std: list
    folds: list
    tolerance: float = 0.02
    candidates: tuple = ()

    def to_dict(self) -> dict:
        out = dict(self.__dict__)
        out["frames"], out["candidates"] = list(self.frames), list(self.candidates)
        return out


@single_threaded
def select_tp_model(
    data: DataMatrix,
    frames: Sequence,
    layouts: Sequence,
    *,
    k_values: Iterable[int] = range(3, 13),
    candidates: Sequence[str] | None = None,
    required: Sequence[str] = (),
    k_frames: int | None = None,
    n_folds: int | None = 5,
    tolerance: float = 0.02,
    max_frames: int | None = None,
    direction: str = "backward",
    target=("position",),
    random_state: int = 0,
    **estimator_kwargs,
) -> TPSelection:
    """Choose which frames to use and K by the time-GMR reconstruction error on held-out layouts.

    Folds hold out whole layouts (every demo of a layout together), so a score says how well the model does on a
    layout it never saw. Frames, at ``k_frames`` components (default the middle of ``k_values``):

    - ``direction="backward"`` (default): start from every candidate and drop, one at a time, the frame whose
      removal lowers the held-out RMSE most, while that lowers it by more than ``tolerance`` (relative). A frame
      stays unless held-out layouts say it hurts: the RMSE averages over the whole path, and a frame that places
      one corner right (the end of a box a route goes around) barely moves it;
    - ``"forward"``: start from ``required`` and add the frame that lowers the RMSE most, while it does so by more
      than ``tolerance`` (at most ``max_frames``).

    K: with those frames, the smallest K whose RMSE is within ``tolerance`` of the best.

    Parameters
    ----------
    data : DataMatrix
    frames : sequence over demos of mapping name -> (origin, rotation)
    layouts : sequence over demos of hashable
        The layout each demo was recorded in.
    candidates : sequence of str, optional
        Frames to choose from; default all of the first demo's.
    """

    layouts = list(layouts)
    if len(layouts) != data.n_demos or len(frames) != data.n_demos:
        raise TPGMMError(f"{data.n_demos} demos but {len(frames)} frame sets and {len(layouts)} layout labels")
    labels = sorted(set(layouts), key=str)
    if len(labels) < 2:
        raise TPGMMError(f"held-out layouts need at least 2 layouts, got {len(labels)}")
    layout_folds = [[labels[i] for i in f] for f in demo_folds(len(labels), n_folds, random_state)]
    candidates = tuple(candidates or tuple(frames[0]))
    required = tuple(required)
    bad = [f for f in required if f not in candidates]
    if bad:
        raise TPGMMError(f"required frame {bad[0]!r} is not among the candidates {candidates}")
    k_values = sorted({int(k) for k in k_values})
    if not k_values or k_values[0] < 1:
        raise TPGMMError(f"k_values must be integers >= 1, got {k_values}")
    k_frames = int(k_frames or k_values[len(k_values) // 2])
    max_frames = len(candidates) if max_frames is None else int(max_frames)

    def score(names, k):
        errs = []
        for held in layout_folds:
            train = [i for i in range(data.n_demos) if layouts[i] not in held]
            test = [i for i in range(data.n_demos) if layouts[i] in held]
            est = TPGMMEstimator(k, **estimator_kwargs).fit(
                data.subset(train), [frames[i] for i in train], frame_names=names
            )
            errs.append(heldout_rmse(est.model_, data.subset(test), [frames[i] for i in test], target))
        return float(np.mean(errs)), float(np.std(errs))

    if direction not in ("forward", "backward"):
        raise TPGMMError(f"direction must be 'forward' or 'backward', got {direction!r}")
    steps = []
    chosen = list(required)
    best = math.inf
    if direction == "backward":
        chosen = list(dict.fromkeys(list(required) + list(candidates)))
        best, std = score(chosen, k_frames)
        steps.append(dict(frames=list(chosen), rmse=best, rmse_std=std))
        while len(chosen) > max(1, len(required)):
            trials = []
            for name in chosen:
                if name not in required:
                    rest = [n for n in chosen if n != name]
                    rmse, std = score(rest, k_frames)
                    steps.append(dict(frames=rest, rmse=rmse, rmse_std=std))
                    trials.append((rmse, name))
            if not trials:
                break
            rmse, name = min(trials)
            if rmse >= best * (1.0 - tolerance):
                break
            chosen.remove(name)
            best = rmse
    elif chosen:
        best, std = score(chosen, k_frames)
        steps.append(dict(frames=list(chosen), rmse=best, rmse_std=std))
    while direction == "forward" and len(chosen) < max_frames:
        trials = []
        for name in candidates:
            if name not in chosen:
                rmse, std = score(chosen + [name], k_frames)
                steps.append(dict(frames=chosen + [name], rmse=rmse, rmse_std=std))
                trials.append((rmse, name))
        if not trials:
            break
        rmse, name = min(trials)
        if chosen and rmse >= best * (1.0 - tolerance):
            break
        chosen.append(name)
        best = rmse
    k_scores = [score(chosen, k) for k in k_values]
    rmse = np.array([s[0] for s in k_scores])
    std = np.array([s[1] for s in k_scores])
    k = apply_rule(rmse, std / math.sqrt(len(layout_folds)), np.array(k_values), "within", tolerance)
    return TPSelection(
        frames=tuple(chosen),
        n_components=int(k),
        k_frames=k_frames,
        frame_steps=steps,
        k_values=list(k_values),
        k_rmse=rmse.tolist(),
        k_rmse_std=std.tolist(),
        folds=[list(map(str, f)) for f in layout_folds],
        tolerance=float(tolerance),
        candidates=candidates,
    )
