"""The pipeline's second stage: filter, trim and resample demonstrations onto one time axis (notebook 02, and
inside ``lfd fit``).

One of the stage modules of :mod:`lfd.pipeline` (see :mod:`lfd.pipeline.stages`), each importing only what its stage
runs."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lfd.data.demos import Demonstration, DemoSet, ProcessedDemos
from lfd.data.preprocess import preprocess_demos
from lfd.pipeline.parameters import check_parameters, default


def preprocess(
    demos: Sequence[Demonstration],
    *,
    n_samples: int = default("n_samples"),
    filter: str = default("filter"),
    idle: str = default("idle"),
    window: float | None = default("window"),
    duration: float | None = None,
    keep_end: bool = False,
) -> ProcessedDemos:
    """Filter, trim the idle ends and resample every demo onto one time axis
    (:func:`lfd.data.preprocess.preprocess_demos`).

    ``demos``: a list or :class:`lfd.data.RawDemos` of any source. ``idle`` says what the idle trim reads:
    ``"auto"`` chooses from the channels present (the controls v, omega when there are any, else the positions
    x, y, else nothing), ``"controls"``, ``"position"`` or ``"none"``; ``window`` [s] is the savgol window
    (None: 0.9 s, or a tenth of the shortest demonstration). ``duration`` [s], when given, is the time axis (an
    existing model's: :func:`preprocess_onto`) instead of the demos' mean duration. ``keep_end`` trims only the
    idle start and keeps every demo's end as recorded (a dynamical system's demonstrations come to rest at its
    target, and the trim would cut their approach there: :mod:`lfd.pipeline.dynamics`).
    :func:`lfd.data.preprocess.describe_preprocessing` of ``meta["preprocessing"]`` says in one line what was done.

    Returns
    -------
    ProcessedDemos
        ``n_samples`` samples each, on ``0 .. T_mean`` [s] (``meta["common_duration"]``); the set's meta is the
        raw set's with ``preprocessing`` (the parameters, the idle trim as resolved).
    """

    check_parameters(dict(n_samples=n_samples, filter=filter, idle=idle, window=window), "preprocess")
    # Preprocessed as a list, each demo keeps its own axis rescaled onto 0 .. T (equal to rounding), as the
    # pipeline always had them: every model and metric stays what it was, bit for bit.
    processed = preprocess_demos(
        list(demos),
        n_samples=n_samples,
        filter=None if filter == "none" else filter,
        idle_source=idle,
        window=window,
        duration=duration,
        pad=(0.0, None) if keep_end else 0.0,
    )
    set_meta = dict(demos.meta) if isinstance(demos, DemoSet) else {}
    return ProcessedDemos(processed, {**set_meta, "preprocessing": processed[0].meta["preprocess"]})


def preprocess_metrics(processed: Sequence[Demonstration]) -> dict:
    """What notebook 02 reports: samples, the common duration [s], mean raw duration and idle time trimmed [s]."""
    trimmed = np.array([d.meta["raw_duration"] - d.meta["duration"] for d in processed])
    return {
        "n_samples": int(len(processed[0])),
        "common_duration": float(processed[0].meta["common_duration"]),
        "raw_duration_mean": float(np.mean([d.meta["raw_duration"] for d in processed])),
        "idle_trimmed_mean": float(trimmed.mean()),
    }
