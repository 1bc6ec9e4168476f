"""LASA through the channel pipeline: nothing distorted, metrics against oracles, GMR against the gmr package,
and notebook 07 on two shapes."""
import json

import numpy as np
import pytest

from lfd import lasa
from lfd.data.process import process
from lfd.data.sources import lasa as source
from lfd.lasa_benchmark import swept_error_area

SHAPES = ("Angle", "Sine", "Khamesh")


def test_swept_error_area_against_geometry():
    s = np.linspace(0, 3.0, 31)
    line = np.column_stack([s, np.zeros_like(s)])
    assert swept_error_area(line + [0, 0.5], line) == pytest.approx(1.5)      # a 3 x 0.5 strip
    assert swept_error_area(line, line) == 0.0
    # crossing paths: two triangles of base 1.5 and height 0.5 each, not their signed difference
    tilted = np.column_stack([s, 0.5 - s / 3])
    assert swept_error_area(tilted, line) == pytest.approx(2 * 0.5 * 1.5 * 0.5 / 2 * 2, rel=0.02)
    with pytest.raises(ValueError, match="two paths of one shape"):
        swept_error_area(line, line[:-1])


def test_processing_moves_no_start_or_end():
    raw = source.load_shape("Angle")
    processed = process(raw, n_samples=200)
    assert processed.unit("x") == "mm" and len(processed[0]) == 200
    for a, b in zip(raw, processed):
        np.testing.assert_array_equal(b.channels(["x", "y"])[[0, -1]], a.channels(["x", "y"])[[0, -1]])
        assert b.meta["span"] == pytest.approx(a.duration)
    np.testing.assert_allclose(processed[0].time[-1], np.mean([d.duration for d in raw]))
    trimmed = process(raw, n_samples=50, idle_fraction=0.02, smooth=11)  # opt-in, in the data's own terms
    assert trimmed.meta["preprocessing"]["idle_fraction"] == 0.02 and len(trimmed[3]) == 50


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


def test_notebook_07_on_two_shapes(tmp_path, lfd_kernel):
    import papermill as pm

    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    pm.execute_notebook(str(root / "notebooks" / "07_lasa.ipynb"), str(tmp_path / "07.ipynb"),
                        parameters={"lasa_shapes": "Line,Sine", "lasa_k": 5, "lasa_samples": 60,
                                    "run_dir": str(tmp_path / "run")},
                        kernel_name="lfd", progress_bar=False, cwd=str(tmp_path))
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())["07_lasa"]
    assert metrics["n_shapes"] == 2 and set(metrics["rmse"]) == {"Line", "Sine"}
    assert (tmp_path / "run" / "lasa_metrics.csv").read_text().startswith("shape,rmse_mm")
    assert (tmp_path / "run" / "figures" / "lasa_shapes.png").is_file()
