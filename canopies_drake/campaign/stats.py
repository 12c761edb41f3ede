"""A campaign's statistics (numpy and pyarrow only), which :mod:`canopies_drake.campaign.report`
prints and ``notebooks/campaign.ipynb`` plots.

* the pass rate with its 95 % Wilson score interval (:func:`wilson_interval`);
* pass and help-request rates per axis bin (:func:`axis_bins`, :func:`rates_by_axis`):
  ``uniform``, ``log_uniform`` and ``integers`` axes in quantile bins, ``choice`` and
  ``choice_text`` axes one bin per value;
* the distributions of the smallest CBF margin per task and of the seconds per bunch
  (:func:`distribution`), fault and protective-stop totals, and the failures with their replay
  commands (:func:`failures`);
* how the robot moved (:func:`motion`): the largest joint speed over its limit and the command
  chatter per run; and the wrist camera's retries for bunches hidden from the head camera
  only (:func:`wrist_retry`).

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
from collections import Counter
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
    smallest, 1st, 10th, 50th, 90th, 99th percentile, largest, how many are below
    ``threshold`` and how many above ``ceiling`` (None without one). Percentiles interpolate
    linearly (numpy's default); NaN when n = 0. In the column's own units."""

    n: int
    missing: int
    min: float
    p1: float
    p10: float
    median: float
    p90: float
    p99: float
    max: float
    below: int | None = None
    above: int | None = None


def distribution(
    values: np.ndarray, threshold: float | None = None, ceiling: float | None = None
) -> Distribution:
    """The :class:`Distribution` of ``values`` (NaN: no value), counting the values strictly
    below ``threshold`` and strictly above ``ceiling`` when given."""
    values = np.asarray(values, dtype=float)
    x = values[np.isfinite(values)]
    below = None if threshold is None else int(np.sum(x < threshold))
    above = None if ceiling is None else int(np.sum(x > ceiling))
    if x.size == 0:
        nan = float("nan")
        return Distribution(0, values.size, nan, nan, nan, nan, nan, nan, nan, below, above)
    p1, p10, p50, p90, p99 = (float(v) for v in np.percentile(x, [1, 10, 50, 90, 99]))
    return Distribution(
        n=int(x.size),
        missing=int(values.size - x.size),
        min=float(x.min()),
        p1=p1,
        p10=p10,
        median=p50,
        p90=p90,
        p99=p99,
        max=float(x.max()),
        below=below,
        above=above,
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


# --- motion and the wrist camera ---------------------------------------------------------------

#: The field target on ``largest_velocity_ratio``: no joint measured faster than 1.05 times its
#: velocity limit over a run (dimensionless).
VELOCITY_RATIO_TARGET = 1.05
#: The share of runs, the most chattering, whose ``chatter_command`` :func:`motion` tallies.
WORST_CHATTER_SHARE = 0.1


@dataclass
class Motion:
    """How the robot moved over the runs: the distribution of the largest measured joint speed
    over its limit per run (dimensionless; ``above`` counts the runs past
    :data:`VELOCITY_RATIO_TARGET`), that of the command chatter per run [reversals/s], and among
    the ``worst_runs`` most chattering runs the commanded velocity named most often
    (``worst_command``, None without any) and in how many of them (``worst_command_runs``).
    ``fastest_run`` is the run of the largest ratio and ``fastest_joint`` its joint (None
    without a ratio, or a table without the joint column)."""

    velocity_ratio: Distribution
    chatter: Distribution
    worst_runs: int
    worst_command: str | None
    worst_command_runs: int
    fastest_run: int | None = None
    fastest_joint: str | None = None


def motion(table: pa.Table, worst_share: float = WORST_CHATTER_SHARE) -> Motion:
    """The :class:`Motion` of the table's runs. The worst runs are the ``ceil(worst_share · n)``
    (at least one) with the most ``chatter_reversals_per_s`` of the ``n`` that have a value,
    ties in run order; among them a tie of commands goes to the worse run's."""
    chatter = floats(table, "chatter_reversals_per_s")
    commands = _values(table, "chatter_command")
    counted = np.flatnonzero(np.isfinite(chatter))
    worst = 0
    tally: Counter = Counter()
    if counted.size:
        worst = max(1, math.ceil(worst_share * counted.size))
        order = counted[np.argsort(-chatter[counted], kind="stable")][:worst]
        tally = Counter(commands[i] for i in order if commands[i] is not None)
    command, runs = tally.most_common(1)[0] if tally else (None, 0)
    ratios = floats(table, "largest_velocity_ratio")
    fastest_run = fastest_joint = None
    if np.isfinite(ratios).any():
        i = int(np.nanargmax(ratios))
        fastest_run = int(_values(table, "run")[i])
        fastest_joint = _values(table, "largest_velocity_joint")[i]
    return Motion(
        velocity_ratio=distribution(ratios, ceiling=VELOCITY_RATIO_TARGET),
        chatter=distribution(chatter),
        worst_runs=worst,
        worst_command=command,
        worst_command_runs=runs,
        fastest_run=fastest_run,
        fastest_joint=fastest_joint,
    )


@dataclass
class WristRetry:
    """The wrist camera's retries over the ``runs`` that count them (harvest runs with the
    columns): bunches hidden from the head camera only, bunches whose grasp the wrist camera's
    detection started (any bunch; normally those), and help requests still made for head-only
    bunches (the wrist's viewpoints did not find them); and over the ``shaded_runs`` that
    count them, unoccluded bunches a neighbour's leaf hides from the head and help requests
    for them."""

    runs: int
    head_only: int
    found_by_wrist: int
    help_requests_head_only: int
    shaded_runs: int = 0
    shaded: int = 0
    help_requests_shaded: int = 0


def wrist_retry(table: pa.Table) -> WristRetry:
    """The :class:`WristRetry` of the table's runs (those with the columns)."""
    head_only = floats(table, "bunches_head_only")
    found = floats(table, "found_by_wrist")
    helps = floats(table, "help_requests_head_only")
    counted = np.isfinite(head_only) & np.isfinite(found) & np.isfinite(helps)
    shaded = floats(table, "bunches_shaded")
    shaded_helps = floats(table, "help_requests_shaded")
    both = counted & np.isfinite(shaded) & np.isfinite(shaded_helps)
    return WristRetry(
        runs=int(counted.sum()),
        head_only=int(head_only[counted].sum()),
        found_by_wrist=int(found[counted].sum()),
        help_requests_head_only=int(helps[counted].sum()),
        shaded_runs=int(both.sum()),
        shaded=int(shaded[both].sum()),
        help_requests_shaded=int(shaded_helps[both].sum()),
    )
