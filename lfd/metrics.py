"""Comparing trajectories: dynamic time warping, correlation after alignment, tracking errors, path lengths.

The paper's §5.2 compares a control sequence computed at the command rate (20 Hz) with the one recorded at the
sensor rate (10 Hz). The two have different lengths and slightly different timing, so they are aligned by DTW
before their correlation is taken.
"""

from __future__ import annotations

import numpy as np
from numpy._core.umath import clip as _clip_ufunc  # type: ignore[attr-defined]  # (not in numpy's stubs)

__all__ = [
    "dtw",
    "dtw_cost_matrix",
    "warping_path_cost",
    "aligned_correlation",
    "pearson",
    "rmse",
    "path_length",
    "resample_path",
    "path_rmse",
    "swept_error_area",
]


def _as_series(a: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[0] == 0:
        raise ValueError(f"{name} must be a non-empty sequence of shape (n,) or (n, d), got {np.shape(a)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} holds non-finite values")
    return arr


def _local_costs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"sequences differ in dimension: {a.shape[1]} and {b.shape[1]}")
    return np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)


def dtw_cost_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Accumulated DTW cost D (n, m): D[i, j] is the cheapest alignment of a[:i+1] with b[:j+1].

    Classic symmetric steps (i-1, j), (i, j-1), (i-1, j-1), each adding the Euclidean local cost
    ``|a_i - b_j|`` once. One row at a time: with ``m_k = min(D[i-1, k-1], D[i-1, k])`` the in-row recursion
    ``D[i, j] = c[i, j] + min(m_j, D[i, j-1])`` unrolls to ``D[i, j] = C_j + min_{k<=j} (m_k - C_{k-1})`` with
    ``C`` the running sum of the row's local costs, a cumulative minimum that numpy does without a Python loop.
    """
    a = _as_series(a, "a")
    b = _as_series(b, "b")
    c = _local_costs(a, b)
    n, m = c.shape
    D = np.empty((n, m))
    D[0] = np.cumsum(c[0])
    for i in range(1, n):
        prev = D[i - 1]
        mk = prev.copy()
        mk[1:] = np.minimum(prev[:-1], prev[1:])
        C = np.cumsum(c[i])
        C_shift = np.concatenate(([0.0], C[:-1]))
        D[i] = C + np.minimum.accumulate(mk - C_shift)
    return D


def dtw(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray]:
    """Dynamic time warping distance between two sequences, and the warping path.

    Parameters
    ----------
    a : ndarray, shape (n,) or (n, d)
    b : ndarray, shape (m,) or (m, d)
        Sequences sampled at any rates; one-dimensional inputs are treated as d = 1.

    Returns
    -------
    distance : float
        Sum of the Euclidean local costs ``|a_i - b_j|`` along the cheapest warping path (same units as a, b).
    path : ndarray of int, shape (L, 2)
        Index pairs (i, j), from (0, 0) to (n-1, m-1), each step advancing i, j or both by one.
        Ties prefer the diagonal step.
    """
    a = _as_series(a, "a")
    b = _as_series(b, "b")
    D = dtw_cost_matrix(a, b)
    n, m = D.shape
    # Backtracking is at most n + m steps; the cost matrix already holds every decision.
    i, j = n - 1, m - 1
    path = [(i, j)]
    while i > 0 or j > 0:
        if i == 0:
            j -= 1
        elif j == 0:
            i -= 1
        else:
            diag, up, left = D[i - 1, j - 1], D[i - 1, j], D[i, j - 1]
            if diag <= up and diag <= left:
                i, j = i - 1, j - 1
            elif up <= left:
                i -= 1
            else:
                j -= 1
        path.append((i, j))
    return float(D[-1, -1]), np.array(path[::-1], dtype=int)


def warping_path_cost(a: np.ndarray, b: np.ndarray, path: np.ndarray) -> float:
    """Sum of the Euclidean local costs along a given warping path (L, 2)."""
    a = _as_series(a, "a")
    b = _as_series(b, "b")
    path = np.asarray(path, dtype=int)
    return float(np.linalg.norm(a[path[:, 0]] - b[path[:, 1]], axis=1).sum())


def pearson(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson correlation of two equally long 1-D arrays (nan when either is constant)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"pearson needs two 1-D arrays of one length, got {x.shape} and {y.shape}")
    xc, yc = x - x.mean(), y - y.mean()
    denom = np.sqrt((xc**2).sum() * (yc**2).sum())
    return float((xc * yc).sum() / denom) if denom > 0 else float("nan")


def aligned_correlation(a: np.ndarray, b: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Per-column Pearson correlation (d,) of a (n, d) and b (m, d) after alignment by ``path`` (L, 2)."""
    a = _as_series(a, "a")
    b = _as_series(b, "b")
    path = np.asarray(path, dtype=int)
    aa, bb = a[path[:, 0]], b[path[:, 1]]
    return np.array([pearson(aa[:, k], bb[:, k]) for k in range(a.shape[1])])


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    """Root mean squared Euclidean error between two equally shaped arrays (n, d) or (n,)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"rmse needs equal shapes, got {a.shape} and {b.shape}")
    err = (a - b) ** 2
    return float(np.sqrt(err.reshape(len(a), -1).sum(axis=1).mean()))


#: ``np.clip``'s values (NaN kept) by the ufunc it calls behind two layers of Python dispatch, which cost more than
#: the clip itself of the few hundred numbers a command period has: the same loop, called directly (``out=`` too).
clip = _clip_ufunc


def wrap_angle(a):
    """Angles [rad] wrapped to [−π, π)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def path_length(path: np.ndarray) -> float:
    """Length [m] of a polyline (n, 2)."""
    p = np.asarray(path, dtype=float)
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def resample_path(path: np.ndarray, n: int) -> np.ndarray:
    """``n`` points (n, d) equally spaced in arc length along a polyline (m, d)."""
    p = np.asarray(path, dtype=float)
    s = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))))
    if s[-1] == 0:
        return np.repeat(p[:1], n, axis=0)
    u = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(u, s, p[:, k]) for k in range(p.shape[1])])


def path_rmse(path: np.ndarray, reference: np.ndarray, n: int = 200) -> float:
    """RMSE [m] between two paths after resampling both to ``n`` points equally spaced in arc length.

    Arc-length resampling compares shapes regardless of how fast either path was travelled.
    """
    return rmse(resample_path(path, n), resample_path(reference, n))


def _triangle_areas(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Areas of triangles (a, b, c), rows of (n, d) arrays, in any dimension."""
    u, v = b - a, c - a
    uu, vv, uv = np.sum(u * u, axis=1), np.sum(v * v, axis=1), np.sum(u * v, axis=1)
    return 0.5 * np.sqrt(np.maximum(uu * vv - uv * uv, 0.0))


def swept_error_area(reproduction: np.ndarray, demonstration: np.ndarray) -> float:
    """Area swept between two time-aligned paths (n, d): the sum over steps of the quadrilateral
    (r_t, r_{t+1}, x_{t+1}, x_t), as two triangles. A step where the paths cross (a self-intersecting
    quadrilateral) counts the two triangles' area, an upper bound of the area between them, where a signed area
    would cancel; with the benchmark's sampling such steps are a few per crossing."""
    r = np.asarray(reproduction, float)
    x = np.asarray(demonstration, float)
    if r.shape != x.shape or r.ndim != 2 or len(r) < 2:
        raise ValueError(f"swept_error_area needs two paths of one shape (n >= 2, d), got {r.shape}, {x.shape}")
    return float(np.sum(_triangle_areas(r[:-1], r[1:], x[1:]) + _triangle_areas(r[:-1], x[1:], x[:-1])))
