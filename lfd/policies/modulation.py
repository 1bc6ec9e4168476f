"""Obstacle avoidance by modulating a dynamical system (Khansari-Zadeh & Billard, Autonomous Robots 2012).

An obstacle is described around a point x by its distance function Γ(x): Γ = 1 on the (safety) boundary,
Γ > 1 outside, growing with the distance, Γ < 1 inside; and by its unit normal n(x) = ∇Γ / |∇Γ| pointing away
from it. The nominal velocity f(x) is replaced by

    ẋ = M(x) (f(x) − ẋ_o) + ẋ_o,      M = E D Eᵀ,    E = [n, e_1, …, e_{d−1}] (orthonormal),
    D = diag(λ_n, λ_e, …, λ_e),     λ_n = 1 − 1 / Γ^{1/ρ},     λ_e = 1 + 1 / Γ^{1/ρ},

with ẋ_o the obstacle's velocity and ρ ≥ 1 the reactivity (larger: the obstacle is felt from farther). In
words: relative to the obstacle, the component of the flow toward it is scaled by λ_n, which is 0 on the boundary,
and the tangential components are sped up by λ_e so the flow goes round.

What this guarantees
--------------------
- Never entering: on the boundary (Γ = 1) the normal component of the velocity relative to the obstacle is
  ``λ_n n·(f − ẋ_o) = 0``, so ``n·ẋ = n·ẋ_o``: the boundary moves with the obstacle and the flow slides along it.
  Inside (Γ < 1) ``λ_n < 0``: a flow that pointed in points out. Outside, the approach speed ``λ_n |n·(f − ẋ_o)|``
  falls to zero linearly in Γ − 1 (ρ = 1), so a trajectory that starts outside never reaches Γ = 1 in finite
  time. This module applies λ_n only to a flow that approaches (``n·(f − ẋ_o) < 0``, option ``approaching_only``):
  a flow that moves away is left alone, which removes the "tail effect" of the plain method behind the obstacle
  and does not change the property above.
- Keeping the stable field's guarantee away from obstacles: M → I as Γ → ∞ (at distance ``D`` the change is
  ``O(1/Γ)``), and with ``cutoff`` (default: Γ ≥ 1 + ``cutoff``) the modulation is exactly the identity, so there
  V̇ < 0 of :mod:`lfd.models.stable` holds unchanged and the flow converges to its target. Near a convex obstacle
  Khansari-Zadeh & Billard (2012, Thm. 2) show the modulated flow still reaches the target from every start but
  the saddle set where f points straight at the obstacle (measure zero), for obstacles whose boundary curves
  more than the flow's: on a circle of radius r round a target at distance D > r the tangential flow runs away
  from the saddle point. On a flat face (a wall, a box side, :func:`sensed_gamma`) it runs toward it instead: the
  foot of the target on the face attracts along the face, and a flow that meets the face head-on stops there.
  With a reference point inside the obstacle (``reference``: its centre, for a map's box) the first basis
  vector is the direction from it instead of the normal (Huber, Billard & Slotine, RA-L 2019), and the flow
  escapes round a star-shaped obstacle as round a circle. A sensed wall has no such point: modulation alone
  does not know which end of a wall is open. :func:`side_reference` places one for a chosen end (a reference
  direction leaning toward it) and :func:`orient_tangent` turns the flow's tangential part that way; the robot
  policy (:mod:`lfd.policies.stable`) takes the end from the learned path. Neither changes the normal component,
  so never entering holds as above.

Several obstacles: each gets weight ``ω_i = Π_{j≠i} (Γ_j − 1) / ((Γ_i − 1) + (Γ_j − 1))`` (the nearest dominates;
``ω_i = 1`` for one obstacle), ``λ_{n,i} = 1 − ω_i / Γ_i^{1/ρ}``, ``λ_{e,i} = 1 + ω_i / Γ_i^{1/ρ}``,
``M = Π_i M_i`` and ``ẋ_o = Σ_i ω_i ẋ_{o,i}`` (the paper's eqs. 16–21).

Distance functions
------------------
:func:`box_gamma` (an axis-aligned box grown by a safety distance: the map's boxes, for studies),
:func:`circle_gamma`, and :func:`sensed_gamma`: a sensed nearest point (range and bearing of a depth scan),
taken as a wall through that point facing the robot. All are ``Γ = distance / safe_distance``-type functions,
``Γ = 1`` at the safety distance from the obstacle's surface.

Everything is vectorised over points: arrays (n, d).
"""

from __future__ import annotations

import math

import numpy as np

from lfd.metrics import clip
from lfd.policies.unicycle import fclip, fhypot, fmax

__all__ = [
    "modulation_matrices",
    "modulate",
    "modulate_planar",
    "side_reference",
    "orient_tangent",
    "box_gamma",
    "boxes_gamma",
    "boxes_gamma_columns",
    "orient_tangent_columns",
    "side_reference_columns",
    "circle_gamma",
    "sensed_gamma",
    "obstacle_weights",
    "reference_directions",
]

_GAMMA_FLOOR = 0.05


def tangent_basis(normal: np.ndarray) -> np.ndarray:
    """Orthonormal bases E (n, d, d) whose first column is the unit normal (n, d)."""
    n, d = normal.shape
    if d == 1:
        return normal[:, :, None]
    if d == 2:
        return np.stack([normal, np.column_stack([-normal[:, 1], normal[:, 0]])], axis=2)
    # Householder reflection that maps e_1 to the normal: its columns are an orthonormal basis with n first.
    e1 = np.zeros(d)
    e1[0] = 1.0
    v = normal - e1
    vv = np.sum(v * v, axis=1)
    H = np.eye(d) - 2.0 * np.einsum("ni,nj->nij", v, v) / np.where(vv > 1e-24, vv, 1.0)[:, None, None]
    H[vv <= 1e-24] = np.eye(d)
    return H


def obstacle_weights(gamma: np.ndarray) -> np.ndarray:
    """ω (n, m) of m obstacles at n points: ``Π_{j≠i} (Γ_j − 1) / ((Γ_i − 1) + (Γ_j − 1))``; 1 for m = 1.

    Points on or inside an obstacle's boundary give that obstacle weight 1 (shared equally if several). An
    obstacle with Γ = inf (absent, or beyond a cutoff) has weight 0 and leaves the others' weights alone.
    Elementwise arithmetic: each point's weights depend on that point's Γ only."""
    gamma = np.asarray(gamma, float)
    n, m = gamma.shape
    if m == 1:
        return np.ones((n, 1))
    g = np.maximum(gamma - 1.0, 0.0)
    w = np.ones((n, m))
    absent = np.isinf(g)
    # An obstacle absent at every point multiplies the others' weights by exactly 1 and gets 0 itself: only the
    # obstacles present somewhere take part in the products (the same numbers, with fewer operations).
    present = np.flatnonzero(~absent.all(axis=0)).tolist()
    w[:, absent.all(axis=0)] = 0.0
    for i in present:
        for j in present:
            if i != j:
                den = g[:, i] + g[:, j]
                finite = np.isfinite(den) & (den > 0)
                factor = np.where(finite, g[:, j] / np.where(finite, den, 1.0), 0.5)
                # an absent obstacle j does not share; an absent obstacle i gets nothing
                w[:, i] *= np.where(absent[:, i], 0.0, np.where(absent[:, j], 1.0, factor))
        w[:, i] = np.where(absent[:, i], 0.0, w[:, i])
    touching = g <= 0
    any_touch = touching.any(axis=1)
    w[any_touch] = touching[any_touch] / touching[any_touch].sum(axis=1, keepdims=True)
    return w


def modulation_matrices(gamma, normal, *, reactivity: float = 1.0, weight=None, reference=None) -> np.ndarray:
    """M = E D E⁻¹ (n, d, d) for Γ (n,) and unit normals (n, d); ``weight`` ω (n,) scales 1 / Γ^{1/ρ}.

    ``reference`` (n, d): unit directions from a reference point inside the obstacle to the points (Huber,
    Billard & Slotine, RA-L 2019); they replace the normal as the first column of E (the tangents stay those of
    the surface), so a flow meeting a flat face head-on still slides off it. Default: the normal (E orthonormal).
    """
    gamma = np.asarray(gamma, float)
    normal = np.asarray(normal, float)
    # Deep inside (Γ ≤ 0) the flow is reversed as at Γ = _GAMMA_FLOOR: strongly outward.
    inv = 1.0 / np.maximum(gamma, _GAMMA_FLOOR) ** (1.0 / reactivity)
    if weight is not None:
        inv = inv * np.asarray(weight, float)
    d = normal.shape[1]
    diag = np.empty((len(gamma), d))
    diag[:, 0] = 1.0 - inv
    diag[:, 1:] = (1.0 + inv)[:, None]
    E = tangent_basis(normal)
    if reference is None:
        return np.einsum("nij,nj,nkj->nik", E, diag, E)
    E = E.copy()
    r = np.asarray(reference, float)
    # keep r on the outer side of the tangent plane (it is, for a star-shaped obstacle seen from outside)
    E[:, :, 0] = np.where((np.sum(r * normal, axis=1) > 1e-6)[:, None], r, normal)
    return np.matmul(E * diag[:, None, :], np.linalg.inv(E))


def modulate(
    velocity,
    gamma,
    normal,
    obstacle_velocity=None,
    *,
    reactivity: float = 1.0,
    approaching_only: bool = True,
    cutoff: float | None = None,
    reference=None,
) -> np.ndarray:
    """The modulated velocities (n, d).

    Parameters
    ----------
    velocity : ndarray (n, d)
        The nominal flow f(x).
    gamma : ndarray (n,) or (n, m)
        Γ of each of m obstacles at every point.
    normal : ndarray (n, d) or (n, m, d)
        Unit normals, pointing away from each obstacle.
    obstacle_velocity : ndarray (d,), (n, d) or (n, m, d), optional
        Velocity of each obstacle (default at rest).
    reactivity : float
        ρ ≥ 1.
    approaching_only : bool
        Scale the normal component only where the flow relative to the obstacle approaches it.
    cutoff : float, optional
        Obstacles with Γ ≥ 1 + cutoff are ignored (M = I exactly there).
    reference : ndarray (n, d) or (n, m, d), optional
        Unit directions from each obstacle's reference point (see :func:`modulation_matrices`).
    """
    f = np.asarray(velocity, float)
    single = f.ndim == 1
    f = np.atleast_2d(f)
    n, d = f.shape
    gamma = np.asarray(gamma, float).reshape(n, -1)
    m = gamma.shape[1]
    normal = np.asarray(normal, float).reshape(n, m, d)
    if reference is not None:
        reference = np.asarray(reference, float).reshape(n, m, d)
    if obstacle_velocity is None:
        vo = np.zeros((n, m, d))
    else:
        vo = np.asarray(obstacle_velocity, float)
        vo = np.broadcast_to(vo.reshape(-1, d)[:, None, :] if vo.ndim < 3 else vo, (n, m, d))
    if reactivity < 1:
        raise ValueError(f"reactivity must be at least 1, got {reactivity!r}")
    active = np.ones((n, m), bool) if cutoff is None else gamma < 1.0 + cutoff
    w = obstacle_weights(np.where(active, gamma, np.inf))
    w = np.where(active, w, 0.0)
    v_obs = np.einsum("nm,nmd->nd", w, vo)
    rel = f - v_obs
    out = rel.copy()
    for i in range(m):
        M = modulation_matrices(
            gamma[:, i],
            normal[:, i],
            reactivity=reactivity,
            weight=w[:, i],
            reference=None if reference is None else reference[:, i],
        )
        moved = np.einsum("nij,nj->ni", M, out)
        if approaching_only:
            # Leave the normal part alone where the (relative) flow moves away (also inside the margin: it is
            # leaving); the tangential speed-up still applies.
            keep = (np.sum(out * normal[:, i], axis=1) >= 0) & active[:, i]
            if keep.any():
                nrm = normal[keep, i]
                normal_part = np.sum(out[keep] * nrm, axis=1, keepdims=True) * nrm
                tangential = out[keep] - normal_part
                scale = (1.0 + w[keep, i] / np.maximum(gamma[keep, i], _GAMMA_FLOOR) ** (1.0 / reactivity))[:, None]
                moved[keep] = normal_part + scale * tangential
        out = np.where(active[:, i : i + 1], moved, out)
    out = out + v_obs
    return out[0] if single else out


def modulate_planar(
    velocity,
    gamma,
    normal,
    obstacle_velocity=None,
    *,
    reference=None,
    reactivity: float = 1.0,
    cutoff: float | None = None,
) -> np.ndarray:
    """:func:`modulate` (``approaching_only``) for planar velocities (n, 2) and m obstacles, in elementwise
    arithmetic only: every row's result depends on that row alone, bit for bit, whatever the number of rows (the
    batched control loop needs that; a 2 × 2 ``matmul`` / ``inv`` over a stack need not give it).

    Shapes as in :func:`modulate`: ``gamma`` (n, m), ``normal``, ``reference`` and ``obstacle_velocity``
    (n, m, 2). With a reference direction r (r·n > 0) the flow relative to the obstacle is split as
    ``a r + b t`` (t the surface tangent) and becomes ``λ_n a r + λ_e b t``: its normal component is
    ``λ_n n·(f − ẋ_o)`` exactly as with r = n, so the boundary is never crossed whatever r is; only where the
    blocked part goes along the surface changes (toward the side r leans to, see :func:`side_reference`).
    ``tests/policies/test_modulation.py`` checks it against :func:`modulate`.
    """
    f = np.asarray(velocity, float)
    n = len(f)
    gamma = np.asarray(gamma, float).reshape(n, -1)
    m = gamma.shape[1]
    normal = np.asarray(normal, float).reshape(n, m, 2)
    ref = None if reference is None else np.asarray(reference, float).reshape(n, m, 2)
    if reactivity < 1:
        raise ValueError(f"reactivity must be at least 1, got {reactivity!r}")
    active = np.isfinite(gamma) if cutoff is None else gamma < 1.0 + cutoff
    # (one obstacle: weight 1 where active)
    w = np.where(active, 1.0 if m == 1 else obstacle_weights(np.where(active, gamma, np.inf)), 0.0)
    if obstacle_velocity is None:
        # every weight is a finite number >= 0, so each w · 0 is +0 and their sum +0: u − 0 is u, and the + 0 at
        # the end makes a −0 +0, as with the sum
        o1 = o2 = 0.0
    else:
        vo = np.broadcast_to(np.asarray(obstacle_velocity, float), (n, m, 2))
        o1 = o2 = 0.0
        for i in range(m):
            o1 = o1 + w[:, i] * vo[:, i, 0]
            o2 = o2 + w[:, i] * vo[:, i, 1]
    u1, u2 = f[:, 0] - o1, f[:, 1] - o2
    exponent = 1.0 / reactivity
    for i in active.any(axis=0).nonzero()[0].tolist():  # an obstacle active nowhere leaves u as it is
        on = active[:, i]
        every = bool(on.all())
        n1, n2 = normal[:, i, 0], normal[:, i, 1]
        t1, t2 = -n2, n1
        if ref is None:  # r = n
            rn = n1 * n1 + n2 * n2
            r1, r2, rn = n1, n2, np.where(rn > 1e-6, rn, 1.0)
        else:
            r1, r2 = ref[:, i, 0], ref[:, i, 1]
            rn = r1 * n1 + r2 * n2
            outer = rn > 1e-6  # r on the outer side of the tangent (else: the normal)
            r1, r2, rn = np.where(outer, r1, n1), np.where(outer, r2, n2), np.where(outer, rn, 1.0)
        scale = np.maximum(gamma[:, i] if every else np.where(on, gamma[:, i], 1.0), _GAMMA_FLOOR)
        # (x ** 1.0 is x)
        inv = w[:, i] / (scale if exponent == 1.0 else scale**exponent)
        un = u1 * n1 + u2 * n2
        ut = u1 * t1 + u2 * t2
        a = un / rn
        b = ut - a * (r1 * t1 + r2 * t2)
        approach = un < 0
        lam_n, lam_e = 1.0 - inv, 1.0 + inv
        # approaching: λ_n a r + λ_e b t; moving away: the normal part kept, the tangential one sped up
        m1 = np.where(approach, lam_n * a * r1 + lam_e * b * t1, un * n1 + lam_e * ut * t1)
        m2 = np.where(approach, lam_n * a * r2 + lam_e * b * t2, un * n2 + lam_e * ut * t2)
        u1, u2 = (m1, m2) if every else (np.where(on, m1, u1), np.where(on, m2, u2))
    out = np.empty((n, 2))
    np.add(u1, o1, out=out[:, 0])
    np.add(u2, o2, out=out[:, 1])
    return out


def side_reference(normal, side, angle: float) -> np.ndarray:
    """Reference directions (n, 2) leaning from the unit normals (n, 2) toward the tangent ``t = (−n₂, n₁)``:
    ``r ∝ n + side · tan(angle) · t`` with ``side`` (n,) in [−1, 1] (0: r = n, the plain modulation).

    It is the direction from a reference point placed inside the obstacle, behind the surface and off toward its
    −side·t end (Huber, Billard & Slotine 2019). With it the tangential part of an approaching flow f becomes
    ``λ_e t·f − side · tan(angle) (λ_e − λ_n) n·f``: a flow that meets the surface head-on, ``f = −|f| n``, is
    sent along ``side · t`` at ``2 |side| tan(angle) |f| / Γ^{1/ρ}``, so the saddle where a flat face meets the
    flow head-on goes, and on the boundary every approaching flow within ``angle`` of head-on passes round the
    end ``side`` names. The normal part is untouched (:func:`modulate_planar`)."""
    normal = np.asarray(normal, float)
    out = np.empty(normal.shape)
    out[:, 0], out[:, 1] = side_reference_columns(normal[:, 0], normal[:, 1], side, np.tan(angle))
    return out


def side_reference_columns(n1, n2, side, tan_angle):
    """:func:`side_reference` of normals given as their two columns (n,), with ``tan_angle`` = ``np.tan(angle)``:
    the two columns of the reference directions."""
    k = np.asarray(side, float) * tan_angle
    r1 = n1 - k * n2
    r2 = n2 + k * n1
    norm = np.hypot(r1, r2)
    return r1 / norm, r2 / norm


def orient_tangent(velocity, normal, side) -> np.ndarray:
    """Velocities (n, 2) whose component along the surface tangent ``t = (−n₂, n₁)`` is turned toward
    ``side · t`` (``side`` (n,) in [−1, 1]): ``f·t`` becomes ``f·t + |side| (sign(side) |f·t| − f·t)``, i.e.
    kept where it already goes that way, reversed for |side| = 1, stopped for |side| = ½. The normal component
    ``f·n`` is left exactly as it is, so whatever the modulation guarantees about entering still holds."""
    f = np.asarray(velocity, float)
    n1, n2 = np.asarray(normal, float).T
    out = np.empty(f.shape)
    out[:, 0], out[:, 1] = orient_tangent_columns(f[:, 0], f[:, 1], n1, n2, side)
    return out


def orient_tangent_columns(f1, f2, n1, n2, side):
    """:func:`orient_tangent` of velocities and normals given as their columns (n,): the two columns."""
    s = np.asarray(side, float)
    fn = f1 * n1 + f2 * n2
    ft = -f1 * n2 + f2 * n1
    ft2 = ft + np.abs(s) * (np.sign(s) * np.abs(ft) - ft)
    return fn * n1 - ft2 * n2, fn * n2 + ft2 * n1


# --------------------------------------------------------------------------------------------- distance functions
def reference_directions(points, centre) -> np.ndarray:
    """Unit directions (n, d) from a reference point ``centre`` (d,) to the points (n, d)."""
    delta = np.atleast_2d(np.asarray(points, float)) - np.asarray(centre, float)
    dist = np.linalg.norm(delta, axis=1, keepdims=True)
    return delta / np.where(dist > 1e-12, dist, 1.0)


def box_gamma(points, box, safe_distance: float) -> tuple[np.ndarray, np.ndarray]:
    """Γ = (distance to the box) / safe_distance and the outward normal, at points (n, 2).

    ``box`` is (xmin, xmax, ymin, ymax) or anything with those attributes. Inside the box the normal points out
    through the nearest face and Γ is minus the depth over ``safe_distance``."""
    p = np.atleast_2d(np.asarray(points, float))
    if hasattr(box, "xmin"):
        box = (box.xmin, box.xmax, box.ymin, box.ymax)
    xmin, xmax, ymin, ymax = map(float, box)
    near = np.column_stack([np.clip(p[:, 0], xmin, xmax), np.clip(p[:, 1], ymin, ymax)])
    delta = p - near
    dist = np.hypot(delta[:, 0], delta[:, 1])
    outside = dist > 1e-12
    normal = np.zeros_like(p)
    normal[outside] = delta[outside] / dist[outside, None]
    if (~outside).any():
        q = p[~outside]
        gaps = np.column_stack([q[:, 0] - xmin, xmax - q[:, 0], q[:, 1] - ymin, ymax - q[:, 1]])
        face = np.argmin(gaps, axis=1)
        dirs = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
        normal[~outside] = dirs[face]
        dist = dist.copy()
        dist[~outside] = -gaps[np.arange(len(q)), face]
    return dist / safe_distance, normal


def boxes_gamma(points, boxes, safe_distance: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`box_gamma` with one box per point: ``boxes`` (n, 4) as xmin, xmax, ymin, ymax (a row of nan: no box,
    Γ = inf). Elementwise, so each row's result depends on that row alone."""
    p = np.atleast_2d(np.asarray(points, float))
    b = np.asarray(boxes, float).reshape(len(p), 4)
    gamma, n1, n2 = boxes_gamma_columns(p[:, 0], p[:, 1], b, safe_distance)
    normal = np.empty((len(p), 2))
    normal[:, 0], normal[:, 1] = n1, n2
    return gamma, normal


#: The outward normals of a box's faces xmin, xmax, ymin, ymax.
_FACE_NORMALS = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])


def boxes_gamma_columns(p1, p2, boxes: np.ndarray, safe_distance: float):
    """:func:`boxes_gamma` of points given as their columns (n,), ``boxes`` (n, 4): Γ (n,) and the normal's two
    columns (n,)."""
    ok = np.isfinite(boxes).all(axis=1)
    b = np.where(ok[:, None], boxes, 0.0)
    b0, b1, b2, b3 = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    dx, dy = p1 - clip(p1, b0, b1), p2 - clip(p2, b2, b3)
    dist = np.hypot(dx, dy)
    outside = dist > 1e-12
    gaps = np.empty((len(p1), 4))
    gaps[:, 0], gaps[:, 1], gaps[:, 2], gaps[:, 3] = p1 - b0, b1 - p1, p2 - b2, b3 - p2
    face = gaps.argmin(axis=1)
    safe = np.where(outside, dist, 1.0)
    n1 = np.where(outside, dx / safe, _FACE_NORMALS[face, 0])
    n2 = np.where(outside, dy / safe, _FACE_NORMALS[face, 1])
    depth = -gaps[np.arange(len(p1)), face]
    gamma = np.where(outside, dist, depth) / safe_distance
    return np.where(ok, gamma, np.inf), np.where(ok, n1, 1.0), np.where(ok, n2, 0.0)


def circle_gamma(points, centre, radius: float, safe_distance: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Γ = |x − c| / (radius + safe_distance) and the outward normal, at points (n, d)."""
    p = np.atleast_2d(np.asarray(points, float))
    delta = p - np.asarray(centre, float)
    dist = np.linalg.norm(delta, axis=1)
    normal = delta / np.where(dist > 1e-12, dist, 1.0)[:, None]
    normal[dist <= 1e-12, 0] = 1.0
    return dist / (radius + safe_distance), normal


def sensed_gamma(position, heading, distance, bearing, safe_distance: float) -> tuple[float, np.ndarray]:
    """Γ and normal of a sensed nearest point, taken as a wall through it facing the robot.

    Parameters
    ----------
    position : (2,)
        Robot position [m].
    heading : float
        Robot heading [rad].
    distance, bearing : float
        Range [m] and robot-frame bearing [rad] of the nearest scan point.
    safe_distance : float
        Distance [m] from the robot's centre to the wall at which Γ = 1.

    Returns
    -------
    gamma : float
        ``distance / safe_distance``.
    normal : ndarray (2,)
        From the point toward the robot.
    """
    a = float(heading) + float(bearing)
    normal = -np.array([np.cos(a), np.sin(a)])
    return float(distance) / safe_distance, normal


# --------------------------------------------------------------------------------------------- one point on floats
# The planar functions above for one point, on Python floats with the same operations in the same order: the same
# numbers bit for bit (the stable policy's one-robot command; tests/policies/test_stable_policy.py).


def fsign(x: float) -> float:
    """``np.sign`` of a finite float (+0.0 for either zero)."""
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


def fpower(x: float, exponent: float) -> float:
    """``array ** exponent`` for one element: numpy's shortcuts for the exponents 1, 2, 0.5, -1 and 0, its power
    ufunc otherwise."""
    if exponent == 1.0:
        return x
    if exponent == 2.0:
        return x * x
    if exponent == 0.5:
        return math.sqrt(x)
    if exponent == -1.0:
        return 1.0 / x
    if exponent == 0.0:
        return 1.0
    return float(np.power(x, exponent))


def obstacle_weights_one(gamma: list[float]) -> list[float]:
    """:func:`obstacle_weights` of one point's Γ of m obstacles."""
    g = [fmax(v - 1.0, 0.0) for v in gamma]
    m = len(g)
    if m == 1:
        return [1.0]
    w = [1.0] * m
    for i in range(m):
        for j in range(m):
            if i != j:
                den = g[i] + g[j]
                factor = g[j] / den if math.isfinite(den) and den > 0 else 0.5
                w[i] = w[i] * (0.0 if math.isinf(g[i]) else (1.0 if math.isinf(g[j]) else factor))
    touching = [v <= 0 for v in g]
    if any(touching):
        count = float(sum(touching))
        w = [(1.0 if t else 0.0) / count for t in touching]
    return w


def modulate_planar_one(f, gamma, normal, obstacle_velocity, reference, *, reactivity=1.0, cutoff=None):
    """:func:`modulate_planar` of one point: ``f`` (2,) and, per obstacle, Γ, a normal (2,), a velocity (2,)
    and a reference direction (2,) (lists of m); returns (u1, u2)."""
    if reactivity < 1:
        raise ValueError(f"reactivity must be at least 1, got {reactivity!r}")
    m = len(gamma)
    active = [math.isfinite(g) if cutoff is None else g < 1.0 + cutoff for g in gamma]
    w = obstacle_weights_one([g if a else math.inf for g, a in zip(gamma, active)])
    w = [wi if a else 0.0 for wi, a in zip(w, active)]
    o1 = o2 = 0.0
    for i in range(m):
        o1 = o1 + w[i] * obstacle_velocity[i][0]
        o2 = o2 + w[i] * obstacle_velocity[i][1]
    u1, u2 = f[0] - o1, f[1] - o2
    exponent = 1.0 / reactivity
    for i in range(m):
        n1, n2 = normal[i]
        t1, t2 = -n2, n1
        r1, r2 = reference[i]
        rn = r1 * n1 + r2 * n2
        if not rn > 1e-6:  # r on the outer side of the tangent (else: the normal)
            r1, r2, rn = n1, n2, 1.0
        inv = w[i] / fpower(fmax(gamma[i] if active[i] else 1.0, _GAMMA_FLOOR), exponent)
        un = u1 * n1 + u2 * n2
        ut = u1 * t1 + u2 * t2
        a = un / rn
        b = ut - a * (r1 * t1 + r2 * t2)
        lam_n, lam_e = 1.0 - inv, 1.0 + inv
        if un < 0:
            m1, m2 = lam_n * a * r1 + lam_e * b * t1, lam_n * a * r2 + lam_e * b * t2
        else:
            m1, m2 = un * n1 + lam_e * ut * t1, un * n2 + lam_e * ut * t2
        if active[i]:
            u1, u2 = m1, m2
    return u1 + o1, u2 + o2


def side_reference_one(n1: float, n2: float, side: float, tan_angle: float) -> tuple[float, float]:
    """:func:`side_reference` of one normal, with ``tan_angle`` = ``np.tan(angle)``."""
    k = side * tan_angle
    r1 = n1 - k * n2
    r2 = n2 + k * n1
    norm = fhypot(r1, r2)
    return r1 / norm, r2 / norm


def orient_tangent_one(f1: float, f2: float, n1: float, n2: float, side: float) -> tuple[float, float]:
    """:func:`orient_tangent` of one velocity."""
    fn = f1 * n1 + f2 * n2
    ft = -f1 * n2 + f2 * n1
    ft2 = ft + abs(side) * (fsign(side) * abs(ft) - ft)
    return fn * n1 - ft2 * n2, fn * n2 + ft2 * n1


def box_gamma_one(p1: float, p2: float, box, safe_distance: float) -> tuple[float, tuple[float, float]]:
    """:func:`box_gamma` of one point."""
    if hasattr(box, "xmin"):
        box = (box.xmin, box.xmax, box.ymin, box.ymax)
    xmin, xmax, ymin, ymax = map(float, box)
    d1, d2 = p1 - fclip(p1, xmin, xmax), p2 - fclip(p2, ymin, ymax)
    dist = fhypot(d1, d2)
    if dist > 1e-12:
        return dist / safe_distance, (d1 / dist, d2 / dist)
    gaps = (p1 - xmin, xmax - p1, p2 - ymin, ymax - p2)
    face = min(range(4), key=gaps.__getitem__)  # the first smallest, as argmin
    normal = ((-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0))[face]
    return -gaps[face] / safe_distance, normal
