"""The conditions a closed loop runs in and where its starts come from.

Conditions (:data:`lfd.evaluation.names.CONDITIONS`): ``static``, the map as recorded; ``moving``, plus the map's
moving box; ``noise``, odometry and depth with the Gaussian noise of :data:`NOISE`; ``moving+noise``, both.

Start regions (:data:`lfd.evaluation.names.REGIONS`): ``demo``, uniform in the map's start region (where the
demonstrations started); ``wide``, uniform in that region grown by :data:`WIDE_MARGIN` on each side, inside the
arena and outside the start region itself. Every start is free by the robot radius plus :data:`START_MARGIN`,
its heading uniform within :data:`START_HEADING` of +x (the demonstrations' direction of travel).

Each rollout draws its sensor noise from a stream of its own (:func:`noise_seeds`), so its numbers do not depend
on which other rollouts run beside it.
"""

from __future__ import annotations

import math

import numpy as np

from lfd.evaluation.names import CONDITIONS, REGIONS
from lfd.world.maps import Box, Map

__all__ = [
    "NOISE",
    "WIDE_MARGIN",
    "START_MARGIN",
    "START_HEADING",
    "wide_region",
    "sample_starts",
    "condition_settings",
    "noise_seeds",
]

#: Sensor noise of the "noise" conditions: std of odometry v [m/s] and ω [rad/s], and of each depth range [m].
NOISE = {"odometry": 0.03, "depth": 0.03}
#: How far the wide region extends beyond the demonstrations' start region on each side [m].
WIDE_MARGIN = 1.0
#: Extra clearance [m] beyond the robot radius a start must have.
START_MARGIN = 0.05
#: Start headings are drawn uniformly in +-START_HEADING [rad] around +x.
START_HEADING = math.pi / 4


def wide_region(map: Map) -> Box:
    sr = map.start_region
    w, h = map.arena_size
    r = map.robot.radius + START_MARGIN
    return Box(
        max(sr.xmin - WIDE_MARGIN, r),
        min(sr.xmax + WIDE_MARGIN, w - r),
        max(sr.ymin - WIDE_MARGIN, r),
        min(sr.ymax + WIDE_MARGIN, h - r),
    )


def sample_starts(map: Map, n: int, region: str = "demo", seed: int = 0) -> np.ndarray:
    """``n`` start poses (n, 3) drawn with ``np.random.default_rng(seed)``.

    Raises
    ------
    ValueError
        For an unknown region, or when rejection sampling finds too few free starts.
    """
    if region not in REGIONS:
        raise ValueError(f"unknown start region {region!r}; choose from {', '.join(REGIONS)}")
    n = int(n)
    if n < 1:
        raise ValueError(f"number of starts must be at least 1, got {n}")
    rng = np.random.default_rng(seed)
    sr = map.start_region
    margin = map.robot.radius + START_MARGIN
    box = sr if region == "demo" else wide_region(map)
    out = np.empty((0, 2))
    for _ in range(100):
        cand = np.column_stack([rng.uniform(box.xmin, box.xmax, 4 * n), rng.uniform(box.ymin, box.ymax, 4 * n)])
        keep = map.is_free(cand, margin)
        if region == "wide":
            keep &= ~sr.contains(cand)
        out = np.vstack([out, cand[keep]])
        if len(out) >= n:
            break
    if len(out) < n:
        raise ValueError(f"map {map.name!r}: found only {len(out)} free starts in the {region} region")
    heading = rng.uniform(-START_HEADING, START_HEADING, n)
    return np.column_stack([out[:n], heading])


def condition_settings(condition: str) -> dict:
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; choose from {', '.join(CONDITIONS)}")
    noisy = "noise" in condition
    return dict(
        moving_obstacle="moving" in condition,
        odometry_noise=NOISE["odometry"] if noisy else 0.0,
        depth_noise=NOISE["depth"] if noisy else 0.0,
    )


def noise_seeds(seed: int, indices) -> list[int]:
    """The sensor-noise seeds of rollouts ``indices`` (ints) of a condition: the streams ``(seed, i)``, children
    ``i`` of one seed sequence, so a rollout's noise does not depend on which others run with it."""
    root = np.random.SeedSequence([int(seed), 0x5EED])
    return [
        int(np.random.SeedSequence(root.entropy, spawn_key=(int(i),)).generate_state(1)[0]) for i in np.ravel(indices)
    ]
