"""A whole shipped task on the simulator: outcome per placement, success rate, speed vs real time.

    python bench/bench_task.py                      # the cutting task: demonstrated placement at 1x and 2x, 10 moved ones, 50 random
    python bench/bench_task.py --task tasks/box_in_tray.yaml --jobs 2   # another task (its moved placements: --place)
    python bench/bench_task.py --random 10 --no-fixed --jobs 2
    python bench/bench_task.py --profile            # one 2x run under cProfile: where the time goes

Each run is ``dmpctl run`` without the CLI (``dmpctl.task.execution.run_task``) into a scratch
folder; a refused placement (out of reach, overlapping) counts as refused, not as a failure.
Prints one row per run (which checks failed, simulated, wall and CPU time; the real-time factor
is simulated over CPU seconds, as the machine is shared) and the totals. The issue's
targets: success at the demonstrated placement at 1x and 2x and at >= 8 moved ones at 2x; the
success rate over 50 random placements; 2x runs at least 5x faster than real time.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the CLI runs (dmpctl.cli.single_threaded_blas)
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

TASK = REPO / "tasks" / "cut_eggplant.yaml"
#: Moved placements of the cutting task at 2x: eggplant and board by up to +-10 cm, the eggplant turned by up to +-45 deg.
MOVED = [
    ("eggplant=0.55,0.25,0deg",),
    ("eggplant=0.45,0.25,-20deg",),
    ("eggplant=0.50,0.30,-45deg",),
    ("eggplant=0.55,0.22,20deg",),
    ("board=0.60,-0.05,0deg",),
    ("board=0.55,-0.12,10deg",),
    ("eggplant=0.52,0.28,-30deg", "board=0.62,-0.08,-5deg"),
    ("eggplant=0.60,0.26,-45deg", "board=0.65,-0.05,0deg"),  # the first eight are tests/test_run.py's
    ("eggplant=0.58,0.24,10deg", "board=0.58,-0.02,5deg"),
    ("eggplant=0.48,0.30,-10deg", "board=0.60,-0.10,0deg"),
]


def one_run(task: Path, label: str, speed: float | None, place: tuple[str, ...] = (), seed: int | None = None) -> dict:
    from dmpctl.errors import DmpctlError
    from dmpctl.task.execution import run_task
    from dmpctl.task.loading import load_task

    task_file = load_task(task)
    with tempfile.TemporaryDirectory() as scratch:
        begun, cpu = time.perf_counter(), time.process_time()
        try:
            result = run_task(task_file, speed=speed, place=list(place), randomize_seed=seed, out=Path(scratch) / "run")
        except DmpctlError as error:
            return {"label": label, "status": "refused", "detail": str(error), "wall": time.perf_counter() - begun,
                    "cpu": time.process_time() - cpu}
        cpu = time.process_time() - cpu  # the whole run_task (set-up, placing, outcome), this process's CPU
    failed = [c.name for c in result.outcome.failed()]
    return {
        "label": label, "status": "success" if result.succeeded else "failed",
        "detail": ", ".join(failed) or "-", "placements": result.placements,
        "simulated": result.simulated_seconds, "wall": result.wall_seconds, "cpu": cpu, "profile": result.profile,
        "checks": {c.name: c.detail for c in result.outcome.checks},
        "strokes": sum(e.step == "cut" for e in result.executions),  # executions of the cut (repeat until)
    }


def _run(args: tuple) -> dict:
    return one_run(*args)


def print_table(rows: list[dict], verbose: bool, header: bool = True) -> None:
    if header:
        print(f"{'run':<44} {'result':<8} {'sim s':>6} {'wall s':>7} {'cpu s':>6} {'x real':>7}  failed checks / why refused")
    for r in rows:
        sim, wall, cpu = r.get("simulated"), r.get("wall"), r.get("cpu")
        speedup = f"{sim / cpu:7.1f}" if sim else "      -"  # simulated over CPU seconds: the machine is shared
        sim_text = f"{sim:6.1f}" if sim else "     -"
        print(f"{r['label']:<44} {r['status']:<8} {sim_text} {wall:7.1f} {cpu:6.1f} {speedup}  {r['detail']}")
        if verbose and "checks" in r:
            for name, detail in r["checks"].items():
                print(f"{'':<46}{name}: {detail}")


def summary(rows: list[dict], what: str) -> None:
    ran = [r for r in rows if r["status"] != "refused"]
    ok = sum(r["status"] == "success" for r in ran)
    refused = len(rows) - len(ran)
    print(f"{what}: {ok}/{len(ran)} succeeded ({100 * ok / max(len(ran), 1):.0f} %), {refused} refused before moving")


def profile_run(task: Path, rows: int = 18) -> None:
    from dmpctl.task.execution import execute
    from dmpctl.task.loading import load_task
    from dmpctl.task.staleness import load_learned
    from dmpctl.task.teaching import initial_simulation

    task_file = load_task(task)
    learned, _ = load_learned(task_file)
    sim, _ = initial_simulation(task_file)
    profiler = cProfile.Profile()
    begun = time.perf_counter()
    profiler.enable()
    result = execute(task_file, learned, sim)
    profiler.disable()
    wall = time.perf_counter() - begun
    print(f"2x run: {result.simulated_seconds:.1f} s simulated in {wall:.1f} s ({result.simulated_seconds / wall:.1f}x real time, "
          f"{wall / result.simulated_seconds * 1e3:.0f} us per 1 ms tick, under the profiler)")
    stream = io.StringIO()
    pstats.Stats(profiler, stream=stream).sort_stats("tottime").print_stats(rows)
    print(stream.getvalue())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--random", type=int, default=50, help="random placements (--randomize --seed 0..N-1)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--no-fixed", action="store_true", help="skip the demonstrated and moved placements")
    parser.add_argument("--jobs", type=int, default=1, help="runs in parallel (processes)")
    parser.add_argument("--profile", action="store_true", help="profile one 2x run and stop")
    parser.add_argument("--profile-rows", type=int, default=18, help="functions the profile lists")
    parser.add_argument("--verbose", action="store_true", help="every check's detail")
    parser.add_argument("--task", type=Path, default=TASK, help="the task file (default: the cutting task)")
    parser.add_argument("--place", action="append", default=[],
                        help="a moved placement to run at 2x, e.g. 'box=0.5,0.2,10deg tray=0.6,-0.1,0deg' (repeatable; "
                             "default for the cutting task: its ten)")
    args = parser.parse_args()
    task = args.task.resolve()
    if args.profile:
        profile_run(task, args.profile_rows)
        return
    from dmpctl.task.loading import load_task
    from dmpctl.task.staleness import load_learned
    from dmpctl.task.workspace import randomized_area

    task_file = load_task(task)
    load_learned(task_file)  # learn once, before the workers read the primitives
    moved = [tuple(p.split()) for p in args.place] or (MOVED if task == TASK else [])
    jobs: list[tuple] = []
    if not args.no_fixed:
        jobs += [(task, "demonstrated placement, 1x", 1.0), (task, "demonstrated placement, 2x", None)]
        jobs += [(task, " ".join(p), None, p) for p in moved]
    jobs += [(task, f"--randomize --seed {s}", None, (), s) for s in range(args.first_seed, args.first_seed + args.random)]
    for name, fraction in randomized_area(task_file.task).items():
        print(f"{name}: randomized over {fraction * 100:.0f} % of the workspace's area")
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = []
        for row in pool.map(_run, jobs):
            print_table([row], args.verbose, header=not rows)
            rows.append(row)
            sys.stdout.flush()
    print()
    print_table(rows, args.verbose)
    print()
    if not args.no_fixed:
        summary(rows[:2], "demonstrated placement (1x, 2x)")
        if moved:
            summary(rows[2:2 + len(moved)], "moved placements at 2x")
    randoms = [r for r in rows if r["label"].startswith("--randomize")]
    if randoms:
        summary(randoms, f"{len(randoms)} random placements at 2x")
    fast = [r for r in rows if r.get("simulated") and "1x" not in r["label"]]
    if fast:
        sim = sum(r["simulated"] for r in fast)
        wall = sum(r["wall"] for r in fast)
        cpu = sum(r["cpu"] for r in fast)
        print(f"2x runs: {sim:.0f} s simulated in {cpu:.0f} s of CPU time: {sim / cpu:.1f}x real time (target >= 5x); "
              f"{wall:.0f} s of wall time ({sim / wall:.1f}x, {args.jobs} job(s) in parallel on a shared machine)")


if __name__ == "__main__":
    main()
