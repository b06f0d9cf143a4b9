"""The Franka Emika Panda from the PyPI package ``example-robot-data`` (real URDF and meshes).

Two variants: ``panda`` (the arm alone, links 0-8, as the real log was recorded) and
``panda_hand`` (with hand and fingers, the fingers held fixed). Both carry the joint friction
model of Gaz et al. 2019 (:data:`coexist.robot.friction.PANDA_FRICTION`).
"""

from __future__ import annotations

import importlib.metadata
import xml.etree.ElementTree as ET
from functools import lru_cache
from pathlib import Path

from coexist.errors import DescriptionError
from coexist.robot import urdf as urdflib
from coexist.robot.description import RobotDescription
from coexist.robot.friction import PANDA_FRICTION

HAND_LINKS = ("panda_hand", "panda_hand_tcp", "panda_leftfinger", "panda_rightfinger")
ARM_LINKS = tuple(f"panda_link{i}" for i in range(9))


def example_robot_data_dir() -> Path:
    """The ``share/example-robot-data`` folder of the installed package."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:
        raise DescriptionError(
            "the Panda model needs the PyPI package example-robot-data: pip install "
            "example-robot-data"
        ) from exc
    path = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data")))
    if not path.is_dir():
        raise DescriptionError(f"example-robot-data is installed but {path} is missing")
    return path


@lru_cache(maxsize=2)
def description(with_hand: bool = False) -> RobotDescription:
    """The Panda description, arm only (``with_hand=False``) or with hand and fixed fingers."""
    share = example_robot_data_dir()
    path = share / "robots" / "panda_description" / "urdf" / "panda.urdf"
    root = urdflib.parse_xml(path.read_text(), str(path))
    if not with_hand:
        for elem in list(root):
            child = elem.find("child")
            if (elem.tag == "link" and elem.get("name") in HAND_LINKS) or (
                elem.tag == "joint" and child is not None and child.get("link") in HAND_LINKS
            ):
                root.remove(elem)
    # The URDF's package name is "example-robot-data", i.e. the share folder itself.
    geometry = urdflib.read_geometry(root, path.parent, [share.parent])
    return RobotDescription(
        name="panda_hand" if with_hand else "panda",
        urdf=ET.tostring(root, encoding="unicode"),
        geometry=geometry,
        ee_frame="panda_hand_tcp" if with_hand else "panda_link8",
        friction=PANDA_FRICTION,
        locked_joints={"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0} if with_hand else {},
        contact_links=tuple(f"panda_link{i}" for i in range(3, 8))
        + (("panda_hand", "panda_leftfinger", "panda_rightfinger") if with_hand else ()),
        source=str(path),
        base_dir=path.parent,
    )
