"""The LASA handwriting benchmark of state-driven and stable dynamical systems: every method on the same data.

A :class:`Shape` is one pattern: its demonstrations (positions, velocities and times, the target at the origin as
LASA records it). :data:`METHODS` names every learner; each turns a shape into a :class:`Reproducer` that
integrates from any start and (if it is a field over positions) gives the velocity at any position:

``time_gmr``   GMR on time (the paper's model): GMM over ``[t, x, ẋ]``, the reproduction tracks the retrieved path,
               ``ẋ = v̂(t) + k_track (p̂(t) − x)`` (after the last retrieved time the path holds its end);
``state_gmr``  GMR of velocity on position with :mod:`lfd.models.gmr` (today's state-driven policy's model);
``gmr``        the same with the ``gmr`` package (peer);
``seds``       :class:`lfd.models.stable.StableDS` with V = |x|² (SEDS, T-RO 2011);
``lpv``        :class:`lfd.models.stable.StableDS` with a learned V = xᵀPx (P-QLF of LPV-DS);
``clf_dm``     :class:`lfd.models.clf.CLFDM`: ``state_gmr``'s field corrected at run time by a learned
               control-Lyapunov function (CLF-DM, RAS 2014);
``dmp``        ``movement_primitives``' discrete DMP imitating the mean demonstration (peer), restarted from each
               start with the goal at the target.

One integrator for every field: :func:`integrate_field`, plain RK4 at the benchmark's step (5 demonstration
samples), for ``state_gmr``, ``gmr``, ``seds``, ``lpv`` and ``clf_dm`` alike (the time-driven ``time_gmr`` and
``dmp`` follow their own clocks). CLF-DM's projecting integrator (:meth:`lfd.models.clf.CLFDM.integrate`, which
pulls every step back onto a decrease of its Lyapunov function) is a separate row, ``clf_dm_projected``
(:data:`PROJECTED`, :func:`projected`): a discrete-time safeguard, not the learned field's behaviour.

Metrics (:func:`evaluate_shape`) per method and shape, every reproduction integrated from the start for
``horizon`` times the demonstration's duration (:data:`HORIZON`, the same for every method):

- ``position_rmse``: time-aligned position error over the demonstration's duration, mean over demonstrations;
- ``swept_area``: the swept error area (Khansari-Zadeh & Billard), the area between the reproduction and the
  demonstration swept step by step over the demonstration's time stamps (:func:`swept_error_area`), mean over
  demonstrations;
- ``dtw``: DTW distance between reproduction and demonstration per aligned pair, mean over demonstrations;
- ``velocity_rmse``: the method's velocity at the demonstrated positions (and times) against the demonstrated one;
- ``demo_reach``: fraction of demonstration starts whose reproduction ends within ``reach_tolerance`` times the
  shape's extent of the target;
- ``random_reach``: the same for ``n_random`` starts uniform in the workspace (the demonstrations' bounding box
  grown by ``workspace_margin`` of the extent on each side, :func:`workspace_box`);
- ``random_unprojected``: the share of random starts home without any projection (``random_reach`` for every
  row but a projected one); ``pulled_steps``, ``max_pull``: how often and how far (in extents) a projection
  pulled a step back;
- ``demo_time_home``, ``random_time_home``: the latest time, in demonstration durations, at which one of those
  starts entered that ball for good.

CLF-DM's fit is told the evaluation's rule (:data:`REACH_BY_CONSTRUCTION`) and takes one rate λ everywhere, the
closed-form λ_B of :mod:`lfd.models.clf` for the workspace box, the tolerance and the horizon: with it the
projected row's reach is by construction (every start in the box, the demonstration starts among them, inside
the ball by the horizon), while the ``clf_dm`` row integrates the same corrected field by plain RK4 and its reach
is measured. The horizon prices that guarantee: λ_B ∝ 1/horizon, and a large λ speeds the demonstrations' slow
starts up. :data:`HORIZON` is 6 demonstration durations, where CLF-DM's swept area stopped improving when it was
chosen (the horizons compared: ``docs/notes/lasa-benchmark.md``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from lfd import metrics
from lfd.data.sources import lasa
from lfd.data.sources.lasa import MULTI_MODEL_SHAPES
from lfd.metrics import swept_error_area
from lfd.models.clf import CLFDM, box_corners
from lfd.models.gmm import GMMEstimator
from lfd.models.gmr import GMR
from lfd.models.stable import StableDS
from lfd.optional import require

__all__ = [
    "Shape",
    "Reproducer",
    "METHODS",
    "PEER_METHODS",
    "MULTI_PATTERN",
    "fit_method",
    "evaluate_shape",
    "run_benchmark",
    "swept_error_area",
    "integrate_field",
    "projected",
    "projected_name",
    "PROJECTED",
    "summary_table",
    "markdown_table",
    "REFERENCE",
    "lasa_shapes",
    "workspace_box",
    "HORIZON",
    "REACH_TOLERANCE",
    "WORKSPACE_MARGIN",
]

#: The LASA shapes made of several patterns (demonstrations from different starts along different paths).
MULTI_PATTERN = MULTI_MODEL_SHAPES

#: The evaluation's rule, the same for every method and shape: integrate for ``HORIZON`` demonstration durations;
#: a start reaches if it ends within ``REACH_TOLERANCE`` of the extent from the target; random starts are uniform
#: in the demonstrations' bounding box grown by ``WORKSPACE_MARGIN`` of the extent on each side.
HORIZON = 6.0
REACH_TOLERANCE = 0.01
WORKSPACE_MARGIN = 0.1


@dataclass
class Shape:
    """One LASA pattern.

    Attributes
    ----------
    name : str
    positions, velocities : list of ndarray (n_i, d)
        Per demonstration [mm, mm/s in LASA].
    times : list of ndarray (n_i,)
        [s], starting at 0.
    target : ndarray (d,)
        The attractor (the origin in LASA).
    """

    name: str
    positions: list
    velocities: list
    times: list
    target: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @property
    def extent(self) -> float:
        """Largest side of the demonstrations' bounding box."""
        X = np.vstack(self.positions)
        return float(np.ptp(X, axis=0).max())

    @property
    def dt(self) -> float:
        return float(np.median(np.concatenate([np.diff(t) for t in self.times])))

    @property
    def duration(self) -> float:
        return float(max(t[-1] - t[0] for t in self.times))

    def stacked(self) -> tuple[np.ndarray, np.ndarray]:
        return np.vstack(self.positions), np.vstack(self.velocities)

    @classmethod
    def from_demos(cls, name: str, demos, position=("x", "y"), velocity=("vx", "vy"), target=None) -> Shape:
        """A shape from :class:`lfd.data.RawDemos` (any source), channels picked by name."""
        pos = [d.channels(list(position)) for d in demos]
        vel = [d.channels(list(velocity)) for d in demos]
        times = [np.asarray(d.time, float) - float(d.time[0]) for d in demos]
        return cls(name, pos, vel, times, np.zeros(len(position)) if target is None else np.asarray(target, float))


def lasa_shapes(names: Sequence[str] | None = None) -> list[Shape]:
    """LASA shapes (default all 30) through :mod:`lfd.data.sources.lasa`."""

    return [Shape.from_demos(name, lasa.load_shape(name)) for name in (names or lasa.SHAPES)]


@dataclass
class Reproducer:
    """A learned model as the benchmark uses it.

    Attributes
    ----------
    rollout : callable (starts (m, d), duration [s], dt [s]) -> ndarray (n_steps + 1, m, d)
    velocity : callable (positions (n, d), times (n,)) -> velocities (n, d)
    field : callable (positions (n, d)) -> velocities (n, d), or None for a time-driven model
    fit_time : float
        Seconds the fit took.
    model : object
    projecting : bool
        The rollout is a projecting integrator: it returns ``(trajectories, pull)``, with ``pull``
        (n_steps, m) the distance each step's end was moved by the projection (0 where it was not).
    one_rollout : bool
        :func:`evaluate_shape` integrates the demonstrations' and the random starts in one rollout rather than
        two: for a model whose cost is per call, not per start (the gmr package conditions its mixture at every
        call), and whose rows come out bit for bit as in a rollout of their own. Not for lfd's own models, whose
        last bits follow the batch size (BLAS), so that their numbers stay those of two rollouts.
    """

    rollout: Callable
    velocity: Callable
    field: Callable | None
    fit_time: float
    model: object = None
    projecting: bool = False
    one_rollout: bool = False


def integrate_field(f: Callable, starts: np.ndarray, duration: float, dt: float) -> np.ndarray:
    """RK4 trajectories (n_steps + 1, m, d) of ``ẋ = f(x)`` from every start at once; a step that leaves the
    finite numbers (a diverging field) freezes that trajectory where it was last finite."""
    x = np.array(starts, dtype=float)
    n = int(math.ceil(duration / dt))
    out = np.empty((n + 1,) + x.shape)
    out[0] = x
    alive = np.ones(len(x), bool)
    every = True  # every trajectory alive: x itself is the batch, the step's end the new x
    with np.errstate(over="ignore", invalid="ignore"):
        for i in range(n):
            xa = x if every else x[alive]
            if len(xa):
                k1 = f(xa)
                k2 = f(xa + 0.5 * dt * k1)
                k3 = f(xa + 0.5 * dt * k2)
                k4 = f(xa + dt * k3)
                new = xa + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
                ok = np.isfinite(new).all(axis=1) & (np.abs(new).max(axis=1) < 1e12)
                if every and ok.all():
                    x = new
                else:
                    idx = np.flatnonzero(alive)
                    x[idx[ok]] = new[ok]
                    alive[idx[~ok]] = False
                    every = False
            out[i + 1] = x
    return out


def _state_reproducer(f: Callable, fit_time: float, model=None) -> Reproducer:
    return Reproducer(
        rollout=lambda starts, duration, dt: integrate_field(f, starts, duration, dt),
        velocity=lambda X, t: f(X),
        field=f,
        fit_time=fit_time,
        model=model,
    )


# --------------------------------------------------------------------------------------------- methods
def _fit_time_gmr(shape: Shape, n_components: int = 8, k_track: float = 5.0, random_state: int = 0) -> Reproducer:
    t0 = time.perf_counter()
    X = np.vstack([np.column_stack([t, p, v]) for t, p, v in zip(shape.times, shape.positions, shape.velocities)])
    index = np.concatenate([np.full(len(t), i) for i, t in enumerate(shape.times)])
    d = shape.positions[0].shape[1]
    est = GMMEstimator(n_components, init="kbins", random_state=random_state).fit(X, index, time_column=0)
    gmr = GMR(est.mixture_, inputs=[0], outputs=list(range(1, 1 + 2 * d)))
    t_end = float(max(t[-1] for t in shape.times))
    fit_time = time.perf_counter() - t0

    def reference(t):
        out = gmr.predict_mean(np.clip(np.atleast_1d(t), 0.0, t_end)[:, None])
        return out[:, :d], np.where((np.atleast_1d(t) <= t_end)[:, None], out[:, d:], 0.0)

    def rollout(starts, duration, dt):
        n = int(math.ceil(duration / dt))
        ts = np.arange(n + 1) * dt
        p_all, v_all = reference(np.concatenate([ts, ts + 0.5 * dt]))
        x = np.array(starts, dtype=float)
        out = np.empty((n + 1,) + x.shape)
        out[0] = x
        for i in range(n):
            # the tracking law is linear in x between reference samples: midpoint rule on the reference
            p, v = p_all[n + 1 + i], v_all[n + 1 + i]
            xm = x + 0.5 * dt * (v + k_track * (p - x))
            x = x + dt * (v + k_track * (p - xm))
            out[i + 1] = x
        return out

    def velocity(X, t):
        p, v = reference(t)
        return v + k_track * (p - X)

    return Reproducer(rollout=rollout, velocity=velocity, field=None, fit_time=fit_time, model=est.mixture_)


def _fit_state_gmr(shape: Shape, n_components: int = 8, random_state: int = 0) -> Reproducer:
    t0 = time.perf_counter()
    X, V = shape.stacked()
    d = X.shape[1]
    est = GMMEstimator(n_components, init="kmeans", random_state=random_state).fit(np.hstack([X, V]), time_column=None)
    gmr = GMR(est.mixture_, inputs=list(range(d)), outputs=list(range(d, 2 * d)))
    return _state_reproducer(gmr.predict_mean, time.perf_counter() - t0, est.mixture_)


def _fit_gmr_package(shape: Shape, n_components: int = 8, random_state: int = 0) -> Reproducer:
    GMM = require("gmr").GMM

    t0 = time.perf_counter()
    X, V = shape.stacked()
    d = X.shape[1]
    gmm = GMM(n_components=n_components, random_state=random_state).from_samples(np.hstack([X, V]))
    idx = np.arange(d)
    rep = _state_reproducer(lambda P: gmm.predict(idx, P), time.perf_counter() - t0, gmm)
    rep.one_rollout = True
    return rep


def _fit_stable(shape: Shape, lyapunov: str, n_components: int = 8, **kwargs) -> Reproducer:
    X, V = shape.stacked()
    model = StableDS(n_components, lyapunov=lyapunov, **kwargs).fit(X, V, target=shape.target)
    return _state_reproducer(model.predict, model.fit_time_, model)


def _fit_clf_dm(
    shape: Shape,
    n_components: int = 8,
    *,
    horizon: float | None = HORIZON,
    reach_tolerance: float = REACH_TOLERANCE,
    workspace_margin: float = WORKSPACE_MARGIN,
    **kwargs,
) -> Reproducer:
    """CLF-DM's corrected field, integrated by :func:`integrate_field` like every other field, with one rate λ
    everywhere: the bound's rate for the evaluation's own rule (:func:`evaluate_shape`), under which the
    projecting integrator (:func:`projected`, the table's separate ``clf_dm_projected`` row) brings every
    start in the workspace box home by construction, not by sampling.

    The box is :func:`workspace_box` (where the random starts are drawn, which holds every demonstration start),
    r = ``reach_tolerance`` times the extent, T = ``horizon`` demonstration durations; λ = λ_B(0.99 r, T) of
    :mod:`lfd.models.clf` (the 1 % keeps rounding off the ball's edge): every trajectory of
    :meth:`~lfd.models.clf.CLFDM.integrate` from the box has ``|x_k − x*|² ≤ V_max e^{−λkh} / c₁ < r²`` for
    ``kh ≥ T``. Plain RK4 of the field has no such guarantee: its reach is measured. λ trades how fast every
    start is guaranteed home against how much the GMR's own motion is changed (a large λ speeds up the slow start
    of a LASA demonstration along −∇V, which the time-aligned swept area punishes), so the horizon sets the
    accuracy (module docstring). ``horizon=None`` keeps :class:`lfd.models.clf.CLFDM`'s own rates."""

    X, V = shape.stacked()
    model = CLFDM(n_components, **kwargs).fit(X, V, target=shape.target)
    if horizon is not None:
        t0 = time.perf_counter()
        corners = box_corners(*workspace_box(shape, workspace_margin))
        rate = model.rate_to_reach(corners, 0.99 * reach_tolerance * shape.extent, horizon * shape.duration)
        if rate > 0:  # 0: the whole box is inside the ball already, any rate does
            model.set_rate(rate)
        model.fit_time_ += time.perf_counter() - t0
    return _state_reproducer(model.predict, model.fit_time_, model)


def projected(rep: Reproducer) -> Reproducer:
    """The same fitted CLF-DM integrated by its projecting safeguard :meth:`lfd.models.clf.CLFDM.integrate`
    (RK4 with every step pulled back onto ``V(x_{k+1}) ≤ V(x_k) e^{−λh}``), reporting each step's pull."""
    model = rep.model
    if not isinstance(model, CLFDM):
        raise ValueError(f"only a CLF-DM has a projecting integrator, got {type(model).__name__}")
    return Reproducer(
        rollout=lambda starts, duration, step: model.integrate(starts, duration, step, pulls=True),
        velocity=rep.velocity,
        field=rep.field,
        fit_time=rep.fit_time,
        model=model,
        projecting=True,
    )


def _fit_dmp(shape: Shape, n_weights: int = 50) -> Reproducer:
    DMP = require("movement_primitives.dmp").DMP

    t0 = time.perf_counter()
    n = min(len(p) for p in shape.positions)
    # The mean demonstration, each resampled to n points on its own time axis.
    grid = np.linspace(0.0, 1.0, n)
    Y = np.mean(
        [
            np.column_stack([np.interp(grid, (t - t[0]) / (t[-1] - t[0]), p[:, j]) for j in range(p.shape[1])])
            for t, p in zip(shape.times, shape.positions)
        ],
        axis=0,
    )
    T_demo = float(np.mean([t[-1] - t[0] for t in shape.times]))
    T = grid * T_demo
    d = Y.shape[1]
    dmp = DMP(n_dims=d, execution_time=T_demo, dt=shape.dt, n_weights_per_dim=n_weights)
    dmp.imitate(T, Y)
    fit_time = time.perf_counter() - t0

    def rollout(starts, duration, dt):
        steps = int(math.ceil(duration / dt))
        out = np.empty((steps + 1, len(starts), d))
        for j, s in enumerate(np.asarray(starts, float)):
            dmp.configure(start_y=s, goal_y=shape.target)
            ts, Yr = dmp.open_loop(run_t=duration)
            ts = ts - ts[0]
            grid_t = np.arange(steps + 1) * dt
            out[:, j] = np.column_stack([np.interp(grid_t, ts, Yr[:, i]) for i in range(d)])
        return out

    def velocity(X, t):
        # The DMP's velocity along its own reproduction from the first demonstration's start, at those times.
        dmp.configure(start_y=shape.positions[0][0], goal_y=shape.target)
        ts, Yr = dmp.open_loop(run_t=float(np.max(t)) + shape.dt)
        Vr = np.gradient(Yr, ts, axis=0)
        return np.column_stack([np.interp(t, ts - ts[0], Vr[:, i]) for i in range(d)])

    return Reproducer(rollout=rollout, velocity=velocity, field=None, fit_time=fit_time, model=dmp)


METHODS: dict[str, Callable[..., Reproducer]] = {
    "time_gmr": _fit_time_gmr,
    "state_gmr": _fit_state_gmr,
    "gmr": _fit_gmr_package,
    "seds": lambda shape, **kw: _fit_stable(shape, "identity", **kw),
    "lpv": lambda shape, **kw: _fit_stable(shape, "learned", **kw),
    "clf_dm": _fit_clf_dm,
    "dmp": _fit_dmp,
}
#: Methods that need the optional ``[bench]`` packages (``gmr``, ``movement_primitives``).
PEER_METHODS = ("gmr", "dmp")
#: Methods whose fit takes the evaluation's rule (horizon, reach tolerance, workspace) to guarantee reach.
REACH_BY_CONSTRUCTION = ("clf_dm",)
#: Methods that also have a projecting integrator: :func:`run_benchmark` adds its row, ``"<method>_projected"``.
PROJECTED = ("clf_dm",)
#: The method the table's area ratios are taken against: the unconstrained field CLF-DM corrects.
REFERENCE = "state_gmr"


#: How :func:`markdown_table` names each method's row (the key in backticks after it).
LABELS = {
    "time_gmr": "time-driven GMR (tracking its path)",
    "state_gmr": "state-driven GMR",
    "gmr": "the `gmr` package's GMR (peer)",
    "seds": "SEDS (V = \\|x\\|²)",
    "lpv": "LPV-DS (learned P)",
    "clf_dm": "CLF-DM, plain RK4",
    "clf_dm_projected": "CLF-DM, projecting integrator (safeguard)",
    "dmp": "DMP (`movement_primitives`, peer)",
}


def projected_name(method: str) -> str:
    """The table's label of ``method`` integrated by its projecting safeguard."""
    return f"{method}_projected"


def fit_method(name: str, shape: Shape, **options) -> Reproducer:
    """Fit method ``name`` (a key of :data:`METHODS`) to ``shape``."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose from {', '.join(METHODS)}")
    return METHODS[name](shape, **options)


# --------------------------------------------------------------------------------------------- metrics
def _resample_at(traj: np.ndarray, dt: float, t: np.ndarray) -> np.ndarray:
    """A trajectory (n, d) sampled every dt, read at times t by linear interpolation."""
    grid = np.arange(len(traj)) * dt
    return np.column_stack([np.interp(t, grid, traj[:, j]) for j in range(traj.shape[1])])


def workspace_box(shape: Shape, margin: float = WORKSPACE_MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """The workspace (lo, hi) (d,) each: the demonstrations' bounding box grown by ``margin`` of the extent."""
    X = np.vstack(shape.positions)
    return X.min(axis=0) - margin * shape.extent, X.max(axis=0) + margin * shape.extent


def evaluate_shape(
    shape: Shape,
    rep: Reproducer,
    *,
    horizon: float = HORIZON,
    n_random: int = 100,
    reach_tolerance: float = REACH_TOLERANCE,
    workspace_margin: float = WORKSPACE_MARGIN,
    step: float | None = None,
    seed: int = 0,
) -> dict:
    """Every metric of the module docstring for one fitted method on one shape.

    Returns
    -------
    dict
        Scalars ``position_rmse``, ``swept_area``, ``dtw``, ``velocity_rmse``, ``demo_reach``, ``random_reach``,
        ``random_unprojected`` (the share of random starts home whose rollout was never pulled by a projection:
        ``random_reach`` for an integrator that does not project), ``pulled_steps`` (the share of all rollout
        steps, demonstration and random starts, that a projection pulled back; 0 without one), ``max_pull``
        (the farthest it pulled one step, in extents), ``fit_time``, ``demo_time_home`` / ``random_time_home``
        (the latest time, in demonstration durations, at which any of those starts entered the ball for good; inf
        if one never did) and the arrays ``demo_ends`` (7, d), ``random_starts`` (n_random, d), ``random_ends``,
        ``demo_rollouts`` (list of (n, d) over the demonstration's duration).
    """
    dt = float(step if step is not None else 5.0 * shape.dt)
    ext = shape.extent
    tol = reach_tolerance * ext
    starts = np.array([p[0] for p in shape.positions])
    duration = horizon * shape.duration

    def rollout(x0):
        """Trajectories and each step's pull (zeros unless the integrator projects)."""
        out = rep.rollout(x0, duration, dt)
        return out if rep.projecting else (out, np.zeros((len(out) - 1, len(x0))))

    lo, hi = workspace_box(shape, workspace_margin)
    rng = np.random.default_rng(seed)
    random_starts = rng.uniform(lo, hi, (n_random, len(lo)))
    if rep.one_rollout:
        both, both_pull = rollout(np.vstack([starts, random_starts]))
        k = len(starts)
        traj, demo_pull, random_traj, random_pull = both[:, :k], both_pull[:, :k], both[:, k:], both_pull[:, k:]
    else:
        traj, demo_pull = rollout(starts)
        random_traj, random_pull = rollout(random_starts) if n_random else (np.empty((1, 0, len(lo))), np.empty((0, 0)))
    rmse, area, dtw, repro = [], [], [], []
    for j, (t, p) in enumerate(zip(shape.times, shape.positions)):
        r = _resample_at(traj[:, j], dt, t - t[0])
        repro.append(r)
        rmse.append(metrics.rmse(r, p))
        area.append(swept_error_area(r, p))
        cost, path = metrics.dtw(r[::5], p[::5])
        dtw.append(cost / len(path))
    v_err = [
        np.mean(np.sum((rep.velocity(p, t - t[0]) - v) ** 2, axis=1))
        for t, p, v in zip(shape.times, shape.positions, shape.velocities)
    ]
    demo_ends = traj[-1]
    random_ends = random_traj[-1]

    def time_home(tr) -> float:
        """The latest time (in demonstration durations) a trajectory entered the ball for good; inf if one
        ends outside it."""
        if not tr.shape[1]:
            return float("nan")
        outside = ~(np.linalg.norm(tr - shape.target, axis=2) <= tol)  # NaN counts as outside
        if outside[-1].any():
            return math.inf
        last_out = np.where(outside.any(axis=0), len(tr) - 1 - np.argmax(outside[::-1], axis=0), -1)
        return float((last_out.max() + 1) * dt / shape.duration)

    def reach(ends, pull=None):
        """The share of trajectories ending home (and, given ``pull``, never pulled by a projection)."""
        dist = np.linalg.norm(ends - shape.target, axis=1)
        home = np.isfinite(dist) & (dist <= tol)
        if pull is not None:
            home &= ~np.any(pull > 0, axis=0)
        return float(np.mean(home)) if len(ends) else float("nan")

    pulls = np.concatenate([demo_pull.ravel(), random_pull.ravel()])

    return {
        "position_rmse": float(np.mean(rmse)),
        "swept_area": float(np.mean(area)),
        "dtw": float(np.mean(dtw)),
        "velocity_rmse": float(np.sqrt(np.mean(v_err))),
        "demo_reach": reach(demo_ends),
        "random_reach": reach(random_ends),
        "random_unprojected": reach(random_ends, random_pull),
        "pulled_steps": float(np.mean(pulls > 0)),
        "max_pull": float(pulls.max() / ext) if len(pulls) else 0.0,
        "fit_time": float(rep.fit_time),
        "demo_time_home": time_home(traj),
        "random_time_home": time_home(random_traj),
        "demo_end_distance": float(np.nanmax(np.linalg.norm(demo_ends - shape.target, axis=1)) / ext),
        "random_end_distance": (
            float(np.nanmax(np.linalg.norm(random_ends - shape.target, axis=1)) / ext) if n_random else float("nan")
        ),
        "demo_ends": demo_ends,
        "random_starts": random_starts,
        "random_ends": random_ends,
        "demo_rollouts": repro,
    }


def run_benchmark(
    shapes: Sequence[Shape],
    methods: Sequence[str] = tuple(METHODS),
    *,
    method_options: dict | None = None,
    progress: Callable[[str], None] | None = None,
    **eval_options,
) -> tuple[list[dict], dict]:
    """Fit and evaluate every method on every shape.

    Returns
    -------
    rows : list of dict
        One per (shape, method): ``shape``, ``method`` and the scalar metrics of :func:`evaluate_shape`; every
        method integrated as every other (:func:`integrate_field`'s RK4 for a field), and for a method of
        :data:`PROJECTED` one more row, ``projected_name(method)``: the same fit integrated by its projecting
        safeguard.
    fitted : dict
        ``(shape name, method) -> (Reproducer, full metrics dict)`` for figures.
    """
    options = dict(method_options or {})
    rule = {k: eval_options[k] for k in ("horizon", "reach_tolerance", "workspace_margin") if k in eval_options}
    rows, fitted = [], {}
    for shape in shapes:
        for name in methods:
            # a method whose fit promises reach is told the evaluation's rule (the same rule for every method)
            fit_options = {**rule, **options.get(name, {})} if name in REACH_BY_CONSTRUCTION else options.get(name, {})
            rep = fit_method(name, shape, **fit_options)
            variants = [(name, rep)] + ([(projected_name(name), projected(rep))] if name in PROJECTED else [])
            for label, r in variants:
                result = evaluate_shape(shape, r, **eval_options)
                scalars = {k: v for k, v in result.items() if np.isscalar(v)}
                rows.append({"shape": shape.name, "method": label, **scalars})
                fitted[(shape.name, label)] = (r, result)
                if progress is not None:
                    progress(
                        f"{shape.name} {label}: area {result['swept_area']:.4g}, demo reach "
                        f"{result['demo_reach']:.2f}, random reach {result['random_reach']:.2f} "
                        f"({result['random_unprojected']:.2f} without projection)"
                    )
    return rows, fitted


def summary_table(
    rows: Sequence[dict],
    *,
    single_pattern_only: bool = False,
    reference: str = REFERENCE,
    metrics_: Sequence[str] = (
        "position_rmse",
        "swept_area",
        "dtw",
        "velocity_rmse",
        "demo_reach",
        "random_reach",
        "fit_time",
    ),
) -> dict[str, dict]:
    """Per method: the median of every metric over shapes, the mean reach fractions, the number of shapes where
    every start reached the target, and the worst shape by swept area; besides:

    - ``median_area_ratio``: the median over shapes of the method's swept area divided by ``reference``'s on the
      same shape (NaN without ``reference`` rows): a median of per-shape ratios, not a ratio of medians;
    - ``mean_random_unprojected``, ``min_random_unprojected``: the mean and the worst shape's share of random
      starts home without any projection (``worst_unprojected_shape`` names it);
    - ``mean_pulled_steps``, ``max_pull``: the mean share of steps a projection pulled and the farthest pull, in
      extents (0 for a method that does not project).
    """
    out: dict[str, dict] = {}
    ref_area = {r["shape"]: r["swept_area"] for r in rows if r["method"] == reference}
    for method in dict.fromkeys(r["method"] for r in rows):
        sel = [r for r in rows if r["method"] == method and not (single_pattern_only and r["shape"] in MULTI_PATTERN)]
        entry = {f"median_{m}": float(np.nanmedian([r[m] for r in sel])) for m in metrics_}
        ratios = [r["swept_area"] / ref_area[r["shape"]] for r in sel if r["shape"] in ref_area]
        entry["median_area_ratio"] = float(np.nanmedian(ratios)) if ratios else math.nan
        entry["mean_demo_reach"] = float(np.mean([r["demo_reach"] for r in sel]))
        entry["mean_random_reach"] = float(np.mean([r["random_reach"] for r in sel]))
        unprojected = [r.get("random_unprojected", r["random_reach"]) for r in sel]
        entry["mean_random_unprojected"] = float(np.mean(unprojected))
        entry["min_random_unprojected"] = float(np.min(unprojected))
        entry["worst_unprojected_shape"] = sel[int(np.argmin(unprojected))]["shape"]
        entry["mean_pulled_steps"] = float(np.mean([r.get("pulled_steps", 0.0) for r in sel]))
        entry["max_pull"] = float(np.max([r.get("max_pull", 0.0) for r in sel]))
        entry["shapes_all_reach"] = int(sum(r["demo_reach"] == 1.0 and r["random_reach"] == 1.0 for r in sel))
        worst = max(sel, key=lambda r: r["swept_area"] if np.isfinite(r["swept_area"]) else np.inf)
        entry["worst_shape"] = worst["shape"]
        entry["worst_swept_area"] = float(worst["swept_area"])
        entry["n_shapes"] = len(sel)
        out[method] = entry
    return out


def markdown_table(rows: Sequence[dict], *, reference: str = REFERENCE) -> str:
    """The LASA table as Markdown, one line per method (a projected row apart, under its own label): swept area
    (median, and the median per-shape ratio to ``reference``), RMSE and DTW over the single-pattern shapes, reach
    and projection over every shape in ``rows`` (each header says which); what notebook 08 writes to
    ``lasa_table.md``."""
    single = summary_table(rows, single_pattern_only=True, reference=reference)
    every = summary_table(rows, reference=reference)
    n_single = next(iter(single.values()))["n_shapes"] if single else 0
    n_all = next(iter(every.values()))["n_shapes"] if every else 0

    def pct(x: float) -> str:
        return f"{100 * x:.1f} %" if np.isfinite(x) else "—"

    head = [
        "method",
        f"median swept area ({n_single} single-pattern)",
        f"median area / {reference}'s (per shape)",
        f"median RMSE ({n_single})",
        f"median DTW ({n_single})",
        f"shapes where every start is home (of {n_all})",
        f"demo / random starts home ({n_all})",
        f"random starts home without projection: mean (worst shape) ({n_all})",
        f"steps a projection pulled (farthest, in extents) ({n_all})",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for method, s in single.items():
        e = every[method]
        pulled = f"{pct(e['mean_pulled_steps'])} ({e['max_pull']:.2g})" if e["max_pull"] > 0 else "0"
        cells = [
            f"{LABELS[method]} `{method}`" if method in LABELS else f"`{method}`",
            f"{s['median_swept_area']:.1f}",
            f"{s['median_area_ratio']:.3f}" if np.isfinite(s["median_area_ratio"]) else "—",
            f"{s['median_position_rmse']:.2f}",
            f"{s['median_dtw']:.2f}",
            f"{e['shapes_all_reach']}",
            f"{pct(e['mean_demo_reach'])} / {pct(e['mean_random_reach'])}",
            pct(e["mean_random_unprojected"])
            + (
                f" ({pct(e['min_random_unprojected'])}, {e['worst_unprojected_shape']})"
                if e["min_random_unprojected"] < 1
                else ""
            ),
            pulled,
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
