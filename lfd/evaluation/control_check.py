"""The paper's §5.2 check: controls computed along a recorded demonstration against the recorded ones."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lfd import metrics
from lfd.data.preprocess import default_window, filter_demo, idle_window
from lfd.models.gmr import GMR
from lfd.policies.base import mixture_duration, output_slices
from lfd.policies.unicycle import fuse, imitation_terms, integrate_unicycle, unicycle_command

# ---------------------------------------------------------------------------------------------------------------
# The paper's check (§5.2, Figs. 11-12)


def reference_check(
    demo,
    mixture,
    goal,
    *,
    command_rate: float = 20.0,
    horizon: float = 1.0,
    variables: Sequence[str] = ("position", "velocity", "goal_delta"),
    v_max: float = 0.7,
    omega_max: float = np.pi,
    k_heading: float = 4.0,
) -> tuple[dict, dict]:
    """Controls computed for one demonstration, compared with the ones it recorded (paper §5.2).

    The demonstration (its moving part, :func:`lfd.data.preprocess.idle_window`) is the desired trajectory: at every
    command period the law fuses its position, velocity and goal delta a horizon ahead, weighted by the GMR
    precisions of the mixture at the matching time of the mixture's axis (the demo's time scaled by
    ``T_mixture / T_demo``, velocity covariances scaled to match), and maps the result to (v, ω) for a unicycle
    that starts at the demo's first moving pose and integrates the commands exactly. The command-rate sequence
    is aligned with the sensor-rate recording by DTW, one channel at a time.

    When the demonstration is one the mixture was fitted to (notebook 05's, as in the paper), this is a
    consistency check: the law reproduces its training data. How it generalises is the closed loop from new
    starts (:mod:`lfd.evaluation.rollout`).

    Parameters
    ----------
    demo : lfd.data.Demonstration
        A raw recorded demonstration with the channels t, x, y, theta, v, omega (the paper uses the second one).
        A demonstration of positions x, y only (a user's recording, any length unit) is compared with the
        controls its own path implies instead: it is smoothed (savgol, the default window), its idle ends trimmed
        on the positions, and v = |ṗ| [unit/s], θ = atan2(ẏ, ẋ), ω = dθ/dt [rad/s]; ``arrays["controls"]`` says
        which (``"recorded"`` or ``"from the path"``) and ``arrays["units"]`` the units of v, ω and x, y.
    mixture : lfd.models.mixture.Mixture
        The model, over ``t`` and ``variables``.
    goal : array-like (2,)
        Goal [m].

    Returns
    -------
    metrics : dict
        ``dtw_v``, ``dtw_omega`` (DTW distance per aligned pair, m/s and rad/s), ``dtw_v_total``,
        ``dtw_omega_total``, ``corr_v``, ``corr_omega`` (Pearson correlation after alignment),
        ``path_rmse`` (integrated path vs the demo's, time-matched [m]), ``path_shape_rmse`` (arc-length
        matched [m]), ``final_error`` [m], ``n_computed``, ``n_recorded``.
    arrays : dict
        ``t_cmd`` (n,), ``v_cmd``, ``omega_cmd``, ``t_rec`` (m,), ``v_rec``, ``omega_rec``, ``path_v`` and
        ``path_omega`` (L, 2) DTW index pairs (computed, recorded), ``poses`` (n+1, 3) integrated, ``reference``
        (m, 2) the demo's positions.
    """

    goal = np.asarray(goal, dtype=float)
    recorded = {"theta", "v", "omega"} <= set(demo.names)
    if recorded:
        t0, t1 = idle_window(demo)
    else:
        # Positions only: smoothed first, since their differences are what the trim and the controls read.
        demo = filter_demo(demo, "savgol", window=default_window([demo.duration]))
        t0, t1 = idle_window(demo, source="position")
    t = demo["t"]
    moving = (t >= t0) & (t <= t1)
    t_rec = t[moving] - t0
    ref_xy = np.column_stack([demo["x"], demo["y"]])[moving]
    T_demo = float(t_rec[-1])
    if T_demo <= 0:
        raise ValueError("the reference demonstration never moves")
    ref_vel = np.gradient(ref_xy, t_rec, axis=0)
    if recorded:
        v_rec, w_rec = demo["v"][moving], demo["omega"][moving]
        theta0 = demo["theta"][moving][0]
    else:
        heading = np.unwrap(np.arctan2(ref_vel[:, 1], ref_vel[:, 0]))
        v_rec, w_rec = np.hypot(ref_vel[:, 0], ref_vel[:, 1]), np.gradient(heading, t_rec)
        theta0 = heading[0]
    start = np.array([ref_xy[0, 0], ref_xy[0, 1], theta0])

    gmr_vars = tuple(v for v in ("position", "velocity", "goal_delta") if v in variables)
    gmr = GMR(mixture, ("t",), gmr_vars)
    sl = output_slices(gmr, gmr_vars)
    T_mix = mixture_duration(mixture)
    scale = T_mix / T_demo  # mixture time per demo second
    dt = 1.0 / command_rate
    n = int(round(T_demo * command_rate))
    t_cmd = np.arange(n) * dt

    def ref_at(t, arr):
        t = np.clip(t, 0.0, T_demo)
        return np.array([np.interp(t, t_rec, arr[:, 0]), np.interp(t, t_rec, arr[:, 1])])

    # The weights depend on time only: all of them in one batched GMR query.
    tau = np.clip(np.column_stack([t_cmd + horizon, t_cmd + horizon / 2]) * scale, 0.0, T_mix)
    means_h, covs_h = gmr.predict(tau[:, 0])
    means_m, covs_m = gmr.predict(tau[:, 1])
    pose = start.copy()
    poses = [pose]
    v_cmd = np.empty(n)
    w_cmd = np.empty(n)
    for k, t in enumerate(t_cmd):
        x_t = pose[:2]
        kw = {}
        p_target = ref_at(t + horizon, ref_xy)
        if "position" in sl:
            kw["position"] = (p_target, covs_h[k, sl["position"], sl["position"]])
        if "velocity" in sl:
            # Velocities on the mixture's axis are (demo velocity) / scale; their covariance scales by scale².
            kw["velocity"] = (ref_at(t + horizon / 2, ref_vel), covs_m[k, sl["velocity"], sl["velocity"]] * scale**2)
        if "goal_delta" in sl:
            kw["goal_delta"] = (goal - p_target, covs_h[k, sl["goal_delta"], sl["goal_delta"]])
            kw["goal"] = goal
        x_star, _ = fuse(imitation_terms(x_t, horizon, **kw))
        u = (x_star - x_t) / horizon
        v_cmd[k], w_cmd[k] = unicycle_command(u, pose[2], v_max=v_max, omega_max=omega_max, k_heading=k_heading)
        pose = integrate_unicycle(pose, v_cmd[k : k + 1], w_cmd[k : k + 1], dt)[-1]
        poses.append(pose)
    poses = np.array(poses)

    d_v, path_v = metrics.dtw(v_cmd, v_rec)
    d_w, path_w = metrics.dtw(w_cmd, w_rec)
    t_pose = np.arange(n + 1) * dt
    ref_now = np.column_stack([np.interp(np.minimum(t_pose, T_demo), t_rec, ref_xy[:, i]) for i in range(2)])
    out = {
        "dtw_v": d_v / len(path_v),
        "dtw_omega": d_w / len(path_w),
        "dtw_v_total": d_v,
        "dtw_omega_total": d_w,
        "corr_v": float(metrics.aligned_correlation(v_cmd, v_rec, path_v)[0]),
        "corr_omega": float(metrics.aligned_correlation(w_cmd, w_rec, path_w)[0]),
        "path_rmse": metrics.rmse(poses[:, :2], ref_now),
        "path_shape_rmse": metrics.path_rmse(poses[:, :2], ref_xy),
        "final_error": float(np.hypot(*(poses[-1, :2] - ref_xy[-1]))),
        "n_computed": int(n),
        "n_recorded": int(len(t_rec)),
        "duration": T_demo,
    }
    arrays = {
        "t_cmd": t_cmd,
        "v_cmd": v_cmd,
        "omega_cmd": w_cmd,
        "t_rec": t_rec,
        "v_rec": v_rec,
        "omega_rec": w_rec,
        "path_v": path_v,
        "path_omega": path_w,
        "poses": poses,
        "reference": ref_xy,
        "controls": "recorded" if recorded else "from the path",
        "units": {"x": demo.unit("x"), "v": demo.unit("v") if recorded else f"{demo.unit('x')}/s", "omega": "rad/s"},
    }
    return out, arrays
