"""The LASA handwriting benchmark: every shape through the channel pipeline, with no Turtlebot vocabulary.

Per shape: the 7 demonstrations (:mod:`lfd.data.sources.lasa`, x, y in mm, t in s) resampled onto one time axis
by the robot's own preprocessing stage (:func:`lfd.data.preprocess.preprocess_demos` with no filter and no idle trim
-- nothing that would move a start point), a GMM on (t, x, y) by EM, and the time-driven GMR of (x, y) given t.
Each demo is compared with the retrieval on its own (common) time axis:

- ``rmse``: root-mean-square position error [mm] (mean over the demos);
- ``swept_area``: swept error area [mm^2] (Khansari-Zadeh & Billard 2014, eq. 14; mean over the demos);
- ``dtw``: dynamic-time-warping distance per point [mm] (mean over the demos).

The state-driven model (velocity given position, :func:`state_gmr`) is the other half of item 6; the notebook
draws its field.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfd.data.preprocess import preprocess_demos
from lfd.data.sources import lasa as source
from lfd.metrics import dtw, swept_error_area
from lfd.models.gmm import GMMEstimator
from lfd.models.gmr import GMR
from lfd.pipeline.parameters import default

__all__ = ["ShapeResult", "learn_shape", "state_gmr", "benchmark", "medians"]


@dataclass
class ShapeResult:
    """One shape: its processed demos, the mixture, the retrieval (mean (n, 2) [mm], cov (n, 2, 2)) and metrics."""

    name: str
    processed: object
    mixture: object
    time: np.ndarray
    mean: np.ndarray
    cov: np.ndarray
    metrics: dict


def learn_shape(
    name_or_demos,
    n_components: int = default("lasa_k"),
    *,
    n_samples: int = default("lasa_samples"),
    seed: int = default("seed"),
) -> ShapeResult:
    """Fit and score one shape (a name in :data:`lfd.data.sources.lasa.SHAPES` or its RawDemos)."""

    demos = source.load_shape(name_or_demos) if isinstance(name_or_demos, str) else name_or_demos
    name = demos.meta.get("shape", "") if not isinstance(name_or_demos, str) else name_or_demos
    processed = preprocess_demos(demos, n_samples=n_samples, filter=None, idle_source=None)
    columns = ("t", "x", "y")
    est = GMMEstimator(n_components, random_state=seed).fit(processed.channels(list(columns)), columns=columns)
    t = processed[0].time
    mean, cov = GMR(est.mixture_, ["t"], ["x", "y"]).predict(t[:, None])
    return ShapeResult(name, processed, est.mixture_, t, mean, cov, score(processed, mean))


def score(processed, mean: np.ndarray) -> dict:
    """The three metrics of a retrieval ``mean`` (n, 2) against every processed demo (means over the demos)."""
    paths = [d.channels(["x", "y"]) for d in processed]
    return {
        "rmse": float(np.mean([np.sqrt(np.mean(np.sum((mean - p) ** 2, axis=1))) for p in paths])),
        "swept_area": float(np.mean([swept_error_area(mean, p) for p in paths])),
        "dtw": float(np.mean([dtw(mean, p)[0] / len(p) for p in paths])),
    }


def state_gmr(result: ShapeResult, n_components: int | None = None, *, seed: int = 0):
    """GMR of velocity (vx, vy) [mm/s] given position (x, y) [mm] on the shape's processed demos."""

    columns = ("x", "y", "vx", "vy")
    est = GMMEstimator(n_components or result.mixture.n_components, random_state=seed)
    est.fit(result.processed.channels(list(columns)), columns=columns)
    return GMR(est.mixture_, ["x", "y"], ["vx", "vy"])


def benchmark(
    shapes=source.SHAPES,
    n_components: int = default("lasa_k"),
    *,
    n_samples: int = default("lasa_samples"),
    seed: int = default("seed"),
):
    """:func:`learn_shape` for every shape; returns the results by name."""
    return {name: learn_shape(name, n_components, n_samples=n_samples, seed=seed) for name in shapes}


def medians(results: dict, shapes=source.SINGLE_PATTERN_SHAPES) -> dict:
    """Median of each metric over ``shapes`` (default the 26 single-pattern ones) present in ``results``."""
    rows = [results[s].metrics for s in shapes if s in results]
    return {k: float(np.median([r[k] for r in rows])) for k in ("rmse", "swept_area", "dtw")} if rows else {}
