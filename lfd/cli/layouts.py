"""The new-layout forms of the pipeline commands: ``lfd demos --layouts N``, ``lfd fit --layouts`` and
``lfd rollout --layouts N``."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

from lfd.data.demos import RawDemos
from lfd.data.loading import load_any_demos
from lfd.data.sources import sim
from lfd.io import atomic_write_text, prepare_output
from lfd.models.mixture import Mixture
from lfd.models.tpgmm import TaskParameterizedMixture
from lfd.pipeline.artifacts import jsonable as _json_ready
from lfd.studies.new_layouts import METHODS, evaluate_layouts, fit_layouts
from lfd.viz.demos import save_figure
from lfd.viz.layouts import layouts_figure
from lfd.world.families import load_family


def family_demos_command(
    task: str,
    n_layouts: int,
    n: int,
    seed: int | None,
    out_dir: str | os.PathLike,
    *,
    odometry_noise: float | None = None,
    figure: bool = True,
) -> dict:
    """``lfd demos --task FAMILY --layouts N --n M``: demos across drawn layouts into ``out_dir/demos.npz``.

    Returns
    -------
    dict
        JSON-ready: family, seed, layouts drawn (with redraws and their reasons), demos per layout, files.
    """

    out = prepare_output(out_dir, folder=True)
    family = load_family(task)
    demos, layouts, report = sim.record_family(family, n_layouts, n, seed, odometry_noise=odometry_noise)
    meta = {
        "task": family.name,
        "family_source": family.source,
        "n": int(n),
        "n_layouts": int(n_layouts),
        "seed": report["seed"],
        "draw_report": report,
    }
    files = [str(RawDemos(demos, meta).save(out / "demos.npz"))]
    if figure:
        files.append(str(save_figure(layouts_figure(layouts, demos), out / "layouts.png")))
    return {
        "task": family.name,
        "seed": report["seed"],
        "n_layouts": len(layouts),
        "n_per_layout": int(n),
        "draws": report["draws"],
        "redraws": report["redraws"],
        "redraw_reasons": report["reasons"],
        "demo_retries": report["demo_retries"],
        "files": files,
        "layouts": [
            {"index": l.index, "goal": [round(float(g), 3) for g in l.map.goal], "attempts": l.attempts}
            for l in layouts
        ],
    }


# ---------------------------------------------------------------------------------------------------------------
# Commands


def fit_layouts_command(
    demos_path: str | os.PathLike,
    out_path: str | os.PathLike,
    *,
    n_components: int | str = "auto",
    frames: Sequence[str] | str = "auto",
    k_values: Iterable[int] = range(4, 13),
    n_folds: int = 5,
    n_samples: int = 100,
    seed: int = 0,
) -> dict:
    """``lfd fit --layouts``: the TP-GMM of a family's demos into ``out_path`` and the world-frame baseline beside
    it (``<stem>.world.npz``, named in the TP model's ``info["baseline"]``)."""

    prepare_output(out_path)
    demos = load_any_demos(demos_path)
    fit = fit_layouts(
        demos,
        n_components=n_components,
        frames=frames,
        k_values=k_values,
        n_folds=n_folds,
        n_samples=n_samples,
        seed=seed,
    )
    out = Path(out_path)
    baseline = out.with_name(f"{out.stem}.world.npz")
    fit.world.save(baseline)
    fit.model.info["baseline"] = baseline.name
    fit.model.save(out)
    sel = fit.selection
    return {
        "out": str(out),
        "baseline": str(baseline),
        "frames": list(fit.model.frame_names),
        "n_components": fit.model.n_components,
        "n_demos": len(demos),
        "n_layouts": len(set(fit.layouts)),
        "duration": fit.model.info["duration"],
        "selection": None
        if sel is None
        else {
            "frame_steps": [{"frames": s["frames"], "rmse": round(s["rmse"], 4)} for s in sel.frame_steps],
            "k_values": sel.k_values,
            "k_rmse": [round(r, 4) for r in sel.k_rmse],
        },
    }


def rollout_layouts_command(
    task: str,
    model_path: str | os.PathLike,
    *,
    n_layouts: int = 100,
    n_starts: int = 5,
    seed: int = 1,
    policy: str = "state",
    conditions: Sequence[str] = ("static",),
    methods: Sequence[str] = METHODS,
    baseline_path: str | os.PathLike | None = None,
    out_path: str | os.PathLike | None = None,
    known_boxes: bool = True,
) -> dict:
    """``lfd rollout --task FAMILY --layouts N``: :func:`evaluate_layouts`; prints the summary, writes every
    layout's rows (and runs) to ``out_path`` (JSON) when given. ``known_boxes``: the guards know the layout's
    boxes besides what their scans show.

    The seed of the drawn layouts must differ from the training layouts' seed: the same seed draws the same
    layouts (refused, with a message).
    """

    if out_path is not None:
        prepare_output(out_path)
    family = load_family(task)
    model = TaskParameterizedMixture.load(model_path)
    trained = {str(t) for t in model.info.get("layout_seeds", [])}
    if str(seed) in trained:
        raise ValueError(f"--seed {seed} drew the training layouts; pick another seed for layouts never demonstrated")
    world = None
    if "world" in methods:
        path = (
            Path(baseline_path)
            if baseline_path
            else Path(model_path).with_name(model.info.get("baseline") or f"{Path(model_path).stem}.world.npz")
        )
        world = Mixture.load(path)

    def progress(index, entry):
        cells = ", ".join(
            f"{c}/{m} {r['success']}/{r['n']}" for c, rows in entry["rows"].items() for m, r in rows.items()
        )
        print(f"layout {index + 1}/{n_layouts}: {cells}", file=sys.stderr, flush=True)

    result = evaluate_layouts(
        family,
        model,
        world=world,
        n_layouts=n_layouts,
        n_starts=n_starts,
        seed=seed,
        policy=policy,
        conditions=conditions,
        methods=methods,
        progress=progress,
        known_boxes=known_boxes,
    )
    if out_path is not None:
        atomic_write_text(out_path, json.dumps(_json_ready(result), indent=1))
    summary = {k: v for k, v in result.items() if k != "layouts"}
    summary["per_layout"] = [
        {
            "index": l["index"],
            "distance": round(l["distance"], 3),
            **{f"{c}/{m}": f"{r['success']}/{r['n']}" for c, rows in l["rows"].items() for m, r in rows.items()},
        }
        for l in result["layouts"]
    ]
    if out_path is not None:
        summary["out"] = str(out_path)
    return _json_ready(summary)
