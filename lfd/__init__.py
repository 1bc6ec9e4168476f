"""lfd: learning from demonstration with Gaussian mixture models.

The main names are here, imported on first use (so ``lfd --help`` and the data tools stay light):
demonstrations (:class:`RawDemos`, :class:`ProcessedDemos`, :class:`Demonstration`), learning
(:class:`GMMEstimator`, :class:`Mixture`, :class:`GMR`, :func:`select_n_components`, :func:`fit_from_demos`), the
task-parameterised GMM (:class:`TPGMMEstimator`, :class:`TaskParameterizedMixture`), the stable dynamical systems
(:class:`StableDS` for SEDS and LPV-DS, :class:`CLFDM`, :func:`fit_dynamics` from raw demonstrations with the
convergence they guarantee), any model file (:func:`load_model`), the policies (:func:`make_policy`,
:class:`TimeDrivenPolicy`, :class:`StateDrivenPolicy`, :class:`StablePolicy`) and maps (:func:`load_map`).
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
    "TPGMMEstimator": "lfd.models.tpgmm",
    "TaskParameterizedMixture": "lfd.models.tpgmm",
    "StableDS": "lfd.models.stable",
    "CLFDM": "lfd.models.clf",
    "load_model": "lfd.models.files",
    "make_policy": "lfd.policies.registry",
    "TimeDrivenPolicy": "lfd.policies.time_driven",
    "StateDrivenPolicy": "lfd.policies.state_driven",
    "StablePolicy": "lfd.policies.stable",
    "fit_from_demos": "lfd.pipeline.stages",
    "fit_dynamics": "lfd.pipeline.dynamics",
    "load_map": "lfd.world.maps",
    "Map": "lfd.world.maps",
}
__all__ = sorted(_NAMES)


def __getattr__(name):
    if name in _NAMES:
        return getattr(importlib.import_module(_NAMES[name]), name)
    raise AttributeError(f"module 'lfd' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
