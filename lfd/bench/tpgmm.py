"""``python -m lfd bench tpgmm``: what a task-parameterised model costs on a new layout, against plain GMR.

For a new layout the TP-GMM multiplies its frames' Gaussians once (:meth:`TaskParameterizedMixture.mixture_for`)
into a plain mixture of the same size as a world-frame GMM's; from there the GMR precomputation, the policies'
construction and every control step are the plain ones. The rows measure, in one run:

- the product for a new layout, and the GMR precomputation on it, against the plain GMR precomputation of a
  world-frame mixture of the same K (the peer);
- building the state- and time-driven policies for the layout, TP-GMM product included, against building them
  on the plain mixture;
- one state-driven and one time-driven policy step on the product, against the same step on the plain mixture.

The models are task 2's family (frames world, goal, box0, box0_lo, box1, box1_hi) with components strung along a
path from the start region to the goal, K = 8 and 12, columns t, x, y, vx, vy; the layouts are drawn from the
family.
"""

from __future__ import annotations

import numpy as np

from lfd.bench.control import time_per_call
from lfd.models.gmr import GMR
from lfd.models.tpgmm import TaskParameterizedMixture, as_frame
from lfd.policies.registry import make_policy
from lfd.studies.new_layouts import LAYOUT_SETTINGS
from lfd.world.families import layout_frames, load_family

COLUMNS = ("t", "x", "y", "vx", "vy")
FRAMES = ("world", "goal", "box0", "box0_lo", "box1", "box1_hi")


def synthetic_tp_model(layout_map, n_components: int, seed: int = 0, duration: float = 25.0):
    """A TaskParameterizedMixture over :data:`COLUMNS` and :data:`FRAMES` whose components, carried into
    ``layout_map``, lie along a path from its start region to its goal."""

    rng = np.random.default_rng(seed)
    frames = layout_frames(layout_map)
    start, goal = layout_map.start_region.center, np.asarray(layout_map.goal, dtype=float)
    s = (np.arange(n_components) + 0.5) / n_components
    world_xy = start + np.outer(s, goal - start)
    vel = np.tile((goal - start) / duration, (n_components, 1))
    d = len(COLUMNS)
    means = np.empty((n_components, len(FRAMES), d))
    covs = np.empty((n_components, len(FRAMES), d, d))
    scales = np.array([duration / n_components / 3, 0.2, 0.2, 0.05, 0.05])
    for j, name in enumerate(FRAMES):
        origin, rot = as_frame(frames[name])
        local = (world_xy + rng.normal(0, 0.1, world_xy.shape) - origin) @ rot
        means[:, j] = np.column_stack([s * duration, local, vel @ rot])
        for k in range(n_components):
            a = rng.normal(size=(d, d)) * 0.3
            covs[k, j] = np.diag(scales) @ (a @ a.T + np.eye(d)) @ np.diag(scales)
        covs[:, j, 0, :] = covs[:, 0, 0, :] if j else covs[:, j, 0, :]  # one time marginal, as EM fits it
        covs[:, j, :, 0] = covs[:, j, 0, :]
    means[:, :, 0] = means[:, :1, 0]
    return TaskParameterizedMixture(
        np.full(n_components, 1.0 / n_components), means, covs, COLUMNS, FRAMES, info={"duration": duration}
    )


def run(quick: bool = False) -> list[dict]:
    """Rows ``what``, ``K``, ``us`` [µs per call] and ``vs_plain`` (TP over the plain peer in the same run)."""

    n, repeats = (20, 3) if quick else (100, 5)
    n_steps = 200 if quick else 2000
    layouts, _ = load_family("task2_family").draw(4, seed=0)
    m = layouts[0].map
    rows = []
    for k in (8, 12):
        model = synthetic_tp_model(m, k)
        plain = model.mixture_for(layout_frames(layouts[1].map))  # a world-frame mixture of the same size
        frame_sets = [layout_frames(l.map) for l in layouts]

        def product(i):
            model.mixture_for(frame_sets[i % len(frame_sets)])

        def product_and_gmr(i):
            GMR(model.mixture_for(frame_sets[i % len(frame_sets)]), "t", ("position", "velocity"))

        def plain_gmr(i):
            GMR(plain, "t", ("position", "velocity"))

        measured = {}
        for name, fn in (
            ("product for a new layout", product),
            ("product + time-GMR precompute", product_and_gmr),
            ("time-GMR precompute, plain (peer)", plain_gmr),
        ):
            fn(0)
            measured[name] = time_per_call(fn, n, repeats)
        for name, kind in (("state-driven policy", "state"), ("time-driven policy", "time")):

            def build_tp(i, kind=kind):
                return make_policy(kind, model.mixture_for(frame_sets[i % len(frame_sets)]), m, LAYOUT_SETTINGS[kind])

            def build_plain(i, kind=kind):
                return make_policy(kind, plain, m, LAYOUT_SETTINGS[kind])

            measured[f"build {name}, TP"] = time_per_call(build_tp, n, repeats)
            measured[f"build {name}, plain (peer)"] = time_per_call(build_plain, n, repeats)
            rng = np.random.default_rng(k)
            s = rng.uniform(0, 1, n_steps)
            xy = m.start_region.center + np.outer(s, np.asarray(m.goal) - m.start_region.center)
            odo = np.column_stack([xy, rng.uniform(-np.pi, np.pi, n_steps), np.zeros(n_steps), np.zeros(n_steps)])
            t_query = s * model.info["duration"]
            for label, policy in (("TP", build_tp(0)), ("plain (peer)", build_plain(0))):

                def step(i, policy=policy):
                    policy.command(t_query[i], odo[i], 1.0, 0.0)

                step(0)
                measured[f"{name} step, {label}"] = time_per_call(step, n_steps, repeats)
        peers = {
            "product for a new layout": "time-GMR precompute, plain (peer)",
            "product + time-GMR precompute": "time-GMR precompute, plain (peer)",
        }
        for name, sec in measured.items():
            peer = peers.get(name) or (name.replace(", TP", ", plain (peer)") if name.endswith(", TP") else None)
            rows.append({"what": name, "K": k, "us": sec * 1e6, "vs_plain": sec / measured[peer] if peer else None})
    return rows


def format_table(rows: list[dict]) -> str:
    """A plain-text table of :func:`run`'s rows."""
    lines = [f"{'what':42s} {'K':>3s} {'µs/call':>10s} {'× plain':>8s}"]
    for r in rows:
        ratio = f"{r['vs_plain']:.2f}" if r["vs_plain"] is not None else ""
        lines.append(f"{r['what']:42s} {r['K']:>3d} {r['us']:10.1f} {ratio:>8s}")
    lines.append("the product is made once per layout; a control step on it is a plain GMR step (× plain ≈ 1)")
    return "\n".join(lines)
