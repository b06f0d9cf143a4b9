"""Robot descriptions from MJCF (MuJoCo XML): Pinocchio reads the kinematics and inertials,
MuJoCo compiles the file to give the link geometry (meshes and primitives) in each body frame."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from coexist.errors import DescriptionError, UnknownNameError
from coexist.robot import mesh as meshlib
from coexist.robot.description import LinkGeometry, RobotDescription


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    import mujoco

    flat = np.empty(9)
    mujoco.mju_quat2Mat(flat, np.asarray(q, dtype=float))
    return flat.reshape(3, 3)


def load_mjcf(
    path: Path,
    ee_frame: str | None = None,
    contact_links: Sequence[str] | None = None,
) -> RobotDescription:
    """A :class:`RobotDescription` of the fixed-base arm in MJCF file ``path``.

    Hinge and slide joints are supported; free and ball joints raise :class:`DescriptionError`.
    Geometry: every mesh, box, sphere, capsule and cylinder geom of the arm's bodies.
    """
    import mujoco

    try:
        m = mujoco.MjModel.from_xml_path(str(path))
    except Exception as exc:
        raise DescriptionError(f"{path}: MuJoCo cannot compile it ({exc})") from exc
    names = {int(mujoco.mjtJoint.mjJNT_HINGE): "hinge", int(mujoco.mjtJoint.mjJNT_SLIDE): "slide"}
    for j in range(m.njnt):
        if int(m.jnt_type[j]) not in names:
            raise DescriptionError(
                f"{path}: joint {m.joint(j).name!r} is a {mujoco.mjtJoint(m.jnt_type[j]).name}; "
                "supported joints: hinge, slide (a fixed-base serial arm)"
            )
    bodies = [m.body(b).name for b in range(1, m.nbody)]
    geometry: list[LinkGeometry] = []
    G = mujoco.mjtGeom
    for g in range(m.ngeom):
        b = int(m.geom_bodyid[g])
        if b == 0:
            continue  # the world's own geoms (floor, ...) are not the robot's
        gtype, size = int(m.geom_type[g]), m.geom_size[g]
        if gtype == G.mjGEOM_MESH:
            mid = int(m.geom_dataid[g])
            va, vn = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
            fa, fn = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
            tri = meshlib.TriMesh(
                m.mesh_vert[va : va + vn].astype(float), m.mesh_face[fa : fa + fn].astype(np.int32)
            )
        elif gtype == G.mjGEOM_BOX:
            tri = meshlib.box(2 * size)
        elif gtype == G.mjGEOM_SPHERE:
            tri = meshlib.sphere(float(size[0]))
        elif gtype == G.mjGEOM_CAPSULE:
            tri = meshlib.capsule(float(size[0]), 2 * float(size[1]))
        elif gtype == G.mjGEOM_CYLINDER:
            tri = meshlib.cylinder(float(size[0]), 2 * float(size[1]))
        else:
            continue  # planes, height fields, ellipsoids: not link surfaces we render
        T = np.eye(4)
        T[:3, :3] = _quat_to_matrix(m.geom_quat[g])
        T[:3, 3] = m.geom_pos[g]
        geometry.append(LinkGeometry(m.body(b).name, T, tri, f"{path}#geom{g}"))
    if ee_frame is None:
        ee_frame = bodies[-1]
    elif ee_frame not in bodies:
        raise UnknownNameError("link", ee_frame, bodies)
    return RobotDescription(
        name=path.stem,
        urdf="",
        geometry=tuple(geometry),
        ee_frame=ee_frame,
        contact_links=tuple(contact_links) if contact_links is not None else tuple(bodies[3:]),
        source=str(path),
        base_dir=path.parent,
        mjcf_path=path,
    )
