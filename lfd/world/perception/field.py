"""The static map as the scan sees it: a likelihood field (distance to the nearest wall or box surface on a grid)
and the world points of a scan.

AMCL's sensor model and the tracker's test of "does the map explain this point" both ask one question of many
points at once: how far is this point from the nearest static surface? :class:`LikelihoodField` answers it by
looking the point up in a grid computed once per map (Thrun, Burgard & Fox, *Probabilistic Robotics*, §6.4).
"""

from __future__ import annotations

import numpy as np

from lfd.metrics import clip
from lfd.world.maps import Map

__all__ = ["LikelihoodField", "scan_points", "nearest_reading"]

#: Default cell of the likelihood field [m]: its look-up errs by at most resolution / √2 ≈ 1.4 cm, below the
#: depth noise of the noise conditions (3 cm) and the filter's σ_hit.
RESOLUTION = 0.02
#: How far beyond the arena the grid reaches [m] (scan points of a badly placed particle land outside it).
MARGIN = 0.5


class LikelihoodField:
    """Distance [m] from any point to the nearest surface of a map's walls and (scan-high) boxes, tabulated.

    Parameters
    ----------
    map : lfd.world.maps.Map
    resolution : float
        Grid cell [m].
    margin : float
        How far beyond the arena the grid reaches [m]; points beyond read the nearest border cell.

    Attributes
    ----------
    grid : ndarray (ny, nx)
        Distance [m] at each cell centre to the boundary of the free space (the arena less the scan-high boxes):
        in free space the distance to the nearest wall or box, inside a box or beyond a wall how deep in it is
        (a wall's or box's far side is no surface: no ray from the free space ends there).
    origin : ndarray (2,)
        World position [m] of cell (0, 0)'s centre.
    """

    def __init__(self, map: Map, resolution: float = RESOLUTION, margin: float = MARGIN):
        if not resolution > 0:
            raise ValueError(f"likelihood field resolution must be positive, got {resolution!r}")
        w, h = map.arena_size
        self.resolution = float(resolution)
        self.origin = np.array([-margin + resolution / 2, -margin + resolution / 2])
        nx = int(np.ceil((w + 2 * margin) / resolution))
        ny = int(np.ceil((h + 2 * margin) / resolution))
        xs = self.origin[0] + resolution * np.arange(nx)
        ys = self.origin[1] + resolution * np.arange(ny)
        gx, gy = np.meshgrid(xs, ys)
        centres = np.column_stack([gx.ravel(), gy.ravel()])
        # the distance to the boundary of the free space (the arena less the scan-high boxes), whichever side the
        # point is on: the far faces of the walls and boxes are no surface a ray could end on
        tall = tuple(b for b in map.boxes if b.height > map.sensor.height)
        self.grid = np.abs(map.clearance(centres, boxes=tall)).reshape(ny, nx)
        self.shape = (ny, nx)

    def cells(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Flat indices (...) into ``grid`` of the cells nearest points x, y (...) [m] (points beyond the grid: its
        border cells)."""
        ny, nx = self.shape
        j, i = np.subtract(x, self.origin[0]), np.subtract(y, self.origin[1])
        if not (isinstance(j, np.ndarray) and isinstance(i, np.ndarray) and j.shape == i.shape):
            j = np.clip(np.rint(j / self.resolution), 0, nx - 1).astype(np.intp)
            i = np.clip(np.rint(i / self.resolution), 0, ny - 1).astype(np.intp)
            return i * nx + j
        # the same steps in place, one temporary per axis: the particle filter asks for (robots, particles, beams)
        for a, most in ((j, nx - 1), (i, ny - 1)):
            clip(np.rint(np.divide(a, self.resolution, out=a), out=a), 0, most, out=a)
        j, i = j.astype(np.intp), i.astype(np.intp)
        return np.add(np.multiply(i, nx, out=i), j, out=i)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance [m] (...) from points (..., 2) to the nearest static surface (the nearest cell's value)."""
        p = np.asarray(points, float)
        return self.grid.ravel()[self.cells(p[..., 0], p[..., 1])]


def scan_points(poses: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """World points (n, n_rays, 2) [m] of scans ``ranges`` (n, n_rays) [m] at ray ``angles`` (n_rays,) [rad, robot
    frame] taken from ``poses`` (n, 3): x, y [m], theta [rad]."""
    a = poses[:, 2, None] + angles[None, :]
    along = ranges * np.cos(a)
    out = np.empty((*along.shape, 2))
    np.add(poses[:, 0, None], along, out=out[..., 0])
    np.add(poses[:, 1, None], ranges * np.sin(a), out=out[..., 1])
    return out


def nearest_reading(m: Map, ranges: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shortest ranges (m,) [m] of scans (m, n_rays) [m] with ray bearings ``angles`` (n_rays,) [rad, robot
    frame], and their bearings [rad]; nothing in range: ``range_max`` and 0 (as the simulator's
    ``obstacle_distance``)."""
    i = np.argmin(ranges, axis=1)
    d = ranges[np.arange(len(ranges)), i]
    none = d >= m.sensor.range_max
    return np.where(none, m.sensor.range_max, d), np.where(none, 0.0, angles[i])
