"""``lfd fit --model seds|lpvds|clfdm`` as a user runs it: CSV strokes in millimetres and a LASA shape through
``lfd import`` and ``lfd fit``, the model file read back by ``load_model`` in the data's units, the reach checked
with the model's own integration, the notes and warnings one line each, and the options of the other models
refused in one line."""

import json

import numpy as np
import pytest
from helpers import write_strokes

from lfd.cli.main import main
from lfd.data import RawDemos
from lfd.models.clf import CLFDM
from lfd.models.files import load_model
from lfd.models.stable import StableDS

#: Few components, samples and iterations: what is tested holds for any fit.
FAST = ["--components", "3", "--samples", "40", "--max-iter", "30"]


@pytest.fixture(scope="module")
def stroke_demos(tmp_path_factory):
    folder = tmp_path_factory.mktemp("strokes")
    demos = folder / "demos.npz"
    assert main(["import", *map(str, write_strokes(folder)), "--out", str(demos)]) == 0
    return demos


def fit(capsys, demos, out, *options):
    capsys.readouterr()
    code = main(["fit", "--demos", str(demos), "--out", str(out), *options])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_seds_on_csv_strokes_in_millimetres(stroke_demos, tmp_path, capsys):
    out = tmp_path / "seds.npz"
    code, stdout, stderr = fit(capsys, stroke_demos, out, "--model", "seds", *FAST)
    assert code == 0
    summary = json.loads(stdout)
    assert summary["model"] == "StableDS" and summary["method"] == "seds" and summary["n_demos"] == 5
    model = load_model(out)
    assert isinstance(model, StableDS) and model.lyapunov == "identity"
    assert model.info_["units"] == {"x": "mm", "y": "mm"} and model.info_["report"]["unit"] == "mm"
    assert model.info_["report"]["rate"] == pytest.approx(model.min_rate_) == pytest.approx(summary["rate"])
    # the strokes end at rest at (300, 0) mm: no warning; the model's target is there
    np.testing.assert_allclose(model.target_, [300.0, 0.0], atol=1.0)
    lines = stderr.strip().splitlines()
    assert len(lines) == 2 and "warning" not in stderr
    assert lines[0].startswith("lfd fit: preprocessing: savgol filter") and "idle start trimmed" in lines[0]
    assert lines[1].startswith(f"lfd fit: seds: guaranteed rate {summary['rate']:.3g}/s")
    assert f"after {summary['time_to_reach']:.3g} s from every demonstration's start" in lines[1]


def test_clfdm_on_csv_strokes_in_millimetres(stroke_demos, tmp_path, capsys):
    out = tmp_path / "clfdm.npz"
    code, stdout, _ = fit(capsys, stroke_demos, out, "--model", "clfdm", *FAST)
    assert code == 0
    summary = json.loads(stdout)
    model = load_model(out)
    assert isinstance(model, CLFDM) and model.n_components == 3
    assert model.info_["units"] == {"x": "mm", "y": "mm"} and summary["units"] == {"x": "mm", "y": "mm"}
    assert model.min_rate_ == pytest.approx(summary["rate"])


def test_clfdm_on_lasa_reaches_one_percent_of_the_extent_from_every_start(tmp_path, capsys):
    demos, out = tmp_path / "sshape.npz", tmp_path / "clfdm.npz"
    assert main(["import", "lasa:Sshape", "--out", str(demos)]) == 0
    code, stdout, stderr = fit(capsys, demos, out, "--model", "clfdm", *FAST)
    assert code == 0
    summary = json.loads(stdout)
    # LASA's recordings stop on arrival, moving: one warning line with the speeds
    warning = [line for line in stderr.splitlines() if "warning" in line]
    assert len(warning) == 1 and warning[0].startswith("lfd fit: warning: the demonstrations end at up to")
    model = load_model(out)
    raw = RawDemos.load(demos)
    positions = np.vstack([d.channels(["x", "y"]) for d in raw])
    extent = float(np.ptp(positions, axis=0).max())  # of the recorded demonstrations, not the model's record
    assert summary["extent"] == pytest.approx(extent, rel=0.02)
    starts = np.array([d.channels(["x", "y"])[0] for d in raw])
    traj = model.integrate(starts, summary["horizon"], summary["horizon"] / 150)
    assert np.linalg.norm(traj[-1] - model.target_, axis=1).max() <= 0.01 * extent
    assert model.info_["units"] == {"x": "mm", "y": "mm"}


@pytest.mark.parametrize(
    "options, message",
    [
        (
            ["--model", "seds", "--k-max", "4", "--folds", "3"],
            "--k-max, --folds: options of --model gmm (the mixture's choice of K and its data matrix), not of "
            "--model seds",
        ),
        (["--model", "lpvds", "--variables", "t", "position"], "--variables: an option of --model gmm"),
        (["--model", "clfdm", "--layouts"], "--layouts: an option of --model gmm"),
        (["--model", "seds", "--method", "bic"], "--method: an option of --model gmm"),
        (["--horizon", "2"], "--horizon: an option of --model seds, lpvds or clfdm, not of --model gmm"),
        (["--columns", "x", "y", "--max-iter", "5"], "--columns, --max-iter: options of --model seds"),
        (["--model", "seds", "--columns", "x", "z"], "demo 0 has no channel 'z' (channels: x, y)"),
        (["--model", "seds", "--target", "1", "2", "3"], "target must be 2 finite numbers (x, y), got [1.0, 2.0, 3.0]"),
        (["--model", "seds", "--horizon", "0"], "argument --horizon: expected a positive number, got 0"),
        (["--model", "dmp"], "argument --model: invalid choice: 'dmp'"),
    ],
)
def test_options_of_another_model_are_one_line(stroke_demos, tmp_path, capsys, options, message):
    out = tmp_path / "model.npz"
    code, stdout, stderr = fit(capsys, stroke_demos, out, *options)
    assert code == 2 and stdout == ""
    assert stderr.count("\n") == 1 and stderr.startswith("lfd fit: error: ") and message in stderr
    assert not out.exists()
