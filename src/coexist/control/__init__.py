"""Contact-aware redundancy control (SPEC section 4): trajectories, damped pseudoinverse, joint
limits, and the three-state (idle / relax / abort) contact controller of the paper's Sec. IV."""

from coexist.control.contact_controller import (
    ContactController,
    ContactInput,
    ControlOutput,
    ControlState,
)
from coexist.control.controller_config import ControllerConfig
from coexist.control.damped_pseudoinverse import DampedPseudoinverse
from coexist.control.inverse_kinematics import position_ik
from coexist.control.joint_limiter import JointLimiter
from coexist.control.trajectory import Hexagon, PointToPoint, Trajectory, Waypoints

__all__ = [
    "ContactController",
    "ContactInput",
    "ControlOutput",
    "ControlState",
    "ControllerConfig",
    "DampedPseudoinverse",
    "Hexagon",
    "JointLimiter",
    "PointToPoint",
    "Trajectory",
    "Waypoints",
    "position_ik",
]
