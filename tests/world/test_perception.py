"""lfd.world.perception: the tracker against the true track of a box on synthetic scans, no false tracks on the
static map, the particle filter converging from a perturbed start, and both batched over robots as each alone."""

import math

import numpy as np
import pytest

from lfd.world.maps import Box, load_map, map_from_dict
from lfd.world.perception.field import LikelihoodField, scan_points
from lfd.world.perception.localisation import ParticleFilter, ParticleSettings
from lfd.world.perception.tracking import MAX_SPREAD, Tracker, TrackerSettings, Tracks, map_tracks


def ray_cast(m, boxes, poses, angles):
    """An independent slab-method caster: ranges (k, n_rays) from poses (k, 3) against axis-aligned boxes, clipped
    to the sensor's range (nothing hit: range_max)."""
    out = np.full((len(poses), len(angles)), m.sensor.range_max)
    for i, (x, y, th) in enumerate(poses):
        d = np.column_stack([np.cos(th + angles), np.sin(th + angles)])
        for b in boxes:
            with np.errstate(divide="ignore", invalid="ignore"):
                t1 = (np.array([b.xmin, b.ymin]) - [x, y]) / d
                t2 = (np.array([b.xmax, b.ymax]) - [x, y]) / d
            near = np.nanmax(np.minimum(t1, t2), axis=1)
            far = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (near <= far) & (far > 0)
            out[i] = np.where(hit, np.minimum(out[i], np.maximum(near, 0.0)), out[i])
    return np.clip(out, m.sensor.range_min, m.sensor.range_max)


def arena(kind: str):
    """A 6 m x 6 m arena with one wall box, the sensor of ``kind``."""
    return map_from_dict(
        {
            "arena": {"width": 6.0, "height": 6.0},
            "obstacles": [{"xmin": 0.5, "xmax": 1.0, "ymin": 4.5, "ymax": 6.0}],
            "goal": [5.0, 3.0],
            "start_region": {"xmin": 0.3, "xmax": 2.0, "ymin": 2.0, "ymax": 3.5},
            "sensor": {"kind": kind},
        },
        "test",
    )


def angles_of(m):
    s = m.sensor
    if s.full_circle:
        return -math.pi + 2 * math.pi * np.arange(s.n_rays) / s.n_rays
    return np.linspace(-s.fov / 2, s.fov / 2, s.n_rays)


@pytest.mark.parametrize("kind, pose", [("lidar", (1.0, 3.0, 0.0)), ("depth", (1.5, 2.0, 0.3))])
def test_tracker_follows_a_moving_box_within_bounds(kind, pose):
    """A 0.4 m box crossing at (0.1, 0.3) m/s, scans at the sensor's rate with 2 cm depth noise: once confirmed,
    the track's centre is within 5 cm and its velocity within 0.08 m/s of the truth (median), within 0.12 m and
    0.2 m/s at every scan, and its footprint within 0.12 m of 0.4 m."""
    m = arena(kind)
    angles = angles_of(m)
    rng = np.random.default_rng(3)
    tracker = Tracker(m)
    tracker.reset(1)
    poses = np.array([pose])
    velocity = np.array([0.1, 0.3])
    errors, verrors, sizes = [], [], []
    for k in range(int(6.0 * m.sensor.rate)):
        t = k / m.sensor.rate
        c = np.array([3.2, 1.5]) + velocity * t
        box = Box(c[0] - 0.2, c[0] + 0.2, c[1] - 0.2, c[1] + 0.2)
        ranges = ray_cast(m, (*m.walls, *m.boxes, box), poses, angles)
        hit = ranges < m.sensor.range_max
        ranges = np.where(hit, ranges + rng.normal(0, 0.02, ranges.shape), ranges)
        tracker.update(t, [0], poses, np.clip(ranges, m.sensor.range_min, m.sensor.range_max), angles)
        tr = tracker.tracks(t, [0])
        if t >= 1.5:
            assert tr.valid[0].sum() == 1, f"t = {t}: {tr.valid[0].sum()} tracks"
            j = int(np.argmax(tr.valid[0]))
            errors.append(np.hypot(*(tr.position[0, j] - c)))
            verrors.append(np.hypot(*(tr.velocity[0, j] - velocity)))
            sizes.append(2 * tr.half_size[0, j])
    assert np.median(errors) < 0.05 and max(errors) < 0.12, (np.median(errors), max(errors))
    assert np.median(verrors) < 0.08 and max(verrors) < 0.2, (np.median(verrors), max(verrors))
    assert np.all(np.abs(np.array(sizes) - 0.4) < 0.12), sizes[-1]


def test_no_tracks_on_the_static_map_and_batched_tracks_equal_each_alone():
    """Scans of the static map alone (noise 3 cm, robots at many places) start no confirmed track; with a box in
    view the tracks of a batch are those of each robot alone, bit for bit."""
    m = load_map("task2_lidar")
    angles = angles_of(m)
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(0.5, 2.3, 8), rng.uniform(0.5, 5.5, 8), rng.uniform(-3, 3, 8)])
    tracker = Tracker(m)
    tracker.reset(len(poses))
    for k in range(10):
        ranges = ray_cast(m, m.walls + m.boxes, poses, angles)
        noise = np.where(ranges < m.sensor.range_max, rng.normal(0, 0.03, ranges.shape), 0.0)  # hits only
        ranges = np.clip(ranges + noise, m.sensor.range_min, m.sensor.range_max)
        tracker.update(0.2 * k, np.arange(len(poses)), poses, ranges, angles)
    assert not tracker.tracks(2.0, np.arange(len(poses))).valid.any()

    box = Box(1.3, 1.7, 3.8, 4.2)
    many = Tracker(m)
    many.reset(len(poses))
    alone = [Tracker(m) for _ in poses]
    for a in alone:
        a.reset(1)
    for k in range(6):
        ranges = ray_cast(m, (*m.walls, *m.boxes, box), poses, angles)
        many.update(0.2 * k, np.arange(len(poses)), poses, ranges, angles)
        for i, a in enumerate(alone):
            a.update(0.2 * k, [0], poses[i : i + 1], ranges[i : i + 1], angles)
    batch = many.tracks(1.0, np.arange(len(poses)))
    assert batch.valid.any()
    for i, a in enumerate(alone):
        one = a.tracks(1.0, [0])
        np.testing.assert_array_equal(batch.position[i], one.position[0])
        np.testing.assert_array_equal(batch.valid[i], one.valid[0])


def test_unexplained_readings_are_those_off_the_static_map_and_footprints_grow_a_bounded_spread():
    """Readings of the map's walls and boxes are explained, those of a box the map lacks are not (the oracle: the
    caster against the map alone); a footprint grows by two standard deviations of its centre, never more than
    MAX_SPREAD (a track coasting out of view must not grow over the robot)."""
    m = load_map("task2_lidar")
    angles = angles_of(m)
    poses = np.array([[1.5, 3.0, 0.3], [5.2, 2.0, -2.0]])
    box = Box(2.0, 2.3, 2.8, 3.2)
    ranges = ray_cast(m, (*m.walls, *m.boxes, box), poses, angles)
    static = ray_cast(m, m.walls + m.boxes, poses, angles)
    unexplained = Tracker(m).unexplained(poses, ranges, angles)
    on_box = ranges < static - 0.2  # rays the extra box cut short
    assert unexplained[0].any() and np.array_equal(unexplained[on_box], np.ones(on_box.sum(), bool))
    assert not unexplained[~on_box].any()
    z = np.zeros((1, 2, 2))
    tracks = Tracks(
        np.array([[[3.0, 3.0], [4.0, 1.0]]]),
        z,
        np.full((1, 2, 2), 0.2),
        np.array([[[0.02**2, 0.02**2], [1.0, 1.0]]]),  # centre std 2 cm; 1 m (coasting long out of view)
        z,
        np.array([[True, True]]),
    )
    boxes = tracks.boxes()
    np.testing.assert_allclose(boxes[0, 0], [3.0 - 0.24, 3.0 + 0.24, 3.0 - 0.24, 3.0 + 0.24])
    np.testing.assert_allclose(boxes[0, 1, 1] - 4.0, 0.2 + MAX_SPREAD)


def test_tracker_settings_and_map_tracks_are_checked():
    with pytest.raises(ValueError, match=r"^TrackerSettings.confirm must be a whole number >= 1, got 0.5$"):
        TrackerSettings(confirm=0.5)
    with pytest.raises(ValueError, match=r"^TrackerSettings.gate must be positive, got -1$"):
        TrackerSettings(gate=-1)
    m = load_map("task1")
    tr = map_tracks(m, 10.0, 2)
    mo = m.moving_obstacle
    np.testing.assert_allclose(tr.position[:, 0], np.tile(mo.center_at(10.0), (2, 1)))
    np.testing.assert_allclose(tr.velocity[:, 0], np.tile(mo.velocity, (2, 1)))
    assert not map_tracks(m, 20.0, 1).velocity.any()  # parked after t_end


def test_likelihood_field_is_the_distance_to_the_nearest_surface():
    m = load_map("task1")
    field = LikelihoodField(m)
    rng = np.random.default_rng(1)
    p = np.column_stack([rng.uniform(0, 6, 500), rng.uniform(0, 6, 500)])
    p = np.vstack([p, [[6.08, 3.0], [-0.1, 2.0], [3.2, 2.0]]])  # beyond a wall, inside the box: how deep
    walls = np.minimum.reduce([p[:, 0], 6 - p[:, 0], p[:, 1], 6 - p[:, 1]])
    exact = np.abs(np.minimum(walls, m.boxes[0].signed_distance(p)))
    np.testing.assert_allclose(exact[-3:], [0.08, 0.1, 0.2])
    assert np.max(np.abs(field.distance(p) - exact)) <= field.resolution / math.sqrt(2) + 1e-9
    pts = scan_points(np.array([[1.0, 2.0, 0.5]]), np.array([[1.0, 2.0]]), np.array([0.0, math.pi / 2]))
    np.testing.assert_allclose(
        pts[0], [[1 + math.cos(0.5), 2 + math.sin(0.5)], [1 - 2 * math.sin(0.5), 2 + 2 * math.cos(0.5)]]
    )


# Poses whose scans pin the pose down: the lidar sees walls all round; the 57° depth camera a corner each (a flat
# face alone leaves the position along it to the odometry).
SEEN = {
    "lidar": ([[1.0, 2.5, 0.2], [1.5, 3.5, -0.3], [0.8, 1.5, 0.6]], [0.2, 0.15, 0.2], [0.1, -0.1, 0.05]),
    "depth": ([[2.0, 0.6, 0.4], [2.3, 5.2, 0.5], [5.2, 1.0, -0.9]], [0.05, 0.05, 0.05], [0.0, 0.0, 0.0]),
}


@pytest.mark.parametrize("kind", ["lidar", "depth"])
def test_particle_filter_converges_from_a_perturbed_start(kind):
    """Robots that drive slowly with noisy odometry (0.03 m/s, 0.03 rad/s) and noisy scans (3 cm), the cloud
    started 0.17 m and 0.08 rad off their true pose: after 6 s every estimate is within 5 cm and 0.05 rad, while
    the dead-reckoned pose from the same wrong start stays at least twice as far off."""
    m = load_map("task1_lidar" if kind == "lidar" else "task1")
    angles = angles_of(m)
    rng = np.random.default_rng(2)
    poses, v, w = SEEN[kind]
    truth, v, w = np.array(poses), np.array(v), np.array(w)
    pf = ParticleFilter(m, ParticleSettings(n_particles=300))
    offset = np.array([0.12, -0.09, 0.08])
    pf.reset(truth + offset, [5, 6, 7], odometry_noise=0.03, depth_noise=0.03, spread=(0.15, 0.15, 0.1))
    reckoned = truth + offset
    dt, every = 0.05, int(round(1 / (m.sensor.rate * 0.05)))
    for k in range(120):
        truth = np.column_stack(
            [
                truth[:, 0] + v * dt * np.cos(truth[:, 2] + w * dt / 2),
                truth[:, 1] + v * dt * np.sin(truth[:, 2] + w * dt / 2),
                truth[:, 2] + w * dt,
            ]
        )
        nv, nw = v + rng.normal(0, 0.03, 3), w + rng.normal(0, 0.03, 3)
        pf.predict(np.arange(3), nv, nw, dt)
        reckoned = np.column_stack(
            [
                reckoned[:, 0] + nv * dt * np.cos(reckoned[:, 2] + nw * dt / 2),
                reckoned[:, 1] + nv * dt * np.sin(reckoned[:, 2] + nw * dt / 2),
                reckoned[:, 2] + nw * dt,
            ]
        )
        if k % every == 0:
            ranges = ray_cast(m, m.walls + m.boxes, truth, angles)
            hit = ranges < m.sensor.range_max
            ranges = np.where(hit, ranges + rng.normal(0, 0.03, ranges.shape), ranges)
            pf.update(np.arange(3), np.clip(ranges, m.sensor.range_min, m.sensor.range_max), angles)
    est = pf.estimate(np.arange(3))
    error = np.hypot(*(est[:, :2] - truth[:, :2]).T)
    heading = np.abs(np.angle(np.exp(1j * (est[:, 2] - truth[:, 2]))))
    assert np.all(error < 0.05) and np.all(heading < 0.05), (error, heading)
    assert np.all(np.hypot(*(reckoned[:, :2] - truth[:, :2]).T) > 2 * error)


def test_particle_filter_batched_equals_each_alone_and_checks_settings():
    m = load_map("task1_lidar")
    angles = angles_of(m)
    starts = np.array([[1.0, 2.5, 0.2], [1.5, 3.5, -0.3]])
    ranges = ray_cast(m, m.walls + m.boxes, starts, angles)
    both = ParticleFilter(m, ParticleSettings(n_particles=50))
    both.reset(starts, [1, 2], odometry_noise=0.03, depth_noise=0.03)
    alone = [ParticleFilter(m, ParticleSettings(n_particles=50), both.field) for _ in starts]
    for i, a in enumerate(alone):
        a.reset(starts[i : i + 1], [i + 1], odometry_noise=0.03, depth_noise=0.03)
    for _ in range(5):
        both.predict([0, 1], [0.2, 0.1], [0.0, 0.1], 0.05)
        both.update([0, 1], ranges, angles)
        for i, a in enumerate(alone):
            a.predict([0], [[0.2, 0.1][i]], [[0.0, 0.1][i]], 0.05)
            a.update([0], ranges[i : i + 1], angles)
    for i, a in enumerate(alone):
        np.testing.assert_array_equal(both.particles[i], a.particles[0])
        np.testing.assert_array_equal(both.estimate([i]), a.estimate([0]))
    with pytest.raises(ValueError, match=r"^ParticleSettings.n_particles must be a whole number >= 1, got 0$"):
        ParticleSettings(n_particles=0)
    with pytest.raises(ValueError, match=r"^ParticleSettings.z_hit must be in \[0, 1\], got 2$"):
        ParticleSettings(z_hit=2)
