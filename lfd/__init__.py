"""lfd: learning from demonstration with Gaussian mixture models.

The main names are here, imported on first use (so ``lfd --help`` and the data tools stay light):
demonstrations (:class:`RawDemos`, :class:`ProcessedDemos`, :class:`Demonstration`), learning
(:class:`GMMEstimator`, :class:`Mixture`, :class:`GMR`, :func:`select_n_components`) and maps (:func:`load_map`).
"""

import importlib

_NAMES = {
    "Demonstration": "lfd.data",
    "Channels": "lfd.data",
    "RawDemos": "lfd.data",
    "ProcessedDemos": "lfd.data",
    "TURTLEBOT": "lfd.data",
    "LASA": "lfd.data",
    "GMMEstimator": "lfd.models.gmm",
    "Mixture": "lfd.models.gmm",
    "GMR": "lfd.models.gmr",
    "select_n_components": "lfd.models.selection",
    "fit_from_demos": "lfd.pipeline.stages",
    "load_map": "lfd.world.maps",
    "Map": "lfd.world.maps",
}
__all__ = sorted(_NAMES)


def __getattr__(name):
    if name in _NAMES:
        return getattr(importlib.import_module(_NAMES[name]), name)
    raise AttributeError(f"module 'lfd' has no attribute {name!r}")
