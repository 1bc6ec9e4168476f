"""Closed-loop runs of a learned policy in the pybullet world: success, collisions, clearance, path, time.

A rollout starts the robot at rest at a pose, then every command period reads the robot's odometry (and, at the
sensor rate, the depth scan), asks the policy for (v, ω) and steps the world. It ends when the robot is within
``map.goal_tolerance`` of the goal (success), touches anything (the simulator's contacts: failure), or runs out of
``map.time_limit``.

Conditions
----------
``static``  the map as recorded;
``moving``  plus ``map.moving_obstacle``, a box crossing the corridor the demonstrations use;
``noise``   noisy odometry and depth: the robot localises against the known map with a particle filter fed by
            its noisy (v, ω) and its scan (or, as an option, integrates the noisy (v, ω) from the known start;
            the world's noise is on v and ω only, its sensed pose is the true one, so the noise would otherwise
            never reach a policy that reads positions), and every depth range carries Gaussian noise;
``moving+noise`` both.

What the robot knows
--------------------
Its pose (``localisation``, for the noise conditions) and the moving obstacles (``obstacles``: tracked from the
scan, or the map's box for studies) come from :mod:`lfd.evaluation.onboard`; every observation carries the scan
and the tracks beside the nearest reading. The traces record the pose the robot used and the dead-reckoned one
beside the true pose, and the nearest track; the summaries, the pose errors and (with the moving box) how well
the box was tracked.

Start regions
-------------
``demo`` and ``wide`` (:func:`lfd.evaluation.conditions.sample_starts`, which also holds the noise of the
conditions).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lfd import metrics
from lfd.evaluation.conditions import condition_settings, noise_seeds
from lfd.evaluation.onboard import (
    Onboard,
    check_localisation,
    check_obstacles,
    perception_seeds,
)
from lfd.io import atomic_write_npz
from lfd.policies.base import Observation, Policy
from lfd.world.maps import Map
from lfd.world.perception.field import nearest_reading
from lfd.world.references import reference_lengths
from lfd.world.sim import MultiRobotWorld

TRACE_FIELDS = (
    "t",
    "x",
    "y",
    "theta",
    "x_est",
    "y_est",
    "theta_est",
    "v_cmd",
    "omega_cmd",
    "obstacle_distance",
    "obstacle_bearing",
    "phase",
    "clearance",
    "x_dr",
    "y_dr",
    "theta_dr",
    "track_x",
    "track_y",
    "track_vx",
    "track_vy",
)


@dataclass
class Rollout:
    """One closed-loop run.

    Attributes
    ----------
    start : ndarray (3,)
        Start pose x, y [m], theta [rad].
    success : bool
        Reached the goal within tolerance, without contact, within the time limit.
    outcome : str
        "goal", "contact" or "timeout".
    min_clearance : float
        Smallest distance [m] between the robot's body and any obstacle, wall or the moving box over the run
        (robot radius subtracted; 0 or below is touching).
    path_length : float
        Length [m] of the path driven.
    reference_length : float
        Length [m] of the demonstrator's planned path from the same start (nan if none was computed).
    time_to_goal : float
        Seconds to reach the goal (nan if not reached).
    trace : ndarray (n, len(TRACE_FIELDS))
        Per command step: columns :data:`TRACE_FIELDS`.
    """

    start: np.ndarray
    success: bool
    outcome: str
    min_clearance: float
    path_length: float
    reference_length: float
    time_to_goal: float
    trace: np.ndarray
    info: dict = field(default_factory=dict)

    @property
    def relative_path_length(self) -> float:
        """Path length over the demonstrator's planned length from the same start."""
        if not np.isfinite(self.reference_length) or self.reference_length <= 0:
            return float("nan")
        return self.path_length / self.reference_length

    def column(self, name: str) -> np.ndarray:
        """The trace's column ``name`` (one of :data:`TRACE_FIELDS`), shape (n,)."""
        return self.trace[:, TRACE_FIELDS.index(name)]

    def columns(self, names) -> np.ndarray:
        """The trace's columns ``names``, shape (n, len(names)): ``columns(["x", "y", "theta"])`` is the pose."""
        return self.trace[:, [TRACE_FIELDS.index(n) for n in names]]


def _world(map: Map, starts: np.ndarray, seeds, *, moving_obstacle: bool, odometry_noise, depth_noise):
    return MultiRobotWorld(
        map, starts, seeds, odometry_noise=odometry_noise, depth_noise=depth_noise, moving_obstacle=moving_obstacle
    )


def _closed_loop(
    world,
    policy: Policy,
    *,
    time_limit: float,
    seeds=None,
    localisation: str = "particles",
    obstacles: str = "sensed",
    onboard: Onboard | None = None,
    observer=None,
    stop_at_goal: bool = True,
) -> list[tuple]:
    """Run ``policy`` from all starts of ``world`` (an :class:`lfd.world.sim.MultiRobotWorld` just reset) at once.

    Every robot goes through exactly the steps of a rollout of its own (see the module docstring); it leaves the
    world when it reaches the goal (unless not ``stop_at_goal``), touches anything, or at the time limit. The
    robots with odometry noise localise by ``localisation`` and every robot knows the moving obstacles by
    ``obstacles`` (:mod:`lfd.evaluation.onboard`), from its perception stream
    :func:`lfd.evaluation.onboard.perception_seeds` of its noise seed ``seeds``. ``observer(t, robots, onboard,
    tracks)``, when given, is called every command period after the robots sensed (for recordings of what they
    know). Returns per start ``(trace, outcome, contact_steps)``.
    """
    map, starts = world.map, world.starts
    n = len(starts)
    if not callable(getattr(policy, "commands", None)) or not callable(getattr(policy, "reset", None)):
        raise TypeError(f"a rollout needs an lfd.policies.base.Policy (reset, commands), got {type(policy).__name__}")
    if onboard is None:
        onboard = Onboard(map, localisation=localisation, obstacles=obstacles, moving_obstacle=world.moving_obstacle)
    onboard.reset(
        starts,
        perception_seeds(range(n) if seeds is None else seeds),
        odometry_noise=world.odometry_noise,
        depth_noise=world.depth_noise,
    )
    policy.reset(starts)
    # which robots trace their own estimate beside the true pose (fixed for the run)
    estimated = onboard.modes != "odometry"
    n_fields = len(TRACE_FIELDS)
    dt = world.command_period
    sensor_every = max(1, int(round(1.0 / (map.sensor.rate * dt))))
    n_max = int(math.ceil(time_limit / dt))
    traces = np.empty((n, n_max + 1, n_fields))
    rows_now = np.empty((n, n_fields))
    lengths = np.full(n, n_max + 1)
    outcomes = ["timeout"] * n
    used_phase = np.zeros(n)
    angles = world.angles
    scan = np.empty((n, len(angles)))
    scan[:] = world.depth_scan()
    d_obs, bearing = nearest_reading(map, scan, angles)
    track_cols = np.full((n, 4), np.nan)

    def nearest_track(tracks, poses: np.ndarray) -> np.ndarray:
        """x, y, vx, vy (k, 4) of each robot's nearest confirmed track (nan: none)."""
        if not tracks.valid.any():
            return np.full((len(poses), 4), np.nan)
        d = np.hypot(tracks.position[..., 0] - poses[:, None, 0], tracks.position[..., 1] - poses[:, None, 1])
        d = np.where(tracks.valid, d, np.inf)
        j = np.argmin(d, axis=1)
        rows = np.arange(len(j))
        out = np.empty((len(j), 4))
        out[:, :2], out[:, 2:] = tracks.position[rows, j], tracks.velocity[rows, j]
        out[~np.isfinite(d[rows, j])] = np.nan
        return out

    def finish(rows: np.ndarray, poses: np.ndarray, clearance: np.ndarray) -> None:
        """The last trace row of robots whose run ends now: at rest, as sensed last."""
        last = np.column_stack(
            [
                np.full(len(rows), world.time),
                poses,
                np.where(estimated[rows, None], onboard.estimate[rows], poses),
                np.zeros((len(rows), 2)),
                d_obs[rows],
                bearing[rows],
                used_phase[rows],
                clearance,
                np.where(estimated[rows, None], onboard.reckoned[rows], poses),
                track_cols[rows],
            ]
        )
        traces[rows, lengths[rows] - 1] = last

    any_estimated = bool(estimated.any())
    goal_x, goal_y = float(map.goal[0]), float(map.goal[1])
    # the active robots' rows of the scan, its nearest reading and its unexplained points, taken anew when a scan
    # comes or robots leave (in between they are the same numbers)
    sensed_for = -1
    for k in range(n_max):
        act = world.active
        if len(act) == 0:
            break
        t = world.time
        sensing = k % sensor_every == 0
        odo = onboard.localise(act, world.odometry(), dt, first=k == 0, sensing=sensing)
        if sensing:
            if k > 0:  # k = 0 reads the scan taken at the start
                scan[act] = world.depth_scan()
                d_obs[act], bearing[act] = nearest_reading(map, scan[act], angles)
            scan_act = scan[act]
            odo = onboard.sense(t, act, odo, scan_act, angles)
        elif sensed_for != len(act):
            scan_act = scan[act]
        if sensing or sensed_for != len(act):
            d_act, b_act, unexplained_act = d_obs[act], bearing[act], onboard.unexplained[act]
            sensed_for = len(act)
        tracks = onboard.tracks(t, act)
        near_track = nearest_track(tracks, odo[:, :2])
        track_cols[act] = near_track
        if observer is not None:
            observer(t, act, onboard, tracks)
        v, w = policy.commands(
            Observation(
                t,
                odo,
                d_act,
                b_act,
                robots=act,
                tracks=tracks,
                scan=scan_act,
                scan_angles=angles,
                unexplained=unexplained_act,
            )
        )
        # the phase each command was made for (the clock for a policy without one)
        phase = policy.last_.get("phase", t)
        used_phase[act] = phase
        poses = world.poses()
        # this period's trace rows, columns TRACE_FIELDS, filled in place
        row = rows_now[: len(act)]
        row[:, 0] = t
        row[:, 1:4] = poses
        row[:, 4:7] = odo[:, :3]
        row[:, 7], row[:, 8] = v, w
        row[:, 9], row[:, 10], row[:, 11] = d_act, b_act, phase
        row[:, 12] = world.clearance()
        row[:, 13:16] = np.where(estimated[act, None], onboard.reckoned[act], poses) if any_estimated else poses
        row[:, 16:20] = near_track
        traces[act, k] = row
        world.step(v, w)
        contact = world.had_contact
        poses = world.poses()
        goal = ~contact & (np.hypot(poses[:, 0] - goal_x, poses[:, 1] - goal_y) <= map.goal_tolerance)
        goal &= stop_at_goal
        done = contact | goal
        if done.any():
            for i, hit in zip(act[done].tolist(), contact[done].tolist()):
                outcomes[i] = "contact" if hit else "goal"
            lengths[act[done]] = k + 2
            finish(act[done], poses[done], world.clearance()[done])
            world.retire(done)
    act = world.active
    if len(act):
        finish(act, world.poses(), world.clearance())
    contact_steps = world.contact_steps
    return [(traces[i, : lengths[i]], outcomes[i], int(contact_steps[i])) for i in range(n)]


def rollout_from_trace(
    map: Map,
    start,
    trace: np.ndarray,
    outcome: str,
    contact_steps: int,
    *,
    reference_length: float = np.nan,
    moving_obstacle: bool = False,
) -> Rollout:
    """The :class:`Rollout` of a run on ``map`` from its ``start`` (3,), ``trace`` (n, len(TRACE_FIELDS)),
    ``outcome`` and number of contact steps (what the ROS sim node reports of an episode)."""
    start = np.asarray(start, dtype=float)
    trace = np.asarray(trace, dtype=float).reshape(-1, len(TRACE_FIELDS))
    min_clearance = float(trace[:, TRACE_FIELDS.index("clearance")].min())
    if outcome == "contact":
        min_clearance = min(min_clearance, 0.0)
    col = {name: i for i, name in enumerate(TRACE_FIELDS)}
    true, est, dr = (
        trace[:, [col["x"], col["y"]]],
        trace[:, [col["x_est"], col["y_est"]]],
        trace[:, [col["x_dr"], col["y_dr"]]],
    )
    error, dr_error = np.hypot(*(est - true).T), np.hypot(*(dr - true).T)
    info = {
        "contact_steps": contact_steps,
        # how far the robot's own pose was from the true one [m]: at the end, and on average over the run
        "pose_error_end": float(error[-1]),
        "pose_error_mean": float(error.mean()),
        "dead_reckoning_error_end": float(dr_error[-1]),
        "dead_reckoning_error_mean": float(dr_error.mean()),
    }
    if moving_obstacle and map.moving_obstacle is not None:
        info.update(_tracking_errors(map, trace))
    return Rollout(
        start=start,
        success=outcome == "goal",
        outcome=outcome,
        min_clearance=min_clearance,
        path_length=metrics.path_length(trace[:, [col["x"], col["y"]]]),
        reference_length=float(reference_length),
        time_to_goal=float(trace[-1, col["t"]]) if outcome == "goal" else float("nan"),
        trace=trace,
        info=info,
    )


#: A track whose centre is within this distance [m] of the moving box's is taken as the box's when the tracking
#: error is measured.
TRACK_MATCH = 0.5


def _tracking_errors(map: Map, trace: np.ndarray) -> dict:
    """The error of the nearest track against the moving box (where that track is the box's): median centre and
    velocity errors [m, m/s] and the fraction of the run the box was tracked while within the sensor's range."""
    col = {name: i for i, name in enumerate(TRACE_FIELDS)}
    mo = map.moving_obstacle
    t = trace[:, col["t"]]
    centre = mo.center_at(t)
    moving = (t >= mo.t_start) & (t < mo.t_end)
    velocity = np.where(moving[:, None], np.asarray(mo.velocity, float), 0.0)
    track = trace[:, [col["track_x"], col["track_y"]]]
    err = np.hypot(*(track - centre).T)
    mine = np.isfinite(err) & (err < TRACK_MATCH)
    near = np.hypot(*(centre - trace[:, [col["x"], col["y"]]]).T) < map.sensor.range_max
    verr = np.hypot(*(trace[:, [col["track_vx"], col["track_vy"]]] - velocity).T)
    # None, not nan, where there is nothing to measure: rollouts compare equal (nan != nan)
    return {
        "track_position_error": float(np.median(err[mine])) if mine.any() else None,
        "track_velocity_error": float(np.median(verr[mine])) if mine.any() else None,
        "tracked_fraction": float(mine[near].mean()) if near.any() else None,
    }


def run_in_world(
    world,
    policy,
    *,
    time_limit: float | None = None,
    seeds=None,
    localisation: str = "particles",
    obstacles: str = "sensed",
    stop_at_goal: bool = True,
    reference_lengths=None,
    onboard: Onboard | None = None,
) -> list[Rollout]:
    """Run ``policy`` in closed loop from every start of ``world``, just reset: the loop of :func:`evaluate`.

    For a caller that builds the world itself, or stands between it and the policy: the frozen engine of
    ``lfd bench rollout``, and the ROS sim node (:mod:`lfd.ros.sim`), which passes a view of a
    :class:`lfd.world.sim.MultiRobotWorld` that keeps the scans it takes and a policy that is the ROS graph (each
    command period publishes the robot's odometry and scan and returns the ``/cmd_vel`` it gets back), so a run
    on the graph is this loop, step for step.

    Parameters
    ----------
    world : lfd.world.sim.MultiRobotWorld
        Just reset (or anything with its interface: ``map``, ``starts``, ``moving_obstacle``, ``odometry_noise``
        and ``depth_noise`` (n,), ``angles``, ``active``, ``time``, ``command_period``, ``odometry``,
        ``depth_scan``, ``poses``, ``clearance``, ``step``, ``had_contact``, ``retire``, ``contact_steps``).
    policy : lfd.policies.base.Policy
    time_limit : float, optional
        Seconds; default ``world.map.time_limit``.
    seeds : sequence of int (n,), optional
        The robots' noise seeds, from which their perception streams come (default 0..n-1).
    localisation, obstacles : str
        As for :func:`evaluate`.
    stop_at_goal : bool
        End a run at the goal (the rollouts' rule); false runs until contact or the time limit (a demonstrator
        that stops by itself).
    reference_lengths : array-like (n,), optional
        The demonstrator's planned path lengths [m] from the starts (nan without).
    onboard : Onboard, optional
        What runs on board (default: an :class:`lfd.evaluation.onboard.Onboard` of ``localisation`` and
        ``obstacles``), reset by the loop.

    Returns
    -------
    list of Rollout
        One per start of ``world``.
    """
    check_localisation(localisation)
    check_obstacles(obstacles)
    map = world.map
    starts = np.asarray(world.starts, dtype=float).reshape(-1, 3)
    refs = np.full(len(starts), np.nan) if reference_lengths is None else np.asarray(reference_lengths, dtype=float)
    runs = _closed_loop(
        world,
        policy,
        time_limit=float(map.time_limit if time_limit is None else time_limit),
        seeds=seeds,
        localisation=localisation,
        obstacles=obstacles,
        onboard=onboard,
        stop_at_goal=bool(stop_at_goal),
    )
    moving = bool(world.moving_obstacle)
    return [
        rollout_from_trace(map, start, *run, reference_length=ref, moving_obstacle=moving)
        for start, ref, run in zip(starts, refs, runs)
    ]


def run_rollout(
    map: Map,
    policy,
    start,
    *,
    seed: int = 0,
    moving_obstacle: bool = False,
    odometry_noise: float = 0.0,
    depth_noise: float = 0.0,
    localisation: str = "particles",
    obstacles: str = "sensed",
    time_limit: float | None = None,
    costmap=None,
    reference: bool = True,
) -> Rollout:
    """Run ``policy`` in closed loop from ``start``.

    Parameters
    ----------
    map : Map
    policy : lfd.policies.base.Policy
    start : array-like (3,)
        x, y [m], theta [rad].
    seed : int
        Seed of the sensor noise.
    moving_obstacle : bool
        Add the map's moving box.
    odometry_noise, depth_noise : float
        Noise std [m/s and rad/s; m].
    localisation : {"particles", "dead_reckoning", "odometry"}
        How a robot with odometry noise knows its pose (:mod:`lfd.evaluation.onboard`).
    obstacles : {"sensed", "map"}
        Where the moving obstacles the policy sees come from (:mod:`lfd.evaluation.onboard`).
    time_limit : float, optional
        Seconds; default ``map.time_limit``.
    costmap : optional
        The demonstrator's costmap, reused for the reference path.
    reference : bool
        Plan the demonstrator's path from the start for ``reference_length``.

    Raises
    ------
    ValueError
        If the start is outside the arena or inside an obstacle.
    """
    start = np.asarray(start, dtype=float)
    check_localisation(localisation)
    check_obstacles(obstacles)
    with _world(
        map,
        start[None, :],
        [seed],
        moving_obstacle=moving_obstacle,
        odometry_noise=odometry_noise,
        depth_noise=depth_noise,
    ) as world:
        ((trace, outcome, contact_steps),) = _closed_loop(
            world,
            policy,
            time_limit=float(map.time_limit if time_limit is None else time_limit),
            seeds=[seed],
            localisation=localisation,
            obstacles=obstacles,
        )
    ref = reference_lengths(map, start[None, :2], costmap=costmap)[0] if reference else np.nan
    return rollout_from_trace(
        map, start, trace, outcome, contact_steps, reference_length=ref, moving_obstacle=moving_obstacle
    )


def record_perception(
    map: Map,
    policy,
    start,
    *,
    condition: str = "moving+noise",
    seed: int = 0,
    localisation: str = "particles",
    obstacles: str = "sensed",
    time_limit: float | None = None,
    n_particles: int = 100,
) -> tuple[Rollout, dict]:
    """One rollout from ``start`` under ``condition`` with what the robot knows at every command period: its
    particle cloud (the first ``n_particles`` particles, with their weights) and its tracks.

    Returns
    -------
    rollout : Rollout
    perception : dict of ndarray
        ``t`` (k,) [s]; ``particles`` (k, p, 3) [m, m, rad] and ``weights`` (k, p) (empty p = 0 without the
        filter); ``track_position``, ``track_velocity``, ``track_half_size`` (k, m, 2) [m, m/s, m] and
        ``track_valid`` (k, m).
    """
    settings = condition_settings(condition)
    check_localisation(localisation)
    check_obstacles(obstacles)
    start = np.asarray(start, dtype=float)
    log: dict[str, list] = {k: [] for k in ("t", "particles", "weights", "position", "velocity", "half", "valid")}

    def observer(t, robots, onboard, tracks):
        if len(robots) == 0:
            return
        log["t"].append(t)
        use = onboard.uses_particles
        p = min(int(n_particles), onboard.filter.settings.n_particles) if use else 0
        log["particles"].append(onboard.filter.particles[0, :p].copy() if use else np.empty((0, 3)))
        log["weights"].append(onboard.filter.weights([0])[0, :p] if use else np.empty(0))
        log["position"].append(tracks.position[0])
        log["velocity"].append(tracks.velocity[0])
        log["half"].append(tracks.half_size[0])
        log["valid"].append(tracks.valid[0])

    seeds = noise_seeds(seed, [0])
    with _world(map, start[None, :], seeds, **settings) as world:
        ((trace, outcome, contact_steps),) = _closed_loop(
            world,
            policy,
            time_limit=float(map.time_limit if time_limit is None else time_limit),
            seeds=seeds,
            localisation=localisation,
            obstacles=obstacles,
            observer=observer,
        )
    run = rollout_from_trace(
        map, start, trace, outcome, contact_steps, reference_length=np.nan, moving_obstacle=settings["moving_obstacle"]
    )
    width = max((len(v) for v in log["valid"]), default=1)

    def pad(rows, shape):
        return np.array([np.pad(r, [(0, width - len(r))] + [(0, 0)] * (len(shape))) for r in rows]).reshape(
            len(rows), width, *shape
        )

    return run, {
        "t": np.array(log["t"]),
        "particles": np.array(log["particles"]),
        "weights": np.array(log["weights"]),
        "track_position": pad(log["position"], (2,)),
        "track_velocity": pad(log["velocity"], (2,)),
        "track_half_size": pad(log["half"], (2,)),
        "track_valid": pad(log["valid"], ()).astype(bool),
    }


def _references(map: Map, starts: np.ndarray, reference: bool, store) -> np.ndarray:
    return reference_lengths(map, starts[:, :2], store=store) if reference else np.full(len(starts), np.nan)


def evaluate(
    map: Map,
    policy,
    starts: np.ndarray,
    *,
    seed: int = 0,
    condition: str = "static",
    reference: bool = True,
    time_limit: float | None = None,
    batch_size: int | None = None,
    reference_store=None,
    localisation: str = "particles",
    obstacles: str = "sensed",
) -> tuple[dict, list[Rollout]]:
    """Run ``policy`` from every start (n, 3) under ``condition``; returns the summary and the rollouts.

    Rollout ``i`` draws its sensor noise from the seed ``(seed, i)``, so a rollout does not depend on which
    others ran before or beside it. ``batch_size`` robots share one simulation (default: all starts at once;
    1 runs them one at a time); every rollout's outcome and trace are the same whatever the batch size.
    :func:`evaluate_conditions` runs several conditions at once. ``reference`` plans the demonstrator's path
    from each start for the path ratio (:func:`lfd.world.references.reference_lengths`, kept in the folder
    ``reference_store`` when given). ``localisation`` (for the noise conditions) and ``obstacles`` (the moving
    ones): :mod:`lfd.evaluation.onboard`.
    """
    settings = condition_settings(condition)
    check_localisation(localisation)
    check_obstacles(obstacles)
    starts = np.asarray(starts, dtype=float).reshape(-1, 3)
    if batch_size is not None and int(batch_size) < 1:
        raise ValueError(f"batch_size must be at least 1, got {batch_size!r}")
    if batch_size is None:
        return evaluate_conditions(
            map,
            policy,
            [(condition, starts)],
            seed=seed,
            reference=reference,
            time_limit=time_limit,
            reference_store=reference_store,
            localisation=localisation,
            obstacles=obstacles,
        )[0]
    seeds = noise_seeds(seed, np.arange(len(starts)))
    size = int(batch_size)
    limit = float(map.time_limit if time_limit is None else time_limit)
    rollouts = []
    world = onboard = None
    try:
        for a in range(0, len(starts), size):
            batch, batch_seeds = starts[a : a + size], seeds[a : a + size]
            if world is None:
                world = _world(map, batch, batch_seeds, **settings)
                onboard = Onboard(
                    map, localisation=localisation, obstacles=obstacles, moving_obstacle=settings["moving_obstacle"]
                )
            else:
                world.reset(batch, batch_seeds)
            refs = _references(map, batch, reference, reference_store)
            for start, ref, run in zip(
                batch, refs, _closed_loop(world, policy, time_limit=limit, seeds=batch_seeds, onboard=onboard)
            ):
                rollouts.append(
                    rollout_from_trace(
                        map, start, *run, reference_length=ref, moving_obstacle=settings["moving_obstacle"]
                    )
                )
    finally:
        if world is not None:
            world.close()
    return summarize(rollouts), rollouts


def evaluate_starts(
    map: Map,
    policy,
    starts,
    indices,
    *,
    seed: int = 0,
    condition: str = "static",
    time_limit: float | None = None,
    localisation: str = "particles",
    obstacles: str = "sensed",
) -> list[Rollout]:
    """Rollouts of ``starts`` (m, 3), which are starts ``indices`` (m,) of a larger set: each exactly the rollout
    ``evaluate(map, policy, all_starts, seed=seed, condition=condition, reference=False, localisation=...,
    obstacles=...)`` gives for it (its noise and perception from the stream ``(seed, index)``), all ``m`` in one
    simulation. For sets too large to run at once; :func:`evaluate_starts_of` for several policies at once."""
    return evaluate_starts_of(
        map,
        [(policy, starts, indices)],
        seed=seed,
        condition=condition,
        time_limit=time_limit,
        localisation=localisation,
        obstacles=obstacles,
    )[0]


def evaluate_starts_of(
    map: Map,
    jobs,
    *,
    seed: int = 0,
    condition: str = "static",
    time_limit: float | None = None,
    localisation: str = "particles",
    obstacles: str = "sensed",
) -> list[list[Rollout]]:
    """:func:`evaluate_starts` of each (policy, starts (m, 3), indices (m,)) of ``jobs``, all in one simulation
    (each policy drives its own robots); returns each job's rollouts, each exactly what
    :func:`evaluate_starts` gives it alone."""
    settings = condition_settings(condition)
    check_localisation(localisation)
    check_obstacles(obstacles)
    jobs = [
        (policy, np.asarray(starts, dtype=float).reshape(-1, 3), np.asarray(indices, dtype=int).reshape(-1))
        for policy, starts, indices in jobs
    ]
    for _, starts, indices in jobs:
        if len(indices) != len(starts):
            raise ValueError(f"{len(indices)} indices for {len(starts)} starts")
    if not jobs:
        return []
    limit = float(map.time_limit if time_limit is None else time_limit)
    seeds = [s for _, _, indices in jobs for s in noise_seeds(seed, indices)]
    starts = np.vstack([starts for _, starts, _ in jobs])
    owner = np.repeat(np.arange(len(jobs)), [len(st) for _, st, _ in jobs])
    driver = jobs[0][0] if len(jobs) == 1 else _Together([policy for policy, _, _ in jobs], owner)
    with _world(map, starts, seeds, **settings) as world:
        runs = _closed_loop(
            world, driver, time_limit=limit, seeds=seeds, localisation=localisation, obstacles=obstacles
        )
    moving = settings["moving_obstacle"]
    rollouts = [
        rollout_from_trace(map, start, *run, reference_length=np.nan, moving_obstacle=moving)
        for start, run in zip(starts, runs)
    ]
    ends = np.cumsum([len(st) for _, st, _ in jobs])
    return [rollouts[e - len(st) : e] for e, (_, st, _) in zip(ends, jobs)]


def evaluate_conditions(
    map: Map,
    policy,
    runs,
    *,
    seed: int = 0,
    reference: bool = True,
    time_limit: float | None = None,
    reference_store=None,
    localisation: str = "particles",
    obstacles: str = "sensed",
) -> list[tuple[dict, list[Rollout]]]:
    """:func:`evaluate` for several (condition, starts) at once; returns its (summary, rollouts) per run.

    A batched rollout's cost is mostly per command period (the policy's and the world's numpy calls), not per
    robot, so runs whose conditions share a world share one simulation and one policy call per period: the
    static and noise conditions in one world, the moving-box conditions in another. Each robot keeps its own
    noise (none, or :data:`NOISE` with its localisation) and its stream ``(seed, i)`` with ``i`` its index in
    its own run, so every rollout is exactly the one ``evaluate(map, policy, starts, seed=seed,
    condition=condition)`` gives (``tests/evaluation/test_batched.py``).

    Parameters
    ----------
    runs : sequence of (str, array-like (n, 3))
        Condition (:data:`CONDITIONS`) and start poses of each run.
    reference, reference_store, localisation, obstacles
        As for :func:`evaluate`.
    """
    return evaluate_policies(
        map,
        [policy],
        runs,
        seed=seed,
        reference=reference,
        time_limit=time_limit,
        reference_store=reference_store,
        localisation=localisation,
        obstacles=obstacles,
    )[0]


class _Together:
    """Several policies driving the robots of one world, robot ``i`` by policy ``owner[i]``: each policy sees its
    own robots only, numbered as in a world of its own (in the order of ``owner``), so each drives them exactly
    as there."""

    def __init__(self, policies, owner: np.ndarray):
        self.policies = list(policies)
        self.owner = np.asarray(owner, dtype=int)
        self.local = np.empty(len(self.owner), dtype=int)
        for j in range(len(self.policies)):
            mine = np.flatnonzero(self.owner == j)
            self.local[mine] = np.arange(len(mine))
        self.last_: dict = {}

    def reset(self, starts) -> None:
        starts = np.asarray(starts, dtype=float).reshape(-1, 3)
        for j, policy in enumerate(self.policies):
            policy.reset(starts[self.owner == j])

    def commands(self, obs: Observation):
        n = obs.n
        v, w, phase = np.empty(n), np.empty(n), np.full(n, float(obs.t))
        who = self.owner[obs.robots]
        for j, policy in enumerate(self.policies):
            rows = (who == j).nonzero()[0]
            if not len(rows):
                continue  # all its robots are done: a world of its own would have ended
            part = Observation(
                obs.t,
                obs.odometry[rows],
                obs.obstacle_distance[rows],
                obs.obstacle_bearing[rows],
                robots=self.local[obs.robots[rows]],
                tracks=None if obs.tracks is None else obs.tracks.rows(rows),
                scan=None if obs.scan is None else obs.scan[rows],
                scan_angles=obs.scan_angles,
                unexplained=None if obs.unexplained is None else obs.unexplained[rows],
            )
            v[rows], w[rows] = policy.commands(part)
            phase[rows] = policy.last_.get("phase", obs.t)
        self.last_ = {"phase": phase}
        return v, w


def evaluate_policies(
    map: Map,
    policies,
    runs,
    *,
    seed: int = 0,
    reference: bool = True,
    time_limit: float | None = None,
    reference_store=None,
    localisation: str = "particles",
    obstacles: str = "sensed",
) -> list[list[tuple[dict, list[Rollout]]]]:
    """:func:`evaluate_conditions` for each of several policies on the same runs; returns its list per policy.

    The policies' robots share the worlds (one simulation, one sensing of the world per period for all of them;
    each policy is asked for the commands of its own robots), and every robot keeps the noise stream it has in
    its own policy's run, so each policy's rollouts are exactly those :func:`evaluate_conditions` gives it alone.
    """
    check_localisation(localisation)
    check_obstacles(obstacles)
    policies = list(policies)
    jobs = [(condition, np.asarray(starts, dtype=float).reshape(-1, 3)) for condition, starts in runs]
    if not jobs or not policies:
        return [[] for _ in policies]
    settings = [condition_settings(condition) for condition, _ in jobs]
    limit = float(map.time_limit if time_limit is None else time_limit)
    # every run's starts at once: one look-up (and at most one store write) for all of them
    refs = np.split(
        _references(map, np.vstack([starts for _, starts in jobs]).reshape(-1, 3), reference, reference_store),
        np.cumsum([len(starts) for _, starts in jobs])[:-1],
    )
    out: list = [[None] * len(jobs) for _ in policies]
    for moving in (False, True):
        group = [j for j, st in enumerate(settings) if st["moving_obstacle"] == moving]
        sizes = [len(jobs[j][1]) for j in group]
        per_policy = sum(sizes)
        traces = []
        if per_policy:
            noise = {
                key: np.tile(
                    np.concatenate([np.full(k, settings[j][key]) for j, k in zip(group, sizes)]), len(policies)
                )
                for key in ("odometry_noise", "depth_noise")
            }
            seeds = [s for j, k in zip(group, sizes) for s in noise_seeds(seed, np.arange(k))] * len(policies)
            starts = np.tile(np.vstack([jobs[j][1] for j in group]), (len(policies), 1))
            owner = np.repeat(np.arange(len(policies)), per_policy)
            driver = policies[0] if len(policies) == 1 else _Together(policies, owner)
            with _world(map, starts, seeds, moving_obstacle=moving, **noise) as world:
                traces = _closed_loop(
                    world, driver, time_limit=limit, seeds=seeds, localisation=localisation, obstacles=obstacles
                )
        first = np.cumsum([0, *sizes])
        for p in range(len(policies)):
            mine = traces[p * per_policy : (p + 1) * per_policy]
            for j, a, b in zip(group, first[:-1], first[1:]):
                rollouts = [
                    rollout_from_trace(map, start, *run, reference_length=ref, moving_obstacle=moving)
                    for start, ref, run in zip(jobs[j][1], refs[j], mine[a:b])
                ]
                out[p][j] = (summarize(rollouts), rollouts)
    return out


def _stats(values) -> dict | None:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if len(v) == 0:
        return None
    return {"mean": float(v.mean()), "median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}


def summarize(rollouts: list[Rollout]) -> dict:
    """Success rate, collisions, timeouts, clearance, relative path length, time to goal of a set of rollouts."""
    n = len(rollouts)
    ok = [r for r in rollouts if r.success]
    return {
        "n": n,
        "success_rate": sum(r.success for r in rollouts) / n if n else float("nan"),
        "collisions": sum(r.outcome == "contact" for r in rollouts),
        "timeouts": sum(r.outcome == "timeout" for r in rollouts),
        "min_clearance": _stats([r.min_clearance for r in rollouts]),
        "relative_path_length": _stats([r.relative_path_length for r in ok]),
        "path_length": _stats([r.path_length for r in ok]),
        "time_to_goal": _stats([r.time_to_goal for r in ok]),
        "failed_starts": [[round(float(c), 3) for c in r.start] + [r.outcome] for r in rollouts if not r.success],
        # the robot's own pose against the true one [m]: at the end of each run and averaged over it, and what
        # dead reckoning would have had on the same runs
        "pose_error_end": _stats([r.info.get("pose_error_end", np.nan) for r in rollouts]),
        "pose_error_mean": _stats([r.info.get("pose_error_mean", np.nan) for r in rollouts]),
        "dead_reckoning_error_end": _stats([r.info.get("dead_reckoning_error_end", np.nan) for r in rollouts]),
        **(
            {
                key: _stats([r.info[key] for r in rollouts])
                for key in ("track_position_error", "track_velocity_error", "tracked_fraction")
            }
            if rollouts and all("tracked_fraction" in r.info for r in rollouts)
            else {}
        ),
    }


def save_traces(path, results: dict[tuple[str, str, str], list[Rollout]], meta: dict | None = None) -> Path:
    """Write every trace to one ``.npz`` (schema ``lfd.traces/1``): per (policy, condition, region) the starts,
    outcomes and a concatenated trace with a rollout index column."""

    arrays = {}
    keys = []
    for (policy, condition, region), rollouts in results.items():
        key = f"{policy}__{condition}__{region}".replace("+", "_")
        keys.append([policy, condition, region, key])
        arrays[f"{key}__starts"] = np.array([r.start for r in rollouts])
        arrays[f"{key}__outcomes"] = np.array([r.outcome for r in rollouts])
        arrays[f"{key}__trace"] = np.vstack(
            [np.column_stack([np.full(len(r.trace), i), r.trace]) for i, r in enumerate(rollouts)]
        )
    meta = dict(meta or {})
    meta.update(groups=keys, trace_fields=["rollout", *TRACE_FIELDS])
    return atomic_write_npz(path, "lfd.traces/1", arrays, meta)
