"""The project's own procedural meshes of the KUKA LWR4+ links.

Each link is described as a union of simple solids (cylinders, a filleted pivot housing, a
swept elliptical "S" connector, a sphere) by an inside test, and meshed as a loft of its
horizontal sections (:func:`coexist.robot.mesh.loft_implicit`), which gives one closed,
outward-oriented solid per link. Dimensions were chosen by hand to follow the real links:
tubes of radius 6 cm, each arm link joining a z-axis joint housing to a rounded housing around
the next (y-axis) pivot by an S-shaped neck.

Frames (KUKA convention): link ``i`` has its origin on joint ``i`` with axes parallel to the base
frame at q = 0, the arm standing along +z. Joint origins along z: base -> J1 0.11 m, then 0.20,
0.20, 0.20, 0.20, 0.19 and 0.078 m (J7, the flange). Joint axes: +z, -y, +z, +y, +z, -y, +z.
Link 0 is the base (bottom at z = 0).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from coexist.robot.mesh import TriMesh, loft, loft_implicit, section_rings

__all__ = ["JOINT_OFFSETS_M", "TUBE_RADIUS_M", "link_meshes"]

#: Distance along z from each link frame to the next joint [m] (base->J1, ..., J6->J7).
JOINT_OFFSETS_M = (0.11, 0.20, 0.20, 0.20, 0.20, 0.19, 0.078)
#: Radius of the arm tubes and of the pivot housings [m].
TUBE_RADIUS_M = 0.06

_R = TUBE_RADIUS_M
_EPS = 1e-5  # keeps end sections strictly inside the solid [m]

Inside = Callable[[np.ndarray], np.ndarray]


# ------------------------------------------------------------- inside tests (< 0 inside)


def _union(*values: np.ndarray) -> np.ndarray:
    return np.minimum.reduce(values)


def _cyl_z(p: np.ndarray, r: float, z0: float, z1: float) -> np.ndarray:
    """Cylinder about the z axis, radius r [m], z0 <= z <= z1 [m]."""
    return np.maximum.reduce([np.hypot(p[:, 0], p[:, 1]) - r, z0 - p[:, 2], p[:, 2] - z1])


def _cone_z(p: np.ndarray, r0: float, r1: float, z0: float, z1: float) -> np.ndarray:
    """Frustum about the z axis, radius r0 at z0 to r1 at z1 [m]."""
    r = r0 + (r1 - r0) * (p[:, 2] - z0) / (z1 - z0)
    return np.maximum.reduce([np.hypot(p[:, 0], p[:, 1]) - r, z0 - p[:, 2], p[:, 2] - z1])


def _box(p: np.ndarray, lo: tuple[float, ...], hi: tuple[float, ...]) -> np.ndarray:
    """Axis-aligned box between corners lo and hi [m]."""
    return np.maximum(np.asarray(lo) - p, p - np.asarray(hi)).max(axis=1)


def _cyl_y(
    p: np.ndarray, r: float, y0: float, y1: float, zc: float, fillet: float = 0.0
) -> np.ndarray:
    """Cylinder about the line x = 0, z = zc (parallel to y), y0 <= y <= y1 [m].

    The rim at the y1 end is rounded with radius ``fillet`` [m].
    """
    s = np.hypot(p[:, 0], p[:, 2] - zc)
    y = p[:, 1]
    v = np.maximum.reduce([s - r, y0 - y, y - y1])
    if fillet > 0:
        corner = (s > r - fillet) & (y > y1 - fillet)
        d = np.hypot(s - (r - fillet), y - (y1 - fillet)) - fillet
        v = np.where(corner, np.maximum(v, d), v)
    return v


def _smoothstep(z: np.ndarray, z0: float, z1: float, v0: float, v1: float) -> np.ndarray:
    t = np.clip((z - z0) / (z1 - z0), 0.0, 1.0)
    return v0 + (v1 - v0) * t * t * (3.0 - 2.0 * t)


# ------------------------------------------------------------------------------ arm links


@dataclass(frozen=True)
class _ArmLink:
    """An arm link drawn with its z-axis joint housing at the bottom (z = 0) and the housing of
    the next, y-axis pivot at the top (z = length), on the +y side. All lengths [m].

    The neck between them is a stack of ellipses with x semi-axis ``_R`` whose y extent runs from
    [-_R, _R] at the bottom to [low_end, high_end] via smoothsteps over ``low_z`` / ``high_z``.
    """

    length: float
    housing_y: tuple[float, float]  # pivot housing extent along y
    fillet: float  # rounding of the housing's outer rim
    low_z: tuple[float, float]  # z range over which the -y side of the neck moves
    low_end: float
    high_z: tuple[float, float]  # z range over which the +y side of the neck moves
    high_end: float
    flange: bool  # the 5 cm bearing flange below the joint (z < 0)
    disk: tuple[float, float, float] | None = None  # (radius, y0, y1) pivot bearing disk

    FLANGE_R = 0.05
    FLANGE_BOTTOM = -0.008
    RING_BOTTOM = 0.0085  # where the flange steps out to the tube radius

    def inside(self, p: np.ndarray) -> np.ndarray:
        z = p[:, 2]
        ylo = _smoothstep(z, *self.low_z, -_R, self.low_end)
        yhi = _smoothstep(z, *self.high_z, _R, self.high_end)
        neck = np.maximum.reduce(
            [
                np.hypot(p[:, 0] / _R, (p[:, 1] - 0.5 * (ylo + yhi)) / (0.5 * (yhi - ylo))) - 1.0,
                self.RING_BOTTOM - z,
                z - self.length,
            ]
        )
        parts = [
            neck,
            _cyl_z(p, _R, self.RING_BOTTOM, self.low_z[0]),
            _cyl_y(p, _R, *self.housing_y, self.length, self.fillet),
        ]
        if self.flange:
            parts.append(_cyl_z(p, self.FLANGE_R, self.FLANGE_BOTTOM, self.RING_BOTTOM + 1e-4))
        if self.disk is not None:
            r, y0, y1 = self.disk
            parts.append(_cyl_y(p, r, y0, y1, self.length))
        return _union(*parts)

    def z_levels(self) -> np.ndarray:
        bottom = [self.FLANGE_BOTTOM + _EPS, self.RING_BOTTOM - 1e-4] if self.flange else []
        body = np.linspace(self.RING_BOTTOM + 1e-4, self.length, 25)
        # Denser near the top of the round housing, where the section shrinks fastest.
        top = self.length + _R * np.sin(np.deg2rad(np.linspace(0.0, 86.0, 9)[1:]))
        extra = [] if self.disk is None else [self.length + self.disk[0] - 1e-4]
        return np.unique(np.round(np.concatenate([bottom, body, top, extra]), 7))

    def mesh(self) -> TriMesh:
        return loft_implicit(self.inside, self.z_levels(), n_angles=36, r_max=0.15)


# Links 1 and 3 (z joint below, pivot above), links 2 and 4 (the same drawn upside down, without
# the flange, with a bearing disk on the pivot), link 5 (shorter, pivot housing further out).
_LINK_1 = _ArmLink(
    length=0.20,
    housing_y=(0.007, 0.094),
    fillet=0.04,
    low_z=(0.042, 0.138),
    low_end=0.011,
    high_z=(0.04, 0.20),
    high_end=0.094,
    flange=True,
)
_LINK_2 = _ArmLink(
    length=0.20,
    housing_y=(0.007, 0.094),
    fillet=0.04,
    low_z=(0.042, 0.138),
    low_end=0.011,
    high_z=(0.04, 0.20),
    high_end=0.094,
    flange=False,
    disk=(0.05, -0.009, 0.0075),
)
_LINK_5 = _ArmLink(
    length=0.19,
    housing_y=(0.056, 0.094),  # the 1 cm rim around link 6's spigot is left out
    fillet=0.04,
    low_z=(0.05, 0.148),
    low_end=0.047,
    high_z=(0.045, 0.195),
    high_end=0.094,
    flange=True,
)


def _rot_z_pi() -> np.ndarray:
    return np.diag([-1.0, -1.0, 1.0, 1.0])


def _flip(length: float) -> np.ndarray:
    """Rotation by pi about x, then up by ``length``: puts the pivot at z = 0 on the -y side."""
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    T[2, 3] = length
    return T


# ------------------------------------------------------------------------------ other links


def _base() -> TriMesh:
    """Base: a flange plate (r 8.1 cm) with a bell-shaped recess underneath, a cone tapering to the
    6 cm tube, and the connector box on +x; top at 0.102 m, under link 1's flange."""

    def inside(p: np.ndarray) -> np.ndarray:
        return _union(
            _cyl_z(p, 0.081, -1.0, 0.008),
            _cone_z(p, 0.0708, 0.06, 0.0079, 0.068),
            _cyl_z(p, 0.06, 0.0679, 0.102),
            _box(p, (0.0, -0.059, 0.0079), (0.081, 0.059, 0.062)),
        )

    n = 64
    ang = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    circle = np.stack([np.cos(ang), np.sin(ang), np.zeros(n)], -1)

    def ring(r: float, z: float) -> np.ndarray:
        return r * circle + [0.0, 0.0, z]

    # From the apex of the recess (0.033 m up) out and down to the bottom, then up the outside.
    recess = [ring(r, 0.0125 + (0.064 - r) / 3.1) for r in (0.016, 0.032, 0.048, 0.064)]
    bottom = [ring(0.064, 0.0), ring(0.081, 0.0)]
    z_out = [0.0079, 0.0081, 0.02, 0.032, 0.044, 0.054, 0.0619, 0.0621, 0.068, 0.085, 0.102 - _EPS]
    outer = section_rings(inside, z_out, n_angles=n, r_max=0.15, center=lambda z: (0.0, 0.0))
    rings = np.concatenate([np.array(recess + bottom), outer])
    return loft(rings, start_apex=np.array([0.0, 0.0, 0.0125 + 0.064 / 3.1]))


def _link_6() -> TriMesh:
    """Wrist (J6) housing: a sphere of 7.1 cm, flattened on +y and on top, with the bearing
    spigot (r 4.7 cm) that turns inside link 5's housing on +y."""
    r, yc, top = 0.0711, -0.008, 0.057

    def inside(p: np.ndarray) -> np.ndarray:
        ball = np.maximum.reduce(
            [np.linalg.norm(p - [0.0, yc, 0.0], axis=1) - r, p[:, 1] - 0.045, p[:, 2] - top]
        )
        return _union(ball, _cyl_y(p, 0.047, 0.0, 0.056, 0.0))

    phi = np.deg2rad(np.linspace(-86.0, np.rad2deg(np.arcsin(top / r)), 24))
    z = np.unique(np.concatenate([r * np.sin(phi[:-1]), [-0.047, 0.047, top - _EPS]]))
    return loft_implicit(inside, z, n_angles=36, r_max=0.15)


def _link_7() -> TriMesh:
    """Flange (J7): stacked disks below the flange plane z = 0 (r 3 cm spigot into link 6, a 4 cm
    collar tapering to 3.4 cm, and the 3.2 cm tool plate)."""

    def inside(p: np.ndarray) -> np.ndarray:
        return _union(
            _cyl_z(p, 0.03, -0.031, -0.0205),
            _cyl_z(p, 0.04, -0.0206, -0.0155),
            _cone_z(p, 0.04, 0.034, -0.0156, -0.0065),
            _cyl_z(p, 0.032, -0.0066, 0.0),
        )

    z = [-0.031 + _EPS, -0.0206, -0.0204, -0.0156, -0.011, -0.0066, -0.0064, -_EPS]
    return loft_implicit(inside, z, n_angles=36, r_max=0.1)


#: The meshes as :func:`_generate` makes them, shipped with the package: generating them takes
#: about 3 s per process. Written by ``python -m coexist.robot.lwr4p_geometry``.
SHIPPED = Path(__file__).with_name("data") / "lwr4p_meshes.npz"


def source_digest() -> str:
    """SHA-256 of the code the meshes are generated by (this module and the mesh module,
    line endings normalised): the shipped meshes are used only when it matches theirs."""
    from coexist.robot import mesh

    h = hashlib.sha256()
    for f in (Path(__file__), Path(mesh.__file__)):
        h.update(f.read_bytes().replace(b"\r\n", b"\n"))
    return h.hexdigest()


def _generate() -> tuple[TriMesh, ...]:
    """Generate the meshes from their inside tests (about 3 s)."""
    arm1 = _LINK_1.mesh()
    arm2 = _LINK_2.mesh().transformed(_flip(_LINK_2.length))
    return (
        _base(),
        arm1,
        arm2,
        arm1.transformed(_rot_z_pi()),
        arm2.transformed(_rot_z_pi()),
        _LINK_5.mesh(),
        _link_6(),
        _link_7(),
    )


def _load(path: Path) -> tuple[TriMesh, ...] | None:
    """The meshes stored at ``path``, or None when it is missing or was generated by other
    code (then they are generated afresh, never taken stale)."""
    if not path.is_file():
        return None
    with np.load(path) as z:
        if str(z["source_digest"]) != source_digest():
            return None
        n = int(z["count"])
        return tuple(TriMesh(z[f"vertices_{i}"], z[f"faces_{i}"]) for i in range(n))


def write(path: Path = SHIPPED) -> Path:
    """Generate the meshes and store them at ``path`` with the digest of their code."""
    meshes = _generate()
    arrays: dict[str, Any] = {"source_digest": np.array(source_digest())}
    arrays["count"] = np.array(len(meshes))
    for i, m in enumerate(meshes):
        arrays[f"vertices_{i}"], arrays[f"faces_{i}"] = m.vertices, m.faces
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)
    return path


@lru_cache(maxsize=1)
def _build() -> tuple[TriMesh, ...]:
    return _load(SHIPPED) or _generate()


def link_meshes() -> dict[int, TriMesh]:
    """Closed, outward-oriented meshes of links 0 (base) .. 7, each in its KUKA link frame.

    Returns
    -------
    dict[int, TriMesh]
        Link index -> mesh, vertices in metres. Fresh copies; built once per process.
    """
    return {i: TriMesh(m.vertices.copy(), m.faces.copy()) for i, m in enumerate(_build())}


if __name__ == "__main__":  # regenerate the shipped meshes after changing their code
    print(f"wrote {write()}")
