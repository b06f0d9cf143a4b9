"""Find a robot description by name (built-in) or by path (a user's URDF)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from coexist._paths import missing_file
from coexist.errors import DescriptionError, UnknownNameError
from coexist.robot import urdf as urdflib
from coexist.robot.description import RobotDescription


def _lwr4p() -> RobotDescription:
    from coexist.robot import lwr4p

    return lwr4p.description()


def _panda() -> RobotDescription:
    from coexist.robot import panda

    return panda.description(with_hand=False)


def _panda_hand() -> RobotDescription:
    from coexist.robot import panda

    return panda.description(with_hand=True)


BUILTIN_ROBOTS: dict[str, Callable[[], RobotDescription]] = {
    "lwr4p": _lwr4p,
    "panda": _panda,
    "panda_hand": _panda_hand,
}


def load_description(
    robot: str | Path,
    package_dirs: Sequence[str | Path] = (),
    ee_frame: str | None = None,
    contact_links: Sequence[str] | None = None,
) -> RobotDescription:
    """A built-in robot (``lwr4p``, ``panda``, ``panda_hand``), a URDF or an MJCF file.

    Args:
        robot: a built-in name or the path of a ``.urdf`` or MJCF (``.xml``) file.
        package_dirs: folders searched for ``package://NAME/...`` mesh paths (each folder
            either contains ``NAME/`` or is itself named ``NAME``).
        ee_frame: end-effector link of a URDF (default: the last link of the chain).
        contact_links: links that may be reported in contact (default: all but the first three).
    """
    key = str(robot)
    if key in BUILTIN_ROBOTS:
        return BUILTIN_ROBOTS[key]()
    path = Path(key)
    if path.suffix.lower() not in (".urdf", ".xml"):
        raise UnknownNameError(
            "robot", key, [*BUILTIN_ROBOTS, "<path to a .urdf or MJCF .xml file>"]
        )
    if not path.is_file():
        raise DescriptionError(f"robot description {path} {missing_file(path)}")
    text = path.read_text()
    if "<mujoco" in text[:5000]:
        from coexist.robot.mjcf import load_mjcf

        return load_mjcf(path, ee_frame=ee_frame, contact_links=contact_links)
    root = urdflib.parse_xml(text, str(path))
    urdflib.check_joints(root, str(path))
    geometry = urdflib.read_geometry(
        root, path.parent, [Path(p) for p in package_dirs] + [path.parent.parent]
    )
    links = [link.get("name", "") for link in root.iter("link")]
    if ee_frame is None:
        parents = {j.find("parent").get("link") for j in root.iter("joint")}  # type: ignore[union-attr]
        leaves = [name for name in links if name not in parents]
        ee_frame = leaves[-1] if leaves else links[-1]
    elif ee_frame not in links:
        raise UnknownNameError("link", ee_frame, links)
    return RobotDescription(
        name=path.stem,
        urdf=text,
        geometry=geometry,
        ee_frame=ee_frame,
        contact_links=tuple(contact_links) if contact_links is not None else tuple(links[3:]),
        source=str(path),
        base_dir=path.parent,
    )
