"""Benchmark: ``dmpctl learn`` and step planning on the paper's workload, one table.

    python bench/bench_learning.py          # about 20 s on 2 shared cores

Every step of ``tasks/cut_eggplant.yaml`` gets a synthetic 15 s demonstration at 1 kHz (a
minimum-jerk reach with a lateral bump, a turn of the hand, the fingers closing, an 9 Hz
tremor of 0.5 mm and a slow drift of 3 mm like the scripted teacher's), saved as a recording
in a temporary copy of the task. Then, per step: time to load and check the recording, to fit
the 22-value primitive, to measure its reproduction, to write the primitives file, and to plan
one execution at 2x speed from a moving start (medians of a few runs after a warm-up), and
the fit errors. Times are wall-clock on a shared machine: +-20 %.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from dmpctl.maths import quat_conjugate, quat_exp, quat_log, quat_multiply  # noqa: E402
from dmpctl.task import learning, primitives_file  # noqa: E402
from dmpctl.task.frames import Pose, as_pose, from_frame  # noqa: E402
from dmpctl.task.loading import load_task  # noqa: E402
from dmpctl.task.planning import ArmState, ExecutionSettings, plan_step  # noqa: E402
from dmpctl.task.recording import Recording, check_continuity, load, save  # noqa: E402
from dmpctl.task.schema import rpy_to_quat  # noqa: E402

DURATION, RATE, REPEATS = 15.0, 1000.0, 5
OBJECTS = {
    "eggplant": np.array([0.50, 0.25, 0.78, *rpy_to_quat((0, 0, 20))]),
    "board": np.array([0.55, -0.05, 0.76, *rpy_to_quat((0, 0, 5))]),
    "knife": np.array([0.45, -0.30, 0.97, *rpy_to_quat((0, 180, 0))]),
}
GOALS = {"world": ((0.45, 0.28, 1.0), (0, 90, 0)), "eggplant": ((-0.04, 0, 0.005), (0, 90, -90)), "board": ((-0.06, 0, 0.042), (0, 90, -90))}


def demonstration(task_file, arm: str, step: str, rng: np.random.Generator) -> Recording:
    frame = task_file.task.step(arm, step).goal.frame
    position, rpy = GOALS[frame]
    relative = Pose(np.array(position), rpy_to_quat(rpy))
    goal = relative if frame == "world" else from_frame(relative, as_pose(OBJECTS[frame]))
    sign = 1.0 if arm == "left" else -1.0
    start = Pose(np.array([0.40, 0.30 * sign, 1.02]), rpy_to_quat((0, 90, 0)))
    n = int(DURATION * RATE) + 1
    t = np.arange(n) / RATE
    s = (lambda u: 10 * u**3 - 15 * u**4 + 6 * u**5)(t / DURATION)[:, None]
    bump = np.sin(np.pi * t / DURATION)[:, None] ** 2
    tremor = 0.0005 * np.sin(2 * np.pi * 9.0 * t[:, None] + rng.uniform(0, 2 * np.pi, 3))
    drift = 0.003 * np.sin(2 * np.pi * 0.1 * t[:, None] + rng.uniform(0, 2 * np.pi, 3)) * bump
    tcp_pos = start.position + s * (goal.position - start.position) + bump * np.array([0, 0.04 * sign, 0.06]) + tremor + drift
    turn = quat_log(quat_multiply(goal.quaternion, quat_conjugate(start.quaternion)))
    tcp_quat = quat_multiply(quat_exp(s * turn + bump * np.array([0, 0, 0.15])), start.quaternion)
    names = tuple(task_file.task.scene.objects)
    return Recording(
        task=task_file.task.name, step=step, arm=arm, t=t, arm_q=np.zeros((n, 7)),
        hand_q=s * task_file.task.hand_shape("wrap"), tcp_pos=tcp_pos, tcp_quat=tcp_quat,
        objects=np.broadcast_to(np.stack([OBJECTS[k] for k in names]), (n, len(names), 7)).copy(),
        object_names=names, rate_hz=RATE, created_by="bench/bench_learning.py",
    )


def median_time(function, repeats: int = REPEATS) -> tuple[float, object]:
    result = function()  # warm-up
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - started)
    return float(np.median(times)), result


def main() -> None:
    folder = Path(tempfile.mkdtemp(prefix="bench_learning_"))
    try:
        shutil.copy(REPO / "tasks" / "cut_eggplant.yaml", folder)
        task_file = load_task(folder / "cut_eggplant.yaml")
        rng = np.random.default_rng(0)
        pairs = learning.select_steps(task_file)
        for arm, step in pairs:
            save(demonstration(task_file, arm, step, rng), task_file.recording_path(arm, step))
        header = ("step", "load ms", "fit ms", "check ms", "save ms", "plan 2x ms", "pos mm", "rot deg", "fing deg", "goal mm")
        rows = []
        for arm, step in pairs:
            path = task_file.recording_path(arm, step)
            spec = task_file.task.step(arm, step)
            t_load, recording = median_time(lambda: load(path, expect_task=task_file.task.name, expect_step=step, expect_arm=arm))
            check_continuity(recording, str(path))
            settings = learning.dmp_settings(spec)
            t_fit, primitive = median_time(lambda: learning.fit_recording(recording, settings, str(path)))
            samples = learning.demo_samples(recording)
            t_check, errors = median_time(lambda: learning.reproduction_errors(primitive, recording.t, samples))
            learned = learning.learn_step(task_file, arm, step)
            target = primitives_file.primitives_path(task_file, arm, step)
            t_save, _ = median_time(lambda: primitives_file.save(learned, target))
            state = ArmState(position=recording.tcp_pos[0] + 0.05, quaternion=recording.tcp_quat[0], fingers=np.zeros(15),
                             velocity=np.array([0.05, 0, 0, 0, 0.2, 0]))
            run_settings = ExecutionSettings.of_step(task_file.task, arm, step)
            t_plan, _ = median_time(lambda: plan_step(learned, state, OBJECTS, run_settings))
            rows.append((f"{arm}.{step}", *(f"{x * 1e3:.0f}" for x in (t_load, t_fit, t_check, t_save, t_plan)),
                         f"{errors.position_rmse_mm:.3f}", f"{errors.orientation_rmse_deg:.4f}", f"{errors.finger_rmse_deg:.4f}",
                         f"{errors.goal_position_mm:.3f}"))
        started = time.perf_counter()
        learning.learn(task_file)
        total = time.perf_counter() - started
        widths = [max(len(r[k]) for r in (header, *rows)) for k in range(len(header))]
        print(f"{DURATION:g} s demonstrations at {RATE:g} Hz, 22 values, n_basis from the task file; medians of {REPEATS}")
        for row in (header, *rows):
            print("  ".join(c.ljust(w) if k == 0 else c.rjust(w) for k, (c, w) in enumerate(zip(row, widths))))
        print(f"whole `learn` of {len(pairs)} steps (load, check, fit, measure, write): {total:.2f} s")
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
