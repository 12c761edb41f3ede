"""One-line verdicts and tables over runs, and their comparison figure."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from canopies_drake.analysis.figures import LIMIT_STYLE, new_axes
from canopies_drake.analysis.runs import RunData
from canopies_drake.analysis.signals import guided_intervals

if TYPE_CHECKING:
    pass

# --- summaries -------------------------------------------------------------------------------


def format_verdict(run: RunData) -> str:
    """The verdict of ``summary.json`` in one line: PASS or FAIL, then every check."""
    verdict = run.summary.get("verdict")
    if not isinstance(verdict, dict):
        return f"{run.name}: no verdict in summary.json"
    checks = ", ".join(f"{k}={v}" for k, v in verdict.items() if k != "pass")
    return f"{run.name}: {'PASS' if verdict.get('pass') else 'FAIL'} ({checks})"


def summary_rows(runs: Sequence[RunData]) -> list[dict]:
    """One flat dict per run of the figures ``compare_runs`` shows (``None`` where absent)."""
    rows = []
    for run in runs:
        s = run.summary
        guided = guided_intervals(run)
        row = {
            "run": run.name,
            "experiment": s.get("experiment"),
            "pass": (s.get("verdict") or {}).get("pass"),
            "simulated_s": s.get("simulated_time_s"),
            "real_time_factor": s.get("real_time_factor"),
            "tick_median_us": s.get("tick_time_median_us"),
            "tick_p99_us": s.get("tick_time_p99_us"),
            "largest_limit_excess": s.get("largest_limit_excess"),
            "guided_s": sum(b - a for a, b in guided) if guided else 0.0,
            "bunches_in_box": (s.get("verdict") or {}).get("bunches_in_box"),
        }
        for task, margin in (s.get("min_cbf_margin_m") or {}).items():
            row[f"min_margin_{task}"] = margin
        rows.append(row)
    return rows


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def summary_table(runs: Sequence[RunData]) -> str:
    """:func:`summary_rows` as a fixed-width text table, one column per run."""
    rows = summary_rows(runs)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    cells = [[k] + [_fmt(r.get(k)) for r in rows] for k in keys]
    widths = [max(len(row[i]) for row in cells) for i in range(len(rows) + 1)]
    return "\n".join(
        "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in cells
    )


def compare_runs(runs: Sequence[RunData], axes: Sequence[Axes] | None = None) -> Figure:
    """The runs' summaries side by side: a table of :func:`summary_rows` (top) and each CBF
    task's smallest margin per run (bottom; below zero means a threshold was crossed)."""
    rows = summary_rows(runs)
    if not rows:
        raise ValueError("compare_runs needs at least one run")
    if axes is None:
        fig = Figure(figsize=(9, 7), layout="constrained")
        axes = fig.subplots(2, 1, height_ratios=[3, 2])
    table_ax, bar_ax = new_axes(axes, 2)
    keys = [k for k in dict.fromkeys(k for r in rows for k in r) if k != "run"]
    table_ax.axis("off")
    table = table_ax.table(
        cellText=[[_fmt(r.get(k)) for r in rows] for k in keys],
        rowLabels=keys,
        colLabels=[r["run"] for r in rows],
        loc="center",
    )
    table.auto_set_font_size(False)
    table.set_fontsize(8)
    tasks = list(dict.fromkeys(k for r in rows for k in r if k.startswith("min_margin_")))
    width = 0.8 / max(len(rows), 1)
    x = np.arange(len(tasks))
    for i, r in enumerate(rows):
        values = [np.nan if r.get(k) is None else r[k] for k in tasks]
        bar_ax.bar(x + (i - (len(rows) - 1) / 2) * width, values, width, label=r["run"])
    bar_ax.axhline(0.0, **LIMIT_STYLE)
    bar_ax.set_xticks(x, [k.removeprefix("min_margin_") for k in tasks])
    bar_ax.set_ylabel("smallest CBF margin h")
    bar_ax.legend(fontsize=8)
    bar_ax.grid(True, axis="y", alpha=0.3)
    fig = table_ax.figure
    fig.suptitle("run summaries")
    return fig
