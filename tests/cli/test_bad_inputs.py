"""Bad input, as a careful user would try it: every CLI command, the map files and the sweep files.

Each probe must give one line on stderr, ``lfd <command>: error: ...``, naming the option, file or field (and the
allowed values where there are any), exit code 2, no traceback, and leave nothing half-written. The probes run
in-process (``lfd.cli.main.main``) so the whole table takes seconds; a handful at the end check the real exit
code, the absence of a traceback and ``--debug`` through a subprocess. Sweep files go through ``load_sweep``
(validation only: nothing is executed).
"""

from __future__ import annotations

import errno
import io
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from synthetic import commands_of, samples_of

from lfd import io as lfd_io
from lfd.cli.main import main
from lfd.data import RawDemos
from lfd.world.maps import PARAMS_DIR

pytestmark = pytest.mark.usefixtures("lfd_kernel")  # lfd sweep checks the kernel before writing anything

ROOT = Path(__file__).resolve().parents[2]
#: The bad demos files are written in the layout of earlier versions (lfd.demos/1), which still loads with its checks.
DEMOS_SCHEMA = "lfd.demos/1"


# --------------------------------------------------------------------------------------------- files to probe with
def _base_map() -> dict:
    return yaml.safe_load((PARAMS_DIR / "task1.yaml").read_text())


def _good_demo_arrays(demos) -> dict:
    arrays = {}
    for i, d in enumerate(demos):
        arrays[f"samples_{i}"] = samples_of(d)
        arrays[f"commands_{i}"] = commands_of(d)
    arrays["starts"] = np.array([d.meta["start"] for d in demos])
    arrays["seeds"] = np.arange(len(demos))
    arrays["map_names"] = np.array(["task1"] * len(demos))
    return arrays


def _npz(path: Path, schema, arrays: dict, meta=None) -> None:
    """An .npz written by hand, so that it can hold what atomic_write_npz would refuse."""
    payload = dict(arrays)
    if schema is not None:
        payload["__schema__"] = schema if isinstance(schema, np.ndarray) else np.array(schema)
    if meta is not None:
        payload["__meta__"] = meta if isinstance(meta, np.ndarray) else np.array(meta)
    buf = io.BytesIO()
    np.savez_compressed(buf, **payload)
    path.write_bytes(buf.getvalue())


def _demo_variant(change):
    """A demos file whose arrays (a copy of a good file's) ``change(arrays)`` modifies."""

    def build(path: Path, ctx) -> None:
        arrays = _good_demo_arrays(ctx.demos)
        change(arrays)
        _npz(path, DEMOS_SCHEMA, arrays, json.dumps({}))

    return build


def _set(key, value):
    def change(a):
        a[key] = value

    return change


def _setitem(key, index, value):
    def change(a):
        a[key] = a[key].astype(float) if a[key].dtype.kind in "iu" else a[key]
        a[key][index] = value

    return change


def _drop(key):
    return lambda a: a.pop(key)


def _mixture_variant(weights=None, means=None, covariances=None, columns=None, info=None):
    def build(path: Path, ctx) -> None:
        mix = ctx.model
        arrays = {
            "weights": mix.weights if weights is None else weights(mix),
            "means": mix.means if means is None else means(mix),
            "covariances": mix.covariances if covariances is None else covariances(mix),
            "columns": np.array(mix.columns if columns is None else columns(mix)),
        }
        _npz(path, "lfd.mixture/1", arrays, json.dumps({"info": mix.info if info is None else info(mix)}))

    return build


def _corrupt_bytes(path: Path, ctx) -> None:
    data = bytearray(ctx.demos_path.read_bytes())
    for i in range(len(data) // 3, 2 * len(data) // 3, 7):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


def _truncated(path: Path, ctx) -> None:
    data = ctx.demos_path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _pickled(path: Path, ctx) -> None:
    np.savez(path, __schema__=np.array(DEMOS_SCHEMA), starts=np.array([{"evil": 1}], dtype=object))


def _zip_of_text(path: Path, ctx) -> None:
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("readme.txt", "not an array")


def _never_moving(path: Path, ctx) -> None:
    arrays = _good_demo_arrays(ctx.demos)
    for i in range(len(ctx.demos)):
        arrays[f"samples_{i}"][:, 4:6] = 0.0  # v, omega zero: the robot never moves
        arrays[f"samples_{i}"][:, 1:3] = arrays[f"samples_{i}"][0, 1:3]
    _npz(path, DEMOS_SCHEMA, arrays, json.dumps({}))


FILES = {
    # demos files
    "empty": lambda p, c: p.write_bytes(b""),
    "text": lambda p, c: p.write_text("x, y\n1, 2\n"),
    "corrupt": _corrupt_bytes,
    "truncated": _truncated,
    "pickled": _pickled,
    "zip_of_text": _zip_of_text,
    "no_schema": lambda p, c: _npz(p, None, _good_demo_arrays(c.demos), "{}"),
    "numeric_schema": lambda p, c: _npz(p, np.array([1.0, 2.0]), _good_demo_arrays(c.demos), "{}"),
    "meta_list": lambda p, c: _npz(p, DEMOS_SCHEMA, _good_demo_arrays(c.demos), "[1, 2]"),
    "meta_number_array": lambda p, c: _npz(p, DEMOS_SCHEMA, _good_demo_arrays(c.demos), np.arange(3.0)),
    "meta_bad_json": lambda p, c: _npz(p, DEMOS_SCHEMA, _good_demo_arrays(c.demos), "{'task': "),
    "meta_deep_json": lambda p, c: _npz(p, DEMOS_SCHEMA, _good_demo_arrays(c.demos), "[" * 100000),
    "demo_info_not_list": lambda p, c: _npz(p, DEMOS_SCHEMA, _good_demo_arrays(c.demos), '{"demo_info": 3}'),
    "nan_sample": _demo_variant(_setitem("samples_0", (5, 6), np.nan)),
    "inf_sample": _demo_variant(_setitem("samples_1", (2, 1), np.inf)),
    "huge_sample": _demo_variant(_setitem("samples_0", (3, 2), 1e300)),
    "huge_time": _demo_variant(_setitem("samples_0", (-1, 0), 1e12)),
    "nan_command": _demo_variant(_setitem("commands_0", (1, 1), np.nan)),
    "narrow_samples": _demo_variant(lambda a: a.update(samples_0=a["samples_0"][:, :4])),
    "one_sample": _demo_variant(lambda a: a.update(samples_0=a["samples_0"][:1])),
    "time_backwards": _demo_variant(lambda a: a.update(samples_0=a["samples_0"][::-1].copy())),
    "no_commands": _demo_variant(lambda a: a.update(commands_0=np.zeros((0, 3)))),
    "text_samples": _demo_variant(lambda a: a.update(samples_0=a["samples_0"].astype(str))),
    "missing_starts": _demo_variant(_drop("starts")),
    "missing_samples": _demo_variant(_drop("samples_1")),
    "float_seeds": _demo_variant(lambda a: a.update(seeds=a["seeds"] + 0.5)),
    "numeric_names": _demo_variant(lambda a: a.update(map_names=np.arange(len(a["seeds"])))),
    "nan_start": _demo_variant(_setitem("starts", (0, 0), np.nan)),
    "count_mismatch": _demo_variant(lambda a: a.update(seeds=a["seeds"][:-1])),
    "no_demos": _demo_variant(
        lambda a: a.update(starts=np.zeros((0, 3)), seeds=np.zeros(0, int), map_names=np.array([], dtype=str))
    ),
    "never_moving": _never_moving,
    "one_demo": lambda p, c: RawDemos(c.demos[:1]).save(p),
    # model files
    "weights_sum": _mixture_variant(weights=lambda m: m.weights * 2),
    "negative_weight": _mixture_variant(weights=lambda m: np.r_[-m.weights[:1], m.weights[1:] + 2 * m.weights[:1]]),
    "nan_means": _mixture_variant(means=lambda m: np.where(np.eye(*m.means.shape) > 0, np.nan, m.means)),
    "huge_means": _mixture_variant(means=lambda m: m.means + 1e12),
    "not_pd": _mixture_variant(covariances=lambda m: -m.covariances),
    "asymmetric": _mixture_variant(covariances=lambda m: m.covariances + np.triu(np.ones(m.covariances.shape[1:]), 1)),
    "columns_short": _mixture_variant(columns=lambda m: list(m.columns[:-1])),
    "no_time_column": _mixture_variant(
        columns=lambda m: ["q"] + list(m.columns[1:]),
        info=lambda m: {k: v for k, v in m.info.items() if k != "duration"},
    ),
    "info_list": _mixture_variant(info=lambda m: [1, 2]),
    "huge_duration": _mixture_variant(info=lambda m: {**m.info, "duration": 1e12}),
    "negative_duration": _mixture_variant(info=lambda m: {**m.info, "duration": -5.0}),
    "text_duration": _mixture_variant(info=lambda m: {**m.info, "duration": "long"}),
    "map_names_text": _mixture_variant(info=lambda m: {**m.info, "map_names": "task1"}),
    "task2_model": _mixture_variant(info=lambda m: {**m.info, "map_names": ["task2"]}),
    "empty_info_model": _mixture_variant(info=lambda m: {}),
}


def _map_file(change):
    def build(path: Path, ctx) -> None:
        data = _base_map()
        change(data)
        path.write_text(yaml.safe_dump(data))

    return build


def _sub(section, **values):
    def change(d):
        d.setdefault(section, {}).update(values)

    return change


MAPS = {
    "unknown_key": (_map_file(lambda d: d.update(colour="red")), ["'colour'", "unknown key"]),
    "unknown_robot_key": (_map_file(_sub("robot", wheel_count=3)), ["'robot.wheel_count'"]),
    "no_goal": (_map_file(lambda d: d.pop("goal")), ["'goal'", "missing"]),
    "no_arena_width": (_map_file(lambda d: d["arena"].pop("width")), ["'arena.width'", "missing"]),
    "negative_width": (_map_file(_sub("arena", width=-6.0)), ["'arena.width'", "positive"]),
    "zero_height": (_map_file(_sub("arena", height=0)), ["'arena.height'", "positive"]),
    "text_width": (_map_file(_sub("arena", width="six")), ["'arena.width'", "number"]),
    "inf_width": (_map_file(_sub("arena", width=float("inf"))), ["'arena.width'", "finite"]),
    "arena_list": (_map_file(lambda d: d.update(arena=[6, 6])), ["'arena'", "mapping"]),
    "negative_radius": (_map_file(_sub("robot", radius=-0.1)), ["'robot.radius'"]),
    "zero_vmax": (_map_file(_sub("robot", v_max=0)), ["'robot.v_max'"]),
    "wide_wheels": (_map_file(_sub("robot", wheel_separation=0.5)), ["'robot.wheel_separation'"]),
    # physical bounds: a slip of units or of a decimal point, not a robot
    "vmax_huge": (
        _map_file(_sub("robot", v_max=1e9)),
        [
            "field 'robot.v_max': 1000000000.0 is above the limit of 5 m/s (allowed: (0, 5] m/s: a ground robot's "
            "top speed, at most 5 m/s)"
        ],
    ),
    "radius_huge": (
        _map_file(_sub("robot", radius=2.5)),
        [
            "field 'robot.radius': 2.5 is above the limit of 1 m (allowed: (0, 1] m: a mobile base of at most 1 m "
            "radius)"
        ],
    ),
    "omega_huge": (_map_file(_sub("robot", omega_max=100.0)), ["'robot.omega_max': 100.0", "rad/s"]),
    "mass_huge": (_map_file(_sub("robot", mass=6000.0)), ["'robot.mass': 6000.0 is above the limit of 1000 kg"]),
    "wheel_radius_mm": (_map_file(_sub("robot", wheel_radius=35.0)), ["'robot.wheel_radius': 35.0", "(0, 0.5] m"]),
    "range_max_huge": (
        _map_file(_sub("sensor", range_max=4000.0)),
        ["'sensor.range_max': 4000.0 is above the limit of 100 m (allowed: (0, 100] m"],
    ),
    "range_min_huge": (_map_file(_sub("sensor", range_min=450.0)), ["'sensor.range_min': 450.0", "[0, 100] m"]),
    "sensor_height_huge": (_map_file(_sub("sensor", height=30.0)), ["'sensor.height': 30.0", "(0, 2] m"]),
    "grid_coarse": (
        _map_file(_sub("demonstration", grid_resolution=10)),
        [
            "field 'demonstration.grid_resolution': 10 m cells are coarser than the robot radius 0.177 m: the "
            "demonstrator's planner inflates the obstacles by the radius and a cell, and would find no way "
            "(allowed: (0, 0.177] m)"
        ],
    ),
    "box_inverted": (_map_file(lambda d: d["obstacles"][0].update(xmax=2.9)), ["'obstacles[0].xmax'"]),
    "box_text": (_map_file(lambda d: d["obstacles"][0].update(xmin="a")), ["'obstacles[0].xmin'"]),
    "box_missing_side": (_map_file(lambda d: d["obstacles"][0].pop("ymax")), ["'obstacles[0].ymax'"]),
    "box_zero_height": (_map_file(lambda d: d["obstacles"][0].update(height=0)), ["'obstacles[0].height'"]),
    "box_outside": (
        _map_file(lambda d: d["obstacles"].append({"xmin": 7, "xmax": 8, "ymin": 1, "ymax": 2})),
        ["'obstacles[1]'", "outside"],
    ),
    "box_unknown_key": (_map_file(lambda d: d["obstacles"][0].update(colour=1)), ["'obstacles[0].colour'"]),
    "obstacles_mapping": (_map_file(lambda d: d.update(obstacles={"a": 1})), ["'obstacles'", "list"]),
    "goal_in_box": (_map_file(lambda d: d.update(goal=[3.2, 3.0])), ["'goal'", "obstacle"]),
    "goal_outside": (_map_file(lambda d: d.update(goal=[7.0, 3.0])), ["'goal'", "outside"]),
    "goal_three": (_map_file(lambda d: d["goal"].append(1.0)), ["'goal'", "list of 2"]),
    "goal_text": (_map_file(lambda d: d.update(goal="east")), ["'goal'", "list of 2"]),
    "goal_nan": (_map_file(lambda d: d.update(goal=[float("nan"), 3.0])), ["'goal[0]'", "finite"]),
    "start_in_box": (
        _map_file(lambda d: d.update(start_region={"xmin": 2.5, "xmax": 3.2, "ymin": 2.0, "ymax": 4.0})),
        ["'start_region'", "overlaps"],
    ),
    "start_outside": (
        _map_file(lambda d: d.update(start_region={"xmin": -1.0, "xmax": 1.0, "ymin": 2.0, "ymax": 4.0})),
        ["'start_region'", "inside"],
    ),
    "start_missing": (_map_file(lambda d: d.pop("start_region")), ["'start_region'", "missing"]),
    "range_inverted": (_map_file(_sub("sensor", range_max=0.3)), ["'sensor.range_max'"]),
    "fov_huge": (_map_file(_sub("sensor", fov=7.0)), ["'sensor.fov'", "2*pi"]),
    "rays_fraction": (_map_file(_sub("sensor", n_rays=10.5)), ["'sensor.n_rays'", "whole"]),
    "rays_zero": (_map_file(_sub("sensor", n_rays=0)), ["'sensor.n_rays'", "positive"]),
    "rays_huge": (_map_file(_sub("sensor", n_rays=10_000_000)), ["'sensor.n_rays'", "limit of 4096"]),
    "full_circle_text": (_map_file(_sub("sensor", full_circle="yes")), ["'sensor.full_circle'", "true or false"]),
    "sensor_rate_odd": (_map_file(_sub("sensor", rate=3.0)), ["'sensor.rate'", "whole number of time steps"]),
    "command_rate_odd": (_map_file(_sub("simulation", command_rate=30.0)), ["'simulation.command_rate'"]),
    "tiny_time_step": (
        _map_file(_sub("simulation", time_step=1e-6, command_rate=20.0)),
        ["'simulation.time_step'", "limit"],
    ),
    "negative_time_limit": (_map_file(_sub("simulation", time_limit=-1)), ["'simulation.time_limit'"]),
    "unknown_simulation_key": (_map_file(_sub("simulation", gravity=9.8)), ["'simulation.gravity'"]),
    "drive_unknown": (
        _map_file(_sub("simulation", drive="tracks")),
        ["'simulation.drive'", "'velocity', 'wheels'", "'tracks'"],
    ),
    "idle_inverted": (_map_file(_sub("demonstration", idle_before=[3.0, 1.0])), ["'demonstration.idle_before'"]),
    "idle_huge": (_map_file(_sub("demonstration", idle_after=[1.0, 1e9])), ["'demonstration.idle_after[1]'", "limit"]),
    "grid_too_fine": (
        _map_file(_sub("demonstration", grid_resolution=1e-4)),
        ["'demonstration.grid_resolution'", "cells", "limit"],
    ),
    "grid_zero": (_map_file(_sub("demonstration", grid_resolution=0)), ["'demonstration.grid_resolution'"]),
    "huge_arena": (_map_file(_sub("arena", width=1e6, height=1e6)), ["'demonstration.grid_resolution'", "cells"]),
    "negative_noise": (_map_file(_sub("demonstration", odometry_noise=-0.1)), ["'demonstration.odometry_noise'"]),
    "zero_decay": (_map_file(_sub("demonstration", cost_decay=0)), ["'demonstration.cost_decay'"]),
    "parked_on_goal": (
        _map_file(
            lambda d: d.update(
                moving_obstacle={
                    "size": [0.4, 0.4],
                    "start": [5.0, 1.0],
                    "velocity": [0.0, 0.25],
                    "t_start": 0.0,
                    "t_end": 8.0,
                }
            )
        ),
        ["'moving_obstacle'", "parks", "goal"],
    ),
    "moving_leaves_arena": (
        _map_file(_sub("moving_obstacle", velocity=[0.0, 5.0])),
        ["'moving_obstacle.t_end'", "outside"],
    ),
    "moving_starts_outside": (_map_file(_sub("moving_obstacle", start=[9.0, 1.0])), ["'moving_obstacle.start'"]),
    "moving_negative_size": (_map_file(_sub("moving_obstacle", size=[-0.4, 0.4])), ["'moving_obstacle.size'"]),
    "moving_time_inverted": (_map_file(_sub("moving_obstacle", t_start=10.0, t_end=5.0)), ["'moving_obstacle.t_end'"]),
    "moving_velocity_text": (_map_file(_sub("moving_obstacle", velocity="up")), ["'moving_obstacle.velocity'"]),
    "moving_unknown_key": (_map_file(_sub("moving_obstacle", colour="red")), ["'moving_obstacle.colour'"]),
    "name_slash": (_map_file(lambda d: d.update(name="a/b")), ["'name'", "plain name"]),
    "name_empty": (_map_file(lambda d: d.update(name="")), ["'name'"]),
    "duplicate_goal": (
        lambda p, c: p.write_text((PARAMS_DIR / "task1.yaml").read_text() + "goal: [4.0, 3.0]\n"),
        ["duplicate key 'goal'", "first given at line"],
    ),
    "duplicate_nested": (
        lambda p, c: p.write_text(
            (PARAMS_DIR / "task1.yaml").read_text().replace("  width: 6.0 ", "  width: 6.0\n  width: 5.0 ")
        ),
        ["duplicate key 'width'"],
    ),
    "yaml_syntax": (lambda p, c: p.write_text("arena: [1, 2\n"), ["not valid YAML", "line"]),
    "yaml_tab": (lambda p, c: p.write_text("arena:\n\twidth: 6\n"), ["not valid YAML"]),
    "yaml_list": (lambda p, c: p.write_text("- 1\n- 2\n"), ["mapping"]),
    "yaml_empty": (lambda p, c: p.write_text(""), ["mapping"]),
    "yaml_binary": (lambda p, c: p.write_bytes(b"\xff\xfe\x00garbage"), ["not a UTF-8 text file"]),
    "yaml_huge": (lambda p, c: p.write_text("# " + "x" * (2 << 20) + "\n"), ["too large"]),
    "yaml_python_tag": (lambda p, c: p.write_text("arena: !!python/object:os.system {}\n"), ["not valid YAML"]),
}


class Context:
    """Good and bad files made once for the whole table (in a module-wide temporary folder)."""

    def __init__(self, root: Path):
        from synthetic import make_demos

        from lfd import pipeline

        self.root = root
        self.demos = make_demos(1, 4)
        self.demos_path = RawDemos(self.demos).save(root / "demos.npz")
        self.model = pipeline.fit_from_demos(self.demos, 2, n_samples=30).mixture
        self.model_path = self.model.save(root / "model.npz")
        (root / "a_file").write_text("I am a file\n")
        (root / "a_folder").mkdir()
        (root / "empty_sweep").mkdir()
        # a sweep over the fixtures' sleeper (no lfd import): loads in milliseconds
        fixtures = ROOT / "tests" / "notebooks_fixtures"
        (root / "tiny.yaml").write_text(f"notebooks_dir: {fixtures}\nnotebooks: [sleeper]\ngrid: {{seed: [0]}}\n")
        self._made: dict[str, Path] = {}

    def bad(self, name: str) -> Path:
        if name not in self._made:
            path = self.root / f"bad_{name}.npz"
            FILES[name](path, self)
            self._made[name] = path
        return self._made[name]

    def map(self, name: str) -> Path:
        if name not in self._made:
            path = self.root / f"map_{name}.yaml"
            MAPS[name][0](path, self)
            self._made[name] = path
        return self._made[name]

    def fill(self, arg: str, out: Path) -> str:
        fields = {
            "demos": self.demos_path,
            "model": self.model_path,
            "out": out,
            "file": self.root / "a_file",
            "folder": self.root / "a_folder",
            "empty_sweep": self.root / "empty_sweep",
            "long": "n" * 300,
            "smoke": ROOT / "params" / "smoke.yaml",
            "tiny": self.root / "tiny.yaml",
        }
        if arg.startswith("{bad:"):
            return str(self.bad(arg[5:-1]))
        if arg.startswith("{map:"):
            return str(self.map(arg[5:-1]))
        return arg.format(**fields)


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    return Context(tmp_path_factory.mktemp("bad_inputs"))


def assert_one_line_error(capsys, code: int, prefix: str, needles) -> str:
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2, captured.err
    assert len(lines) == 1, captured.err
    line = lines[0]
    assert line.startswith(f"{prefix}: error: "), line
    assert "Traceback" not in captured.err and "Traceback" not in captured.out
    for needle in needles:
        assert needle in line, f"{needle!r} not in {line!r}"
    return line


# --------------------------------------------------------------------------------------------- the CLI table
D = ["demos", "--task", "task1", "--out", "{out}"]
F = ["fit", "--demos", "{demos}", "--out", "{out}/model.npz"]
R = ["rollout", "--task", "task1", "--model", "{model}"]
BIG = str(2**63)

CLI = (
    [
        # ---- lfd demos: options
        ("demos-nothing", ["demos"], ["required", "--task", "--out"]),
        ("demos-no-out", ["demos", "--task", "task1"], ["required", "--out"]),
        ("demos-no-task", ["demos", "--out", "{out}"], ["required", "--task"]),
        ("demos-n-0", D + ["--n", "0"], ["--n", "0 is below the minimum 2", "allowed: a whole number from 2 to 500"]),
        ("demos-n-1", D + ["--n", "1"], ["--n", "below the minimum 2"]),
        ("demos-n-negative", D + ["--n", "-3"], ["--n"]),
        ("demos-n-501", D + ["--n", "501"], ["--n", "501 is above the limit 500"]),
        ("demos-n-million", D + ["--n", "1000000"], ["--n", "above the limit 500"]),
        ("demos-n-text", D + ["--n", "ten"], ["--n", "'ten' is not a whole number"]),
        ("demos-n-fraction", D + ["--n", "1.5"], ["--n", "'1.5' is not a whole number"]),
        ("demos-n-empty", D + ["--n", ""], ["--n", "not a whole number"]),
        ("demos-heldout-negative", D + ["--heldout", "-1"], ["--heldout", "below the minimum 0"]),
        ("demos-heldout-huge", D + ["--heldout", "10000"], ["--heldout", "above the limit 500"]),
        ("demos-heldout-text", D + ["--heldout", "x"], ["--heldout", "not a whole number"]),
        ("demos-seed-negative", D + ["--seed", "-1"], ["--seed", "-1 is below the minimum 0"]),
        ("demos-seed-2**63", D + ["--seed", BIG], ["--seed", "above the limit 9223372036854775807"]),
        ("demos-seed-10**30", D + ["--seed", str(10**30)], ["--seed", "above the limit"]),
        ("demos-seed-text", D + ["--seed", "lucky"], ["--seed", "not a whole number"]),
        ("demos-seed-float", D + ["--seed", "1e3"], ["--seed", "'1e3' is not a whole number"]),
        ("demos-noise-negative", D + ["--odometry-noise", "-0.1"], ["--odometry-noise", "below the minimum 0"]),
        ("demos-noise-nan", D + ["--odometry-noise", "nan"], ["--odometry-noise", "not finite"]),
        ("demos-noise-inf", D + ["--odometry-noise", "inf"], ["--odometry-noise", "not finite"]),
        ("demos-noise-huge", D + ["--odometry-noise", "5"], ["--odometry-noise", "above the limit 1"]),
        ("demos-noise-text", D + ["--odometry-noise", "some"], ["--odometry-noise", "not a number"]),
        ("demos-unknown-option", D + ["--bogus"], ["unrecognized arguments: --bogus"]),
        (
            "demos-task-unknown",
            ["demos", "--task", "nomap", "--out", "{out}"],
            ["--task", "no such map file", "task1, task1_lidar, task2, task2_lidar"],
        ),
        ("demos-task-escape", ["demos", "--task", "../etc/passwd", "--out", "{out}"], ["--task", "plain map name"]),
        ("demos-task-empty", ["demos", "--task", "", "--out", "{out}"], ["--task"]),
        (
            "demos-task-missing-file",
            ["demos", "--task", "/nonexistent/map.yaml", "--out", "{out}"],
            ["/nonexistent/map.yaml", "no such map file"],
        ),
        ("demos-task-folder", ["demos", "--task", "{folder}", "--out", "{out}"], ["--task", "a_folder"]),
        ("demos-task-not-yaml", ["demos", "--task", "{demos}", "--out", "{out}"], ["--task", "demos.npz"]),
        ("demos-out-is-file", ["demos", "--task", "task1", "--out", "{file}"], ["a_file", "is a file"]),
        ("demos-out-under-file", ["demos", "--task", "task1", "--out", "{file}/sub"], ["a_file", "not a folder"]),
        (
            "demos-out-readonly",
            ["demos", "--task", "task1", "--out", "/sys/lfd-demos"],
            ["/sys/lfd-demos", "not permitted"],
        ),
        ("demos-out-proc", ["demos", "--task", "task1", "--out", "/proc/lfd-demos"], ["/proc/lfd-demos"]),
        ("demos-out-name-too-long", ["demos", "--task", "task1", "--out", "{out}/{long}"], ["too long"]),
        # ---- lfd fit: options
        ("fit-nothing", ["fit"], ["required", "--demos", "--out"]),
        ("fit-no-out", ["fit", "--demos", "{demos}"], ["required", "--out"]),
        ("fit-no-demos", ["fit", "--out", "{out}/m.npz"], ["required", "--demos"]),
        ("fit-components-0", F + ["--components", "0"], ["--components", "0 is below the minimum 1", "or 'auto'"]),
        ("fit-components-negative", F + ["--components", "-1"], ["--components", "below the minimum 1"]),
        ("fit-components-65", F + ["--components", "65"], ["--components", "above the limit 64"]),
        ("fit-components-text", F + ["--components", "six"], ["--components", "'six' is not a whole number"]),
        ("fit-components-fraction", F + ["--components", "2.5"], ["--components", "not a whole number"]),
        ("fit-components-AUTO", F + ["--components", "AUTO"], ["--components", "'AUTO'"]),
        ("fit-kmin-0", F + ["--k-min", "0"], ["--k-min", "below the minimum 1"]),
        ("fit-kmin-huge", F + ["--k-min", "65"], ["--k-min", "above the limit 64"]),
        ("fit-kmax-0", F + ["--k-max", "0"], ["--k-max", "below the minimum 1"]),
        ("fit-kmax-huge", F + ["--k-max", "1000"], ["--k-max", "above the limit 64"]),
        (
            "fit-kmin-above-kmax",
            F + ["--k-min", "5", "--k-max", "3"],
            ["--k-min=5, --k-max=3", "k_min must not exceed k_max"],
        ),
        ("fit-folds-1", F + ["--folds", "1"], ["--folds", "below the minimum 2"]),
        ("fit-folds-huge", F + ["--folds", "501"], ["--folds", "above the limit 500"]),
        ("fit-folds-text", F + ["--folds", "all"], ["--folds", "not a whole number"]),
        ("fit-samples-1", F + ["--samples", "1"], ["--samples", "below the minimum 2"]),
        (
            "fit-samples-10M",
            F + ["--samples", "10000000"],
            ["--samples", "10000000 is above the limit 2000", "allowed: a whole number from 2 to 2000"],
        ),
        ("fit-samples-negative", F + ["--samples", "-5"], ["--samples"]),
        ("fit-samples-text", F + ["--samples", "many"], ["--samples", "not a whole number"]),
        ("fit-method", F + ["--method", "aic"], ["--method", "invalid choice: 'aic'", "'cv', 'cv_loglik', 'bic'"]),
        (
            "fit-filter",
            F + ["--filter", "median"],
            ["--filter", "invalid choice: 'median'", "'savgol', 'butter', 'none'"],
        ),
        ("fit-variables-unknown", F + ["--variables", "t", "position", "speed"], ["--variables", "'speed'"]),
        ("fit-variables-no-velocity", F + ["--variables", "t", "position"], ["--variables", "leaves out 'velocity'"]),
        ("fit-variables-twice", F + ["--variables", "t", "t", "position", "velocity"], ["--variables", "twice"]),
        ("fit-seed-negative", F + ["--seed", "-1"], ["--seed", "below the minimum 0"]),
        ("fit-seed-2**64", F + ["--seed", str(2**64)], ["--seed", "above the limit"]),
        ("fit-too-few-rows", F + ["--samples", "2"], ["n_samples=2", "largest K must not exceed"]),
        ("fit-unknown-option", F + ["--kay", "3"], ["unrecognized arguments: --kay 3"]),
        # ---- lfd fit: the demos file
        (
            "fit-demos-missing",
            ["fit", "--demos", "{out}/nothing.npz", "--out", "{out}/m.npz"],
            ["nothing.npz", "no such file"],
        ),
        ("fit-demos-folder", ["fit", "--demos", "{folder}", "--out", "{out}/m.npz"], ["a_folder", "is a folder"]),
        (
            "fit-demos-model",
            ["fit", "--demos", "{model}", "--out", "{out}/m.npz"],
            ["model.npz", "schema is 'lfd.mixture/1', expected 'lfd.raw-demos/1'"],
        ),
    ]
    + [
        (
            f"fit-demos-{name}",
            ["fit", "--demos", f"{{bad:{name}}}", "--out", "{out}/m.npz"],
            [f"bad_{name}.npz"] + needles,
        )
        for name, needles in [
            ("empty", ["not a zip archive"]),
            ("text", ["not a zip archive"]),
            ("corrupt", ["not a readable .npz file"]),
            ("truncated", ["not a readable .npz file"]),
            ("pickled", ["pickled objects, which are never loaded"]),
            ("zip_of_text", ["no schema field"]),
            ("no_schema", ["no schema field"]),
            (
                "numeric_schema",
                [
                    "field __schema__ must hold one text, the schema's name, got a float64 array of shape (2,); "
                    "expected schema 'lfd.raw-demos/1'"
                ],
            ),
            ("meta_list", ["__meta__ must be a JSON object"]),
            ("meta_number_array", ["field __meta__ must hold one JSON text, got a float64 array of shape (3,)"]),
            ("meta_bad_json", ["__meta__ is not valid JSON"]),
            ("meta_deep_json", ["__meta__"]),
            ("demo_info_not_list", ["demo_info must be a list"]),
            ("nan_sample", ["demo 0", "'obstacle_distance' is nan at row 5"]),
            ("inf_sample", ["demo 1", "'x' is inf at row 2"]),
            ("huge_sample", ["demo 0", "'y' is 1e+300", "within ±1e+06"]),
            ("huge_time", ["demo 0", "field 't' is 1000000000000.0"]),
            ("nan_command", ["demo 0", "commands field 'v' is nan"]),
            ("narrow_samples", ["demo 0", "shape (n, 10)"]),
            ("one_sample", ["demo 0", "1 samples, at least 2"]),
            ("time_backwards", ["demo 0", "not strictly increasing"]),
            ("no_commands", ["demo 0", "commands must"]),
            ("text_samples", ["demo 0", "not numeric"]),
            ("missing_starts", ["missing field 'starts'"]),
            ("missing_samples", ["missing field 'samples_1'"]),
            ("float_seeds", ["'seeds' must hold whole numbers"]),
            ("numeric_names", ["'map_names' must hold text"]),
            ("nan_start", ["demo 0", "start must be 3 finite"]),
            ("count_mismatch", ["disagree on the number of demos"]),
            ("no_demos", ["holds no demonstrations"]),
            ("never_moving", ["never moves"]),
            (
                "one_demo",
                [
                    "holds 1 demonstration(s); a fit needs at least 2 (model selection holds demonstrations out; "
                    "allowed: a whole number from 2 to 500)"
                ],
            ),
        ]
    ]
    + [
        # ---- lfd fit: where the model goes
        ("fit-out-folder", ["fit", "--demos", "{demos}", "--out", "{folder}"], ["a_folder", "is a folder"]),
        ("fit-out-under-file", ["fit", "--demos", "{demos}", "--out", "{file}/m.npz"], ["a_file", "not a folder"]),
        (
            "fit-out-readonly",
            ["fit", "--demos", "{demos}", "--out", "/sys/lfd-model.npz"],
            ["/sys", "permission denied"],
        ),
        ("fit-out-name-too-long", ["fit", "--demos", "{demos}", "--out", "{out}/{long}.npz"], ["too long"]),
        # ---- lfd rollout
        ("rollout-nothing", ["rollout"], ["required", "--task", "--model"]),
        ("rollout-no-model", ["rollout", "--task", "task1"], ["required", "--model"]),
        ("rollout-starts-0", R + ["--starts", "0"], ["--starts", "0 is below the minimum 1"]),
        ("rollout-starts-negative", R + ["--starts", "-4"], ["--starts", "below the minimum 1"]),
        ("rollout-starts-1001", R + ["--starts", "1001"], ["--starts", "above the limit 1000"]),
        ("rollout-starts-1e9", R + ["--starts", "1e9"], ["--starts", "'1e9' is not a whole number"]),
        ("rollout-starts-10**9", R + ["--starts", str(10**9)], ["--starts", "above the limit 1000"]),
        ("rollout-starts-text", R + ["--starts", "all"], ["--starts", "not a whole number"]),
        ("rollout-seed-negative", R + ["--seed", "-1"], ["--seed", "below the minimum 0"]),
        ("rollout-seed-10**30", R + ["--seed", str(10**30)], ["--seed", "above the limit"]),
        (
            "rollout-policy",
            R + ["--policy", "fast"],
            ["--policy", "invalid choice: 'fast'", "'time', 'state', 'stable', 'both'"],
        ),
        (
            "rollout-condition",
            R + ["--conditions", "windy"],
            ["--conditions", "invalid choice: 'windy'", "'static', 'moving', 'noise', 'moving+noise'"],
        ),
        ("rollout-conditions-none", R + ["--conditions"], ["--conditions", "expected at least one argument"]),
        ("rollout-region", R + ["--regions", "everywhere"], ["--regions", "invalid choice", "'demo', 'wide'"]),
        ("rollout-obstacles", R + ["--obstacles", "psychic"], ["--obstacles", "invalid choice", "'sensed', 'map'"]),
        (
            "rollout-localisation",
            R + ["--localisation", "gps"],
            ["--localisation", "invalid choice", "'particles', 'dead_reckoning', 'odometry'"],
        ),
        ("rollout-grid-0", R + ["--grid", "0"], ["grid spacing must be between 0.01 m and the arena's size", "0.0"]),
        ("rollout-grid-negative", R + ["--grid", "-1"], ["--grid", "below the minimum 0"]),
        ("rollout-grid-fine", R + ["--grid", "0.001"], ["--grid", "must be 0 (no map) or at least 0.01 m"]),
        ("rollout-grid-text", R + ["--grid", "fine"], ["--grid", "not a number"]),
        ("rollout-grid-huge", R + ["--grid", "0.01", "--headings", "64"], ["starts, above the limit of 4000000"]),
        ("rollout-headings-0", R + ["--grid", "1", "--headings", "0"], ["--headings", "below the minimum 1"]),
        ("rollout-headings-no-grid", R + ["--headings", "4"], ["--headings is an option of --grid only"]),
        ("rollout-scheduler-no-grid", R + ["--scheduler", "tcp://x:1"], ["--scheduler is an option of --grid only"]),
        ("rollout-grid-traces", R + ["--grid", "1", "--traces", "{out}/t.npz"], ["--traces is not an option of"]),
        ("rollout-grid-starts", R + ["--grid", "1", "--starts", "5"], ["--starts is not an option of --grid"]),
        (
            "rollout-grid-localisation",
            R + ["--grid", "1", "--localisation", "odometry"],
            ["--localisation is not an option of --grid"],
        ),
        ("rollout-task-unknown", ["rollout", "--task", "nomap", "--model", "{model}"], ["--task", "no such map file"]),
        (
            "rollout-task-bad-map",
            ["rollout", "--task", "{map:parked_on_goal}", "--model", "{model}"],
            ["--task", "map_parked_on_goal.yaml", "'moving_obstacle'", "parks"],
        ),
        (
            "rollout-model-missing",
            ["rollout", "--task", "task1", "--model", "{out}/none.npz"],
            ["none.npz", "no such file"],
        ),
        ("rollout-model-folder", ["rollout", "--task", "task1", "--model", "{folder}"], ["a_folder", "is a folder"]),
        (
            "rollout-model-is-demos",
            ["rollout", "--task", "task1", "--model", "{demos}"],
            ["demos.npz", "schema is 'lfd.raw-demos/1', expected 'lfd.mixture/1'"],
        ),
        ("rollout-model-corrupt", ["rollout", "--task", "task1", "--model", "{bad:corrupt}"], ["not a readable .npz"]),
        ("rollout-model-text", ["rollout", "--task", "task1", "--model", "{bad:text}"], ["not a zip archive"]),
    ]
    + [
        (
            f"rollout-model-{name}",
            ["rollout", "--task", "task1", "--model", f"{{bad:{name}}}"],
            [f"bad_{name}.npz"] + needles,
        )
        for name, needles in [
            ("weights_sum", ["weights must be non-negative and sum to 1"]),
            ("negative_weight", ["weights must be non-negative"]),
            ("nan_means", ["means hold non-finite values"]),
            ("huge_means", ["means beyond ±1e+06"]),
            ("not_pd", ["not positive definite"]),
            ("asymmetric", ["not symmetric"]),
            ("columns_short", ["columns must be"]),
            ("info_list", ["__meta__.info must be a JSON object"]),
            ("huge_duration", ["info.duration 1000000000000.0", "allowed: a number of seconds"]),
            ("negative_duration", ["info.duration -5.0"]),
            ("text_duration", ["info.duration 'long'"]),
            ("map_names_text", ["info.map_names must be a list"]),
            ("task2_model", ["fitted on demonstrations of task2, not of task1", "--allow-other-map"]),
        ]
    ]
    + [
        (
            "rollout-no-time-column",
            ["rollout", "--task", "task1", "--model", "{bad:no_time_column}"],
            ["bad_no_time_column.npz", "cannot use this model", "unknown variable or column 't'"],
        ),
        ("rollout-traces-folder", R + ["--traces", "{folder}"], ["a_folder", "is a folder"]),
        ("rollout-traces-under-file", R + ["--traces", "{file}/t.npz"], ["a_file", "not a folder"]),
        ("rollout-unknown-option", R + ["--speed", "2"], ["unrecognized arguments: --speed 2"]),
        # ---- lfd sweep, report, view, bench, and none at all
        ("sweep-nothing", ["sweep"], ["required: sweep"]),
        ("sweep-missing-file", ["sweep", "{out}/none.yaml"], ["none.yaml", "no such sweep file"]),
        ("sweep-folder", ["sweep", "{folder}"], ["a_folder"]),
        ("sweep-jobs-0", ["sweep", "{smoke}", "--jobs", "0"], ["--jobs", "at least 1"]),
        ("sweep-jobs-text", ["sweep", "{smoke}", "--jobs", "many"], ["--jobs", "whole number"]),
        ("sweep-results-is-file", ["sweep", "{smoke}", "--results", "{file}"], ["a_file", "not a folder"]),
        (
            "sweep-results-readonly",
            ["sweep", "{smoke}", "--results", "/sys/lfd-results"],
            ["/sys/lfd-results", "not permitted"],
        ),
        ("sweep-unknown-option", ["sweep", "{smoke}", "--fast"], ["unrecognized arguments: --fast"]),
        (
            "sweep-gc-never-run",
            ["sweep", "{tiny}", "--gc", "--results", "{out}/r"],
            ["{out}/r/tiny: no such sweep folder (nothing to collect)"],
        ),
        ("report-nothing", ["report"], ["required: sweep_dir"]),
        ("report-missing", ["report", "{out}/nosweep"], ["nosweep"]),
        ("report-file", ["report", "{file}"], ["a_file"]),
        ("report-empty", ["report", "{empty_sweep}"], ["empty_sweep", "not a sweep folder (no sweep.json"]),
        ("view-nothing", ["view"], ["required: run_dir"]),
        ("view-missing", ["view", "{out}/norun"], ["norun", "no such run folder"]),
        ("view-file", ["view", "{file}"], ["a_file"]),
        ("view-no-recordings", ["view", "{folder}"], ["a_folder", "no recordings"]),
        ("view-cell-no-grid", ["view", "{folder}", "--cell", "1", "2"], ["a_folder", "grid.npz", "no success map"]),
        ("view-cell-one-number", ["view", "{folder}", "--cell", "1"], ["--cell", "expected 2 arguments"]),
        ("view-policy-no-cell", ["view", "{folder}", "--policy", "time"], ["--policy is an option of --cell only"]),
        ("import-nothing", ["import", "--out", "{out}/d.npz"], ["required: inputs"]),
        ("import-missing-file", ["import", "{out}/none.bag", "--out", "{out}/d.npz"], ["none.bag", "no such file"]),
        ("export-missing-source", ["export", "{out}/none.npz", "--out", "{out}/x.bag"], ["none.npz", "no such file"]),
        ("export-not-npz", ["export", "{smoke}", "--out", "{out}/x.bag"], ["smoke.yaml", "not a zip archive"]),
        (
            "export-format",
            ["export", "{demos}", "--out", "{out}/x.bag", "--format", "zip"],
            ["--format", "invalid choice: 'zip'"],
        ),
        ("bench-nothing", ["bench"], ["required: what"]),
        ("bench-unknown", ["bench", "everything"], ["invalid choice: 'everything'", "'sim', 'learn', 'control'"]),
        ("bench-extra", ["bench", "sim", "--slow"], ["unrecognized arguments: --slow"]),
        ("top-option-unknown", ["--bogus", "bench", "sim"], ["unrecognized arguments: --bogus"]),
    ]
)

TOP = [
    ("no-command", [], ["required: COMMAND"]),
    ("unknown-command", ["frobnicate"], ["invalid choice: 'frobnicate'", "demos"]),
]


def _command(argv: list[str]) -> str:
    return next((a for a in argv if not a.startswith("-")), "")


@pytest.mark.parametrize("argv, needles", [c[1:] for c in CLI], ids=[c[0] for c in CLI])
def test_cli_bad_input_is_one_line(argv, needles, ctx, tmp_path, capsys):
    out = tmp_path / "out"
    args = [ctx.fill(a, out) for a in argv]
    code = main(args)
    assert_one_line_error(capsys, code, f"lfd {_command(argv)}", [ctx.fill(n, out) for n in needles])
    # Nothing half-written: no model, no demos, no temporary file.
    assert not [p for p in tmp_path.rglob("*") if p.is_file()], list(tmp_path.rglob("*"))
    assert not [p for p in ctx.root.rglob("*") if ".tmp" in p.name]


@pytest.mark.parametrize("argv, needles", [c[1:] for c in TOP], ids=[c[0] for c in TOP])
def test_top_level_bad_input_is_one_line(argv, needles, capsys):
    assert_one_line_error(capsys, main(argv), "lfd", needles)


@pytest.mark.parametrize("name", sorted(MAPS))
def test_bad_map_file_is_one_line(name, ctx, tmp_path, capsys):
    """Every map error through the command that reads maps first, naming the file and the field."""
    path = ctx.map(name)
    code = main(["demos", "--task", str(path), "--out", str(tmp_path / "out")])
    assert_one_line_error(capsys, code, "lfd demos", [str(path)] + MAPS[name][1])
    assert list(tmp_path.iterdir()) == []  # not even the --out folder


@pytest.mark.parametrize("name", ["grid_too_fine", "rays_huge", "duplicate_goal", "parked_on_goal", "yaml_syntax"])
def test_bad_map_file_through_rollout(name, ctx, capsys):
    path = ctx.map(name)
    code = main(["rollout", "--task", str(path), "--model", str(ctx.model_path)])
    assert_one_line_error(capsys, code, "lfd rollout", [str(path)] + MAPS[name][1])


# --------------------------------------------------------------------------------------------- special conditions
def test_disk_full_is_one_line_and_leaves_nothing(ctx, tmp_path, capsys, monkeypatch):
    out = tmp_path / "model.npz"
    out.write_bytes(b"the old model")

    def full(fd, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(lfd_io.os, "write", full)
    code = main(["fit", "--demos", str(ctx.demos_path), "--out", str(out), "--components", "2", "--samples", "30"])
    monkeypatch.undo()
    assert_one_line_error(capsys, code, "lfd fit", [str(out), "no space left on the device", "free some space"])
    assert out.read_bytes() == b"the old model"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.npz"]


def test_read_only_folder_is_one_line(ctx, tmp_path, capsys, monkeypatch):
    """A folder the process may not write (root may write anywhere, so the refusal is simulated at mkstemp)."""

    def refuse(*args, dir=None, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", str(dir))

    monkeypatch.setattr(lfd_io.tempfile, "mkstemp", refuse)
    code = main(
        [
            "fit",
            "--demos",
            str(ctx.demos_path),
            "--out",
            str(tmp_path / "m.npz"),
            "--components",
            "2",
            "--samples",
            "30",
        ]
    )
    monkeypatch.undo()
    assert_one_line_error(capsys, code, "lfd fit", [str(tmp_path), "permission denied"])
    assert list(tmp_path.iterdir()) == []


def test_npz_larger_than_the_limit_is_refused_before_reading(ctx, capsys, monkeypatch):
    monkeypatch.setattr(lfd_io, "MAX_NPZ_BYTES", 1000)
    code = main(["fit", "--demos", str(ctx.demos_path), "--out", str(ctx.root / "never.npz")])
    assert_one_line_error(capsys, code, "lfd fit", [str(ctx.demos_path), "uncompressed, more than"])


def test_empty_lfd_results_is_an_error(capsys, monkeypatch, tmp_path):
    """LFD_RESULTS="" would mean the current folder; it is refused (not taken as unset)."""
    monkeypatch.setenv("LFD_RESULTS", "")
    monkeypatch.chdir(tmp_path)
    code = main(["sweep", str(ROOT / "params" / "smoke.yaml")])
    assert_one_line_error(capsys, code, "lfd sweep", ["LFD_RESULTS is set but empty"])
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="LFD_RESULTS"):
        lfd_io.results_path("x")


def test_model_whose_metadata_is_empty_runs_with_a_one_line_warning(ctx, capsys):
    """It records no map, so the map check cannot run: said in one line, not silently."""
    path = ctx.bad("empty_info_model")
    code = main(["rollout", "--task", "task1", "--model", str(path), "--starts", "1", "--regions", "demo"])
    captured = capsys.readouterr()
    assert code == 0 and json.loads(captured.out)["n_starts"] == 1
    assert captured.err.splitlines() == [
        f"lfd rollout: warning: {path}: records no map its demonstrations were recorded on (info.map_names), so it "
        "is not checked against task1: fit it on task1's demonstrations to have it checked"
    ]


def test_model_of_task1_on_task2_is_refused_unless_asked(ctx, capsys):
    code = main(["rollout", "--task", "task2", "--model", str(ctx.model_path)])
    assert_one_line_error(
        capsys, code, "lfd rollout", [str(ctx.model_path), "fitted on demonstrations of task1, not of task2"]
    )


# --------------------------------------------------------------------------------------------- sweep files
def _sweep_base() -> dict:
    data = yaml.safe_load((ROOT / "params" / "smoke.yaml").read_text())
    data["notebooks_dir"] = str(ROOT / "notebooks")
    return data


def _params(**values):
    return lambda d: d["parameters"].update(values)


def _grid(**values):
    return lambda d: d["grid"].update(values)


SWEEPS = [
    ("n_components-0", _grid(n_components=[0]), ["n_components: 0 is below the minimum 1", "or 'auto'"]),
    ("n_components-negative", _grid(n_components=["auto", -1]), ["n_components: -1"]),
    ("n_components-65", _grid(n_components=[65]), ["n_components: 65 is above the limit 64"]),
    ("n_components-text", _grid(n_components=["six"]), ["n_components: 'six' is not a whole number"]),
    ("seed-negative", _grid(seed=[-1]), ["seed: -1 is below the minimum 0"]),
    ("seed-2**63", _grid(seed=[2**63]), ["seed: 9223372036854775808 is above the limit"]),
    ("seed-10**30", _grid(seed=[0, 10**30]), ["seed:", "above the limit"]),
    ("seed-float", _grid(seed=[1.5]), ["seed=1.5", "int"]),
    ("n_demos-0", _params(n_demos=0), ["n_demos: 0 is below the minimum 2"]),
    ("n_demos-1", _params(n_demos=1), ["n_demos: 1 is below the minimum 2"]),
    ("n_demos-huge", _params(n_demos=100000), ["n_demos: 100000 is above the limit 500"]),
    ("n_heldout-negative", _params(n_heldout=-1), ["n_heldout: -1"]),
    ("reference_demo-99", _params(reference_demo=99), ["reference_demo=99, n_demos=4"]),
    ("reference_demo-999", _params(reference_demo=999), ["reference_demo: 999 is above the limit 499"]),
    (
        "reference_demo-9",
        _params(reference_demo=9),
        ["reference_demo=9, n_demos=4", "reference_demo must be less than n_demos"],
    ),
    ("reference_demo-negative", _params(reference_demo=-1), ["reference_demo: -1 is below the minimum 0"]),
    ("n_starts-0", _params(n_starts=0), ["n_starts: 0 is below the minimum 1"]),
    ("n_starts-huge", _params(n_starts=10**6), ["n_starts: 1000000 is above the limit 1000"]),
    ("n_wide-negative", _params(n_wide=-1), ["n_wide: -1 is below the minimum 0"]),
    ("n_moving-huge", _params(n_moving=10**5), ["n_moving: 100000 is above the limit 1000"]),
    (
        "filter-unknown",
        _params(filter="median"),
        ["filter: 'median' is not one of the choices", "'savgol', 'butter', 'none'"],
    ),
    ("policy-unknown", _params(policy="fast"), ["policy: 'fast' is not one of the choices", "'time', 'state'"]),
    ("method-unknown", _params(method="aic"), ["method: 'aic'", "'cv', 'cv_loglik', 'bic'"]),
    ("k_min-0", _params(k_min=0), ["k_min: 0 is below the minimum 1"]),
    ("k_min-above-k_max", _params(k_min=5, k_max=3), ["k_min=5, k_max=3", "k_min must not exceed k_max"]),
    ("k_max-huge", _params(k_max=1000), ["k_max: 1000 is above the limit 64"]),
    ("n_samples-1", _params(n_samples=1), ["n_samples: 1 is below the minimum 2"]),
    ("n_samples-10M", _params(n_samples=10**7), ["n_samples: 10000000 is above the limit 2000"]),
    ("n_samples-too-few-rows", _params(n_samples=2, k_max=12), ["largest K must not exceed"]),
    ("n_folds-1", _params(n_folds=1), ["n_folds: 1 is below the minimum 2"]),
    ("odometry_noise-negative", _params(odometry_noise=-0.5), ["odometry_noise: -0.5 is below the minimum 0"]),
    ("odometry_noise-huge", _params(odometry_noise=100.0), ["odometry_noise: 100.0 is above the limit 1"]),
    ("variables-no-position", _params(variables=["t", "velocity"]), ["variables:", "leaves out 'position'"]),
    ("variables-unknown", _params(variables=["t", "position", "velocity", "speed"]), ["'speed'"]),
    (
        "state-policy-variables",
        _params(policy="state", variables=["t", "position", "velocity"]),
        ["state-driven policy needs"],
    ),
    ("n_std-0", _params(n_std=0.0), ["n_std: 0.0 is below the minimum 0.1"]),
    (
        "override-bad-value",
        lambda d: d.update(overrides=[{"when": {"n_components": 2}, "set": {"n_starts": 0}}]),
        ["run task1-K2-s0", "n_starts: 0"],
    ),
    ("task-unknown", _grid(task=["task1", "nomap"]), ["nomap", "no such map file"]),
    (
        "run-name-300",
        lambda d: d.update(run_name="{task}-K{n_components}-" + "x" * 300),
        ["field 'run_name'", "bytes long; allowed: at most 223 bytes"],
    ),
    ("sweep-name-300", lambda d: d.update(name="s" * 300), ["sweep name", "bytes"]),
    ("unknown-parameter", _params(n_bananas=3), ["'parameters.n_bananas'", "unknown parameter"]),
    ("unknown-key", lambda d: d.update(colour="red"), ["'colour'", "unknown key"]),
    ("runner-parameter", _params(run_dir="/tmp"), ["set by the runner"]),
    ("timeout-0", lambda d: d.update(timeout=0), ["'timeout'"]),
    ("notebooks-empty", lambda d: d.update(notebooks=[]), ["'notebooks'"]),
    ("notebook-unknown", lambda d: d["notebooks"].append("99_nothing"), ["99_nothing"]),
    ("grid-not-list", _grid(seed=3), ["'grid.seed'", "list"]),
    ("n_demos-text", _params(n_demos="ten"), ["n_demos='ten'", "int"]),
    # the run name may name only the grid's axes: anything else names no grid point
    (
        "run-name-attribute",
        lambda d: d.update(run_name="{task.__class__.__name__}-K{n_components}"),
        [
            "field 'run_name': placeholder '{task.__class__.__name__}' of '{task.__class__.__name__}-K{n_components}' "
            "is not an axis of the grid (allowed: {n_components}, {seed}, {task}; each may take a format spec, "
            "e.g. {seed:03d})"
        ],
    ),
    ("run-name-index", lambda d: d.update(run_name="{task[0]}-{seed}"), ["placeholder '{task[0]}'"]),
    (
        "run-name-positional",
        lambda d: d.update(run_name="{0}-{seed}"),
        ["placeholder '{0}'", "allowed: {n_components}, {seed}, {task}"],
    ),
    ("run-name-conversion", lambda d: d.update(run_name="{task!r}-{seed}"), ["placeholder '{task!r}'"]),
    ("run-name-fixed-parameter", lambda d: d.update(run_name="{task}-{n_demos}"), ["placeholder '{n_demos}'"]),
    (
        "run-name-unbalanced",
        lambda d: d.update(run_name="{task-{seed}"),
        ["field 'run_name': '{task-{seed}' is not a format string"],
    ),
    (
        "grid-empty",
        lambda d: d.update(grid={}),
        [
            "field 'grid': is empty; give each parameter to vary and its values (e.g. seed: [0, 1, 2]), or leave "
            "'grid' out for one run of 'parameters'"
        ],
    ),
    ("grid-null", lambda d: d.update(grid=None), ["field 'grid': is empty"]),
]


def assert_load_sweep_refuses(path, tmp_path, needles):
    """load_sweep refuses the file with one line naming it and every needle, and writes no results folder."""
    from lfd.sweep import load_sweep

    with pytest.raises(ValueError) as err:
        load_sweep(path, results_root=tmp_path / "results")
    message = str(err.value)
    assert "\n" not in message and str(path) in message, message
    for needle in needles:
        assert needle in message, f"{needle!r} not in {message!r}"
    assert not (tmp_path / "results").exists()


@pytest.mark.parametrize("name", [s[0] for s in SWEEPS])
def test_bad_sweep_file_is_one_line(name, ctx, tmp_path):
    change, needles = {s[0]: (s[1], s[2]) for s in SWEEPS}[name]
    data = _sweep_base()
    change(data)
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(data))
    assert_load_sweep_refuses(path, tmp_path, needles)


def test_the_table_has_at_least_200_probes():
    n = len(CLI) + len(TOP) + len(MAPS) + 5 + 5 + len(SWEEPS)
    assert n >= 200, n


# --------------------------------------------------------------------------------------------- real processes
def test_real_process_exit_code_and_no_traceback(ctx, tmp_path):
    """A real ``python -m lfd`` process of a command that imports the models and the simulator: exit code 2 and a
    stderr of one line, nothing printed at import (each message itself is checked in-process above). One process
    stands for the group: ``demos``, ``fit`` and ``rollout`` (lfd.cli.pipeline) import the same modules, and
    ``rollout`` with a bad model goes furthest, through the parser, the map and the model file."""
    args = ["rollout", "--task", "task1", "--model", str(ctx.bad("huge_duration"))]
    proc = subprocess.run([sys.executable, "-m", "lfd", *args], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lfd rollout: error: "), proc.stderr
    assert "huge_duration" in lines[0] and "Traceback" not in proc.stderr and proc.stdout == ""


def test_debug_shows_the_traceback(ctx, tmp_path, capsys, monkeypatch):
    """In-process: main prints the traceback itself (the real processes above show the exit code and stderr)."""
    args = ["fit", "--demos", str(ctx.bad("corrupt")), "--out", str(tmp_path / "m.npz")]
    for extra, env in ((["--debug"], None), ([], "1")):
        if env is not None:
            monkeypatch.setenv("LFD_DEBUG", env)
        assert main(args + extra) == 2
        err = capsys.readouterr().err
        assert "Traceback (most recent call last)" in err
        assert err.strip().splitlines()[-1].startswith("lfd fit: error: ")


@pytest.mark.parametrize(
    "text, needles",
    [
        ("parameters: {n_demos: 4}\nparameters: {n_demos: 5}\n", ["line 2", "duplicate key 'parameters'", "line 1"]),
        ("grid:\n  seed: [0]\n  seed: [1]\n", ["duplicate key 'seed'"]),
    ],
)
def test_duplicate_keys_in_a_sweep_file_are_an_error(text, needles, tmp_path):
    """The last of two equal keys used to win silently; a sweep file is read by lfd.io.load_yaml like a map."""
    base = yaml.safe_dump({k: v for k, v in _sweep_base().items() if k not in ("parameters", "grid")})
    path = tmp_path / "sweep.yaml"
    path.write_text(text + base)
    assert_load_sweep_refuses(path, tmp_path, needles)


def test_empty_lfd_results_is_refused_by_load_sweep_too(monkeypatch, tmp_path):
    from lfd.sweep import load_sweep

    monkeypatch.setenv("LFD_RESULTS", "")
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(_sweep_base()))
    with pytest.raises(ValueError, match=r"sweep\.yaml: environment variable LFD_RESULTS is set but empty"):
        load_sweep(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.yaml"]
