"""The Ray engine: the same :func:`canopies_drake.campaign.worker.run_job` as Ray tasks.

``pip install -e '.[cluster]'`` installs Ray; this module imports it only when used. With an
``address`` it joins that cluster (``ray.init(address=...)``; every node needs this package
installed at the same commit, since tasks name their scenario and configs by path); without, it
starts a local Ray instance of ``workers`` CPUs and shuts it down at the end.

Each task takes one CPU, has one BLAS/OpenMP thread (its ``runtime_env``), is never retried
(``max_retries=0``: a run that crashes its worker would crash it again; its row says so) and
its worker process is replaced after ``runs_per_worker`` tasks (``max_calls``; pydrake leaks
each diagram). A task whose worker dies (``WorkerCrashedError``, Ray's ``OutOfMemoryError``,
a lost node) gives that run's failed row (``worker died: WorkerCrashedError: ...``); the others
go on. At most ``workers`` tasks are in flight (on a cluster, by default as many as it has CPUs),
so that Ctrl-C has little to cancel.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator

from canopies_drake.campaign.local import RUNS_PER_WORKER, SINGLE_THREAD_ENV
from canopies_drake.campaign.worker import Job, JobResult, failed_row, run_job

INSTALL_HINT = "--engine ray needs Ray: pip install -e '.[cluster]'"


class RayMissing(ImportError):
    """Ray is not installed (:data:`INSTALL_HINT`)."""


def import_ray():
    """The ``ray`` module, or :class:`RayMissing`."""
    try:
        import ray
    except ImportError:
        raise RayMissing(INSTALL_HINT) from None
    return ray


class RayEngine:
    """Runs jobs as Ray tasks (module docstring)."""

    def __init__(
        self,
        workers: int | None,
        address: str | None = None,
        runs_per_worker: int = RUNS_PER_WORKER,
    ):
        self.ray = import_ray()
        self.workers, self.address, self.runs_per_worker = workers, address, runs_per_worker

    def _init(self) -> bool:
        """Connects to Ray; returns whether this engine started (and so must stop) it."""
        ray = self.ray
        if ray.is_initialized():
            return False
        options = {"log_to_driver": False, "logging_level": logging.WARNING}
        if self.address is None:
            ray.init(num_cpus=self.workers, include_dashboard=False, **options)
        else:
            ray.init(address=self.address, **options)
        return True

    def run(self, jobs: Iterable[Job]) -> Iterator[JobResult]:
        """Yields each job's result as it finishes; closing the iterator cancels the rest."""
        ray = self.ray
        started = self._init()
        task = ray.remote(
            num_cpus=1,
            max_retries=0,
            max_calls=self.runs_per_worker,
            runtime_env={"env_vars": SINGLE_THREAD_ENV},
        )(run_job)
        limit = self.workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        pending = list(jobs)[::-1]
        flight: dict = {}
        try:
            while pending or flight:
                while pending and len(flight) < limit:
                    job = pending.pop()
                    flight[task.remote(job)] = job
                done, _ = ray.wait(list(flight), num_returns=1)
                for ref in done:
                    job = flight.pop(ref)
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.RayError as e:
                        detail = str(e).strip().splitlines()
                        cause = f"worker died: {type(e).__name__}"
                        if detail:
                            cause += f": {detail[0][:300]}"
                        result = JobResult(failed_row(job, cause))
                    yield result
        finally:
            for ref in flight:
                ray.cancel(ref, force=True)
            if started:
                ray.shutdown()
