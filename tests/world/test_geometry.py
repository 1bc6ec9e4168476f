"""The velocity drive's geometry without pybullet, against pybullet and against the code it replaced.

Oracles: pybullet's own contact points on the same scene (the rounded corners of its boxes included), the
unpruned slab-method scan the engine ran before (``lfd.bench.rollout_baseline``), ``Map.clearance``.
"""

from __future__ import annotations

import numpy as np
import pytest

from lfd.bench import rollout_baseline
from lfd.world import geometry, scan, sim
from lfd.world.maps import Box, load_map


@pytest.mark.parametrize("task", ["task1", "task2"])
def test_contacts_are_the_ones_pybullet_finds(task):
    """Poses around every corner and face of the walls, boxes and moving box: wherever the body is within 5 mm of a
    box, the rounded-box distance is pybullet's contact distance to 1e-5 m (so only a pose within micrometres of a
    box can be judged differently), and away from that band both say the same."""
    import pybullet as pb

    m = load_map(task)
    boxes = m.walls + m.boxes + (m.moving_obstacle.box_at(0.0),)
    arrays = geometry.box_arrays(boxes)
    radius = m.robot.radius
    rng = np.random.default_rng(0)
    with sim.World(m, moving_obstacle=True) as w:
        body = pb.createMultiBody(
            0,
            pb.createCollisionShape(pb.GEOM_CYLINDER, radius=radius, height=m.robot.height - 0.02),
            physicsClientId=w._client,
        )
        near_band, agree = 0, 0
        for i in range(400):
            b = boxes[rng.integers(len(boxes))]
            # a point of the outline (a corner or a face), then out along a direction it faces
            k = rng.integers(4)
            corner, turn = b.corners[k], (k - 2) * np.pi / 2 + b.yaw
            edge = b.corners[(k + 1) % 4] - corner
            if i % 2:
                along, angle = 0.0, turn + rng.uniform(0.0, np.pi / 2)
                out = np.array([np.cos(angle), np.sin(angle)])
            else:
                along, out = rng.uniform(0.0, 1.0), np.array([edge[1], -edge[0]]) / np.hypot(*edge)
            gap = rng.uniform(-0.006, 0.006) if i % 3 else rng.uniform(-0.1, 0.1)
            xy = corner + along * edge + out * (radius + gap)
            pb.resetBasePositionAndOrientation(body, [*xy, 0.22], [0, 0, 0, 1], physicsClientId=w._client)
            pb.performCollisionDetection(physicsClientId=w._client)
            points = [
                p[8]
                for s in (w._scene.static, w._scene.moving)
                for p in pb.getContactPoints(bodyA=s, bodyB=body, physicsClientId=w._client)
            ]
            ours = geometry.rounded_distance(arrays, xy[None]).min() - radius
            touching = geometry.touching(arrays, xy[None], radius)[0]
            if abs(ours) < 5e-3 and points:
                near_band += 1
                assert abs(min(points) - ours) < 1e-5
            if abs(ours) > 1e-5 and (ours < 0.05 or not points):
                agree += 1
                assert touching == (bool(points) and min(points) <= 0.0)
    assert near_band > 20 and agree > 200


def test_corners_are_rounded_by_the_margin_faces_are_exact():
    m = load_map("task1")
    box = m.boxes[0]
    arrays = geometry.box_arrays([box])
    r = m.robot.radius
    face = np.array([[box.xmin - r + 1e-9, 3.0], [box.xmin - r - 1e-9, 3.0]])
    assert geometry.touching(arrays, face, r).tolist() == [True, False]
    diagonal = np.array([-1.0, -1.0]) / np.sqrt(2.0)
    rounding = geometry.BULLET_MARGIN * (np.sqrt(2.0) - 1.0)
    # the body must come that much closer to the sharp corner to touch the rounded one
    corner = np.array([box.xmin, box.ymin]) + diagonal * (r - rounding + np.array([[-1e-9], [1e-9]]))
    assert geometry.touching(arrays, corner, r).tolist() == [True, False]


@pytest.mark.parametrize("full_circle", [False, True])
def test_the_pruned_scan_is_the_unpruned_one_bit_for_bit(full_circle):
    """Random poses in and around task 2 (on faces' lines, in boxes, headings along the axes), a box turned by
    0.7 rad and the moving box: every range and hit as the scan over every (robot, ray, box) gives them."""
    m = load_map("task2")
    boxes = m.walls + m.boxes + (m.moving_obstacle.box_at(20.0), Box(1.0, 1.6, 4.0, 4.3, yaw=0.7))
    rng = np.random.default_rng(1)
    poses = rng.uniform([-0.5, -0.5, -np.pi], [6.5, 6.5, np.pi], (3000, 3))
    poses[:300, 2] = np.round(poses[:300, 2] / (np.pi / 4)) * np.pi / 4
    poses[300:400, 0] = m.boxes[0].xmin
    angles = scan.ray_angles(m, full_circle, 64)
    cos_sin = np.column_stack([np.cos(angles), np.sin(angles)])
    before, before_hit = rollout_baseline._scan(
        m, rollout_baseline._ScanBoxes(*scan.scan_boxes(m, boxes)), poses, cos_sin
    )
    ranges, hit = scan.cast_rays(m, scan.scan_boxes(m, boxes), poses, cos_sin)
    np.testing.assert_array_equal(ranges, before)
    np.testing.assert_array_equal(hit, before_hit)
    assert 0.3 < hit.mean() < 1.0


def test_clearance_is_the_maps_bit_for_bit():
    m = load_map("task2")
    boxes = m.boxes + (m.moving_obstacle.box_at(21.0), Box(1.0, 1.5, 4.0, 4.6, yaw=0.3))
    xy = np.random.default_rng(2).uniform(0.0, 6.0, (20000, 2))
    np.testing.assert_array_equal(
        geometry.clearance(geometry.box_arrays(boxes), m.arena_size, xy), m.clearance(xy, boxes=boxes)
    )
