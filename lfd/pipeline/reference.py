"""The pipeline's fifth stage: the paper's §5.2 check of the learned law along one recorded demonstration
(notebook 05).

One of the stage modules of :mod:`lfd.pipeline` (see :mod:`lfd.pipeline.stages`), each importing only what its stage
runs."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lfd import metrics
from lfd.data.demos import Demonstration
from lfd.evaluation.control_check import reference_check
from lfd.evaluation.rollout import run_rollout
from lfd.params import ParameterError
from lfd.pipeline.demonstrations import on_map
from lfd.pipeline.parameters import check_parameters, default
from lfd.pipeline.rollouts import check_model
from lfd.policies.registry import make_policy
from lfd.world.maps import Map

#: The robot's demonstrations last about this long [s]: the time scale of the control law's look-ahead and gain.
ROBOT_DEMO_DURATION = 15.0


@dataclass
class ReferenceCheck:
    """The §5.2 check of one demo (``metrics``, ``arrays`` of :func:`lfd.evaluation.control_check.reference_check`,
    with the
    closed loop from the demo's start) and that closed-loop ``rollout``."""

    metrics: dict
    arrays: dict
    rollout: object


def check_reference(
    demos: Sequence[Demonstration],
    mixture,
    map: Map | None,
    *,
    reference_demo: int = default("reference_demo"),
    policy: str = default("policy"),
    seed: int = default("seed"),
) -> ReferenceCheck:
    """Controls computed for ``demos[reference_demo]`` (raw) against its recorded ones, and the policy run in
    closed loop from where that demo starts to move. With ``map`` None, or a user's demonstration off the map
    (positions only, any unit), the controls are compared with those its path implies and there is no closed
    loop (``rollout`` None)."""

    check_parameters(
        dict(reference_demo=reference_demo, n_demos=max(len(demos), 2), policy=policy, seed=seed), "check_reference"
    )
    if reference_demo >= len(demos):
        raise ParameterError(f"reference_demo={reference_demo}: only {len(demos)} demonstrations (numbered from 0)")
    reference = demos[reference_demo]
    if map is None or not on_map(reference):
        # A user's data off any map: the control law along the demonstration against the controls its path
        # implies, speeds bounded by twice the demonstrated ones; no robot to run in closed loop. The law's
        # look-ahead and heading gain are the robot's (1 s and 4/s for its ~15 s demonstrations) in the
        # demonstrations' own time scale, so a 3 s stroke is tracked as the robot tracks its path.
        xy = reference.channels(["x", "y"])
        speed = np.hypot(*np.gradient(xy, reference.time, axis=0).T)
        time_scale = float(mixture.info.get("duration") or reference.duration) / ROBOT_DEMO_DURATION
        known = mixture.info.get("variables") or ()
        check, arrays = reference_check(
            reference,
            mixture,
            xy[-1],
            command_rate=20.0,
            variables=tuple(v for v in ("position", "velocity", "goal_delta") if v in known),
            v_max=2.0 * float(speed.max()),
            omega_max=4.0 * np.pi,
            horizon=1.0 * time_scale,
            k_heading=4.0 / time_scale,
        )
        return ReferenceCheck({**check, "path_rmse_integrated": check["path_rmse"], "policy": policy}, arrays, None)
    check_model(mixture, map)
    check, arrays = reference_check(
        demos[reference_demo],
        mixture,
        map.goal,
        command_rate=map.command_rate,
        v_max=map.robot.v_max,
        omega_max=map.robot.omega_max,
    )
    start = arrays["poses"][0]  # x, y, theta where the reference demo starts to move
    ro = run_rollout(map, make_policy(policy, mixture, map), start, seed=seed, reference=False)
    sim_xy = np.column_stack([ro.column("x"), ro.column("y")])
    res = {
        **check,
        "path_rmse_integrated": check["path_rmse"],
        "policy": policy,
        "reached_goal": ro.success,
        "outcome": ro.outcome,
        "path_rmse_closed_loop": metrics.path_rmse(sim_xy, arrays["reference"]),
    }
    return ReferenceCheck(res, arrays, ro)
