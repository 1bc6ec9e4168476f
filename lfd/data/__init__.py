"""Demonstrations as named channels with units, and where they come from (:mod:`lfd.data.sources`)."""

from lfd.data.channels import LASA, TURTLEBOT, TURTLEBOT_COMMANDS, Layout
from lfd.data.demos import TIME, Channels, DemoError, Demonstration, DemoSet, ProcessedDemos, RawDemos, validate

__all__ = [
    "TIME",
    "Channels",
    "DemoError",
    "DemoSet",
    "Demonstration",
    "ProcessedDemos",
    "RawDemos",
    "validate",
    "Layout",
    "TURTLEBOT",
    "TURTLEBOT_COMMANDS",
    "LASA",
]
