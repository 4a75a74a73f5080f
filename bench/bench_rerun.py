"""Cost of Rerun logging per simulated tick on the real scene (the issue's budget: <= 10 % of run).

Default: runs the Darias scene at 1 kHz for a few simulated seconds with both arms tracking
minimum-jerk references, three ways, alternating: no logger, a logger without a sink (the
default), and a logger saving an .rrd (buffers, send_columns per step, close). ``--task``: the
whole cutting task as ``dmpctl run`` executes it (``execution.execute``, shipped primitives), the
logger fed after every tick and flushed at every execution's end. Prints a table.

    python bench/bench_rerun.py [--seconds 4] [--rounds 3]
    python bench/bench_rerun.py --task [--rounds 1]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import sys

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from dmpctl.sim import ExecuteReference, Reference, Simulation, minimum_jerk
from dmpctl.viz.rerun_log import RerunLogger


def run_once(mode: str, seconds: float, directory: Path) -> tuple[float, float, int]:
    """Wall seconds of the loop (incl. flushes and close), of logger calls alone, and the .rrd size."""
    sim = Simulation.load()
    logger = RerunLogger.open(save=directory / f"{mode}.rrd") if mode == "rrd" else RerunLogger.open()
    if mode != "none":
        logger.log_model(sim.model, sim.data)
    steps = 2
    per_step = int(round(seconds * 1000 / steps))
    in_logger = 0.0
    started = time.perf_counter()
    for k in range(steps):
        for side, sign in (("left", 1.0), ("right", -1.0)):
            p, q = sim.tcp_pose(side)
            s, _ = minimum_jerk(np.linspace(0.0, 1.0, per_step))
            target = p + s[:, None] * np.array([0.05, 0.03 * sign, -0.04 * (-1) ** k])
            sim.submit(ExecuteReference(side, Reference(target, np.tile(q, (per_step, 1)))))
        for _ in range(per_step):
            sim.step()
            if mode != "none":
                t0 = time.perf_counter()
                logger.tick(sim)
                in_logger += time.perf_counter() - t0
        if mode != "none":
            t0 = time.perf_counter()
            for side in ("left", "right"):
                logger.step_finished(side, f"move{k}", sim.time)
            in_logger += time.perf_counter() - t0
    t0 = time.perf_counter()
    logger.close("outcome: benchmark")
    in_logger += time.perf_counter() - t0
    wall = time.perf_counter() - started
    size = (directory / f"{mode}.rrd").stat().st_size if mode == "rrd" else 0
    return wall, in_logger, size


def run_task_once(mode: str, directory: Path) -> tuple[float, float, int, float, int]:
    """The cutting task (demonstrated placement, task speeds) with the logger fed every tick:
    wall seconds of ``execute``, of logger calls, .rrd size, simulated seconds, ticks."""
    from dmpctl.task import execution, learning, placement
    from dmpctl.task.loading import load_task
    from dmpctl.task.teaching import initial_simulation

    task_file = load_task(REPO / "tasks" / "cut_eggplant.yaml")
    learned, _ = learning.load_learned(task_file, relearn=False)
    sim, _ = initial_simulation(task_file)
    placement.prepare(task_file, learned, sim, {})
    logger = RerunLogger.open(save=directory / f"task-{mode}.rrd") if mode == "rrd" else RerunLogger.open()
    spent = [0.0]
    if mode != "none":
        logger.log_model(sim.model, sim.data)
        physics_step = sim.step

        def step() -> None:
            physics_step()
            t0 = time.perf_counter()
            logger.tick(sim)
            spent[0] += time.perf_counter() - t0

        sim.step = step  # execute() binds sim.step once: every tick goes through the logger

    def progress(log) -> None:
        t0 = time.perf_counter()
        logger.step_finished(log.arm, log.step, sim.time)
        spent[0] += time.perf_counter() - t0

    start_tick = sim.tick
    started = time.perf_counter()
    result = execution.execute(task_file, learned, sim, progress=progress)
    t0 = time.perf_counter()
    logger.close("outcome: benchmark")
    spent[0] += time.perf_counter() - t0
    wall = time.perf_counter() - started
    size = (directory / f"task-{mode}.rrd").stat().st_size if mode == "rrd" else 0
    return wall, spent[0], size, result.simulated_seconds, sim.tick - start_tick


def main_task(rounds: int) -> None:
    results: dict[str, list] = {"none": [], "disabled": [], "rrd": []}
    with tempfile.TemporaryDirectory() as directory:
        for _ in range(rounds):
            for mode in results:
                results[mode].append(run_task_once(mode, Path(directory)))
    ticks = results["none"][0][4]
    base_wall = statistics.median(r[0] for r in results["none"])
    print(f"cutting task: {results['none'][0][3]:.1f} s simulated ({ticks} ticks), median of {rounds} round(s)")
    print(f"{'logger':<10} {'run wall s':>11} {'vs none':>8} {'logger µs/tick':>15} {'logger share':>13} {'rrd MB':>7}")
    for mode, rows in results.items():
        wall = statistics.median(r[0] for r in rows)
        inside = statistics.median(r[1] for r in rows)
        print(f"{mode:<10} {wall:>11.2f} {100 * (wall / base_wall - 1):>+7.1f}% {inside / ticks * 1e6:>15.2f} "
              f"{100 * inside / (wall - inside):>12.2f}% {rows[-1][2] / 1e6:>7.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--task", action="store_true", help="the whole cutting task, as dmpctl run executes it")
    args = parser.parse_args()
    if args.task:
        main_task(args.rounds)
        return
    ticks = int(round(args.seconds * 1000))
    results: dict[str, list[tuple[float, float, int]]] = {"none": [], "disabled": [], "rrd": []}
    with tempfile.TemporaryDirectory() as directory:
        for _ in range(args.rounds):
            for mode in results:
                results[mode].append(run_once(mode, args.seconds, Path(directory)))
    base = statistics.median(r[0] for r in results["none"]) / ticks * 1e6
    print(f"{args.seconds:g} s simulated ({ticks} ticks), median of {args.rounds} rounds")
    print(f"{'logger':<10} {'wall µs/tick':>13} {'logger µs/tick':>15} {'overhead':>9} {'rrd MB':>7}")
    for mode, rows in results.items():
        wall = statistics.median(r[0] for r in rows) / ticks * 1e6
        inside = statistics.median(r[1] for r in rows) / ticks * 1e6
        size = rows[-1][2] / 1e6
        print(f"{mode:<10} {wall:>13.1f} {inside:>15.2f} {100 * inside / base:>8.2f}% {size:>7.2f}")


if __name__ == "__main__":
    main()
