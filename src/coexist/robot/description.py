"""RobotDescription: everything coexist needs to know about an arm, from one source.

The kinematics and inertials live in a URDF text (given to Pinocchio); the link surfaces are
triangle meshes attached to links. The MuJoCo world and the virtual depth renderer are built from
this same object, so the simulator, the dynamic model and the renderer cannot disagree.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coexist.robot.friction import JointFriction
from coexist.robot.mesh import TriMesh


@dataclass(frozen=True)
class LinkGeometry:
    """One piece of a link's surface.

    Attributes:
        link: name of the link (URDF link) the mesh is attached to.
        placement: pose of the mesh in the link frame, (4, 4) homogeneous [m].
        mesh: the surface in mesh coordinates [m] (already scaled).
        source: where it came from (a file path or ``"generated"``), for error messages.
    """

    link: str
    placement: np.ndarray  # (4, 4)
    mesh: TriMesh
    source: str = "generated"


@dataclass(frozen=True)
class RobotDescription:
    """A serial arm: URDF text, link geometry, friction model and task defaults.

    Attributes:
        name: short name (``"lwr4p"``, ``"panda"``, or the file stem of a user URDF).
        urdf: URDF XML text (kinematics, limits, inertials).
        geometry: link surfaces used for simulation contacts and depth rendering.
        ee_frame: name of the end-effector frame (a URDF link).
        friction: joint friction model, or None (link-side torque sensors see no friction).
        locked_joints: joints of the URDF held fixed at the given value [rad or m]
            (e.g. the Panda's fingers), so that the model has only the arm's joints.
        contact_links: links that may be reported as in contact (the paper leaves out links 1-2).
        source: file the description came from, or ``"builtin"``.
        mjcf_path: the MJCF file of a description read from MJCF (Pinocchio reads it directly).
    """

    name: str
    urdf: str
    geometry: tuple[LinkGeometry, ...]
    ee_frame: str
    friction: JointFriction | None = None
    locked_joints: dict[str, float] = field(default_factory=dict)
    contact_links: tuple[str, ...] | None = None
    source: str = "builtin"
    base_dir: Path | None = None
    mjcf_path: Path | None = None  # set for an MJCF description (then ``urdf`` is empty)
