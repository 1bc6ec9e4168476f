"""What runs on board each robot between its sensors and its policy: localisation and moving-obstacle tracking.

:class:`Onboard` holds, for the n robots of a closed loop, how each one knows its pose and what moves around it:

Localisation (:data:`LOCALISATION`, for the robots whose odometry is noisy; the others read their odometry's
pose, which the simulator gives exactly)
    ``"particles"`` (default) the particle filter of :mod:`lfd.world.perception.localisation` against the known
    map; ``"dead_reckoning"`` the noisy (v, ω) integrated from the known start; ``"odometry"`` the odometry's pose
    (in this simulator the true one: a study of what the noise does without drift).
Moving obstacles (:data:`OBSTACLES`)
    ``"sensed"`` (default) the tracks of :mod:`lfd.world.perception.tracking` from each scan and pose estimate;
    ``"map"`` the map's moving box where the world has it, exactly (map knowledge, for studies).

Whatever the robot uses, the dead-reckoned pose is kept beside it, so a run reports what the filter gained.
"""

from __future__ import annotations

import numpy as np

from lfd.evaluation.names import LOCALISATION, OBSTACLES
from lfd.policies.unicycle import unicycle_step
from lfd.world.maps import Map
from lfd.world.perception.field import LikelihoodField
from lfd.world.perception.localisation import ParticleFilter, ParticleSettings
from lfd.world.perception.tracking import Tracker, TrackerSettings, Tracks, map_tracks, no_tracks

__all__ = ["LOCALISATION", "OBSTACLES", "Onboard", "perception_seeds"]


def check_localisation(value: str) -> str:
    if value not in LOCALISATION:
        raise ValueError(f"unknown localisation {value!r}; choose from {', '.join(LOCALISATION)}")
    return value


def check_obstacles(value: str) -> str:
    if value not in OBSTACLES:
        raise ValueError(f"unknown obstacle source {value!r}; choose from {', '.join(OBSTACLES)}")
    return value


def perception_seeds(noise_seeds) -> list[int]:
    """The particle filters' streams: one per robot, apart from (and derived from) its sensor-noise seed."""
    return [int(np.random.SeedSequence([int(s), 0xAC1]).generate_state(1)[0]) for s in noise_seeds]


class Onboard:
    """Localisation and tracking of n robots on one map (see the module docstring).

    Parameters
    ----------
    map : lfd.world.maps.Map
    localisation : str
        :data:`LOCALISATION`, for the robots with odometry noise.
    obstacles : str
        :data:`OBSTACLES`.
    moving_obstacle : bool
        Whether the world has the map's moving box (for ``obstacles="map"``).
    particles, tracker : settings, optional
    """

    def __init__(
        self,
        map: Map,
        *,
        localisation: str = "particles",
        obstacles: str = "sensed",
        moving_obstacle: bool = False,
        particles: ParticleSettings | None = None,
        tracker: TrackerSettings | None = None,
    ):
        self.map = map
        self.localisation = check_localisation(localisation)
        self.obstacles = check_obstacles(obstacles)
        self.moving_obstacle = bool(moving_obstacle)
        field = LikelihoodField(map)
        self.filter = ParticleFilter(map, particles, field)
        self.tracker = Tracker(map, tracker, field)

    def reset(self, starts, seeds, *, odometry_noise, depth_noise) -> None:
        """A new episode: robots at ``starts`` (n, 3), their perception streams ``seeds`` (n,)
        (:func:`perception_seeds`), their odometry and depth noise std (n,)."""
        starts = np.asarray(starts, float).reshape(-1, 3)
        n = len(starts)
        noise = np.broadcast_to(np.asarray(odometry_noise, float), (n,))
        #: Per robot: how it localises ("odometry" where its odometry has no noise).
        self.modes = np.where(noise > 0, self.localisation, "odometry")
        self._reckon = noise > 0
        self._particles = self.modes == "particles"
        self.estimate = starts.copy()
        self.reckoned = starts.copy()
        self.filter.reset(starts, seeds, odometry_noise=noise, depth_noise=depth_noise)
        self.tracker.reset(n)
        #: Per robot and ray of its last scan: a reading the static map does not explain (see :meth:`sense`).
        self.unexplained = np.zeros((n, 0), bool)

    @property
    def uses_particles(self) -> bool:
        return bool(self._particles.any())

    def localise(self, robots, odometry: np.ndarray, dt: float, *, first: bool, sensing: bool = False) -> np.ndarray:
        """The odometry (k, 5) of ``robots`` (k,) with each pose replaced by what the robot knows of it, after
        moving the estimates by the period's (v, ω) (not on the ``first`` period: the robots start at rest).
        ``sensing``: :meth:`sense` of the same robots follows (a scan came), which estimates the particle filters'
        poses anew: their rows are left to it."""
        odo = odometry.copy()
        reckon = self._reckon[robots].nonzero()[0]
        if len(reckon):
            # every robot that reckons localises by self.localisation (the others read their odometry)
            ids = robots[reckon]
            if not first:
                self.reckoned[ids] = unicycle_step(self.reckoned[ids], odo[reckon, 3], odo[reckon, 4], dt)
            if self.localisation == "particles":
                if not first:
                    self.filter.predict(ids, odo[reckon, 3], odo[reckon, 4], dt)
                if sensing:
                    return odo
                estimate = self.filter.estimate(ids)
            elif self.localisation == "odometry":
                estimate = odo[reckon, :3]
            else:
                estimate = self.reckoned[ids]
            self.estimate[ids] = estimate
            odo[reckon, :3] = estimate
        return odo

    def sense(self, t: float, robots, odometry: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """A scan (k, n_rays) of ``robots`` at time ``t``: the particle filters weigh it, the tracker takes it
        from the updated poses, and :attr:`unexplained` marks the readings the static map does not explain
        (what may move: the policies' guards leave those to the tracks). Returns the odometry (k, 5) with the
        updated poses."""
        odo = odometry.copy()
        part = self._particles[robots].nonzero()[0]
        if len(part):
            ids = robots[part]
            self.filter.update(ids, ranges if len(part) == len(robots) else ranges[part], angles)
            estimate = self.filter.estimate(ids)
            self.estimate[ids] = estimate
            odo[part, :3] = estimate
        if self.unexplained.shape[1] != ranges.shape[1]:
            self.unexplained = np.zeros((len(self.estimate), ranges.shape[1]), bool)
        if self.obstacles == "sensed":
            self.unexplained[robots] = self.tracker.update(t, robots, odo[:, :3], ranges, angles)
        else:
            self.unexplained[robots] = self.tracker.unexplained(odo[:, :3], ranges, angles)
        return odo

    def tracks(self, t: float, robots) -> Tracks:
        """The moving obstacles ``robots`` (k,) know of at time ``t``."""
        if self.obstacles == "map":
            return map_tracks(self.map, t, len(robots)) if self.moving_obstacle else no_tracks(len(robots), 1, "map")
        return self.tracker.tracks(t, robots)
