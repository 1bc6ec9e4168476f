"""``python -m lfd bench incremental``: one incremental update against a batch refit, measured in the same run.

A model has learnt 20 (then 100) demonstrations of ``lfd.bench.learn.synthetic_data`` (200 samples x 5
dimensions each, K=6); one more demonstration arrives. Ours: ``GMMEstimator.partial_fit`` on that demonstration
alone (each update method); peer: ``GMMEstimator.fit`` on all 21 (101) demonstrations, which is what a model
without statistics has to do. Target: the default "em" update at least 10x faster at 20 demonstrations, and the
ratio growing with the number learnt (the update's cost does not grow with it, the refit's does).
"""

from __future__ import annotations

import copy

from threadpoolctl import threadpool_limits

from lfd.bench.learn import format_table, paired, synthetic_data
from lfd.models.gmm import GMMEstimator

__all__ = ["run", "format_table"]

COLUMNS = ("t", "x", "y", "vx", "vy")


def _rows(n_learnt: int, quick: bool) -> list[dict]:
    X, demo_index = synthetic_data(n_demos=n_learnt + 1, seed=n_learnt)
    old, new = demo_index < n_learnt, demo_index == n_learnt
    learnt = GMMEstimator(6).fit(X[old], demo_index[old], columns=COLUMNS)
    rep = 2 if quick else 5
    rows = []
    for method in ("em", "direct", "generative"):

        def update():
            est = copy.copy(learnt)
            est.partial_fit(X[new], method=method, novelty=False, merge=False)
            return est

        def refit():
            return GMMEstimator(6).fit(X, demo_index, columns=COLUMNS)

        t_update, t_refit = paired(update, refit, 1, 1, rep)
        updated, batch = update().mixture_, refit().mixture_
        ll_update, ll_batch = updated.score(X), batch.score(X)
        rows.append(
            dict(
                benchmark=f"add 1 demo to {n_learnt} learnt, K=6, {method}",
                ours=f"partial_fit {method}",
                ours_s=t_update,
                peer="fit on all",
                peer_s=t_refit,
                target=10.0 if method == "em" and n_learnt == 20 else None,
                note=f"mean log-lik on all rows {ll_update:.3f} vs {ll_batch:.3f}; "
                f"{updated.summary.n_groups} summary cells",
            )
        )
    return rows


def run(quick: bool = False) -> list[dict]:
    """Rows like :func:`lfd.bench.learn.run`; the "em" ratio at 100 learnt must exceed the one at 20."""

    with threadpool_limits(limits=1):
        rows = _rows(20, quick) + _rows(100, quick)
    for row in rows:
        row["ratio"] = row["peer_s"] / row["ours_s"]
    at_20, at_100 = (next(r for r in rows if r["benchmark"] == f"add 1 demo to {n} learnt, K=6, em") for n in (20, 100))
    at_100["target"] = at_20["ratio"]  # growing with the number learnt
    for row in rows:
        row["met"] = None if row["target"] is None else bool(row["ratio"] >= row["target"])
    return rows
