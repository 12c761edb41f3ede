"""One campaign run, as every engine's workers run it: :func:`run_job`.

The worker builds its own scenario (the base and the run's overrides), simulates it with no
Meshcat and no recording (:func:`canopies_drake.runner.simulate`) and turns the summary and the
events into one flat row (:mod:`canopies_drake.campaign.results`). It never writes to the
campaign folder: what a run folder needs comes back with the row, and the driver writes it, so
that every file of ``DIR`` has one writer (and a cluster's workers need no access to it).

Test hook: a job with ``abort`` set calls ``os.abort()`` before it starts, as a native crash
would. The driver sets it only for the run indices listed in the environment variable
``CANOPIES_DRAKE_TEST_ABORT_RUNS`` (comma-separated) of the process that starts the campaign;
no spec or command-line option reaches it.
"""

from __future__ import annotations

import os
import shlex
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from canopies_drake.campaign.results import (
    CBF_TASKS,
    FAULT_KINDS,
    TICK_STATUSES,
    empty_row,
)
from canopies_drake.config import CONFIGS_DIR
from canopies_drake.leaf_geometry import shaded_peduncles

TEST_ABORT_VARIABLE = "CANOPIES_DRAKE_TEST_ABORT_RUNS"


@dataclass
class Job:
    """One run: its index, the base scenario (name or absolute path), its ``--set`` overrides
    (the spec's fixed ones, then the axes'), its drawn parameters by axis path, and whether to
    bring back what its run folder needs: ``"always"`` or ``"failed"`` (if it did not pass)."""

    run: int
    scenario: str
    overrides: list[str]
    params: dict
    folder: str = "failed"
    abort: bool = False

    def replay(self) -> str:
        """The command that replays this run."""
        words = ["canopies-drake", "run", self.scenario]
        for o in self.overrides:
            words += ["--set", o]
        return shlex.join(words)


@dataclass
class FolderData:
    """What a run folder holds, as :func:`canopies_drake.runner.run` writes it."""

    scenario_yaml: str
    robot_config: str
    controller_config: str
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    events: list[dict] = field(default_factory=list)
    summary: dict = field(default_factory=dict)


@dataclass
class JobResult:
    row: dict
    folder: FolderData | None = None


def _count(value) -> int | None:
    return None if value is None else int(value)


def _float(value) -> float | None:
    return None if value is None else float(value)


def bunch_columns(layout, events: list[dict], harvest: bool, viewpoint) -> dict:
    """The bunch, help-request and wrist-retry columns of a run whose row has the bunches
    ``layout`` (:meth:`canopies_drake.station_config.VineyardConfig.layout`) and the FSM ``events``;
    the counts of events are null unless the run is a ``harvest``. A head-only bunch is an
    occluded one with ``hidden_from == "head"``; a shaded one is an unoccluded bunch that a
    neighbour's leaf hides from the head camera at ``viewpoint`` (W, m; lines of sight,
    :func:`canopies_drake.leaf_geometry.shaded_peduncles` without margin); a wrist find is a
    ``pre_grasp`` transition whose detection came from ``camera: wrist``."""
    occluded = {b.name for b in layout if b.occluded}
    head_only = {b.name for b in layout if b.occluded and b.hidden_from == "head"}
    visible = [b for b in layout if not b.occluded]
    hiders = [b for b in layout if b.occluded]
    shaded = {name for name, _ in shaded_peduncles(visible, hiders, viewpoint, margin=0.0)}
    helps = [e for e in events if e["kind"] == "help_request"]
    wrist = {
        e.get("bunch")
        for e in events
        if (e["kind"], e.get("phase"), e.get("camera")) == ("transition", "pre_grasp", "wrist")
    }
    columns = {
        "bunches_present": len(layout),
        "bunches_occluded": len(occluded),
        "bunches_head_only": len(head_only),
        "bunches_shaded": len(shaded),
    }
    if harvest:
        columns.update(
            {
                "help_requests": len(helps),
                "help_requests_occluded": sum(e["bunch"] in occluded for e in helps),
                "help_requests_head_only": sum(e["bunch"] in head_only for e in helps),
                "help_requests_shaded": sum(e["bunch"] in shaded for e in helps),
                "found_by_wrist": len(wrist),
            }
        )
    return columns


def motion_columns(summary: dict) -> dict:
    """The motion columns from a summary's :func:`canopies_drake.run_summary.motion_figures` (top
    level keys; absent, e.g. in a ``hold`` run or one stopped before its figures: nulls):
    the largest measured joint speed over its limit (dimensionless) and that joint's name, the
    chatter of the most reversing command [reversals/s] and its name."""
    command = summary.get("chatter_command")
    joint = summary.get("largest_velocity_joint")
    return {
        "largest_velocity_ratio": _float(summary.get("largest_velocity_ratio")),
        "largest_velocity_joint": None if joint is None else str(joint),
        "chatter_reversals_per_s": _float(summary.get("chatter_reversals_per_s")),
        "chatter_command": None if command is None else str(command),
    }


def summary_row(job: Job, scenario, summary: dict, events: list[dict]) -> dict:
    """The result columns of a simulated run from its ``summary`` and ``events``."""
    row = empty_row(job.run, job.params)
    verdict = summary.get("verdict", {})
    try:
        layout = scenario.vineyard.layout()
    except ValueError:
        layout = []
    in_box = verdict.get("bunches_in_box")
    simulated = summary.get("simulated_time_s")
    interrupted = summary.get("interrupted")
    margins = summary.get("min_cbf_margin_m") or {}
    faults = summary.get("fault_counts")
    ticks = summary.get("solver_status_counts")
    harvest = scenario.experiment == "harvest"
    viewpoint = scenario.vineyard.viewpoint
    row.update(bunch_columns(layout, events, harvest, viewpoint))
    row.update(motion_columns(summary))
    row.update(
        {
            "error": interrupted["reason"] if interrupted else None,
            "bunches_in_box": _count(in_box),
            "all_bunches_in_box": verdict.get("all_bunches_in_box"),
            "finished": verdict.get("finished"),
            "safety_respected": verdict.get("safety_respected"),
            "no_faults": verdict.get("no_faults"),
            "help_sequence_ok": verdict.get("help_then_guided_then_autonomous"),
            "seconds_per_bunch": simulated / in_box if in_box else None,
            "largest_limit_excess": summary.get("largest_limit_excess"),
            "protective_stops": summary.get("protective_stops"),
            "protective_stop_s": summary.get("protective_stop_s"),
            "stopped_at_end": summary.get("stopped_at_end"),
            "simulated_time_s": simulated,
            "sim_wall_time_s": summary.get("wall_time_s"),
            "tick_time_median_us": summary.get("tick_time_median_us"),
            "tick_time_p99_us": summary.get("tick_time_p99_us"),
        }
    )
    for task in CBF_TASKS:
        row[f"min_cbf_margin_{task}"] = margins.get(task)
    if faults is not None:
        for kind in FAULT_KINDS:
            row[f"fault_{kind}"] = int(faults.get(kind, 0))
    if ticks is not None:
        for code, status in enumerate(TICK_STATUSES):
            row[f"ticks_{status}"] = int(ticks.get(str(code), 0))
    row["passed"] = bool(verdict.get("pass")) and row["error"] is None
    return row


def worker_name(pid: int | None) -> str | None:
    """The ``worker`` column: ``<host>:<pid>``."""
    return None if pid is None else f"{socket.gethostname()}:{pid}"


def failed_row(job: Job, error: str, pid: int | None = None) -> dict:
    """The row of a run that produced no summary (an exception before the simulation, a worker
    that died): its parameters, ``passed`` false, ``error``, the worker process ``pid`` if
    known, and the replay command."""
    row = empty_row(job.run, job.params)
    row.update(
        {"passed": False, "error": error, "replay": job.replay(), "worker": worker_name(pid)}
    )
    return row


def _folder_data(scenario, result) -> FolderData:
    from canopies_drake.config import to_yaml

    return FolderData(
        scenario_yaml=to_yaml(scenario),
        robot_config=(CONFIGS_DIR / scenario.robot_config).read_text(),
        controller_config=(CONFIGS_DIR / scenario.controller_config).read_text(),
        arrays=result.arrays,
        events=result.events,
        summary=result.summary,
    )


def run_job(job: Job) -> JobResult:
    """Runs ``job`` in this process; never raises for a failing run (its row says why)."""
    if job.abort:  # the test hook (module docstring); no core file for a deliberate abort
        import resource

        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
        os.abort()
    from canopies_drake.runner import simulate
    from canopies_drake.scenarios import load_scenario

    wall, cpu = time.perf_counter(), time.process_time()
    folder = None
    try:
        scenario = load_scenario(job.scenario, job.overrides)
        result = simulate(scenario)
        row = summary_row(job, scenario, result.summary, result.events)
        if job.folder == "always" or not row["passed"]:
            folder = _folder_data(scenario, result)
    except Exception as e:  # a failure before or after the simulation: the row says why
        row = failed_row(job, f"{type(e).__name__}: {e}" if str(e) else type(e).__name__)
    row["replay"] = job.replay()
    row["worker"] = worker_name(os.getpid())
    row["wall_time_s"] = time.perf_counter() - wall
    row["cpu_time_s"] = time.process_time() - cpu
    return JobResult(row, folder)


def write_run_folder(parent: Path, name: str, data: FolderData) -> Path:
    """Writes a run folder ``parent/name`` (replacing one left by an interrupted session, whose
    row was never recorded) as :func:`canopies_drake.runner.run` does, without a recording."""
    import shutil

    from canopies_drake.run_folder import RunFolder

    if (parent / name).exists():
        shutil.rmtree(parent / name)
    with RunFolder.create(parent, name) as folder:
        folder.write_npz("timeseries.npz", **data.arrays)
        folder.write_text("events.jsonl", "")
        for event in data.events:
            folder.append_jsonl("events.jsonl", event)
        folder.write_text("scenario.yaml", data.scenario_yaml)
        folder.write_text("robot.yaml", data.robot_config)
        folder.write_text("controller.yaml", data.controller_config)
        folder.write_json("summary.json", data.summary)
    return folder.final_path
