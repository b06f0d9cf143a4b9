"""Robot models: descriptions (URDF + meshes) and dynamics on Pinocchio."""

from coexist.robot.description import LinkGeometry, RobotDescription
from coexist.robot.friction import JointFriction, SigmoidFriction, ViscousCoulombFriction
from coexist.robot.loader import BUILTIN_ROBOTS, load_description
from coexist.robot.model import Dynamics, RobotModel


def load_robot(robot: str, **kwargs: object) -> RobotModel:
    """Shortcut: ``RobotModel(load_description(robot))``; kwargs go to :class:`RobotModel`."""
    return RobotModel(load_description(robot), **kwargs)  # type: ignore[arg-type]


__all__ = [
    "BUILTIN_ROBOTS",
    "Dynamics",
    "JointFriction",
    "LinkGeometry",
    "RobotDescription",
    "RobotModel",
    "SigmoidFriction",
    "ViscousCoulombFriction",
    "load_description",
    "load_robot",
]
