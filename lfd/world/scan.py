"""The depth scan: a Kinect-like planar scan cast analytically against a map's boxes, in numpy.

The rays of all robots at once are intersected with the walls, obstacles and the moving box where it is by the
slab method (:func:`lfd.world.geometry.cast_rays`, each robot's rays against the boxes in its view only), exactly
what pybullet's ``rayTestBatch`` returns on the same scene (``tests/world/test_sim.py`` checks it against
``rayTestBatch``) at ~1/30 of its cost per ray. Each ray runs at the sensor's height from just outside
the robot's body (:data:`RAY_START_CLEARANCE`) to ``map.sensor.range_max``. :mod:`lfd.world.sim` scans with
these functions; they need no pybullet.

A scan in three steps: :func:`scan_boxes` once per scene (plus the moving box where it is now),
:func:`cast_rays` for the noise-free ranges of robots at their poses, :func:`sense` for one robot's noisy,
clipped reading; :func:`nearest_obstacle` gives the shortest range of scans and its bearing. Frames follow ROS
(x forward, angles counter-clockwise from it); units SI.
"""

from __future__ import annotations

import math

import numpy as np

from lfd.world import geometry
from lfd.world.geometry import BoxArrays
from lfd.world.maps import Map

__all__ = ["RAY_START_CLEARANCE", "ScanBoxes", "cast_rays", "nearest_obstacle", "ray_angles", "scan_boxes", "sense"]

#: Rays start this far [m] outside the robot's body so they never hit the robot itself.
RAY_START_CLEARANCE = 0.005


def ray_angles(map: Map, full_circle: bool, n_rays: int) -> np.ndarray:
    """Directions (n_rays,) [rad] of the rays in the robot frame: evenly around the circle from -pi, or across the
    sensor's field of view (straight ahead for one ray)."""
    if n_rays < 1:
        raise ValueError(f"n_rays must be at least 1, got {n_rays!r}")
    if full_circle:
        # n rays evenly around the circle, none duplicated at +-pi
        return -math.pi + 2.0 * math.pi * np.arange(n_rays) / n_rays
    if n_rays == 1:
        return np.zeros(1)
    return np.linspace(-0.5 * map.sensor.fov, 0.5 * map.sensor.fov, n_rays)


#: Boxes a horizontal scan at the sensor's height can hit: :class:`lfd.world.geometry.BoxArrays` (centre, half
#: extents, cos/sin yaw, arrays (b,)).
ScanBoxes = BoxArrays


def scan_boxes(m: Map, boxes) -> ScanBoxes:
    """The boxes of ``boxes`` (:class:`lfd.world.maps.Box`) taller than map ``m``'s sensor, which its scan can hit."""
    return geometry.box_arrays([b for b in boxes if b.height > m.sensor.height])


def cast_rays(m: Map, boxes: ScanBoxes, poses: np.ndarray, cos_sin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The scans of all robots at ``poses`` (m, 3) against ``boxes``, by the slab method.

    Each ray runs from ``radius + 5 mm`` off the robot's centre (never inside its own body) to ``range_max``, the
    segment pybullet's ``rayTestBatch`` would cast; the range is the distance from the centre to the first box
    face it crosses (a ray that starts inside a box reads its start). Elementwise only, so a robot's scan does not
    depend on the others in the batch.

    Returns
    -------
    ranges : ndarray (m, n_rays)
        Noise-free distances [m] from each robot's centre, ``range_max`` where nothing is hit (not yet clipped
        to the sensor's range).
    hit : ndarray of bool (m, n_rays)
    """
    r0 = m.robot.radius + RAY_START_CLEARANCE
    angles = np.arctan2(cos_sin[:, 1], cos_sin[:, 0])
    best = geometry.cast_rays(boxes, poses, angles, cos_sin, r0, max(m.sensor.range_max, r0 + 1e-3))
    hit = np.isfinite(best)
    return np.where(hit, best, m.sensor.range_max), hit


def sense(m: Map, ranges: np.ndarray, hit: np.ndarray, noise: float, rng: np.random.Generator) -> np.ndarray:
    """One robot's scan (n_rays,) with its depth noise drawn from ``rng``, clipped to the sensor's range."""
    if noise > 0:
        ranges = np.where(hit, ranges + rng.normal(0.0, noise, len(ranges)), ranges)
    return np.clip(ranges, m.sensor.range_min, m.sensor.range_max)


def nearest_obstacle(m: Map, ranges: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shortest ranges (m,) [m] of scans (m, n_rays) and their bearings [rad] (the first of equal ranges);
    nothing in range: range_max, 0."""
    i = np.argmin(ranges, axis=1)
    d = ranges[np.arange(len(ranges)), i]
    none = d >= m.sensor.range_max
    return np.where(none, m.sensor.range_max, d), np.where(none, 0.0, angles[i])
