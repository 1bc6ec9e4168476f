"""lfd.pipeline.dynamics: stable dynamical systems fitted to raw demonstrations of any channels, with the
convergence they guarantee checked against their own integration (the bound V(x(t)) <= V(x0) e^{-rate t}, the
time to reach 1 % of the extent, CLF-DM's reach from the whole workspace) and what the report measures recomputed
independently."""

import warnings

import numpy as np
import pytest
from helpers import write_strokes

import lfd
from lfd.data import Demonstration
from lfd.data.preprocess import describe_preprocessing
from lfd.data.sources import lasa
from lfd.data.sources.csv import read_csv
from lfd.models.clf import CLFDM
from lfd.models.demos import NotAtRestWarning, dynamics_data
from lfd.models.stable import StableDS, StableDSError
from lfd.params import ParameterError
from lfd.pipeline.dynamics import REACH_FRACTION, fit_dynamics
from lfd.pipeline.stages import preprocess

#: Few components, samples and iterations (CLF-DM: one start of its Lyapunov function's fit): the properties
#: tested hold for any fit.
FAST = dict(n_components=3, n_samples=40, max_iter=30)
FAST_CLFDM = dict(FAST, wsaqf={"n_starts": 0})


@pytest.fixture(scope="module")
def strokes(tmp_path_factory):
    """Five CSV strokes t [s], x [mm], y [mm] at 100 Hz, at rest 0.5 s at each end, ending at (300, 0) mm."""
    return read_csv(write_strokes(tmp_path_factory.mktemp("strokes")))


@pytest.fixture(scope="module")
def seds(strokes):
    with warnings.catch_warnings():
        warnings.simplefilter("error", NotAtRestWarning)  # the strokes end at rest: no warning
        return fit_dynamics(strokes, "seds", **FAST)


def test_only_the_idle_start_is_trimmed(strokes):
    """Trimming the idle end too cuts each stroke's approach at the trim's speed: every stroke would seem to end
    moving. With the end kept they end at rest at (300, 0) mm."""
    both = preprocess(strokes, n_samples=40)
    with pytest.warns(NotAtRestWarning, match=r"5 of 5 above 5 % of their peak speed"):
        dynamics_data(both)
    start = preprocess(strokes, n_samples=40, keep_end=True)
    for raw, demo in zip(strokes, start):
        assert demo.meta["trim"][0] > 0.3  # the 0.5 s rest before the stroke is gone
        assert demo.meta["trim"][1] == pytest.approx(raw.time[-1])  # the end as recorded
    with warnings.catch_warnings():
        warnings.simplefilter("error", NotAtRestWarning)
        data = dynamics_data(start)
    np.testing.assert_allclose(data.target, [300.0, 0.0], atol=1.0)
    text = describe_preprocessing(start.meta["preprocessing"], start[0])
    assert "idle start trimmed on the positions (moving: speed >= 20 mm/s)" in text


def test_seds_report_in_the_datas_units(seds):
    model, report = seds.model, seds.report
    assert isinstance(model, StableDS) and model.lyapunov == "identity" and model.optimize_gating
    assert report["columns"] == ["x", "y"] and report["units"] == {"x": "mm", "y": "mm"} and report["unit"] == "mm"
    np.testing.assert_allclose(report["target"], [300.0, 0.0], atol=1.0)
    assert report["extent"] == pytest.approx(300.0, rel=0.02)  # the strokes run from x = 0 to 300 mm
    assert report["reach_radius"] == pytest.approx(REACH_FRACTION * report["extent"])
    assert report["rate"] == pytest.approx(2 * model.eps_) and report["n_not_at_rest"] == 0
    assert model.info_["report"] == report and model.info_["method"] == "seds"
    # each stroke's own duration (its motion and the kept 0.5 s rest at its end)
    np.testing.assert_allclose(report["durations"], 3.0 + 0.2 * np.arange(5) + 0.5, atol=0.2)


def test_the_measured_distances_are_the_models_own_integration(seds):
    """Recomputed with a fine step ending exactly at each demo's duration, from its start: equal to a tenth of the
    reach radius (the report's resolution, enough to judge the 1 % reach)."""
    model, report, processed = seds
    for k, demo in enumerate(processed):
        start = demo.channels(["x", "y"])[0]
        T = report["durations"][k]
        end = model.integrate(start[None], T, T / 200)[-1, 0]
        measured = np.linalg.norm(end - model.target_)
        assert measured == pytest.approx(report["final_distance"][k], abs=0.1 * report["reach_radius"])
    assert report["final_distance_max"] == max(report["final_distance"])


def test_the_guaranteed_rate_and_time_to_reach_hold_along_the_flow(seds):
    """V(x(t)) <= V(x0) e^{-rate t} on the integrated flow, and from the guaranteed time on every trajectory is
    inside the 1 % ball (a bound on the exact flow: RK4 with a small step, so to a relative 1e-6)."""
    model, report, processed = seds
    starts = np.array([d.channels(["x", "y"])[0] for d in processed])
    T = report["time_to_reach"]
    assert T > 0 and np.max(model.time_to_reach(starts, report["reach_radius"])) == pytest.approx(T)
    dt = 0.05
    traj = model.integrate(starts, 1.1 * T, dt)
    t = np.arange(len(traj)) * dt
    V = model.lyapunov_function(traj.reshape(-1, 2)).reshape(traj.shape[:2])  # (steps, n_demos)
    assert np.all(V[0] * np.exp(-report["rate"] * t)[:, None] * (1 + 1e-6) + 1e-12 >= V)
    dist = np.linalg.norm(traj - model.target_, axis=2)
    assert np.all(dist[t >= T] <= report["reach_radius"] * (1 + 1e-6))
    # the bound is not vacuous: an eighth of the time earlier, the farthest start is outside the ball
    assert dist[t <= T / 8].max() > report["reach_radius"]


def test_lpvds_learns_its_lyapunov_function_with_ems_gating(strokes):
    result = lfd.fit_dynamics(strokes, "lpvds", **FAST)
    assert isinstance(result.model, lfd.StableDS)
    assert result.model.lyapunov == "learned" and not result.model.optimize_gating
    assert not np.allclose(result.model.P_, np.eye(2) / 2)  # P-QLF, not V = |x - x*|²
    assert result.report["method"] == "lpvds" and result.report["rate"] == pytest.approx(result.model.min_rate_)


def test_clfdm_on_lasa_reaches_one_percent_from_the_whole_workspace():
    """CLF-DM's rate is raised so that every start in the workspace box is within 1 % of the extent after the
    horizon: checked on random starts in the box and on the demonstrations' starts, with the model's integrate."""
    raw = lasa.load_shape("Sshape")
    with pytest.warns(NotAtRestWarning, match=r"end at up to .* mm/s"):  # LASA stops recording on arrival
        result = fit_dynamics(raw, "clfdm", **FAST_CLFDM)
    model, report = result.model, result.report
    assert isinstance(model, CLFDM) and model.wsaqf == {"n_starts": 0, "max_iter": 30}
    lo, hi = np.array(report["workspace"]["lo"]), np.array(report["workspace"]["hi"])
    starts = np.random.default_rng(0).uniform(lo, hi, size=(40, 2))
    demo_starts = np.array([d.channels(["x", "y"])[0] for d in raw])
    assert np.all((demo_starts >= lo) & (demo_starts <= hi))
    ends = model.integrate(np.vstack([starts, demo_starts]), report["horizon"], report["horizon"] / 150)[-1]
    assert np.linalg.norm(ends - model.target_, axis=1).max() <= report["reach_radius"]
    assert report["horizon"] == pytest.approx(6 * max(report["durations"]), rel=0.01)
    assert all(t is not None and t <= report["horizon"] for t in report["reach_time"])
    assert report["time_to_reach"] <= report["horizon"]  # the demonstrations' starts are in the box


def test_clfdm_keeps_a_given_rate():
    """With ``rate`` given, no reach is promised and the report says what that rate does."""
    raw = lasa.load_shape("Sshape")
    with pytest.warns(NotAtRestWarning):
        result = fit_dynamics(raw, "clfdm", rate=0.05, horizon=1.0, **FAST_CLFDM)
    assert result.model.min_rate_ == 0.05 and result.report["rate"] == 0.05
    assert result.report["time_to_reach"] > result.report["horizon"]


def test_other_position_channels_and_a_given_target():
    t = np.linspace(0.0, 4.0, 200)
    s = np.clip(t / 3.0, 0.0, 1.0)
    s = 3 * s**2 - 2 * s**3
    demos = [
        Demonstration(t, np.column_stack([1.0 - s, (0.5 + 0.1 * k) * (1.0 - s)]), ("q1", "q2"), ("rad", "rad"))
        for k in range(3)
    ]
    result = fit_dynamics(demos, "seds", columns=["q1", "q2"], target=[0.0, 0.0], idle="none", **FAST)
    assert result.report["units"] == {"q1": "rad", "q2": "rad"} and result.report["target"] == [0.0, 0.0]
    assert result.model.info_["target_source"] == "given"


def test_bad_methods_and_options_are_one_line(strokes):
    with pytest.raises(ParameterError, match=r"method must be one of 'seds', 'lpvds', 'clfdm', got 'gmm'"):
        fit_dynamics(strokes, "gmm")
    with pytest.raises(ParameterError, match=r"lyapunov is set by method='seds' \(lyapunov='identity'"):
        fit_dynamics(strokes, "seds", lyapunov="learned")
    with pytest.raises(ParameterError, match=r"random_state is set by method='clfdm' \(its defaults\) or by seed"):
        fit_dynamics(strokes, "clfdm", random_state=3)
    with pytest.raises(ParameterError, match=r"horizon must be a positive number, got 0"):
        fit_dynamics(strokes, "seds", horizon=0)
    with pytest.raises(ParameterError, match=r"max_iter must be a positive whole number, got 0"):
        fit_dynamics(strokes, "seds", max_iter=0)
    with pytest.raises(StableDSError, match=r"n_components must be a positive integer, got 0"):
        fit_dynamics(strokes, "seds", n_components=0, n_samples=40)
