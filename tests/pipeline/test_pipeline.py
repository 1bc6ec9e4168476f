"""The one pipeline: its declared parameters and the notebooks' literal defaults (that the CLI and the notebooks give
the same numbers for the same parameters: tests/pipeline/test_notebooks.py)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from lfd import pipeline
from lfd.cli import pipeline as cli_pipeline
from lfd.data import RawDemos
from lfd.models.mixture import Mixture
from lfd.params import ParameterError
from lfd.pipeline.parameters import DEFAULTS, PAPER_K, PARAMS, check_parameters
from lfd.sweep import names as sweep_names
from lfd.sweep import notebook_parameters
from lfd.sweep.names import check_sweep_runs

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
RUNNER = ("run_dir", "run_name")


# --------------------------------------------------------------------------------------------- one place
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_parameter_defaults_are_the_pipelines(path):
    """papermill needs literal defaults in the parameters cell: they must be the pipeline's declared ones."""
    declared = notebook_parameters(path)
    for name, p in declared.items():
        if name in RUNNER:
            continue
        assert name in PARAMS, f"{path.stem} declares {name!r}, which lfd.pipeline.stages does not"
        assert p.default == DEFAULTS[name], f"{path.stem}: {name} = {p.default!r}, pipeline: {DEFAULTS[name]!r}"
        assert PARAMS[name].problem(p.default) is None
        kind = PARAMS[name].kind
        assert kind in p.types or (kind is float and float in p.types), (name, p.annotation)


def test_every_declared_parameter_is_a_notebook_parameter():
    declared = set().union(*(notebook_parameters(p) for p in NOTEBOOKS))
    assert set(PARAMS) <= declared, set(PARAMS) - declared


def test_paper_k_lives_in_one_place():
    """params/paper.yaml sweeps the paper's K (lfd.pipeline.parameters.PAPER_K) and gives every K the same full
    evaluation."""
    sweep = yaml.safe_load((ROOT / "params" / "paper.yaml").read_text())
    assert not sweep.get("overrides")
    assert set(PAPER_K) <= set(sweep["grid"]["task"]) and set(PAPER_K.values()) <= set(sweep["grid"]["n_components"])


def test_stage_and_command_defaults_come_from_the_table():
    import inspect

    for func in (
        pipeline.record_demos,
        pipeline.preprocess,
        pipeline.fit,
        pipeline.check_reference,
        pipeline.closed_loop_plan,
        cli_pipeline.demos_command,
        cli_pipeline.fit_command,
        cli_pipeline.rollout_command,
    ):
        for name, arg in inspect.signature(func).parameters.items():
            if name in PARAMS and arg.default is not inspect.Parameter.empty:
                want = DEFAULTS[name]
                got = list(arg.default) if isinstance(arg.default, tuple) and isinstance(want, list) else arg.default
                assert got == want, (func.__name__, name)
    from lfd.cli.main import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices
    options = {
        "demos": {"n": "n_demos", "heldout": "n_heldout", "seed": "seed", "odometry_noise": "odometry_noise"},
        "fit": {
            "components": "n_components",
            "method": "method",
            "k_min": "k_min",
            "k_max": "k_max",
            "folds": "n_folds",
            "samples": "n_samples",
            "filter": "filter",
            "idle": "idle",
            "window": "window",
            "variables": "variables",
            "seed": "seed",
        },
        "rollout": {"starts": "n_starts", "seed": "seed", "headings": "grid_headings"},
    }
    for command, names in options.items():
        defaults = {a.dest: a.default for a in sub[command]._actions}
        for dest, param in names.items():
            assert defaults[dest] == DEFAULTS[param], (command, dest)
    # --policy not given: the table's policy, or every policy with --grid
    assert {a.dest: a.default for a in sub["rollout"]._actions}["policy"] is None


def test_start_seed_is_one_stream_per_seed_and_region():
    seeds = {(s, r): pipeline.start_seed(s, r) for s in (0, 1, 2**63 - 1) for r in ("demo", "wide")}
    assert len(set(seeds.values())) == len(seeds)
    assert pipeline.start_seed(0, "demo") == pipeline.start_seed(0, "demo")


# --------------------------------------------------------------------------------------------- declarations
@pytest.mark.parametrize("name", sorted(n for n, p in PARAMS.items() if p.kind is int))
def test_whole_number_bounds_are_inclusive(name):
    p = PARAMS[name]
    for ok in (p.low, p.high):
        check_parameters({name: int(ok)}, "t")
    for bad in (int(p.low) - 1, int(p.high) + 1, 2.0, True, "3"):
        with pytest.raises(ParameterError) as err:
            check_parameters({name: bad}, "src.yaml")
        message = str(err.value)
        assert message.startswith(f"src.yaml: {name}: {bad!r} ") and "allowed: a whole number from" in message


def test_relations_name_every_field_involved():
    with pytest.raises(ParameterError, match=r"^s: k_min=5, k_max=3: k_min must not exceed k_max$"):
        check_parameters({"k_min": 5, "k_max": 3}, "s")
    with pytest.raises(ParameterError, match=r"reference_demo=99, n_demos=10: reference_demo must be less"):
        check_parameters({"reference_demo": 99, "n_demos": 10}, "s")
    with pytest.raises(ParameterError, match="the largest K must not exceed"):
        check_parameters({"n_components": "auto", "k_max": 12, "n_demos": 2, "n_folds": 10, "n_samples": 5}, "s")
    # leave-one-out over 3 demos of 30 samples trains on 60 rows: K = 12 fits
    check_parameters({"n_components": "auto", "k_max": 12, "n_demos": 3, "n_folds": 10, "n_samples": 30}, "s")
    with pytest.raises(ParameterError, match="state-driven policy needs"):
        check_parameters({"policy": "state", "variables": ["t", "position", "velocity"]}, "s")
    check_parameters({"policy": "time", "variables": ["t", "position", "velocity"], "unknown_to_us": 3}, "s")


def test_sweep_runs_are_checked_with_their_names(tmp_path):
    runs = [("ok", {"n_demos": 3}), ("bad", {"n_demos": 0})]
    with pytest.raises(ParameterError, match=r"^sw.yaml: run bad: n_demos: 0 is below the minimum 2"):
        check_sweep_runs("sw.yaml", runs, tmp_path / "sweep")
    long = "r" * (255 - sweep_names.RUN_NAME_RESERVE + 1)
    with pytest.raises(ParameterError, match="run name 'rrrr.*'... is 224 bytes long; allowed: at most 223 bytes"):
        check_sweep_runs("sw.yaml", [(long, {})], tmp_path / "sweep")
    check_sweep_runs("sw.yaml", [(long[:-1], {})], tmp_path / "sweep")


def test_a_model_runs_only_on_its_own_map(tmp_path):
    from lfd.world.maps import load_map

    mix = Mixture(np.ones(1), np.zeros((1, 2)), np.eye(2)[None], ["t", "x"], {"map_names": ["task1"]})
    pipeline.check_model(mix, load_map("task1"))
    with pytest.raises(ParameterError, match="m.npz: fitted on demonstrations of task1, not of task2"):
        pipeline.check_model(mix, load_map("task2"), "m.npz")
    pipeline.check_model(mix, load_map("task2"), allow_other_map=True)
    with pytest.warns(UserWarning, match="^the model: records no map its demonstrations were recorded on"):
        pipeline.check_model(Mixture(np.ones(1), np.zeros((1, 2)), np.eye(2)[None]), load_map("task2"))
    for info in ({"duration": 1e12}, {"duration": -1.0}, {"duration": "long"}):
        with pytest.raises(ParameterError, match="info.duration"):
            pipeline.check_model(
                Mixture(np.ones(1), np.zeros((1, 2)), np.eye(2)[None], info=info),
                load_map("task1"),
                allow_other_map=True,
            )


def test_fit_from_demos_and_fit_command(tmp_path):
    from synthetic import make_demos

    demos = make_demos(1, 5)
    result = pipeline.fit_from_demos(demos, 3, n_samples=60)
    info = result.mixture.info
    assert result.n_components == 3 and info["n_demos"] == 5 and info["duration"] > 0
    assert info["map_names"] == ["task1"] and info["preprocess"]["n_samples"] == 60
    assert result.mixture.columns == ("t", "x", "y", "vx", "vy", "obstacle_distance", "goal_dx", "goal_dy")
    assert list(result.selection.k_values) == [3] and math.isfinite(result.score[0])
    path = RawDemos(demos).save(tmp_path / "demos.npz")
    report = cli_pipeline.fit_command(
        path,
        tmp_path / "model.npz",
        n_components="auto",
        k_min=2,
        k_max=3,
        n_samples=60,
        variables=("t", "position", "velocity"),
    )
    assert report["n_components"] == report["chosen"] in (2, 3)
    assert len(report["heldout_rmse"]) == 2 and len(report["bic_curve"]) == 2
    back = Mixture.load(report["out"])
    assert back.n_components == report["n_components"]
    assert back.info["selection"]["chosen"] == report["chosen"]
    with pytest.raises(ParameterError, match="n_components: 'six' is not a whole number"):
        cli_pipeline.fit_command(path, tmp_path / "x.npz", n_components="six")
    assert not (tmp_path / "x.npz").exists()
