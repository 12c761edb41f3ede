"""A campaign's statistics and its text report (numpy and pyarrow only): what
``canopies-drake report DIR`` prints for a campaign folder.

* the pass rate with its 95 % Wilson score interval (:func:`wilson_interval`);
* pass and help-request rates per axis bin (:func:`axis_bins`, :func:`rates_by_axis`):
  ``uniform``, ``log_uniform`` and ``integers`` axes in quantile bins, ``choice`` and
  ``choice_text`` axes one bin per value;
* the distributions of the smallest CBF margin per task and of the seconds per bunch
  (:func:`distribution`), fault and protective-stop totals, and the failures with their replay
  commands (:func:`failures`).

Every function takes the results table (:func:`canopies_drake.analysis.load_campaign`) and,
where the axes matter, the campaign's spec as plain YAML data (``DIR/campaign.yaml``, or None:
then the axes are the table's columns between ``run`` and the results, and their kind is
guessed from their values). A column missing from a table (one written before it existed)
reads as nulls.

Help-request rates are per bunch, over the runs that count help requests (harvest runs without
an ``error``): help requests over the bunches in their rows, and the requests for a bunch no
leaf hides (``help_requests - help_requests_occluded``) over such bunches
(``bunches_present - bunches_occluded``). The first follows the leaves; the second is the
perception failing on a bunch it should have seen.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from canopies_drake.campaign.results import CBF_TASKS, FAULT_KINDS, RESULT_COLUMNS

#: The safety verdict's tolerance on every CBF margin [m]: a margin below it is a violation.
MARGIN_TOLERANCE = -1e-3
#: Verdict columns, and how a failed one reads in a failure's reason.
VERDICT_CHECKS = {
    "all_bunches_in_box": "not all bunches in box",
    "finished": "not finished",
    "safety_respected": "safety not respected",
    "no_faults": "faults",
    "help_sequence_ok": "help sequence broken",
}
CHOICE_KINDS = ("choice", "choice_text")


# --- statistics ------------------------------------------------------------------------------


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion: ``successes`` of ``n`` trials.

    With ``p = successes / n`` and ``z`` the standard normal quantile of ``(1 + confidence) / 2``
    (1.96 for 95 %)::

        centre = (p + z²/2n) / (1 + z²/n)
        half   = z / (1 + z²/n) · sqrt(p (1 - p) / n + z²/4n²)

    Unlike the normal approximation ``p ± z sqrt(p (1 - p) / n)`` it stays in [0, 1] and is not
    empty at 0 or n successes (0 of 10: [0, 0.278]). Returns ``(low, high)``; (0, 1) for n = 0.
    """
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"expected 0 <= successes <= n, got {successes} of {n}")
    if not 0 < confidence < 1:
        raise ValueError(f"expected a confidence in (0, 1), got {confidence}")
    if n == 0:
        return 0.0, 1.0
    z = statistics.NormalDist().inv_cdf((1 + confidence) / 2)
    p = successes / n
    denominator = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def floats(table: pa.Table, name: str) -> np.ndarray:
    """Column ``name`` as float64 (bools as 0 / 1), NaN for nulls and for a missing column."""
    if name not in table.column_names:
        return np.full(table.num_rows, np.nan)
    return np.asarray(table.column(name).cast(pa.float64()).to_numpy(), dtype=float)


def _values(table: pa.Table, name: str) -> list:
    if name not in table.column_names:
        return [None] * table.num_rows
    return table.column(name).to_pylist()


@dataclass
class Distribution:
    """Summary of one column over the runs that have a value (``n``; ``missing`` have none):
    smallest, 1st, 10th, 50th, 90th percentile, largest, and how many are below ``threshold``
    (None without one). Percentiles interpolate linearly (numpy's default); NaN when n = 0."""

    n: int
    missing: int
    min: float
    p1: float
    p10: float
    median: float
    p90: float
    max: float
    below: int | None = None


def distribution(values: np.ndarray, threshold: float | None = None) -> Distribution:
    """The :class:`Distribution` of ``values`` (NaN: no value)."""
    values = np.asarray(values, dtype=float)
    x = values[np.isfinite(values)]
    below = None if threshold is None else int(np.sum(x < threshold))
    if x.size == 0:
        nan = float("nan")
        return Distribution(0, values.size, nan, nan, nan, nan, nan, nan, below)
    p1, p10, p50, p90 = (float(v) for v in np.percentile(x, [1, 10, 50, 90]))
    return Distribution(
        int(x.size),
        int(values.size - x.size),
        float(x.min()),
        p1,
        p10,
        p50,
        p90,
        float(x.max()),
        below,
    )


def margin_distributions(table: pa.Table) -> dict[str, Distribution]:
    """Per CBF task, the distribution of the runs' smallest margins [m; rad or m for joint
    limits], counting those below :data:`MARGIN_TOLERANCE`."""
    return {
        task: distribution(floats(table, f"min_cbf_margin_{task}"), MARGIN_TOLERANCE)
        for task in CBF_TASKS
    }


# --- axes and bins ---------------------------------------------------------------------------


@dataclass
class AxisInfo:
    """A varied column: its ``path`` (the column name), its distribution ``kind`` (``None`` if
    unknown) and, for a choice, the values in the spec's order."""

    path: str
    kind: str | None = None
    choices: list | None = None


def axes_of(table: pa.Table, spec: dict | None = None) -> list[AxisInfo]:
    """The campaign's axes, from ``spec`` (``campaign.yaml`` as plain data) if given, else the
    table's columns that are neither ``run`` nor a result column."""
    if spec and spec.get("axes"):
        out = []
        for axis in spec["axes"]:
            kind = next(
                (
                    k
                    for k in ("choice", "choice_text", "uniform", "log_uniform", "integers")
                    if axis.get(k) is not None
                ),
                None,
            )
            choices = list(axis[kind]) if kind in CHOICE_KINDS else None
            out.append(AxisInfo(str(axis["path"]), kind, choices))
        return [a for a in out if a.path in table.column_names]
    known = {"run", *RESULT_COLUMNS}
    return [AxisInfo(name) for name in table.column_names if name not in known]


@dataclass
class Bin:
    """Rows of one axis bin: ``label`` (``[lo, hi)``, the last ``[lo, hi]``, or the value),
    ``value`` (where to plot it: the median of its values, or the value) and ``mask``."""

    label: str
    value: float | str
    mask: np.ndarray


def _labels(edges: Sequence[float], integers: bool) -> list[str]:
    """The shortest labels (3 significant digits or more) that tell adjacent edges apart."""
    if integers:
        return [str(int(e)) for e in edges]
    for digits in range(3, 10):
        labels = [f"{e:.{digits}g}" for e in edges]
        if len(set(labels)) == len(labels):
            return labels
    return [repr(float(e)) for e in edges]


def _text(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def axis_bins(values: Sequence, axis: AxisInfo, bins: int = 4) -> list[Bin]:
    """The bins of one axis over the rows' ``values`` (None: no value, in no bin).

    ``choice`` and ``choice_text`` axes, strings, and numbers with at most ``bins`` distinct
    values: one bin per value (the spec's order, then any other value sorted). Other numbers:
    ``bins`` bins between quantiles (``numpy.quantile``, linear), each ``[lo, hi)`` but the last
    ``[lo, hi]``; ``integers`` axes have integer inner edges (rounded up); edges that coincide
    merge, and empty bins are left out, so there may be fewer.
    """
    if bins < 1:
        raise ValueError(f"expected bins >= 1, got {bins}")
    present = [v for v in values if v is not None]
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in present)
    distinct = set(present)
    if axis.kind in CHOICE_KINDS or not numeric or len(distinct) <= bins:
        order = [v for v in (axis.choices or []) if v in distinct]
        order += sorted(distinct - set(order), key=lambda v: (str(type(v)), v))
        return [
            Bin(_text(v), v, np.array([u is not None and u == v for u in values], dtype=bool))
            for v in order
        ]
    x = np.array([np.nan if v is None else float(v) for v in values])
    finite = x[np.isfinite(x)]
    edges = np.quantile(finite, np.linspace(0.0, 1.0, bins + 1))
    integers = axis.kind == "integers" or all(isinstance(v, int) for v in present)
    if integers:
        edges[1:-1] = np.ceil(edges[1:-1])
    edges = np.unique(edges)
    labels = _labels(edges, integers)
    out = []
    for i in range(len(edges) - 1):
        last = i == len(edges) - 2
        upper = x <= edges[i + 1] if last else x < edges[i + 1]
        mask = (x >= edges[i]) & upper
        if mask.any():
            label = f"[{labels[i]}, {labels[i + 1]}{']' if last else ')'}"
            out.append(Bin(label, float(np.median(x[mask])), mask))
    return out


# --- rates -----------------------------------------------------------------------------------


@dataclass
class Rates:
    """Pass and help-request figures of a set of runs (module docstring): ``runs``, ``passed``
    and its Wilson interval, help requests and bunches, and the same for unoccluded bunches."""

    label: str
    value: float | str | None
    runs: int
    passed: int
    pass_low: float
    pass_high: float
    help_requests: int
    bunches: int
    unoccluded_help_requests: int
    unoccluded_bunches: int

    @property
    def pass_rate(self) -> float:
        return self.passed / self.runs if self.runs else float("nan")

    @property
    def help_per_bunch(self) -> float:
        return self.help_requests / self.bunches if self.bunches else float("nan")

    @property
    def unoccluded_help_per_bunch(self) -> float:
        if not self.unoccluded_bunches:
            return float("nan")
        return self.unoccluded_help_requests / self.unoccluded_bunches


@dataclass
class _Columns:
    passed: np.ndarray
    help: np.ndarray
    help_occluded: np.ndarray
    present: np.ndarray
    occluded: np.ndarray

    @classmethod
    def of(cls, table: pa.Table) -> _Columns:
        passed = floats(table, "passed")
        return cls(
            passed=np.nan_to_num(passed, nan=0.0) > 0.5,  # a null verdict did not pass
            help=floats(table, "help_requests"),
            help_occluded=floats(table, "help_requests_occluded"),
            present=floats(table, "bunches_present"),
            occluded=floats(table, "bunches_occluded"),
        )


def _rates(c: _Columns, mask: np.ndarray, label: str, value=None) -> Rates:
    runs, passed = int(mask.sum()), int((c.passed & mask).sum())
    low, high = wilson_interval(passed, runs)
    counted = mask & np.isfinite(c.help) & np.isfinite(c.present)
    unocc = counted & np.isfinite(c.help_occluded) & np.isfinite(c.occluded)
    return Rates(
        label=label,
        value=value,
        runs=runs,
        passed=passed,
        pass_low=low,
        pass_high=high,
        help_requests=int(c.help[counted].sum()),
        bunches=int(c.present[counted].sum()),
        unoccluded_help_requests=int((c.help - c.help_occluded)[unocc].sum()),
        unoccluded_bunches=int((c.present - c.occluded)[unocc].sum()),
    )


def overall_rates(table: pa.Table) -> Rates:
    """:class:`Rates` of every run of the table."""
    return _rates(_Columns.of(table), np.ones(table.num_rows, dtype=bool), "all")


def rates_by_axis(
    table: pa.Table, spec: dict | None = None, bins: int = 4
) -> dict[str, list[Rates]]:
    """Per axis (:func:`axes_of`), the :class:`Rates` of each of its bins (:func:`axis_bins`)."""
    c = _Columns.of(table)
    out = {}
    for axis in axes_of(table, spec):
        out[axis.path] = [
            _rates(c, b.mask, b.label, b.value)
            for b in axis_bins(_values(table, axis.path), axis, bins)
        ]
    return out


# --- faults and failures ---------------------------------------------------------------------


@dataclass
class Count:
    """A count summed over the runs (``total``) and the runs where it is > 0 (``runs``)."""

    name: str
    total: float
    runs: int


def runs_with_faults(table: pa.Table) -> int:
    """Runs with at least one fault onset of any kind."""
    onsets = np.zeros(table.num_rows)
    for kind in FAULT_KINDS:
        onsets += np.nan_to_num(floats(table, f"fault_{kind}"))
    return int(np.sum(onsets > 0))


def fault_counts(table: pa.Table) -> list[Count]:
    """Fault onsets per kind, then protective stops, their total time [s] and the runs that
    ended stopped, each summed over the runs."""
    names = [f"fault_{k}" for k in FAULT_KINDS]
    names += ["protective_stops", "protective_stop_s", "stopped_at_end"]
    out = []
    for name in names:
        x = floats(table, name)
        x = x[np.isfinite(x)]
        out.append(Count(name, float(x.sum()), int(np.sum(x > 0))))
    return out


@dataclass
class Failure:
    """A run that did not pass: its index, why (its ``error``, else the verdict checks that
    failed), whether that is an ``error``, its replay command and run folder (or None)."""

    run: int
    reason: str
    error: bool
    replay: str | None
    run_folder: str | None


def failures(table: pa.Table) -> list[Failure]:
    """Every run that did not pass, in run order."""
    c = _Columns.of(table)
    runs = _values(table, "run")
    errors = _values(table, "error")
    replays = _values(table, "replay")
    folders = _values(table, "run_folder")
    checks = {name: floats(table, name) for name in VERDICT_CHECKS}
    out = []
    for i in np.flatnonzero(~c.passed):
        if errors[i] is not None:
            reason = str(errors[i])
        else:
            failed = [text for name, text in VERDICT_CHECKS.items() if checks[name][i] == 0.0]
            reason = ", ".join(failed) or "failed its verdict (see its run folder)"
        out.append(Failure(int(runs[i]), reason, errors[i] is not None, replays[i], folders[i]))
    return out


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
    """The campaign report as plain text: the campaign, the pass rate, rates per axis bin,
    margins, seconds per bunch, faults and stops, and at most ``max_failures`` failures (those
    with an ``error`` first) with their replay commands. ``spec`` is ``campaign.yaml``'s data,
    ``spec_name`` the spec file it matches, ``recorded`` the rows of ``rows.jsonl`` (said when
    the table holds fewer: a session is running or was killed)."""
    spec = spec or {}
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
    lines += _align(header, [False, False])

    total = overall_rates(table)
    lines.append("")
    lines.append(
        f"passed {total.passed} of {total.runs} runs = {_pct(total.pass_rate)}, "
        f"95 % Wilson interval {_interval(total)}"
    )
    if total.bunches:
        lines.append(
            f"help requests {_ratio(total.help_per_bunch)} per bunch ({total.help_requests} for "
            f"{total.bunches} bunches); for unoccluded bunches "
            f"{_ratio(total.unoccluded_help_per_bunch)} per bunch "
            f"({total.unoccluded_help_requests} for {total.unoccluded_bunches})"
        )
    else:
        lines.append("help requests: none counted (no harvest run of a row with bunches)")

    by_axis = rates_by_axis(table, spec, bins)
    kinds = {a.path: a.kind for a in axes_of(table, spec)}
    if by_axis:
        lines.append("")
        lines.append(
            "by axis (passed: its 95 % Wilson interval; help: requests per bunch; "
            "unoccl.: per unoccluded bunch)"
        )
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

    lines.append("")
    lines.append(
        "smallest CBF margin per run [mm; joint limits: mm or mrad], violations below -1 mm"
    )
    rows = [["task", "runs", "min", "p1", "median", "below -1 mm"]]
    for task, d in margin_distributions(table).items():
        rows.append([task, str(d.n), _mm(d.min), _mm(d.p1), _mm(d.median), str(d.below)])
    lines += _align(rows, [False, True, True, True, True, True])

    d = distribution(floats(table, "seconds_per_bunch"))
    lines.append("")
    lines.append("seconds per bunch [s, simulated]")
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

    counts = fault_counts(table)
    faults = [c for c in counts if c.name.startswith("fault_")]
    lines.append("")
    total_faults = sum(c.total for c in faults)
    lines.append(
        f"faults: {_count(total_faults)} onsets in {runs_with_faults(table)} runs"
        if total_faults
        else "faults: none"
    )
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

    lines.append("")
    if not fails:
        lines.append("failures: none")
        return "\n".join(lines)
    shown = sorted(fails, key=lambda f: (not f.error, f.run))[:max_failures]
    lines.append(f"failures ({len(fails)}; those with an error first)")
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
    return "\n".join(lines)
