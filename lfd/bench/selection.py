"""``python -m lfd bench selection``: choosing K as ``lfd fit --components auto`` does, against the
scikit-learn reference, in one run.

The data are what ``make demos`` and ``lfd fit --components auto`` use (:mod:`lfd.pipeline.stages`'s defaults): 10
simulator demonstrations per task (seed 0), 100 samples each, the default variables, K from 2 to 12,
leave-one-demonstration-out folds, the held-out GMR RMSE within 2 % of the best. The default selection fits
every fold (and the full data) from its own k-bins start with :func:`lfd.models.selection.refit`, scikit-learn's
EM step for step vectorised over components; the reference fits every one with :class:`GMMEstimator`
(scikit-learn's ``GaussianMixture``, ``fold_em="sklearn"``: what the selection did before); the option
``warm_start=True`` starts every fold from the full-data fit (faster still, an approximation). All run with BLAS
at one thread, one after the other. Rows give the times (wall and CPU of this process), the speed-ups, the K each
chooses, and how far the held-out RMSE curves are from the reference's.
"""

from __future__ import annotations

import numpy as np

from lfd import pipeline
from lfd.bench.rollout import timed
from lfd.data.matrix import build_data_matrix
from lfd.data.preprocess import DEFAULT_VARIABLES
from lfd.models.selection import select_n_components
from lfd.world.maps import load_map

__all__ = ["run", "format_table"]


def _data(task: str, n_demos: int, n_samples: int):
    train, _ = pipeline.record_demos(load_map(task), n_demos=n_demos, seed=0)
    return build_data_matrix(pipeline.preprocess(train, n_samples=n_samples), DEFAULT_VARIABLES)


def run(quick: bool = False) -> list[dict]:
    """One row per task: ``wall_new``, ``wall_ref``, ``cpu_new``, ``cpu_ref`` [s], ``speedup`` (wall),
    ``cpu_speedup``, ``chosen`` (new, reference), ``flat_diff`` and ``max_diff`` (largest relative difference
    of the held-out RMSE curves past the elbow and anywhere)."""

    k_values = range(2, 9) if quick else range(2, 13)
    rows = []
    for task in ("task1", "task2"):
        data = _data(task, 6 if quick else 10, 100)
        ref, wall_ref, cpu_ref = timed(lambda: select_n_components(data, k_values, fold_em="sklearn"))
        new, wall_new, cpu_new = timed(lambda: select_n_components(data, k_values))
        warm, wall_warm, _ = timed(lambda: select_n_components(data, k_values, warm_start=True))
        rows.append(
            dict(
                task=task,
                n_demos=data.n_demos,
                rows=len(data.X),
                k_values=f"{k_values.start}-{k_values.stop - 1}",
                wall_new=wall_new,
                wall_ref=wall_ref,
                wall_warm=wall_warm,
                cpu_new=cpu_new,
                cpu_ref=cpu_ref,
                speedup=wall_ref / wall_new,
                cpu_speedup=cpu_ref / cpu_new,
                warm_speedup=wall_ref / wall_warm,
                chosen=(new.chosen, ref.chosen, warm.chosen),
                max_diff=float(np.abs(new.heldout_rmse / ref.heldout_rmse - 1).max()),
                warm_diff=float(np.abs(warm.heldout_rmse / ref.heldout_rmse - 1).max()),
            )
        )
    return rows


def format_table(rows: list[dict]) -> str:
    """Plain-text table of :func:`run`'s rows."""
    header = (
        f"{'task':6s} {'demos':>5s} {'rows':>5s} {'K':>5s} {'sklearn [s]':>11s} {'lfd [s]':>8s} "
        f"{'speed-up':>8s} {'CPU':>6s} {'warm [s]':>8s} {'speed-up':>8s} {'K lfd/sklearn/warm':>18s} "
        f"{'RMSE diff lfd':>13s} {'warm':>6s}"
    )
    lines = [header, "-" * len(header)]
    for r in rows:
        lines.append(
            f"{r['task']:6s} {r['n_demos']:5d} {r['rows']:5d} {r['k_values']:>5s} {r['wall_ref']:11.2f} "
            f"{r['wall_new']:8.2f} {r['speedup']:7.2f}x {r['cpu_speedup']:5.2f}x {r['wall_warm']:8.2f} "
            f"{r['warm_speedup']:7.2f}x {'/'.join(str(k) for k in r['chosen']):>18s} "
            f"{r['max_diff']:13.1e} {100 * r['warm_diff']:5.2f}%"
        )
    lines.append(
        "target: >= 3x faster than scikit-learn's EM on every fold, the same K (lfd column; warm is an option)"
    )
    lines.append("(BLAS at one thread: model selection runs single-threaded, see lfd.models.mixture.single_threaded)")
    return "\n".join(lines)
