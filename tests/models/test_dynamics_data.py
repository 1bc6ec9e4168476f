"""Stable systems fitted to demonstrations (lfd.models.demos): the same model as from the arrays built by hand
(np.gradient on each demo's own time, the mean end as target), what info_ records, the end-spread error and the
not-at-rest warning with their numbers, and neither on demonstrations that end at rest at one point."""

import warnings

import numpy as np
import pytest

from lfd.data import Demonstration, RawDemos
from lfd.models.clf import CLFDM, CLFDMError
from lfd.models.demos import (
    END_SPREAD_TOLERANCE,
    DynamicsDataError,
    NotAtRestWarning,
    dynamics_data,
)
from lfd.models.stable import StableDS, StableDSError

TARGET = np.array([10.0, 20.0])


def spiral_demos(n_demos=4, n=60, duration=8.0, unit="mm", names=("x", "y"), ends=None):
    """Demonstrations of a decaying spiral into TARGET [unit], each on its own time axis (durations differ), which
    end at rest (speed e^{-0.8 T} of the start's) unless ``ends`` moves their last points."""
    demos = []
    for k in range(n_demos):
        T = duration * (1 + 0.1 * k)
        t = np.linspace(0.0, T, n)
        a = 0.5 + 0.4 * k + 0.7 * t
        r = 40.0 * np.exp(-0.8 * t)
        pos = TARGET + np.column_stack([r * np.cos(a), r * np.sin(a)])
        if ends is not None:
            pos = pos + ends[k] * (0.5 - 0.5 * np.cos(np.linspace(0, np.pi, n)))[:, None]  # at rest at the end
        demos.append(Demonstration(t, pos, names, (unit, unit), meta={"index": k}))
    return demos


def by_hand(demos, columns=("x", "y")):
    """The oracle: positions stacked, np.gradient of each demo on its own (recorded) time, the mean end."""
    P = [d.channels(list(columns)) for d in demos]
    times = [d.time / d.meta.get("time_scale", 1.0) for d in demos]
    V = [np.gradient(p, t, axis=0) for p, t in zip(P, times)]
    return np.vstack(P), np.vstack(V), np.mean([p[-1] for p in P], axis=0)


def test_dynamics_data_is_the_arrays_built_by_hand():
    demos = spiral_demos()
    # a processed demo's time is the common axis, rescaled by meta["time_scale"]: undone for the velocities
    scaled = [d.replace(time=d.time * 1.7, meta={"time_scale": 1.7}) for d in demos]
    X, V, target = by_hand(demos)
    for given in (demos, RawDemos(demos), scaled):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # they end at rest at one point: no warning
            data = dynamics_data(given)
        np.testing.assert_array_equal(data.X, X)
        np.testing.assert_allclose(data.V, V, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(data.target, target)
        np.testing.assert_array_equal(data.starts, [d.channels(["x", "y"])[0] for d in demos])
    info = data.info
    ends = np.array([d.channels(["x", "y"])[-1] for d in demos])
    assert info["columns"] == ["x", "y"] and info["units"] == {"x": "mm", "y": "mm"}
    assert info["n_demos"] == 4 and info["n_samples"] == len(X) and info["target_source"] == "common end"
    assert info["extent"] == pytest.approx(np.ptp(X, axis=0).max())
    assert info["end_spread"] == pytest.approx(np.linalg.norm(ends - target, axis=1).max())
    speeds = [np.linalg.norm(np.gradient(d.channels(["x", "y"]), d.time, axis=0), axis=1) for d in demos]
    assert info["end_speed"] == pytest.approx(max(s[-1] for s in speeds))
    assert info["peak_speed"] == pytest.approx(np.median([s.max() for s in speeds]))
    assert info["n_not_at_rest"] == 0


def test_fit_from_demonstrations_equals_fit_from_the_arrays():
    demos = spiral_demos(n_demos=3, n=40)
    X, V, target = by_hand(demos)
    pts = TARGET + np.random.default_rng(0).normal(0, 20, (50, 2))
    ds = StableDS(3, max_iter=20).fit(demos)
    ref = StableDS(3, max_iter=20).fit(X, V, target=target)
    np.testing.assert_array_equal(ds.predict(pts), ref.predict(pts))
    assert ds.info_["target_source"] == "common end" and ref.info_ == {}
    opts = dict(n_asymmetric=1, wsaqf={"max_iter": 20, "n_starts": 0})
    clf = CLFDM(2, **opts).fit(RawDemos(demos))
    np.testing.assert_array_equal(clf.predict(pts), CLFDM(2, **opts).fit(X, V, target=target).predict(pts))
    assert clf.info_["units"] == {"x": "mm", "y": "mm"}
    # a given target is used as given, and said so
    given = StableDS(3, max_iter=20).fit(demos, target=TARGET + 1.0)
    np.testing.assert_array_equal(given.target_, TARGET + 1.0)
    assert given.info_["target_source"] == "given"


def test_other_position_channels_by_columns():
    demos = spiral_demos(n_demos=3, n=40, unit="m", names=("px", "py"))
    X, V, target = by_hand(demos, ("px", "py"))
    on_estimator = StableDS(3, max_iter=20, columns=["px", "py"]).fit(demos)
    on_fit = StableDS(3, max_iter=20).fit(demos, columns=("px", "py"))
    ref = StableDS(3, max_iter=20).fit(X, V, target=target)
    pts = TARGET + np.random.default_rng(1).normal(0, 20, (30, 2))
    np.testing.assert_array_equal(on_estimator.predict(pts), ref.predict(pts))
    np.testing.assert_array_equal(on_fit.predict(pts), ref.predict(pts))
    assert on_fit.info_["columns"] == ["px", "py"] and on_fit.info_["units"] == {"px": "m", "py": "m"}
    with pytest.raises(DynamicsDataError, match=r"demo 0 has no channel 'x', 'y' \(channels: px, py\); .*columns="):
        StableDS(3).fit(demos)


def test_ends_apart_are_an_error_with_the_numbers_unless_a_target_is_given():
    offsets = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [9.0, 0.0]])
    demos = spiral_demos(ends=offsets)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        data = dynamics_data(demos, target=TARGET)  # a given target: no check of the ends (and they end at rest)
    spread = np.linalg.norm(np.array([d.channels(["x", "y"])[-1] for d in demos]) - by_hand(demos)[2], axis=1).max()
    extent = data.info["extent"]
    assert spread > END_SPREAD_TOLERANCE * extent  # the oracle: these ends are further apart than the tolerance
    assert data.info["end_spread"] == pytest.approx(spread) and data.info["target_source"] == "given"
    message = (
        rf"do not end at one point: an end lies {spread:.3g} mm from their mean end, "
        rf"{100 * spread / extent:.3g} % of their extent {extent:.3g} mm \(more than 5 %\); pass the target"
    )
    with pytest.raises(DynamicsDataError, match=message):
        StableDS(3).fit(demos)
    with pytest.raises(DynamicsDataError, match="do not end at one point"):
        CLFDM(2).fit(demos)
    # within the tolerance: the mean end is the target
    near = spiral_demos(ends=offsets * 0.5 * END_SPREAD_TOLERANCE * extent / spread)
    np.testing.assert_allclose(dynamics_data(near).target, by_hand(near)[2])


def test_demonstrations_not_at_rest_are_warned_about_with_the_numbers():
    # straight strokes at constant speed, cut at the target: every one ends at its peak speed
    demos = []
    for k, start in enumerate([[-100.0, 0.0], [0.0, 80.0], [60.0, 60.0]]):
        t = np.linspace(0.0, 0.5, 30)
        pos = np.array(start) + (TARGET - np.array(start)) * (t / t[-1])[:, None]
        demos.append(Demonstration(t, pos, ("x", "y"), ("mm", "mm")))
    speeds = [np.linalg.norm(TARGET - d.channels(["x", "y"])[0]) / 0.5 for d in demos]
    with pytest.warns(NotAtRestWarning) as record:
        data = dynamics_data(demos)
    (message,) = [str(w.message) for w in record]
    assert message == (
        f"the demonstrations end at up to {max(speeds):.3g} mm/s (3 of 3 above 5 % of their peak speed, whose "
        f"median is {np.median(speeds):.3g} mm/s): the field comes to rest at the target, so it will not "
        f"reproduce their final motion; CLF-DM may overshoot"
    )
    assert "\n" not in message
    assert data.info["n_not_at_rest"] == 3 and data.info["end_speed"] == pytest.approx(max(speeds))
    # one of them brought to rest (held at the target for a while): 2 of 3
    t = np.linspace(0.0, 1.0, 60)
    held = demos[0].replace(time=t, values=np.vstack([demos[0].values, np.tile(TARGET, (30, 1))]))
    with pytest.warns(NotAtRestWarning, match=r"\(2 of 3 above"):
        dynamics_data([held, *demos[1:]])


def test_mixed_up_inputs_are_named():
    demos = spiral_demos(n_demos=2, n=20)
    X, V, _ = by_hand(demos)
    with pytest.raises(StableDSError, match="pass y=None with demonstrations"):
        StableDS().fit(demos, V)
    with pytest.raises(CLFDMError, match="velocities y are needed"):
        CLFDM().fit(X)
    mixed = [demos[0], demos[1].replace(units=("m", "m"))]
    with pytest.raises(DynamicsDataError, match="demo 1 has its positions in 'm', demo 0 in 'mm'"):
        dynamics_data(mixed)
    with pytest.raises(DynamicsDataError, match="different units"):
        dynamics_data([demos[0].replace(units=("mm", "m"))])
    with pytest.raises(DynamicsDataError, match="target must be 2 finite numbers"):
        dynamics_data(demos, target=[1.0, 2.0, 3.0])
    with pytest.raises(DynamicsDataError, match="time_scale"):
        dynamics_data([demos[0].replace(meta={"time_scale": 0})])
