"""Preprocessing of any demonstrations by channel name: :class:`~lfd.data.RawDemos` in, :class:`ProcessedDemos` out.

Nothing here assumes a robot or a unit system. Every step is off unless asked for, and what it needs comes from
the data (its sampling, each demo's own speed) or is a required argument:

- ``smooth``: Savitzky-Golay smoothing with a window given in samples (zero phase; none by default);
- ``idle_fraction``: trim the still ends, where the speed of the ``position`` channels stays below this fraction of
  the demo's peak speed (a ratio, so it holds in mm/s as in m/s; none by default);
- resampling to ``n_samples`` equally spaced samples over each demo's own span (default: the median number of
  samples the demos have), then time rescaled to the mean span, so every demo runs on one axis ``0 .. T_mean``.

Channels are interpolated as they are (velocities keep each demo's own speed; ``meta["time_scale"]`` of every demo
gives the factor its time was stretched by). The steps and their parameters are in the set's
``meta["preprocessing"]``.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from lfd.data.demos import DemoError, DemoSet, ProcessedDemos

__all__ = ["process", "idle_window"]


def idle_window(position: np.ndarray, time: np.ndarray, fraction: float) -> tuple[int, int]:
    """First and last sample (inclusive) where the speed of ``position`` (n, d) reaches ``fraction`` of its peak."""
    speed = np.linalg.norm(np.gradient(position, time, axis=0), axis=1)
    moving = np.flatnonzero(speed >= fraction * speed.max()) if speed.max() > 0 else np.array([], dtype=int)
    if len(moving) < 2:
        raise DemoError("the demonstration never moves (no speed above the idle fraction of its peak)")
    return int(moving[0]), int(moving[-1])


def process(demos: DemoSet, *, n_samples: int | None = None, smooth: int | None = None, polyorder: int = 2,
            idle_fraction: float | None = None, position: Sequence[str] = ("x", "y")) -> ProcessedDemos:
    """Smooth (optional), trim (optional) and resample every demo onto one common time axis.

    Parameters
    ----------
    demos : RawDemos
    n_samples : int, optional
        Samples per processed demo; default the median length of the demos.
    smooth : int, optional
        Savitzky-Golay window [samples, odd, > polyorder]; None: no smoothing.
    polyorder : int
        Savitzky-Golay polynomial order.
    idle_fraction : float, optional
        Trim the ends slower than this fraction (0..1) of each demo's peak speed of ``position``; None: no trim.
    position : sequence of str
        Channels whose speed the trim looks at.

    Returns
    -------
    ProcessedDemos
        Same channels, units, frames, streams dropped (they are at other rates); demo meta gains ``span``
        (the processed span [s] before rescaling) and ``time_scale`` (T_mean / span).
    """
    set_meta = dict(getattr(demos, "meta", {}))
    demos = list(demos)
    if not demos:
        raise DemoError("no demonstrations to process")
    n = int(np.median([len(d) for d in demos])) if n_samples is None else int(n_samples)
    if n < 2:
        raise DemoError(f"n_samples must be at least 2, got {n_samples!r}")
    if smooth is not None and (int(smooth) != smooth or smooth <= polyorder or smooth % 2 == 0):
        raise DemoError(f"smooth must be an odd window in samples larger than polyorder={polyorder}, got {smooth!r}")
    if idle_fraction is not None and not 0 < idle_fraction < 1:
        raise DemoError(f"idle_fraction must lie in (0, 1), got {idle_fraction!r}")
    parts = []
    for i, d in enumerate(demos):
        t, values = d.time, d.values
        if smooth is not None:
            from scipy.signal import savgol_filter
            if len(t) <= smooth:
                raise DemoError(f"demo {i}: {len(t)} samples are too few for a smoothing window of {smooth}")
            values = savgol_filter(values, int(smooth), polyorder, axis=0, mode="interp")
        if idle_fraction is not None:
            missing = [c for c in position if c not in d.names]
            if missing:
                raise DemoError(f"demo {i}: no position channel(s) {missing} to trim by (channels: {d.names})")
            a, b = idle_window(values[:, [d.index(c) for c in position]], t, idle_fraction)
            t, values = t[a:b + 1], values[a:b + 1]
        parts.append((d, t, values))
    spans = np.array([t[-1] - t[0] for _, t, _ in parts])
    common = float(spans.mean())
    axis = np.linspace(0.0, common, n)
    out = []
    for (d, t, values), span in zip(parts, spans):
        grid = np.linspace(t[0], t[-1], n)
        resampled = np.column_stack([np.interp(grid, t, values[:, j]) for j in range(values.shape[1])])
        out.append(d.replace(time=axis, values=resampled, streams={},
                             meta={**d.meta, "span": float(span), "time_scale": common / float(span)}))
    steps = {"n_samples": n, "smooth": smooth, "polyorder": polyorder if smooth is not None else None,
             "idle_fraction": idle_fraction, "position": list(position), "common_duration": common}
    return ProcessedDemos(out, {**set_meta, "preprocessing": steps})
