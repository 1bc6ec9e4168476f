"""Named channel layouts: which channels a kind of demonstration carries, and their units.

A layout is only a convention a source follows (the simulator, a ROS bag import); the demonstration types in
:mod:`lfd.data.demos` accept any channels. Units are SI strings as a person writes them (``m``, ``rad``,
``m/s``); LASA's are ``mm`` and ``mm/s``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Layout", "TURTLEBOT", "TURTLEBOT_COMMANDS", "LASA"]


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
