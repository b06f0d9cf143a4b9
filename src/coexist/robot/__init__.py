"""Robot models: descriptions (URDF + meshes) and dynamics on Pinocchio."""

from collections.abc import Sequence
from pathlib import Path

from coexist.robot.description import LinkGeometry, RobotDescription
from coexist.robot.friction import (
    FrictionSum,
    JointFriction,
    SigmoidFriction,
    ViscousCoulombFriction,
)
from coexist.robot.identification import (
    ExcitationTrajectory,
    Identification,
    identify_inertial_parameters,
)
from coexist.robot.loader import BUILTIN_ROBOTS, load_description
from coexist.robot.model import Dynamics, RobotModel


def load_robot(robot: str, package_dirs: Sequence[str | Path] = (), **kwargs: object) -> RobotModel:
    """Shortcut: ``RobotModel(load_description(robot, package_dirs))`` (``package_dirs``: where
    a URDF's ``package://`` meshes are); kwargs go to :class:`RobotModel`."""
    desc = load_description(robot, package_dirs=package_dirs)
    return RobotModel(desc, **kwargs)  # type: ignore[arg-type]


__all__ = [
    "BUILTIN_ROBOTS",
    "Dynamics",
    "ExcitationTrajectory",
    "FrictionSum",
    "Identification",
    "JointFriction",
    "LinkGeometry",
    "RobotDescription",
    "RobotModel",
    "SigmoidFriction",
    "ViscousCoulombFriction",
    "identify_inertial_parameters",
    "load_description",
    "load_robot",
]
