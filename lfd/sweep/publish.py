"""Publishing a finished sweep: its report, every run's metrics and their provenance, into one folder.

``lfd report results/paper --publish docs/results --readme README.md`` (``make reproduce``) writes::

    docs/results/
        README.md        what the folder is, the provenance in words, the files
        headline.md      the README's results block: a few columns of the summary and one line of provenance
        summary.md, summary.csv, *.png    the sweep's report (:func:`lfd.sweep.report.write_report`)
        runs.csv         one row per run: its grid values and every numeric metric, as the run wrote it
        provenance.json  commit (dirty or not), dates, machine, wall and CPU time, versions, commands
        sweep.yaml       the sweep file the runs were made from
        grids/RUN.npz    the success maps (every start over the free space) of the headline's runs that have one

and replaces the block between :data:`BEGIN` and :data:`END` of ``--readme`` with ``headline.md``, so that every
number the README quotes is one of these files. Only a sweep whose every run of the grid is complete and is the
run the sweep file gives with the code as it is now (same run keys: parameters, notebooks, package code,
dependency versions) is published; the folder is written beside its destination and renamed into place, so a
reader sees the old publication or the new one, never a mixture.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import shutil
from pathlib import Path

from lfd.io import atomic_write_text
from lfd.sweep import provenance
from lfd.sweep.layout import CACHE_DIR, SWEEP_FILE, TMP_PREFIX, try_status
from lfd.sweep.report import (
    collect_runs,
    format_value,
    read_sweep_info,
    report_spec,
    select_runs,
    summarize,
    write_report,
)
from lfd.sweep.spec import Column, SweepError, load_sweep

__all__ = [
    "publish_results",
    "replace_block",
    "HEADLINE",
    "BEGIN",
    "END",
    "PROVENANCE_FILE",
    "RUNS_FILE",
    "GRIDS_DIR",
]

#: The README's results block: the lines between these two are :data:`HEADLINE_FILE`, rewritten on publishing.
BEGIN = "<!-- results: written by `lfd report --publish` (headline.md of the published folder); do not edit -->"
END = "<!-- /results -->"
PROVENANCE_FILE = "provenance.json"
RUNS_FILE = "runs.csv"
HEADLINE_FILE = "headline.md"
SWEEP_COPY = "sweep.yaml"
#: The folder of the headline runs' success maps (notebook 06's ``grid.npz``), one ``RUN.npz`` each.
GRIDS_DIR = "grids"
GRID_FILE = "grid.npz"

#: The headline's columns (those the sweep has): what a reader of the README needs first. The rest is in
#: summary.md.
HEADLINE = (
    Column("03_gmm_encoding.n_components", "K used"),
    Column("04_gmr_retrieval.heldout_rmse", "GMR RMSE held-out [m]"),
    Column("06_generalization.success_rate", "time-driven"),
    Column("06_generalization.wide_success_rate", "(wide)"),
    Column("06_generalization.moving_success_rate", "(moving box)"),
    Column("06_generalization.conditions.noise/demo.success_rate", "(noise)"),
    Column("06_generalization.grid_success_rate", "(free space)"),
    Column("06_generalization.policies.state.success_rate", "state-driven"),
    Column("06_generalization.policies.state.grid_success_rate", "(free space)"),
    Column("06_generalization.policies.stable.success_rate", "stable"),
    Column("06_generalization.policies.stable.moving_success_rate", "(moving box)"),
    Column("06_generalization.sensors.lidar.policies.stable.moving_success_rate", "(moving box, lidar)"),
    Column("06_generalization.policies.stable.grid_success_rate", "(free space)"),
)


def replace_block(text: str, block: str, source: str = "README") -> str:
    """``text`` with the lines between :data:`BEGIN` and :data:`END` replaced by ``block``.

    Raises
    ------
    SweepError
        The markers are missing, repeated or out of order.
    """
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise SweepError(f"{source}: needs one results block, a line {BEGIN!r} and after it a line {END!r}")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{block.rstrip()}\n{END}{tail}"


def _check_publishable(sweep_dir: Path, info: dict, rows: list[dict], check_current: bool) -> list[dict]:
    """The grid's rows, all complete and (with ``check_current``) the runs the sweep file now gives."""
    if not isinstance(info.get("run_names"), list):
        raise SweepError(f"{sweep_dir}: no {SWEEP_FILE} with the grid of a sweep; run `lfd sweep` first")
    if info.get("state") != "finished":
        raise SweepError(f"{sweep_dir}: the last `lfd sweep` did not finish (state {info.get('state')!r})")
    grid, _, missing = select_runs(rows, info)
    bad = [f"{r['name']} ({r['status']})" for r in grid if r["status"] != "complete"] + [
        f"{n} (not run)" for n in missing
    ]
    if bad:
        raise SweepError(
            f"{sweep_dir}: {len(bad)} run(s) of the grid are not complete, so nothing is published: "
            + ", ".join(bad[:5])
            + (" ..." if len(bad) > 5 else "")
        )
    if check_current:
        source = info.get("source")
        if not source or not Path(source).is_file():
            raise SweepError(f"{sweep_dir}: the sweep file {source!r} of {SWEEP_FILE} is not here to check the runs")
        sweep = load_sweep(source, results_root=sweep_dir.parent)
        keys = {r.name: r.key for r in sweep.runs}
        stale = [
            r["name"]
            for r in grid
            if keys.get(r["name"]) is None or (try_status(sweep_dir / r["name"]) or {}).get("key") != keys[r["name"]]
        ]
        if stale or set(keys) != {r["name"] for r in grid}:
            raise SweepError(
                f"{sweep_dir}: {len(stale) or 'the'} run(s) are not those {source} gives with the code as it is now "
                f"(parameters, notebooks, package code or versions changed"
                + (f": {', '.join(stale[:3])}{' ...' if len(stale) > 3 else ''}" if stale else "")
                + f"); run `lfd sweep {source}` first"
            )
    return grid


def _runs_csv(grid: list[dict], axes: list[str]) -> str:
    """One row per run: name, grid values, every numeric metric (``repr``, so the file gives the same doubles)."""
    names = sorted({m for r in grid for m in r["metrics"]})
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["name", *axes, *names])
    for r in sorted(grid, key=lambda r: r["name"]):
        values = [r["metrics"].get(m, math.nan) for m in names]
        writer.writerow(
            [r["name"], *(r["parameters"].get(a, "") for a in axes)]
            + ["" if not math.isfinite(v) else repr(v) for v in values]
        )
    return buf.getvalue()


def _provenance(sweep_dir: Path, info: dict, grid: list[dict], checked: bool) -> dict:
    """What the published numbers come from; ``None`` where the sweep did not record it (older sweeps)."""
    statuses = [try_status(sweep_dir / r["name"]) or {} for r in grid]
    cache = sweep_dir / CACHE_DIR
    used = {s.get("shared") for s in statuses} - {None}  # the grid's shared stages, not older ones left in _cache
    stages = [s for s in (try_status(cache / name) for name in sorted(used)) if s]
    run_prov = [s.get("provenance") or {} for s in statuses + stages]
    first = run_prov[0] if run_prov else {}
    machine = info.get("machine") or {
        k: first.get(k) for k in ("python", "platform", "host", "cpu_count")
    }  # sweeps before sweep.json held the machine: the runs' record of it
    commits = sorted({str((p.get("git") or {}).get("commit")) for p in run_prov})
    versions = list({json.dumps(p.get("versions"), sort_keys=True): p.get("versions") for p in run_prov}.values())
    source = info.get("source")
    return {
        "sweep": info.get("name"),
        "sweep_file": source,
        "sweep_file_sha256": hashlib.sha256(Path(source).read_bytes()).hexdigest()
        if source and Path(source).is_file()
        else None,
        "git": info.get("git"),
        "run_commits": commits,
        "any_run_dirty": any((p.get("git") or {}).get("dirty") is True for p in run_prov),
        "started": info.get("started"),
        "finished": info.get("finished"),
        "published": provenance.now(),
        "machine": machine,
        "jobs": info.get("jobs"),
        "executor": info.get("executor"),
        "wall_seconds": info.get("wall_seconds"),
        "cpu_seconds": info.get("cpu_seconds"),
        "job_seconds": sum(float((s.get("timing") or {}).get("total") or 0.0) for s in statuses + stages),
        "runs": len(grid),
        "runs_checked_current": checked,
        "shared_stages": len(stages),
        "executed": info.get("executed"),
        "shared_executed": info.get("shared_executed"),
        "skipped": info.get("skipped"),
        "versions": versions[0] if len(versions) == 1 else versions,  # a list when runs had different ones
        "command": info.get("command"),
        "publish_command": provenance.command_line(),
    }


def _duration(seconds) -> str:
    if not isinstance(seconds, (int, float)) or not math.isfinite(seconds):
        return "not recorded"
    minutes, s = divmod(round(seconds), 60)
    return f"{minutes} min {s:02d} s" if minutes else f"{s} s"


def provenance_line(prov: dict) -> str:
    """The provenance in one sentence, as the README and the folder's README give it."""
    git = prov.get("git") or {}
    commit = str(git.get("commit", "unknown"))
    dirty = git.get("dirty")
    state = "clean" if dirty is False else "with uncommitted changes" if dirty is True else "state unknown"
    m = prov.get("machine") or {}
    cpus = m.get("cpu_count")
    redone = ""
    if prov.get("skipped"):
        redone = f" (this invocation executed {prov.get('executed')} of them; {prov['skipped']} were complete)"
    return (
        f"{prov['runs']} runs of `{prov.get('sweep_file')}` at commit `{commit[:7]}` ({state}), finished "
        f"{prov.get('finished')}{redone}; wall time {_duration(prov.get('wall_seconds'))}, CPU time "
        f"{_duration(prov.get('cpu_seconds'))}, {prov.get('jobs')} jobs on "
        f"{f'{cpus} CPUs' if cpus else 'a machine of unrecorded CPU count'} ({m.get('platform')}, "
        f"Python {m.get('python')})."
    )


def _headline(summary_rows: list[dict], spec, group_by: tuple[str, ...], prov: dict, summary_link: str) -> str:
    """The README's block: :data:`HEADLINE`'s columns that summary.md has too (so every cell is one of its cells)."""
    present = {k.rsplit(":", 1)[0] for s in summary_rows for k in s if ":" in k}
    if spec.columns is not None:
        present &= {c.metric for c in spec.columns}
    cols = [c for c in HEADLINE if c.metric in present]
    header = [{"n_components": "K asked"}.get(g, g) for g in group_by] + [c.header for c in cols]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    shown = [s for s in summary_rows if spec.in_headline(s)]
    for s in shown:
        cells = [str(s[g]) for g in group_by]
        cells += [format_value(s.get(f"{c.metric}:mean", math.nan), s.get(f"{c.metric}:std", math.nan)) for c in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(
        [
            f"Mean ± sample std over the runs of a row, one per `{spec.over}`; every column is in "
            f"[summary.md]({summary_link}). Success is "
            "the closed-loop success rate from new starts: goal reached, no contact, within the time limit."
            + (" Rows chosen by the sweep file's `report.headline`; summary.md has every row." if spec.headline else "")
            + (
                " Columns marked lidar: the same starts with a 360° lidar in place of the Kinect's 57° scan."
                if any(".sensors." in c.metric for c in cols)
                else ""
            )
            + (
                " The free-space columns start from the whole free space, not the demonstrations' region: every "
                "cell of notebook 06's success map, at each of its headings."
                if any("grid_success_rate" in c.metric for c in cols)
                else ""
            ),
            "",
            *lines,
            "",
            provenance_line(prov),
            "",
        ]
    )


def _folder_readme(prov: dict, files: list[str], plots: list[str]) -> str:
    lines = [
        f"# Results of the sweep `{prov.get('sweep')}`",
        "",
        "Written by `lfd report <sweep folder> --publish <this folder>` (`make reproduce`), never by hand: the next "
        "publication replaces the whole folder.",
        "",
        provenance_line(prov)
        + f" Published {prov.get('published')}"
        + (
            ", its runs checked to be those the sweep file gives with the code of that commit."
            if prov.get("runs_checked_current")
            else "; its runs were not checked against the code of the publishing commit (an older sweep, "
            "republished knowingly)."
        ),
        "",
        "| file | what |",
        "|---|---|",
    ]
    what = {
        "summary.md": "the report: mean ± std over seeds per row of the grid, failures, where the time goes",
        "summary.csv": "the same for every numeric metric (`<metric>:mean`, `<metric>:std`)",
        RUNS_FILE: "every run: its grid values and every numeric metric as its `metrics.json` holds it",
        PROVENANCE_FILE: "commit, dates, machine, wall and CPU time, dependency versions, commands",
        SWEEP_COPY: "the sweep file the runs were made from",
        HEADLINE_FILE: "the block the project README quotes",
        GRIDS_DIR: "the success maps of the headline's runs, per start over the free space (`lfd.evaluation.grid."
        "GridResult.load`): the runs' free-space columns are their shares",
    }
    lines += [f"| [`{f}`]({f}) | {what.get(f, 'a plot of the report')} |" for f in files]
    lines.append("")
    lines += [f"![{Path(p).stem}]({p})" for p in plots]
    return "\n".join(lines) + "\n"


def publish_results(
    sweep_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    readme: str | os.PathLike | None = None,
    check_current: bool = True,
) -> list[Path]:
    """Publish a finished sweep into ``out_dir`` (see the module docstring) and update ``readme``'s block.

    Parameters
    ----------
    check_current : bool
        Refuse runs whose keys differ from those the sweep file gives now. Off only to republish an old sweep
        knowingly: its provenance still names its own commit.

    Returns
    -------
    list of Path
        The files written (``readme`` last when given).

    Raises
    ------
    SweepError
        One line: a run of the grid is not complete or not current, ``out_dir`` holds files this function did
        not write, ``readme`` has no results block.
    """
    sweep_dir, out_dir = Path(sweep_dir), Path(out_dir)
    info = read_sweep_info(sweep_dir)
    grid = _check_publishable(sweep_dir, info, collect_runs(sweep_dir), check_current)
    if out_dir.exists() and not (out_dir / PROVENANCE_FILE).is_file():
        raise SweepError(f"{out_dir}: exists and was not written by `lfd report --publish`; not replacing it")
    if readme is not None:
        replace_block(Path(readme).read_text(encoding="utf-8"), "", str(readme))  # fail before writing anything

    report = write_report(sweep_dir)
    plots = [p.name for p in report if p.suffix == ".png"]
    spec = report_spec(info)
    axes = list(info.get("grid_axes") or [])
    group_by = spec.axes(axes)
    summary_rows = summarize(grid, group_by)
    prov = _provenance(sweep_dir, info, grid, check_current)
    summary_link = os.path.relpath(out_dir / "summary.md", Path(readme).parent) if readme else "summary.md"
    headline = _headline(summary_rows, spec, group_by, prov, summary_link)

    tmp = out_dir.parent / f"{TMP_PREFIX}{out_dir.name}-{os.getpid()}"
    old = out_dir.parent / f"{TMP_PREFIX}{out_dir.name}-{os.getpid()}-old"
    for leftover in (tmp, old):
        shutil.rmtree(leftover, ignore_errors=True)
    moved_aside = False
    try:
        tmp.mkdir(parents=True)
        for p in report:
            shutil.copy2(p, tmp / p.name)
        atomic_write_text(tmp / RUNS_FILE, _runs_csv(grid, axes))
        maps = [sweep_dir / r["name"] / GRID_FILE for r in grid if spec.in_headline(r["parameters"])]
        for path in (p for p in maps if p.is_file()):
            (tmp / GRIDS_DIR).mkdir(exist_ok=True)
            shutil.copy2(path, tmp / GRIDS_DIR / f"{path.parent.name}.npz")
        atomic_write_text(tmp / PROVENANCE_FILE, json.dumps(prov, indent=2, sort_keys=True) + "\n")
        if prov["sweep_file"] and Path(prov["sweep_file"]).is_file():
            shutil.copy2(prov["sweep_file"], tmp / SWEEP_COPY)
        atomic_write_text(tmp / HEADLINE_FILE, headline)
        files = sorted(p.name for p in tmp.iterdir())
        atomic_write_text(tmp / "README.md", _folder_readme(prov, files, plots))
        if out_dir.exists():
            os.rename(out_dir, old)
            moved_aside = True
        os.rename(tmp, out_dir)
        moved_aside = False
    except BaseException:
        if moved_aside:  # the new folder did not take its place: the old publication goes back
            os.rename(old, out_dir)
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)
    written = sorted(out_dir.iterdir())
    if readme is not None:
        text = replace_block(Path(readme).read_text(encoding="utf-8"), headline, str(readme))
        written.append(atomic_write_text(readme, text))
    return written
