"""Benchmark: a campaign worker's resident memory over many runs, with and without recycling.

pydrake never frees a Diagram that holds Python LeafSystems (NOTES: +9-26 MB per diagram
built), so a worker that ran N harvests holds N diagrams; the local engine therefore replaces a
worker after ``runs_per_worker`` runs (``canopies_drake.campaign.local.RUNS_PER_WORKER``). This
bench runs ``--runs`` (100) tiny ``home_pose`` runs (``--set duration=0.2``: the diagram build
dominates, which is what leaks) on one worker of the local engine, ``LocalEngine.run`` as a
campaign does, and after each run reads the worker's ``VmRSS`` and ``VmHWM`` from
``/proc/<pid>/status`` (the worker then idles waiting for its next job, so the figure is
stable). Prints one line per run (the worker's generation, pid, RSS, peak), then per worker
generation the RSS after its first and last run and the growth per run, and whether the RSS is
bounded: the largest RSS of the last generation within 10 % of the first's (recycling keeps
every generation to the same sawtooth). ``--runs-per-worker 100`` shows the leak without
recycling. Last, one JSON line. Memory is not a matter of load, but the wall times are: the
machine may be shared.

    PYTHONPATH=. .venv/bin/python bench/worker_memory.py [--runs 100] [--runs-per-worker 20]
                                                        [--duration 0.2]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from canopies_drake.campaign.local import RUNS_PER_WORKER, LocalEngine
from canopies_drake.campaign.worker import Job

#: "Bounded": the last generation's largest RSS within this factor of the first's.
BOUND = 1.10


def _children() -> list[int]:
    """Live child processes of this one that run ``multiprocessing``'s spawn entry point."""
    me, out = os.getpid(), []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == me and b"spawn_main" in cmdline:
            out.append(int(entry))
    return out


def _memory(pid: int) -> tuple[float, float]:
    """(VmRSS, VmHWM) of ``pid`` in MB."""
    fields = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            fields[key] = int(value.split()[0]) / 1024
    return fields["VmRSS"], fields["VmHWM"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--runs-per-worker", type=int, default=RUNS_PER_WORKER)
    parser.add_argument("--duration", type=float, default=0.2, help="simulated s per run")
    args = parser.parse_args()
    if args.runs < 1 or args.runs_per_worker < 1:
        parser.error("--runs and --runs-per-worker: expected at least 1")

    jobs = [
        Job(run=i, scenario="home_pose", overrides=[f"duration={args.duration}"], params={})
        for i in range(args.runs)
    ]
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(
        f"{args.runs} home_pose runs of {args.duration} s on 1 worker, recycled after "
        f"{args.runs_per_worker}; {os.cpu_count()} CPUs, load average {load}"
    )
    samples, errors, pids = [], 0, []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="worker-memory-") as tmp:
        engine = LocalEngine(1, Path(tmp), runs_per_worker=args.runs_per_worker)
        for result in engine.run(jobs):
            errors += result.row.get("error") is not None
            (pid,) = _children()
            if not pids or pids[-1] != pid:
                pids.append(pid)
            rss, hwm = _memory(pid)
            samples.append(
                {
                    "run": len(samples) + 1,
                    "generation": len(pids),
                    "pid": pid,
                    "rss_mb": round(rss, 1),
                    "hwm_mb": round(hwm, 1),
                    "run_wall_s": round(result.row["wall_time_s"], 2),
                }
            )
            s = samples[-1]
            print(
                f"run {s['run']:3d}  worker {s['generation']} (pid {pid})  RSS {rss:6.1f} MB  "
                f"peak {hwm:6.1f} MB  run {s['run_wall_s']:.1f} s"
            )
    wall = time.perf_counter() - t0

    generations = []
    for g in range(1, len(pids) + 1):
        rows = [s for s in samples if s["generation"] == g]
        first, last = rows[0]["rss_mb"], rows[-1]["rss_mb"]
        growth = (last - first) / (len(rows) - 1) if len(rows) > 1 else 0.0
        generations.append(
            {
                "runs": len(rows),
                "rss_first_mb": first,
                "rss_last_mb": last,
                "rss_max_mb": max(r["rss_mb"] for r in rows),
                "hwm_mb": rows[-1]["hwm_mb"],
                "growth_mb_per_run": round(growth, 2),
            }
        )
    print()
    for g, f in enumerate(generations, 1):
        print(
            f"worker {g}: {f['runs']} runs, RSS {f['rss_first_mb']:.0f} -> {f['rss_last_mb']:.0f}"
            f" MB ({f['growth_mb_per_run']:+.1f} MB per run), peak {f['hwm_mb']:.0f} MB"
        )
    bounded = generations[-1]["rss_max_mb"] <= BOUND * generations[0]["rss_max_mb"]
    largest = max(s["rss_mb"] for s in samples)
    print(
        f"largest RSS {largest:.0f} MB over {len(samples)} runs ({errors} with an error) in "
        f"{wall:.0f} s; bounded (last worker's largest within {BOUND:.2f}x the first's): "
        f"{bounded}"
    )
    print(
        json.dumps(
            {
                "clock": "memory: /proc VmRSS, VmHWM after each run; wall: time.perf_counter",
                "runs": len(samples),
                "errors": errors,
                "runs_per_worker": args.runs_per_worker,
                "duration_s": args.duration,
                "wall_s": round(wall, 1),
                "rss_mb": [s["rss_mb"] for s in samples],
                "largest_rss_mb": largest,
                "generations": generations,
                "bounded": bounded,
                "load_average": [round(x, 2) for x in os.getloadavg()],
            }
        )
    )


if __name__ == "__main__":
    main()
