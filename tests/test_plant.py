"""The robot behind its interface (``dmpctl.robot.interface``: joint state in, torques and finger
targets out) with the controller's kinematics and dynamics from Pinocchio (``InterfacePlant``).

- On seeded random states of the simulated Darias, the Pinocchio plant fills the controller's
  inputs as MuJoCo's forward pass does (TCP pose and twist, joints, bias, carried weight: to
  rounding; J to rounding; M⁻¹Jᵀ to the hand's coupling, ≤ 1e-3 of it, as
  ``tests/test_pinocchio_dynamics.py`` explains).
- Closed loop: the simulated Darias driven through ``SimulatedDarias`` with Pinocchio's dynamics
  executes a reference as with MuJoCo's, to a micrometre.
- Where no MuJoCo runs (imported as missing, in a child process): the same commanded robot over
  ``RigidBodyDarias`` (Pinocchio's forward dynamics) holds, tracks, yields in gravity
  compensation, and serves over UDP, refusing what only a simulator can do.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from concurrent.futures import Future
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("pinocchio")

from dmpctl.sim import ExecuteReference, GravityCompensation, Simulation  # noqa: E402
from dmpctl.sim.plant import InterfacePlant, MujocoPlant, SimulatedDarias  # noqa: E402
from dmpctl.sim.scripted import minimum_jerk_reference  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[1]
#: worst error allowed, per quantity (absolute: m, unit quaternion, rad, rad/s; relative: the rest)
TOLERANCES = {"rows": 1e-11, "bias": 1e-11, "gravcomp": 1e-11, "jacobian": 1e-12, "minv_jt": 1e-3, "constraint": 0.0}


def random_state(sim: Simulation, rng: np.random.Generator) -> None:
    m, d, ix = sim.model, sim.data, sim.index
    low, high = ix.arm_range[..., 0], ix.arm_range[..., 1]
    d.qpos[ix.arm_qpos] = rng.uniform(low, high)
    d.qvel[ix.arm_dof] = rng.uniform(-0.8, 0.8, ix.arm_dof.shape) * ix.arm_velocity_limit
    d.qpos[ix.hand_qpos] = rng.uniform(ix.finger_lower, ix.finger_upper, ix.hand_qpos.shape)
    d.qvel[ix.hand_dof] = rng.uniform(-1.0, 1.0, ix.hand_dof.shape)
    d.qpos[ix.hand_distal_qpos] = d.qpos[ix.hand_qpos.reshape(2, 5, 3)[:, :, 2]]  # the coupling holds
    d.qvel[ix.hand_distal_dof] = d.qvel[ix.hand_dof.reshape(2, 5, 3)[:, :, 2]]
    mujoco.mj_forward(m, d)


def plant_errors(seed: int, draws: int = 12) -> dict[str, float]:
    """The worst error of each of the plant's quantities over ``draws`` random states, as a ratio
    of its tolerance (≤ 1: agrees)."""
    rng = np.random.default_rng(seed)
    sim = Simulation.load()
    reference = MujocoPlant(sim.model, sim.data, sim.index)
    pinocchio = InterfacePlant(SimulatedDarias(sim.model, sim.data, sim.index))
    worst = dict.fromkeys(TOLERANCES, 0.0)
    for _ in range(draws):
        random_state(sim, rng)
        sim.data.qfrc_constraint[sim.index.arm_dof] = rng.normal(0.0, 3.0, (2, 7))
        expected = {"rows": reference.measured_rows.copy(), "bias": reference.bias.copy(),
                    "gravcomp": reference.gravcomp.copy(), "constraint": reference.constraint.copy()}
        J_ref, minv_ref = np.zeros((2, 6, 7)), np.zeros((2, 6, 7))
        reference.refresh_kinematics(J_ref, minv_ref)
        pinocchio.begin_tick()  # SimulatedDarias.read runs mj_step1: positions and velocities only
        J, minv = np.zeros((2, 6, 7)), np.zeros((2, 6, 7))
        pinocchio.refresh_kinematics(J, minv)
        rows = pinocchio.measured_rows
        quaternion_error = np.minimum(np.abs(rows[:, :4] - expected["rows"][:, :4]).max(axis=1),
                                      np.abs(rows[:, :4] + expected["rows"][:, :4]).max(axis=1)).max()
        errors = {"rows": max(quaternion_error, np.abs(rows[:, 4:] - expected["rows"][:, 4:]).max()),
                  "bias": np.abs(pinocchio.bias - expected["bias"]).max() / max(1.0, np.abs(expected["bias"]).max()),
                  "gravcomp": np.abs(pinocchio.gravcomp - expected["gravcomp"]).max() / max(1.0, np.abs(expected["gravcomp"]).max()),
                  "jacobian": np.abs(J - J_ref).max(),
                  "minv_jt": np.abs(minv - minv_ref).max() / np.abs(minv_ref).max(),
                  "constraint": np.abs(pinocchio.constraint - expected["constraint"]).max()}
        for name, error in errors.items():
            tolerance = TOLERANCES[name]
            worst[name] = max(worst[name], error / tolerance if tolerance else (0.0 if error == 0 else np.inf))
    return worst


def test_the_pinocchio_plant_gives_the_controller_what_mujoco_gives_it() -> None:
    worst = plant_errors(seed=7)
    assert all(ratio <= 1.0 for ratio in worst.values()), worst
    assert worst["minv_jt"] > 1e-3  # the coupling is seen (a plant reading MuJoCo's M would not show it)


def _execute(dynamics: str):
    sim = Simulation.load(dynamics=dynamics)
    p, q = sim.tcp_pose("left")
    reference = minimum_jerk_reference(p, q, p + [0.05, 0.10, 0.10], q, 1.5)
    future: Future = Future()
    sim.submit(ExecuteReference("left", reference, record=True, result=future))
    sim.run(1.6)
    sim.submit(GravityCompensation("right", record=False))
    sim.run(0.5)
    return sim, reference, future.result()


def test_the_simulated_darias_behind_its_interface_moves_as_with_mujocos_dynamics() -> None:
    fast, reference, a = _execute("mujoco")
    interface, _, b = _execute("pinocchio")
    assert isinstance(interface.plant, InterfacePlant) and interface.dynamics == "pinocchio"
    assert len(a.time) == len(b.time)
    assert np.linalg.norm(b.tcp_position[-1] - reference.position[-1]) < 0.005
    assert np.abs(a.tcp_position - b.tcp_position).max() < 1e-6  # seen 3e-8 m
    assert np.abs(a.joint_position - b.joint_position).max() < 1e-5
    # the right arm in gravity compensation: the same torques, so the same (slow) sag
    assert np.abs(fast.controller.q[1] - interface.controller.q[1]).max() < 1e-6
    assert fast.events == interface.events == []
    with pytest.raises(ValueError, match="dynamics 'bullet'"):
        Simulation.load(dynamics="bullet")


NO_MUJOCO = textwrap.dedent('''
    import sys, threading, time
    sys.modules["mujoco"] = None  # import mujoco now fails, as where it is not installed
    from concurrent.futures import Future
    import numpy as np
    from dmpctl.robot.interface import JointState
    from dmpctl.robot.pinocchio_model import build_pinocchio_model
    from dmpctl.sim.commands import ExecuteReference, GravityCompensation, Reference
    from dmpctl.sim.plant import InterfacePlant, RigidBodyDarias, RobotLayout
    from dmpctl.sim.robot import Robot, minimum_jerk
    from dmpctl.remote.client import Client, CommandRefused
    from dmpctl.remote.server import Server, ServerConfig

    model = build_pinocchio_model()
    home, layout = model.referenceConfigurations["home"], RobotLayout(model)
    start = JointState.zeros()
    start.arm_position[:], start.finger_position[:] = home[layout.arm_q], home[layout.finger_q]
    robot = Robot(InterfacePlant(RigidBodyDarias(start)))
    p0 = robot.tcp_pose("left")[0]
    robot.run(1.0)
    print("hold_mm", np.linalg.norm(robot.tcp_pose("left")[0] - p0) * 1e3)
    p, q = robot.tcp_pose("left")
    s, ds = minimum_jerk(np.linspace(0, 1, 1501))
    goal = p + np.array([0.0, 0.08, 0.08])
    reference = Reference(position=p + s[:, None] * (goal - p), quaternion=np.tile(q, (1501, 1)),
                          velocity=np.concatenate([ds[:, None] * (goal - p) / 1.5, np.zeros((1501, 3))], axis=1))
    future = Future()
    robot.submit(ExecuteReference("left", reference, record=True, result=future))
    robot.run(2.0)
    recording = future.result()
    print("track_mm", np.abs(recording.tcp_position - reference.position[:len(recording.time)]).max() * 1e3)
    print("goal_mm", np.linalg.norm(robot.tcp_pose("left")[0] - goal) * 1e3)
    robot.submit(GravityCompensation("right", record=False))
    robot.run(0.5)
    print("gravity_compensation_speed", float(np.abs(robot.controller.qd[1]).max()))
    server = Server(robot, ServerConfig(port=0))
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    with Client(f"udp://127.0.0.1:{server.address[1]}", timeout=1.0) as client:
        status = client.status()
        here = np.asarray(status["arms"]["right"]["tcp_position"])
        reply = client.cartesian_posture("right", here + [0.0, 0.0, 0.05], status["arms"]["right"]["tcp_quaternion"], duration=0.5)
        client.wait("right", reply["command_id"], timeout=10)
        time.sleep(0.3)
        print("served_mm", np.linalg.norm(np.asarray(client.status()["arms"]["right"]["tcp_position"]) - here - [0, 0, 0.05]) * 1e3)
        print("objects", len(status["objects"]))
        for call in (client.reset, client.state):
            try:
                call()
            except CommandRefused as refusal:
                print("refused", str(refusal).replace(" ", "_"))
    server.stop()
    thread.join(timeout=5)
    print("mujoco_loaded", sys.modules.get("mujoco") is not None)
''')


@pytest.mark.slow
def test_the_commanded_robot_and_its_server_run_where_no_mujoco_runs() -> None:
    done = subprocess.run([sys.executable, "-c", NO_MUJOCO], capture_output=True, text=True, timeout=300, cwd=REPO_ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    lines = dict(line.split(" ", 1) for line in done.stdout.splitlines())
    assert float(lines["hold_mm"]) < 1.0  # holds its pose under gravity
    assert float(lines["track_mm"]) < 10.0 and float(lines["goal_mm"]) < 3.0  # follows a reference
    assert float(lines["gravity_compensation_speed"]) < 0.05  # yields and stays (no wind-up, no fall)
    assert float(lines["served_mm"]) < 5.0  # a command over UDP moved it
    assert lines["objects"] == "0" and lines["mujoco_loaded"] == "False"
    refusals = [line for line in done.stdout.splitlines() if line.startswith("refused")]
    assert len(refusals) == 2 and all("this_robot_is_not_simulated" in line for line in refusals), refusals
