"""CLF-DM files (lfd.clfdm/1) and lfd.models.files.load_model: a loaded model behaves bit for bit as the saved one,
every model file comes back as its own class, and bad files are refused in one line naming the file."""

import numpy as np
import pytest
from helpers import curved_demos

from lfd.io import LfdFileError, atomic_write_npz, read_npz
from lfd.models.clf import CLFDM, CLFDM_SCHEMA
from lfd.models.files import MODEL_CLASSES, load_model
from lfd.models.mixture import Mixture
from lfd.models.stable import StableDS
from lfd.models.tpgmm import TaskParameterizedMixture


@pytest.fixture(scope="module")
def fitted():
    X, V, starts = curved_demos(n_demos=3, n=60)
    clf = CLFDM(3, n_asymmetric=2, far_rate=2.0, target_rate=3.0, wsaqf={"max_iter": 40, "n_starts": 0}).fit(X, V)
    ds = StableDS(3, max_iter=30).fit(X, V)
    return clf, ds, starts


def test_clfdm_round_trip_is_bit_identical(fitted, tmp_path):
    model, _, starts = fitted
    path = model.save(tmp_path / "clf.npz", {"columns": ["x", "y"], "units": {"x": "mm", "y": "mm"}})
    loaded = CLFDM.load(path)
    pts = np.random.default_rng(1).normal(0, 4, (200, 2))
    # rates that differ over the state: rate_at's GMM marginal and target blend come back too
    assert loaded.rate_at(pts).std() > 0
    np.testing.assert_array_equal(loaded.predict(pts), model.predict(pts))
    np.testing.assert_array_equal(loaded.rate_at(pts), model.rate_at(pts))
    np.testing.assert_array_equal(loaded.integrate(starts, 1.0, 0.05), model.integrate(starts, 1.0, 0.05))
    np.testing.assert_array_equal(loaded.time_to_reach(starts, 0.1), model.time_to_reach(starts, 0.1))
    assert loaded.get_params() == model.get_params()
    assert loaded.min_rate_ == model.min_rate_
    assert loaded.info_ == {"columns": ["x", "y"], "units": {"x": "mm", "y": "mm"}}
    # save() falls back to the loaded model's info
    again = CLFDM.load(loaded.save(tmp_path / "again.npz"))
    assert again.info_ == loaded.info_


def test_clfdm_file_saved_before_the_bounded_smoothed_wsaqf_loads_with_its_old_behaviour(fitted, tmp_path):
    """A file without max_asymmetry, max_center, smooth (WSAQF) and rho0, kappa (CLFDM) was fitted and evaluated
    with the paper's max(0, s)² switch and ρ = λV: it loads with both, V as the stored matrices give it."""

    def legacy(arrays, meta):
        for key in ("max_asymmetry", "max_center", "smooth"):
            del meta["wsaqf_params"][key]
        for key in ("rho0", "kappa"):
            del meta["params"][key]

    model = fitted[0]
    old = CLFDM.load(_tampered(model.save(tmp_path / "clf.npz"), tmp_path, legacy))
    w = old.lyapunov_
    assert w.smooth == 0.0 and w.max_asymmetry is None and w.max_center is None and old.rho0 is None
    assert model.lyapunov_.smooth > 0  # today's default differs, so the test would see the wrong switch
    pts = np.random.default_rng(2).normal(0, 4, (100, 2))
    z = (pts - w.target_) / w.scale_
    s = np.einsum("ni,lij,nj->nl", z, w.P_, z) - np.einsum("ni,lij,lj->nl", z, w.P_, w.centers_)
    v_paper = np.einsum("ni,ij,nj->n", z, w.P0_, z) + np.sum(np.maximum(s, 0.0) ** 2, axis=1)
    np.testing.assert_allclose(w(pts), v_paper, rtol=1e-12)
    np.testing.assert_allclose(old.decrease(pts), old.rate_at(pts) * v_paper, rtol=1e-12)


def _tampered(path, tmp_path, change):
    arrays, meta = read_npz(path, CLFDM_SCHEMA)
    change(arrays, meta)
    return atomic_write_npz(tmp_path / "bad.npz", CLFDM_SCHEMA, arrays, meta)


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda a, m: a.pop("P0_"), "missing field 'P0_'"),
        (lambda a, m: a.__setitem__("centers_", a["centers_"][:1]), r"field 'P_' has shape \(2, 2, 2\), expected \(1,"),
        (lambda a, m: a.__setitem__("target_", np.array([0.0, np.nan])), "'target_' is not finite"),
        (lambda a, m: a.__setitem__("P0_", -a["P0_"]), "breaks p0_positive"),
        (lambda a, m: a.__setitem__("P_", a["P_"] - 2 * np.eye(2)), "breaks pl_psd_0"),
        (lambda a, m: a.__setitem__("P0_", a["P0_"] + np.array([[0, 1e-3], [0, 0]])), "'P0_' is not symmetric"),
        (lambda a, m: m.__setitem__("rate", -1.0), "rate must be a positive number"),
        (lambda a, m: m.pop("max_speed"), "max_speed must be a positive number, got None"),
        (lambda a, m: m["params"].__setitem__("n_asymmetric", 5), "2 asymmetric terms stored, the parameters say 5"),
        (lambda a, m: a.__setitem__("weights", a["weights"] * 2), "not a valid CLF-DM model"),
    ],
)
def test_clfdm_load_refuses_bad_fields(fitted, tmp_path, change, match):
    path = fitted[0].save(tmp_path / "clf.npz")
    bad = _tampered(path, tmp_path, change)
    with pytest.raises(LfdFileError, match=match) as info:
        CLFDM.load(bad)
    assert str(bad) in str(info.value) and "\n" not in str(info.value)


def test_load_model_dispatches_on_the_schema(fitted, tmp_path):
    clf, ds, _ = fitted
    mix = Mixture(np.array([0.4, 0.6]), np.zeros((2, 2)), np.stack([np.eye(2), 2 * np.eye(2)]), ["t", "x"])
    tp = TaskParameterizedMixture(
        np.ones(1), np.zeros((1, 2, 3)), np.tile(np.eye(3), (1, 2, 1, 1)), ["t", "x", "y"], ["start", "goal"]
    )
    files = {
        Mixture: mix.save(tmp_path / "mix.npz"),
        StableDS: ds.save(tmp_path / "ds.npz"),
        CLFDM: clf.save(tmp_path / "clf.npz"),
        TaskParameterizedMixture: tp.save(tmp_path / "tp.npz"),
    }
    assert set(files) == set(MODEL_CLASSES.values())
    pts = np.random.default_rng(2).normal(size=(20, 2))
    for cls, path in files.items():
        model = load_model(path)
        assert type(model) is cls
    np.testing.assert_array_equal(load_model(files[StableDS]).predict(pts), ds.predict(pts))
    np.testing.assert_array_equal(load_model(files[CLFDM]).predict(pts), clf.predict(pts))
    np.testing.assert_array_equal(load_model(files[Mixture]).covariances, mix.covariances)
    assert load_model(files[TaskParameterizedMixture]).frame_names == ("start", "goal")


def test_load_model_refuses_what_is_not_a_model(tmp_path):
    atomic_write_npz(tmp_path / "demos.npz", "lfd.raw-demos/1", {"a": np.zeros(2)})
    with pytest.raises(LfdFileError, match=r"demos.npz: schema 'lfd.raw-demos/1' is not a model's; .*'lfd.clfdm/1'"):
        load_model(tmp_path / "demos.npz")
    np.savez(tmp_path / "plain.npz", a=np.zeros(2))
    with pytest.raises(LfdFileError, match="plain.npz: no schema field; .*'lfd.mixture/1'"):
        load_model(tmp_path / "plain.npz")
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(LfdFileError, match="text.npz: not a model file"):
        load_model(tmp_path / "text.npz")
    with pytest.raises(LfdFileError, match="missing.npz: no such file"):
        load_model(tmp_path / "missing.npz")
    with pytest.raises(LfdFileError, match="is a folder"):
        load_model(tmp_path)
    np.savez(tmp_path / "pickled.npz", __schema__=np.array([{"a": 1}], dtype=object))
    with pytest.raises(LfdFileError, match="pickled.npz: not a readable .npz file"):
        load_model(tmp_path / "pickled.npz")
    # a model schema with broken contents: the class's own check, still one line naming the file
    atomic_write_npz(tmp_path / "empty.npz", CLFDM_SCHEMA, {})
    with pytest.raises(LfdFileError, match="empty.npz: missing field"):
        load_model(tmp_path / "empty.npz")
