"""Policies by name: the one table the CLI, the pipeline, the studies and the rollouts build policies from."""

from __future__ import annotations

from lfd.policies.base import UnicyclePolicy
from lfd.policies.names import NAMES
from lfd.policies.stable import StablePolicy
from lfd.policies.state_driven import StateDrivenPolicy
from lfd.policies.time_driven import TimeDrivenPolicy
from lfd.world.maps import Map

#: Policy name (:data:`lfd.policies.names.NAMES`) -> class. "stable" takes a :class:`lfd.models.stable.StableDS` or
#: the mixture it is distilled from.
POLICIES: dict[str, type[UnicyclePolicy]] = dict(
    zip(NAMES, (TimeDrivenPolicy, StateDrivenPolicy, StablePolicy), strict=True)
)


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
