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
_STAGES = (
    "FitResult",
    "ReferenceCheck",
    "Retrieval",
    "UpdateResult",
    "check_model",
    "check_reference",
    "closed_loop",
    "closed_loops",
    "closed_loop_models",
    "closed_loop_metrics",
    "closed_loop_values",
    "closed_loop_plan",
    "demos_metrics",
    "describe_demo",
    "fit",
    "fit_from_demos",
    "fit_metrics",
    "fit_stable_from_demos",
    "make_policy",
    "obstacle_sources",
    "closed_loop_header",
    "on_map",
    "preprocess",
    "preprocess_metrics",
    "preprocess_onto",
    "record_demos",
    "retrieval_rmse",
    "retrieve",
    "save_demo_files",
    "start_seed",
    "units_info",
    "update",
)

__all__ = [*_PARAMETERS, *_STAGES]


def __getattr__(name):
    # Constant module names, so that lfd.sweep.cache's import closure still sees both modules.
    if name in _PARAMETERS:
        return getattr(importlib.import_module("lfd.pipeline.parameters"), name)
    if name in _STAGES:
        return getattr(importlib.import_module("lfd.pipeline.stages"), name)
    raise AttributeError(f"module 'lfd.pipeline' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
