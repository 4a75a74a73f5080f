"""dmpctl eval's throughput with one worker and with two, on the same trials, in one run.

The same study (``--trials`` randomized placements of a shipped task, the same seed) runs with
``--jobs 1`` and with ``--jobs 2`` into scratch folders; the table gives trials per wall-clock
second and per CPU-second of the workers, and the speed-up of two workers over one (the issue's
target: at least 1.8x on two cores). It also checks that both produced the same rows (timings
apart).

    python bench/bench_eval.py [--task tasks/box_in_tray.yaml] [--trials 8]
"""

from __future__ import annotations

import argparse
import csv
import os
import resource
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from dmpctl.task.loading import load_task
from dmpctl.task.study import TIMING_COLUMNS, Study

REPO = Path(__file__).resolve().parents[1]


def children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default=str(REPO / "tasks" / "box_in_tray.yaml"))
    parser.add_argument("--trials", type=int, default=8)
    parser.add_argument("--seed", type=int, default=11)
    args = parser.parse_args()
    task_file = load_task(args.task)
    results = {}
    with tempfile.TemporaryDirectory() as scratch:
        for jobs in (1, 2):
            cpu0, wall0 = children_cpu(), time.perf_counter()
            summary = Study(task_file, Path(scratch) / f"jobs{jobs}", args.trials, args.seed, []).run(jobs=jobs)
            wall, cpu = time.perf_counter() - wall0, children_cpu() - cpu0
            with open(Path(scratch) / f"jobs{jobs}" / "trials.csv", newline="") as handle:
                rows = [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in csv.DictReader(handle)]
            results[jobs] = (wall, cpu, summary, rows)
    print(f"dmpctl eval {Path(args.task).name}: {args.trials} trials, seed {args.seed}, on {os.cpu_count()} cores")
    print(f"{'workers':>8} {'wall s':>8} {'CPU s':>8} {'trials/wall s':>14} {'trials/CPU s':>13} {'succeeded':>10}")
    for jobs, (wall, cpu, summary, _) in results.items():
        print(f"{jobs:>8} {wall:8.1f} {cpu:8.1f} {args.trials / wall:14.3f} {args.trials / cpu:13.3f} "
              f"{summary['succeeded']:>5}/{summary['trials'] - summary['refused']}")
    speedup = results[1][0] / results[2][0]
    print(f"two workers over one (wall-clock throughput): {speedup:.2f}x (target >= 1.8x)")
    print(f"the same rows with one worker and two: {results[1][3] == results[2][3]}")
    try:
        import ray
    except ImportError:
        print("Ray: not installed (pip install -e '.[ray]'): its overhead not measured")
        return
    from dmpctl.task.study import ray_runner

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": {"OPENBLAS_NUM_THREADS": "1"}})
    try:
        with tempfile.TemporaryDirectory() as scratch:
            warm = Study(task_file, Path(scratch) / "warm", 2, args.seed + 1, []).run(runner=ray_runner(args.task, "local"))  # workers start
            wall0 = time.perf_counter()
            Study(task_file, Path(scratch) / "ray", args.trials, args.seed, []).run(runner=ray_runner(args.task, "local"))
            ray_wall = time.perf_counter() - wall0
            with open(Path(scratch) / "ray" / "trials.csv", newline="") as handle:
                ray_rows = [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in csv.DictReader(handle)]
    finally:
        ray.shutdown()
    del warm
    print(f"Ray (local, 2 CPUs, workers started): {ray_wall:.1f} s wall, {args.trials / ray_wall:.3f} trials/s; "
          f"its overhead over the process pool of 2: {100 * (ray_wall / results[2][0] - 1):+.0f} % (target <= 10 %); "
          f"the same rows: {ray_rows == results[2][3]}")


if __name__ == "__main__":
    main()
