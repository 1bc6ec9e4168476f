"""Figures of a fitted model (lfd.viz.model): axes in the model's recorded units and bare names without them,
the GMR curves drawn are the GMR's, rollouts the model's own, and the checks that keep a figure honest."""

import numpy as np
import pytest
from helpers import gaussian_mixture, small_stable_ds

from lfd.data.demos import Demonstration
from lfd.models.gmr import GMR
from lfd.viz.model import (
    FigureError,
    check_demos,
    ds_columns,
    ds_figure,
    lyapunov_climb,
    mixture_figure,
    rollout_step,
    time_range,
)


@pytest.fixture(scope="module")
def stable():
    return small_stable_ds()


def labels(fig):
    return [[ax.get_xlabel(), ax.get_ylabel()] for ax in fig.axes if ax.get_label() != "<colorbar>"]


def test_mixture_axes_carry_the_recorded_units_or_none():
    assert labels(mixture_figure(gaussian_mixture())) == [["x [mm]", "y [mm]"]]
    assert labels(mixture_figure(gaussian_mixture(units=False))) == [["x", "y"]]


def test_the_drawn_gmr_mean_is_the_gmr_given_t():
    mixture = gaussian_mixture()
    fig = mixture_figure(mixture, n_query=50)
    (line,) = [ln for ln in fig.axes[0].get_lines() if ln.get_label() == "GMR mean given t"]
    t = np.linspace(*time_range(mixture), 50)
    np.testing.assert_allclose(line.get_xydata(), GMR(mixture, "t", ["x", "y"]).predict_mean(t), rtol=1e-12)


def test_demonstrations_in_another_unit_are_refused():
    metres = Demonstration(np.arange(3.0), np.zeros((3, 2)), ["x", "y"], ["m", "m"])
    with pytest.raises(FigureError, match="channel 'x' is in 'm', the model's in 'mm'"):
        mixture_figure(gaussian_mixture(), [metres])
    unitless = Demonstration(np.arange(3.0), np.zeros((3, 2)), ["x", "y"], ["", ""])
    check_demos(gaussian_mixture(), [unitless])  # an unknown unit claims nothing: drawn as it is


def test_a_stable_model_needs_its_position_channels(stable):
    model, _ = stable
    other = Demonstration(np.arange(3.0), np.zeros((3, 2)), ["q1", "q2"], ["rad", "rad"])
    with pytest.raises(FigureError, match="demonstration 0 has no channel 'x' .*positions are x, y"):
        check_demos(model, [other])


def test_ds_figure_draws_the_models_own_rollouts_in_its_units(stable):
    model, starts = stable
    assert ds_columns(model) == (["x", "y"], ["vx", "vy"], {"x": "mm", "y": "mm", "vx": "mm/s", "vy": "mm/s"})
    fig = ds_figure(model, starts=starts, duration=2.0, dt=0.05, n_grid=20)
    assert labels(fig) == [["x [mm]", "y [mm]"]]
    (bar,) = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert bar.get_ylabel() == "speed [mm/s]"
    lines = fig.axes[0].get_lines()
    drawn = [ln.get_xydata() for ln in lines if ln.get_color() == "C3" and ln.get_linestyle() == "-"]  # not starts
    np.testing.assert_allclose(np.stack(drawn, 1), model.integrate(starts, 2.0, 0.05), rtol=1e-12)


def test_rollout_step_is_a_whole_fraction_within_the_fastest_rate(stable):
    model, starts = stable
    fastest = float(np.linalg.norm(model.A_, ord=2, axis=(1, 2)).max())
    for duration in (0.5, 3.0, 40.0):
        step = rollout_step(model, duration, 10)
        n = duration / step
        assert abs(n - round(n)) < 1e-9 and step <= duration / 10 + 1e-12 and step * fastest <= 1.0 + 1e-12
    # within that step the Lyapunov function falls along every rollout; a step far beyond it makes one climb
    step = rollout_step(model, 5.0, 10)
    assert lyapunov_climb(model, model.integrate(starts, 5.0, step)) is None
    big = 40.0 / fastest
    climb = lyapunov_climb(model, model.integrate(starts, 20 * big, big))
    assert climb is not None and climb[0] >= 1
