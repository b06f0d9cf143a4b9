"""Read link geometry out of URDF text and resolve mesh paths.

Pinocchio reads the kinematics and inertials; this module reads the ``<collision>`` (or
``<visual>``) shapes so that the simulator and the renderer use the same surfaces.
Mesh paths may be ``package://pkg/...`` (searched in ``package_dirs``), ``file://...``,
absolute, or relative to the URDF file.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from coexist.errors import DescriptionError, MeshError
from coexist.robot import mesh as meshlib
from coexist.robot.description import LinkGeometry

SUPPORTED_JOINTS = ("revolute", "continuous", "prismatic", "fixed")


def parse_xml(text: str, source: str) -> ET.Element:
    """Parse URDF text, with an error that names the file."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise DescriptionError(f"{source}: not valid XML ({exc})") from exc
    if root.tag != "robot":
        raise DescriptionError(f"{source}: root element is <{root.tag}>, a URDF needs <robot>")
    return root


def check_joints(root: ET.Element, source: str) -> None:
    """Raise :class:`DescriptionError` for joint types coexist does not support."""
    for joint in root.iter("joint"):
        jtype = joint.get("type", "")
        if jtype not in SUPPORTED_JOINTS:
            raise DescriptionError(
                f"{source}: joint {joint.get('name')!r} has type {jtype!r}; supported types: "
                f"{', '.join(SUPPORTED_JOINTS)} (a fixed-base serial arm)"
            )


def origin_matrix(elem: ET.Element | None) -> np.ndarray:
    """(4, 4) transform of a URDF ``<origin xyz rpy>`` element (missing: identity)."""
    T = np.eye(4)
    if elem is None:
        return T
    xyz = np.array([float(v) for v in elem.get("xyz", "0 0 0").split()])
    r, p, y = (float(v) for v in elem.get("rpy", "0 0 0").split())
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    # URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll)
    T[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    T[:3, 3] = xyz
    return T


def resolve_mesh_path(filename: str, base_dir: Path | None, package_dirs: Sequence[Path]) -> Path:
    """Find a mesh file named in a URDF; :class:`MeshError` lists the places tried."""
    tried: list[Path] = []
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://") :].partition("/")
        for d in package_dirs:
            for cand in (d / pkg / rest, d / rest if d.name == pkg else None):
                if cand is not None:
                    tried.append(cand)
                    if cand.is_file():
                        return cand
    else:
        path = Path(filename[len("file://") :] if filename.startswith("file://") else filename)
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        tried.append(path)
        if path.is_file():
            return path
    raise MeshError(
        f"mesh {filename!r} not found; tried: {', '.join(str(p) for p in tried) or '(nothing)'}."
        " Pass package_dirs=[...] that contain the package folder (the command line's"
        " --package-dir DIR, a scenario's robot.package_dirs), or fix the path."
    )


def read_geometry(
    root: ET.Element,
    base_dir: Path | None,
    package_dirs: Sequence[Path],
    prefer: str = "collision",
    skip_links: Sequence[str] = (),
) -> tuple[LinkGeometry, ...]:
    """Link surfaces from a URDF: ``prefer`` shapes (collision/visual), falling back to the other.

    Meshes must be STL (other formats raise :class:`MeshError` saying so).
    """
    other = "visual" if prefer == "collision" else "collision"
    out: list[LinkGeometry] = []
    for link in root.iter("link"):
        name = link.get("name", "")
        if name in skip_links:
            continue
        elems = link.findall(prefer) or link.findall(other)
        for elem in elems:
            geom = elem.find("geometry")
            if geom is None or len(geom) == 0:
                continue
            shape = geom[0]
            placement = origin_matrix(elem.find("origin"))
            if shape.tag == "mesh":
                fname = shape.get("filename", "")
                path = resolve_mesh_path(fname, base_dir, package_dirs)
                if path.suffix.lower() != ".stl":
                    raise MeshError(
                        f"link {name!r}: mesh {path} is {path.suffix}; coexist reads STL meshes."
                        " Use the description's collision STL meshes or convert the file."
                    )
                m = meshlib.read_stl(path)
                scale = np.array([float(v) for v in shape.get("scale", "1 1 1").split()])
                m = meshlib.TriMesh(m.vertices * scale, m.faces)
                out.append(LinkGeometry(name, placement, m, str(path)))
            elif shape.tag == "box":
                size = np.array([float(v) for v in shape.get("size", "0 0 0").split()])
                out.append(LinkGeometry(name, placement, meshlib.box(size), "box"))
            elif shape.tag == "cylinder":
                r, h = float(shape.get("radius", 0)), float(shape.get("length", 0))
                out.append(LinkGeometry(name, placement, meshlib.cylinder(r, h), "cylinder"))
            elif shape.tag == "sphere":
                r = float(shape.get("radius", 0))
                out.append(LinkGeometry(name, placement, meshlib.sphere(r), "sphere"))
            else:
                raise DescriptionError(f"link {name!r}: unsupported geometry <{shape.tag}>")
    return tuple(out)
