"""The pipeline's stages, one function each, behind the CLI and the notebooks (:mod:`.stages`), and the
parameters they declare once (:mod:`.parameters`); :mod:`.artifacts` is what a notebook writes into its run folder.

Stages: :func:`record_demos` → :func:`preprocess` → :func:`fit` → :func:`retrieve` → :func:`check_reference` →
:func:`closed_loop`, and :func:`update` for new demonstrations into an existing model.
"""

from lfd.pipeline.parameters import DEFAULTS, PAPER_K, PARAMS, RELATIONS, check_parameters, default
from lfd.pipeline.stages import (
    FitResult,
    ReferenceCheck,
    Retrieval,
    UpdateResult,
    check_model,
    check_reference,
    closed_loop,
    closed_loop_metrics,
    closed_loop_plan,
    demos_metrics,
    fit,
    fit_from_demos,
    fit_metrics,
    fit_stable_from_demos,
    preprocess,
    preprocess_metrics,
    preprocess_onto,
    record_demos,
    retrieval_rmse,
    retrieve,
    save_demo_files,
    start_seed,
    update,
)
from lfd.policies.registry import make_policy

__all__ = [
    "DEFAULTS",
    "PAPER_K",
    "PARAMS",
    "RELATIONS",
    "check_parameters",
    "default",
    "FitResult",
    "ReferenceCheck",
    "Retrieval",
    "UpdateResult",
    "check_model",
    "check_reference",
    "closed_loop",
    "closed_loop_metrics",
    "closed_loop_plan",
    "demos_metrics",
    "fit",
    "fit_from_demos",
    "fit_metrics",
    "fit_stable_from_demos",
    "make_policy",
    "preprocess",
    "preprocess_metrics",
    "preprocess_onto",
    "record_demos",
    "retrieval_rmse",
    "retrieve",
    "save_demo_files",
    "start_seed",
    "update",
]
