"""The one ellipse helper: outlines of 2-D Gaussians as points (for rerun line strips and matplotlib lines alike)
and as a matplotlib patch.

numpy only at import: :mod:`lfd.viz.recording` draws its ellipses with it without loading matplotlib.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from lfd.optional import require

if TYPE_CHECKING:
    from matplotlib.patches import Ellipse

__all__ = ["ellipse_outlines", "ellipse"]


def ellipse_outlines(
    means: np.ndarray, covariances: np.ndarray, n_sigma: float = 2.0, n_points: int = 48
) -> np.ndarray:
    """Closed outlines of the ``n_sigma`` ellipses of 2-D Gaussians.

    Parameters
    ----------
    means : ndarray, shape (k, 2)
    covariances : ndarray, shape (k, 2, 2)
        Symmetric positive semi-definite.
    n_sigma : float
        Mahalanobis radius of the outline.
    n_points : int
        Points per outline; the last equals the first.

    Returns
    -------
    ndarray, shape (k, n_points, 2)
    """
    means = np.atleast_2d(np.asarray(means, dtype=float))
    covariances = np.asarray(covariances, dtype=float).reshape(-1, 2, 2)
    if means.shape[1] != 2 or len(means) != len(covariances):
        raise ValueError(f"means (k, 2) and covariances (k, 2, 2) disagree: {means.shape}, {covariances.shape}")
    w, v = np.linalg.eigh(0.5 * (covariances + np.swapaxes(covariances, 1, 2)))
    axes = v * np.sqrt(np.clip(w, 0.0, None))[:, None, :]  # columns scaled by the std devs
    phi = np.linspace(0.0, 2.0 * np.pi, n_points)
    circle = np.stack([np.cos(phi), np.sin(phi)])  # (2, n_points)
    return means[:, None, :] + n_sigma * np.einsum("kij,jn->kni", axes, circle)


def ellipse(mean: np.ndarray, cov: np.ndarray, n_std: float = 2.0, **kwargs) -> Ellipse:
    """The ``n_std``-sigma ellipse of a 2-D Gaussian (mean (2,), cov (2, 2)) as a matplotlib patch."""
    Ellipse = require("matplotlib.patches").Ellipse

    lam, vec = np.linalg.eigh(np.asarray(cov, dtype=float))
    lam = np.maximum(lam, 0.0)
    angle = np.degrees(np.arctan2(vec[1, 1], vec[0, 1]))
    return Ellipse(tuple(mean), 2 * n_std * np.sqrt(lam[1]), 2 * n_std * np.sqrt(lam[0]), angle=angle, **kwargs)
