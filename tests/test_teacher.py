"""The virtual teacher: moves the gravity-compensated arm through applied forces only, follows
its reference within a measured bound, and is human in a reproducible way (seeded)."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from dmpctl.sim import GravityCompensation, SetFingers, Simulation  # noqa: E402
from dmpctl.sim.teacher import HumanVariability, TeachWaypoint, VirtualTeacher, plan_demonstration  # noqa: E402

# Free space above the table, away from the objects: 8-10 cm moves with a hand command.
OFFSETS = ([0.0, 0.06, 0.08], [-0.08, 0.02, 0.10])
SHAPE = np.tile([0.0, 0.4, 0.3], 5)


def _start(side: str = "left") -> tuple[Simulation, np.ndarray, np.ndarray]:
    sim = Simulation.load()
    sim.submit(GravityCompensation(side, record=False))
    sim.step()
    position, quaternion = sim.tcp_pose(side)
    return sim, position, quaternion


def _plan(position, quaternion, seed: int = 1):
    waypoints = [
        TeachWaypoint(position + OFFSETS[0], fingers=SHAPE, duration=1.2, dwell=0.2),
        TeachWaypoint(position + OFFSETS[1], duration=1.2, dwell=0.4),
    ]
    return plan_demonstration(position, quaternion, waypoints, HumanVariability(seed=seed))


def test_plan_is_seeded_jittered_and_starts_at_the_tcp() -> None:
    p, q = np.array([0.6, 0.2, 0.9]), np.array([0.5, 0.5, 0.5, -0.5])
    a, b, c = _plan(p, q, seed=4), _plan(p, q, seed=4), _plan(p, q, seed=5)
    assert a.position.tobytes() == b.position.tobytes() and a.durations == b.durations
    assert a.durations != c.durations and not np.array_equal(a.position, c.position)
    for (duration, dwell), nominal in zip(a.durations, [(1.2, 0.2), (1.2, 0.4)]):
        assert duration != nominal[0] and abs(duration / nominal[0] - 1) <= 0.12 + 1e-9
        assert abs(dwell / nominal[1] - 1) <= 0.12 + 1e-9
    assert np.array_equal(a.position[0], p) and np.allclose(a.quaternion[0], q)
    assert len(a.hand_commands) == 1 and a.hand_commands[0].tick == 0
    # the whole demonstration can be held to a range of lengths (the paper's 10-18 s)
    longer = plan_demonstration(p, q, [TeachWaypoint(p + [0, 0, 0.1], duration=4.0)], HumanVariability(seed=1), total_range=(10, 18))
    assert longer.duration == pytest.approx(10.0, abs=2e-3)


def test_tremor_is_8_to_10_hz_and_half_a_millimetre() -> None:
    p, q = np.array([0.6, 0.2, 0.9]), np.array([1.0, 0, 0, 0])
    plan = plan_demonstration(p, q, [TeachWaypoint(p, duration=8.0)], HumanVariability(seed=2, drift=0.0, tremor=0.0005))
    wander = plan.position[1000:] - p  # after the fade-in
    spectrum = np.abs(np.fft.rfft(wander[:, 0]))
    frequencies = np.fft.rfftfreq(len(wander), 1e-3)
    assert 8.0 <= frequencies[np.argmax(spectrum)] <= 10.0
    assert 0.0003 < np.abs(wander).max() < 0.0008
    drifting = plan_demonstration(p, q, [TeachWaypoint(p, duration=8.0)], HumanVariability(seed=2, drift=0.003, tremor=0.0))
    assert 0.0005 < np.abs(drifting.position - p).max() < 0.004  # a few mm, slowly


def test_teacher_writes_nothing_but_qfrc_applied() -> None:
    sim, p, q = _start()
    teacher = VirtualTeacher(sim, "left", _plan(p, q))
    for _ in range(300):
        teacher.apply()
        sim.step()
    d = sim.data
    names = ("qpos", "qvel", "act", "ctrl", "xfrc_applied", "mocap_pos", "mocap_quat", "eq_active", "userdata", "qacc_warmstart")
    before = {name: getattr(d, name).copy() for name in names}
    applied = d.qfrc_applied.copy()
    teacher.apply()
    for name in names:
        assert getattr(d, name).tobytes() == before[name].tobytes(), name
    assert not np.array_equal(d.qfrc_applied, applied)
    arm_dofs = sim.index.arm_dof[0]
    others = np.setdiff1d(np.arange(sim.model.nv), arm_dofs)
    assert np.abs(d.qfrc_applied[arm_dofs]).max() > 0.05  # the arm is pulled ...
    hand_body_chain = np.abs(d.qfrc_applied[others])
    assert hand_body_chain.max() == 0.0  # ... and nothing beyond the hand's kinematic chain
    teacher.release()
    assert np.abs(d.qfrc_applied).max() < 1e-12


def test_the_applied_forces_alone_reproduce_the_demonstration() -> None:
    """Replaying the teacher's qfrc_applied (and its finger commands) without the teacher gives
    the same motion bit for bit: the teacher acts on the robot through nothing else."""
    sim, p, q = _start()
    start = sim.get_state()
    plan = _plan(p, q)
    teacher = VirtualTeacher(sim, "left", plan)
    forces, qpos = [], []
    for _ in range(1500):
        teacher.apply()
        forces.append(sim.data.qfrc_applied.copy())
        sim.step()
        qpos.append(sim.data.qpos.copy())
    replay, _, _ = _start()  # the same start, deterministically (also the controller's tick phase)
    assert replay.get_state().tobytes() == start.tobytes()
    command = plan.hand_commands[0]
    for k, force in enumerate(forces):
        if k == command.tick:
            replay.submit(SetFingers("left", command.fingers, command.duration))
        replay.data.qfrc_applied[:] = force
        replay.step()
        assert replay.data.qpos.tobytes() == qpos[k].tobytes(), k
    assert np.linalg.norm(replay.tcp_pose("left")[0] - p) > 0.05  # it did move


def test_arm_follows_the_reference_within_the_measured_bound() -> None:
    sim, p, q = _start()
    plan = _plan(p, q)
    teacher = VirtualTeacher(sim, "left", plan)
    while not teacher.done:
        teacher.apply()
        sim.step()
    lag = teacher.lag.summary()
    # measured for these brisk 8-10 cm moves in 1.1-1.3 s: mean 3.5 mm, max 7.3 mm with the
    # first robot model, mean 5.9 mm, max 13.4 mm, 1.9 deg mean with the current one
    assert lag["mean_mm"] < 9.0 and lag["max_mm"] < 20.0, lag
    assert lag["mean_orientation_deg"] < 4.0, lag
    assert np.linalg.norm(sim.tcp_pose("left")[0] - plan.position[-1]) < 0.003
    assert not sim.events
    # The hand was closed by a finger command, not by the drag.
    fingers = sim.controller.fingers[0]
    assert np.abs(fingers[1::3] - SHAPE[1::3]).max() < 0.05
