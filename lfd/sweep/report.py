"""The report of a sweep: ``summary.csv``, ``summary.md`` and plots, from the run folders' ``metrics.json``.

The table's rows, columns and plots come from the sweep file's ``report:`` section (:class:`~lfd.sweep.spec.ReportSpec`,
saved in ``sweep.json`` by the runner), or from the metrics themselves when it has none.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import statistics
from pathlib import Path

from lfd.io import all_or_nothing, atomic_write_text
from lfd.optional import require
from lfd.pipeline.artifacts import save_figure
from lfd.sweep.layout import (
    CACHE_DIR,
    METRICS_FILE,
    PARAMETERS_FILE,
    RUNNING_FILE,
    STATUS_FILE,
    SWEEP_FILE,
    metrics_problem,
    try_status,
)
from lfd.sweep.lock import live_holder
from lfd.sweep.spec import Column, ReportSpec, SweepError

__all__ = [
    "collect_runs",
    "summarize",
    "write_report",
    "select_runs",
    "read_sweep_info",
    "check_sweep_folder",
    "run_problems",
    "sweep_state",
]


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, f"{key}."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool) or isinstance(v, bool):
            out[key] = float(v)
    return out


#: Row states besides "complete" and "failed": a folder without a final run.json (never finished: interrupted, or
#: still running), an unreadable run.json, a complete run whose metrics.json is missing or unreadable, and one whose
#: metrics are not finite numbers (NaN or infinite: lfd writes an undefined metric as null) or hold no number.
INCOMPLETE, UNREADABLE, BAD_METRICS, NONFINITE = "incomplete", "unreadable", "metrics unreadable", "metrics not finite"


def _read_json(path: Path):
    """(value, None) or (None, why it cannot be read)."""
    try:
        return json.loads(path.read_text()), None
    except FileNotFoundError:
        return None, f"{path.name} is missing"
    except OSError as exc:
        return None, f"{path.name} is unreadable ({exc.strerror})"
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        return None, f"{path.name} is not valid JSON ({exc})"


def read_sweep_info(sweep_dir: str | os.PathLike) -> dict:
    """``sweep.json`` of a sweep folder (written by ``lfd sweep``), empty when missing or unreadable."""
    info, _ = _read_json(Path(sweep_dir) / SWEEP_FILE)
    return info if isinstance(info, dict) else {}


def check_sweep_folder(sweep_dir: str | os.PathLike) -> Path:
    """``sweep_dir`` if it is a sweep folder (it holds the ``sweep.json`` that ``lfd sweep`` writes when it starts).

    Raises
    ------
    SweepError
        One line saying what the folder is instead: missing, a file, a run folder or a shared stage (and the
        sweep folder to give), a sweep's ``_cache``, a results folder of several sweeps (and one of them), a
        folder without ``sweep.json``, or an unreadable ``sweep.json``.
    """
    d = Path(sweep_dir)
    if not d.exists():
        raise SweepError(f"{d}: no such sweep folder")
    if not d.is_dir():
        raise SweepError(f"{d}: is a file, not a sweep folder")
    if (d / SWEEP_FILE).exists():
        info, why = _read_json(d / SWEEP_FILE)
        if not isinstance(info, dict):
            raise SweepError(f"{d / SWEEP_FILE}: {why or 'does not hold a JSON object'}; run `lfd sweep` again")
        return d
    parent = d.resolve().parent
    if (d / STATUS_FILE).exists():
        if parent.name == CACHE_DIR:
            what, sweep = "a shared stage of a sweep", parent.parent
        else:
            what, sweep = "a run folder", parent
        raise SweepError(f"{d}: is {what} (it holds {STATUS_FILE}), not a sweep folder; give its sweep folder {sweep}")
    if d.resolve().name == CACHE_DIR:
        raise SweepError(
            f"{d}: is a sweep's cache of shared stages, not a sweep folder; give its sweep folder {parent}"
        )
    try:
        sweeps = sorted(c.name for c in d.iterdir() if (c / SWEEP_FILE).is_file())
    except OSError:
        sweeps = []
    if sweeps:
        raise SweepError(
            f"{d}: is a results folder of {len(sweeps)} sweep(s) ({', '.join(sweeps[:5])}"
            f"{', ...' if len(sweeps) > 5 else ''}), not a sweep folder; give one of them, e.g. {d / sweeps[0]}"
        )
    raise SweepError(f"{d}: not a sweep folder (no {SWEEP_FILE}, which `lfd sweep` writes when it starts)")


def sweep_state(sweep_dir: str | os.PathLike, info: dict) -> str | None:
    """One sentence when the last ``lfd sweep`` on this folder did not finish (or is still running), else None."""
    state = info.get("state")
    if state in (None, "finished"):
        return None
    holder = live_holder(sweep_dir)
    if state == "running" and holder is not None:
        return f"a sweep is running on this folder (PID {holder.get('pid', '?')}, started {info.get('started')})"
    if state == "running":
        return (
            f"the last `lfd sweep` (started {info.get('started')}) stopped before it finished, without saying "
            f"why (killed, or its disk full)"
        )
    why = f": {info['error']}" if info.get("error") else ""
    return f"the last `lfd sweep` (started {info.get('started')}) did not finish: {state}{why}"


def collect_runs(sweep_dir: str | os.PathLike) -> list[dict]:
    """Every run folder of a sweep, readable or not.

    Returns
    -------
    list of dict
        ``{"name", "status", "parameters", "metrics" (flat), "timing", "shared", "error", "problem"}``, sorted by
        name. ``status`` is ``complete``, ``failed``, or one of :data:`INCOMPLETE`, :data:`UNREADABLE`,
        :data:`BAD_METRICS`, with ``problem`` saying what is wrong.
    """
    sweep_dir = check_sweep_folder(sweep_dir)
    running = live_holder(sweep_dir) is not None
    rows = []
    for d in sorted(p for p in sweep_dir.iterdir() if p.is_dir() and not p.name.startswith((".", "_"))):
        params, _ = _read_json(d / PARAMETERS_FILE)
        row = {
            "name": d.name,
            "status": None,
            "parameters": params if isinstance(params, dict) else {},
            "metrics": {},
            "timing": {},
            "shared": None,
            "error": None,
            "problem": None,
        }
        st, why = _read_json(d / STATUS_FILE)
        if (d / RUNNING_FILE).exists():
            row.update(
                status=INCOMPLETE,
                problem="still running"
                if running
                else "interrupted before it finished (the next `lfd sweep` removes it and redoes the run)",
            )
        elif st is None and not (d / STATUS_FILE).exists():
            row.update(status=INCOMPLETE, problem="no run.json (interrupted, or still running)")
        elif not isinstance(st, dict):
            row.update(status=UNREADABLE, problem=why or "run.json does not hold a JSON object")
        else:
            row.update(
                status=st.get("status"), timing=st.get("timing") or {}, shared=st.get("shared"), error=st.get("error")
            )
            if row["status"] == "complete":
                metrics, why = _read_json(d / METRICS_FILE)
                if not isinstance(metrics, dict):
                    row.update(status=BAD_METRICS, problem=why or metrics_problem(metrics))
                elif metrics_problem(metrics):
                    row.update(status=NONFINITE, problem=metrics_problem(metrics))
                else:
                    row["metrics"] = _flatten(metrics)
        rows.append(row)
    return rows


def _hashable(value):
    """A parameter's value as a dict key: lists and mappings (``variables: [t, position]``) by their JSON text."""
    if isinstance(value, (list, dict)):
        return json.dumps(value, sort_keys=True)
    return value


def _sort_key(value):
    return (isinstance(value, str), value if not isinstance(value, str) else 0, str(value))


def summarize(rows: list[dict], group_by: tuple[str, ...]) -> list[dict]:
    """Mean and sample std (ddof=1; NaN for one run) over runs of every metric, per ``group_by`` values."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        key = tuple(_hashable(r["parameters"].get(g)) for g in group_by)
        groups.setdefault(key, []).append(r)
    out = []
    for key in sorted(groups, key=lambda k: tuple(_sort_key(v) for v in k)):
        members = groups[key]
        done = [r for r in members if r["status"] == "complete"]
        entry = dict(zip(group_by, key))
        entry["n_runs"] = len(done)
        entry["n_failed"] = len(members) - len(done)
        names = sorted({m for r in done for m in r["metrics"]})
        for m in names:
            vals = [r["metrics"][m] for r in done if m in r["metrics"] and math.isfinite(r["metrics"][m])]
            entry[f"{m}:mean"] = statistics.fmean(vals) if vals else math.nan
            entry[f"{m}:std"] = statistics.stdev(vals) if len(vals) > 1 else math.nan
        out.append(entry)
    return out


def format_value(mean: float, std: float) -> str:
    if mean is None or not math.isfinite(mean):
        return "–"
    if std is None or not math.isfinite(std):
        return f"{mean:.3g}"
    return f"{mean:.3g} ± {std:.2g}"


def report_spec(info: dict) -> ReportSpec:
    return ReportSpec.from_json(info.get("report") or {})


def select_runs(rows: list[dict], info: dict, include_all: bool = False) -> tuple[list, list, list]:
    """Split a sweep folder's rows by the grid of its last sweep (``sweep.json``'s ``run_names``).

    Returns
    -------
    (rows, others, missing)
        The rows to tabulate (the current grid's; every row with ``include_all`` or without a recorded grid), the
        rows of folders not in the current grid, and the names of the grid's runs that have no folder.
    """
    names = info.get("run_names")
    if not isinstance(names, list):
        return rows, [], []
    grid = {str(n) for n in names}
    present = {r["name"] for r in rows}
    others = [r for r in rows if r["name"] not in grid]
    missing = [str(n) for n in names if str(n) not in present]
    return (rows if include_all else [r for r in rows if r["name"] in grid]), others, missing


def run_problems(sweep_dir: str | os.PathLike, *, include_all: bool = False) -> list[str]:
    """One line per run of the sweep's grid (every folder with ``include_all``) that is not complete with finite
    metrics: ``<run folder>: <what is wrong>``, sorted by run; empty when every run is usable.

    Raises
    ------
    SweepError
        ``sweep_dir`` is not a sweep folder (:func:`check_sweep_folder`).
    """
    sweep_dir = Path(sweep_dir)
    rows, _, missing = select_runs(collect_runs(sweep_dir), read_sweep_info(sweep_dir), include_all)
    lines = []
    for r in rows:
        where = sweep_dir / r["name"]
        if r["status"] == "complete":
            continue
        if r["status"] == "failed":
            e = r.get("error") or {}
            at = f"{e.get('notebook')} cell {e.get('cell')}" if e.get("notebook") else "the runner"
            evalue = str(e.get("evalue") or "").strip().splitlines()
            lines.append(f"{where}: failed in {at}: {e.get('ename')}: {evalue[0] if evalue else ''}".rstrip(": "))
        else:
            lines.append(f"{where}: {r['problem'] or r['status']}")
    lines += [f"{sweep_dir / name}: not run yet" for name in missing]
    return sorted(lines)


def write_report(sweep_dir: str | os.PathLike, *, include_all: bool = False) -> list[Path]:
    """Aggregate a sweep folder into ``summary.csv``, ``summary.md`` and the plots its report spec asks for.

    Rows, columns and plots follow the ``report`` section that the last ``lfd sweep`` saved in ``sweep.json``
    (:class:`~lfd.sweep.spec.ReportSpec`): by default one row per value of every grid axis but ``seed``, and one
    column per numeric metric. ``summary.csv`` holds every numeric metric whatever the columns.

    Only the runs of the last sweep's grid are tabulated; folders of other grids are listed as such
    (``include_all`` tabulates them too). A run that cannot be read (no or corrupt ``run.json``, a complete run
    with a missing or corrupt ``metrics.json``, or metrics that are not finite) is a line under "Problems", and
    counts as failed in its row. The files land together or not at all (:func:`lfd.io.all_or_nothing`).

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    SweepError
        ``sweep_dir`` is not a sweep folder (:func:`check_sweep_folder`), or holds no runs.
    """
    with all_or_nothing():
        return _write_report(Path(sweep_dir), include_all)


def _write_report(sweep_dir: Path, include_all: bool) -> list[Path]:
    every = collect_runs(sweep_dir)
    info = read_sweep_info(sweep_dir)
    rows, others, missing = select_runs(every, info, include_all)
    if not every and not missing:
        raise SweepError(f"{sweep_dir}: holds no runs")
    spec = report_spec(info)
    grid_axes = info["grid_axes"] if "grid_axes" in info else sorted({k for r in every for k in r["parameters"]})
    group_by = spec.axes(grid_axes)
    tabulated = [r for r in rows if r["status"] != INCOMPLETE]
    summary = summarize(tabulated, group_by)
    metric_names = sorted({k.rsplit(":", 1)[0] for s in summary for k in s if ":" in k})
    header = list(group_by) + ["n_runs", "n_failed"] + [f"{m}:{s}" for m in metric_names for s in ("mean", "std")]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for s in summary:
        writer.writerow(
            ["" if (isinstance(s.get(h), float) and not math.isfinite(s[h])) else s.get(h, "") for h in header]
        )
    written = [atomic_write_text(sweep_dir / "summary.csv", buf.getvalue())]

    columns = spec.columns if spec.columns is not None else tuple(Column(m, m) for m in metric_names)
    cols = [c for c in columns if c.metric in metric_names]
    lines = [f"# Sweep `{info.get('name', sweep_dir.name)}`", ""]
    n_done = sum(r["status"] == "complete" for r in tabulated)
    not_run = len(missing) + sum(r["status"] == INCOMPLETE for r in rows)
    scope = f", including {len(others)} not in the current grid" if include_all and others else ""
    lines.append(
        f"{n_done} complete and {len(tabulated) - n_done} failed runs{scope}"
        + (f"; {not_run} of the grid not run yet" if not_run else "")
        + f"; mean ± std (sample, ddof=1) over {spec.over}."
    )
    lines.append("")
    state = sweep_state(sweep_dir, info)
    if state:
        lines += [f"**Not finished:** {state}; `lfd sweep` with the same file finishes it.", ""]
    lines += _table(summary, group_by, cols)
    failed = [r for r in tabulated if r["status"] == "failed"]
    if failed:
        lines += ["## Failed runs", ""]
        for r in failed:
            e = r.get("error") or {}
            lines.append(
                f"- `{r['name']}`: {e.get('notebook')} cell {e.get('cell')}: {e.get('ename')}: "
                f"{str(e.get('evalue', '')).splitlines()[0] if e.get('evalue') else ''}"
            )
        lines.append("")
    problems = [f"- `{r['name']}`: {r['problem']}" for r in rows if r["problem"]]
    problems += [f"- `{name}`: not run yet" for name in missing]
    if problems:
        lines += ["## Problems", "", "The next `lfd sweep` redoes these runs.", ""] + problems + [""]
    if others and not include_all:
        lines += [
            "## Not in the current grid",
            "",
            f"{len(others)} folder(s) from an earlier grid of this sweep, left out of the table "
            f"(`lfd report --all` includes them): " + ", ".join(f"`{r['name']}`" for r in others),
            "",
        ]
    lines += _timing_section(sweep_dir, rows, info)
    plots = [p for p in (_plot(sweep_dir, summary, group_by, plot) for plot in spec.plots) if p is not None]
    written += plots
    if plots:
        lines += ["## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots] + [""]
    written.insert(1, atomic_write_text(sweep_dir / "summary.md", "\n".join(lines)))
    return written


def _table(summary: list[dict], group_by: tuple[str, ...], cols) -> list[str]:
    """The markdown table: one row per group, ``mean ± std`` per column."""
    lines = [
        "| " + " | ".join(list(group_by) + ["runs"] + [c.header for c in cols]) + " |",
        "|" + "---|" * (len(group_by) + 1 + len(cols)),
    ]
    for s in summary:
        cells = [str(s[g]) for g in group_by] + [
            f"{s['n_runs']}" + (f" (+{s['n_failed']} failed)" if s["n_failed"] else "")
        ]
        cells += [format_value(s.get(f"{c.metric}:mean"), s.get(f"{c.metric}:std")) for c in cols]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def _timing_section(sweep_dir: Path, rows: list[dict], info: dict) -> list[str]:
    """Where the time goes: mean seconds per notebook over runs and shared stages."""
    per_nb: dict[str, list[float]] = {}
    kernel, imports, totals = [], [], []
    stages = []
    cache = sweep_dir / CACHE_DIR
    if cache.is_dir():
        for d in sorted(cache.iterdir()):
            st = try_status(d)
            if st:
                stages.append(st.get("timing", {}))
    for t in [r["timing"] for r in rows] + stages:
        for nb, s in (t.get("notebooks") or {}).items():
            per_nb.setdefault(nb, []).append(s)
        if "kernel_start" in t:
            kernel.append(t["kernel_start"])
        if "import_shared" in t:
            imports.append(t["import_shared"])
        if t.get("total"):
            totals.append(t["total"])
    if not totals:
        return []
    lines = ["## Where the time goes", ""]
    if info.get("wall_seconds") is not None:
        lines.append(
            f"Last `lfd sweep`: {info['wall_seconds']:.1f} s wall time with {info.get('jobs')} jobs on "
            f"{info.get('executor')}; {info.get('executed')} runs and {info.get('shared_executed')} shared "
            f"stages executed, {info.get('skipped')} skipped as complete."
        )
        lines.append("")
    lines += ["| step | count | mean [s] | total [s] |", "|---|---|---|---|"]
    for name, vals in [("kernel start", kernel), ("copy shared stage", imports)] + sorted(per_nb.items()):
        if vals:
            lines.append(f"| {name} | {len(vals)} | {statistics.fmean(vals):.2f} | {sum(vals):.1f} |")
    lines.append(f"| whole job | {len(totals)} | {statistics.fmean(totals):.2f} | {sum(totals):.1f} |")
    lines += [
        "",
        "Times are of the last execution of each run folder (summed over workers, so the total exceeds "
        "the wall time when jobs run in parallel).",
        "",
    ]
    return lines


def _plot(sweep_dir: Path, summary: list[dict], group_by: tuple[str, ...], plot) -> Path | None:
    """One plot of the report spec: the mean ± std of ``plot.metric`` against ``plot.x``, one series per value of
    the other grouping parameters; None when no group has that metric or ``x`` is not a grouping parameter."""
    if plot.x not in group_by or not any(f"{plot.metric}:mean" in s for s in summary):
        return None
    matplotlib = require("matplotlib")
    matplotlib.use("Agg")
    plt = require("matplotlib.pyplot")

    metric, x = plot.metric, plot.x
    others = [g for g in group_by if g != x]
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    series: dict[tuple, list[dict]] = {}
    for s in summary:
        series.setdefault(tuple(s[g] for g in others), []).append(s)

    def spread(s):
        e = s.get(f"{metric}:std", math.nan)
        return 0.0 if not math.isfinite(e) else e

    for label, members in series.items():
        numeric = sorted(
            (s for s in members if isinstance(s[x], (int, float)) and not isinstance(s[x], bool)), key=lambda s: s[x]
        )
        line = ax.errorbar(
            [s[x] for s in numeric],
            [s.get(f"{metric}:mean", math.nan) for s in numeric],
            yerr=[spread(s) for s in numeric],
            marker="o",
            capsize=3,
            label=" ".join(map(str, label)) or "runs",
        )
        for s in members:
            if s in numeric or f"{metric}:mean" not in s or plot.x_metric is None:
                continue
            at = s.get(f"{plot.x_metric}:mean", math.nan)
            if math.isfinite(at):
                ax.errorbar(
                    [at],
                    [s[f"{metric}:mean"]],
                    yerr=[spread(s)],
                    marker="*",
                    markersize=12,
                    capsize=3,
                    color=line.lines[0].get_color(),
                    linestyle="none",
                    label=f"{' '.join(map(str, label))} {s[x]} (mean {at:.1f})".strip(),
                )
    ax.set_xlabel(x)
    ax.set_ylabel(plot.ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = save_figure(fig, sweep_dir, plot.file, subdir=None)
    plt.close(fig)
    return path
