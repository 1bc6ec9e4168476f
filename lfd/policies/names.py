"""The policies' names, apart from their classes (:mod:`lfd.policies.registry`): the declared parameters
(:mod:`lfd.pipeline.parameters`), which every ``lfd sweep`` checks before anything runs, take their choices from
here without loading the models and scikit-learn."""

from __future__ import annotations

__all__ = ["NAMES"]

#: Every policy's name, in the registry's order: the paper's time-driven GMR, GMR on the sensed state, and the
#: stable dynamical system distilled from the model.
NAMES = ("time", "state", "stable")
