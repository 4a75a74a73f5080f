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

The same commanded robot without MuJoCo (``dmpctl.sim.robot.Robot`` over
``dmpctl.sim.plant.InterfacePlant``) drives any ``dmpctl.robot.interface.RobotIO``. The names
below are imported on first use, so that ``dmpctl.sim.robot`` and ``dmpctl.sim.plant`` load where
MuJoCo is not installed.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: Each public name and the module that defines it.
_HOMES = {
    "CONTROL_PERIOD": "commands", "ArmRecording": "commands", "ExecuteReference": "commands", "GoToPosture": "commands",
    "GravityCompensation": "commands", "Reference": "commands", "SetFingers": "commands", "Stop": "commands",
    "ArmMode": "controller", "CartesianGains": "controller", "ControllerConfig": "controller", "FingerGains": "controller",
    "JointGains": "controller", "CuttingParameters": "cutting", "CuttingSpec": "cutting", "Grip": "held_start",
    "start_holding": "held_start", "SafetyEvent": "safety", "SafetyLimits": "safety", "SimulationDiverged": "safety",
    "SCENE_PATH": "simulation", "Simulation": "simulation", "minimum_jerk": "robot", "Robot": "robot",
    "MotionCaptureSettings": "tracking", "TrackedPose": "tracking",
}

__all__ = [
    "CONTROL_PERIOD",
    "SCENE_PATH",
    "ArmMode",
    "ArmRecording",
    "CartesianGains",
    "ControllerConfig",
    "CuttingParameters",
    "CuttingSpec",
    "ExecuteReference",
    "FingerGains",
    "GoToPosture",
    "GravityCompensation",
    "Grip",
    "JointGains",
    "MotionCaptureSettings",
    "Reference",
    "Robot",
    "SafetyEvent",
    "SafetyLimits",
    "SetFingers",
    "Simulation",
    "SimulationDiverged",
    "Stop",
    "TrackedPose",
    "minimum_jerk",
    "start_holding",
]


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'dmpctl.sim' has no attribute {name!r}")
    return getattr(importlib.import_module(f"dmpctl.sim.{home}"), name)


if TYPE_CHECKING:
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
    from dmpctl.sim.robot import Robot, minimum_jerk
    from dmpctl.sim.safety import SafetyEvent, SafetyLimits, SimulationDiverged
    from dmpctl.sim.simulation import SCENE_PATH, Simulation
    from dmpctl.sim.tracking import MotionCaptureSettings, TrackedPose
