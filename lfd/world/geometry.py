"""The velocity drive's geometry without a physics engine: contacts of the robot's body with the map's boxes as
Bullet computes them, and the depth scan's rays against the boxes, both for many robots at once in numpy.

Contacts
    The robot's body is an upright cylinder, every obstacle (walls, boxes, the moving box) an upright box as tall
    as the body or taller, so body and box touch exactly when the body's footprint (a disc) meets the box's
    footprint. Bullet does not see the box's exact footprint, though: its convex-convex collision (GJK with
    margins) treats a box as the box shrunk by the collision margin :data:`BULLET_MARGIN` and grown back by a
    disc of that radius, i.e. with corners rounded by 1 mm; faces are exact. :func:`touching` measures against
    that same rounded footprint. Against pybullet's ``getContactPoints`` on the same poses the two distances
    agree to 4e-6 m wherever the body is within 5 mm of a box (``tests/world/test_geometry.py``), so a contact
    decision can differ only for a body that ends a physics step within micrometres of a box.
Scan
    :func:`cast_rays` is the slab method of ray/box intersection. Each robot casts its rays only at the boxes it
    can see: within the ray's reach and inside its field of view (three separating lines of the view cone). The
    arithmetic per (robot, ray, box) is the same sequence of operations as the unpruned method, so every range
    is the same to the last bit; a box left out could contribute no hit.

Every function is elementwise over robots: a robot's numbers do not depend on the others in the batch.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = [
    "BULLET_MARGIN",
    "BoxArrays",
    "box_arrays",
    "concatenate",
    "touching",
    "rounded_distance",
    "clearance",
    "cast_rays",
]

#: Bullet's collision margin [m] of pybullet's box shapes: GJK sees every box with its corners rounded by it.
BULLET_MARGIN = 0.001
# A box is left out of a robot's ray cast only when it is this far [m] beyond what the rays can reach, far more
# than the rounding of the slab arithmetic (~1e-15 m).
_PRUNE_TOL = 1e-6
# (Robot, box) pairs x rays per block of the ray cast: a block's arrays stay in the processor's cache.
_BLOCK = 16384
# The signs of a box's corners along its own axes, counter-clockwise.
_CORNERS = (np.array([-1.0, 1.0, 1.0, -1.0]), np.array([-1.0, -1.0, 1.0, 1.0]))


class BoxArrays(NamedTuple):
    """Boxes as arrays (b,): centre cx, cy [m], half extents hx, hy [m] along their own axes, cos/sin of yaw."""

    cx: np.ndarray
    cy: np.ndarray
    hx: np.ndarray
    hy: np.ndarray
    cos: np.ndarray
    sin: np.ndarray


def box_arrays(boxes) -> BoxArrays:
    """:class:`BoxArrays` of a sequence of :class:`lfd.world.maps.Box`."""
    arr = np.array(
        [[*b.center, *b.half_extents, math.cos(b.yaw), math.sin(b.yaw)] for b in boxes], dtype=float
    ).reshape(-1, 6)
    return BoxArrays(*arr.T)


def concatenate(a: BoxArrays, b: BoxArrays) -> BoxArrays:
    """The boxes of ``a`` then those of ``b``."""
    return BoxArrays(*(np.concatenate([x, y]) for x, y in zip(a, b)))


def _local(boxes: BoxArrays, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (m, 2) in every box's axes, relative to its centre: x, y (m, b)."""
    rx, ry = xy[:, 0, None] - boxes.cx, xy[:, 1, None] - boxes.cy
    return boxes.cos * rx + boxes.sin * ry, -boxes.sin * rx + boxes.cos * ry


def rounded_distance(boxes: BoxArrays, xy: np.ndarray, margin: float = BULLET_MARGIN) -> np.ndarray:
    """Signed distance (m, b) [m] from points (m, 2) to each box with its corners rounded by ``margin`` (negative
    inside); ``margin`` 0 is the exact box."""
    lx, ly = _local(boxes, xy)
    qx = np.abs(lx) - (boxes.hx - margin)
    qy = np.abs(ly) - (boxes.hy - margin)
    outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    return outside + np.minimum(np.maximum(qx, qy), 0.0) - margin


def touching(boxes: BoxArrays, xy: np.ndarray, radius: float) -> np.ndarray:
    """Whether discs of ``radius`` [m] at ``xy`` (m, 2) touch or overlap any of ``boxes`` as Bullet sees them
    (bool (m,)): the contact test of an upright cylinder against upright boxes at least as tall."""
    if len(boxes.cx) == 0:
        return np.zeros(len(xy), dtype=bool)
    return rounded_distance(boxes, xy).min(axis=1) <= radius


def clearance(boxes: BoxArrays, arena_size, xy: np.ndarray) -> np.ndarray:
    """Signed distance (m,) [m] from points (m, 2) inside the arena to the nearest of its walls and ``boxes``
    (negative inside a box): :meth:`lfd.world.maps.Map.clearance` with the same arithmetic, all boxes at once."""
    w, h = arena_size
    x, y = xy[:, 0], xy[:, 1]
    # np.minimum.reduce of the four, in its order, without stacking them
    walls = np.minimum(np.minimum(np.minimum(x, w - x), y), h - y)
    if len(boxes.cx) == 0:
        return walls
    lx, ly = _local(boxes, xy)
    qx, qy = np.abs(lx) - boxes.hx, np.abs(ly) - boxes.hy
    # the Euclidean norm as numpy's norm takes it (sqrt of the sum of squares), so the digits are Map.clearance's
    mx, my = np.maximum(qx, 0.0), np.maximum(qy, 0.0)
    outside = np.sqrt(mx * mx + my * my)
    return np.minimum(walls, (outside + np.minimum(np.maximum(qx, qy), 0.0)).min(axis=1))


def _visible(boxes: BoxArrays, poses: np.ndarray, angles: np.ndarray, reach: float) -> np.ndarray:
    """Which boxes each robot's rays can hit (bool (m, b)), conservatively: a box is out when its footprint is
    beyond ``reach`` from the robot's centre, or (a field of view under half a turn) wholly outside one of the
    view cone's two edges or behind the cone."""
    lx, ly = _local(boxes, poses[:, :2])
    qx, qy = np.abs(lx) - boxes.hx, np.abs(ly) - boxes.hy
    distance = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) + np.minimum(np.maximum(qx, qy), 0.0)
    keep = distance <= reach + _PRUNE_TOL
    lo, hi = float(angles.min()), float(angles.max())
    if hi - lo >= math.pi:
        return keep
    # the corners (b, 4) relative to each robot (m, b, 4)
    ex, ey = boxes.hx[:, None] * _CORNERS[0], boxes.hy[:, None] * _CORNERS[1]
    px = (boxes.cx[:, None] + boxes.cos[:, None] * ex - boxes.sin[:, None] * ey) - poses[:, 0, None, None]
    py = (boxes.cy[:, None] + boxes.sin[:, None] * ex + boxes.cos[:, None] * ey) - poses[:, 1, None, None]
    # outward normals of the cone's edges at theta + hi (left) and theta + lo (right), and its axis
    theta = poses[:, 2]
    edge = theta[:, None] + np.array([hi, lo, 0.5 * (lo + hi)])
    c, s = np.cos(edge)[:, None, None, :], np.sin(edge)[:, None, None, :]
    left = (c[..., 0] * py - s[..., 0] * px).min(axis=2)
    right = (s[..., 1] * px - c[..., 1] * py).min(axis=2)
    ahead = (c[..., 2] * px + s[..., 2] * py).max(axis=2)
    return keep & (left <= _PRUNE_TOL) & (right <= _PRUNE_TOL) & (ahead >= -_PRUNE_TOL)


def cast_rays(
    boxes: BoxArrays, poses: np.ndarray, angles: np.ndarray, cos_sin: np.ndarray, start: float, reach: float
) -> np.ndarray:
    """Distance (m, n_rays) [m] from each robot's centre to the first box face its rays cross, inf where none.

    Parameters
    ----------
    boxes : BoxArrays
    poses : ndarray (m, 3)
        x, y [m], theta [rad] of the robots.
    angles : ndarray (n_rays,)
        Ray directions [rad] in the robot frame; ``cos_sin`` (n_rays, 2) their cosines and sines.
    start, reach : float
        Each ray is the segment from ``start`` to ``reach`` [m] off the centre; a ray that starts inside a box
        reads ``start``.
    """
    m, k = len(poses), len(angles)
    best = np.full((m, k), np.inf)
    if m == 0 or len(boxes.cx) == 0:
        return best
    ct = np.cos(poses[:, 2])[:, None]
    st = np.sin(poses[:, 2])[:, None]
    # ray directions in the world frame
    dx = cos_sin[:, 0] * ct - cos_sin[:, 1] * st
    dy = cos_sin[:, 0] * st + cos_sin[:, 1] * ct
    # (robot, box) pairs that can meet, by robot; each block of pairs (pairs, rays) in one pass
    robot, box = np.nonzero(_visible(boxes, poses, angles, reach))
    block = max(1, _BLOCK // k)
    with np.errstate(divide="ignore", invalid="ignore"):
        for a in range(0, len(robot), block):
            i, j = robot[a : a + block], box[a : a + block]
            c, sn = boxes.cos[j], boxes.sin[j]
            rx, ry = poses[i, 0] - boxes.cx[j], poses[i, 1] - boxes.cy[j]
            ox, oy = (c * rx + sn * ry)[:, None], (-sn * rx + c * ry)[:, None]
            c, sn = c[:, None], sn[:, None]
            bdx, bdy = dx[i], dy[i]
            ux, uy = c * bdx + sn * bdy, -sn * bdx + c * bdy
            hx, hy = boxes.hx[j, None], boxes.hy[j, None]
            ax, bx = (-hx - ox) / ux, (hx - ox) / ux
            ay, by = (-hy - oy) / uy, (hy - oy) / uy
            # fmin/fmax skip the nan of a ray lying exactly on a face's line (0 / 0): the other axis decides
            near = np.fmax(np.fmin(ax, bx), np.fmin(ay, by))
            far = np.fmin(np.fmax(ax, bx), np.fmax(ay, by))
            crosses = (near <= far) & (far >= start) & (near <= reach)
            value = np.where(crosses, np.maximum(near, start), np.inf)
            new = np.empty(len(i), bool)
            new[0] = True
            np.not_equal(i[1:], i[:-1], out=new[1:])
            first = new.nonzero()[0]
            rows = i[first]
            best[rows] = np.minimum(best[rows], np.minimum.reduceat(value, first, axis=0))
    return best
