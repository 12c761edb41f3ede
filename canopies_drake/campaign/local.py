"""The local engine: a pool of worker processes, one job each at a time, managed by hand.

Why not ``concurrent.futures.ProcessPoolExecutor``: when one of its workers dies (a native
abort, SIGKILL, the OOM killer) it marks the whole pool broken and fails every in-flight future,
and finding the culprit means re-running them one by one. Here each worker is a
``multiprocessing`` ``Process`` with its own ``Pipe``; the driver waits on every busy worker's
pipe and process sentinel at once (``multiprocessing.connection.wait``), so a death is seen as
that one worker's, its job becomes a failed row naming the cause (``worker died: signal
SIGABRT``, plus the last line the worker printed since the job started, e.g. glibc's
``double free or corruption``), a fresh worker takes its place, and every other run goes on.

Workers are started with ``spawn``: a fresh interpreter whose environment the driver sets, with
one BLAS/OpenMP thread (``OMP_NUM_THREADS=OPENBLAS_NUM_THREADS=MKL_NUM_THREADS=1``) before numpy
loads. ``fork`` is never used (Drake starts threads); ``forkserver`` would fork every worker
from a server that has imported the parent's ``__main__`` (here the CLI, hence numpy and
pydrake), with the server's environment, for ~1 s saved per worker start, which reuse makes
small. Each worker is reused for up to ``runs_per_worker`` runs (imports, numba caches and the
model load cost ~6-8 s a process) and then replaced, because pydrake never frees a Diagram that
holds Python LeafSystems (+9-26 MB a run). A worker says it is ready once its imports are done;
one that dies before that is a start-up failure, not its job's, and three in a row stop the
campaign (:class:`WorkerStartError`). Workers ignore SIGINT: Ctrl-C is the driver's to handle,
which kills them (they write nothing) and keeps the rows it has.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import wait
from pathlib import Path

from canopies_drake.campaign.worker import Job, JobResult, failed_row

#: One BLAS/OpenMP thread per worker: the workers already fill the cores.
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: Runs a worker process does before it is replaced (each leaks its diagram, module docstring).
RUNS_PER_WORKER = 20
#: Consecutive workers that may die before saying they are ready.
MAX_START_FAILURES = 3


class WorkerStartError(RuntimeError):
    """Workers keep dying before they are ready (a broken environment, not a bad run)."""


def _serve(conn, log_path: str) -> None:
    """A worker's main loop: say ready, then run jobs until told to stop (None) or EOF."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    log = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    for fd in (1, 2):  # native output too (Drake, glibc), not only Python's
        os.dup2(log, fd)
    os.close(log)
    sys.stdout.reconfigure(line_buffering=True)
    from canopies_drake.campaign.worker import run_job
    from canopies_drake.runner import simulate  # noqa: F401  (the import cost, before "ready")

    conn.send(("ready", os.getpid()))
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        conn.send(("done", run_job(job)))


@contextlib.contextmanager
def _environment(values: dict[str, str]):
    """``os.environ`` with ``values`` for the block (spawn copies it into the child)."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _tail(path: Path, offset: int, limit: int = 4096) -> str:
    """The last non-empty line written to ``path`` after ``offset``, or ''."""
    try:
        with open(path, "rb") as f:
            f.seek(max(offset, os.path.getsize(path) - limit))
            lines = [line.strip() for line in f.read().decode(errors="replace").splitlines()]
    except OSError:
        return ""
    lines = [line for line in lines if line]
    return lines[-1][:300] if lines else ""


def death_cause(exitcode: int | None) -> str:
    """``worker died: signal SIGABRT`` and the like, from a process's exit code."""
    if exitcode is None:
        return "worker died: it closed its pipe"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = str(-exitcode)
        cause = f"worker died: signal {name}"
        if -exitcode == signal.SIGKILL:
            cause += " (killed: out of memory, or by hand)"
        return cause
    return f"worker died: exit status {exitcode}"


@dataclass
class _Worker:
    slot: int
    process: multiprocessing.Process
    conn: object
    log: Path
    ready: bool = False
    job: Job | None = None
    runs: int = 0
    log_offset: int = 0


class LocalEngine:
    """Runs jobs on ``workers`` local processes (module docstring); worker ``k`` prints to
    ``log_dir/worker-<k>.log``."""

    def __init__(self, workers: int, log_dir: Path, runs_per_worker: int = RUNS_PER_WORKER):
        if workers < 1 or runs_per_worker < 1:
            raise ValueError("workers and runs_per_worker must be >= 1")
        self.workers, self.log_dir, self.runs_per_worker = workers, log_dir, runs_per_worker
        self._context = multiprocessing.get_context("spawn")

    def _start(self, slot: int) -> _Worker:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log = self.log_dir / f"worker-{slot}.log"
        parent, child = self._context.Pipe()
        process = self._context.Process(
            target=_serve, args=(child, str(log)), name=f"campaign-worker-{slot}", daemon=True
        )
        with _environment(SINGLE_THREAD_ENV):
            process.start()
        child.close()
        offset = log.stat().st_size if log.exists() else 0  # the slot's earlier workers' output
        return _Worker(slot, process, parent, log, log_offset=offset)

    @staticmethod
    def _stop(worker: _Worker, *, kill: bool) -> None:
        if not kill:
            with contextlib.suppress(OSError):
                worker.conn.send(None)
            worker.process.join(timeout=10)
        if worker.process.is_alive():
            worker.process.kill()
        worker.process.join()
        worker.conn.close()

    def run(self, jobs: Iterable[Job]) -> Iterator[JobResult]:
        """Yields each job's result as it finishes (in finishing order). A worker's death
        yields its job's failed row. Closing the iterator (or Ctrl-C) kills the workers."""
        pending = deque(jobs)
        workers: dict[int, _Worker] = {}
        start_failures = 0
        clean = False
        try:
            while pending or any(w.job is not None for w in workers.values()):
                for slot in range(self.workers):
                    w = workers.get(slot)
                    idle = sum(v.job is None for v in workers.values())  # starting or ready
                    if w is None and len(pending) > idle:
                        workers[slot] = self._start(slot)
                    elif w is not None and w.ready and w.job is None and pending:
                        if w.runs >= self.runs_per_worker:
                            self._stop(w, kill=False)
                            workers[slot] = self._start(slot)
                            continue
                        w.log_offset = w.log.stat().st_size if w.log.exists() else 0
                        try:
                            w.conn.send(pending[0])
                        except OSError:  # it died idle, after its last run: not this job's
                            self._stop(w, kill=True)
                            del workers[slot]
                            continue
                        w.job = pending.popleft()
                    elif w is not None and w.ready and w.job is None:
                        self._stop(w, kill=False)  # nothing left for it
                        del workers[slot]
                waiting = [w for w in workers.values() if not w.ready or w.job is not None]
                if not waiting:
                    continue
                ready = wait([w.conn for w in waiting] + [w.process.sentinel for w in waiting])
                for w in waiting:
                    message = None
                    if w.conn in ready or w.process.sentinel in ready:
                        try:
                            if w.conn.poll():
                                message = w.conn.recv()
                        except (EOFError, OSError):
                            message = None
                    else:
                        continue
                    if message is not None:
                        kind, payload = message
                        if kind == "ready":
                            w.ready, start_failures = True, 0
                        else:
                            w.job, w.runs = None, w.runs + 1
                            yield payload
                        continue
                    # The pipe closed or the process ended without a message: it died.
                    w.process.join(timeout=5)
                    cause = death_cause(w.process.exitcode)
                    said = _tail(w.log, w.log_offset)
                    if said:
                        cause += f" ({said})"
                    self._stop(w, kill=True)
                    del workers[w.slot]
                    if w.job is None:
                        start_failures += 1
                        if start_failures >= MAX_START_FAILURES:
                            raise WorkerStartError(
                                f"{start_failures} campaign workers died before they were "
                                f"ready: {cause}; see {w.log}"
                            )
                    else:
                        yield JobResult(failed_row(w.job, cause, w.process.pid))
            clean = True
        finally:
            for w in workers.values():
                self._stop(w, kill=not (clean and w.ready))
