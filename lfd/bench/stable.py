"""``python -m lfd bench stable``: the stable dynamical systems' fit time and rollout speed against the peers.

On LASA shapes (:mod:`lfd.studies.lasa_benchmark`, the same fits the notebook 08 table uses), in one run:

- fit time per shape (median over the shapes) of SEDS (:class:`lfd.models.stable.StableDS`) and CLF-DM
  (:class:`lfd.models.clf.CLFDM`) against the ``gmr`` package's EM (``GMM.from_samples``, K = 8, no stability)
  and ``movement_primitives``' DMP imitation;
- rollout speed: start-steps per second of integrating 100 starts at once (RK4 for the fields, each rollout's
  ``Reproducer.rollout``), SEDS and CLF-DM against the ``gmr`` package's field and the DMP (which integrates one
  start at a time).

No targets: the peers give no stability guarantee, so these are the price of it, not a race. Every timing is
the minimum over ``repeat`` rounds alternating between the sides, BLAS and OpenMP at one thread for all.
"""

from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

from lfd.bench.learn import format_table
from lfd.optional import require
from lfd.studies.lasa_benchmark import fit_method, lasa_shapes

__all__ = ["run", "format_table"]

SHAPES = ("Angle", "CShape", "GShape", "Sshape", "Worm")
OURS = ("seds", "clf_dm")
PEERS = ("gmr", "dmp")


def _rollout_seconds(rep, starts, dt: float, n_steps: int, repeat: int) -> float:
    """Seconds per start-step of ``rep.rollout``, minimum over ``repeat`` runs."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        rep.rollout(starts, n_steps * dt, dt)
        best = min(best, time.perf_counter() - t0)
    return best / (len(starts) * n_steps)


def run(quick: bool = False) -> list[dict]:
    """Rows as :func:`lfd.bench.learn.run` gives them (``ratio`` = peer time / our time)."""

    # threadpool_limits only reaches libraries already loaded: load the peers' BLAS users first.
    require("gmr")
    require("movement_primitives.dmp")

    shapes = lasa_shapes(SHAPES[:2] if quick else SHAPES)
    repeat = 1 if quick else 3
    n_steps = 20 if quick else 100
    fit_s = {m: [] for m in OURS + PEERS}
    step_s = {m: [] for m in OURS + PEERS}
    with threadpool_limits(limits=1):
        for shape in shapes:
            starts = np.random.default_rng(0).uniform(
                *np.percentile(np.vstack(shape.positions), [0, 100], axis=0), (100, 2)
            )
            dt = 5.0 * shape.dt
            best = dict.fromkeys(OURS + PEERS, np.inf)
            for _ in range(repeat):  # alternating between the methods, minimum per method
                fitted = {m: fit_method(m, shape) for m in OURS + PEERS}
                for m, rep in fitted.items():
                    best[m] = min(best[m], rep.fit_time)
            for m in best:
                fit_s[m].append(best[m])
            for m, rep in fitted.items():
                step_s[m].append(_rollout_seconds(rep, starts, dt, n_steps, repeat))
    rows = []
    for ours in OURS:
        for peer in PEERS:
            rows.append(
                dict(
                    benchmark=f"fit one LASA shape (median of {len(shapes)})",
                    ours=ours,
                    ours_s=float(np.median(fit_s[ours])),
                    peer=peer,
                    peer_s=float(np.median(fit_s[peer])),
                    target=None,
                )
            )
    for ours in OURS:
        for peer in PEERS:
            o, p = float(np.median(step_s[ours])), float(np.median(step_s[peer]))
            rows.append(
                dict(
                    benchmark="rollout, 100 starts, per start-step",
                    ours=ours,
                    ours_s=o,
                    peer=peer,
                    peer_s=p,
                    target=None,
                    note=f"{ours} {1 / o:,.0f} start-steps/s, {peer} {1 / p:,.0f}",
                )
            )
    for row in rows:
        row["ratio"] = row["peer_s"] / row["ours_s"]
        row["met"] = None
        row.setdefault("note", "")
    # the rollout notes repeat per pair: keep each once
    seen = set()
    for row in rows:
        if row["note"] in seen:
            row["note"] = ""
        seen.add(row["note"])
    return rows
