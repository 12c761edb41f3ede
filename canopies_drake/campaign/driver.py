"""Runs a campaign into its folder: :func:`run_campaign`.

The driver checks everything before it creates anything (the spec, the engine, the folder), then
hands the runs not yet recorded to an engine (:class:`~canopies_drake.campaign.local.LocalEngine`
or :class:`~canopies_drake.campaign.ray_engine.RayEngine`) and, as each comes back, writes its
run folder if it has one and appends its row to the record. It is the only writer of the
campaign folder (:mod:`canopies_drake.campaign.results` describes it).

Resuming: running the same campaign into the same folder again skips the runs the record holds
(failed ones too: a run's outcome is a function of the spec and its index) and runs the rest; a
larger ``runs`` extends the campaign. A folder of another campaign (another spec, except
``runs``, or another base scenario) is refused. Ctrl-C stops the workers, keeps every row
recorded so far (a row is one ``write`` of one line) and rewrites the table from the record;
:class:`CampaignInterrupted` then says how far it got.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from canopies_drake.campaign.results import RunRecord, read_record, write_table
from canopies_drake.campaign.spec import (
    CampaignSpec,
    check_against_scenario,
    run_overrides,
    run_parameters,
    spec_yaml,
)
from canopies_drake.campaign.worker import TEST_ABORT_VARIABLE, Job, write_run_folder
from canopies_drake.config import ConfigError, load_typed, to_yaml

ENGINES = ("local", "ray")


@dataclass
class CampaignProgress:
    """Where a campaign stands: rows recorded (``done``, of them ``failed``: not passed) out of
    ``total``; ``session`` of them done by this session in ``elapsed_s``."""

    done: int
    failed: int
    total: int
    session: int
    elapsed_s: float

    @property
    def eta_s(self) -> float | None:
        """Seconds left at this session's rate, or None before its first run."""
        if self.session == 0:
            return None
        return self.elapsed_s / self.session * (self.total - self.done)


@dataclass
class CampaignOutcome:
    """A finished (or interrupted) campaign: its folder, the runs asked for, the rows of the
    table, how many passed, how many have an ``error``, and how many this session ran."""

    folder: Path
    runs: int
    rows: int
    passed: int
    errors: int
    session: int

    @property
    def table(self) -> Path:
        return self.folder / "results.parquet"


class CampaignInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped the campaign; the table holds every run finished before (``outcome``)."""

    def __init__(self, outcome: CampaignOutcome):
        super().__init__(
            f"campaign interrupted: {outcome.rows} of {outcome.runs} runs in {outcome.table}; "
            "run the same command again to resume"
        )
        self.outcome = outcome


def default_workers() -> int:
    """The CPUs this process may use."""
    return len(os.sched_getaffinity(0))


def _test_abort_runs() -> set[int]:
    text = os.environ.get(TEST_ABORT_VARIABLE, "")
    return {int(part) for part in text.split(",") if part.strip()}


def _differs(old: dict, new: dict) -> str | None:
    return next((key for key in new if old.get(key) != new[key]), None)


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(text)
    tmp.replace(path)


def open_folder(out: Path, spec: CampaignSpec, base_yaml: str) -> None:
    """Makes ``out`` a campaign folder of ``spec``, or checks that it is one (same spec except
    ``runs``, same base scenario); raises ConfigError naming ``--out`` otherwise."""
    campaign = out / "campaign.yaml"
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a directory")
    if campaign.is_file():
        old = load_typed(CampaignSpec, campaign)
        key = _differs(old.identity(), spec.identity())
        if key is not None:
            raise ConfigError(
                f"--out {out}: holds another campaign (its {key} differs: see {campaign}); "
                "choose another --out"
            )
        base = out / "base_scenario.yaml"
        if not base.is_file() or base.read_text() != base_yaml:
            raise ConfigError(
                f"--out {out}: holds this campaign over another base scenario (see {base}; the "
                "scenario file or its defaults changed); choose another --out"
            )
    elif out.is_dir() and any(out.iterdir()):
        raise ConfigError(f"--out {out}: not empty and not a campaign folder (no campaign.yaml)")
    else:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"--out {out}: cannot create the folder: {e.strerror}") from None
        _write_atomic(out / "base_scenario.yaml", base_yaml)
    _write_atomic(campaign, spec_yaml(spec))  # the resolved spec, with this session's runs


def make_engine(engine: str, workers: int | None, address: str | None, log_dir: Path):
    """The engine called ``engine``; raises ConfigError on a bad choice and
    :class:`~canopies_drake.campaign.ray_engine.RayMissing` without Ray."""
    if engine not in ENGINES:
        raise ConfigError(f"--engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers: expected a number of workers >= 1, got {workers}")
    if engine == "local":
        if address is not None:
            raise ConfigError("--address: only with --engine ray")
        from canopies_drake.campaign.local import LocalEngine

        return LocalEngine(workers or default_workers(), log_dir)
    from canopies_drake.campaign.ray_engine import RayEngine

    if address is None and workers is None:
        workers = default_workers()
    return RayEngine(workers, address)


def run_campaign(
    spec: CampaignSpec,
    out: str | Path,
    *,
    workers: int | None = None,
    engine: str = "local",
    address: str | None = None,
    keep_runs: bool = False,
    progress: Callable[[CampaignProgress], None] | None = None,
    runs_per_worker: int | None = None,
) -> CampaignOutcome:
    """Runs the runs of ``spec`` that ``out`` does not hold yet (module docstring) on
    ``workers`` processes of ``engine`` (``local`` or ``ray``; ``address``: a Ray cluster);
    ``keep_runs`` writes every run's folder, not only those that did not pass. ``progress``
    is called at the start and after every run. Returns the outcome; raises ConfigError on bad
    input (nothing created), :class:`CampaignInterrupted` on Ctrl-C."""
    out = Path(out)
    base = check_against_scenario(spec, "campaign")
    base_yaml = to_yaml(base)
    engine_ = make_engine(engine, workers, address, out / "logs")
    if runs_per_worker is not None:
        engine_.runs_per_worker = runs_per_worker
    open_folder(out, spec, base_yaml)
    record_path = out / "rows.jsonl"
    record = RunRecord(record_path)
    aborts = _test_abort_runs()
    jobs = []
    for run in range(spec.runs):
        if run in record.rows:
            continue
        params = run_parameters(spec, run)
        overrides = run_overrides(spec, base, params)
        folder = "always" if keep_runs else "failed"
        jobs.append(Job(run, spec.scenario, overrides, params, folder, run in aborts))
    rows = {r: row for r, row in record.rows.items() if r < spec.runs}
    failed = sum(not row["passed"] for row in rows.values())
    session, start = 0, time.monotonic()

    def report() -> None:
        if progress is not None:
            elapsed = time.monotonic() - start
            progress(CampaignProgress(len(rows), failed, spec.runs, session, elapsed))

    interrupted = False
    try:
        report()
        with contextlib.closing(engine_.run(jobs)) as results:
            for result in results:
                row = result.row
                if result.folder is not None:
                    name = f"{row['run']:06d}"
                    write_run_folder(out / "runs", name, result.folder)
                    row["run_folder"] = f"runs/{name}"
                record.append(row)
                rows[row["run"]] = row
                session += 1
                failed += not row["passed"]
                report()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        record.close()
        final = read_record(record_path)  # the table from the record as it is on disk
        write_table(spec, final.values(), out / "results.parquet")
    kept = [row for r, row in final.items() if r < spec.runs]
    outcome = CampaignOutcome(
        folder=out,
        runs=spec.runs,
        rows=len(kept),
        passed=sum(bool(row["passed"]) for row in kept),
        errors=sum(row["error"] is not None for row in kept),
        session=session,
    )
    if interrupted:
        raise CampaignInterrupted(outcome)
    return outcome
