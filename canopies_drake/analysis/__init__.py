"""Run folders for notebooks: load one, slice its signals as Section 6's figures do, draw them.

    from canopies_drake import analysis as an
    run = an.load_run("runs/semi")
    an.plot_wrench(run)           # Fig. 12a / 18 top: interaction wrench, guided phase in cyan
    an.plot_joints(run)           # Fig. 16 / 18 middle: normalized joints against ±1
    an.plot_tool_tracking(run)    # Fig. 16 / 18 bottom: tool x, y, z actual vs desired
    an.plot_distances(run)        # Fig. 7 / 9: safety distances against their thresholds
    print(an.format_verdict(run))

A run folder (:mod:`canopies_drake.runner`) holds ``timeseries.npz`` (``t``, one array per
signal, ``<signal>_names`` column names where known), ``events.jsonl``, ``summary.json``,
``scenario.yaml``, ``robot.yaml`` and ``controller.yaml``. Everything here reads only those
files (plain YAML and JSON, no typed configs), so a folder from an older or newer run still
loads; anything missing or malformed raises :class:`RunDataError` naming the file.

The controller logs CBF values ``h = sigma - sigma_min`` (m; rad or m for joint limits), so a
safety distance is ``h + threshold``. The folder does not name the ``cbf_values`` columns; their
layout is rebuilt from the run's hierarchy, robot and controller files in the order
:mod:`canopies_drake.hqp.hierarchy` stacks them (tasks in level order; joint limits in command
order, self-collision rows pair by pair with box obstacles last, virtual-wall rows wall by
wall) and checked against the number of columns.

Campaign folders (``canopies-drake campaign SPEC --out DIR``) load as one ``pyarrow.Table``,
one row per run (``table.to_pandas()`` for pandas users):

    table = an.load_campaign("campaigns/field")
    print(an.format_campaign("campaigns/field"))          # what `canopies-drake report` prints
    an.plot_campaign_rates(table, an.campaign_spec("campaigns/field"))   # per axis bin
    an.plot_campaign_margins(table)                      # per CBF task, against -1 mm
    an.plot_seconds_per_bunch(table)

The statistics behind them are :mod:`canopies_drake.campaign.report`'s.

Plot functions draw on new figures (``matplotlib.figure.Figure``, no pyplot state, so they
work under any backend, Agg included) or on the ``axes`` given, and return the figure.

Modules: :mod:`~canopies_drake.analysis.runs` (loading), :mod:`~canopies_drake.analysis.signals`
(what happened), :mod:`~canopies_drake.analysis.figures`, :mod:`~canopies_drake.analysis.summaries`
and :mod:`~canopies_drake.analysis.campaigns`; everything a notebook uses is imported here.
"""

from canopies_drake.analysis.campaigns import (
    CAMPAIGN_FILES,
    campaign_from_env,
    campaign_spec,
    format_campaign,
    is_campaign_folder,
    load_campaign,
    matching_spec,
    plot_campaign_margins,
    plot_campaign_rates,
    plot_seconds_per_bunch,
    recorded_runs,
)
from canopies_drake.analysis.figures import (
    GUIDED_COLOR,
    LIMIT_STYLE,
    PART_STYLE,
    plot_distances,
    plot_joint_drift,
    plot_joints,
    plot_tool_tracking,
    plot_wrench,
)
from canopies_drake.analysis.runs import (
    RUN_FILES,
    RunData,
    RunDataError,
    load_run,
    run_from_env,
    runs_from_env,
)
from canopies_drake.analysis.signals import (
    CBF_TASKS,
    CbfTask,
    NormalizedJoints,
    active_side,
    cbf_by_task,
    guided_intervals,
    joint_drift,
    normalized_joints,
    tool_error,
)
from canopies_drake.analysis.summaries import (
    compare_runs,
    format_verdict,
    summary_rows,
    summary_table,
)

__all__ = [
    "CAMPAIGN_FILES",
    "CBF_TASKS",
    "CbfTask",
    "GUIDED_COLOR",
    "LIMIT_STYLE",
    "NormalizedJoints",
    "PART_STYLE",
    "RUN_FILES",
    "RunData",
    "RunDataError",
    "active_side",
    "campaign_from_env",
    "campaign_spec",
    "cbf_by_task",
    "compare_runs",
    "format_campaign",
    "format_verdict",
    "guided_intervals",
    "is_campaign_folder",
    "joint_drift",
    "load_campaign",
    "load_run",
    "matching_spec",
    "normalized_joints",
    "plot_campaign_margins",
    "plot_campaign_rates",
    "plot_distances",
    "plot_joint_drift",
    "plot_joints",
    "plot_seconds_per_bunch",
    "plot_tool_tracking",
    "plot_wrench",
    "recorded_runs",
    "run_from_env",
    "runs_from_env",
    "summary_rows",
    "summary_table",
    "tool_error",
]
