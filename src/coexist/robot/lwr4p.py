"""The KUKA LWR4+ (the paper's robot), authored here.

Kinematics in KUKA's conventions, as the real logs in ``shared/real/lwr4plus_free_motion`` use
them: at q = 0 the arm stands straight up, every joint frame is parallel to the base frame and
sits on the z axis of the previous one; joint axes from the base +z, -y, +z, +y, +z, -y, +z.

Inertials: link masses and centres of mass of Gaz et al., ICRA 2016. Their inertia tensors are
not physically consistent, so ours are those of the link solids (the meshes of
:mod:`coexist.robot.lwr4p_geometry`) with uniform density, scaled to each link's mass and placed
at the published centre of mass: positive definite and satisfying the triangle inequalities.

Centre-of-mass frames (a reading we chose, checked against the real logs): the figures for links
1 and 3 are given in Gaz's DH frames (origin on the next joint, rotated +-90 deg about x), not in
the KUKA link frames: read in the KUKA frame, link 3's centre of mass would lie 11 cm off the arm
axis, outside the link. Reading them in the DH frame puts them inside the link and lowers the RMS
torque error on the real log m1 from [1.30, 4.07, 1.46, 2.60, 1.01, 0.77, 0.27] Nm to
[1.30, 1.80, 0.46, 2.60, 1.01, 0.77, 0.27] Nm. For link 5 the DH reading makes joint 5 worse
(1.35 Nm), so its figure is used as printed; links 2, 4, 6, 7 have the same frame both ways.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from coexist.robot import lwr4p_geometry
from coexist.robot.description import LinkGeometry, RobotDescription
from coexist.robot.mesh import inertia_for_mass

#: Joint origin offsets along z of the previous frame [m]: base->J1, J1->J2, ..., J6->J7 (flange).
JOINT_OFFSETS_M = (0.11, 0.20, 0.20, 0.20, 0.20, 0.19, 0.078)
JOINT_AXES = ((0, 0, 1), (0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1))
POSITION_LIMITS_DEG = (170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 170.0)
VELOCITY_LIMITS_DEG_S = (110.0, 110.0, 128.0, 128.0, 204.0, 184.0, 184.0)
EFFORT_LIMITS_NM = (176.0, 176.0, 100.0, 100.0, 100.0, 38.0, 38.0)
#: Gaz et al. 2016, links 1..7 [kg].
LINK_MASSES_KG = (4.1948, 4.2997, 3.6585, 2.3847, 1.7036, 0.4001, 0.6501)
#: Gaz et al. 2016, centres of mass as printed [m] (frames: see the module docstring).
LINK_COMS_PRINTED_M = (
    (-0.02164, 0.01, -0.03769),
    (0.00033, -0.00411, 0.08236),
    (0.00026, 0.11374, -0.00010),
    (-0.00146, -0.00005, 0.14858),
    (-0.00038, -0.05535, -0.01013),
    (0.00207, 0.05862, -0.04480),
    (-0.00046, 0.00148, 0.07156),
)
BASE_MASS_KG = 2.0  # carries no load on a fixed base; only for the simulator's bookkeeping
LINK_NAMES = ("base", "link1", "link2", "link3", "link4", "link5", "link6", "link7")
JOINT_NAMES = tuple(f"joint{i}" for i in range(1, 8))


def _rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def com_in_link_frame(link: int) -> np.ndarray:
    """Centre of mass of link ``link`` (1..7) in its KUKA link frame [m], shape (3,)."""
    c = np.asarray(LINK_COMS_PRINTED_M[link - 1], dtype=float)
    if link in (1, 3):
        # Gaz's DH frame i: origin on joint i+1 (next offset up), rotated about x by +-90 deg
        # (alpha_1 = +pi/2, alpha_3 = -pi/2).
        alpha = np.pi / 2 if link == 1 else -np.pi / 2
        return np.array([0.0, 0.0, JOINT_OFFSETS_M[link]]) + _rot_x(alpha) @ c
    return c


def _fmt(v: np.ndarray | tuple[float, ...]) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)


@lru_cache(maxsize=1)
def description() -> RobotDescription:
    """The LWR4+ description: URDF text generated here and the project's own link meshes."""
    meshes = lwr4p_geometry.link_meshes()
    parts = ['<robot name="lwr4p">']
    for i, name in enumerate(LINK_NAMES):
        if i == 0:
            mass, com = BASE_MASS_KG, np.array([0.0, 0.0, 0.055])
        else:
            mass, com = LINK_MASSES_KG[i - 1], com_in_link_frame(i)
        inertia = inertia_for_mass(meshes[i], mass)
        parts.append(
            f'<link name="{name}"><inertial><origin xyz="{_fmt(com)}" rpy="0 0 0"/>'
            f'<mass value="{mass:.9g}"/><inertia ixx="{inertia[0, 0]:.9g}" '
            f'ixy="{inertia[0, 1]:.9g}" ixz="{inertia[0, 2]:.9g}" iyy="{inertia[1, 1]:.9g}" '
            f'iyz="{inertia[1, 2]:.9g}" izz="{inertia[2, 2]:.9g}"/></inertial></link>'
        )
    for j in range(7):
        lim = np.deg2rad(POSITION_LIMITS_DEG[j])
        parts.append(
            f'<joint name="{JOINT_NAMES[j]}" type="revolute">'
            f'<parent link="{LINK_NAMES[j]}"/><child link="{LINK_NAMES[j + 1]}"/>'
            f'<origin xyz="0 0 {JOINT_OFFSETS_M[j]}" rpy="0 0 0"/>'
            f'<axis xyz="{_fmt(JOINT_AXES[j])}"/>'
            f'<limit lower="{-lim:.9g}" upper="{lim:.9g}" effort="{EFFORT_LIMITS_NM[j]}" '
            f'velocity="{np.deg2rad(VELOCITY_LIMITS_DEG_S[j]):.9g}"/></joint>'
        )
    parts.append("</robot>")
    geometry = tuple(
        LinkGeometry(LINK_NAMES[i], np.eye(4), meshes[i], "generated") for i in range(8)
    )
    return RobotDescription(
        name="lwr4p",
        urdf="".join(parts),
        geometry=geometry,
        ee_frame="link7",
        friction=None,  # link-side torque sensors: friction is not in the measured torque
        contact_links=LINK_NAMES[3:],
    )
