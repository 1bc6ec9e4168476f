"""What notebook 10 runs: a model grown one demonstration at a time against batch refits, and a map change.

Growth
    Every demonstration is preprocessed onto one time base, the duration of the first one (an update puts new
    demonstrations onto the model's stored duration, and held-out log-likelihoods only compare on one time
    axis). In each order, the first demonstration is fitted with K components and the others are added one at
    a time (:func:`lfd.pipeline.stages.update`, no new components and no merging, so that K stays the batch fit's);
    after every step the batch fit of the same demonstrations with the same K is the reference. Both are scored
    on the held-out demonstrations: mean log-likelihood per row [nats], position RMSE of the time-driven GMR
    mean [m], and, for the first order, closed-loop success from new starts.
Map change
    :func:`moved_box` moves one box of the map; demonstrations recorded on the new map are added to the model of
    the old one, one at a time, with each forgetting factor; after every update the closed-loop success on the
    new map and on the old one (same starts throughout). Notebook 10 forgets ``on_novelty``, 0.001 at the updates
    that bring a poorly explained demo: the old map is forgotten when the change shows, and the new demos keep
    equal weights (the factors tried before: ``docs/notes/incremental-learning.md``).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from lfd import pipeline
from lfd.data.matrix import build_data_matrix, independent_columns
from lfd.data.preprocess import DEFAULT_VARIABLES
from lfd.models.gmm import GMMEstimator
from lfd.models.gmr import GMR
from lfd.world.maps import Box, Map, MapError

__all__ = [
    "moved_box",
    "scored_columns",
    "heldout_scores",
    "Growth",
    "grow",
    "MapChange",
    "map_change",
    "success_rate",
    "forgetting_key",
]


def moved_box(map: Map, shift: Sequence[float], index: int = 0, name: str | None = None) -> Map:
    """``map`` with obstacle ``index`` moved by ``shift`` (dx, dy) [m], clipped to the arena.

    Raises
    ------
    MapError
        No such obstacle, or the moved box covers the goal or the start region (grown by the robot radius).
    """
    if not 0 <= index < len(map.boxes):
        raise MapError(f"{map.name}: no obstacle {index} to move (the map has {len(map.boxes)})")
    dx, dy = (float(v) for v in shift)
    b = map.boxes[index]
    w, h = map.arena_size
    moved = Box(max(b.xmin + dx, 0.0), min(b.xmax + dx, w), max(b.ymin + dy, 0.0), min(b.ymax + dy, h), b.height)
    if moved.xmax <= moved.xmin or moved.ymax <= moved.ymin:
        raise MapError(f"{map.name}: obstacle {index} moved by {list(shift)} m leaves the arena")
    boxes = tuple(moved if i == index else box for i, box in enumerate(map.boxes))
    out = dataclasses.replace(map, name=name or f"{map.name}_moved", boxes=boxes)
    r = map.robot.radius
    if not out.is_free(map.goal, r)[0]:
        raise MapError(f"{map.name}: obstacle {index} moved by {list(shift)} m covers the goal")
    sr = map.start_region
    if moved.xmin - r < sr.xmax and sr.xmin < moved.xmax + r and moved.ymin - r < sr.ymax and sr.ymin < moved.ymax + r:
        raise MapError(f"{map.name}: obstacle {index} moved by {list(shift)} m overlaps the start region")
    return out


def scored_columns(held) -> list[str]:
    """The columns the held-out log-likelihood is taken over: those of ``held`` (a DataMatrix) that are not an
    exact affine function of the ones before them (:func:`lfd.data.matrix.independent_columns`: the goal delta,
    which is the goal minus the position, drops out)."""
    return [held.columns[i] for i in independent_columns(held.X)]


def heldout_scores(mixture, held, columns: Sequence[str] | None = None) -> tuple[float, float]:
    """Mean log-likelihood per row [nats] of the mixture's marginal over ``columns`` (default
    :func:`scored_columns`), and position RMSE [m] of the time-driven GMR mean, on ``held`` (a DataMatrix on the
    model's columns and time base).

    Scoring the full matrix would count, for each exactly repeated direction, the density the covariance
    regularisation alone gives it (several nats per row); the marginal over independent columns is the density
    of what the data actually vary in."""

    t, pos = held.index("t"), held.index("position")
    mean = GMR(mixture, t, pos).predict_mean(held.X[:, t])
    names = scored_columns(held) if columns is None else list(columns)
    loglik = mixture.marginal(names).score(held.X[:, held.index(names)])
    return float(loglik), float(np.sqrt(np.mean(np.sum((mean - held.X[:, pos]) ** 2, axis=1))))


def success_rate(map: Map, mixture, n_starts: int, seed: int) -> float:
    """Closed-loop success rate of the time-driven policy from ``n_starts`` starts of the demo region (the same
    starts for every model of a run: :func:`lfd.pipeline.stages.start_seed`)."""
    return float(success_rates(map, [mixture], n_starts, seed)[0])


def success_rates(map: Map, mixtures: Sequence, n_starts: int, seed: int) -> np.ndarray:
    """:func:`success_rate` of each of ``mixtures`` (n,), all in one simulation (each the rate it has alone)."""
    results = pipeline.closed_loop_models(
        map, list(mixtures), [("static", "demo", n_starts)], seed=seed, allow_other_map=True
    )
    return np.array([r["static", "demo"][0]["success_rate"] for r in results], dtype=float)


@dataclass
class Growth:
    """Result of :func:`grow`; steps are 1 .. n demonstrations.

    Attributes
    ----------
    orders : list of list of int
        The order of the demonstrations in each run (the first is the recorded order).
    loglik, rmse : ndarray, shape (n_orders, n)
        Held-out scores of the grown model after each step.
    batch_loglik, batch_rmse : ndarray, shape (n,)
        Those of the batch fit of the first-order's first k demonstrations.
    n_components : ndarray of int, shape (n_orders, n)
    success, batch_success : ndarray, shape (n,)
        Closed-loop success after each step (first order; NaN when not measured).
    update_seconds : ndarray, shape (n_orders, n - 1)
        Wall time of each update; ``refit_seconds`` (n - 1,) that of the batch fits on 2 .. n demos.
    models, batch_models : list of Mixture
        After each step (first order).
    duration : float
        The time base [s].
    scored_columns : list of str
        The columns the log-likelihoods are over (:func:`scored_columns`).
    """

    orders: list
    loglik: np.ndarray
    rmse: np.ndarray
    batch_loglik: np.ndarray
    batch_rmse: np.ndarray
    n_components: np.ndarray
    success: np.ndarray
    batch_success: np.ndarray
    update_seconds: np.ndarray
    refit_seconds: np.ndarray
    models: list = field(default_factory=list)
    batch_models: list = field(default_factory=list)
    duration: float = float("nan")
    scored_columns: list = field(default_factory=list)

    @property
    def n_demos(self) -> np.ndarray:
        return np.arange(1, self.loglik.shape[1] + 1)

    def final(self) -> dict:
        """The end of the growth against the batch fit: the differences grown - batch of the held-out
        log-likelihood [nats per row, over ``scored_columns``] and those relative to |batch|, the relative
        differences of the GMR error per order, their spread over orders, and the times. A relative
        log-likelihood depends on the data's units (a density in 1/m^D); the difference in nats does not."""
        delta_ll = self.loglik[:, -1] - self.batch_loglik[-1]
        rel_ll = delta_ll / abs(self.batch_loglik[-1])
        rel_rmse = (self.rmse[:, -1] - self.batch_rmse[-1]) / self.batch_rmse[-1]
        return {
            "loglik_columns": list(self.scored_columns),
            "loglik_delta": delta_ll.tolist(),
            "loglik_delta_max": float(np.abs(delta_ll).max()),
            "loglik_rel": rel_ll.tolist(),
            "rmse_rel": rel_rmse.tolist(),
            "loglik_rel_max": float(np.abs(rel_ll).max()),
            "rmse_rel_max": float(np.abs(rel_rmse).max()),
            "order_spread_loglik": float(np.ptp(self.loglik[:, -1]) / abs(self.batch_loglik[-1])),
            "order_spread_rmse": float(np.ptp(self.rmse[:, -1]) / self.batch_rmse[-1]),
            "loglik": float(self.loglik[0, -1]),
            "batch_loglik": float(self.batch_loglik[-1]),
            "rmse": float(self.rmse[0, -1]),
            "batch_rmse": float(self.batch_rmse[-1]),
            "success": float(self.success[-1]),
            "batch_success": float(self.batch_success[-1]),
            "update_seconds_mean": float(self.update_seconds.mean()) if self.update_seconds.size else None,
            "refit_seconds_last": float(self.refit_seconds[-1]) if self.refit_seconds.size else None,
        }


def grow(
    train: Sequence,
    heldout: Sequence,
    map: Map,
    *,
    n_components: int,
    n_orders: int = 1,
    n_samples: int = pipeline.default("n_samples"),
    filter: str = pipeline.default("filter"),
    variables: Sequence[str] = tuple(DEFAULT_VARIABLES),
    update_method: str = pipeline.default("update_method"),
    forgetting: float = pipeline.default("forgetting"),
    seed: int = pipeline.default("seed"),
    n_starts: int = 0,
) -> Growth:
    """Grow models one demonstration at a time in ``n_orders`` orders and refit in batch after every step.

    Parameters
    ----------
    train, heldout : sequence of lfd.data.Demonstration
        Raw demonstrations: the ones added, and the ones scored on.
    map : Map
        Where the closed-loop success is measured (``n_starts`` starts per step, 0: not measured).
    n_components : int
        K of every model.
    n_orders : int
        Orders compared: the recorded one, then permutations drawn from ``seed``.
    forgetting : float
        Of every update (1 for the comparison with the batch fit, which forgets nothing).
    """

    train, heldout = list(train), list(heldout)
    duration = float(pipeline.preprocess(train[:1], n_samples=n_samples, filter=filter)[0].meta["duration"])
    processed = pipeline.preprocess(train, n_samples=n_samples, filter=filter, duration=duration)
    held = build_data_matrix(
        pipeline.preprocess(heldout, n_samples=n_samples, filter=filter, duration=duration), list(variables)
    )
    columns = scored_columns(held)
    rng = np.random.default_rng(seed)
    orders = [list(range(len(train)))] + [rng.permutation(len(train)).tolist() for _ in range(n_orders - 1)]
    n = len(train)
    loglik, rmse, ks = np.empty((n_orders, n)), np.empty((n_orders, n)), np.empty((n_orders, n), dtype=int)
    update_seconds = np.empty((n_orders, max(n - 1, 0)))
    models = []
    for o, order in enumerate(orders):
        mixture = None
        for step, i in enumerate(order):
            t0 = time.perf_counter()
            result = pipeline.update(
                [processed[i]],
                mixture,
                n_components=n_components,
                update_method=update_method,
                forgetting=forgetting,
                novelty="off",
                merge="off",
                variables=variables,
                seed=seed,
            )
            if step:
                update_seconds[o, step - 1] = time.perf_counter() - t0
            mixture = result.mixture
            loglik[o, step], rmse[o, step] = heldout_scores(mixture, held, columns)
            ks[o, step] = mixture.n_components
            if o == 0:
                models.append(mixture)
    batch_ll, batch_rmse, refit_seconds, batch_models = np.empty(n), np.empty(n), [], []
    for step in range(n):
        data = build_data_matrix([processed[i] for i in orders[0][: step + 1]], list(variables))
        t0 = time.perf_counter()
        est = GMMEstimator(int(n_components), random_state=seed).fit(data, info=dict(models[step].info))
        if step:
            refit_seconds.append(time.perf_counter() - t0)
        mix = est.mixture_
        mix.info.pop("updates", None)
        batch_models.append(mix)
        batch_ll[step], batch_rmse[step] = heldout_scores(mix, held, columns)
    success = np.full(n, np.nan)
    batch_success = np.full(n, np.nan)
    if n_starts:
        rates = success_rates(map, [*models[:n], *batch_models[:n]], n_starts, seed)
        success[:], batch_success[:] = rates[:n], rates[n:]
    return Growth(
        orders,
        loglik,
        rmse,
        batch_ll,
        batch_rmse,
        ks,
        success,
        batch_success,
        update_seconds,
        np.array(refit_seconds),
        models,
        batch_models,
        duration,
        columns,
    )


@dataclass
class MapChange:
    """Result of :func:`map_change`.

    Attributes
    ----------
    forgetting : list of float
    success_new, success_old : dict of float to ndarray, shape (n_new + 1,)
        Per forgetting factor, the closed-loop success on the new and the old map before any new demonstration
        (the old model) and after each.
    n_components : dict of float to list of int
    models : dict of float to list of Mixture
        The old model, then the model after each update.
    reports : dict of float to list of UpdateReport
    batch_new_success : float
        Success on the new map of a batch fit on the new demonstrations alone (the same K), for reference.
    forget : str
        When the forgetting factors applied ("always" or "on_novelty").
    """

    forgetting: list
    success_new: dict
    success_old: dict
    n_components: dict
    models: dict
    reports: dict
    batch_new_success: float
    forget: str = "always"

    def metrics(self) -> dict:
        out = {
            "forgetting": list(self.forgetting),
            "forget": self.forget,
            "batch_new_success": self.batch_new_success,
            "old_model_success_new": float(self.success_new[self.forgetting[0]][0]),
            "old_model_success_old": float(self.success_old[self.forgetting[0]][0]),
        }
        for lam in self.forgetting:
            key = forgetting_key(lam)
            out[f"success_new_{key}"] = self.success_new[lam].tolist()
            out[f"success_old_{key}"] = self.success_old[lam].tolist()
            out[f"final_success_new_{key}"] = float(self.success_new[lam][-1])
            out[f"final_success_old_{key}"] = float(self.success_old[lam][-1])
            out[f"n_components_{key}"] = list(self.n_components[lam])
            out[f"added_{key}"] = [r.added for r in self.reports[lam]]
        return out


def forgetting_key(factor: float) -> str:
    """How a forgetting factor appears in metric names: 0.1 -> "0_1" (a dot would read as a section)."""
    return f"{factor:g}".replace(".", "_")


def map_change(
    model,
    new_demos: Sequence,
    old_map: Map,
    new_map: Map,
    *,
    forgetting_factors: Sequence[float],
    n_starts: int,
    seed: int = pipeline.default("seed"),
    update_method: str = pipeline.default("update_method"),
    novelty: str = pipeline.default("novelty"),
    merge: str = pipeline.default("merge"),
    forget: str = pipeline.default("forget"),
) -> MapChange:
    """Add ``new_demos`` (raw, recorded on ``new_map``) to ``model`` one at a time with each forgetting factor,
    and measure the closed-loop success on both maps after each update (``n_starts`` starts each); ``forget``
    says when the factor applies (:func:`lfd.models.incremental.update`)."""

    lams = [float(v) for v in forgetting_factors]
    processed = pipeline.preprocess_onto(model, new_demos)
    success_new, success_old, ks, models, reports = {}, {}, {}, {}, {}
    for lam in lams:
        mixture, k, rep = model, [model.n_components], []
        chain = [model]
        for demo in processed:
            result = pipeline.update(
                [demo],
                mixture,
                update_method=update_method,
                forgetting=lam,
                novelty=novelty,
                merge=merge,
                seed=seed,
                forget=forget,
            )
            mixture = result.mixture
            chain.append(mixture)
            rep.append(result.report)
            k.append(mixture.n_components)
        ks[lam], models[lam], reports[lam] = k, chain, rep
    data = build_data_matrix(processed, list(model.info.get("variables") or DEFAULT_VARIABLES))
    batch = GMMEstimator(model.n_components, random_state=seed).fit(data, info=dict(model.info)).mixture_
    # every model's closed loops on each map in one simulation (each its own rate): the models do not depend on them
    chains = [models[lam][1:] for lam in lams]
    new_rates = success_rates(new_map, [model, *[m for c in chains for m in c], batch], n_starts, seed)
    old_rates = success_rates(old_map, [model, *[m for c in chains for m in c]], n_starts, seed)
    at = 1
    for lam, c in zip(lams, chains):
        success_new[lam] = np.concatenate([new_rates[:1], new_rates[at : at + len(c)]])
        success_old[lam] = np.concatenate([old_rates[:1], old_rates[at : at + len(c)]])
        at += len(c)
    return MapChange(lams, success_new, success_old, ks, models, reports, float(new_rates[-1]), forget)
