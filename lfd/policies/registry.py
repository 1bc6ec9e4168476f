"""Policies by name: the one table the CLI, the pipeline, the studies and the rollouts build policies from.

A policy's module is imported when the policy is first asked for (:data:`POLICIES`), not with the table: the
stable policy distils a :class:`lfd.models.stable.StableDS` from the mixture it is given, which brings in
scikit-learn, scipy.optimize and scipy.stats (about 1.5 s of CPU), and a process that drives the time-driven or
the state-driven policy (a ROS node, ``lfd rollout --policy time``, a notebook's kernel) needs none of it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Mapping

from lfd.policies.base import UnicyclePolicy
from lfd.policies.names import NAMES
from lfd.world.maps import Map

# Each policy's module, imported by a constant name (lfd.sweep.cache reads those to find what a notebook can run).
_CLASSES: dict[str, Callable[[], type[UnicyclePolicy]]] = dict(
    zip(
        NAMES,
        (
            lambda: importlib.import_module("lfd.policies.time_driven").TimeDrivenPolicy,
            lambda: importlib.import_module("lfd.policies.state_driven").StateDrivenPolicy,
            lambda: importlib.import_module("lfd.policies.stable").StablePolicy,
        ),
        strict=True,
    )
)


class _Policies(Mapping):
    # A read-only mapping whose names need no import and whose classes are imported when looked up.
    def __getitem__(self, name: str) -> type[UnicyclePolicy]:
        return _CLASSES[name]()

    def __iter__(self) -> Iterator[str]:
        return iter(_CLASSES)

    def __len__(self) -> int:
        return len(_CLASSES)

    def __repr__(self) -> str:
        return f"POLICIES({', '.join(_CLASSES)})"


#: Policy name (:data:`lfd.policies.names.NAMES`) -> class, the class's module imported on first look-up.
#: "stable" takes a :class:`lfd.models.stable.StableDS` or the mixture it is distilled from.
POLICIES: Mapping[str, type[UnicyclePolicy]] = _Policies()


def policy_class(name: str) -> type[UnicyclePolicy]:
    """The class of policy ``name`` (its settings class is ``.Settings``)."""
    try:
        return POLICIES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown policy {name!r}; choose from {', '.join(map(repr, POLICIES))}") from None


def make_policy(name: str, model, map: Map, settings=None, **options) -> UnicyclePolicy:
    """Policy ``name`` of ``model`` on ``map``: ``policy_class(name).for_map(model, map, settings, **options)``
    (the map's goal, limits and sensor; ``settings`` default the class's, ``options`` its constructor's, e.g.
    ``obstacles="map"`` or ``moving_obstacle`` for "stable")."""
    return policy_class(name).for_map(model, map, settings, **options)
