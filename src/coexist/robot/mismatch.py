"""Model mismatch for robustness studies: a description whose links are heavier or lighter."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from collections.abc import Mapping

import numpy as np

from coexist.errors import UnknownNameError
from coexist.robot.description import RobotDescription
from coexist.robot.urdf import parse_xml


def scale_link_masses(
    description: RobotDescription,
    factors: Mapping[str, float] | None = None,
    spread: float = 0.0,
    seed: int | None = 0,
) -> RobotDescription:
    """A copy of ``description`` with link masses (and inertia tensors) scaled.

    Args:
        factors: explicit factor per link name (e.g. ``{"link3": 1.05}``).
        spread: otherwise, each link with an inertial gets ``1 + U(-spread, spread)``
            (e.g. 0.05 for +-5 %), drawn with ``seed``.
    Centres of mass stay where they are, so the scaled body is still physically consistent.
    """
    root = parse_xml(description.urdf, description.source)
    links = {link.get("name", ""): link for link in root.iter("link")}
    rng = np.random.default_rng(seed)
    if factors is not None:
        for name in factors:
            if name not in links:
                raise UnknownNameError("link", name, links)
    for name, link in links.items():
        inertial = link.find("inertial")
        if inertial is None:
            continue
        f = factors.get(name, 1.0) if factors is not None else 1.0 + rng.uniform(-spread, spread)
        mass = inertial.find("mass")
        if mass is not None:
            mass.set("value", repr(float(mass.get("value", "0")) * f))
        inertia = inertial.find("inertia")
        if inertia is not None:
            for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                if key in inertia.attrib:
                    inertia.set(key, repr(float(inertia.get(key, "0")) * f))
    return dataclasses.replace(
        description,
        urdf=ET.tostring(root, encoding="unicode"),
        name=f"{description.name}_mismatch",
    )
