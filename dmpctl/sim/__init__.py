"""The simulated robot at 1 kHz: impedance controller, safety, commands, cutting, motion capture.

Knows MuJoCo, nothing of YAML. Entry point: ``Simulation.load()`` (the cutting scene).
"""

from dmpctl.sim.commands import (
    CONTROL_PERIOD, ExecuteReference, GoToPosture, Recording, Reference, SetFingers, Stop, Teach,
)
from dmpctl.sim.controller import ArmMode, CartesianGains, ControllerConfig, FingerGains, JointGains
from dmpctl.sim.cutting import CuttingParameters
from dmpctl.sim.safety import SafetyEvent, SafetyLimits, SimulationDiverged
from dmpctl.sim.simulation import SCENE_PATH, Simulation, minimum_jerk
from dmpctl.sim.tracking import MotionCaptureSettings, TrackedPose

__all__ = [
    "CONTROL_PERIOD", "ArmMode", "CartesianGains", "ControllerConfig", "CuttingParameters",
    "ExecuteReference", "FingerGains", "GoToPosture", "JointGains", "MotionCaptureSettings",
    "Recording", "Reference", "SCENE_PATH", "SafetyEvent", "SafetyLimits", "SetFingers",
    "Simulation", "SimulationDiverged", "Stop", "Teach", "TrackedPose", "minimum_jerk",
]
