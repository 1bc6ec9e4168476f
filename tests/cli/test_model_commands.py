"""``lfd predict`` and ``lfd plot`` as a user runs them: GMR answers equal closed-form Gaussian conditioning, the
JSON and CSV forms agree, a stable model's (StableDS, CLF-DM) answers are its own, every bad query is one line and
writes nothing; and end to end on a user's own CSV files and on LASA's S shape, ``lfd import`` -> ``lfd fit`` ->
``lfd predict`` -> ``lfd plot``, in millimetres."""

import csv
import io
import json
import subprocess
import sys
import warnings

import numpy as np
import pytest
from helpers import gaussian_mixture, small_stable_ds, stroke_curve, write_strokes
from PIL import Image

from lfd.cli.main import main
from lfd.data.demos import Demonstration, RawDemos
from lfd.models.clf import CLFDM
from lfd.models.mixture import Mixture
from lfd.models.tpgmm import TaskParameterizedMixture
from lfd.viz.model import ds_figure, mixture_figure


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("models")
    mixture = gaussian_mixture()
    ds, starts = small_stable_ds()
    paths = {
        "mixture": mixture.save(root / "mixture.npz"),
        "bare": gaussian_mixture(units=False).save(root / "bare.npz"),
        "stable": ds.save(root / "stable.npz"),
        "tp.npz": TaskParameterizedMixture(
            np.ones(1), np.zeros((1, 2, 3)), np.tile(np.eye(3), (1, 2, 1, 1)), ["t", "x", "y"], ["start", "goal"]
        ).save(root / "tp.npz"),
        "root": root,
    }
    return paths, mixture, ds, starts


def run(argv, capsys):
    capsys.readouterr()  # what a module fixture printed is not this command's
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def conditional(mixture, inputs, outputs, X):
    """The oracle: the Gaussian closest to the mixture of the components' conditionals p(outputs | inputs = x),
    written out from the textbook formulas (Bishop 2006, eqs. 2.81-2.82; mixture moments)."""
    i = [mixture.columns.index(c) for c in inputs]
    o = [mixture.columns.index(c) for c in outputs]
    means, covs = [], []
    for x in np.atleast_2d(X):
        dens, mus, sigmas = [], [], []
        for w, mu, S in zip(mixture.weights, mixture.means, mixture.covariances):
            Sii, Soi, Soo = S[np.ix_(i, i)], S[np.ix_(o, i)], S[np.ix_(o, o)]
            d = x - mu[i]
            dens.append(w * np.exp(-0.5 * d @ np.linalg.solve(Sii, d)) / np.sqrt(np.linalg.det(2 * np.pi * Sii)))
            mus.append(mu[o] + Soi @ np.linalg.solve(Sii, d))
            sigmas.append(Soo - Soi @ np.linalg.solve(Sii, Soi.T))
        h = np.array(dens) / np.sum(dens)
        m = sum(hk * mk for hk, mk in zip(h, mus))
        means.append(m)
        covs.append(sum(hk * (Sk + np.outer(mk, mk)) for hk, Sk, mk in zip(h, sigmas, mus)) - np.outer(m, m))
    return np.array(means), np.array(covs)


@pytest.mark.parametrize(
    "given, at, inputs, outputs",
    [
        ([], ["0.3", "1.0", "1.7", "2.0"], ["t"], ["x", "y"]),
        (["--given", "position", "--outputs", "t"], ["20,5", "70,-10", "120,-30"], ["x", "y"], ["t"]),
    ],
)
def test_predict_is_gaussian_conditioning(files, capsys, given, at, inputs, outputs):
    paths, mixture, _, _ = files
    code, out, err = run(["predict", "--model", paths["mixture"], "--at", *at, *given], capsys)
    assert code == 0, err
    result = json.loads(out)
    assert (result["kind"], result["inputs"], result["outputs"]) == ("mixture", inputs, outputs)
    X = np.array(result["at"])
    np.testing.assert_array_equal(X, [[float(v) for v in q.split(",")] for q in at])
    mean, cov = conditional(mixture, inputs, outputs, X)
    np.testing.assert_allclose(result["mean"], mean, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(result["cov"], cov, rtol=1e-8, atol=1e-9)
    C = np.array(result["cov"])
    np.testing.assert_array_equal(C, np.swapaxes(C, 1, 2))
    assert np.linalg.eigvalsh(C).min() > 0
    assert result["units"] == {c: mixture.info["units"][c] for c in inputs + outputs}
    assert result["warnings"] == [] and err == ""


def test_csv_and_json_agree_and_inputs_file_is_the_same_query(files, capsys):
    paths, _, _, _ = files
    root = paths["root"]
    (root / "queries.csv").write_text("# query times\nt [s]\n0.25\n1.5\n")
    _, as_json, _ = run(["predict", "--model", paths["mixture"], "--at", "0.25", "1.5"], capsys)
    code, as_csv, err = run(
        ["predict", "--model", paths["mixture"], "--inputs", root / "queries.csv", "--format", "csv"], capsys
    )
    assert code == 0, err
    result = json.loads(as_json)
    rows = list(csv.reader(io.StringIO(as_csv)))
    assert rows[0] == ["t [s]", "x [mm]", "y [mm]", "cov(x,x) [mm^2]", "cov(x,y) [mm^2]", "cov(y,y) [mm^2]"]
    values = np.array(rows[1:], dtype=float)
    cov = np.array(result["cov"])
    # The same numbers, not merely close: both are written as the shortest round-trip decimal.
    np.testing.assert_array_equal(values[:, 0:1], result["at"])
    np.testing.assert_array_equal(values[:, 1:3], result["mean"])
    np.testing.assert_array_equal(values[:, 3:], cov[:, [0, 0, 1], [0, 1, 1]])
    # --out with a .csv suffix writes the CSV (atomically) and says so on stdout
    code, out, _ = run(["predict", "--model", paths["mixture"], "--at", "0.25", "1.5", "--out", root / "p.csv"], capsys)
    assert code == 0 and json.loads(out)["format"] == "csv"
    assert (root / "p.csv").read_text() == as_csv


def test_a_model_without_units_gets_bare_names(files, capsys):
    paths, _, _, _ = files
    code, out, _ = run(["predict", "--model", paths["bare"], "--at", "1", "--format", "csv"], capsys)
    assert code == 0
    assert out.splitlines()[0] == 't,x,y,"cov(x,x)","cov(x,y)","cov(y,y)"'


def test_a_time_outside_the_span_is_answered_with_a_warning(files, capsys):
    paths, mixture, _, _ = files
    # -0.25 is a query, not an option
    code, out, err = run(["predict", "--model", paths["mixture"], "--at", "1", "-0.25", "2.5"], capsys)
    assert code == 0
    result = json.loads(out)
    np.testing.assert_allclose(result["mean"], conditional(mixture, ["t"], ["x", "y"], [[1.0], [-0.25], [2.5]])[0])
    assert err.count("\n") == 1 and err.startswith(
        "lfd predict: warning: 2 queries outside the model's time span 0 .. 2 s (t = -0.25, 2.5)"
    )
    assert result["warnings"] == [err.removeprefix("lfd predict: warning: ").strip()]


def test_stable_model_velocities_and_trajectories_are_its_own(files, capsys):
    paths, _, ds, starts = files
    at = [f"{float(x)!r},{float(y)!r}" for x, y in starts]
    code, out, err = run(["predict", "--model", paths["stable"], "--at", *at], capsys)
    assert code == 0, err
    result = json.loads(out)
    assert (result["kind"], result["inputs"], result["outputs"]) == ("stable", ["x", "y"], ["vx", "vy"])
    assert result["units"] == {"x": "mm", "y": "mm", "vx": "mm/s", "vy": "mm/s"}
    np.testing.assert_array_equal(result["at"], starts)
    np.testing.assert_allclose(result["velocity"], ds.predict(starts), rtol=1e-12, atol=1e-12)

    code, out, err = run(["predict", "--model", paths["stable"], "--at", *at, "--duration", "2", "--dt", "0.1"], capsys)
    assert code == 0, err
    result = json.loads(out)
    np.testing.assert_allclose(result["t"], 0.1 * np.arange(21), atol=1e-12)
    np.testing.assert_allclose(result["paths"], np.swapaxes(ds.integrate(starts, 2.0, 0.1), 0, 1), rtol=1e-12)
    V = ds.lyapunov_function(np.array(result["paths"]).reshape(-1, 2)).reshape(len(starts), -1)
    assert np.all(np.diff(V, axis=1) < 0)  # the model's guarantee, on what the command returned

    code, out, _ = run(["predict", "--model", paths["stable"], "--at", at[0], "--format", "csv"], capsys)
    header, row = out.splitlines()
    assert header == "x [mm],y [mm],vx [mm/s],vy [mm/s]"
    np.testing.assert_array_equal(np.array(row.split(","), dtype=float)[2:], ds.predict(starts[:1])[0])


def bad_inputs(root):
    (root / "ms.csv").write_text("t [ms]\n100\n")
    (root / "text.csv").write_text("t [s]\n0.5\nsoon\n")
    (root / "nan.csv").write_text("t [s]\nnan\n")
    (root / "other.csv").write_text("x [mm]\n0\n")
    RawDemos([Demonstration(np.arange(3.0), np.zeros((3, 1)), ["x"], ["mm"])]).save(root / "demos.npz")


@pytest.mark.parametrize(
    "model, argv, message",
    [
        ("mixture", ["--at", "1,2"], "--at '1,2': 2 values for the 1 input (t)"),
        ("mixture", ["--given", "x", "y", "--at", "10"], "--at '10': 1 value for the 2 inputs (x, y); write each"),
        ("mixture", ["--at", "nan"], "--at 'nan': not a finite number"),
        ("mixture", ["--at", "one"], "--at 'one': not a number"),
        (
            "mixture",
            ["--given", "z", "--at", "1"],
            "--given: unknown variable or column 'z'; the model has columns t, x, y",
        ),
        ("mixture", ["--given", "t", "--outputs", "t", "--at", "1"], "are both input and output"),
        ("mixture", ["--inputs", "ms.csv"], "ms.csv: column 't' is in 'ms', the model's in 's'"),
        ("mixture", ["--inputs", "text.csv"], "text.csv: line 3, column 't' is 'soon', not a number"),
        ("mixture", ["--inputs", "nan.csv"], "nan.csv: line 2, column 't' is 'nan', not a finite number"),
        ("mixture", ["--inputs", "other.csv", "--given", "t"], "other.csv: no column 't' (columns: x)"),
        ("mixture", ["--inputs", "missing.csv"], "missing.csv: no such file"),
        ("mixture", ["--at", "1", "--duration", "2"], "--duration and --dt are for stable models"),
        ("stable", ["--at", "1,2", "--given", "x"], "--given and --outputs are for mixtures"),
        ("stable", ["--at", "1,2,3"], "--at '1,2,3': 3 values for the 2 inputs (x, y)"),
        ("stable", ["--at", "3,0", "--duration", "20", "--dt", "5"], "--dt 5 s is too large for this field"),
        ("demos.npz", ["--at", "1"], "demos.npz: schema 'lfd.raw-demos/1' is not a model's; model files have"),
        ("tp.npz", ["--at", "1"], "tp.npz: a task-parameterized mixture (lfd.tpmixture/1), whose queries need"),
        ("none.npz", ["--at", "1"], "none.npz: no such file"),
        ("mixture", [], "one of the arguments --at --inputs is required"),
        ("mixture", ["--at", "1", "--inputs", "ms.csv"], "argument --inputs: not allowed with argument --at"),
    ],
)
def test_bad_queries_are_one_line(files, capsys, monkeypatch, model, argv, message):
    paths, _, _, _ = files
    bad_inputs(paths["root"])
    monkeypatch.chdir(paths["root"])
    out_path = paths["root"] / "answers" / "p.json"
    code, out, err = run(["predict", "--model", paths.get(model, model), *argv, "--out", out_path], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("lfd predict: error: ") and message in err, err
    assert not out_path.parent.exists()  # nothing written, not even the folder


def test_plot_writes_a_png_with_the_units_on_its_axes(files, capsys):
    paths, _, _, _ = files
    root = paths["root"]
    code, out, err = run(["plot", "--model", paths["mixture"], "--out", root / "figs" / "mixture.png"], capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert (root / "figs" / "mixture.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert summary["axes"][0] == ["x [mm]", "y [mm]"]
    demos = RawDemos([Demonstration(np.arange(5.0), np.ones((5, 2)), ["x", "y"], ["m", "m"])])
    demos.save(root / "metres.npz")
    code, _, err = run(
        ["plot", "--model", paths["mixture"], "--demos", root / "metres.npz", "--out", root / "bad" / "m.png"], capsys
    )
    assert code == 2 and "metres.npz: the demonstrations' channel 'x' is in 'm', the model's in 'mm'" in err
    assert err.count("\n") == 1 and not (root / "bad").exists()
    code, _, err = run(["plot", "--model", paths["tp.npz"], "--out", root / "bad" / "m.png"], capsys)
    assert code == 2 and "a task-parameterized mixture" in err and not (root / "bad").exists()
    code, _, err = run(["plot", "--model", paths["mixture"], "--out", root / "m.jpg"], capsys)
    assert code == 2 and "the figure is written as .png, .svg, .pdf" in err


def test_predict_runs_as_a_program(files):
    paths, mixture, _, _ = files
    done = subprocess.run(
        [sys.executable, "-m", "lfd", "predict", "--model", str(paths["mixture"]), "--at", "0.7"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    np.testing.assert_allclose(json.loads(done.stdout)["mean"], conditional(mixture, ["t"], ["x", "y"], [[0.7]])[0])


# ---------------------------------------------------------------------------------------------------------------
# End to end on a user's own demonstrations and on LASA's: lfd import -> lfd fit -> lfd predict -> lfd plot

MM = {"t": "s", "x": "mm", "y": "mm", "vx": "mm/s", "vy": "mm/s"}


def assert_png(path):
    """A PNG file whose image decodes (not only its signature) to a figure's size."""
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as img:
        img.verify()
    with Image.open(path) as img:
        assert img.format == "PNG" and min(img.size) > 300


def axis_labels(fig):
    return [[ax.get_xlabel(), ax.get_ylabel()] for ax in fig.axes if ax.get_label() != "<colorbar>"]


def predict_over_time(model, capsys, n=25):
    """``lfd predict`` at n times over the model's whole time span: (result, times)."""
    times = np.linspace(0.0, Mixture.load(model).info["duration"], n)
    code, out, err = run(["predict", "--model", model, "--at", *map(repr, times.tolist())], capsys)
    assert code == 0 and err == "", err
    result = json.loads(out)
    np.testing.assert_array_equal(np.array(result["at"])[:, 0], times)
    assert result["units"] == MM and result["outputs"] == ["x", "y", "vx", "vy"] and result["warnings"] == []
    C = np.array(result["cov"])
    np.testing.assert_array_equal(C, np.swapaxes(C, 1, 2))
    assert np.linalg.eigvalsh(C).min() > 0
    return result, times


def plot_mixture(model, demos, capsys):
    """``lfd plot`` of a fitted mixture with its demonstrations: the PNG and its axes, in mm, s and mm/s."""
    png = model.parent / "figures" / "model.png"
    code, out, err = run(["plot", "--model", model, "--demos", demos, "--out", png], capsys)
    assert code == 0, err
    assert_png(png)
    labels = axis_labels(mixture_figure(Mixture.load(model), RawDemos.load(demos)))
    assert labels == [["x [mm]", "y [mm]"], ["", "vx [mm/s]"], ["t [s]", "vy [mm/s]"]]
    assert json.loads(out)["axes"] == labels


@pytest.fixture(scope="module")
def strokes_fit(tmp_path_factory):
    root = tmp_path_factory.mktemp("own")
    demos, model = root / "demos.npz", root / "model.npz"
    assert main(["import", *map(str, write_strokes(root)), "--out", str(demos)]) == 0
    # 12 components: the GMR mean is piecewise nearly linear between components, fewer cut the S's bends.
    assert main(["fit", "--demos", str(demos), "--out", str(model), "--components", "12", "--samples", "50"]) == 0
    return demos, model


def test_own_csv_strokes_predicted_on_the_noise_free_curve(strokes_fit, capsys):
    demos, model = strokes_fit
    result, _ = predict_over_time(model, capsys)
    mean = np.array(result["mean"])
    curve = stroke_curve()
    dist = np.linalg.norm(mean[:, None, :2] - curve[None], axis=2)
    assert dist.min(axis=1).max() < 5.0  # mm, from demonstrations with 0.5 mm of noise
    # ... and along all of it in order, not at one point of it
    phase = dist.argmin(axis=1) / (len(curve) - 1)
    assert np.all(np.diff(phase) >= 0) and phase[0] < 0.05 and phase[-1] > 0.95
    # velocities in mm/s on the model's time axis: the noise-free strokes' peaks (smoothstep: 1.5 L / T; the
    # sine's 2 pi A 1.5 / T at mid-stroke), T their mean motion duration 3.4 s, within the trim's rescaling
    T = 3.4
    peaks = np.abs(mean[:, 2:]).max(axis=0)
    np.testing.assert_allclose(peaks, [1.5 * curve[-1, 0] / T, 2 * np.pi * curve[:, 1].max() * 1.5 / T], rtol=0.2)
    # the CSV form names the units in its header
    code, out, _ = run(["predict", "--model", model, "--at", "1.0", "--format", "csv"], capsys)
    assert code == 0
    header = next(csv.reader(io.StringIO(out)))
    assert header[:7] == ["t [s]", "x [mm]", "y [mm]", "vx [mm/s]", "vy [mm/s]", "cov(x,x) [mm^2]", "cov(x,y) [mm^2]"]
    assert "cov(x,vx) [mm*(mm/s)]" in header and header[-1] == "cov(vy,vy) [(mm/s)^2]"


def test_own_csv_strokes_plotted_in_millimetres(strokes_fit, capsys):
    demos, model = strokes_fit
    plot_mixture(model, demos, capsys)


@pytest.fixture(scope="module")
def lasa(tmp_path_factory):
    root = tmp_path_factory.mktemp("lasa")
    demos, model = root / "sshape.npz", root / "model.npz"
    assert main(["import", "lasa:Sshape", "--out", str(demos)]) == 0
    assert main(["fit", "--demos", str(demos), "--out", str(model), "--components", "5", "--samples", "50"]) == 0
    return demos, model


def test_lasa_sshape_predicted_on_its_mean_demonstration(lasa, capsys):
    demos, model = lasa
    result, _ = predict_over_time(model, capsys)
    mean = np.array(result["mean"])[:, :2]
    # LASA's demonstrations have 1000 samples each, evenly in time: their mean sample by sample is the shape
    P = np.array([d.channels(["x", "y"]) for d in RawDemos.load(demos)])
    shape = P.mean(axis=0)
    spread = np.linalg.norm(P - shape, axis=2).max()  # how far the demonstrations stray from it: 9 mm
    dist = np.linalg.norm(mean[:, None] - shape[None], axis=2).min(axis=1)
    assert dist.max() < 3.0 < spread
    # from the demonstrations' start to their common end (the idle trim takes only rest off the ends)
    assert np.linalg.norm(mean[0] - shape[0]) < 3.0 and np.linalg.norm(mean[-1] - shape[-1]) < 3.0


def test_lasa_sshape_plotted_in_millimetres(lasa, capsys):
    demos, model = lasa
    plot_mixture(model, demos, capsys)


@pytest.fixture(scope="module")
def lasa_clfdm(lasa):
    demos, _ = lasa
    raw = RawDemos.load(demos)
    # every tenth sample: 700 points are plenty for 3 components and keep the fit under a second
    few = RawDemos([d.replace(time=d.time[::10], values=d.values[::10]) for d in raw])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # LASA's demonstrations end still moving: CLFDM's NotAtRestWarning
        model = CLFDM(3, n_asymmetric=1, wsaqf={"max_iter": 40, "n_starts": 0}).fit(few)
    path = model.save(demos.parent / "clfdm.npz")
    return demos, path, model, np.array([d.channels(["x", "y"])[0] for d in raw])


def test_a_clfdm_fitted_on_lasa_answers_with_its_own_field(lasa_clfdm, capsys):
    demos, path, model, starts = lasa_clfdm
    at = [f"{x!r},{y!r}" for x, y in starts.tolist()]
    code, out, err = run(["predict", "--model", path, "--at", *at], capsys)
    assert code == 0, err
    result = json.loads(out)
    assert (result["kind"], result["inputs"], result["outputs"]) == ("clfdm", ["x", "y"], ["vx", "vy"])
    assert result["units"] == {"x": "mm", "y": "mm", "vx": "mm/s", "vy": "mm/s"}
    np.testing.assert_allclose(result["velocity"], model.predict(starts), rtol=1e-12, atol=1e-12)

    # 20 s: at this small fit's guaranteed rate (~0.5/s) V falls by e^-10 or more, the distance by e^-5 or more
    code, out, err = run(["predict", "--model", path, "--at", *at, "--duration", "20", "--dt", "0.1"], capsys)
    assert code == 0, err
    result = json.loads(out)
    paths = np.array(result["paths"])  # (starts, samples, 2)
    np.testing.assert_allclose(paths, np.swapaxes(model.integrate(starts, 20.0, 0.1), 0, 1), rtol=1e-12)
    V = model.lyapunov_(paths.reshape(-1, 2)).reshape(paths.shape[:2])
    assert np.all(np.diff(V, axis=1) < 0)
    # every path reaches the demonstrations' common end, which the model took as its target: home by the LASA
    # benchmark's rule, within 1 % of Sshape's 51 mm extent (from 60 mm away; not a guarantee at 10 s, a measure)
    assert np.linalg.norm(paths[:, -1] - model.target_, axis=1).max() < 0.5  # mm

    code, out, _ = run(["predict", "--model", path, "--at", at[0], "--duration", "1", "--format", "csv"], capsys)
    assert code == 0 and out.splitlines()[0] == "start,t [s],x [mm],y [mm]"


def test_a_clfdm_fitted_on_lasa_plotted_in_millimetres(lasa_clfdm, capsys):
    demos, path, model, _ = lasa_clfdm
    png = path.parent / "clfdm.png"
    code, out, err = run(["plot", "--model", path, "--demos", demos, "--out", png, "--duration", "1"], capsys)
    assert code == 0, err
    assert_png(png)
    summary = json.loads(out)
    assert summary["kind"] == "clfdm" and summary["n_demos"] == 7
    # the same figure's labels, drawn cheaply: they depend on the model's units, not on the rollouts or the grid
    fig = ds_figure(model, RawDemos.load(demos), duration=1.0, dt=0.25, n_grid=20, density=0.3)
    assert summary["axes"] == axis_labels(fig) == [["x [mm]", "y [mm]"]]
    (bar,) = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert bar.get_ylabel() == "speed [mm/s]"
