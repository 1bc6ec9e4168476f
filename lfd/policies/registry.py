"""Policies by name: one constructor for every kind the CLI, notebooks and rollouts use."""

from __future__ import annotations

from lfd.policies.stable import StablePolicy
from lfd.policies.state_driven import StateDrivenPolicy
from lfd.policies.time_driven import TimeDrivenPolicy
from lfd.world.maps import Map


def make_policy(kind: str, mixture, map: Map, **kwargs):
    """A :class:`TimeDrivenPolicy` ("time") or :class:`StateDrivenPolicy` ("state") for ``map``, or a
    :class:`lfd.policies.stable.StablePolicy` ("stable", ``mixture`` then a :class:`lfd.models.stable.StableDS`)."""
    if kind == "time":
        return TimeDrivenPolicy.for_map(mixture, map, **kwargs)
    if kind == "state":
        kwargs.setdefault("range_max", map.sensor.range_max)
        return StateDrivenPolicy.for_map(mixture, map, **kwargs)
    if kind == "stable":
        kwargs.setdefault("range_max", map.sensor.range_max)
        return StablePolicy.for_map(mixture, map, **kwargs)
    raise ValueError(f"unknown policy {kind!r}; choose 'time', 'state' or 'stable'")
