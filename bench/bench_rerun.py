"""Cost of Rerun logging per simulated tick on the real scene (the issue's budget: <= 10 % of run).

Runs the Darias scene at 1 kHz for a few simulated seconds with both arms tracking minimum-jerk
references, three ways, alternating: no logger, a logger without a sink (the default), and a
logger saving an .rrd (buffers, send_columns per step, close). Prints a table.

    python bench/bench_rerun.py [--seconds 4] [--rounds 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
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
