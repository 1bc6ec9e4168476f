"""Two sweeps side by side (``lfd report --compare results/A results/B``): what changed, and whether it matters.

For every row of the report (task and K by default) and every column, the table shows each sweep's mean ± std
over seeds and the difference of the means, ``Δ = mean_B − mean_A``. A difference is flagged as beyond the seed
spread when

    |Δ| > std_A + std_B        (sample standard deviations over seeds, ddof = 1)

that is, when the two ``mean ± std`` intervals of the report do not overlap. This is a rule for reading the
table, not a significance test: with three seeds a t-test has almost no power, and "the intervals the report
shows do not overlap" is what a reader would check by eye. A side with fewer than two runs has no spread, and
the flag says ``n < 2`` instead.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from lfd.sweep.report import (
    INCOMPLETE,
    collect_runs,
    format_value,
    read_sweep_info,
    report_spec,
    select_runs,
    summarize,
)
from lfd.sweep.spec import Column, SweepError

__all__ = ["compare_sweeps", "beyond_spread"]


def beyond_spread(mean_a: float, std_a: float, n_a: int, mean_b: float, std_b: float, n_b: int) -> str:
    """``"yes"``, ``""`` or ``"n < 2"``: whether ``|mean_b − mean_a| > std_a + std_b`` (see the module)."""
    if not (math.isfinite(mean_a) and math.isfinite(mean_b)):
        return ""
    if n_a < 2 or n_b < 2 or not (math.isfinite(std_a) and math.isfinite(std_b)):
        return "n < 2"
    return "yes" if abs(mean_b - mean_a) > std_a + std_b else ""


def _side(sweep_dir: Path, include_all: bool):
    if not sweep_dir.is_dir():
        raise SweepError(f"{sweep_dir}: no such sweep folder")
    info = read_sweep_info(sweep_dir)
    rows, _, _ = select_runs(collect_runs(sweep_dir), info, include_all)
    return info, [r for r in rows if r["status"] != INCOMPLETE]


def _provenance(label: str, sweep_dir: Path, info: dict, rows: list[dict]) -> str:
    git = info.get("git") or {}
    commit = str(git.get("commit", "unknown"))
    dirty = git.get("dirty")
    state = (
        "unknown"
        if commit == "unknown"
        else commit[:10] + (" (dirty)" if dirty is True else " (dirty: unknown)" if dirty == "unknown" else "")
    )
    done = sum(r["status"] == "complete" for r in rows)
    return (
        f"- {label}: `{sweep_dir}`: {done} complete of {len(rows)} runs, commit {state}, "
        f"started {info.get('started', 'unknown')}"
    )


def compare_sweeps(dir_a: str | os.PathLike, dir_b: str | os.PathLike, *, include_all: bool = False) -> str:
    """A markdown comparison of two sweep folders (see the module docstring).

    Rows and columns follow sweep A's report section (every metric either sweep has when it has none); each
    sweep contributes the runs of its own current grid (``include_all``: every folder).
    """
    dir_a, dir_b = Path(dir_a), Path(dir_b)
    info_a, rows_a = _side(dir_a, include_all)
    info_b, rows_b = _side(dir_b, include_all)
    spec = report_spec(info_a)
    grid_axes = info_a.get("grid_axes") or sorted({k for r in rows_a + rows_b for k in r["parameters"]})
    group_by = spec.axes(grid_axes)
    sa = {tuple(s[g] for g in group_by): s for s in summarize(rows_a, group_by)}
    sb = {tuple(s[g] for g in group_by): s for s in summarize(rows_b, group_by)}
    metrics = sorted({k.rsplit(":", 1)[0] for s in list(sa.values()) + list(sb.values()) for k in s if ":" in k})
    columns = [
        c
        for c in (spec.columns if spec.columns is not None else [Column(m, m) for m in metrics])
        if c.metric in metrics
    ]
    keys = list(sa) + [k for k in sb if k not in sa]
    lines = [
        f"# `{dir_a.name}` (A) against `{dir_b.name}` (B)",
        "",
        _provenance("A", dir_a, info_a, rows_a),
        _provenance("B", dir_b, info_b, rows_b),
        "",
        "Mean ± std (sample, ddof=1) over seeds; Δ = B − A; beyond spread: |Δ| > std A + std B.",
        "",
        "| " + " | ".join(list(group_by) + ["metric", "A", "B", "Δ (B − A)", "beyond spread"]) + " |",
        "|" + "---|" * (len(group_by) + 5),
    ]
    n_flagged = 0
    for key in keys:
        a, b = sa.get(key), sb.get(key)
        for col in columns:
            ma, sda = (a or {}).get(f"{col.metric}:mean", math.nan), (a or {}).get(f"{col.metric}:std", math.nan)
            mb, sdb = (b or {}).get(f"{col.metric}:mean", math.nan), (b or {}).get(f"{col.metric}:std", math.nan)
            if not (math.isfinite(ma) or math.isfinite(mb)):
                continue
            delta = mb - ma if math.isfinite(ma) and math.isfinite(mb) else math.nan
            flag = beyond_spread(ma, sda, (a or {}).get("n_runs", 0), mb, sdb, (b or {}).get("n_runs", 0))
            n_flagged += flag == "yes"
            cells = [str(v) for v in key] + [
                col.header,
                format_value(ma, sda) if a else "not in A",
                format_value(mb, sdb) if b else "not in B",
                f"{delta:+.3g}" if math.isfinite(delta) else "–",
                flag,
            ]
            lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"{n_flagged} difference(s) beyond the seed spread.", ""]
    return "\n".join(lines)
