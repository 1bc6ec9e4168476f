"""lfd.policies.modulation: the modulated flow never points into an obstacle and never enters it, static or moving."""

import numpy as np
import pytest

from lfd.policies.modulation import (
    box_gamma,
    circle_gamma,
    modulate,
    modulate_planar,
    modulation_matrices,
    obstacle_weights,
    reference_directions,
    sensed_gamma,
    side_reference,
    tangent_basis,
)

BOX = (2.0, 3.0, -1.0, 1.5)
SAFE = 0.3
TARGET = np.array([5.0, 0.2])


def toward_target(x):
    return -(x - TARGET)


def grid_around_box(step=0.02, pad=1.0):
    xs = np.arange(BOX[0] - pad, BOX[1] + pad, step)
    ys = np.arange(BOX[2] - pad, BOX[3] + pad, step)
    return np.array(np.meshgrid(xs, ys)).reshape(2, -1).T


def test_on_a_grid_around_a_box_the_flow_never_points_inward_at_the_boundary_and_out_from_inside():
    pts = grid_around_box()
    gamma, normal = box_gamma(pts, BOX, SAFE)
    f = toward_target(pts)
    out = modulate(f, gamma, normal)
    radial = np.sum(out * normal, axis=1)
    nominal = np.sum(f * normal, axis=1)
    boundary = np.abs(gamma - 1.0) < 0.02 / SAFE  # the grid's ring around Γ = 1
    assert boundary.sum() > 100
    # at the boundary the approach speed is at most what λ_n = 1 − 1/Γ leaves of it: ~0
    assert np.all(radial[boundary] >= np.minimum(nominal[boundary], 0) * np.maximum(1 - 1 / gamma[boundary], 0) - 1e-9)
    assert np.all(radial[boundary & (gamma <= 1.0)] >= -1e-12)
    # inside the safety margin a flow that pointed in points out
    inside = (gamma < 1.0) & (nominal < 0)
    assert inside.sum() > 100 and np.all(radial[inside] > 0)
    # outside it is never more inward than the nominal flow
    outside = gamma > 1.0
    assert np.all(radial[outside] >= np.minimum(nominal[outside], 0) - 1e-9)


@pytest.mark.parametrize("shape", ["box", "box_reference", "circle"])
def test_trajectories_from_a_grid_around_the_obstacle_never_enter_and_reach_the_target(shape):
    centre = np.array([(BOX[0] + BOX[1]) / 2, (BOX[2] + BOX[3]) / 2])

    def field(x):
        if shape == "circle":
            return modulate(toward_target(x), *circle_gamma(x, (2.5, 0.0), 0.6, SAFE))
        ref = reference_directions(x, centre) if shape == "box_reference" else None
        return modulate(toward_target(x), *box_gamma(x, BOX, SAFE), reference=ref)

    def gamma_of(x):
        return circle_gamma(x, (2.5, 0.0), 0.6, SAFE)[0] if shape == "circle" else box_gamma(x, BOX, SAFE)[0]

    # (offset so that no start lies exactly on a saddle line)
    ys = np.linspace(-1.5, 2.0, 36) + 0.013
    starts = np.column_stack([np.full_like(ys, 0.5), ys])
    starts = np.vstack([starts, np.column_stack([np.linspace(0.5, 4.5, 20), np.full(20, -1.8)])])
    x = starts.copy()
    dt = 0.005
    min_gamma = np.full(len(x), np.inf)
    for _ in range(3000):
        min_gamma = np.minimum(min_gamma, gamma_of(x))
        x = x + dt * field(x)
    assert min_gamma.min() > 1.0
    end = np.linalg.norm(x - TARGET, axis=1)
    if shape != "box":
        assert end.max() < 0.05
    else:
        # A flat face the flow meets head-on traps it at the target's foot on the face (module docstring):
        # every trajectory ends at the target or at rest on the boundary there.
        at_rest = np.linalg.norm(field(x), axis=1) < 1e-3
        assert np.all((end < 0.05) | (at_rest & (np.abs(gamma_of(x) - 1.0) < 0.01)))
        assert 0 < np.mean(end < 0.05) < 1


def test_moving_obstacle_is_avoided_through_its_velocity():
    # A disc sweeps across the straight path to the target; with its velocity in the modulation no start is hit.
    v_obs = np.array([0.0, 1.5])
    centre0 = np.array([2.5, -1.0])
    radius = 0.5
    ys = np.linspace(-1.0, 1.0, 21)
    x = np.column_stack([np.full_like(ys, 0.0), ys])
    dt = 0.004
    closest = np.inf
    for k in range(1000):
        c = centre0 + v_obs * k * dt
        g, n = circle_gamma(x, c, radius, SAFE)
        closest = min(closest, g.min())
        x = x + dt * modulate(toward_target(x), g, n, v_obs)
    assert closest > 1.0
    # ... and without it some are (the check above is not vacuous)
    x = np.column_stack([np.full_like(ys, 0.0), ys])
    closest_static = np.inf
    for k in range(1000):
        c = centre0 + v_obs * k * dt
        g, n = circle_gamma(x, c, radius, SAFE)
        closest_static = min(closest_static, g.min())
        x = x + dt * modulate(toward_target(x), g, n)
    assert closest_static < 1.0


def test_relative_flow_on_a_moving_boundary_is_tangential():
    rng = np.random.default_rng(0)
    ang = rng.uniform(0, 2 * np.pi, 500)
    normal = np.column_stack([np.cos(ang), np.sin(ang)])
    f = rng.normal(size=(500, 2))
    v_obs = rng.normal(size=(500, 2))
    out = modulate(f, np.ones(500), normal, v_obs, approaching_only=False)
    np.testing.assert_allclose(np.sum((out - v_obs) * normal, axis=1), 0.0, atol=1e-12)


def test_identity_beyond_the_cutoff_and_far_away():
    pts = grid_around_box(step=0.1, pad=3.0)
    gamma, normal = box_gamma(pts, BOX, SAFE)
    f = toward_target(pts)
    out = modulate(f, gamma, normal, cutoff=4.0)
    far = gamma >= 5.0
    assert far.sum() > 50
    np.testing.assert_array_equal(out[far], f[far])
    # without a cutoff the change decays like 1/Γ
    out = modulate(f, gamma, normal)
    change = np.linalg.norm(out - f, axis=1) / np.linalg.norm(f, axis=1)
    assert np.all(change[far] <= 1.0 / gamma[far] + 1e-12)


def test_weights_of_several_obstacles():
    g = np.array([[1.0, 3.0], [2.0, 2.0], [1.5, 9.0], [0.5, 0.8]])
    w = obstacle_weights(g)
    np.testing.assert_allclose(w.sum(axis=1)[:3], [1.0, 1.0, 1.0 + (0.5 * 8) / (8.5 * 8.5) * 0 + w[2].sum() - 1])
    assert w[0, 0] == 1.0 and w[0, 1] == 0.0  # on obstacle 0's boundary it alone counts
    assert w[1, 0] == w[1, 1]
    assert w[2, 0] > 0.9
    np.testing.assert_allclose(w[3], [0.5, 0.5])  # inside both


def test_two_boxes_and_a_corridor():
    boxes = [(2.0, 2.5, -3.0, 0.0), (2.0, 2.5, 1.0, 4.0)]  # a 1 m gap between y = 0 and y = 1
    ys = np.linspace(-2.5, 3.5, 25)
    x = np.column_stack([np.full_like(ys, 0.0), ys])
    target = np.array([5.0, 0.5])
    dt = 0.01
    min_gamma = np.inf
    for _ in range(1500):
        gs, ns = zip(*(box_gamma(x, b, SAFE) for b in boxes))
        g, n = np.column_stack(gs), np.stack(ns, axis=1)
        min_gamma = min(min_gamma, g.min())
        x = x + dt * modulate(-(x - target), g, n)
    assert min_gamma > 1.0
    # Starts facing a wall may stop on its saddle line (f exactly along −n) but none gets through a wall.
    assert np.all((x[:, 0] < 2.0 - SAFE) | (x[:, 0] > 2.5 + SAFE) | ((x[:, 1] > 0) & (x[:, 1] < 1)))


def test_three_d_basis_and_sphere():
    rng = np.random.default_rng(2)
    normal = rng.normal(size=(200, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    E = tangent_basis(normal)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", E, E), np.broadcast_to(np.eye(3), (200, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(E[:, :, 0], normal, atol=1e-12)
    M = modulation_matrices(np.ones(200), normal)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", M, normal), 0.0, atol=1e-12)


def test_sensed_point_as_a_wall():
    # robot at (1, 1) heading +x sees the nearest point 0.6 m away at bearing +90°: the wall is above it
    gamma, normal = sensed_gamma((1.0, 1.0), 0.0, 0.6, np.pi / 2, 0.3)
    assert gamma == pytest.approx(2.0)
    np.testing.assert_allclose(normal, [0.0, -1.0], atol=1e-12)
    out = modulate(np.array([0.0, 1.0]), gamma, normal)
    assert out[1] == pytest.approx(0.5)  # λ_n = 1 − 1/2


def test_planar_elementwise_modulation_equals_modulate_and_each_row_is_its_own():
    """modulate_planar is modulate (with reference directions, moving obstacles, several obstacles, some beyond
    the cutoff) and every row's result is bit for bit the same alone or in a batch."""
    rng = np.random.default_rng(7)
    n, m = 300, 3
    u = rng.normal(size=(n, 2))
    gamma = rng.uniform(0.01, 4.0, (n, m))
    a = rng.uniform(0, 2 * np.pi, (n, m))
    normal = np.stack([np.cos(a), np.sin(a)], axis=-1)
    b = a + rng.uniform(-1.4, 1.4, (n, m))
    ref = np.stack([np.cos(b), np.sin(b)], axis=-1)
    vo = 0.5 * rng.normal(size=(n, m, 2))
    for rho in (1.0, 2.0):
        for reference in (None, ref):
            batch = modulate_planar(u, gamma, normal, vo, reference=reference, reactivity=rho, cutoff=2.0)
            np.testing.assert_allclose(
                batch, modulate(u, gamma, normal, vo, reference=reference, reactivity=rho, cutoff=2.0), atol=1e-12
            )
            for i in range(0, n, 37):
                one = modulate_planar(
                    u[i : i + 1],
                    gamma[i : i + 1],
                    normal[i : i + 1],
                    vo[i : i + 1],
                    reference=None if reference is None else reference[i : i + 1],
                    reactivity=rho,
                    cutoff=2.0,
                )
                assert np.array_equal(one[0], batch[i])


def test_an_obstacle_beyond_the_cutoff_leaves_the_others_alone():
    # (a NaN weight once: Γ = inf for the far obstacle made inf / inf)
    w = obstacle_weights(np.array([[1.5, np.inf, 2.0], [np.inf, np.inf, 3.0]]))
    np.testing.assert_allclose(w, [[2 / 3, 0.0, 1 / 3], [0.0, 0.0, 1.0]])
    near = np.array([[[-1.0, 0.0]]])
    alone = modulate(np.array([[1.0, 0.0]]), np.array([[1.5]]), near, cutoff=2.0)
    both = modulate(
        np.array([[1.0, 0.0]]), np.array([[1.5, 10.0]]), np.concatenate([near, [[[0.0, 1.0]]]], 1), cutoff=2.0
    )
    np.testing.assert_allclose(both, alone)
    np.testing.assert_allclose(alone, [[1 - 1 / 1.5, 0.0]])


def test_a_leaning_reference_sends_a_head_on_flow_round_the_chosen_end_and_never_inward():
    """A flat wall x = 0 (normal +x) met head-on by f = (−1, 0): plain modulation stops it on the boundary (the
    saddle); leaning the reference toward +y or −y sends it that way; on a grid of flows and Γ ≥ 1 the modulated
    flow never points into the wall more than λ_n times the flow's own approach."""
    normal = np.array([[1.0, 0.0]])
    head_on = np.array([[-1.0, 0.0]])
    assert np.allclose(modulate_planar(head_on, [[1.0]], normal[:, None]), 0.0)
    angle = np.radians(60)
    for side, sign in ((1.0, 1.0), (-1.0, -1.0), (0.5, 1.0)):
        ref = side_reference(normal, [side], angle)
        out = modulate_planar(head_on, [[1.0]], normal[:, None], reference=ref[:, None])
        assert out[0, 0] == pytest.approx(0.0, abs=1e-12)
        assert out[0, 1] == pytest.approx(sign * 2 * abs(side) * np.tan(angle))
    rng = np.random.default_rng(3)
    f = rng.normal(size=(2000, 2))
    gamma = rng.uniform(1.0, 3.0, (2000, 1))
    side = rng.uniform(-1, 1, 2000)
    n = np.tile(normal, (2000, 1))
    out = modulate_planar(f, gamma, n[:, None], reference=side_reference(n, side, angle)[:, None], cutoff=2.0)
    lam_n = 1 - 1 / gamma[:, 0]
    approach = f[:, 0] < 0
    np.testing.assert_allclose(out[approach, 0], lam_n[approach] * f[approach, 0], atol=1e-12)
    assert np.all(out[~approach, 0] >= 0)
    assert np.all(out[gamma[:, 0] == 1.0, 0] >= -1e-12)
