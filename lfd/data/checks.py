"""What preprocessing (:mod:`lfd.data.preprocess`) and the data matrix (:mod:`lfd.data.matrix`) both need: the
variables' source channels, the bearings, the error and the checks of a demonstration.

Apart from the preprocessing, whose filters and idle trim import scipy.signal and scipy.ndimage (1.5 s of CPU):
a process that builds a data matrix of processed demonstrations or queries a model does not run them.
:mod:`lfd.data.preprocess` re-exports every name here.
"""

from __future__ import annotations

from collections.abc import Sequence

from lfd.data.demos import DemoError, Demonstration, validate

#: The channels each variable is computed from (velocity: the time derivative of the position channels).
VARIABLE_SOURCES: dict[str, tuple[str, ...]] = {"velocity": ("x", "y"), "heading": ("theta",)}

#: The variables of the paper's encoding (§4.3, Fig. 7-10).
DEFAULT_VARIABLES = ("t", "position", "velocity", "obstacle_distance", "goal_delta")

#: Angle channels that are bearings: wrapped to (-pi, pi] after interpolation and never smoothed by default. The
#: bearing of the nearest scan point jumps whenever another obstacle point becomes the nearest one, and smoothing
#: would invent bearings in between.
BEARINGS = ("obstacle_bearing",)


class PreprocessError(ValueError):
    """Input that preprocessing cannot work with (non-finite values, too short, never moving, ...)."""


# --------------------------------------------------------------------------------------------- checks
def demo_label(demo, index: int | None) -> str:
    """How errors name a demo: by its index, else its seed."""
    if index is not None:
        return f"demo {index}"
    seed = demo.meta.get("seed") if isinstance(demo, Demonstration) else None
    return f"demo (seed {seed})" if seed is not None else "demo"


def checked_demo(demo, index: int | None = None, min_samples: int = 2) -> Demonstration:
    """``demo`` once :func:`lfd.data.validate` has passed it, or a :class:`PreprocessError` naming the demo."""
    if not isinstance(demo, Demonstration):
        raise PreprocessError(
            f"{demo_label(demo, index)}: expected an lfd.data.Demonstration, got {type(demo).__name__}"
        )
    try:
        validate([demo], min_samples=min_samples)
    except DemoError as exc:
        raise PreprocessError(str(exc).replace("demo 0", demo_label(demo, index), 1)) from None
    return demo


def require_channels(demo: Demonstration, names: Sequence[str], label: str, what: str) -> None:
    missing = [n for n in names if n not in demo.names]
    if missing:
        raise PreprocessError(f"{label}: {what} needs channel(s) {missing}; the demo has {list(demo.names)}")
