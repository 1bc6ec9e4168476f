"""Helpers shared by tests in several folders: a constant policy, task 1 as a ROS map, a tiny map family,
curved demonstrations for the stable systems, a hand-built mixture and a small stable system with units, and a
user's own demonstrations: S-curve strokes as CSV files of t [s], x [mm], y [mm]."""

from pathlib import Path

import numpy as np
import yaml

from lfd.models.mixture import Mixture
from lfd.models.stable import StableDS
from lfd.policies.base import Policy
from lfd.world.maps import load_map


class Constant(Policy):
    """A policy that always sends the same command (for plumbing tests)."""

    def __init__(self, v=0.0, w=0.0):
        self.v, self.w = v, w
        self.reset()

    def commands(self, observation):
        n = observation.n
        return np.full(n, float(self.v)), np.full(n, float(self.w))


RES = 0.05


def write_pgm(path, occupied, *, ascii=False, negate=False):
    """Write an occupancy grid (row 0 at the bottom) as map_server writes it: occupied 0, free 254, top row first."""
    img = np.where(occupied, 0, 254).astype(np.uint8)[::-1]
    if negate:
        img = 255 - img
    h, w = img.shape
    if ascii:
        path.write_text(f"P2\n# lfd test\n{w} {h}\n255\n" + "\n".join(" ".join(map(str, r)) for r in img) + "\n")
    else:
        path.write_bytes(b"P5\n# lfd test\n%d %d\n255\n" % (w, h) + img.tobytes())
    return path


def task1_ros_map(tmp_path, **fields):
    """task1's geometry as a SLAM map would have it: a one-cell wall border, origin at its outer corner."""
    occupied, _ = load_map("task1").occupancy_grid(RES)
    write_pgm(
        tmp_path / "task1.pgm",
        np.pad(occupied, 1, constant_values=True),
        ascii=fields.pop("ascii", False),
        negate=bool(fields.get("negate", 0)),
    )
    data = {
        "image": "task1.pgm",
        "resolution": RES,
        "origin": [-RES, -RES, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        **fields,
    }
    (tmp_path / "task1_ros.yaml").write_text(yaml.safe_dump(data))
    return tmp_path / "task1_ros.yaml"


def side_file(tmp_path):
    """The side file: task1's goal, start region and robot/sensor/simulation/demonstration sections."""
    with open(load_map("task1").source) as fh:
        task1 = yaml.safe_load(fh)
    side = {k: task1[k] for k in ("goal", "start_region", "robot", "sensor", "simulation", "demonstration")}
    (tmp_path / "side.yaml").write_text(yaml.safe_dump(side))
    return tmp_path / "side.yaml"


TINY = {
    "name": "tiny_family",
    "family": {"seed": 3, "max_draws": 50, "min_passage": 0.6, "same_route": True},
    "arena": {"width": 3.0, "height": 3.0},
    "obstacles": [{"center": [[1.4, 1.6], [1.9, 2.1]], "size": [0.3, [1.9, 2.1]], "yaw": [-0.1, 0.1]}],
    "goal": [[2.4, 2.6], [1.3, 1.7]],
    "start_region": {"xmin": 0.3, "xmax": 0.7, "ymin": 1.3, "ymax": 1.7},
    "simulation": {"time_limit": 15.0},
    "demonstration": {"idle_before": [0.2, 0.3], "idle_after": [2.0, 2.2], "grid_resolution": 0.1},
}


def curved_demos(n_demos=5, n=150, seed=0, d=2):
    """Demonstrations of a nonlinear system that swings round before it settles: a spiral toward the origin whose
    rotation fades near the target, started from an arc of starts (d > 2: extra axes decay linearly)."""
    rng = np.random.default_rng(seed)

    def f(x):
        r2 = np.sum(x[:, :2] ** 2, axis=1, keepdims=True)
        rot = 1.5 * np.exp(-r2 / 8.0) * np.column_stack([-x[:, 1], x[:, 0]])
        out = -0.6 * x
        out[:, :2] += rot
        return out

    starts = np.zeros((n_demos, d))
    ang = np.linspace(0.6, 1.4, n_demos) * np.pi
    starts[:, 0], starts[:, 1] = 3 * np.cos(ang), 3 * np.sin(ang)
    if d > 2:
        starts[:, 2:] = rng.uniform(-1, 1, (n_demos, d - 2))
    dt = 0.05
    X, V = [], []
    x = starts.copy()
    for _ in range(n):
        v = f(x)
        X.append(x.copy())
        V.append(v)
        x = x + dt * v
    X = np.stack(X, 1).reshape(-1, d)
    V = np.stack(V, 1).reshape(-1, d)
    return X + rng.normal(0, 0.01, X.shape), V, starts


def gaussian_mixture(units=True):
    """A hand-built two-component mixture over (t, x, y) [s, mm, mm] on a 2 s time axis, for the model commands
    and figures (``units=False``: a model saved without units)."""
    covariances = np.array(
        [
            [[0.20, 3.0, -1.0], [3.0, 90.0, 10.0], [-1.0, 10.0, 40.0]],
            [[0.15, -2.0, 1.5], [-2.0, 60.0, -8.0], [1.5, -8.0, 50.0]],
        ]
    )
    info = {"duration": 2.0}
    if units:
        info["units"] = {"t": "s", "x": "mm", "y": "mm"}
    return Mixture([0.4, 0.6], [[0.5, 20.0, 5.0], [1.5, 120.0, -30.0]], covariances, ["t", "x", "y"], info)


def small_stable_ds():
    """A StableDS on :func:`curved_demos` (three demos) with ``info_`` naming its columns x, y in mm, and the
    demos' starts."""
    X, V, starts = curved_demos(3, 60)
    model = StableDS(2, max_iter=50).fit(X, V)
    model.info_ = {"columns": ["x", "y"], "units": {"x": "mm", "y": "mm"}}
    return model, starts


#: Rest before and after each stroke [s]: what the idle trim must remove.
REST = 0.5
#: The strokes' size [mm]: length along x and the sine's amplitude in y (times 1 + 0.05 k for stroke k).
STROKE_LENGTH, STROKE_AMPLITUDE = 300.0, 80.0


def stroke(k: int, rng, unit_scale: float = 1.0):
    """Demo ``k``: an S-curve over 300 mm in 3 + 0.2 k s at 100 Hz, with REST s at rest at both ends and 0.5 mm
    of position noise; ``unit_scale`` 1e-3 gives it in metres. Returns (t, x, y, motion duration)."""
    T = 3.0 + 0.2 * k
    t = np.arange(0.0, T + 2 * REST, 0.01)
    s = np.clip((t - REST) / T, 0.0, 1.0)
    s = 3 * s**2 - 2 * s**3
    x = STROKE_LENGTH * s + rng.normal(0.0, 0.5, len(t))
    y = STROKE_AMPLITUDE * np.sin(2 * np.pi * s) * (1 + 0.05 * k) + rng.normal(0.0, 0.5, len(t))
    return t, x * unit_scale, y * unit_scale, T


def stroke_curve(n_demos: int = 5, n: int = 20001) -> np.ndarray:
    """The noise-free curve under :func:`write_strokes`' ``n_demos`` strokes, (n, 2) [mm]: their S with the
    mean of their amplitudes, densely sampled (for distances to it)."""
    s = np.linspace(0.0, 1.0, n)
    amplitude = STROKE_AMPLITUDE * np.mean(1 + 0.05 * np.arange(n_demos))
    return np.column_stack([STROKE_LENGTH * s, amplitude * np.sin(2 * np.pi * s)])


def write_strokes(folder: Path, n: int = 5) -> list[Path]:
    """``n`` strokes (:func:`stroke`, seed 0) as ``stroke{k}.csv`` in ``folder``, header ``t [s],x [mm],y [mm]``."""
    rng = np.random.default_rng(0)
    paths = []
    for k in range(n):
        t, x, y, _ = stroke(k, rng)
        path = Path(folder) / f"stroke{k}.csv"
        np.savetxt(path, np.column_stack([t, x, y]), delimiter=",", header="t [s],x [mm],y [mm]", comments="")
        paths.append(path)
    return paths
