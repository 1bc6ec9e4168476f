"""The pipeline's fourth stage: time-driven GMR of a fitted model (notebook 04).

One of the stage modules of :mod:`lfd.pipeline` (see :mod:`lfd.pipeline.stages`), each importing only what its stage
runs."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lfd.data.demos import Demonstration
from lfd.models.gmr import GMR

#: GMR outputs retrieved over time, when the model has them.
RETRIEVED = ("position", "velocity", "goal_delta", "obstacle_distance")


@dataclass
class Retrieval:
    """Time-driven GMR of a model on ``times`` (n,) [s]: ``mean`` (n, d) and ``cov`` (n, d, d) of ``outputs``;
    ``position`` is the slice of x, y in them and ``sigma`` (n,) [m] the position's total standard deviation."""

    gmr: object
    outputs: tuple
    times: np.ndarray
    mean: np.ndarray
    cov: np.ndarray
    position: slice
    sigma: np.ndarray
    duration: float


def retrieve(mixture, *, n_points: int = 200) -> Retrieval:
    """GMR of every retrievable variable of ``mixture`` given time, on ``n_points`` times over ``0 .. T``."""

    variables = mixture.info.get("variables") or []
    outputs = tuple(v for v in RETRIEVED if v in variables)
    gmr = GMR(mixture, "t", list(outputs))
    duration = float(mixture.info["duration"])
    times = np.linspace(0.0, duration, n_points)
    mean, cov = gmr.predict(times[:, None])
    p = gmr.output_slice("position")
    sigma = np.sqrt(np.trace(cov[:, p][:, :, p], axis1=1, axis2=2))
    return Retrieval(gmr, outputs, times, mean, cov, p, sigma, duration)


def retrieval_rmse(retrieval: Retrieval, demos: Sequence[Demonstration]) -> float:
    """Position RMSE [m] of processed ``demos`` against the GMR mean at the same phase (each demo's time scaled to
    the model's ``0 .. T`` axis)."""
    errs = []
    for d in demos:
        phase_t = d["t"] / d["t"][-1] * retrieval.duration
        mu = retrieval.gmr.predict_mean(phase_t[:, None])[:, retrieval.position]
        errs.append(np.sum((mu - np.column_stack([d["x"], d["y"]])) ** 2, axis=1))
    return float(np.sqrt(np.mean(np.concatenate(errs))))
