"""The names and numbers lfd's ROS nodes and ``lfd ros``'s parser share, in a module that imports nothing: the
parser is built for every ``lfd ros`` command, and a node should not load the simulator, the models and the
policies of the others (``lfd ros demonstrate`` starts in a third of the time ``lfd ros drive`` does).

The policies', conditions', start regions', obstacle sources' and localisations' names and the pipeline's
defaults are those of :mod:`lfd.policies.registry`, :mod:`lfd.evaluation.rollout`, :mod:`lfd.evaluation.onboard`
and :mod:`lfd.pipeline.parameters`
(``tests/ros/test_ros_units.py`` checks).
"""

from __future__ import annotations

__all__ = [
    "CLOCKS",
    "COMMAND_TIMEOUT",
    "WATCHDOG",
    "SIM",
    "DRIVE",
    "POLICY_NAMES",
    "CONDITIONS",
    "REGIONS",
    "DEFAULT_POLICY",
    "DEFAULT_STARTS",
    "MAX_STARTS",
    "DEFAULT_DEMOS",
    "OBSTACLES",
    "LOCALISATION",
]

#: The sim node's clocks (:mod:`lfd.ros.sim`).
CLOCKS = ("realtime", "lockstep")
#: Seconds without a command after which the real-time robot stops (the Kobuki base's cmd_vel timeout).
COMMAND_TIMEOUT = 0.6
#: Seconds without odometry or scan after which the drive node commands zero (one warning).
WATCHDOG = 0.5
#: Node names of a session's sim and drive nodes (in its namespace).
SIM, DRIVE = "lfd_sim", "lfd_drive"
#: :data:`lfd.policies.registry.POLICIES`' names.
POLICY_NAMES = ("time", "state", "stable")
#: :data:`lfd.evaluation.names.CONDITIONS` and ``REGIONS``.
CONDITIONS = ("static", "moving", "noise", "moving+noise")
REGIONS = ("demo", "wide")
#: The pipeline's defaults (:data:`lfd.pipeline.parameters.DEFAULTS`) of the policy, the starts per region (and
#: their most), the demonstrations.
DEFAULT_POLICY = "time"
DEFAULT_STARTS, MAX_STARTS = 10, 1000
DEFAULT_DEMOS = 10
#: :data:`lfd.evaluation.onboard.OBSTACLES` and ``LOCALISATION``, with the pipeline's defaults first.
OBSTACLES = ("sensed", "map")
LOCALISATION = ("particles", "dead_reckoning", "odometry")
