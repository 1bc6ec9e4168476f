"""``python -m lfd bench learn``: GMR and EM speed against their peers, measured in the same run.

- GMR with K=10, one input (t), four outputs (x, y, vx, vy), on a mixture fitted to synthetic demonstrations:
  one query with covariance against ``gmr``'s ``GMM.condition(...).to_mvn()`` (target: at least 30x faster), and
  10,000 queries with covariances against ``gmr``'s means-only ``GMM.predict`` (target: at least 10x faster).
- EM on 10 demos x 200 samples x 5 dimensions (three such data sets, times summed), K=6 and K=10, both sides from
  the same start (the k-bins initialisation, given to scikit-learn as ``weights_init``, ``means_init``,
  ``precisions_init``), same tolerance: our fit (:meth:`GMMEstimator.fit`: the start, EM, the log-likelihood and
  BIC; the statistics and the summary it keeps for ``partial_fit`` are made when first asked for, their cost is
  in the note) against scikit-learn's ``GaussianMixture.fit`` (target: at least 2x faster), each data set's fit
  checked to be scikit-learn's, bit for bit, first; a last row times the EM iterations alone
  (:func:`lfd.models.gmm.em`).

Every timing is the minimum over repeats that alternate between the two sides, with BLAS and OpenMP limited to one
thread for both sides (on a shared 2-core machine a second thread mostly measures contention), in CPU time of this
process (``time.process_time``): both sides are single-threaded, and on a shared machine wall time adds whatever
else runs, more to the side whose calls are longer.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
from scipy.interpolate import make_interp_spline
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits

from lfd.models.gmm import GMMEstimator, em, precisions_init
from lfd.models.gmr import GMR
from lfd.models.mixture import Mixture
from lfd.optional import require

__all__ = ["synthetic_data", "run", "format_table"]


def synthetic_data(n_demos: int = 10, n_samples: int = 200, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Rows [t, x, y, vx, vy] of ``n_demos`` smooth paths from random starts through a gap to a goal.

    Returns
    -------
    X : ndarray, shape (n_demos * n_samples, 5)
        t [s] on a common 0..20 s axis, position [m], velocity [m/s] (the time derivative of the position).
    demo_index : ndarray of int, shape (n_demos * n_samples,)
    """

    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 20.0, n_samples)
    rows, index = [], []
    for k in range(n_demos):
        knots = np.array([[rng.uniform(0.5, 2.5), rng.uniform(2.0, 4.0)], [2.5, 0.5], [3.9, 0.5], [5.0, 3.0]])
        knots[1:3] += rng.uniform(-0.1, 0.1, (2, 2))
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(knots, axis=0), axis=1))])
        path = make_interp_spline(s / s[-1] * 20.0, knots, k=2)
        warp = t + rng.uniform(-0.8, 0.8) * np.sin(np.pi * t / 20.0)  # demo-specific timing
        pos = path(warp) + rng.normal(0.0, 0.002, (n_samples, 2))
        vel = np.gradient(pos, t, axis=0)
        rows.append(np.column_stack([t, pos, vel]))
        index.append(np.full(n_samples, k))
    return np.vstack(rows), np.concatenate(index)


def _seconds(fn, number: int) -> float:
    """CPU time of ``number`` calls [s]."""
    t0 = time.process_time()
    for _ in range(number):
        fn()
    return time.process_time() - t0


def _best(fn, number: int, repeat: int) -> float:
    """Seconds per call: the minimum over ``repeat`` runs of ``number`` calls."""
    return min(_seconds(fn, number) for _ in range(repeat)) / number


def paired(ours, peer, number_ours: int, number_peer: int, repeat: int) -> tuple[float, float]:
    """Seconds per call of both sides, minimum over ``repeat`` rounds that alternate between them, so that a
    change in the machine's load hits both alike."""
    t_ours, t_peer = np.inf, np.inf
    for _ in range(repeat):
        t_ours = min(t_ours, _seconds(ours, number_ours) / number_ours)
        t_peer = min(t_peer, _seconds(peer, number_peer) / number_peer)
    return t_ours, t_peer


def _gmr_rows(quick: bool) -> list[dict]:
    GMM = require("gmr").GMM

    X, demo_index = synthetic_data()
    mix = GMMEstimator(10, init="kbins").fit(X, demo_index, columns=("t", "x", "y", "vx", "vy")).mixture_
    ours = GMR(mix, ["t"], ["x", "y", "vx", "vy"])
    peer = GMM(n_components=mix.n_components, priors=mix.weights, means=mix.means, covariances=mix.covariances)
    rng = np.random.default_rng(1)
    q1 = np.array([7.3])
    qn = rng.uniform(0.0, 20.0, (10_000, 1))
    # Same answers before timing anything.
    m_ours, c_ours = ours.predict_one(q1)
    mvn = peer.condition([0], q1).to_mvn()
    assert np.allclose(m_ours, mvn.mean, atol=1e-9) and np.allclose(c_ours, mvn.covariance, atol=1e-9)
    assert np.allclose(ours.predict(qn)[0], peer.predict([0], qn), atol=1e-9)

    rep = 3 if quick else 7
    n1 = 200 if quick else 2000
    n_peer = max(n1 // 20, 10)
    t_one, t_peer_one = paired(lambda: ours.predict_one(q1), lambda: peer.condition([0], q1).to_mvn(), n1, n_peer, rep)
    t_one_batch_api = _best(lambda: ours.predict(q1), n1, rep)
    nb = 3 if quick else 10
    t_batch, t_peer_batch = paired(lambda: ours.predict(qn), lambda: peer.predict([0], qn), nb, nb, rep)
    t_batch_mean = _best(lambda: ours.predict_mean(qn), nb, rep)
    return [
        dict(
            benchmark="GMR 1 query, K=10, 1 in, 4 out, with cov",
            ours="GMR.predict_one",
            ours_s=t_one,
            peer="gmr GMM.condition().to_mvn()",
            peer_s=t_peer_one,
            target=30.0,
        ),
        dict(
            benchmark="GMR 1 query via batch API",
            ours="GMR.predict (n=1)",
            ours_s=t_one_batch_api,
            peer="gmr GMM.condition().to_mvn()",
            peer_s=t_peer_one,
            target=None,
        ),
        dict(
            benchmark="GMR 10,000 queries, with cov",
            ours="GMR.predict",
            ours_s=t_batch,
            peer="gmr GMM.predict (means only)",
            peer_s=t_peer_batch,
            target=10.0,
        ),
        dict(
            benchmark="GMR 10,000 queries, means only",
            ours="GMR.predict_mean",
            ours_s=t_batch_mean,
            peer="gmr GMM.predict (means only)",
            peer_s=t_peer_batch,
            target=None,
        ),
    ]


def _em_rows(quick: bool) -> list[dict]:
    # Iteration counts depend on the data set as much as on the start, so both sides fit the same three data sets
    # from the same start and the times are summed.
    datasets = [synthetic_data(seed=seed) for seed in (0, 1, 2)]
    rows = []
    rep = 3 if quick else 7
    for k in (6, 10):
        t_ours = t_peer = t_loop = t_loop_peer = t_summary = 0.0
        it_ours, it_peer, ll_ours, ll_peer = [], [], [], []
        for X, demo_index in datasets:
            ours = GMMEstimator(k, init="kbins", reg_covar=1e-6, tol=1e-3, max_iter=100)
            w0, m0, c0 = ours.initial_parameters(X, demo_index, time_column=0)
            p0 = precisions_init(c0)
            peer = GaussianMixture(
                k,
                covariance_type="full",
                reg_covar=1e-6,
                tol=1e-3,
                max_iter=100,
                weights_init=w0,
                means_init=m0,
                precisions_init=p0,
            )

            def fit_peer():
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", ConvergenceWarning)
                    peer.fit(X)

            def loop():
                em(X, w0, m0, precisions=p0, reg_covar=1e-6, tol=1e-3, max_iter=100)

            # The same fit both ways, bit for bit, before timing anything.
            ours.fit(X, demo_index, time_column=0)
            fit_peer()
            mix, ref = ours.mixture_, Mixture(peer.weights_, peer.means_, peer.covariances_)
            assert ours.n_iter_ == peer.n_iter_ and ours.log_likelihood_history_.tolist() == peer.lower_bounds_
            assert all(np.array_equal(getattr(mix, a), getattr(ref, a)) for a in ("weights", "means", "covariances"))
            a, b = paired(lambda: ours.fit(X, demo_index, time_column=0), fit_peer, 1, 1, rep)
            c, e = paired(loop, fit_peer, 1, 1, rep)
            t_ours, t_peer, t_loop, t_loop_peer = t_ours + a, t_peer + b, t_loop + c, t_loop_peer + e

            # the statistics and summary partial_fit and save need, made when first asked for: what they cost then
            def kept():
                mixture = ours.fit(X, demo_index, time_column=0).mixture_
                return mixture.statistics, mixture.summary

            t_summary += _best(kept, 1, rep) - a
            it_ours.append(ours.n_iter_)
            it_peer.append(peer.n_iter_)
            ll_ours.append(ours.log_likelihood_)
            ll_peer.append(peer.score(X))
        rows.append(
            dict(
                benchmark=f"EM K={k}, 3 x (10 demos x 200 x 5), same start",
                ours="GMMEstimator.fit (kbins)",
                ours_s=t_ours,
                peer="sklearn GaussianMixture.fit",
                peer_s=t_peer,
                target=2.0,
                note=f"iterations {it_ours} vs {it_peer}, the same parameters bit for bit; mean log-lik "
                f"{np.round(ll_ours, 6).tolist()} (largest difference {np.abs(np.subtract(ll_ours, ll_peer)).max():.1e}"
                f", the two scores' own rounding); the statistics and data summary for partial_fit, made on first "
                f"use (save, partial_fit), {_fmt_time(max(t_summary, 0.0))} more",
            )
        )
        rows.append(
            dict(
                benchmark=f"  of which the EM iterations, K={k}",
                ours="lfd.models.gmm.em",
                ours_s=t_loop,
                peer="sklearn GaussianMixture.fit",
                peer_s=t_loop_peer,
                target=None,
            )
        )
    return rows


def run(quick: bool = False) -> list[dict]:
    """Run every benchmark; rows with ``benchmark``, ``ours``, ``ours_s``, ``peer``, ``peer_s``, ``ratio``
    (peer time / our time, > 1 means we are faster), ``target`` (minimum ratio or None) and ``met``."""

    # threadpool_limits only reaches libraries already loaded, so load every BLAS user of both sides first.
    require("gmr")

    with threadpool_limits(limits=1):
        rows = _gmr_rows(quick) + _em_rows(quick)
    for row in rows:
        row["ratio"] = row["peer_s"] / row["ours_s"]
        row["met"] = None if row["target"] is None else bool(row["ratio"] >= row["target"])
        row.setdefault("note", "")
    return rows


def _fmt_time(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:.1f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds:.2f} s"


def format_table(rows: list[dict]) -> str:
    """Plain-text table: both sides, the ratio and whether the target is met."""
    header = ("benchmark", "ours", "time", "peer", "peer time", "ratio", "target", "met")
    lines = [header]
    for r in rows:
        target = "-" if r["target"] is None else f">= {r['target']:g}x"
        met = "-" if r["met"] is None else ("yes" if r["met"] else "NO")
        lines.append(
            (
                r["benchmark"],
                r["ours"],
                _fmt_time(r["ours_s"]),
                r["peer"],
                _fmt_time(r["peer_s"]),
                f"{r['ratio']:.1f}x",
                target,
                met,
            )
        )
    widths = [max(len(line[i]) for line in lines) for i in range(len(header))]
    out = ["  ".join(cell.ljust(w) for cell, w in zip(line, widths)).rstrip() for line in lines]
    out.insert(1, "  ".join("-" * w for w in widths))
    notes = [f"  {r['benchmark']}: {r['note']}" for r in rows if r.get("note")]
    if notes:
        out += ["", "notes:"] + notes
    out.append("(CPU time, minimum over repeats alternating between the sides; BLAS and OpenMP at 1 thread for both)")
    return "\n".join(out)
