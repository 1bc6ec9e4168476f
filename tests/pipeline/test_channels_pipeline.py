"""One pipeline for any source: channels by name through preprocessing, the data matrix, EM, GMR, the reference
check and the figures -- the simulator's Turtlebot layout is one layout among others, in any channel order."""

import numpy as np
import pytest
from synthetic import TASKS, make_demo, samples_of

from lfd import pipeline
from lfd.data import ProcessedDemos, RawDemos
from lfd.data.matrix import build_data_matrix
from lfd.data.preprocess import PreprocessError, preprocess_demos
from lfd.data.sources.csv import read_csv
from lfd.evaluation.control_check import reference_check
from lfd.viz import viewer


def test_a_list_a_set_and_any_channel_order_give_the_same_numbers():
    demos = [make_demo(1, seed=s, noise=0.003) for s in range(4)]
    raw = RawDemos(demos, {"task": "task1"})
    shuffled = RawDemos([d.replace(values=d.values[:, ::-1], names=d.names[::-1], units=d.units[::-1]) for d in raw])
    a = pipeline.preprocess(demos, n_samples=60)
    b = pipeline.preprocess(raw, n_samples=60)
    c = pipeline.preprocess(shuffled, n_samples=60)
    assert isinstance(a, ProcessedDemos) and isinstance(b, ProcessedDemos)
    assert (
        b.meta == {"task": "task1", "preprocessing": b[0].meta["preprocess"]}
        and b.meta["preprocessing"]["n_samples"] == 60
    )
    # The stage keeps each demo's own axis rescaled onto 0 .. T, list or set; the data layer's set path puts every
    # demo on demo 0's axis, which is the same to rounding.
    on_demo_0 = preprocess_demos(raw, n_samples=60, filter=pipeline.default("filter"))
    for x, y, z, w in zip(a, b, c, on_demo_0):
        np.testing.assert_array_equal(x.time, y.time)
        np.testing.assert_array_equal(x.values, y.values)  # every channel, bit for bit
        np.testing.assert_array_equal(y.channels(list(y.names)), z.channels(list(y.names)))
        np.testing.assert_array_equal(x.streams["commands"].values, y.streams["commands"].values)
        assert x.meta == y.meta and x.meta["trim"] == z.meta["trim"]
        np.testing.assert_array_equal(w.values, x.values)
        np.testing.assert_allclose(w.time, x.time, rtol=0, atol=1e-12)
        assert np.array_equal(w.time, on_demo_0[0].time)
    fa, fb = pipeline.fit(a, n_components=3), pipeline.fit(c, n_components=3)
    assert fa.data.columns == fb.data.columns and fb.mixture.info["map_names"] == fa.mixture.info["map_names"]
    np.testing.assert_allclose(fb.data.X, fa.data.X, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fb.mixture.means, fa.mixture.means, rtol=1e-8, atol=1e-8)
    goal = TASKS[1]["goal"]
    check_a, _ = reference_check(demos[1], fa.mixture, goal)
    check_c, _ = reference_check(shuffled[1], fa.mixture, goal)  # the raw demo as channels, same model
    assert check_c == check_a


def _write_quarter_circles(folder, n=5, seed=0):
    """Quarter circles of radius 300 mm at 50 Hz, 4-6 s of motion between 1 s still at each end, 0.3 mm noise."""
    rng = np.random.default_rng(seed)
    motions = []
    for i in range(n):
        motion = rng.uniform(4.0, 6.0)
        t = np.arange(0.0, motion + 2.0, 0.02)
        phase = np.clip((t - 1.0) / motion, 0.0, 1.0)
        s = 0.5 - 0.5 * np.cos(np.pi * phase)  # smooth start and stop
        r = 300.0 + rng.normal(0.0, 5.0)
        x = r * np.cos(0.5 * np.pi * s) + rng.normal(0.0, 0.3, len(t))
        y = r * np.sin(0.5 * np.pi * s) + rng.normal(0.0, 0.3, len(t))
        rows = "\n".join(f"{a:.3f},{b:.4f},{c:.4f}" for a, b, c in zip(t, x, y))
        (folder / f"demo{i}.csv").write_text("t [s],x [mm],y [mm]\n" + rows + "\n")
        motions.append(motion)
    return motions


def test_a_csv_of_t_x_y_in_mm_goes_through_the_same_stages(tmp_path):
    motions = _write_quarter_circles(tmp_path)
    raw = read_csv(sorted(tmp_path.glob("demo*.csv")))
    processed = preprocess_demos(raw, n_samples=80, filter="savgol", idle_source="position")
    # The SI speed threshold (0.02 m/s) meets positions in mm: the still ends go, the motion stays.
    for d, motion in zip(processed, motions):
        assert 0.8 * motion < d.meta["duration"] < motion + 0.1
    result = pipeline.fit(processed, n_components=4, variables=("t", "position", "velocity"))
    assert result.data.columns == ("t", "x", "y", "vx", "vy") and result.mixture.info["map_names"] == []
    retrieval = pipeline.retrieve(result.mixture)
    assert pipeline.retrieval_rmse(retrieval, processed) < 10.0  # mm, on a 300 mm radius with 5 mm spread
    start, end = retrieval.mean[0, retrieval.position], retrieval.mean[-1, retrieval.position]
    assert np.hypot(*(start - [300.0, 0.0])) < 25.0 and np.hypot(*(end - [0.0, 300.0])) < 25.0

    from matplotlib.figure import Figure

    from lfd.viz.demos import draw_demos
    from lfd.viz.learning import plot_preprocessing

    fig = plot_preprocessing(raw, processed, fields=("x", "y"))
    assert fig.axes[0].get_ylabel() == "x [mm]"
    draw_demos(Figure().subplots(), list(raw))  # no heading channel: a dot, no arrow
    from lfd.viz import recording as record

    with record.open_recording(tmp_path / "run", "01_demonstrations") as rec:
        rec.log_demos(raw)
        rec.log_demos(processed, kind="processed")
        rec.log_demo_timeseries(processed[0], 0)
    entities = set(viewer.read_recording(record.recording_files(tmp_path / "run")).entities)
    assert {"world/demos/raw/4", "world/demos/processed/0", "world/demos/processed/0/now"} <= entities

    with pytest.raises(PreprocessError, match=r"variable 'goal_delta' needs channel\(s\) \['goal_dx', 'goal_dy'\]"):
        build_data_matrix(processed, ("t", "goal_delta"))
    with pytest.raises(PreprocessError, match=r"unknown variable name\(s\) \['z'\]"):
        build_data_matrix(processed, ("t", "z"))
    with pytest.raises(
        PreprocessError,
        match=r"demo 0: the idle trim on the controls .* needs channel\(s\) "
        r"\['v', 'omega'\]; the demo has \['x', 'y'\]",
    ):
        preprocess_demos(raw, n_samples=80, filter=None)
    in_pixels = RawDemos([d.replace(units=("px", "px")) for d in raw])
    with pytest.raises(PreprocessError, match=r"demo 0: channel 'x' is in 'px', which the idle thresholds"):
        preprocess_demos(in_pixels, n_samples=80, filter=None, idle_source="position")
    kept = preprocess_demos(in_pixels, n_samples=80, filter=None, idle_source=None)  # no trim: any unit
    assert kept.unit("x") == "px" and kept[0].meta["duration"] == pytest.approx(raw[0].duration)


def test_the_data_matrix_is_the_one_the_ten_sample_columns_give_bit_for_bit():
    """The paper's variables built by hand from the ten sample columns (t and the Turtlebot channels), as before
    channels had names: same values and the same memory layout, so EM rounds alike and every model and metric stays
    what it was."""
    from lfd.data.matrix import DataMatrix
    from lfd.models.gmm import GMMEstimator

    processed = pipeline.preprocess([make_demo(2, seed=s, noise=0.003) for s in range(4)], n_samples=60)
    data = build_data_matrix(processed)
    blocks = []
    for d in processed:
        s = samples_of(d)
        t = s[:, 0]
        blocks.append(
            np.hstack([t[:, None], s[:, [1, 2]], np.gradient(s[:, [1, 2]], t, axis=0), s[:, [6]], s[:, [8, 9]]])
        )
    by_hand = DataMatrix(np.vstack(blocks), data.columns, data.demo_index, data.variables)
    np.testing.assert_array_equal(data.X, by_hand.X)
    assert data.X.strides == by_hand.X.strides
    ours = GMMEstimator(5, random_state=0).fit(data).mixture_
    theirs = GMMEstimator(5, random_state=0).fit(by_hand).mixture_
    np.testing.assert_array_equal(ours.means, theirs.means)
    np.testing.assert_array_equal(ours.covariances, theirs.covariances)
