"""One skill across layouts, end to end on a tiny family through the command line: demos across drawn layouts,
the TP-GMM and its world-frame baseline, closed loop on a layout never demonstrated beside the baselines."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml
from helpers import TINY

from lfd.cli.main import main
from lfd.data import RawDemos
from lfd.models.mixture import Mixture
from lfd.models.tpgmm import TaskParameterizedMixture
from lfd.studies.new_layouts import layout_distance, layout_mixture, preprocess_layout_demos
from lfd.world.maps import map_from_dict


@pytest.fixture(scope="module")
def flow(tmp_path_factory):
    """demos (3 layouts x 1, seed 3) -> fit (frames world, goal, box0_lo; K = 3) -> rollout (1 new layout)."""
    root = tmp_path_factory.mktemp("transfer")
    family = root / "tiny.yaml"
    family.write_text(yaml.safe_dump(TINY))
    assert (
        main(
            ["demos", "--task", str(family), "--layouts", "3", "--n", "1", "--seed", "3", "--out", str(root / "demos")]
        )
        == 0
    )
    assert (
        main(
            [
                "fit",
                "--demos",
                str(root / "demos" / "demos.npz"),
                "--layouts",
                "--frames",
                "world",
                "goal",
                "box0_lo",
                "--components",
                "4",
                "--out",
                str(root / "tp.npz"),
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "rollout",
                "--task",
                str(family),
                "--model",
                str(root / "tp.npz"),
                "--layouts",
                "1",
                "--starts",
                "2",
                "--seed",
                "9",
                "--methods",
                "tp",
                "world",
                "demonstrator",
                "--out",
                str(root / "rollout.json"),
            ]
        )
        == 0
    )
    return root, family


def test_demos_fit_and_rollout_files(flow):
    root, family = flow
    demos = RawDemos.load(root / "demos" / "demos.npz")
    assert len(demos) == 3 and demos.meta["draw_report"]["n_layouts"] == 3
    assert [d.meta["layout"]["index"] for d in demos] == [0, 1, 2] and "box0_lo" in demos[0].meta["frames"]
    assert (root / "demos" / "layouts.png").is_file()
    model = TaskParameterizedMixture.load(root / "tp.npz")
    world = Mixture.load(root / "tp.world.npz")
    assert model.frame_names == ("world", "goal", "box0_lo") and model.n_components == world.n_components == 4
    assert model.columns == world.columns == ("t", "x", "y", "vx", "vy")
    assert model.info["baseline"] == "tp.world.npz" and model.info["layout_seeds"] == [3]
    assert len(model.info["training_layouts"]) == 3
    result = json.loads((root / "rollout.json").read_text())
    assert result["seed"] == 9 and result["methods"] == ["tp", "world", "demonstrator"]
    (layout,) = result["layouts"]
    runs = layout["runs"]["static"]
    starts = [r["start"] for r in runs["tp"]]
    assert [r["start"] for r in runs["world"]] == starts and len(starts) == 2  # the same starts for all
    for method, row in layout["rows"]["static"].items():
        assert row["n"] == 2 and row["success"] + row["collisions"] + row["timeouts"] == 2
    assert layout["rows"]["static"]["demonstrator"]["success"] == 2
    assert layout["rows"]["static"]["demonstrator"]["path_ratio"] == pytest.approx(1.0)
    assert result["summary"]["static"]["tp"]["n"] == 2 and layout["distance"] > 0


def test_training_seed_is_refused_for_new_layouts(flow, capsys):
    root, family = flow
    code = main(
        [
            "rollout",
            "--task",
            str(family),
            "--model",
            str(root / "tp.npz"),
            "--layouts",
            "1",
            "--seed",
            "3",
            "--methods",
            "tp",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and "--seed 3 drew the training layouts" in err and "\n" not in err


def test_layout_mixture_and_distance(flow):
    root, family = flow
    model = TaskParameterizedMixture.load(root / "tp.npz")
    demos = RawDemos.load(root / "demos" / "demos.npz")
    data = demos[0].meta["layout"]["map"]
    m = map_from_dict(data, "layout 0")
    assert layout_distance(m, model.info["training_layouts"]) == pytest.approx(0.0, abs=1e-12)
    moved = dict(data, goal=[data["goal"][0] + 0.3, data["goal"][1]])
    # the goal frame moved by 0.3 m, the box's and the world's did not: RMS over the 5 frames (world excluded)
    n_frames = 4  # goal, box0, box0_lo, box0_hi
    assert (
        layout_distance(map_from_dict(moved, "moved"), model.info["training_layouts"])
        <= 0.3 / math.sqrt(n_frames) + 1e-9
    )
    mix = layout_mixture(model, m)
    assert mix.info["duration"] == model.info["duration"] and mix.n_components == model.n_components
    # at the end of the time axis the retrieval is at the layout's goal, at rest (the rest kept in the data)
    from lfd.models.gmr import GMR

    end, _ = GMR(mix, "t", ("position", "velocity")).predict([model.info["duration"]])
    assert np.hypot(*(end[0, :2] - m.goal)) < 0.05 and np.hypot(*end[0, 2:]) < 0.05


def test_layout_mixture_floors_the_velocity_spread_only(flow):
    root, _ = flow
    model = TaskParameterizedMixture.load(root / "tp.npz")
    demos = RawDemos.load(root / "demos" / "demos.npz")
    m = map_from_dict(demos[0].meta["layout"]["map"], "layout 0")
    bare, floored = layout_mixture(model, m, velocity_floor=0.0), layout_mixture(model, m, velocity_floor=0.03)
    np.testing.assert_array_equal(bare.means, floored.means)
    v = [list(bare.columns).index(c) for c in ("vx", "vy")]
    var_bare, var_floored = bare.covariances[:, v, v], floored.covariances[:, v, v]
    assert var_bare.min() < 0.03**2  # the rest at the goal: far narrower than the floor
    np.testing.assert_allclose(var_floored, np.maximum(var_bare, 0.03**2), rtol=0, atol=1e-15)
    rest = np.argmin(np.linalg.norm(bare.means[:, v], axis=1))
    keep = np.ones(len(bare.covariances[0]), bool)
    keep[v] = False  # everything but the velocity variances as it was
    np.testing.assert_array_equal(floored.covariances[:, keep][:, :, keep], bare.covariances[:, keep][:, :, keep])
    assert np.all(np.linalg.eigvalsh(floored.covariances) > 0) and var_floored[rest].min() == pytest.approx(0.03**2)


def test_preprocessing_keeps_the_rest_at_the_goal(flow):
    root, _ = flow
    demos = RawDemos.load(root / "demos" / "demos.npz")
    for rest in (0.0, 0.5):
        processed = preprocess_layout_demos(demos, n_samples=60, rest=rest)
        for raw, p in zip(demos, processed):
            t, x, y = p["t"], p["x"], p["y"]
            speed = np.hypot(np.gradient(x, t), np.gradient(y, t))
            tail = t >= t[-1] - 0.4 * rest * p.meta["common_duration"] / p.meta["duration"]
            assert (speed[tail].max() < 0.02) == (rest > 0)
            assert p.meta["frames"] == raw.meta["frames"]


# --------------------------------------------------------------------------------------------- notebook 09
def test_notebook_09_committed_clean_and_in_a_sweep():
    from pathlib import Path

    import nbformat

    from lfd.sweep import load_sweep, notebook_parameters

    root = Path(__file__).resolve().parents[2]
    path = root / "notebooks" / "09_new_layouts.ipynb"
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    assert all(c.outputs == [] and c.execution_count is None for c in nb.cells if c.cell_type == "code")
    params = notebook_parameters(path)
    assert {"family", "seed", "test_seed", "run_dir", "run_name"} <= set(params)
    sweep = load_sweep(root / "params" / "new_layouts.yaml")
    assert {r.parameters["family"] for r in sweep.runs} == {"task1_family", "task2_family"}


@pytest.mark.usefixtures("lfd_kernel")
def test_notebook_09_runs_on_a_tiny_family(tmp_path):
    from pathlib import Path

    import papermill

    family = tmp_path / "tiny.yaml"
    family.write_text(yaml.safe_dump(TINY))
    run = tmp_path / "run"
    papermill.execute_notebook(
        str(Path(__file__).resolve().parents[2] / "notebooks" / "09_new_layouts.ipynb"),
        str(tmp_path / "out.ipynb"),
        kernel_name="lfd",
        progress_bar=False,
        parameters=dict(
            family=str(family),
            n_layouts=3,
            n_per_layout=1,
            n_samples=40,
            tp_components=3,
            tp_frames="world,goal,box0_lo",
            n_test_layouts=1,
            layout_starts=1,
            curve_layouts=[2],
            curve_test_layouts=1,
            run_dir=str(run),
        ),
    )
    metrics = json.loads((run / "metrics.json").read_text())["09_new_layouts"]
    assert metrics["n_demos"] == 3 and metrics["n_components"] == 3
    assert 0.0 <= metrics["success_rate"] <= 1.0 and metrics["demonstrator_success_rate"] == 1.0
    assert [r["n_train_layouts"] for r in metrics["learning_curve"]] == [2]
    figures = {p.stem for p in (run / "figures").glob("*.png")}
    assert {
        "training_layouts",
        "frame_gaussians",
        "retrievals",
        "closed_loop",
        "learning_curve",
        "success_vs_distance",
    } <= figures
    assert TaskParameterizedMixture.load(run / "tp.npz").n_components == 3
