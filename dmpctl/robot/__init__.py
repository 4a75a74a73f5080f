"""Darias in MuJoCo and Pinocchio: the model's numbers, the ``RobotIndex`` maps (MuJoCo) and the
``Darias`` index/kinematics API (MuJoCo and Pinocchio)."""

from dmpctl.robot.contract import FINGERS, SIDES

__all__ = ["FINGERS", "SIDES", "Darias", "RobotIndex"]


def __getattr__(name: str):
    # ``Darias`` pulls in mujoco and pinocchio, ``RobotIndex`` mujoco: import them only when asked for.
    if name == "Darias":
        from dmpctl.robot.model import Darias

        return Darias
    if name == "RobotIndex":
        from dmpctl.robot.index import RobotIndex

        return RobotIndex
    raise AttributeError(name)
