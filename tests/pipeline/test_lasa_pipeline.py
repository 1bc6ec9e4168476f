"""LASA through the channel pipeline: nothing distorted, metrics against oracles, GMR against the gmr package,
and notebook 07 through its sweep file on two shapes."""

import json
from pathlib import Path

import numpy as np
import pytest

from lfd.data import ProcessedDemos, RawDemos
from lfd.data.preprocess import PreprocessError, preprocess_demos
from lfd.data.sources import lasa as source
from lfd.metrics import swept_error_area
from lfd.studies import lasa_gmr as lasa

SHAPES = ("Angle", "Sine", "Khamesh")


def test_swept_error_area_against_geometry():
    s = np.linspace(0, 3.0, 31)
    line = np.column_stack([s, np.zeros_like(s)])
    assert swept_error_area(line + [0, 0.5], line) == pytest.approx(1.5)  # a 3 x 0.5 strip
    assert swept_error_area(line, line) == 0.0
    # crossing paths: two triangles of base 1.5 and height 0.5 each, not their signed difference
    tilted = np.column_stack([s, 0.5 - s / 3])
    assert swept_error_area(tilted, line) == pytest.approx(2 * 0.5 * 1.5 * 0.5 / 2 * 2, rel=0.02)
    with pytest.raises(ValueError, match="two paths of one shape"):
        swept_error_area(line, line[:-1])


def test_preprocessing_moves_no_start_or_end_and_trims_in_the_datas_units():
    raw = source.load_shape("Angle")
    processed = preprocess_demos(raw, n_samples=200, filter=None, idle_source=None)
    assert isinstance(processed, ProcessedDemos) and processed.unit("x") == "mm" and len(processed[0]) == 200
    for a, b in zip(raw, processed):
        np.testing.assert_array_equal(b.channels(["x", "y"])[[0, -1]], a.channels(["x", "y"])[[0, -1]])
        assert b.meta["duration"] == pytest.approx(a.duration)
    np.testing.assert_allclose(processed[0].time[-1], np.mean([d.duration for d in raw]))
    # The idle trim's SI threshold (m/s) meets the positions in mm: the same demos in metres trim alike.
    in_m = RawDemos(
        [d.replace(values=d.values / 1000.0, units=tuple(u.replace("mm", "m") for u in d.units)) for d in raw]
    )
    options = dict(
        n_samples=50, filter="savgol", filter_options={"window": 0.05}, idle_source="position", idle_speed=0.02
    )
    trimmed_mm, trimmed_m = preprocess_demos(raw, **options), preprocess_demos(in_m, **options)
    assert [d.meta["trim"] for d in trimmed_mm] == [d.meta["trim"] for d in trimmed_m]
    assert any(d.meta["trim"][1] < r.time[-1] for d, r in zip(trimmed_mm, raw))  # it trims something
    np.testing.assert_allclose(trimmed_mm[3].values / 1000.0, trimmed_m[3].values, rtol=1e-12, atol=1e-12)
    with pytest.raises(
        PreprocessError,
        match=r"demo 0: the idle trim on the controls .* needs channel\(s\) "
        r"\['v', 'omega'\]",
    ):
        preprocess_demos(raw, n_samples=50, filter=None)


def test_time_driven_gmr_against_the_gmr_package():
    from gmr import GMM

    # small K and few samples: the gmr package's EM is pure numpy and slow; same data, same K on both sides
    ours, theirs = [], []
    for name in SHAPES:
        r = lasa.learn_shape(name, 5, n_samples=50)
        X = np.vstack(r.processed.channels(["t", "x", "y"]))
        peer = GMM(n_components=5, random_state=0).from_samples(X, n_iter=50)
        theirs.append(lasa.score(r.processed, peer.predict(np.array([0]), r.time[:, None]))["rmse"])
        ours.append(r.metrics["rmse"])
        assert r.metrics["rmse"] < 0.1 * np.ptp(X[:, 1:], axis=0).max()  # the shape is learned at all
        assert r.metrics["dtw"] <= r.metrics["rmse"] * 1.5 and r.metrics["swept_area"] > 0
    assert np.median(ours) <= 1.05 * np.median(theirs)


def test_lasa_sweep_file_runs_notebook_07_and_reports_its_medians(tmp_path, lfd_kernel):
    """params/lasa.yaml: 5 K x 3 seeds of notebook 07; the same file cut to one run on two shapes executes, and
    its report's columns are the medians notebook 07 writes."""
    import csv

    import yaml

    from lfd.sweep import load_sweep, run_sweep

    root = Path(__file__).resolve().parents[2]
    sweep = load_sweep(root / "params" / "lasa.yaml")
    assert len(sweep.runs) == 15 and {r.parameters["lasa_k"] for r in sweep.runs} == {4, 6, 8, 10, 12}
    spec = yaml.safe_load((root / "params" / "lasa.yaml").read_text())
    spec.update(
        notebooks_dir=str(root / "notebooks"),
        grid={"lasa_k": [5], "seed": [0]},
        parameters={"lasa_shapes": "Line,Sine", "lasa_samples": 60},
    )
    (tmp_path / "lasa.yaml").write_text(yaml.safe_dump(spec, allow_unicode=True))
    assert run_sweep(tmp_path / "lasa.yaml", jobs=1, results_root=tmp_path / "results", progress=False) == 0
    run = tmp_path / "results" / "lasa" / "lasa-K5-s0"
    metrics = json.loads((run / "metrics.json").read_text())["07_lasa"]
    assert metrics["n_shapes"] == 2 and set(metrics["rmse"]) == {"Line", "Sine"}
    assert metrics["median_rmse"] == pytest.approx(np.median(list(metrics["rmse"].values())))
    assert (run / "lasa_metrics.csv").read_text().startswith("shape,rmse_mm")
    assert (run / "figures" / "lasa_shapes.png").is_file()
    with open(tmp_path / "results" / "lasa" / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 1 and rows[0]["lasa_k"] == "5"
    assert float(rows[0]["07_lasa.median_rmse:mean"]) == pytest.approx(metrics["median_rmse"])
    assert "median RMSE [mm]" in (tmp_path / "results" / "lasa" / "summary.md").read_text()
