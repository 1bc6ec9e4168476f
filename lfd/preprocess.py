"""Preprocessing of recorded demonstrations (paper §4.2) and the data matrix the GMM sees (§4.3).

The pipeline of :func:`preprocess_demos` is, per demonstration:

1. :func:`filter_demo` -- zero-phase noise filter (Savitzky-Golay or Butterworth + ``filtfilt``), so the filtered
   curves are not delayed with respect to time;
2. :func:`trim_idle` -- drop the idle start and end (planar speed below ``idle_speed`` and turn rate below
   ``idle_omega``);
3. :func:`resample` -- ``n_samples`` equally spaced samples over the demo's own trimmed duration, then time
   rescaled to the mean trimmed duration of all demos, so every demo runs on the same time axis ``0 .. T_mean``;
4. optionally :func:`dtw_align` -- dynamic time warping of every demo onto a reference demo.

All units are SI: time [s], positions and distances [m], angles [rad], speeds [m/s] and [rad/s]. In processed demos
the column ``theta`` is *unwrapped* (continuous, may leave (-pi, pi]) because filtering and interpolating a
wrapped angle across the +-pi seam gives nonsense; ``obstacle_bearing`` is wrapped to (-pi, pi].
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Iterable, Sequence

import numpy as np

from lfd.io import SAMPLE_FIELDS, Demo, check_demo
from lfd.metrics import dtw, wrap_angle

__all__ = [
    "VARIABLES",
    "DEFAULT_VARIABLES",
    "FILTERED_FIELDS",
    "PreprocessError",
    "DataMatrix",
    "filter_demo",
    "idle_window",
    "trim_idle",
    "resample",
    "rescale_time",
    "dtw_align",
    "preprocess_demos",
    "build_data_matrix",
    "resolve_columns",
]

#: Variable name -> the data-matrix columns it expands to. Units: t [s]; x, y [m] (world frame); vx, vy [m/s]
#: (world-frame planar velocity, the time derivative of the processed position on the common time axis);
#: heading [rad, unwrapped]; obstacle_distance [m]; goal_dx, goal_dy [m] (goal minus position); v [m/s],
#: omega [rad/s] (the recorded odometry controls).
VARIABLES: dict[str, tuple[str, ...]] = {
    "t": ("t",),
    "position": ("x", "y"),
    "velocity": ("vx", "vy"),
    "heading": ("heading",),
    "obstacle_distance": ("obstacle_distance",),
    "goal_delta": ("goal_dx", "goal_dy"),
    "controls": ("v", "omega"),
}

#: The variables of the paper's encoding (§4.3, Fig. 7-10).
DEFAULT_VARIABLES = ("t", "position", "velocity", "obstacle_distance", "goal_delta")

#: Sample columns that :func:`filter_demo` smooths. ``obstacle_bearing`` is left alone: the bearing of the nearest
#: scan point jumps whenever another obstacle point becomes the nearest one, and smoothing would invent bearings
#: in between.
FILTERED_FIELDS = ("x", "y", "theta", "v", "omega", "obstacle_distance", "goal_dx", "goal_dy")

_COL = {name: i for i, name in enumerate(SAMPLE_FIELDS)}
_ANGLE_FIELDS = ("theta", "obstacle_bearing")


class PreprocessError(ValueError):
    """Input that preprocessing cannot work with (non-finite values, too short, never moving, ...)."""


# --------------------------------------------------------------------------------------------- validation
def _label(demo: Demo, index: int | None) -> str:
    return f"demo {index}" if index is not None else f"demo (seed {demo.seed})"


def _check(demo: Demo, index: int | None = None, min_samples: int = 2) -> None:
    """:func:`lfd.io.check_demo`, the one demo validator, raising :class:`PreprocessError`."""
    check_demo(demo, index, min_samples=min_samples, error=PreprocessError)


def _copy(demo: Demo, samples: np.ndarray, commands: np.ndarray | None = None, **info) -> Demo:
    new_info = dict(demo.info)
    new_info.update(info)
    return replace(demo, samples=samples, commands=demo.commands.copy() if commands is None else commands,
                   start=np.array(demo.start, dtype=float), info=new_info)



def _unwrap_angles(samples: np.ndarray) -> np.ndarray:
    out = np.array(samples, dtype=float)
    for name in _ANGLE_FIELDS:
        out[:, _COL[name]] = np.unwrap(out[:, _COL[name]])
    return out


def _uniform_time(demo: Demo) -> Demo:
    """Linear interpolation onto a uniform time grid when the sensor times jitter by more than 1 %, because both
    filters assume equally spaced samples."""
    t = demo.samples[:, 0]
    dt = np.diff(t)
    med = float(np.median(dt))
    if dt.max() - dt.min() <= 0.01 * med:
        return demo
    n = int(round((t[-1] - t[0]) / med)) + 1
    grid = np.linspace(t[0], t[-1], max(n, 2))
    return _interp_samples(demo, grid, grid)


def _interp_samples(demo: Demo, grid: np.ndarray, new_t: np.ndarray) -> Demo:
    src = _unwrap_angles(demo.samples)
    t = src[:, 0]
    out = np.empty((len(grid), src.shape[1]))
    for col in range(1, src.shape[1]):
        out[:, col] = np.interp(grid, t, src[:, col])
    out[:, 0] = new_t
    out[:, _COL["obstacle_bearing"]] = wrap_angle(out[:, _COL["obstacle_bearing"]])
    return _copy(demo, out)


# --------------------------------------------------------------------------------------------- single steps
def filter_demo(demo: Demo, method: str | None, *, window: float = 0.9, polyorder: int = 2,
                cutoff: float = 1.0, order: int = 2, fields: Sequence[str] = FILTERED_FIELDS,
                index: int | None = None) -> Demo:
    """Zero-phase low-pass filter of the sample columns ``fields``.

    Parameters
    ----------
    demo : Demo
        Samples (n, 10), assumed close to equally spaced in time (resampled onto a uniform grid first when the
        spacing varies by more than 1 %).
    method : {"savgol", "butter", None}
        ``"savgol"``: Savitzky-Golay polynomial smoothing (symmetric window, so zero phase);
        ``"butter"``: Butterworth low-pass run forward and backward (``scipy.signal.filtfilt``); ``None`` or
        ``"none"``: no filtering.
    window : float
        Savitzky-Golay window length [s] (rounded to an odd number of samples, at least ``polyorder + 2``).
    polyorder : int
        Savitzky-Golay polynomial order.
    cutoff : float
        Butterworth cut-off frequency [Hz]; must lie below the Nyquist frequency of the sample rate.
    order : int
        Butterworth order (the effective order is doubled by the forward-backward pass).
    fields : sequence of str
        Which columns to smooth; ``t`` is never touched.

    Returns
    -------
    Demo
        A filtered copy; ``theta`` is returned unwrapped.
    """
    from scipy import signal   # here, not at the top: the parameter checks import this module, fast

    label = _label(demo, index)
    _check(demo, index)
    unknown = [f for f in fields if f not in _COL or f == "t"]
    if unknown:
        raise PreprocessError(f"{label}: cannot filter field(s) {unknown}; choose from {SAMPLE_FIELDS[1:]}")
    if method in (None, "none"):
        return _copy(demo, _unwrap_angles(demo.samples))
    demo = _uniform_time(demo)
    samples = _unwrap_angles(demo.samples)
    n = samples.shape[0]
    dt = float(np.median(np.diff(samples[:, 0])))
    cols = [_COL[f] for f in fields]
    data = samples[:, cols]
    if method == "savgol":
        if polyorder < 0:
            raise PreprocessError(f"{label}: savgol polyorder must be >= 0, got {polyorder}")
        win = int(round(window / dt))
        win += 1 - win % 2
        win = max(win, polyorder + 1 + polyorder % 2)  # the smallest odd window longer than polyorder
        if win > n:
            win = n - 1 + n % 2
        if win <= polyorder:
            raise PreprocessError(f"{label}: {n} samples are too few for a savgol filter of order {polyorder}")
        data = signal.savgol_filter(data, win, polyorder, axis=0, mode="interp")
    elif method == "butter":
        nyquist = 0.5 / dt
        if not 0 < cutoff < nyquist:
            raise PreprocessError(f"{label}: butter cutoff {cutoff} Hz must lie in (0, {nyquist:g}) Hz "
                                  f"(the Nyquist frequency of the {1 / dt:g} Hz samples)")
        b, a = signal.butter(order, cutoff / nyquist)
        padlen = min(3 * max(len(a), len(b)), n - 1)
        data = signal.filtfilt(b, a, data, axis=0, padlen=padlen)
    else:
        raise PreprocessError(f"{label}: unknown filter method {method!r}; use 'savgol', 'butter' or 'none'")
    samples[:, cols] = data
    return _copy(demo, samples)


def idle_window(demo: Demo, idle_speed: float = 0.02, idle_omega: float = 0.05, pad: float = 0.0,
                source: str = "controls", median: int = 5, index: int | None = None) -> tuple[float, float]:
    """Time window [s] of the demo's motion: from the first to the last moving sample, widened by ``pad``.

    A sample is moving when its speed is at least ``idle_speed`` [m/s] or its turn rate is at least
    ``idle_omega`` [rad/s], so a robot that turns on the spot before driving off is not idle. With
    ``source="controls"`` speed and turn rate are the recorded odometry twist (columns ``v``, ``omega``), which is
    zero while the wheels stand still; with ``source="position"`` they are finite differences of x, y and the
    unwrapped heading, which position noise of a few millimetres per sample at 10 Hz already pushes above
    2 cm/s, so filter first. Both signals pass a running median of ``median`` samples first: it removes isolated
    noise spikes but keeps the step from standing to driving where it is. Odometry noise with a standard
    deviation near ``idle_speed`` still needs a larger threshold (or ``source="position"`` when the pose is
    exact, as in the simulator).

    Returns
    -------
    (t_first, t_last) : tuple of float
        Sample times [s] of the first and last kept sample.
    """
    from scipy.ndimage import median_filter

    label = _label(demo, index)
    _check(demo, index, min_samples=3)
    if idle_speed < 0 or idle_omega < 0 or pad < 0:
        raise PreprocessError(f"{label}: idle_speed, idle_omega and pad must be >= 0")
    s = demo.samples
    t = s[:, 0]
    if source == "controls":
        speed, turn = np.abs(s[:, _COL["v"]]), np.abs(s[:, _COL["omega"]])
    elif source == "position":
        speed = np.hypot(np.gradient(s[:, _COL["x"]], t), np.gradient(s[:, _COL["y"]], t))
        turn = np.abs(np.gradient(np.unwrap(s[:, _COL["theta"]]), t))
    else:
        raise PreprocessError(f"{label}: idle source must be 'controls' or 'position', got {source!r}")
    if median > 1:
        speed = median_filter(speed, size=int(median), mode="nearest")
        turn = median_filter(turn, size=int(median), mode="nearest")
    moving = (speed >= idle_speed) | (turn >= idle_omega)
    if not moving.any():
        raise PreprocessError(f"{label}: never moves (speed < {idle_speed} m/s and turn rate < {idle_omega} "
                              f"rad/s throughout)")
    first = int(np.argmax(moving))
    last = len(t) - 1 - int(np.argmax(moving[::-1]))
    first = int(np.searchsorted(t, t[first] - pad, side="left"))
    last = int(np.searchsorted(t, t[last] + pad, side="right")) - 1
    if last - first < 1:
        raise PreprocessError(f"{label}: moves for a single sample only; nothing to learn from")
    return float(t[first]), float(t[last])


def trim_idle(demo: Demo, idle_speed: float = 0.02, idle_omega: float = 0.05, pad: float = 0.0,
              source: str = "controls", window: tuple[float, float] | None = None,
              index: int | None = None) -> Demo:
    """Drop the idle start and end of a demo (see :func:`idle_window`) and shift its time to start at 0.

    Parameters
    ----------
    window : (float, float), optional
        Keep the samples with times in this window [s] instead of detecting it; :func:`preprocess_demos` detects
        the window on the raw odometry twist and applies it to the filtered demo, because smoothing smears the
        step from standing to driving over half a filter window.

    Returns
    -------
    Demo
        A trimmed copy; commands outside the kept time window are dropped and their times shifted alike.
        ``info["trim"]`` holds the kept window ``[t_first, t_last]`` in the original times [s].
    """
    label = _label(demo, index)
    if window is None:
        window = idle_window(demo, idle_speed, idle_omega, pad, source, index=index)
    _check(demo, index)
    s = demo.samples
    t = s[:, 0]
    keep_rows = (t >= window[0]) & (t <= window[1])
    if keep_rows.sum() < 2:
        raise PreprocessError(f"{label}: fewer than 2 samples inside the motion window {list(window)} s")
    samples = np.array(s[keep_rows], dtype=float)
    t0, t1 = float(samples[0, 0]), float(samples[-1, 0])
    samples[:, 0] -= t0
    cmd = np.asarray(demo.commands, dtype=float)
    keep = (cmd[:, 0] >= t0) & (cmd[:, 0] <= t1)
    if not keep.any():
        # Demo requires at least one command; keep the one closest to the motion.
        keep = np.zeros(len(cmd), bool)
        keep[int(np.argmin(np.abs(cmd[:, 0] - t0)))] = True
    commands = cmd[keep].copy()
    commands[:, 0] = np.clip(commands[:, 0] - t0, 0.0, t1 - t0)
    return _copy(demo, samples, commands, trim=[t0, t1], raw_duration=demo.duration)


def resample(demo: Demo, n_samples: int, duration: float | None = None, index: int | None = None) -> Demo:
    """Linear interpolation onto ``n_samples`` equally spaced times over the demo's own span.

    Parameters
    ----------
    n_samples : int
        Number of samples of the result (>= 2).
    duration : float, optional
        When given, the time axis of the result is rescaled to run ``0 .. duration`` [s] (see
        :func:`rescale_time`); otherwise it keeps the demo's own times.

    Returns
    -------
    Demo
        Samples (n_samples, 10); angles interpolated unwrapped (``theta`` stays unwrapped).
    """
    label = _label(demo, index)
    _check(demo, index)
    if int(n_samples) != n_samples or n_samples < 2:
        raise PreprocessError(f"{label}: n_samples must be an integer >= 2, got {n_samples!r}")
    t = demo.samples[:, 0]
    grid = np.linspace(t[0], t[-1], int(n_samples))
    out = _interp_samples(demo, grid, grid)
    if duration is not None:
        out = rescale_time(out, duration, index=index)
    return out


def rescale_time(demo: Demo, duration: float, index: int | None = None) -> Demo:
    """Map the demo's time linearly onto ``0 .. duration`` [s] (samples and commands alike).

    Only the time column changes: ``v`` and ``omega`` keep their recorded physical values, while the velocity of
    the data matrix is differentiated on the new axis. ``info["time_scale"]`` accumulates the factor applied.
    """
    label = _label(demo, index)
    if not np.isfinite(duration) or duration <= 0:
        raise PreprocessError(f"{label}: duration must be a positive number of seconds, got {duration!r}")
    t = demo.samples[:, 0]
    t0, span = float(t[0]), float(t[-1] - t[0])
    scale = duration / span
    samples = np.array(demo.samples, dtype=float)
    samples[:, 0] = (t - t0) * scale
    samples[-1, 0] = duration
    commands = np.array(demo.commands, dtype=float)
    commands[:, 0] = np.clip((commands[:, 0] - t0) * scale, 0.0, duration)
    return _copy(demo, samples, commands, time_scale=float(demo.info.get("time_scale", 1.0)) * scale)


def dtw_align(demos: Sequence[Demo], reference: int = 0, fields: Sequence[str] = ("x", "y")) -> list[Demo]:
    """Warp every demo onto the time axis of ``demos[reference]`` by DTW on the columns ``fields``.

    For every reference sample the matched samples of the other demo are averaged, so each result has exactly the
    reference's length and time column. Commands keep their own (unwarped) times.

    Returns
    -------
    list of Demo
        Aligned copies; ``info["dtw_distance"]`` holds the DTW cost [units of ``fields``] to the reference.
    """
    demos = list(demos)
    if not demos:
        raise PreprocessError("dtw_align: no demonstrations")
    if not 0 <= reference < len(demos):
        raise PreprocessError(f"dtw_align: reference {reference} out of range for {len(demos)} demos")
    bad = [f for f in fields if f not in _COL or f == "t"]
    if bad or not fields:
        raise PreprocessError(f"dtw_align: unknown alignment field(s) {bad}; choose from {SAMPLE_FIELDS[1:]}")
    cols = [_COL[f] for f in fields]
    ref = demos[reference]
    ref_samples = _unwrap_angles(ref.samples)
    n_ref = len(ref_samples)
    out = []
    for k, demo in enumerate(demos):
        _check(demo, k)
        if k == reference:
            out.append(_copy(demo, ref_samples.copy(), dtw_distance=0.0, dtw_reference=reference))
            continue
        samples = _unwrap_angles(demo.samples)
        dist, path = dtw(ref_samples[:, cols], samples[:, cols])
        counts = np.bincount(path[:, 0], minlength=n_ref).astype(float)
        warped = np.zeros((n_ref, samples.shape[1]))
        np.add.at(warped, path[:, 0], samples[path[:, 1]])
        warped /= counts[:, None]
        warped[:, 0] = ref_samples[:, 0]
        warped[:, _COL["obstacle_bearing"]] = wrap_angle(warped[:, _COL["obstacle_bearing"]])
        out.append(_copy(demo, warped, dtw_distance=dist, dtw_reference=reference))
    return out


# --------------------------------------------------------------------------------------------- pipeline
def preprocess_demos(demos: Sequence[Demo], *, n_samples: int, filter: str | None, idle_speed: float = 0.02,
                     idle_omega: float = 0.05, pad: float = 0.0, idle_source: str = "controls",
                     filter_options: dict | None = None, time_axis: str = "mean", align: bool = False,
                     reference: int | None = None, align_fields: Sequence[str] = ("x", "y"),
                     duration: float | None = None) -> list[Demo]:
    """Filter, trim, resample (and optionally DTW-align) demonstrations onto one common time axis.

    Parameters
    ----------
    demos : sequence of Demo
        Raw demonstrations, samples (n_i, 10) each.
    n_samples : int
        Length of every processed demo (the pipeline's default: :data:`lfd.pipeline.DEFAULTS`).
    filter : {"savgol", "butter", "none", None}
        Noise filter of :func:`filter_demo`; ``filter_options`` are passed on to it (window, polyorder, cutoff,
        order, fields).
    idle_speed, idle_omega, pad, idle_source
        Idle detection of :func:`trim_idle` [m/s], [rad/s], [s], ``"controls"`` or ``"position"``.
    time_axis : {"mean", "normalized"}
        ``"mean"``: time runs ``0 .. T_mean`` [s], the mean trimmed duration; ``"normalized"``: ``0 .. 1``.
    align : bool
        Warp every demo onto ``demos[reference]`` by DTW on ``align_fields`` after resampling. ``reference``
        defaults to the demo whose trimmed duration is the median one.
    duration : float, optional
        A given time axis ``0 .. duration`` [s] instead of ``time_axis``: an existing model's time base, which new
        demonstrations for it must share (:func:`lfd.pipeline.preprocess_onto`).

    Returns
    -------
    list of Demo
        Copies with samples (n_samples, 10) on the common time axis. ``info`` gains ``duration`` (the demo's own
        trimmed duration [s]), ``raw_duration``, ``trim``, ``time_scale`` and ``common_duration`` (T_mean [s]).
    """
    demos = list(demos)
    if not demos:
        raise PreprocessError("no demonstrations to preprocess")
    if time_axis not in ("mean", "normalized"):
        raise PreprocessError(f"time_axis must be 'mean' or 'normalized', got {time_axis!r}")
    if duration is not None and not (isinstance(duration, (int, float)) and math.isfinite(duration)
                                     and duration > 0):
        raise PreprocessError(f"duration must be a positive number of seconds, got {duration!r}")
    opts = dict(filter_options or {})
    trimmed = []
    for k, demo in enumerate(demos):
        _check(demo, k, min_samples=3)
        filtered = filter_demo(demo, filter, index=k, **opts)
        # The odometry twist is exactly zero while standing, so the motion window is found on the raw demo;
        # noisy positions have to be filtered before their differences say anything.
        window = idle_window(demo if idle_source == "controls" else filtered, idle_speed, idle_omega, pad,
                             idle_source, index=k)
        trimmed.append(trim_idle(filtered, window=window, index=k))
    durations = np.array([d.duration for d in trimmed])
    common = float(duration) if duration is not None else float(durations.mean()) if time_axis == "mean" else 1.0
    out = []
    for k, demo in enumerate(trimmed):
        r = resample(demo, n_samples, duration=common, index=k)
        r.info.update(duration=float(durations[k]), common_duration=common,
                      preprocess=dict(n_samples=int(n_samples), idle_speed=idle_speed, idle_omega=idle_omega,
                                      pad=pad, idle_source=idle_source, filter=filter,
                                      time_axis=time_axis if duration is None else "given",
                                      align=bool(align)))
        out.append(r)
    if align:
        if reference is None:
            reference = int(np.argsort(durations)[len(durations) // 2])
        out = dtw_align(out, reference=reference, fields=align_fields)
    return out


# --------------------------------------------------------------------------------------------- data matrix
def resolve_columns(names: str | Iterable[str], available: Sequence[str] | None = None) -> list[str]:
    """Expand variable names (keys of :data:`VARIABLES`) and plain column names into a flat list of columns.

    Raises
    ------
    ValueError
        For a name that is neither a variable nor (when ``available`` is given) one of ``available``.
    """
    if isinstance(names, str):
        names = [names]
    cols: list[str] = []
    for name in names:
        if available is not None and name in available:
            cols.append(name)
        elif name in VARIABLES:
            cols.extend(VARIABLES[name])
        elif available is None and name in {c for v in VARIABLES.values() for c in v}:
            cols.append(name)
        else:
            known = list(VARIABLES) + ([c for c in available if c not in VARIABLES] if available else [])
            raise ValueError(f"unknown variable or column {name!r}; known: {', '.join(known)}")
    if available is not None:
        missing = [c for c in cols if c not in available]
        if missing:
            raise ValueError(f"column(s) {missing} not among the available columns {tuple(available)}")
    return cols


@dataclass
class DataMatrix:
    """Rows of all processed demos stacked, as the GMM sees them.

    Attributes
    ----------
    X : ndarray, shape (N, D)
        One row per processed sample; columns in :attr:`columns` order (``t`` first when included).
    columns : tuple of str
        Column names (see :data:`VARIABLES` for units).
    demo_index : ndarray of int, shape (N,)
        Which demo (position in the input list) each row came from.
    variables : tuple of str
        The variables, in column order.
    """

    X: np.ndarray
    columns: tuple[str, ...]
    demo_index: np.ndarray
    variables: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self):
        X = np.asarray(self.X)
        if X.ndim != 2:
            raise PreprocessError(f"DataMatrix: X must be 2-D (rows, columns), got shape {X.shape}")
        if len(self.columns) != X.shape[1]:
            raise PreprocessError(f"DataMatrix: {len(self.columns)} column names {list(self.columns)} for "
                                  f"{X.shape[1]} columns")
        if np.shape(self.demo_index) != (X.shape[0],):
            raise PreprocessError(f"DataMatrix: demo_index must have shape ({X.shape[0]},), got "
                                  f"{np.shape(self.demo_index)}")

    @property
    def n_demos(self) -> int:
        return int(self.demo_index.max()) + 1 if len(self.demo_index) else 0

    @property
    def n_features(self) -> int:
        return self.X.shape[1]

    def index(self, names: str | Iterable[str]) -> list[int]:
        """Column indices of variable or column names."""
        return [self.columns.index(c) for c in resolve_columns(names, self.columns)]

    def columns_of(self, variable: str) -> tuple[str, ...]:
        """Column names of one variable (or the single column named so)."""
        return tuple(resolve_columns(variable, self.columns))

    def slice(self, variable: str) -> slice:
        """Contiguous column slice of one variable; ``X[:, data.slice("position")]`` gives x, y."""
        idx = self.index(variable)
        if idx != list(range(idx[0], idx[-1] + 1)):
            raise ValueError(f"columns of {variable!r} are not contiguous in {self.columns}")
        return slice(idx[0], idx[-1] + 1)

    def demo(self, k: int) -> np.ndarray:
        """Rows of demo ``k``, shape (n_k, D)."""
        return self.X[self.demo_index == k]

    def subset(self, demos: Iterable[int]) -> "DataMatrix":
        """The rows of the given demos, with ``demo_index`` renumbered 0.. in the order given."""
        demos = list(demos)
        mask = np.isin(self.demo_index, demos)
        remap = np.full(self.n_demos, -1)
        remap[demos] = np.arange(len(demos))
        return DataMatrix(self.X[mask], self.columns, remap[self.demo_index[mask]], self.variables)


def _variable_columns(name: str, s: np.ndarray) -> np.ndarray:
    t = s[:, _COL["t"]]
    if name == "t":
        return t[:, None]
    if name == "position":
        return s[:, [_COL["x"], _COL["y"]]]
    if name == "velocity":
        # Differentiated on the common time axis so that velocity = d position / dt holds for the data itself.
        return np.gradient(s[:, [_COL["x"], _COL["y"]]], t, axis=0)
    if name == "heading":
        return np.unwrap(s[:, _COL["theta"]])[:, None]
    if name == "obstacle_distance":
        return s[:, [_COL["obstacle_distance"]]]
    if name == "goal_delta":
        return s[:, [_COL["goal_dx"], _COL["goal_dy"]]]
    if name == "controls":
        return s[:, [_COL["v"], _COL["omega"]]]
    raise AssertionError(name)


def build_data_matrix(demos: Sequence[Demo], variables: Sequence[str] = DEFAULT_VARIABLES, *,
                      equal_length: bool = True) -> DataMatrix:
    """Stack processed demos into the GMM data matrix.

    Parameters
    ----------
    demos : sequence of Demo
        Processed demos (see :func:`preprocess_demos`), all on the same time axis.
    variables : sequence of str
        Keys of :data:`VARIABLES`; ``t`` is moved first when included, the rest keep their order.
    equal_length : bool
        Require every demo to have the same number of samples (what the time-based GMM and demo-wise
        cross-validation assume).

    Returns
    -------
    DataMatrix
        X (N, D) with N the total number of samples.
    """
    demos = list(demos)
    if not demos:
        raise PreprocessError("build_data_matrix: no demonstrations")
    if isinstance(variables, str):
        variables = (variables,)
    variables = list(dict.fromkeys(variables))
    unknown = [v for v in variables if v not in VARIABLES]
    if unknown:
        raise PreprocessError(f"unknown variable name(s) {unknown}; known: {', '.join(VARIABLES)}")
    if not variables:
        raise PreprocessError("build_data_matrix: no variables selected")
    if "t" in variables:
        variables.remove("t")
        variables.insert(0, "t")
    lengths = [np.asarray(d.samples).shape[0] for d in demos]
    if equal_length and len(set(lengths)) > 1:
        raise PreprocessError(f"demos have different lengths {sorted(set(lengths))}; resample them to one length "
                              f"first (preprocess_demos)")
    blocks, index = [], []
    for k, demo in enumerate(demos):
        _check(demo, k)
        s = np.asarray(demo.samples, dtype=float)
        blocks.append(np.hstack([_variable_columns(v, s) for v in variables]))
        index.append(np.full(len(s), k))
    columns = tuple(c for v in variables for c in VARIABLES[v])
    return DataMatrix(np.vstack(blocks), columns, np.concatenate(index), tuple(variables))
