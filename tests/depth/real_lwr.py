"""The real LWR4+ CAD meshes (../shared/real/lwr4plus_meshes) placed on coexist's lwr4p links."""

from __future__ import annotations

import math
import re

import numpy as np

from coexist.robot.description import LinkGeometry
from coexist.robot.mesh import read_stl
from coexist.robot.urdf import origin_matrix
from conftest import real_path


def _origin(xyz: str, rpy: str) -> np.ndarray:
    import xml.etree.ElementTree as ET

    rpy = rpy.replace("${M_PI}", repr(math.pi))
    return origin_matrix(ET.fromstring(f'<origin xyz="{xyz}" rpy="{rpy}"/>'))


def real_lwr_geometry() -> tuple[LinkGeometry, ...]:
    """The LWR4+ visual meshes of ../shared/real/lwr4plus_meshes on coexist's lwr4p links.

    The xacro's link frames are KUKA's, as ours (offsets differ by 0.5 mm at joint 2).
    """
    folder = real_path("lwr4plus_meshes")
    text = (folder / "kuka_lwr.urdf.xacro").read_text()
    out = []
    for m in re.finditer(r'<link name="\$\{name\}_(base|\d)_link">(.*?)</link>', text, re.S):
        which, body = m.group(1), m.group(2)
        vis = re.search(
            r'<visual>\s*<origin xyz="([^"]*)" rpy="([^"]*)"\s*/>.*?filename="[^"]*/([\w]+\.STL)"',
            body,
            re.S,
        )
        assert vis, which
        link = "base" if which == "base" else f"link{which}"
        mesh = read_stl(folder / vis.group(3))
        out.append(LinkGeometry(link, _origin(vis.group(1), vis.group(2)), mesh, vis.group(3)))
    assert len(out) == 8
    return tuple(out)
