"""Wall time per simulated second: the full scene with both arms under the 1 kHz controller
against bare ``mj_step`` on the same scene and the same trajectory, in one run.

Both arms track slow circles (Cartesian impedance, fingers under joint impedance; the right hand
holds the knife), then the torques the controller produced are replayed through bare
``mj_step`` from the same start state, so that both runs see the same contacts. Each figure is
the best of a few repeats (the machine is shared).

    python bench/bench_sim.py [--seconds 3] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from dmpctl.sim import ControllerConfig, ExecuteReference, Reference, Simulation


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


def run_controlled(config: ControllerConfig, start: tuple, seconds: float) -> tuple[float, np.ndarray]:
    sim = Simulation.load(config=config)
    sim.set_state(start[0], finger_targets=start[1])
    references = circles(sim, seconds)
    for side, reference in references.items():
        sim.submit(ExecuteReference(side, reference))
    n = int(round(seconds * 1000))
    ctrl = np.empty((n, sim.model.nu))
    begin = time.perf_counter()
    for k in range(n):
        sim.step()
        ctrl[k] = sim.data.ctrl
    wall = time.perf_counter() - begin
    assert not sim.events, sim.events
    return wall, ctrl


def run_bare(start: tuple, ctrl: np.ndarray) -> float:
    sim = Simulation.load()
    sim.set_state(start[0])
    m, d = sim.model, sim.data
    begin = time.perf_counter()
    for row in ctrl:
        d.ctrl[:] = row
        mujoco.mj_step(m, d)
    return time.perf_counter() - begin


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    sim = Simulation.load_task_start()
    start = (sim.get_state(), sim.controller.finger_target.copy())
    rows = []
    ctrl = None
    for period in (1, 4, 8):
        config = ControllerConfig(dynamics_period=period)
        walls = []
        for _ in range(args.repeats):
            wall, ctrl_run = run_controlled(config, start, args.seconds)
            walls.append(wall)
            if period == ControllerConfig().dynamics_period:
                ctrl = ctrl_run
        rows.append((f"Simulation.step, dynamics every {period} ms", min(walls)))
    bare = min(run_bare(start, ctrl) for _ in range(args.repeats))
    rows.insert(0, ("bare mj_step (same torques replayed)", bare))
    print(f"full scene, both arms under control, {args.seconds:.1f} s simulated, best of {args.repeats}")
    print(f"{'run':44s} {'us/tick':>8s} {'wall s/sim s':>13s} {'x real time':>12s} {'vs bare':>8s}")
    for name, wall in rows:
        per_second = wall / args.seconds
        print(f"{name:44s} {per_second * 1e3:8.1f} {per_second:13.3f} {1 / per_second:12.1f} {wall / bare:8.2f}")


if __name__ == "__main__":
    main()
