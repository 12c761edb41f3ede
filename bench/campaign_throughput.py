"""Benchmark: campaign throughput, the smoke spec on 2 workers, local processes and Ray.

Runs the ``smoke`` campaign (``configs/campaigns/smoke.yaml``: ``random_row_harvest``, scripted
perception, 2 s simulated per run) with ``--runs`` runs (8; the spec's seeds depend only on the
run index, so these are its 4 runs and 4 more) into a temporary folder, with
``canopies_drake.campaign.run_campaign`` on ``--workers`` (2) processes of the local engine, then,
if Ray is importable, on a local Ray instance of as many CPUs. Per engine it prints:

* **wall time** of the whole campaign, from the call to its return (spec checks, worker
  start-up, the runs, the table; for Ray from before ``ray.init``), and the runs per hour;
* **the first row's latency** (from the same start: spawning the workers, their imports, the
  first diagram build and run) against the **steady rate**: the runs after every worker's first
  over the time from the ``workers``-th row to the last (needs ``--runs`` > ``--workers``);
  the first row's latency less its run's own ``wall_time_s`` is the start-up cost;
* **CPU time**. Local: the driver process (``getrusage(RUSAGE_SELF)``) plus its workers
  (``getrusage(RUSAGE_CHILDREN)``: a child counts once waited for, and the engine joins its
  workers before ``run_campaign`` returns). Ray: the driver plus every process of the Ray
  instance, read from ``/proc/<pid>/stat`` (user + system, and their own waited-for children)
  just before ``ray.shutdown()``: the bench starts Ray itself so that they are still there;
  every Ray process is a descendant of the driver, so GCS, raylet and Ray's agents count, and
  the workers' share (processes named ``ray::...``) is printed apart;
* **per run** (the table's medians): wall time in the worker, the simulation alone, the
  worker's CPU time;
* **peak RSS of a worker**. Local: ``ru_maxrss`` of ``RUSAGE_CHILDREN``, the largest child
  waited for (the workers; run first, before Ray starts children of its own). Ray: the largest
  ``VmHWM`` of its ``ray::`` processes.

Both cores of this machine may be shared with other jobs: the load average is printed first;
compare engines within one invocation. Last, one JSON line of the figures.

    .venv/bin/python bench/campaign_throughput.py [--runs 8] [--workers 2] [--no-ray]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

from canopies_drake.campaign import load_campaign, read_results, run_campaign

_TICK = os.sysconf("SC_CLK_TCK")


class Timeline:
    """The ``progress`` callback of ``run_campaign``: when each row came in, from ``start``."""

    def __init__(self):
        self.start = time.perf_counter()
        self.rows: list[float] = []

    def __call__(self, progress) -> None:
        if progress.session > len(self.rows):
            self.rows.append(time.perf_counter() - self.start)


def _cpu_self() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _cpu_children() -> tuple[float, float]:
    """CPU seconds of the waited-for children and the largest one's peak RSS [MB]."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime, r.ru_maxrss / 1024


def _figures(out: Path, timeline: Timeline, wall: float, workers: int) -> dict:
    table = read_results(out)
    rows = table.to_pylist()
    first = json.loads((out / "rows.jsonl").read_text().splitlines()[0])
    n = len(rows)
    steady = None
    if n > workers and timeline.rows[-1] > timeline.rows[workers - 1]:
        steady = (n - workers) / (timeline.rows[-1] - timeline.rows[workers - 1]) * 3600

    def median(column: str) -> float:
        return statistics.median(r[column] for r in rows if r[column] is not None)

    return {
        "runs": n,
        "errors": sum(r["error"] is not None for r in rows),
        "wall_s": round(wall, 2),
        "runs_per_hour": round(n / wall * 3600, 1),
        "first_row_s": round(timeline.rows[0], 2),
        "first_run_wall_s": round(first["wall_time_s"], 2),
        "startup_s": round(timeline.rows[0] - first["wall_time_s"], 2),
        "steady_runs_per_hour": None if steady is None else round(steady, 1),
        "run_wall_s_median": round(median("wall_time_s"), 2),
        "run_sim_wall_s_median": round(median("sim_wall_time_s"), 2),
        "run_cpu_s_median": round(median("cpu_time_s"), 2),
    }


def bench_local(runs: int, workers: int, parent: Path) -> dict:
    spec = load_campaign("smoke", runs=runs)
    out = parent / "local"
    cpu0, (child0, _) = _cpu_self(), _cpu_children()
    timeline = Timeline()
    run_campaign(spec, out, workers=workers, engine="local", progress=timeline)
    wall = time.perf_counter() - timeline.start
    driver = _cpu_self() - cpu0
    child1, peak = _cpu_children()
    figures = _figures(out, timeline, wall, workers)
    figures.update(
        cpu_s=round(driver + child1 - child0, 2),
        cpu_driver_s=round(driver, 2),
        cpu_workers_s=round(child1 - child0, 2),
        worker_peak_rss_mb=round(peak, 1),
        cpu_measured="driver RUSAGE_SELF + RUSAGE_CHILDREN (the workers, once joined)",
    )
    return figures


def _descendants(root: int) -> list[int]:
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            parents[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, frontier = [], [root]
    while frontier:
        pid = frontier.pop()
        children = [p for p, pp in parents.items() if pp == pid]
        out += children
        frontier += children
    return out


def _process(pid: int) -> tuple[str, float, float] | None:
    """A process's command line, CPU seconds (its own and its waited-for children's) and peak
    RSS [MB], or None if it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    # Fields after the command: state is index 0, so utime..cstime are 11..14 (stat(5) 14..17).
    cpu = sum(int(f) for f in fields[11:15]) / _TICK
    hwm = next((line.split()[1] for line in status.splitlines() if line.startswith("VmHWM")), 0)
    return cmdline.strip(), cpu, int(hwm) / 1024


def bench_ray(runs: int, workers: int, parent: Path) -> dict:
    import ray

    spec = load_campaign("smoke", runs=runs)
    out = parent / "ray"
    cpu0 = _cpu_self()
    timeline = Timeline()
    # Started here, not by the engine (which then leaves it running), so that its processes
    # can be read before they exit; the engine's own options.
    ray.init(
        num_cpus=workers,
        include_dashboard=False,
        log_to_driver=False,
        logging_level=logging.WARNING,
    )
    init_s = time.perf_counter() - timeline.start
    try:
        run_campaign(spec, out, workers=workers, engine="ray", progress=timeline)
        wall = time.perf_counter() - timeline.start
        processes = [p for p in map(_process, _descendants(os.getpid())) if p is not None]
    finally:
        ray.shutdown()
    driver = _cpu_self() - cpu0
    ray_workers = [p for p in processes if p[0].startswith("ray::")]
    figures = _figures(out, timeline, wall, workers)
    figures.update(
        ray_init_s=round(init_s, 2),
        cpu_s=round(driver + sum(p[1] for p in processes), 2),
        cpu_driver_s=round(driver, 2),
        cpu_workers_s=round(sum(p[1] for p in ray_workers), 2),
        cpu_ray_daemons_s=round(sum(p[1] for p in processes if p not in ray_workers), 2),
        ray_processes=len(processes),
        worker_peak_rss_mb=round(max((p[2] for p in ray_workers), default=0.0), 1),
        cpu_measured="driver RUSAGE_SELF + /proc of every Ray process before ray.shutdown()",
    )
    return figures


def _print(name: str, f: dict) -> None:
    cores = f["cpu_s"] / f["wall_s"]
    print(
        f"{name}: {f['runs']} runs ({f['errors']} with an error) in {f['wall_s']:.1f} s wall = "
        f"{f['runs_per_hour']:.0f} runs/h; CPU {f['cpu_s']:.1f} s = {cores:.2f} cores busy "
        f"(driver {f['cpu_driver_s']:.1f} s, workers {f['cpu_workers_s']:.1f} s"
        + (f", Ray's daemons {f['cpu_ray_daemons_s']:.1f} s" if "cpu_ray_daemons_s" in f else "")
        + ")"
    )
    if "ray_init_s" in f:
        print(f"  ray.init {f['ray_init_s']:.1f} s ({f['ray_processes']} Ray processes)")
    steady = f["steady_runs_per_hour"]
    print(
        f"  first row after {f['first_row_s']:.1f} s (its run took {f['first_run_wall_s']:.1f} s "
        f"in its worker: {f['startup_s']:.1f} s of start-up); steady, after every worker's "
        f"first run: {'-' if steady is None else f'{steady:.0f}'} runs/h"
    )
    print(
        f"  per run (median): {f['run_wall_s_median']:.1f} s in its worker, "
        f"{f['run_sim_wall_s_median']:.1f} s of it simulating, {f['run_cpu_s_median']:.1f} s CPU; "
        f"worker peak RSS {f['worker_peak_rss_mb']:.0f} MB"
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=8, help="runs of the smoke spec")
    parser.add_argument("--workers", type=int, default=2, help="parallel workers")
    parser.add_argument("--no-ray", action="store_true", help="the local engine only")
    args = parser.parse_args()
    if args.runs < 1 or args.workers < 1:
        parser.error("--runs and --workers: expected at least 1")

    spec = load_campaign("smoke", runs=args.runs)
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(
        f"smoke campaign: {args.runs} runs of {spec.scenario} ({' '.join(spec.overrides)}) on "
        f"{args.workers} workers; {os.cpu_count()} CPUs, load average {load}"
    )
    results: dict = {"runs": args.runs, "workers": args.workers, "local": None, "ray": None}
    with tempfile.TemporaryDirectory(prefix="campaign-bench-") as tmp:
        results["local"] = bench_local(args.runs, args.workers, Path(tmp))
        _print("local", results["local"])
        if args.no_ray:
            print("ray: skipped (--no-ray)")
        else:
            try:
                import ray  # noqa: F401
            except ImportError:
                print("ray: not installed (pip install -e '.[cluster]'); skipped")
            else:
                results["ray"] = bench_ray(args.runs, args.workers, Path(tmp))
                _print("ray", results["ray"])
    print(json.dumps(results))


if __name__ == "__main__":
    main()
