"""Campaign folders: load one as a ``pyarrow.Table``, print its statistics, draw them."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from canopies_drake.analysis.figures import LIMIT_STYLE
from canopies_drake.analysis.runs import RunDataError, read_yaml
from canopies_drake.config import CONFIGS_DIR

if TYPE_CHECKING:
    import pyarrow as pa

# --- campaigns -------------------------------------------------------------------------------

#: The files that make a folder a campaign folder (``canopies-drake campaign SPEC --out DIR``;
#: :mod:`canopies_drake.campaign.results` describes them).
CAMPAIGN_FILES = ("campaign.yaml", "results.parquet", "rows.jsonl")


def is_campaign_folder(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a folder holding any of :data:`CAMPAIGN_FILES`."""
    folder = Path(path)
    return folder.is_dir() and any((folder / f).is_file() for f in CAMPAIGN_FILES)


def recorded_runs(path: str | os.PathLike[str]) -> int | None:
    """The complete lines of the campaign folder's ``rows.jsonl`` (the runs recorded so far,
    which the table catches up with when a session ends), or None without one. Read only: a
    line cut short by a killed driver is not counted (the next session drops it)."""
    record = Path(path) / "rows.jsonl"
    try:
        data = record.read_bytes()
    except OSError:
        return None
    return sum(1 for line in data[: data.rfind(b"\n") + 1].splitlines() if line.strip())


def load_campaign(path: str | os.PathLike[str]) -> pa.Table:
    """The results table of the campaign folder ``path`` (``results.parquet``: one row per run,
    columns as :mod:`canopies_drake.campaign.results` documents them) as a ``pyarrow.Table``;
    ``table.to_pandas()`` gives a pandas DataFrame where pandas is installed (it is not a
    dependency), ``table.column("passed").to_pylist()`` a column, ``table.to_pylist()`` the rows.

    Not :func:`canopies_drake.campaign.load_campaign`, which loads a campaign *spec*. A folder
    without a readable table raises :class:`RunDataError` naming it."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder = Path(path)
    if not folder.is_dir():
        what = "is not a directory" if folder.exists() else "does not exist"
        raise RunDataError(f"campaign folder {folder} {what}")
    results = folder / "results.parquet"
    if not results.is_file():
        if (folder / "campaign.yaml").is_file():
            recorded = recorded_runs(folder) or 0
            raise RunDataError(
                f"campaign folder {folder} has no results.parquet yet: the table is written when "
                f"a session ends (rows.jsonl records {recorded} runs; run the campaign again to "
                "resume it and write the table)"
            )
        raise RunDataError(
            f"{folder} is not a campaign folder: no results.parquet "
            f"(`canopies-drake campaign SPEC --out {folder}` writes one)"
        )
    try:
        table = pq.read_table(results)
    except (OSError, pa.ArrowException) as e:
        raise RunDataError(f"{results}: not a readable parquet file: {e}") from None
    missing = [c for c in ("run", "passed") if c not in table.column_names]
    if missing:
        raise RunDataError(f"{results}: not a campaign results table (no {', '.join(missing)})")
    return table


def campaign_spec(path: str | os.PathLike[str]) -> dict | None:
    """The campaign folder's resolved spec (``campaign.yaml``) as plain YAML data, or None if
    the folder has none; :class:`RunDataError` if it is unreadable."""
    spec = Path(path) / "campaign.yaml"
    return read_yaml(spec) if spec.is_file() else None


def _spec_identity(data: dict) -> dict:
    axes = [{k: v for k, v in a.items() if v is not None} for a in data.get("axes") or []]
    return {
        "scenario": data.get("scenario"),
        "seed": data.get("seed", 0),
        "overrides": list(data.get("overrides") or []),
        "axes": axes,
    }


def matching_spec(spec: dict) -> str | None:
    """The name of the spec under ``configs/campaigns/`` whose scenario, seed, overrides and
    axes ``spec`` has (a campaign folder does not record the name it was started with), or
    None if no file there matches (another file, or one changed since)."""
    identity = _spec_identity(spec)
    for path in sorted((CONFIGS_DIR / "campaigns").glob("*.yaml")):
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError):
            continue
        if isinstance(data, dict) and _spec_identity(data) == identity:
            return path.stem
    return None


def format_campaign(path: str | os.PathLike[str], max_failures: int = 10) -> str:
    """The campaign folder's report (:func:`canopies_drake.campaign.report.format_report`), as
    ``canopies-drake report DIR`` prints it."""
    from canopies_drake.campaign.report import format_report

    table = load_campaign(path)
    spec = campaign_spec(path)
    name = None
    if spec is not None:
        match = matching_spec(spec)
        name = (
            f"{match} (matches configs/campaigns/{match}.yaml)"
            if match
            else "(matches no file of configs/campaigns/)"
        )
    return format_report(
        table,
        spec,
        folder=str(path),
        spec_name=name,
        recorded=recorded_runs(path),
        max_failures=max_failures,
    )


def campaign_from_env(
    spec: str = "smoke",
    var: str = "CANOPIES_CAMPAIGN",
    out_dir: str | os.PathLike[str] | None = None,
    workers: int | None = None,
) -> Path:
    """The campaign folder named by the environment variable ``var``; if it is unset, runs the
    campaign spec ``spec`` (on ``workers`` local processes, default the CPUs) into a new folder
    under ``out_dir`` (default: a new temporary folder) and returns that."""
    path = os.environ.get(var)
    if path:
        return Path(path)
    import tempfile

    from canopies_drake.campaign import load_campaign as load_spec
    from canopies_drake.campaign import run_campaign

    parent = Path(tempfile.mkdtemp(prefix="canopies-campaign-") if out_dir is None else out_dir)
    folder = parent / Path(spec).stem
    run_campaign(load_spec(spec), folder, workers=workers)
    return folder


def _grid(n: int, axes: Sequence[Axes] | None, height: float) -> list[Axes]:
    """``n`` panels: the ``axes`` given, or a new figure's, in two columns beyond three."""
    if axes is not None:
        axes = list(np.ravel(axes))
        if len(axes) != n:
            raise ValueError(f"expected {n} axes, got {len(axes)}")
        return axes
    cols = 1 if n <= 3 else 2
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(9 if cols == 1 else 12, 0.8 + height * rows), layout="constrained")
    grid = np.ravel(fig.subplots(rows, cols, squeeze=False))
    for ax in grid[n:]:
        ax.set_visible(False)
    return list(grid[:n])


def _empty(ax: Axes, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="gray")


def plot_campaign_rates(
    table: pa.Table, spec: dict | None = None, bins: int = 4, axes: Sequence[Axes] | None = None
) -> Figure:
    """One panel per campaign axis: the pass rate per bin (with its 95 % Wilson interval),
    help requests per bunch and, for unoccluded bunches, per unoccluded bunch
    (:func:`canopies_drake.campaign.report.rates_by_axis`). Numeric axes plot each quantile
    bin at the median of its values (log scale for ``log_uniform``); choices one per value."""
    from canopies_drake.campaign.report import CHOICE_KINDS, axes_of, rates_by_axis

    by_axis = rates_by_axis(table, spec, bins)
    kinds = {a.path: a.kind for a in axes_of(table, spec)}
    panels = _grid(max(len(by_axis), 1), axes, 2.4)
    if not by_axis:
        _empty(panels[0], "the campaign varies no axis")
    for ax, (path, rows) in zip(panels, by_axis.items(), strict=False):
        categorical = kinds.get(path) in CHOICE_KINDS or any(isinstance(r.value, str) for r in rows)
        x = np.arange(len(rows)) if categorical else np.array([r.value for r in rows], float)
        rate = np.array([r.pass_rate for r in rows])
        low = rate - np.array([r.pass_low for r in rows])
        high = np.array([r.pass_high for r in rows]) - rate
        ax.errorbar(x, rate, yerr=[low, high], fmt="o-", capsize=3, label="passed (95 % CI)")
        ax.plot(x, [r.help_per_bunch for r in rows], "s--", label="help requests / bunch")
        ax.plot(
            x,
            [r.unoccluded_help_per_bunch for r in rows],
            "^:",
            label="help requests / unoccluded bunch",
        )
        if categorical:
            ax.set_xticks(x, [r.label for r in rows])
        elif kinds.get(path) == "log_uniform":
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())  # the decades only: no overlaps
        ax.set_xlabel(path)
        ax.set_ylabel("rate")
        ax.set_ylim(-0.05, max(1.05, *(r.help_per_bunch for r in rows if r.bunches)))
        ax.grid(True, alpha=0.3)
    panels[0].legend(fontsize=8)
    fig = panels[0].figure
    if axes is None:
        fig.suptitle(f"pass and help-request rates per axis ({table.num_rows} runs)")
    return fig


def _histogram(ax: Axes, x: np.ndarray, **style) -> None:
    ax.hist(x, bins=int(np.clip(np.sqrt(x.size) * 2, 10, 60)), **style)


def plot_campaign_margins(table: pa.Table, axes: Sequence[Axes] | None = None) -> Figure:
    """One panel per CBF task: the histogram of the runs' smallest margins [mm; joint limits:
    mm or mrad], with the verdict's -1 mm tolerance (red); a margin left of it is a violation."""
    from canopies_drake.campaign.report import MARGIN_TOLERANCE, floats, margin_distributions

    distributions = margin_distributions(table)
    panels = _grid(len(distributions), axes, 2.2)
    for ax, (task, d) in zip(panels, distributions.items(), strict=True):
        x = floats(table, f"min_cbf_margin_{task}")
        x = 1e3 * x[np.isfinite(x)]
        ax.axvline(1e3 * MARGIN_TOLERANCE, **LIMIT_STYLE, label="-1 mm tolerance")
        if x.size:
            _histogram(ax, x, color="tab:blue")
            ax.set_title(
                f"{task}: {d.n} runs, min {x.min():.2f}, median {np.median(x):.1f}, "
                f"{d.below} below -1 mm",
                fontsize=9,
            )
        else:
            _empty(ax, f"{task}: no run has this task")
        ax.set_ylabel("runs")
        ax.grid(True, alpha=0.3)
    panels[-1].set_xlabel("smallest CBF margin h over the run [mm]")
    panels[0].legend(fontsize=8)
    fig = panels[0].figure
    if axes is None:
        fig.suptitle("smallest CBF margin per run")
    return fig


def plot_seconds_per_bunch(table: pa.Table, ax: Axes | None = None) -> Figure:
    """The histogram of the runs' simulated seconds per bunch in the box, with its median."""
    from canopies_drake.campaign.report import floats

    (ax,) = _grid(1, None if ax is None else [ax], 3.0)
    x = floats(table, "seconds_per_bunch")
    x = x[np.isfinite(x)]
    if x.size:
        _histogram(ax, x, color="tab:green")
        median = float(np.median(x))
        ax.axvline(median, color="black", linestyle=":", label=f"median {median:.1f} s")
        ax.legend(fontsize=8)
    else:
        _empty(ax, "no run put a bunch in the box")
    ax.set_xlabel("simulated time per bunch in the box [s]")
    ax.set_ylabel("runs")
    ax.grid(True, alpha=0.3)
    ax.set_title(f"seconds per bunch ({x.size} of {table.num_rows} runs harvested)")
    return ax.figure
