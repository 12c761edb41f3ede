"""A campaign's results: one flat row per run, recorded as it finishes, and the table.

Campaign folder ``DIR``:

* ``campaign.yaml``: the resolved spec (loadable again with
  :func:`canopies_drake.campaign.spec.load_campaign`); ``base_scenario.yaml``: the base scenario
  with the fixed overrides, as the campaign started with it. A later session in ``DIR`` must
  have the same spec (except ``runs``) and the same base scenario.
* ``rows.jsonl``: the record, append-only, one JSON row a line, written and flushed (fsync) as
  each run finishes; the truth from which the table is made. A last line cut short by a killed
  process is dropped when the campaign resumes.
* ``results.parquet``: the table (pyarrow), one row per run in run order, rewritten from the
  record at the end of every session, also one stopped by Ctrl-C.
* ``runs/<run:06d>/``: run folders (:mod:`canopies_drake.runner`'s layout, without
  ``recording.html``) of the runs that did not pass, or of all runs with ``--keep-runs``.
* ``logs/worker-<k>.log``: what the local engine's worker ``k`` printed.

Columns (stable; nulls where a figure does not apply, e.g. bunch columns of a ``hold`` run, or
every figure of a run that failed before its simulation ended; the help and wrist columns
are null but in ``harvest`` runs, the motion columns but in ``harvest`` and ``lab`` runs):

=============================  ===============================================================
``run``                        run index, 0 .. runs - 1 (int)
``<axis path>``                one column per axis, named by its path (e.g.
                               ``station.wrist_ft.force_noise_std``), the drawn value: float
                               (``uniform``, ``log_uniform``), int (``integers``), float or int
                               (``choice``), string (``choice_text``)
``passed``                     the run's verdict ``pass`` (false when ``error`` is set)
``error``                      null, or why the run did not end normally: the exception (its
                               type and message, also one that stopped the simulation), or
                               ``worker died: signal SIGABRT`` and the like (string)
``bunches_present``            bunches in the row (``scenario.vineyard.layout()``)
``bunches_occluded``           of them, hidden behind a leaf
``bunches_head_only``          of those, hidden from the head camera only (``hidden_from:
                               head``): a wrist camera viewpoint can find the peduncle
``bunches_shaded``             of the unoccluded ones, those a neighbour's leaf (one that hides
                               it from the head only: the row generator keeps the others off
                               neighbours) hides from the head camera, by lines of sight from
                               ``vineyard.viewpoint``: the wrist camera finds them
``bunches_in_box``             harvested into the box (harvest runs)
``all_bunches_in_box``         verdict: every bunch in the box
``finished``                   verdict: the FSM reached ``done``
``safety_respected``           verdict: every CBF margin > -1 mm and every joint limit held
``no_faults``                  verdict: the fault monitor reported nothing
``help_sequence_ok``           verdict: every help request was followed by the end of its
                               guided phase before any cut (null without help requests)
``help_requests``              help requests made
``help_requests_occluded``     of them, for a bunch that is truly occluded
``help_requests_head_only``    of them, for a bunch hidden from the head camera only: the
                               wrist camera's viewpoints did not find its peduncle either
``help_requests_shaded``       of them, for a shaded bunch: the wrist camera did not find it
``found_by_wrist``             bunches (distinct) whose grasp started from the wrist camera's
                               detection (an FSM ``pre_grasp`` transition with ``camera:
                               wrist``); normally the head-only and the shaded ones
``seconds_per_bunch``          simulated time over ``bunches_in_box`` [s] (null for none)
``min_cbf_margin_<task>``      smallest CBF value above its threshold over the run, per task
                               ``joint_limits`` [rad or m], ``self_collisions`` [m],
                               ``virtual_walls`` [m] (null if the hierarchy has no such task)
``largest_limit_excess``       largest joint position past its limit [rad or m]
``largest_velocity_ratio``     largest measured joint speed (torso and arms) over its velocity
                               limit, over the run (1 = at the limit; dimensionless)
``largest_velocity_joint``     which joint that is (a name of :data:`canopies_drake.
                               joint_order.MEASURED_JOINTS`, string)
``chatter_reversals_per_s``    command chatter: reversals per second (turns of at least 20 % of
                               its limit) of the commanded velocity that reverses most [1/s]
``chatter_command``            which commanded velocity that is (a name of :data:`canopies_
                               drake.joint_order.COMMANDED_VELOCITIES`, string)
``fault_<kind>``               fault onsets per kind of :data:`canopies_drake.hqp.faults.
                               FAULT_KINDS` (``fault_non_finite_input``, ``fault_bad_mode``,
                               ``fault_stale_state``, ``fault_solver_failure``,
                               ``fault_frozen_measurements``, ``fault_overpowered``,
                               ``fault_blocked``, ``fault_overspeed``)
``protective_stops``           protective stops (int); ``protective_stop_s`` their total [s];
                               ``stopped_at_end`` a stop still held at the end (bool)
``ticks_<status>``             control ticks per solver status (``ticks_optimal``,
                               ``ticks_relaxed``, ``ticks_clamped_bounds``,
                               ``ticks_solver_failure``, ``ticks_protective_stop``)
``simulated_time_s``           simulated time reached [s]
``wall_time_s``                the whole run in its worker: scenario, diagram build,
                               simulation, figures [s]
``sim_wall_time_s``            the simulation alone [s]
``cpu_time_s``                 CPU time of the worker process over the run [s]
``tick_time_median_us``        control tick wall time, median and 99th percentile [µs]
``tick_time_p99_us``
``worker``                     the process that ran it, ``<host>:<pid>`` (null for a Ray
                               worker that died): runs that shared a process before a crash
``replay``                     the command that replays the run:
                               ``canopies-drake run BASE --set ... --set ...``
``run_folder``                 ``runs/<run:06d>`` relative to DIR, or null (string)
=============================  ===============================================================

:data:`MACHINE_COLUMNS` (the times and ``worker``) depend on the machine, its load and the
scheduling; every other column is a function of the spec and the run index alone, whatever the
engine or the number of workers (but ``error``'s wording for a worker that died: each engine
reports a death its own way).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from canopies_drake.campaign.spec import CampaignSpec  # noqa: F401  (annotations)

CBF_TASKS = ("joint_limits", "self_collisions", "virtual_walls")
#: :data:`canopies_drake.hqp.faults.FAULT_KINDS` and :class:`canopies_drake.hqp.controller.
#: TickStatus`, spelled out so that reading a table does not import the controller (and numba);
#: tests/campaign/test_results.py checks that they agree.
FAULT_KINDS = (
    "non_finite_input",
    "bad_mode",
    "stale_state",
    "solver_failure",
    "frozen_measurements",
    "overpowered",
    "blocked",
    "overspeed",
)
TICK_STATUSES = ("optimal", "relaxed", "clamped_bounds", "solver_failure", "protective_stop")

_RESULT_TYPES: list[tuple[str, pa.DataType]] = [
    ("passed", pa.bool_()),
    ("error", pa.string()),
    ("bunches_present", pa.int64()),
    ("bunches_occluded", pa.int64()),
    ("bunches_head_only", pa.int64()),
    ("bunches_shaded", pa.int64()),
    ("bunches_in_box", pa.int64()),
    ("all_bunches_in_box", pa.bool_()),
    ("finished", pa.bool_()),
    ("safety_respected", pa.bool_()),
    ("no_faults", pa.bool_()),
    ("help_sequence_ok", pa.bool_()),
    ("help_requests", pa.int64()),
    ("help_requests_occluded", pa.int64()),
    ("help_requests_head_only", pa.int64()),
    ("help_requests_shaded", pa.int64()),
    ("found_by_wrist", pa.int64()),
    ("seconds_per_bunch", pa.float64()),
    *((f"min_cbf_margin_{t}", pa.float64()) for t in CBF_TASKS),
    ("largest_limit_excess", pa.float64()),
    ("largest_velocity_ratio", pa.float64()),
    ("largest_velocity_joint", pa.string()),
    ("chatter_reversals_per_s", pa.float64()),
    ("chatter_command", pa.string()),
    *((f"fault_{k}", pa.int64()) for k in FAULT_KINDS),
    ("protective_stops", pa.int64()),
    ("protective_stop_s", pa.float64()),
    ("stopped_at_end", pa.bool_()),
    *((f"ticks_{s}", pa.int64()) for s in TICK_STATUSES),
    ("simulated_time_s", pa.float64()),
    ("wall_time_s", pa.float64()),
    ("sim_wall_time_s", pa.float64()),
    ("cpu_time_s", pa.float64()),
    ("tick_time_median_us", pa.float64()),
    ("tick_time_p99_us", pa.float64()),
    ("worker", pa.string()),
    ("replay", pa.string()),
    ("run_folder", pa.string()),
]
#: Every column after ``run`` and the axes, in table order.
RESULT_COLUMNS = tuple(name for name, _ in _RESULT_TYPES)
#: Columns that depend on the machine, its load and the scheduling, not only on the spec and
#: the run index.
MACHINE_COLUMNS = (
    "wall_time_s",
    "sim_wall_time_s",
    "cpu_time_s",
    "tick_time_median_us",
    "tick_time_p99_us",
    "worker",
)


def _axis_type(axis) -> pa.DataType:
    if axis.kind == "choice_text":
        return pa.string()
    if axis.kind == "integers" or (
        axis.kind == "choice" and all(isinstance(v, int) for v in axis.choice)
    ):
        return pa.int64()
    return pa.float64()


def schema(spec: CampaignSpec) -> pa.Schema:
    """The table's schema: ``run``, one column per axis, then :data:`RESULT_COLUMNS`."""
    return pa.schema(
        [("run", pa.int64())] + [(a.path, _axis_type(a)) for a in spec.axes] + _RESULT_TYPES
    )


def empty_row(run: int, params: dict) -> dict:
    """A row of ``run`` with its parameters and every result column null."""
    return {"run": run, **params, **dict.fromkeys(RESULT_COLUMNS)}


def read_record(path: Path) -> dict[int, dict]:
    """The rows of the record ``path`` by run (none if it does not exist). A last line cut
    short by a killed process is removed from the file, so that the next row starts a line."""
    if not path.exists():
        return {}
    data = path.read_bytes()
    complete = data[: data.rfind(b"\n") + 1]
    if len(complete) != len(data):
        with open(path, "r+b") as f:
            f.truncate(len(complete))
    rows = {}
    for line in complete.decode("utf-8").splitlines():
        if line.strip():
            row = json.loads(line)
            rows[int(row["run"])] = row
    return rows


class RunRecord:
    """``DIR/rows.jsonl``, the append-only record of finished runs, open for appending."""

    def __init__(self, path: Path):
        self.path = path
        self.rows = read_record(path)
        self._file = open(path, "a", encoding="utf-8")  # noqa: SIM115 (closed by close())

    def append(self, row: dict) -> None:
        """Writes ``row`` as one line, flushed to disk before this returns."""
        self._file.write(json.dumps(row) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())
        self.rows[int(row["run"])] = row

    def close(self) -> None:
        self._file.close()


def table(spec: CampaignSpec, rows: Iterable[dict]) -> pa.Table:
    """The results table of ``rows`` (those of runs ``0 .. spec.runs - 1``, in run order)."""
    ordered = sorted((r for r in rows if r["run"] < spec.runs), key=lambda r: r["run"])
    return pa.Table.from_pylist(ordered, schema=schema(spec))


def write_table(spec: CampaignSpec, rows: Iterable[dict], path: Path) -> None:
    """Writes the results table to ``path`` (parquet), whole or not at all."""
    tmp = path.with_name(f".{path.name}.partial")
    pq.write_table(table(spec, rows), tmp)
    tmp.replace(path)


def read_results(folder: str | Path) -> pa.Table:
    """The results table of the campaign folder ``folder``."""
    return pq.read_table(Path(folder) / "results.parquet")
