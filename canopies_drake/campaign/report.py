"""A campaign's text report: what ``canopies-drake report DIR`` prints for a campaign folder
(:func:`format_report`), from the statistics of :mod:`canopies_drake.campaign.stats`.

The report has, in order: the campaign (spec, scenario, runs done and failed); the pass rate
with its 95 % Wilson interval, the help requests per bunch and the wrist camera's retries; pass
and help rates per axis bin; the smallest CBF margin per task; the seconds per bunch; faults
and protective stops; the motion (the largest joint speed over its limit and the command
chatter per run); and the failures with their replay commands.

The statistics' public names are importable from here too (``from
canopies_drake.campaign.report import failures``), as the notebooks and
:mod:`canopies_drake.analysis` do.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import pyarrow as pa

from canopies_drake.campaign.stats import (
    CHOICE_KINDS,
    MARGIN_TOLERANCE,
    VELOCITY_RATIO_TARGET,
    VERDICT_CHECKS,
    AxisInfo,
    Bin,
    Count,
    Distribution,
    Failure,
    Motion,
    Rates,
    WristRetry,
    axes_of,
    axis_bins,
    distribution,
    failures,
    fault_counts,
    floats,
    margin_distributions,
    motion,
    overall_rates,
    rates_by_axis,
    runs_with_faults,
    wilson_interval,
    wrist_retry,
)

__all__ = [
    "CHOICE_KINDS",
    "MARGIN_TOLERANCE",
    "VELOCITY_RATIO_TARGET",
    "VERDICT_CHECKS",
    "AxisInfo",
    "Bin",
    "Count",
    "Distribution",
    "Failure",
    "Motion",
    "Rates",
    "WristRetry",
    "axes_of",
    "axis_bins",
    "distribution",
    "failures",
    "fault_counts",
    "floats",
    "format_report",
    "margin_distributions",
    "motion",
    "overall_rates",
    "rates_by_axis",
    "runs_with_faults",
    "wilson_interval",
    "wrist_retry",
]


# --- the text --------------------------------------------------------------------------------


def _align(rows: list[list[str]], right: Sequence[bool], indent: str = "  ") -> list[str]:
    """Rows of cells as lines, each column as wide as its widest cell."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = []
    for r in rows:
        cells = [
            c.rjust(w) if right[i] else c.ljust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ]
        lines.append((indent + "  ".join(cells)).rstrip())
    return lines


def _pct(x: float) -> str:
    return "-" if math.isnan(x) else f"{100 * x:.1f} %"


def _ratio(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:.3f}"


def _interval(r: Rates) -> str:
    if not r.runs:
        return "-"
    return f"[{100 * r.pass_low:.1f}, {100 * r.pass_high:.1f}] %"


def _rate_cells(r: Rates) -> list[str]:
    return [
        r.label,
        str(r.runs),
        f"{r.passed}",
        _pct(r.pass_rate),
        _interval(r),
        _ratio(r.help_per_bunch),
        _ratio(r.unoccluded_help_per_bunch),
    ]


def _one_line(text: str, width: int = 160) -> str:
    """``text`` on one line (an exception's message may have several), cut to ``width``."""
    text = " ".join(text.split())
    return text if len(text) <= width else text[: width - 3] + "..."


def _mm(x: float) -> str:
    return "-" if math.isnan(x) else f"{1e3 * x:.2f}"


def _s(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:.1f}"


def _count(x: float) -> str:
    return f"{x:.1f}" if x != int(x) else str(int(x))


def _header(
    table: pa.Table, spec: dict, folder: str, spec_name: str | None, recorded: int | None
) -> list[str]:
    """The campaign: its folder, spec, scenario and the runs done, failed and recorded."""
    n = table.num_rows
    fails = failures(table)
    errors = sum(f.error for f in fails)
    lines = [f"campaign {folder}".rstrip()]
    header = []
    if spec_name is not None:
        header.append(["spec", spec_name])
    if spec.get("scenario"):
        extra = [f"seed {spec.get('seed', 0)}"]
        extra += [f"--set {o}" for o in spec.get("overrides") or []]
        header.append(["scenario", f"{spec['scenario']} ({', '.join(extra)})"])
    planned = spec.get("runs")
    done = f"{n} of {planned} done" if planned is not None else f"{n} done"
    header.append(["runs", f"{done}, {len(fails)} failed ({errors} with an error)"])
    if recorded is not None and recorded > n:
        header.append(
            [
                "",
                f"rows.jsonl records {recorded}: a session is running or was stopped before "
                "it rewrote results.parquet",
            ]
        )
    return lines + _align(header, [False, False])


def _wrist_line(w: WristRetry) -> str:
    """The wrist camera's retries for bunches hidden from the head camera only, and for
    unoccluded ones a neighbour's leaf hides from it."""
    if not w.runs:
        return "wrist retry: not counted (no harvest run with the wrist columns)"
    line = (
        f"wrist retry: {w.head_only} bunches hidden from the head camera only ({w.runs} runs), "
        f"{w.found_by_wrist} found by the wrist camera, {w.help_requests_head_only} help "
        "requests for them"
    )
    if w.shaded_runs:
        line += (
            f"; {w.shaded} unoccluded bunches hidden from it by a neighbour's leaf "
            f"({w.shaded_runs} runs), {w.help_requests_shaded} help requests for them"
        )
    return line


def _totals(table: pa.Table) -> list[str]:
    """The pass rate, the help requests per bunch and the wrist retries."""
    total = overall_rates(table)
    lines = [
        f"passed {total.passed} of {total.runs} runs = {_pct(total.pass_rate)}, "
        f"95 % Wilson interval {_interval(total)}"
    ]
    if total.bunches:
        lines.append(
            f"help requests {_ratio(total.help_per_bunch)} per bunch ({total.help_requests} for "
            f"{total.bunches} bunches); for unoccluded bunches "
            f"{_ratio(total.unoccluded_help_per_bunch)} per bunch "
            f"({total.unoccluded_help_requests} for {total.unoccluded_bunches})"
        )
    else:
        lines.append("help requests: none counted (no harvest run of a row with bunches)")
    lines.append(_wrist_line(wrist_retry(table)))
    return lines


def _by_axis(table: pa.Table, spec: dict, bins: int) -> list[str]:
    """Pass and help rates per axis bin (no lines without axes)."""
    by_axis = rates_by_axis(table, spec, bins)
    if not by_axis:
        return []
    kinds = {a.path: a.kind for a in axes_of(table, spec)}
    lines = [
        "",
        "by axis (passed: its 95 % Wilson interval; help: requests per bunch; "
        "unoccl.: per unoccluded bunch)",
    ]
    head = ["bin", "runs", "passed", "rate", "95 % interval", "help", "unoccl."]
    for path, rows in by_axis.items():
        kind = kinds.get(path)
        binned = any(r.label.startswith("[") for r in rows)
        how = "quantile bins" if binned else "per value"
        lines.append(f"  {path}  ({kind + ', ' if kind else ''}{how})")
        lines += _align(
            [head] + [_rate_cells(r) for r in rows],
            [False, True, True, True, True, True, True],
            indent="    ",
        )
    return lines


def _margins_and_seconds(table: pa.Table) -> list[str]:
    """The smallest CBF margin per task [mm] and the seconds per bunch [s]."""
    lines = [
        "",
        "smallest CBF margin per run [mm; joint limits: mm or mrad], violations below -1 mm",
    ]
    rows = [["task", "runs", "min", "p1", "median", "below -1 mm"]]
    for task, d in margin_distributions(table).items():
        rows.append([task, str(d.n), _mm(d.min), _mm(d.p1), _mm(d.median), str(d.below)])
    lines += _align(rows, [False, True, True, True, True, True])
    d = distribution(floats(table, "seconds_per_bunch"))
    lines += ["", "seconds per bunch [s, simulated]"]
    if d.n:
        lines += _align(
            [
                ["runs", "min", "p10", "median", "p90", "max"],
                [str(d.n), _s(d.min), _s(d.p10), _s(d.median), _s(d.p90), _s(d.max)],
            ],
            [True] * 6,
        )
    else:
        lines.append("  no run put a bunch in the box")
    return lines


def _faults(table: pa.Table) -> list[str]:
    """Fault onsets per kind and the protective stops."""
    counts = fault_counts(table)
    faults = [c for c in counts if c.name.startswith("fault_")]
    total_faults = sum(c.total for c in faults)
    lines = [
        "",
        f"faults: {_count(total_faults)} onsets in {runs_with_faults(table)} runs"
        if total_faults
        else "faults: none",
    ]
    if total_faults:
        rows = [["kind", "onsets", "runs"]]
        rows += [
            [c.name.removeprefix("fault_"), _count(c.total), str(c.runs)] for c in faults if c.total
        ]
        lines += _align(rows, [False, True, True])
    stops = {c.name: c for c in counts}
    lines.append(
        f"protective stops: {_count(stops['protective_stops'].total)} in "
        f"{stops['protective_stops'].runs} runs, {stops['protective_stop_s'].total:.1f} s "
        f"stopped, {_count(stops['stopped_at_end'].total)} runs ended stopped"
    )
    return lines


def _per_s(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:.2f}"


def _fastest(m: Motion) -> str:
    """``run N (joint)`` of the largest speed ratio, ``-`` without one."""
    if m.fastest_run is None:
        return "-"
    return f"run {m.fastest_run}" + (f" ({m.fastest_joint})" if m.fastest_joint else "")


def _motion(m: Motion) -> list[str]:
    """The largest joint speed over its limit per run (min, median, p99, max, runs past
    :data:`VELOCITY_RATIO_TARGET`, the fastest run and its joint) and the chatter per run
    [reversals/s] with the command named most often among the most chattering runs."""
    v, c = m.velocity_ratio, m.chatter
    if not v.n and not c.n:
        return ["", "motion: no run has motion figures (no harvest or lab run, or an older table)"]
    target = f"{VELOCITY_RATIO_TARGET:g}"
    lines = [
        "",
        "motion: largest measured joint speed over its velocity limit per run (torso and arms; "
        f"target at most {target})",
    ]
    lines += _align(
        [
            ["runs", "min", "median", "p99", "max", f"above {target}", "fastest"],
            [
                str(v.n),
                _ratio(v.min),
                _ratio(v.median),
                _ratio(v.p99),
                _ratio(v.max),
                str(v.above),
                _fastest(m),
            ],
        ],
        [True] * 6 + [False],
    )
    worst = "-"
    if m.worst_command is not None:
        worst = f"{m.worst_command} ({m.worst_command_runs} of {m.worst_runs})"
    lines += [
        "",
        "motion: command chatter per run [reversals/s of the command that reverses most]",
    ]
    lines += _align(
        [
            ["runs", "median", "p99", "max", "most frequent in the worst runs"],
            [str(c.n), _per_s(c.median), _per_s(c.p99), _per_s(c.max), worst],
        ],
        [True, True, True, True, False],
    )
    return lines


def _failures(fails: list[Failure], folder: str, max_failures: int) -> list[str]:
    """At most ``max_failures`` failures, those with an ``error`` first, with their replays."""
    if not fails:
        return ["", "failures: none"]
    shown = sorted(fails, key=lambda f: (not f.error, f.run))[:max_failures]
    lines = ["", f"failures ({len(fails)}; those with an error first)"]
    if any(f.run_folder for f in shown):
        where = folder or "DIR"
        lines.append(f"  (a run folder's own report: canopies-drake report {where}/FOLDER)")
    rows = [["run", "folder", "reason"]]
    for f in shown:
        rows.append([f"{f.run:06d}", f.run_folder or "-", _one_line(f.reason)])
    aligned = _align(rows, [False, False, False])
    lines.append(aligned[0])
    for f, line in zip(shown, aligned[1:], strict=True):
        lines.append(line)
        if f.replay:
            lines.append(f"          {f.replay}")
    if len(fails) > len(shown):
        lines.append(
            f"  ... and {len(fails) - len(shown)} more (the rows with passed = false in "
            "results.parquet)"
        )
    return lines


def format_report(
    table: pa.Table,
    spec: dict | None = None,
    *,
    folder: str = "",
    spec_name: str | None = None,
    recorded: int | None = None,
    max_failures: int = 10,
    bins: int = 4,
) -> str:
    """The campaign report as plain text (the module docstring lists its sections), with at most
    ``max_failures`` failures (those with an ``error`` first) and their replay commands.
    ``spec`` is ``campaign.yaml``'s data, ``spec_name`` the spec file it matches, ``recorded``
    the rows of ``rows.jsonl`` (said when the table holds fewer: a session is running or was
    killed)."""
    spec = spec or {}
    lines = _header(table, spec, folder, spec_name, recorded)
    lines += [""] + _totals(table)
    lines += _by_axis(table, spec, bins)
    lines += _margins_and_seconds(table)
    lines += _faults(table)
    lines += _motion(motion(table))
    lines += _failures(failures(table), folder, max_failures)
    return "\n".join(lines)
