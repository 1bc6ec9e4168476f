"""Preprocessing: zero-phase filters, idle trimming, resampling, DTW alignment, the data matrix, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import COL, SAMPLE_COLUMNS, commands_of, make_demo, make_demos, samples_of, turtlebot, with_samples

from lfd.data.matrix import build_data_matrix
from lfd.data.preprocess import (
    VARIABLES,
    PreprocessError,
    dtw_align,
    filter_demo,
    idle_window,
    preprocess_demos,
    resample,
    trim_idle,
)


@pytest.fixture(scope="module")
def raw():
    return make_demos(1, n_demos=5, seed=10, noise=0.003)


@pytest.fixture(scope="module")
def processed(raw):
    return preprocess_demos(raw, n_samples=120, filter="savgol")


def _signal_demo(t, columns: dict):
    samples = np.zeros((len(t), len(SAMPLE_COLUMNS)))
    samples[:, 0] = t
    for name, values in columns.items():
        samples[:, COL[name]] = values
    return turtlebot(samples, np.column_stack([t, np.zeros((len(t), 2))]), seed=0, map_name="synthetic")


@pytest.mark.parametrize("method, options", [("savgol", {}), ("butter", {"cutoff": 0.8, "order": 3})])
def test_filter_removes_noise_without_delay(method, options):
    t = np.arange(0.0, 30.0, 0.1)
    clean = np.sin(2 * np.pi * 0.1 * t) + 0.5 * np.sin(2 * np.pi * 0.23 * t)
    noisy = clean + np.random.default_rng(0).normal(0.0, 0.05, len(t))
    out = filter_demo(_signal_demo(t, {"x": noisy}), method, **options)["x"]
    assert np.sqrt(np.mean((out - clean) ** 2)) < 0.6 * np.sqrt(np.mean((noisy - clean) ** 2))
    # zero phase: the cross-correlation with the clean signal peaks at lag 0
    lags = np.arange(-10, 11)
    xcorr = [np.dot(np.roll(out, lag)[20:-20], clean[20:-20]) for lag in lags]
    assert lags[int(np.argmax(xcorr))] == 0


def test_filter_unwraps_heading_across_the_seam():
    t = np.arange(0.0, 10.0, 0.1)
    theta = np.pi - 0.3 + 0.1 * t  # crosses +pi at t = 3 s
    wrapped = (theta + np.pi) % (2 * np.pi) - np.pi
    out = filter_demo(_signal_demo(t, {"theta": wrapped}), "savgol")["theta"]
    assert np.abs(np.diff(out)).max() < 0.05
    np.testing.assert_allclose(out, theta, atol=1e-9)


def test_filter_rejects_bad_options():
    demo = make_demo(1, seed=1)
    with pytest.raises(PreprocessError, match="unknown filter method"):
        filter_demo(demo, "median")
    with pytest.raises(PreprocessError, match="Nyquist"):
        filter_demo(demo, "butter", cutoff=7.0)
    with pytest.raises(PreprocessError, match="cannot filter"):
        filter_demo(demo, "savgol", fields=("speed",))


@pytest.mark.parametrize("source", ["controls", "position"])
def test_trim_finds_the_motion_window(source):
    demo = make_demo(1, seed=3)  # noise-free: position differences are exact
    t0, t1 = idle_window(demo, source=source)
    moving_t = demo["t"][(np.abs(demo["v"]) > 0) | (np.abs(demo["omega"]) > 0)]
    assert abs(t0 - moving_t[0]) <= 0.1 + 1e-9 and abs(t1 - moving_t[-1]) <= 0.1 + 1e-9
    assert abs(t0 - demo.meta["idle_before"]) <= 0.15
    trimmed = trim_idle(demo, source=source)
    assert trimmed["t"][0] == 0.0
    np.testing.assert_allclose(trimmed.duration, t1 - t0)
    command_t = commands_of(trimmed)[:, 0]
    assert command_t.min() >= 0 and command_t.max() <= trimmed.duration + 1e-12


def test_trim_tolerates_odometry_noise():
    demo = make_demo(1, seed=4)
    rng = np.random.default_rng(0)
    samples = samples_of(demo)
    samples[:, [COL["v"], COL["omega"]]] += rng.normal(0.0, 0.006, (len(samples), 2))
    demo = with_samples(demo, samples)
    t0, t1 = idle_window(demo)
    assert abs(t0 - demo.meta["idle_before"]) <= 0.25
    assert abs((demo.duration - t1) - demo.meta["idle_after"]) <= 0.25


def test_trim_rejects_a_demo_that_never_moves():
    t = np.arange(0.0, 5.0, 0.1)
    with pytest.raises(PreprocessError, match="never moves"):
        trim_idle(_signal_demo(t, {"x": np.full(len(t), 1.0)}))


def test_resample_is_exact_on_linear_signals():
    t = np.sort(np.random.default_rng(1).uniform(0.0, 10.0, 80))
    demo = _signal_demo(t, {"x": 2.0 * t + 1.0, "y": -0.5 * t})
    out = resample(demo, 37)
    assert out.values.shape == (37, len(SAMPLE_COLUMNS) - 1) and out.names == demo.names
    np.testing.assert_allclose(out["t"], np.linspace(t[0], t[-1], 37))
    np.testing.assert_allclose(out["x"], 2.0 * out["t"] + 1.0, atol=1e-12)
    rescaled = resample(demo, 37, duration=4.0)
    np.testing.assert_allclose(rescaled["t"], np.linspace(0.0, 4.0, 37))
    np.testing.assert_allclose(rescaled["x"], out["x"])
    with pytest.raises(PreprocessError, match="n_samples"):
        resample(demo, 1)


def test_pipeline_common_time_axis_and_constraints(raw, processed):
    durations = np.array([d.meta["duration"] for d in processed])
    for r, p in zip(raw, processed):
        assert p.values.shape == (120, len(r.names)) and p.names == r.names
        np.testing.assert_allclose(p["t"], np.linspace(0.0, durations.mean(), 120), atol=1e-9)
        assert 0.0 < p.meta["duration"] < r.duration
        # the recorded motion lasted about the trimmed duration (idle time removed to within half a second)
        motion = r.duration - r.meta["idle_before"] - r.meta["idle_after"]
        assert abs(p.meta["duration"] - motion) < 0.5
        # linear zero-phase filters keep the goal constraint d_goal = g - x exactly
        np.testing.assert_allclose(p["goal_dx"] + p["x"], 5.0, atol=1e-9)
        np.testing.assert_allclose(p["goal_dy"] + p["y"], 3.0, atol=1e-9)
    data = build_data_matrix(processed)
    for k in range(data.n_demos):
        rows = data.demo(k)
        t, pos, vel = rows[:, 0], rows[:, data.slice("position")], rows[:, data.slice("velocity")]
        # integrating the velocity column gives back the position (velocity = d position / dt)
        integral = np.concatenate([[0.0], np.cumsum(0.5 * (vel[1:, 0] + vel[:-1, 0]) * np.diff(t))])
        assert np.abs(pos[:, 0] - pos[0, 0] - integral).max() < 0.02


def test_normalized_time_axis(raw):
    out = preprocess_demos(raw[:2], n_samples=50, time_axis="normalized", filter="butter")
    np.testing.assert_allclose(out[0]["t"], np.linspace(0.0, 1.0, 50))
    with pytest.raises(PreprocessError, match="time_axis"):
        preprocess_demos(raw[:2], n_samples=50, filter="savgol", time_axis="seconds")


def test_dtw_align_undoes_a_time_warp():
    t = np.linspace(0.0, 10.0, 150)
    shape = lambda s: np.column_stack([np.sin(0.6 * s), np.cos(0.3 * s)])
    ref = _signal_demo(t, dict(zip(("x", "y"), shape(t).T)))
    warped_time = 10.0 * (t / 10.0) ** 1.6  # same path, driven at a different pace
    other = _signal_demo(t, dict(zip(("x", "y"), shape(warped_time).T)))
    aligned = dtw_align([ref, other], reference=0)
    assert aligned[1].values.shape == ref.values.shape
    np.testing.assert_array_equal(aligned[1]["t"], ref["t"])
    before = np.abs(other["x"] - ref["x"]).max()
    after = np.abs(aligned[1]["x"] - ref["x"]).max()
    assert after < 0.1 * before
    assert aligned[0].meta["dtw_distance"] == 0.0 and aligned[1].meta["dtw_distance"] > 0.0


def test_pipeline_with_alignment(raw):
    out = preprocess_demos(raw[:3], n_samples=60, filter="savgol", align=True)
    assert all(d.values.shape == (60, len(d.names)) for d in out)
    ref = out[0].meta["dtw_reference"]
    assert all(d.meta["dtw_reference"] == ref for d in out)
    np.testing.assert_array_equal(out[1]["t"], out[ref]["t"])


def test_data_matrix_columns_and_rows(processed):
    data = build_data_matrix(processed, ("goal_delta", "heading", "t", "controls"))
    assert data.columns == ("t", "goal_dx", "goal_dy", "heading", "v", "omega")
    assert data.variables == ("t", "goal_delta", "heading", "controls")
    assert data.X.shape == (len(processed) * 120, 6)
    np.testing.assert_array_equal(np.bincount(data.demo_index), [120] * len(processed))
    np.testing.assert_array_equal(
        data.demo(2)[:, data.slice("goal_delta")], processed[2].channels(["goal_dx", "goal_dy"])
    )
    assert data.index(["heading", "goal_dx"]) == [3, 1]
    sub = data.subset([3, 1])
    assert sub.n_demos == 2 and np.array_equal(sub.demo(0), data.demo(3))
    for name, cols in VARIABLES.items():
        assert build_data_matrix(processed[:1], (name,)).columns == cols


def test_data_matrix_bad_input(processed, raw):
    with pytest.raises(PreprocessError, match="unknown variable name.*'speed'"):
        build_data_matrix(processed, ("t", "speed"))
    with pytest.raises(PreprocessError, match="different lengths"):
        build_data_matrix(raw)
    assert build_data_matrix(raw, equal_length=False).X.shape[0] == sum(len(d) for d in raw)
    with pytest.raises(ValueError, match="unknown variable or column 'z'"):
        build_data_matrix(processed).index("z")


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_samples_are_refused(value):
    demo = make_demo(1, seed=2)
    samples = samples_of(demo)
    samples[17, COL["obstacle_distance"]] = value
    with pytest.raises(PreprocessError, match=r"demo 1: channel 'obstacle_distance' is .* at sample 17"):
        preprocess_demos([make_demo(1, seed=1), with_samples(demo, samples)], n_samples=50, filter="savgol")
    with pytest.raises(PreprocessError, match="demo 0: expected an lfd.data.Demonstration, got ndarray"):
        preprocess_demos([samples], n_samples=50, filter="savgol")
    with pytest.raises(PreprocessError, match="no demonstrations"):
        preprocess_demos([], n_samples=50, filter="savgol")


def test_preprocessing_figure(raw, processed, tmp_path):
    from lfd.viz.learning import plot_preprocessing

    fig = plot_preprocessing(raw, processed, fields=("x", "y", "v"))
    assert len(fig.axes) == 6
    fig.savefig(tmp_path / "fig4.png", dpi=40)
    assert (tmp_path / "fig4.png").stat().st_size > 0
