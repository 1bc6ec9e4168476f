"""Preprocessing of recorded demonstrations (paper §4.2) and the data matrix the GMM sees (§4.3), by channel name.

Every stage takes :class:`lfd.data.Demonstration` of any source (named channels with units: the simulator's, a
ROS bag's, a CSV file's, LASA's) and returns demonstrations (:class:`~lfd.data.ProcessedDemos` for a set, a list
for a list). Channels are found by name and unit, never by column position:

- angle channels are those in ``rad``: unwrapped before filtering and interpolation (``theta`` stays unwrapped);
  the bearings among them (:data:`BEARINGS`) are wrapped back to (-pi, pi] and are not smoothed;
- the idle trim reads ``v`` and ``omega`` (``idle_source="controls"``) or ``x``, ``y`` and, when there is one,
  ``theta`` (``"position"``), converted from their units (m, cm, mm, rad, deg and their rates) to the SI
  thresholds ``idle_speed`` [m/s] and ``idle_omega`` [rad/s]; a unit that cannot be converted is an error, and
  ``idle_source=None`` trims nothing; ``"auto"`` takes what the channels allow (:func:`idle_source_for`):
  the controls when there are controls, the positions when there are only positions, else nothing;
- the Savitzky-Golay window defaults to the robot's 0.9 s, shortened to a tenth of the shortest demonstration
  (:func:`default_window`), so a 3 s pen stroke is not smoothed over a third of its length;
- streams (a robot's commands) are trimmed and rescaled in time with the samples.

The pipeline of :func:`preprocess_demos` is, per demonstration:

1. :func:`filter_demo` -- zero-phase noise filter (Savitzky-Golay or Butterworth + ``filtfilt``), so the filtered
   curves are not delayed with respect to time;
2. :func:`trim_idle` -- drop the idle start and end (planar speed below ``idle_speed`` and turn rate below
   ``idle_omega``);
3. :func:`resample` -- ``n_samples`` equally spaced samples over the demo's own trimmed duration, then time
   rescaled to the mean trimmed duration of all demos, so every demo runs on the same time axis ``0 .. T_mean``;
4. optionally :func:`dtw_align` -- dynamic time warping of every demo onto a reference demo.

Time is in seconds; every other channel keeps its own unit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import signal
from scipy.ndimage import median_filter

from lfd.data.channels import IDLE_SOURCES, TURTLEBOT
from lfd.data.channels import VARIABLES as VARIABLES  # re-exported, as it always was
from lfd.data.checks import BEARINGS as BEARINGS
from lfd.data.checks import DEFAULT_VARIABLES as DEFAULT_VARIABLES
from lfd.data.checks import VARIABLE_SOURCES as VARIABLE_SOURCES
from lfd.data.checks import PreprocessError as PreprocessError
from lfd.data.checks import checked_demo as checked_demo
from lfd.data.checks import demo_label
from lfd.data.checks import require_channels as require_channels
from lfd.data.demos import Channels, Demonstration, DemoSet, ProcessedDemos
from lfd.metrics import dtw, wrap_angle

#: The Turtlebot channels that :func:`filter_demo` smooths by default: every channel but the bearings.
FILTERED_FIELDS = tuple(n for n in TURTLEBOT.names if n not in BEARINGS)

#: Units whose angles :func:`_unwrap` unwraps, with their period.
_ANGLE_UNITS = {"rad": None, "deg": 360.0}
#: Factor to SI of the units the idle thresholds can be compared with (lengths and angles, and their rates).
_TO_SI = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "rad": 1.0, "deg": math.pi / 180.0}


#: The Savitzky-Golay window [s] of the robot's demonstrations (10 Hz odometry, 15-30 s each).
ROBOT_WINDOW = 0.9
#: The default window is at most this fraction of the shortest demonstration's duration.
WINDOW_FRACTION = 0.1


def _with_meta(demo: Demonstration, **meta) -> dict:
    return {**demo.meta, **meta}


def _si(demo: Demonstration, name: str, label: str) -> float:
    """Factor taking channel ``name`` (a length or angle, or its rate per second) to SI units."""
    unit = demo.unit(name)
    base = unit[:-2] if unit.endswith("/s") else unit
    if base not in _TO_SI:
        raise PreprocessError(
            f"{label}: channel {name!r} is in {unit!r}, which the idle thresholds (m/s, rad/s) "
            f"cannot be compared with; give it in m, cm, mm, rad or deg (per second for rates), "
            f"or trim nothing (idle_source=None)"
        )
    return _TO_SI[base]


def _convertible(demo: Demonstration, name: str) -> bool:
    unit = demo.unit(name)
    return (unit[:-2] if unit.endswith("/s") else unit) in _TO_SI


def idle_source_for(demo: Demonstration) -> tuple[str | None, str]:
    """The idle trim ``demo``'s channels allow, and why: ``"controls"`` when it has ``v`` and ``omega`` (in units
    the thresholds convert to), else ``"position"`` when it has ``x`` and ``y`` (in one such unit), else None.

    Returns
    -------
    (source, reason) : (str or None, str)
        ``reason`` says which channels were found (or missing) in a few words, for the printed choice.
    """
    names = demo.names
    if {"v", "omega"} <= set(names) and _convertible(demo, "v") and _convertible(demo, "omega"):
        return "controls", "the demonstrations have controls v, omega"
    if {"x", "y"} <= set(names):
        if demo.unit("x") == demo.unit("y") and _convertible(demo, "x"):
            return "position", "no controls (v, omega), positions x, y"
        return None, (
            f"positions in {demo.unit('x')!r}, {demo.unit('y')!r}, which the thresholds (m/s) cannot be compared with"
        )
    return None, f"neither controls (v, omega) nor positions (x, y) among {list(names)}"


def default_window(durations: Sequence[float]) -> float:
    """The Savitzky-Golay window [s] for demonstrations of these raw durations [s]: :data:`ROBOT_WINDOW`, or
    :data:`WINDOW_FRACTION` of the shortest when that is shorter (a window that long would smooth a short
    stroke's idle ends into its motion, so the trim could no longer find them)."""
    return float(min(ROBOT_WINDOW, WINDOW_FRACTION * min(durations)))


def _in_unit(value_si: float, demo: Demonstration, name: str) -> str:
    """``value_si`` (m/s or rad/s) written in channel ``name``'s rate unit (``20 mm/s``)."""
    unit = demo.unit(name)
    base = unit[:-2] if unit.endswith("/s") else unit
    return f"{value_si / _TO_SI[base]:g} {base}/s"


def describe_preprocessing(params: dict, demo: Demonstration) -> str:
    """One line saying what :func:`preprocess_demos` did (its ``meta["preprocess"]`` ``params``) to demos with
    ``demo``'s channels, thresholds in the channels' own units."""
    filt = params.get("filter")
    if filt in (None, "none"):
        what = ["no noise filter"]
    elif filt == "savgol":
        what = [f"savgol filter over {params.get('window', ROBOT_WINDOW):.3g} s"]
    else:
        what = [f"{filt} filter"]
    source = params.get("idle_source")
    pad = params.get("pad")
    # pad (before, None): only the idle start is trimmed, the end kept as recorded
    ends = "idle start trimmed" if isinstance(pad, (list, tuple)) and pad[1] is None else "idle ends trimmed"
    if source == "controls":
        what.append(
            f"{ends} on the controls (moving: v >= {_in_unit(params['idle_speed'], demo, 'v')} "
            f"or omega >= {_in_unit(params['idle_omega'], demo, 'omega')})"
        )
    elif source == "position":
        what.append(f"{ends} on the positions (moving: speed >= {_in_unit(params['idle_speed'], demo, 'x')})")
    else:
        what.append("no idle trim")
    reason = params.get("idle_reason")
    if reason:
        what[-1] += f" [{reason}]"
    what.append(f"{params['n_samples']} samples per demonstration")
    return "; ".join(what)


def _unwrap(demo: Demonstration) -> np.ndarray:
    """The values with every angle channel (unit rad or deg) unwrapped."""
    out = np.array(demo.values, dtype=float)
    for j, unit in enumerate(demo.units):
        if unit in _ANGLE_UNITS:
            period = _ANGLE_UNITS[unit]
            out[:, j] = np.unwrap(out[:, j]) if period is None else np.unwrap(out[:, j], period=period)
    return out


def _rewrap_bearings(demo: Demonstration, values: np.ndarray, bearings: Sequence[str] = BEARINGS) -> None:
    for name in bearings:
        if name in demo.names and demo.unit(name) == "rad":
            j = demo.index(name)
            values[:, j] = wrap_angle(values[:, j])


def _uniform_time(demo: Demonstration) -> Demonstration:
    """Linear interpolation onto a uniform time grid when the sensor times jitter by more than 1 %, because both
    filters assume equally spaced samples."""
    t = demo.time
    dt = np.diff(t)
    med = float(np.median(dt))
    if dt.max() - dt.min() <= 0.01 * med:
        return demo
    n = int(round((t[-1] - t[0]) / med)) + 1
    grid = np.linspace(t[0], t[-1], max(n, 2))
    return _interpolate(demo, grid, grid)


def _interpolate(demo: Demonstration, grid: np.ndarray, new_t: np.ndarray) -> Demonstration:
    src = _unwrap(demo)
    out = np.empty((len(grid), src.shape[1]))
    for col in range(src.shape[1]):
        out[:, col] = np.interp(grid, demo.time, src[:, col])
    _rewrap_bearings(demo, out)
    return demo.replace(time=new_t, values=out)


# --------------------------------------------------------------------------------------------- single steps
def filter_demo(
    demo,
    method: str | None,
    *,
    window: float = 0.9,
    polyorder: int = 2,
    cutoff: float = 1.0,
    order: int = 2,
    fields: Sequence[str] | None = None,
    index: int | None = None,
):
    """Zero-phase low-pass filter of the channels ``fields``.

    Parameters
    ----------
    demo : Demonstration
        Samples assumed close to equally spaced in time (resampled onto a uniform grid first when the spacing
        varies by more than 1 %).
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
    fields : sequence of str, optional
        Which channels to smooth (time is never touched); default every channel but the :data:`BEARINGS`
        (:data:`FILTERED_FIELDS` for the Turtlebot).

    Returns
    -------
    Demonstration
        A filtered copy; angle channels are returned unwrapped.
    """
    label = demo_label(demo, index)
    return _filter(
        checked_demo(demo, index),
        method,
        label,
        window=window,
        polyorder=polyorder,
        cutoff=cutoff,
        order=order,
        fields=fields,
    )


def _filter(
    demo: Demonstration,
    method,
    label: str,
    *,
    window: float = 0.9,
    polyorder: int = 2,
    cutoff: float = 1.0,
    order: int = 2,
    fields: Sequence[str] | None = None,
) -> Demonstration:

    if fields is None:
        fields = [n for n in demo.names if n not in BEARINGS]
    unknown = [f for f in fields if f not in demo.names]
    if unknown:
        raise PreprocessError(f"{label}: cannot filter field(s) {unknown}; choose from {demo.names}")
    if method in (None, "none"):
        return demo.replace(values=_unwrap(demo))
    demo = _uniform_time(demo)
    values = _unwrap(demo)
    n = values.shape[0]
    dt = float(np.median(np.diff(demo.time)))
    cols = [demo.index(f) for f in fields]
    data = values[:, cols]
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
            raise PreprocessError(
                f"{label}: butter cutoff {cutoff} Hz must lie in (0, {nyquist:g}) Hz "
                f"(the Nyquist frequency of the {1 / dt:g} Hz samples)"
            )
        b, a = signal.butter(order, cutoff / nyquist)
        padlen = min(3 * max(len(a), len(b)), n - 1)
        data = signal.filtfilt(b, a, data, axis=0, padlen=padlen)
    else:
        raise PreprocessError(f"{label}: unknown filter method {method!r}; use 'savgol', 'butter' or 'none'")
    values[:, cols] = data
    return demo.replace(values=values)


def idle_window(
    demo,
    idle_speed: float = 0.02,
    idle_omega: float = 0.05,
    pad: float | tuple[float, float | None] = 0.0,
    source: str | None = "controls",
    median: int = 5,
    index: int | None = None,
) -> tuple[float, float]:
    """Time window [s] of the demo's motion: from the first to the last moving sample, widened by ``pad``
    (seconds, or a pair (before, after): a skill that ends at rest keeps some of its rest; after None keeps the
    whole end, as recorded: only the idle start is trimmed).

    A sample is moving when its speed is at least ``idle_speed`` [m/s] or its turn rate is at least
    ``idle_omega`` [rad/s], so a robot that turns on the spot before driving off is not idle. With
    ``source="controls"`` speed and turn rate are the recorded odometry twist (channels ``v``, ``omega``), which is
    zero while the wheels stand still; with ``source="position"`` they are finite differences of x, y and the
    unwrapped heading ``theta`` (when the demo has one), which position noise of a few millimetres per sample at
    10 Hz already pushes above 2 cm/s, so filter first. The channels are converted to SI from their units first
    (a LASA position in mm is compared with ``idle_speed`` in m/s); ``source=None`` keeps the whole demo. Both
    signals pass a running median of ``median`` samples first: it removes isolated noise spikes but keeps the step
    from standing to driving where it is. Odometry noise with a standard deviation near ``idle_speed`` still needs
    a larger threshold (or ``source="position"`` when the pose is exact, as in the simulator).

    Returns
    -------
    (t_first, t_last) : tuple of float
        Sample times [s] of the first and last kept sample.
    """
    return _idle_window(
        checked_demo(demo, index, min_samples=3), idle_speed, idle_omega, pad, source, median, demo_label(demo, index)
    )


def _idle_window(
    demo: Demonstration, idle_speed: float, idle_omega: float, pad, source, median: int, label: str
) -> tuple[float, float]:

    pad_before, pad_after = (pad, pad) if np.ndim(pad) == 0 else pad
    keep_end = pad_after is None
    if idle_speed < 0 or idle_omega < 0 or pad_before < 0 or (not keep_end and pad_after < 0):
        raise PreprocessError(f"{label}: idle_speed, idle_omega and pad must be >= 0")
    t = demo.time
    if source is None:
        return float(t[0]), float(t[-1])
    if source == "controls":
        require_channels(demo, ("v", "omega"), label, "the idle trim on the controls (idle_source='controls')")
        speed = np.abs(demo["v"]) * _si(demo, "v", label)
        turn = np.abs(demo["omega"]) * _si(demo, "omega", label)
    elif source == "position":
        require_channels(demo, ("x", "y"), label, "the idle trim on the position (idle_source='position')")
        if demo.unit("x") != demo.unit("y"):
            raise PreprocessError(
                f"{label}: channels 'x' and 'y' are in different units ({demo.unit('x')!r}, {demo.unit('y')!r})"
            )
        speed = np.hypot(np.gradient(demo["x"], t), np.gradient(demo["y"], t)) * _si(demo, "x", label)
        if "theta" in demo.names:
            turn = np.abs(np.gradient(np.unwrap(demo["theta"]), t)) * _si(demo, "theta", label)
        else:
            turn = np.zeros_like(t)
    else:
        raise PreprocessError(f"{label}: idle source must be 'controls', 'position' or None, got {source!r}")
    if median > 1:
        speed = median_filter(speed, size=int(median), mode="nearest")
        turn = median_filter(turn, size=int(median), mode="nearest")
    moving = (speed >= idle_speed) | (turn >= idle_omega)
    if not moving.any():
        speed_channel, turn_channel = ("v", "omega") if source == "controls" else ("x", "theta")
        turn_text = f" and turn rate < {_in_unit(idle_omega, demo, turn_channel)}" if turn_channel in demo.names else ""
        raise PreprocessError(
            f"{label}: never moves (speed < {_in_unit(idle_speed, demo, speed_channel)}{turn_text} throughout)"
        )
    first = int(np.argmax(moving))
    last = len(t) - 1 - int(np.argmax(moving[::-1]))
    first = int(np.searchsorted(t, t[first] - pad_before, side="left"))
    last = len(t) - 1 if keep_end else int(np.searchsorted(t, t[last] + pad_after, side="right")) - 1
    if last - first < 1:
        raise PreprocessError(f"{label}: moves for a single sample only; nothing to learn from")
    return float(t[first]), float(t[last])


def trim_idle(
    demo,
    idle_speed: float = 0.02,
    idle_omega: float = 0.05,
    pad: float = 0.0,
    source: str | None = "controls",
    window: tuple[float, float] | None = None,
    index: int | None = None,
):
    """Drop the idle start and end of a demo (see :func:`idle_window`) and shift its time to start at 0.

    Parameters
    ----------
    window : (float, float), optional
        Keep the samples with times in this window [s] instead of detecting it; :func:`preprocess_demos` detects
        the window on the raw odometry twist and applies it to the filtered demo, because smoothing smears the
        step from standing to driving over half a filter window.

    Returns
    -------
    Demonstration
        A trimmed copy; stream samples (commands) outside the kept time window are dropped (the nearest one is
        kept when none is inside) and their times shifted alike. ``meta["trim"]`` holds the kept window
        ``[t_first, t_last]`` in the original times [s], ``meta["raw_duration"]`` the demo's duration before.
    """
    label = demo_label(demo, index)
    if window is None:
        window = idle_window(demo, idle_speed, idle_omega, pad, source, index=index)
    return _trim(checked_demo(demo, index), window, label)


def _trim(demo: Demonstration, window: tuple[float, float], label: str) -> Demonstration:
    t = demo.time
    keep_rows = (t >= window[0]) & (t <= window[1])
    if keep_rows.sum() < 2:
        raise PreprocessError(f"{label}: fewer than 2 samples inside the motion window {list(window)} s")
    time = np.array(t[keep_rows], dtype=float)
    values = np.array(demo.values[keep_rows], dtype=float)
    t0, t1 = float(time[0]), float(time[-1])
    time -= t0
    streams = {}
    for name, stream in demo.streams.items():
        st = stream.time
        keep = (st >= t0) & (st <= t1)
        if not keep.any():
            # A stream keeps at least one sample; keep the one closest to the motion.
            keep = np.zeros(len(st), bool)
            keep[int(np.argmin(np.abs(st - t0)))] = True
        streams[name] = Channels(np.clip(st[keep] - t0, 0.0, t1 - t0), stream.values[keep], stream.names, stream.units)
    return demo.replace(
        time=time, values=values, streams=streams, meta=_with_meta(demo, trim=[t0, t1], raw_duration=demo.duration)
    )


def resample(demo, n_samples: int, duration: float | None = None, index: int | None = None):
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
    Demonstration
        ``n_samples`` samples; angles interpolated unwrapped (``theta`` stays unwrapped).
    """
    label = demo_label(demo, index)
    return _resample(checked_demo(demo, index), n_samples, duration, label)


def _resample(demo: Demonstration, n_samples: int, duration: float | None, label: str) -> Demonstration:
    if int(n_samples) != n_samples or n_samples < 2:
        raise PreprocessError(f"{label}: n_samples must be an integer >= 2, got {n_samples!r}")
    t = demo.time
    grid = np.linspace(t[0], t[-1], int(n_samples))
    out = _interpolate(demo, grid, grid)
    if duration is not None:
        out = _rescale(out, duration, label)
    return out


def rescale_time(demo, duration: float, index: int | None = None):
    """Map the demo's time linearly onto ``0 .. duration`` [s] (samples and streams alike).

    Only the time changes: ``v`` and ``omega`` keep their recorded physical values, while the velocity of
    the data matrix is differentiated on the new axis. ``meta["time_scale"]`` accumulates the factor applied.
    """
    label = demo_label(demo, index)
    if not np.isfinite(duration) or duration <= 0:
        raise PreprocessError(f"{label}: duration must be a positive number of seconds, got {duration!r}")
    return _rescale(checked_demo(demo, index), duration, label)


def _rescale(demo: Demonstration, duration: float, label: str) -> Demonstration:
    if not np.isfinite(duration) or duration <= 0:
        raise PreprocessError(f"{label}: duration must be a positive number of seconds, got {duration!r}")
    t = demo.time
    t0, span = float(t[0]), float(t[-1] - t[0])
    scale = duration / span
    time = (t - t0) * scale
    time[-1] = duration
    streams = {
        name: Channels(np.clip((s.time - t0) * scale, 0.0, duration), s.values, s.names, s.units)
        for name, s in demo.streams.items()
    }
    return demo.replace(
        time=time, streams=streams, meta=_with_meta(demo, time_scale=float(demo.meta.get("time_scale", 1.0)) * scale)
    )


def dtw_align(demos: Sequence, reference: int = 0, fields: Sequence[str] = ("x", "y")) -> list:
    """Warp every demo onto the time axis of ``demos[reference]`` by DTW on the channels ``fields``.

    For every reference sample the matched samples of the other demo are averaged, so each result has exactly the
    reference's length and time axis. Streams (commands) keep their own (unwarped) times.

    Returns
    -------
    list of Demonstration
        Aligned copies; ``meta["dtw_distance"]`` holds the DTW cost [units of ``fields``] to the reference.
    """
    demos = list(demos)
    if not demos:
        raise PreprocessError("dtw_align: no demonstrations")
    if not 0 <= reference < len(demos):
        raise PreprocessError(f"dtw_align: reference {reference} out of range for {len(demos)} demos")
    return _dtw_align([checked_demo(d, k) for k, d in enumerate(demos)], reference, fields)


def _dtw_align(demos: list[Demonstration], reference: int, fields: Sequence[str]) -> list[Demonstration]:
    ref = demos[reference]
    bad = [f for f in fields if f not in ref.names]
    if bad or not fields:
        raise PreprocessError(f"dtw_align: unknown alignment field(s) {bad}; choose from {ref.names}")
    cols = [ref.index(f) for f in fields]
    ref_values = _unwrap(ref)
    n_ref = len(ref_values)
    out = []
    for k, demo in enumerate(demos):
        if k == reference:
            out.append(
                demo.replace(values=ref_values.copy(), meta=_with_meta(demo, dtw_distance=0.0, dtw_reference=reference))
            )
            continue
        values = _unwrap(demo)
        dist, path = dtw(ref_values[:, cols], values[:, cols])
        counts = np.bincount(path[:, 0], minlength=n_ref).astype(float)
        warped = np.zeros((n_ref, values.shape[1]))
        np.add.at(warped, path[:, 0], values[path[:, 1]])
        warped /= counts[:, None]
        _rewrap_bearings(demo, warped)
        out.append(
            demo.replace(
                time=ref.time, values=warped, meta=_with_meta(demo, dtw_distance=dist, dtw_reference=reference)
            )
        )
    return out


# --------------------------------------------------------------------------------------------- pipeline
def preprocess_demos(
    demos,
    *,
    n_samples: int,
    filter: str | None,
    idle_speed: float = 0.02,
    idle_omega: float = 0.05,
    pad: float | tuple[float, float | None] = 0.0,
    idle_source: str | None = "controls",
    filter_options: dict | None = None,
    window: float | None = None,
    time_axis: str = "mean",
    align: bool = False,
    reference: int | None = None,
    align_fields: Sequence[str] = ("x", "y"),
    duration: float | None = None,
):
    """Filter, trim, resample (and optionally DTW-align) demonstrations onto one common time axis.

    Parameters
    ----------
    demos : RawDemos or sequence of Demonstration
        Raw demonstrations, any channels (see the module docstring for what each step reads).
    n_samples : int
        Length of every processed demo (the pipeline's default: :data:`lfd.pipeline.parameters.DEFAULTS`).
    filter : {"savgol", "butter", "none", None}
        Noise filter of :func:`filter_demo`; ``filter_options`` are passed on to it (window, polyorder, cutoff,
        order, fields).
    idle_speed, idle_omega, pad, idle_source
        Idle detection of :func:`trim_idle` [m/s], [rad/s], [s] (or a pair (before, after); after None keeps
        every demo's end as recorded), ``"controls"``, ``"position"``, None or ``"none"`` (no trim), or
        ``"auto"``: what the channels allow (:func:`idle_source_for`).
    window : float, optional
        The Savitzky-Golay window [s] (also accepted in ``filter_options``); default :func:`default_window` of the
        raw durations.
    time_axis : {"mean", "normalized"}
        ``"mean"``: time runs ``0 .. T_mean`` [s], the mean trimmed duration; ``"normalized"``: ``0 .. 1``.
    align : bool
        Warp every demo onto ``demos[reference]`` by DTW on ``align_fields`` after resampling. ``reference``
        defaults to the demo whose trimmed duration is the median one.
    duration : float, optional
        A given time axis ``0 .. duration`` [s] instead of ``time_axis``: an existing model's time base, which new
        demonstrations for it must share (:func:`lfd.pipeline.stages.preprocess_onto`).

    Returns
    -------
    ProcessedDemos, or a list of Demonstration
        A set for a set (every demo on demo 0's time axis, which the others equal to rounding), a list for a list
        (every demo on its own axis ``0 .. T``); ``n_samples`` samples each. Every demo's ``meta`` gains
        ``duration`` (its own trimmed duration [s]), ``raw_duration``, ``trim``, ``time_scale``,
        ``common_duration`` (T_mean [s]) and ``preprocess`` (the parameters).
    """
    as_set = isinstance(demos, DemoSet)
    set_meta = dict(demos.meta) if as_set else {}
    demos = list(demos)
    if not demos:
        raise PreprocessError("no demonstrations to preprocess")
    if time_axis not in ("mean", "normalized"):
        raise PreprocessError(f"time_axis must be 'mean' or 'normalized', got {time_axis!r}")
    if duration is not None and not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise PreprocessError(f"duration must be a positive number of seconds, got {duration!r}")
    if idle_source not in (None, *IDLE_SOURCES):
        raise PreprocessError(
            f"idle_source must be one of {', '.join(map(repr, IDLE_SOURCES))} or None, got {idle_source!r}"
        )
    raws = [checked_demo(demo, k, min_samples=3) for k, demo in enumerate(demos)]
    idle_reason = None
    if idle_source == "auto":
        idle_source, idle_reason = idle_source_for(raws[0])
    elif idle_source == "none":
        idle_source = None
    opts = dict(filter_options or {})
    if window is not None:
        opts["window"] = window
    if filter == "savgol":
        opts.setdefault("window", default_window([d.duration for d in raws]))
        if not (isinstance(opts["window"], (int, float)) and math.isfinite(opts["window"]) and opts["window"] > 0):
            raise PreprocessError(f"the savgol window must be a positive number of seconds, got {opts['window']!r}")
    trimmed = []
    for k, raw in enumerate(raws):
        demo = demos[k]
        label = demo_label(demo, k)
        filtered = _filter(raw, filter, label, **opts)
        # The odometry twist is exactly zero while standing, so the motion window is found on the raw demo;
        # noisy positions have to be filtered before their differences say anything.
        motion = _idle_window(
            raw if idle_source == "controls" else filtered, idle_speed, idle_omega, pad, idle_source, 5, label
        )
        trimmed.append(_trim(filtered, motion, label))
    durations = np.array([d.duration for d in trimmed])
    common = float(duration) if duration is not None else float(durations.mean()) if time_axis == "mean" else 1.0
    params = dict(
        n_samples=int(n_samples),
        idle_speed=idle_speed,
        idle_omega=idle_omega,
        pad=pad,
        idle_source=idle_source,
        filter=filter,
        time_axis=time_axis if duration is None else "given",
        align=bool(align),
    )
    if filter == "savgol":
        params["window"] = float(opts["window"])
    if idle_reason is not None:
        params["idle_reason"] = idle_reason
    out = []
    for k, demo in enumerate(trimmed):
        r = _resample(demo, n_samples, common, demo_label(demos[k], k))
        out.append(
            r.replace(meta=_with_meta(r, duration=float(durations[k]), common_duration=common, preprocess=dict(params)))
        )
    if align:
        if reference is None:
            reference = int(np.argsort(durations)[len(durations) // 2])
        out = _dtw_align(out, reference, align_fields)
    if as_set:
        axis = out[0].time
        worst = max(float(np.max(np.abs(d.time - axis))) for d in out)
        assert worst <= 1e-9 * max(common, 1.0), worst  # each demo's rescaled axis, equal up to rounding
        return ProcessedDemos([d.replace(time=axis) for d in out], {**set_meta, "preprocessing": params})
    return out
