"""The evaluation's names, apart from the code that uses them (:mod:`lfd.evaluation.rollout`,
:mod:`lfd.evaluation.onboard`): the declared parameters (:mod:`lfd.pipeline.parameters`), which every ``lfd sweep``
checks before anything runs, take their choices from here without loading the simulator, the policies and
scikit-learn."""

from __future__ import annotations

__all__ = ["CONDITIONS", "REGIONS", "LOCALISATION", "OBSTACLES"]

#: The closed-loop conditions: the map's static obstacles, with the moving box, with sensor noise, with both.
CONDITIONS = ("static", "moving", "noise", "moving+noise")
#: The start regions: the demonstrations' own and the wider one around it.
REGIONS = ("demo", "wide")
#: How a robot with noisy odometry knows its pose: a particle filter against the map, dead reckoning, or the exact
#: pose (for studies).
LOCALISATION = ("particles", "dead_reckoning", "odometry")
#: What the policies know of the obstacles: the scan (moving ones tracked from it) or the map.
OBSTACLES = ("sensed", "map")
