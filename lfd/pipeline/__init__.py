"""The pipeline's stages, one function each, behind the CLI and the notebooks (:mod:`.stages`), and the
parameters they declare once (:mod:`.parameters`); :mod:`.artifacts` is what a notebook writes into its run folder.

Stages: :func:`record_demos` → :func:`preprocess` → :func:`fit` → :func:`retrieve` → :func:`check_reference` →
:func:`closed_loop`, and :func:`update` for new demonstrations into an existing model.
"""

import importlib

# The names below are imported on first use, like those of ``lfd``: ``from lfd.pipeline import artifacts`` (every
# notebook's and sweep job's run folder) must not load the stages and all they import (scipy, scikit-learn, the
# simulator), which costs more than a second of CPU in every kernel and worker that only writes a run folder.
_PARAMETERS = (
    "DEFAULTS",
    "PAPER_K",
    "PARAMS",
    "RELATIONS",
    "check_parameters",
    "default",
)
#: Each stage's names by the module that defines them: a notebook that only retrieves or runs the closed loop does not
#: import the fitting's scikit-learn (lfd.pipeline.stages, which also re-exports all of them), nor one that only
#: records demonstrations the preprocessing's scipy.signal.
_DEMONSTRATIONS = ("demos_metrics", "describe_demo", "on_map", "record_demos", "save_demo_files")
_PREPROCESSING = ("preprocess", "preprocess_metrics")
_RETRIEVAL = ("Retrieval", "retrieval_rmse", "retrieve")
_REFERENCE = ("ReferenceCheck", "check_reference")
_ROLLOUTS = (
    "check_model",
    "closed_loop",
    "closed_loop_header",
    "closed_loop_models",
    "closed_loops",
    "closed_loop_metrics",
    "closed_loop_plan",
    "closed_loop_values",
    "make_policy",
    "obstacle_sources",
    "start_seed",
)
_FITTING = (
    "FitResult",
    "UpdateResult",
    "fit",
    "fit_from_demos",
    "fit_metrics",
    "fit_stable_from_demos",
    "preprocess_onto",
    "units_info",
    "update",
)
_STAGES = (*_DEMONSTRATIONS, *_PREPROCESSING, *_RETRIEVAL, *_REFERENCE, *_ROLLOUTS, *_FITTING)

__all__ = [*_PARAMETERS, *_STAGES]


def __getattr__(name):
    # Constant module names, so that lfd.sweep.cache's import closure still sees both modules.
    if name in _PARAMETERS:
        return getattr(importlib.import_module("lfd.pipeline.parameters"), name)
    if name in _DEMONSTRATIONS:
        return getattr(importlib.import_module("lfd.pipeline.demonstrations"), name)
    if name in _PREPROCESSING:
        return getattr(importlib.import_module("lfd.pipeline.preprocessing"), name)
    if name in _RETRIEVAL:
        return getattr(importlib.import_module("lfd.pipeline.retrieval"), name)
    if name in _REFERENCE:
        return getattr(importlib.import_module("lfd.pipeline.reference"), name)
    if name in _ROLLOUTS:
        return getattr(importlib.import_module("lfd.pipeline.rollouts"), name)
    if name in _FITTING:
        return getattr(importlib.import_module("lfd.pipeline.stages"), name)
    raise AttributeError(f"module 'lfd.pipeline' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
