"""A user's own demonstrations end to end: CSV files of t [s], x [mm], y [mm] (and LASA's shapes) through
``lfd import``, ``lfd fit`` and notebooks 01-05, in their own units."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import REST, stroke, write_strokes

from lfd import fit_from_demos, pipeline
from lfd.cli.main import main
from lfd.data import Demonstration, RawDemos
from lfd.data.preprocess import default_window, describe_preprocessing, idle_source_for, preprocess_demos
from lfd.data.sources.csv import read_csv
from lfd.models.mixture import Mixture
from lfd.params import ParameterError
from lfd.pipeline import artifacts
from lfd.sweep import run_sweep
from lfd.world.maps import load_map

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def strokes(tmp_path_factory):
    return write_strokes(tmp_path_factory.mktemp("strokes"))


def test_the_channels_choose_the_idle_trim():
    xy = Demonstration(np.arange(5.0), np.zeros((5, 2)), ("x", "y"), ("mm", "mm"))
    robot = Demonstration(np.arange(5.0), np.zeros((5, 4)), ("x", "y", "v", "omega"), ("m", "m", "m/s", "rad/s"))
    pixels = Demonstration(np.arange(5.0), np.zeros((5, 2)), ("x", "y"), ("px", "px"))
    angles = Demonstration(np.arange(5.0), np.zeros((5, 2)), ("q1", "q2"), ("rad", "rad"))
    assert idle_source_for(robot)[0] == "controls"
    assert idle_source_for(xy)[0] == "position"
    assert idle_source_for(pixels) == (None, idle_source_for(pixels)[1]) and "'px'" in idle_source_for(pixels)[1]
    assert idle_source_for(angles)[0] is None


def test_the_default_window_is_the_robots_or_a_tenth_of_the_shortest_demo():
    assert default_window([15.0, 30.0]) == 0.9
    assert default_window([3.0, 20.0]) == pytest.approx(0.3)


def test_thresholds_are_converted_to_the_channels_units():
    """The same strokes in mm and in m are trimmed at the same samples: 0.02 m/s is 20 mm/s."""
    rng_mm, rng_m = np.random.default_rng(1), np.random.default_rng(1)
    mm = [
        Demonstration(t, np.column_stack([x, y]), ("x", "y"), ("mm", "mm"))
        for t, x, y, _ in (stroke(k, rng_mm) for k in range(3))
    ]
    m = [
        Demonstration(t, np.column_stack([x, y]), ("x", "y"), ("m", "m"))
        for t, x, y, _ in (stroke(k, rng_m, 1e-3) for k in range(3))
    ]
    a = preprocess_demos(mm, n_samples=40, filter="savgol", idle_source="auto")
    b = preprocess_demos(m, n_samples=40, filter="savgol", idle_source="auto")
    assert [d.meta["trim"] for d in a] == [d.meta["trim"] for d in b]
    assert np.allclose(a[0].values * 1e-3, b[0].values)
    assert "speed >= 20 mm/s" in describe_preprocessing(a[0].meta["preprocess"], mm[0])
    assert "speed >= 0.02 m/s" in describe_preprocessing(b[0].meta["preprocess"], m[0])


def test_fit_from_demos_on_positions_alone(strokes):
    raw = read_csv(strokes)
    result = fit_from_demos(raw, n_components=4, n_samples=50)
    info = result.mixture.info
    assert info["variables"] == ["t", "position", "velocity"]
    assert info["units"] == {"t": "s", "x": "mm", "y": "mm", "vx": "mm/s", "vy": "mm/s"}
    assert info["preprocess"]["idle_source"] == "position"
    # The rests are gone: each demo keeps its motion and less than the filter's half window of rest.
    rng = np.random.default_rng(0)
    motion = np.array([stroke(k, rng)[3] for k in range(len(strokes))])
    kept = np.array([d.meta["duration"] for d in result.processed])
    raw_durations = np.array([d.duration for d in raw])
    assert np.all(kept < raw_durations - 1.5 * REST) and np.all(kept > 0.8 * motion)


def test_the_closed_loop_refuses_a_model_of_millimetre_data(strokes):
    """The Turtlebot drives in metres: a model of a user's mm strokes is refused in one line naming its columns,
    rather than failing inside a policy."""
    mixture = fit_from_demos(read_csv(strokes), n_components=2, n_samples=30).mixture
    with pytest.raises(ParameterError) as err:
        pipeline.closed_loop(load_map("task1"), mixture, [("static", "demo", 1)])
    message = str(err.value)
    assert "\n" not in message and "x [mm]" in message and "in m" in message


def test_lfd_fit_on_imported_csv_files_prints_its_choice(strokes, tmp_path, capsys):
    demos, model = tmp_path / "demos.npz", tmp_path / "model.npz"
    assert main(["import", *map(str, strokes), "--out", str(demos)]) == 0
    capsys.readouterr()
    assert main(["fit", "--demos", str(demos), "--out", str(model), "--components", "4", "--samples", "50"]) == 0
    out, err = capsys.readouterr()
    summary = json.loads(out)
    assert summary["units"]["x"] == "mm" and summary["variables"] == ["t", "position", "velocity"]
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lfd fit: preprocessing: savgol filter over 0.399 s")
    assert "idle ends trimmed on the positions (moving: speed >= 20 mm/s)" in lines[0]
    assert Mixture.load(model).info["units"]["vx"] == "mm/s"
    # --idle none keeps the rests: the time axis is the raw demos' mean duration.
    assert main(["fit", "--demos", str(demos), "--out", str(model), "--components", "4", "--idle", "none"]) == 0
    raw = RawDemos.load(demos)
    assert json.loads(capsys.readouterr().out)["duration"] == pytest.approx(np.mean([d.duration for d in raw]))


def test_lfd_fit_on_lasa(tmp_path, capsys):
    demos, model = tmp_path / "sshape.npz", tmp_path / "model.npz"
    assert main(["import", "lasa:Sshape", "--out", str(demos)]) == 0
    assert main(["fit", "--demos", str(demos), "--out", str(model), "--components", "5", "--samples", "50"]) == 0
    info = Mixture.load(model).info
    assert info["units"]["x"] == "mm" and info["channels"]["vx"] == "mm/s"
    assert info["preprocess"]["idle_source"] == "position"


def test_the_robots_demonstrations_still_trim_on_the_controls():
    t = np.arange(0.0, 20.0, 0.1)
    moving = (t > 2.0) & (t < 18.0)
    v = np.where(moving, 0.3, 0.0)
    x = np.cumsum(v) * 0.1
    names, units = ("x", "y", "v", "omega"), ("m", "m", "m/s", "rad/s")
    demos = [Demonstration(t, np.column_stack([x, 0 * x, v, 0 * v]), names, units) for _ in range(2)]
    out = preprocess_demos(demos, n_samples=20, filter="savgol", idle_source="auto")
    assert out[0].meta["preprocess"]["idle_source"] == "controls" and out[0].meta["preprocess"]["window"] == 0.9
    assert out[0].meta["trim"][0] == pytest.approx(2.1) and out[0].meta["trim"][1] == pytest.approx(17.9)


def test_a_warning_is_one_line(tmp_path, capsys, strokes):
    demos = tmp_path / "demos.npz"
    main(["import", *map(str, strokes), "--out", str(demos)])
    capsys.readouterr()
    # K = 1..2 on an S-curve: the selection's "largest of the range" warning.
    code = main(["fit", "--demos", str(demos), "--out", str(tmp_path / "m.npz"), "--k-min", "1", "--k-max", "2"])
    assert code == 0
    warning = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert warning and all(line.startswith("lfd fit: warning: chosen K=2 is the largest") for line in warning)


def test_notebooks_01_to_05_on_a_csv_source_in_millimetres(strokes, tmp_path, lfd_kernel):
    """As ``lfd sweep`` runs them: one kernel for the five notebooks, its namespace reset between them (where each
    notebook in a kernel of its own started five kernels and imported lfd five times)."""
    source = str(strokes[0].parent / "stroke*.csv")
    params = {"source": source, "n_demos": 4, "n_heldout": 1, "n_samples": 40, "n_components": 3}
    names = ["01_demonstrations", "02_preprocessing", "03_gmm_encoding", "04_gmr_retrieval", "05_control_policy"]
    sweep_file = tmp_path / "own.yaml"
    sweep_file.write_text(yaml.safe_dump({"notebooks": names, "run_name": "run", "parameters": params}))
    failed = run_sweep(sweep_file, jobs=1, results_root=tmp_path, progress=False, report=False)
    run = tmp_path / "own" / "run"
    assert failed == 0, json.loads((run / "run.json").read_text())["error"]
    metrics = artifacts.read_metrics(run)
    assert set(metrics) == set(names)
    assert metrics["01_demonstrations"]["path_length_mean"] > 600  # mm: the 300 mm S-curves are ~620 mm long
    assert metrics["02_preprocessing"]["idle_trimmed_mean"] > 1.5 * REST
    # The GMR mean follows the strokes to within a few millimetres (the demos differ by up to 16 mm in y).
    assert metrics["04_gmr_retrieval"]["train_rmse"] < 12.0
    # The control law along a stroke, against the controls its path implies: the same speed profile.
    assert metrics["05_control_policy"]["corr_v"] > 0.95
    assert metrics["05_control_policy"]["path_rmse"] < 30.0  # mm, on a 300 mm stroke
    text = (run / "04_gmr_retrieval.ipynb").read_text()
    assert "mm" in text and " m," not in text.split("position sigma")[1][:60]
    assert {p.name for p in (run / "figures").iterdir()} >= {
        "fig05_06_demos.png",
        "gmm_components.png",
        "gmr_tube.png",
        "fig12_controls.png",
    }
