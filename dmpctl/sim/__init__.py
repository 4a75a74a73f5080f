"""The simulated robot at 1 kHz: impedance controller, safety, commands, cutting, motion capture.

Knows MuJoCo, nothing of YAML, nothing of any one task: a scene is the Darias plus whatever is
put in it, and a task's physics are features turned on by naming their parts.

    sim = Simulation.load(scene, cutting=CuttingSpec(...))   # a scene with a cuttable object
    start_holding(sim, [Grip("right", "knife", ...)])        # dmpctl.sim.held_start: held from the start
    sim.submit(ExecuteReference("left", reference, record=True, result=future))
    sim.run(reference.duration + 0.5)           # or sim.step() / sim.run_until_idle("left")
    future.result()                             # ArmRecording: time, joints, TCP pose/velocity, fingers
    sim.submit(GravityCompensation("right", result=future))   # gravity compensation + recording, until Stop
    sim.external_wrench("left")                 # contact wrench on arm + hand at the TCP
    sim.contact_force(["left_hand"], ["eggplant"])
    sim.mocap.pose("cutting_board")             # motion capture (rate, latency, seeded noise)
    sim.cutting.depth, sim.cutting.cut_through   # None without a CuttingSpec
    sim.events                                  # SafetyEvent(side, time, reason)
    state = sim.get_state(); sim.set_state(state, finger_targets=...)
"""

from dmpctl.sim.commands import (
    CONTROL_PERIOD,
    ArmRecording,
    ExecuteReference,
    GoToPosture,
    GravityCompensation,
    Reference,
    SetFingers,
    Stop,
)
from dmpctl.sim.controller import ArmMode, CartesianGains, ControllerConfig, FingerGains, JointGains
from dmpctl.sim.cutting import CuttingParameters, CuttingSpec
from dmpctl.sim.held_start import Grip, start_holding
from dmpctl.sim.safety import SafetyEvent, SafetyLimits, SimulationDiverged
from dmpctl.sim.simulation import SCENE_PATH, Simulation, minimum_jerk
from dmpctl.sim.tracking import MotionCaptureSettings, TrackedPose

__all__ = [
    "CONTROL_PERIOD", "SCENE_PATH", "ArmMode", "ArmRecording", "CartesianGains", "ControllerConfig",
    "CuttingParameters", "CuttingSpec", "ExecuteReference", "FingerGains", "GoToPosture",
    "GravityCompensation", "Grip", "JointGains", "MotionCaptureSettings", "Reference",
    "SafetyEvent", "SafetyLimits", "SetFingers", "Simulation", "SimulationDiverged", "Stop",
    "TrackedPose", "minimum_jerk", "start_holding"
]
