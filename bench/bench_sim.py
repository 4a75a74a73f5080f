"""CPU time per simulated second: the full scene with both arms under the 1 kHz controller
against bare ``mj_step`` on the same scene and the same torques, in one run, as a ratio.

Both arms track slow circles (Cartesian impedance, the hands' servos holding their targets; the
right hand holds the knife: the shipped task's start, its cutting model on, both from
``tasks/cut_eggplant.yaml``). The controlled run and a bare replay advance side by side in chunks
of 20 ticks: a chunk of ``Simulation.step`` (controller, safety, commands, cutting, motion
capture), then the same 20 ticks of bare ``mj_step`` with the ``ctrl`` rows the controller just
wrote, from the same start state (``ctrl`` only enters ``mj_step2``, so both follow the same
trajectory and meet the same contacts). Alternating keeps both under the same load: the machine
is shared. Times are this process's CPU time (``time.process_time``); the table shows the median
of ``--repeats`` runs of each configuration.

    python bench/bench_sim.py [--seconds 3] [--repeats 3] [--periods 8,4]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the CLI runs (dmpctl.cli.single_threaded_blas)

import mujoco
import numpy as np

from dmpctl.sim import ControllerConfig, ExecuteReference, Reference, Simulation, start_holding
from dmpctl.task.initial_state import cutting_spec, grips
from dmpctl.task.loading import load_task

CHUNK = 20  # ticks
TASK = load_task(Path(__file__).resolve().parents[1] / "tasks" / "cut_eggplant.yaml").task
CUTTING = cutting_spec(TASK)


def circles(sim: Simulation, seconds: float) -> dict[str, Reference]:
    """A 5 cm circle in the horizontal plane per arm, one turn every 2 s."""
    t = np.arange(0.0, seconds, 0.001)
    w = 2 * np.pi / 2.0
    references = {}
    for side in ("left", "right"):
        p, q = sim.tcp_pose(side)
        offset = 0.05 * np.column_stack([np.cos(w * t) - 1.0, np.sin(w * t), 0 * t])
        velocity = np.zeros((len(t), 6))
        velocity[:, :2] = 0.05 * w * np.column_stack([-np.sin(w * t), np.cos(w * t)])
        references[side] = Reference(p + offset, np.tile(q, (len(t), 1)), velocity)
    return references


def paired_run(config: ControllerConfig, start: tuple, seconds: float) -> tuple[float, float, float]:
    """CPU s/tick of the controlled run and of the bare replay, alternating in chunks; and the
    largest difference of the two trajectories' qpos at the end (0: the same physics)."""
    sim = Simulation.load(config=config, cutting=CUTTING)
    sim.set_state(start[0], finger_targets=start[1])
    bare = Simulation.load()
    bare.set_state(start[0], finger_targets=start[1])
    m, d = bare.model, bare.data
    d.ctrl[:] = sim.data.ctrl
    for side, reference in circles(sim, seconds).items():
        sim.submit(ExecuteReference(side, reference))
    n = int(round(seconds * 1000)) // CHUNK * CHUNK
    rows = np.empty((CHUNK, sim.model.nu))
    ctrl = sim.data.ctrl
    ours = theirs = 0.0
    step = sim.step
    for _ in range(n // CHUNK):
        begin = time.process_time()
        for row in rows:
            step()
            row[:] = ctrl
        middle = time.process_time()
        for row in rows:
            d.ctrl[:] = row
            mujoco.mj_step(m, d)
        end = time.process_time()
        ours += middle - begin
        theirs += end - middle
    assert not sim.events, sim.events
    return ours / n, theirs / n, float(np.abs(sim.data.qpos - d.qpos).max())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--periods", type=str, default="", help="dynamics periods to compare (ticks), "
                        "default: the configured one, then 4")
    args = parser.parse_args()
    default = ControllerConfig().dynamics_period
    periods = [int(p) for p in args.periods.split(",") if p] or list(dict.fromkeys([default, 4]))
    sim = Simulation.load(cutting=CUTTING)
    start_holding(sim, grips(TASK))
    start = (sim.get_state(), sim.controller.finger_target.copy())
    print(f"full scene (nv {sim.model.nv}), both arms under control, knife in the right hand, "
          f"{args.seconds:.1f} s simulated per run, median of {args.repeats} paired runs, CPU time")
    print(f"{'run':44s} {'µs/tick':>8s} {'x real time':>12s} {'vs bare':>8s} {'bare µs/tick':>13s} {'same path':>10s}")
    for period in periods:
        runs = [paired_run(ControllerConfig(dynamics_period=period), start, args.seconds)
                for _ in range(args.repeats)]
        ours = statistics.median(r[0] for r in runs)
        bare = statistics.median(r[1] for r in runs)
        ratio = statistics.median(r[0] / r[1] for r in runs)
        drift = max(r[2] for r in runs)
        name = f"Simulation.step, dynamics every {period} ms" + (" (default)" if period == default else "")
        print(f"{name:44s} {ours * 1e6:8.1f} {1e-3 / ours:12.1f} {ratio:8.2f} {bare * 1e6:13.1f} "
              f"{'yes' if drift < 1e-9 else f'{drift:.1e}':>10s}")
    print("vs bare: ratio of the CPU times within each paired run (median); bare: mj_step with the same ctrl "
          "rows, alternating with the controlled run in 20-tick chunks; target: vs bare <= 1.5 and "
          ">= 8x real time (<= 125 µs/tick)")


if __name__ == "__main__":
    main()
