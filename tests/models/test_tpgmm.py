"""Task-parameterised GMM/GMR: against a brute-force product of Gaussians, against plain GMM/GMR with one identity
frame, invariance under rigid motions of the layout, generalisation to new layouts, selection, files."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import make_demos

from lfd.data import Demonstration
from lfd.data.matrix import DataMatrix, build_data_matrix
from lfd.data.preprocess import preprocess_demos
from lfd.io import LfdFileError, atomic_write_npz
from lfd.models.gmm import GMMEstimator
from lfd.models.gmr import GMR
from lfd.models.mixture import Mixture
from lfd.models.tpgmm import (
    TaskParameterizedMixture,
    TPGMMError,
    TPGMMEstimator,
    as_frame,
    column_kinds,
    rotation_2d,
    select_tp_model,
    to_frames,
)

COLUMNS = ("t", "x", "y", "vx", "vy", "obstacle_distance")


# --------------------------------------------------------------------------------------------- synthetic layouts
def _layout(rng):
    """Start, a via point held by an obstacle frame (rotated) and a goal; plus a frame nothing depends on."""
    return {
        "start": (np.array([1.0, 3.0]) + rng.uniform(-0.5, 0.5, 2), 0.0),
        "box": (np.array([3.0, 1.0]) + rng.uniform(-0.6, 0.6, 2), rng.uniform(-0.5, 0.5)),
        "goal": (np.array([5.0, 3.0]) + rng.uniform(-0.8, 0.8, 2), 0.0),
        "distractor": (rng.uniform(0, 6, 2), rng.uniform(-np.pi, np.pi)),
    }


def _via(frames):
    origin, yaw = frames["box"]
    return origin + rotation_2d(yaw) @ np.array([0.0, -0.4])


def _demo_rows(frames, rng, n=50, duration=10.0):
    """Rows over COLUMNS of a path through start, the via point (half-way) and the goal."""
    points = np.array([frames["start"][0], _via(frames), frames["goal"][0]])
    t = np.linspace(0.0, duration, n)
    u = t / duration
    lagrange = np.column_stack([(1 - u) * (1 - 2 * u), 4 * u * (1 - u), u * (2 * u - 1)])
    xy = lagrange @ points + rng.normal(0.0, 0.01, (n, 2))
    vel = np.gradient(xy, t, axis=0)
    distance = np.linalg.norm(xy - _via(frames), axis=1)
    return np.column_stack([t, xy, vel, distance])


def _dataset(n_layouts=8, per_layout=2, seed=0):
    rng = np.random.default_rng(seed)
    rows, index, frames, layouts = [], [], [], []
    for layout in range(n_layouts):
        f = _layout(rng)
        for _ in range(per_layout):
            rows.append(_demo_rows(f, rng))
            index.append(np.full(len(rows[-1]), len(frames)))
            frames.append(f)
            layouts.append(layout)
    return DataMatrix(np.vstack(rows), COLUMNS, np.concatenate(index), ()), frames, layouts


@pytest.fixture(scope="module")
def fitted():
    data, frames, layouts = _dataset()
    est = TPGMMEstimator(5).fit(data, frames, frame_names=("start", "box", "goal"))
    return est, data, frames


# --------------------------------------------------------------------------------------------- brute force
def _random_model(seed, k=3, frames=("a", "b", "c")):
    rng = np.random.default_rng(seed)
    p, d = len(frames), 3
    means = rng.normal(0.0, 0.5, (k, p, d))
    a = rng.normal(size=(k, p, d, d)) * 0.4
    covs = a @ a.swapaxes(-1, -2) + 0.15 * np.eye(d)
    layout = {name: (rng.normal(0.0, 0.5, 2), rng.uniform(-np.pi, np.pi)) for name in frames}
    model = TaskParameterizedMixture(rng.dirichlet(np.ones(k)), means, covs, ("t", "x", "y"), frames)
    return model, layout, means, covs


def _world_gaussians(means, covs, layout, names):
    """Each frame's Gaussian of one component in world coordinates, straight from the frame definition."""
    out = []
    for j, name in enumerate(names):
        origin, yaw = layout[name]
        A = np.eye(3)
        A[1:, 1:] = rotation_2d(yaw)
        b = np.r_[0.0, origin]
        out.append((A @ means[j] + b, A @ covs[j] @ A.T))
    return out


def _log_density(points, mean, cov):
    diff = points - mean
    return -0.5 * (np.einsum("ni,ij,nj->n", diff, np.linalg.inv(cov), diff) + np.linalg.slogdet(2 * np.pi * cov)[1])


def _grid(lo, hi, n):
    axes = [np.linspace(a, b, n) for a, b in zip(lo, hi)]
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(lo))
    return mesh, np.prod([(b - a) / (n - 1) for a, b in zip(lo, hi)])


def _brute_product(gaussians, invariant):
    """Mean, covariance and total mass of a product of Gaussian densities over (t, x, y), on grids.

    ``invariant="marginal"``: at every t the product is normalised over (x, y) and multiplied by the first
    factor's marginal over t (all factors share it in a fitted model; here the test builds them so)."""
    lo = np.min([m - 6 * np.sqrt(np.diag(c)) for m, c in gaussians], axis=0)
    hi = np.max([m + 6 * np.sqrt(np.diag(c)) for m, c in gaussians], axis=0)
    for _ in range(3):  # zoom in on the product's mass
        pts, cell = _grid(lo, hi, 45)
        logp = np.sum([_log_density(pts, m, c) for m, c in gaussians], axis=0)
        if invariant == "marginal":
            t_axis = pts[:, 0].reshape(45, -1)
            lp = logp.reshape(45, -1)
            norm = np.log(np.exp(lp - lp.max(axis=1, keepdims=True)).sum(axis=1)) + lp.max(axis=1)
            m0, c0 = gaussians[0]
            logp = (lp - norm[:, None] + _log_density(t_axis[:, :1], m0[:1], c0[:1, :1])[:, None]).ravel()
        w = np.exp(logp - logp.max())
        mass = np.exp(logp.max()) * w.sum() * cell
        w /= w.sum()
        mean = w @ pts
        cov = (pts - mean).T @ ((pts - mean) * w[:, None])
        lo, hi = mean - 7 * np.sqrt(np.diag(cov)), mean + 7 * np.sqrt(np.diag(cov))
    return mean, cov, mass


@pytest.mark.parametrize("seed", [0, 1])
def test_product_against_brute_force(seed):
    model, layout, means, covs = _random_model(seed)
    mix = model.mixture_for(layout, invariant="product")
    for i in range(model.n_components):
        mean, cov, _ = _brute_product(_world_gaussians(means[i], covs[i], layout, model.frame_names), "product")
        np.testing.assert_allclose(mix.means[i], mean, atol=2e-3 * np.sqrt(cov.diagonal().max()))
        np.testing.assert_allclose(mix.covariances[i], cov, atol=5e-3 * cov.diagonal().max())


def test_marginal_product_against_brute_force():
    model, layout, means, covs = _random_model(3)
    # A fitted model has one marginal over time in every frame; give these frames one.
    covs[:, :, 0, 0] = 0.6
    covs[:, :, 0, 1:] = covs[:, :, 1:, 0] = 0.1 * np.sign(means[:, :, 1:])
    means[:, :, 0] = means[:, :1, 0]
    model = TaskParameterizedMixture(model.weights, means, covs, model.columns, model.frame_names)
    mix = model.mixture_for(layout, invariant="marginal")
    for i in range(model.n_components):
        gaussians = _world_gaussians(means[i], covs[i], layout, model.frame_names)
        mean, cov, _ = _brute_product(gaussians, "marginal")
        np.testing.assert_allclose(mix.means[i], mean, atol=2e-3 * np.sqrt(cov.diagonal().max()))
        np.testing.assert_allclose(mix.covariances[i], cov, atol=5e-3 * cov.diagonal().max())
        assert mix.means[i, 0] == pytest.approx(means[i, 0, 0])  # time stays where it was fitted


def test_tp_gmr_against_brute_force_conditional():
    """GMR on time of the layout's product mixture = the conditional of the mixture of normalised products,
    p(x, y | t) ∝ Σᵢ πᵢ Πⱼ Nᵢⱼ(t, x, y) / Zᵢ, evaluated on a grid."""
    model, layout, means, covs = _random_model(4)
    gmr = model.gmr(layout, "t")
    masses = [
        _brute_product(_world_gaussians(means[i], covs[i], layout, model.frame_names), "product")[2]
        for i in range(model.n_components)
    ]
    mix = model.mixture_for(layout)
    lo = mix.means[:, 1:].min(axis=0) - 6 * np.sqrt(mix.covariances[:, 1:, 1:].diagonal(axis1=1, axis2=2).max())
    hi = mix.means[:, 1:].max(axis=0) + 6 * np.sqrt(mix.covariances[:, 1:, 1:].diagonal(axis1=1, axis2=2).max())
    xy, _ = _grid(lo, hi, 201)
    for t in np.quantile(mix.means[:, 0], [0.1, 0.5, 0.9]):
        pts = np.column_stack([np.full(len(xy), t), xy])
        density = np.zeros(len(xy))
        for i in range(model.n_components):
            gaussians = _world_gaussians(means[i], covs[i], layout, model.frame_names)
            logp = np.sum([_log_density(pts, m, c) for m, c in gaussians], axis=0)
            density += model.weights[i] * np.exp(logp) / masses[i]
        w = density / density.sum()
        mean = w @ xy
        cov = (xy - mean).T @ ((xy - mean) * w[:, None])
        got_mean, got_cov = gmr.predict([t])
        np.testing.assert_allclose(got_mean[0], mean, atol=5e-3 * np.sqrt(cov.diagonal().max()))
        np.testing.assert_allclose(got_cov[0], cov, atol=2e-2 * cov.diagonal().max())


# --------------------------------------------------------------------------------------------- plain GMM
def test_one_identity_frame_is_plain_gmm_and_gmr():
    demos = preprocess_demos(make_demos(2, 6, seed=3), n_samples=60, filter="savgol")
    data = build_data_matrix(demos, ("t", "position", "velocity", "obstacle_distance"))
    plain = GMMEstimator(6, tol=0.0, max_iter=25).fit(data).mixture_
    identity = {"world": (np.zeros(2), np.eye(2))}
    tp = TPGMMEstimator(6, tol=0.0, max_iter=25).fit(data, [identity] * data.n_demos).model_
    mix = tp.mixture_for(identity)
    np.testing.assert_allclose(mix.weights, plain.weights, atol=1e-8)
    np.testing.assert_allclose(mix.means, plain.means, atol=1e-6)
    np.testing.assert_allclose(mix.covariances, plain.covariances, atol=1e-7)
    t = np.linspace(0.0, data.X[:, 0].max(), 50)
    for inputs, outputs in ((("t",), ("position", "velocity")), (("position",), ("velocity",))):
        ours = GMR(mix, inputs, outputs).predict(data.X[::7][:, data.index(inputs)] if inputs != ("t",) else t)
        theirs = GMR(plain, inputs, outputs).predict(data.X[::7][:, data.index(inputs)] if inputs != ("t",) else t)
        np.testing.assert_allclose(ours[0], theirs[0], atol=1e-5)
        np.testing.assert_allclose(ours[1], theirs[1], atol=1e-6)


def test_em_likelihood_never_decreases(fitted):
    est, _, _ = fitted
    assert np.all(np.diff(est.log_likelihood_history_) >= -1e-9)
    assert est.converged_ and est.n_iter_ > 2


# --------------------------------------------------------------------------------------------- rigid motions
def _moved(layout, rotation, shift):
    return {
        name: (rotation @ np.asarray(o) + shift, rotation @ as_frame((o, r)).rotation)
        for name, (o, r) in layout.items()
    }


@pytest.mark.parametrize("invariant", ["product", "marginal"])
def test_rigidly_moved_layout_moves_the_retrieval(fitted, invariant):
    est, _, _ = fitted
    layout = _layout(np.random.default_rng(42))
    Q, c = rotation_2d(0.7), np.array([2.0, -1.0])
    base = est.model_.mixture_for(layout, invariant)
    moved = est.model_.mixture_for(_moved(layout, Q, c), invariant)
    A = np.eye(6)
    A[1:3, 1:3] = A[3:5, 3:5] = Q
    np.testing.assert_allclose(moved.means, base.means @ A.T + np.r_[0, c, 0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(moved.covariances, A @ base.covariances @ A.T, atol=1e-9)
    t = np.linspace(0, 10, 25)
    (m0, c0), (m1, c1) = (
        GMR(mix, "t", ("position", "velocity", "obstacle_distance")).predict(t) for mix in (base, moved)
    )
    np.testing.assert_allclose(m1[:, :2], m0[:, :2] @ Q.T + c, atol=1e-8)
    np.testing.assert_allclose(m1[:, 2:4], m0[:, 2:4] @ Q.T, atol=1e-8)
    np.testing.assert_allclose(m1[:, 4], m0[:, 4], atol=1e-8)
    np.testing.assert_allclose(c1, A[1:, 1:] @ c0 @ A[1:, 1:].T, atol=1e-9)


def test_three_dimensional_frames_move_rigidly():
    """Frames in any dimension: points and vectors in 3-D, time left alone."""
    rng = np.random.default_rng(5)
    cols = ("t", "p0", "p1", "p2", "v0", "v1", "v2")
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = q * np.sign(np.linalg.det(q))
    layouts = [{"a": (rng.normal(size=3), np.eye(3)), "b": (rng.normal(size=3) + 3, Q)} for _ in range(6)]
    rows, index = [], []
    for k, lay in enumerate(layouts):
        t = np.linspace(0, 1, 40)[:, None]
        p = (1 - t) * lay["a"][0] + t * (lay["b"][0] + lay["b"][1] @ np.array([0.0, 0.0, 1.0]))
        p = p + rng.normal(0, 0.01, p.shape)
        rows.append(np.hstack([t, p, np.gradient(p, t[:, 0], axis=0)]))
        index.append(np.full(40, k))
    data = DataMatrix(np.vstack(rows), cols, np.concatenate(index), ())
    model = TPGMMEstimator(3).fit(data, layouts, points=[cols[1:4]], vectors=[cols[4:]]).model_
    R, c = Q.T, np.array([1.0, -2.0, 0.5])
    base = model.mixture_for(layouts[0])
    moved = model.mixture_for({n: (R @ o + c, R @ r) for n, (o, r) in layouts[0].items()})
    A = np.eye(7)
    A[1:4, 1:4] = A[4:, 4:] = R
    np.testing.assert_allclose(moved.means, base.means @ A.T + np.r_[0, c, 0, 0, 0], atol=1e-8)
    np.testing.assert_allclose(moved.covariances, A @ base.covariances @ A.T, atol=1e-9)


def test_frame_views_invert():
    rng = np.random.default_rng(0)
    kinds = column_kinds(COLUMNS)
    X = rng.normal(size=(10, 6))
    origins = rng.normal(size=(2, 2))
    rotations = np.array([rotation_2d(0.3), rotation_2d(-2.0)])
    Y = to_frames(X, kinds, origins, rotations)
    np.testing.assert_allclose(Y[:, 0, 1:3], (X[:, 1:3] - origins[0]) @ rotations[0], atol=1e-12)
    np.testing.assert_allclose(Y[:, 1, 3:5], X[:, 3:5] @ rotations[1], atol=1e-12)
    np.testing.assert_allclose(Y[:, :, [0, 5]], np.repeat(X[:, None, [0, 5]], 2, axis=1))


# --------------------------------------------------------------------------------------------- generalisation
def test_new_layouts_retrieved_better_than_the_world_frame_gmm(fitted):
    est, data, _ = fitted
    world = GMMEstimator(5).fit(data).mixture_
    rng = np.random.default_rng(123)
    tp_err, world_err = [], []
    for _ in range(10):
        layout = _layout(rng)
        rows = _demo_rows(layout, rng)
        for mix, errs in ((est.model_.mixture_for(layout), tp_err), (world, world_err)):
            mean = GMR(mix, "t", "position").predict_mean(rows[:, 0])
            errs.append(np.sqrt(np.mean(np.sum((mean - rows[:, 1:3]) ** 2, axis=1))))
    assert np.mean(tp_err) < 0.6 * np.mean(world_err)
    # The via point, which only the obstacle frame knows, is met half-way.
    layout = _layout(rng)
    mid = GMR(est.model_.mixture_for(layout), "t", "position").predict_mean([5.0])[0]
    assert np.linalg.norm(mid - _via(layout)) < 0.25


@pytest.mark.parametrize("direction", ["forward", "backward"])
def test_selection_keeps_the_frames_the_skill_depends_on(direction):
    data, frames, layouts = _dataset(6, 1, seed=1)
    sel = select_tp_model(data, frames, layouts, k_values=[3, 5], n_folds=3, k_frames=5, direction=direction)
    assert set(sel.frames) == {"start", "box", "goal"}
    if direction == "backward":
        scored = {frozenset(s["frames"]): s["rmse"] for s in sel.frame_steps}
        assert scored[frozenset(sel.frames) | {"distractor"}] > scored[frozenset(sel.frames)]
        return
    assert sel.frames[0] == "box"  # alone, the frame that holds the via point is best
    scored = {tuple(s["frames"]): s["rmse"] for s in sel.frame_steps}
    assert scored[sel.frames + ("distractor",)] > scored[sel.frames]
    rmse = dict(zip(sel.k_values, sel.k_rmse))
    within = [k for k in sel.k_values if rmse[k] <= (1 + sel.tolerance) * min(sel.k_rmse)]
    assert sel.n_components == min(within)


# --------------------------------------------------------------------------------------------- files, errors
def test_save_load_round_trip(fitted, tmp_path):
    est, _, frames = fitted
    path = est.model_.save(tmp_path / "tp.npz")
    back = TaskParameterizedMixture.load(path)
    assert back.frame_names == est.model_.frame_names and back.columns == est.model_.columns
    a, b = est.model_.mixture_for(frames[0]), back.mixture_for(frames[0])
    np.testing.assert_array_equal(a.means, b.means)
    np.testing.assert_array_equal(a.covariances, b.covariances)
    assert back.info["frame_names"] == list(est.model_.frame_names)
    with pytest.raises(LfdFileError, match="schema"):
        Mixture.load(path)
    atomic_write_npz(tmp_path / "bad.npz", "lfd.tpmixture/1", {"weights": np.ones(1)}, {})
    with pytest.raises(LfdFileError, match="missing field 'means'"):
        TaskParameterizedMixture.load(tmp_path / "bad.npz")


def test_bad_frames_and_columns():
    with pytest.raises(TPGMMError, match="not a rotation matrix"):
        as_frame(([0.0, 0.0], [[1.0, 0.0], [0.0, 2.0]]))
    with pytest.raises(TPGMMError, match="not a rotation matrix"):
        as_frame(([0.0, 0.0], [[1.0, 0.0], [0.0, -1.0]]))  # a reflection
    with pytest.raises(TPGMMError, match="only in 2-D"):
        as_frame(([0.0, 0.0, 0.0], 0.3))
    with pytest.raises(TPGMMError, match="angle"):
        column_kinds(("t", "x", "y", "heading"))
    model, layout, _, _ = _random_model(0)
    with pytest.raises(TPGMMError, match="no frame named 'c'"):
        model.mixture_for({"a": layout["a"], "b": layout["b"]})
    data, frames, _ = _dataset(2, 1)
    with pytest.raises(TPGMMError, match="frames are given for 1 demos"):
        TPGMMEstimator(3).fit(data, frames[:1])


def test_fit_takes_demonstrations_with_their_frames():
    """Demonstrations that carry their layout frames (meta["frames"], as `lfd demos --layouts` records them) fit
    the same model as the data matrix of the same rows with the frames given."""
    data, frames, _ = _dataset(n_layouts=6)
    demos = []
    for k, f in enumerate(frames):
        rows = data.demo(k)
        demos.append(
            Demonstration(rows[:, 0], rows[:, 1:3], ("x", "y"), ("m", "m"), meta={"frames": {n: f[n] for n in f}})
        )
    names = ("start", "box", "goal")
    from_demos = TPGMMEstimator(4).fit(demos, frame_names=names).model_
    rows = build_data_matrix(demos, ("t", "position", "velocity"), equal_length=False)
    from_rows = TPGMMEstimator(4).fit(rows, frames, frame_names=names).model_
    assert from_demos.columns == ("t", "x", "y", "vx", "vy") and from_demos.frame_names == names
    np.testing.assert_allclose(from_demos.means, from_rows.means, atol=1e-12)
    np.testing.assert_allclose(from_demos.covariances, from_rows.covariances, atol=1e-12)
    with pytest.raises(TPGMMError, match="carries no layout frames"):
        TPGMMEstimator(4).fit([d.replace(meta={}) for d in demos])
    with pytest.raises(TPGMMError, match="frames must be given"):
        TPGMMEstimator(4).fit(rows)
