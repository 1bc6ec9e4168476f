"""Named channel layouts: which channels a kind of demonstration carries, and their units; the data matrix's
variables by the channels they name, and the channels the idle trim can read.

A layout is only a convention a source follows (the simulator, a ROS bag import); the demonstration types in
:mod:`lfd.data.demos` accept any channels. Units are SI strings as a person writes them (``m``, ``rad``,
``m/s``); LASA's are ``mm`` and ``mm/s``.

Names only, no numpy: the declared parameters (:mod:`lfd.pipeline.parameters`), which every ``lfd sweep`` checks
before anything runs, take their choices from here without loading scipy.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

__all__ = ["Layout", "TURTLEBOT", "TURTLEBOT_COMMANDS", "LASA", "VARIABLES", "IDLE_SOURCES", "resolve_columns"]


@dataclass(frozen=True)
class Layout:
    """Channel names and their units, in order."""

    names: tuple[str, ...]
    units: tuple[str, ...]

    def __post_init__(self):
        if len(self.names) != len(self.units):
            raise ValueError(f"layout has {len(self.names)} names but {len(self.units)} units")

    def unit(self, name: str) -> str:
        """Unit of channel ``name``."""
        try:
            return self.units[self.names.index(name)]
        except ValueError:
            raise KeyError(f"no channel {name!r} in layout ({', '.join(self.names)})") from None


#: The Turtlebot's samples (the simulator's, a ROS bag's; the time is every demonstration's own axis):
#: pose x, y [m] and heading theta [rad, counter-clockwise from +x] in the map frame; odometry v [m/s] and
#: omega [rad/s]; the shortest depth/scan range [m] and its bearing [rad, robot frame]; goal minus position [m].
TURTLEBOT = Layout(
    names=("x", "y", "theta", "v", "omega", "obstacle_distance", "obstacle_bearing", "goal_dx", "goal_dy"),
    units=("m", "m", "rad", "m/s", "rad/s", "m", "rad", "m", "m"),
)

#: The velocity commands sent to the base, the stream ``commands``.
TURTLEBOT_COMMANDS = Layout(names=("v", "omega"), units=("m/s", "rad/s"))

#: The LASA handwriting dataset: pen position [mm], its velocity [mm/s] and acceleration [mm/s^2].
LASA = Layout(names=("x", "y", "vx", "vy", "ax", "ay"), units=("mm", "mm", "mm/s", "mm/s", "mm/s^2", "mm/s^2"))

#: Variable name -> the data-matrix columns it expands to. Units are the channels': for the Turtlebot t [s];
#: x, y [m] (world frame); vx, vy [m/s] (world-frame planar velocity, the time derivative of the processed position
#: on the common time axis); heading [rad, unwrapped]; obstacle_distance [m]; goal_dx, goal_dy [m] (goal minus
#: position); v [m/s], omega [rad/s] (the recorded odometry controls). Any channel name of the demos is a variable
#: too, taken as recorded (``("t", "x", "y")`` for a CSV of t, x, y).
VARIABLES: dict[str, tuple[str, ...]] = {
    "t": ("t",),
    "position": ("x", "y"),
    "velocity": ("vx", "vy"),
    "heading": ("heading",),
    "obstacle_distance": ("obstacle_distance",),
    "goal_delta": ("goal_dx", "goal_dy"),
    "controls": ("v", "omega"),
}

#: Values of ``idle_source`` besides None: ``"none"`` is None spelled as a string (for the CLI and the notebooks).
IDLE_SOURCES = ("auto", "controls", "position", "none")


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
