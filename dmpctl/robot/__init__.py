"""Darias in MuJoCo and Pinocchio: the model's numbers and the ``Darias`` index/kinematics API."""

from dmpctl.robot.darias import FINGERS, SIDES

__all__ = ["FINGERS", "SIDES", "Darias"]


def __getattr__(name: str):
    # ``Darias`` pulls in mujoco and pinocchio: import it only when asked for.
    if name == "Darias":
        from dmpctl.robot.model import Darias

        return Darias
    raise AttributeError(name)
