"""Per-tick cost of ``Darias.update_kinematics`` and the getters a controller reads (both arms).

    python bench/robot_kinematics.py [--scene robots/darias/scene.xml]

Prints a table of microseconds per call. No assertions: timings depend on the machine.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mujoco

from dmpctl.robot import SIDES, Darias


def per_call_us(fn, repeats: int) -> float:
    fn()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default=None, help="MuJoCo scene (default: Darias.load's)")
    parser.add_argument("--repeats", type=int, default=5000)
    args = parser.parse_args()
    rows = []
    for backend, current in (("pinocchio", False), ("mujoco", False), ("mujoco", True)):
        robot = Darias.load(scene=args.scene, backend=backend)
        robot.reset_home()

        def getters(robot=robot):
            for side in SIDES:
                robot.tcp_pose(side)
                robot.tcp_velocity(side)
                robot.tcp_jacobian(side)
                robot.arm_mass_matrix(side)
                robot.arm_bias(side)
                robot.hand_bias(side)

        update = per_call_us(lambda: robot.update_kinematics(current), args.repeats)
        read = per_call_us(getters, args.repeats)
        label = backend + (" (after mj_step1)" if current else "")
        rows.append((label, update, read))
    step = per_call_us(lambda: mujoco.mj_step(robot.model, robot.data), 1000)
    print(f"scene: {robot.model.nq} qpos, {robot.model.nv} dof; mj_step {step:.1f} us "
          "(robot at home, uncontrolled)")
    print(f"{'backend':<28} {'update_kinematics':>18} {'getters (2 arms)':>17} {'total':>8}")
    for label, update, read in rows:
        print(f"{label:<28} {update:>15.1f} us {read:>14.1f} us {update + read:>5.1f} us")


if __name__ == "__main__":
    main()
