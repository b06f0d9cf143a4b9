"""Analytic test scenes: boxes and spheres at known poses seen by a camera at the origin."""

from __future__ import annotations

import numpy as np

from coexist.depth.camera import Camera, Intrinsics
from coexist.depth.frame import DepthFrame
from coexist.depth.virtual import VirtualImage, render_meshes
from coexist.robot.mesh import TriMesh, box, offset_along_normals

#: A fine camera (0.8 mm per pixel at 1 m) so that closed forms hold to well under 1 mm.
FINE = Camera(Intrinsics(240, 180, 1200.0, 1200.0, 119.5, 90.0, 0.3, 5.0), name="fine")


def pose(p: list[float] | np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def box_between(lo: list[float], hi: list[float]) -> tuple[TriMesh, np.ndarray]:
    """An axis-aligned box spanning ``lo`` .. ``hi`` (camera frame) and its pose."""
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    return box(hi_a - lo_a), pose((lo_a + hi_a) / 2)


def virtual_of(mesh: TriMesh, T: np.ndarray, cam: Camera, padding: float = 0.0) -> VirtualImage:
    """A one-link 'robot' made of ``mesh`` at ``T``, padded by ``padding`` [m]."""
    padded = offset_along_normals(mesh, padding) if padding else mesh
    d, ids = render_meshes([padded], [T], cam)
    s, sid = render_meshes([mesh], [T], cam)
    return VirtualImage(d, ids, s, sid, cam, np.zeros(1), ("body",))


def real_frame(meshes: list[TriMesh], poses: list[np.ndarray], cam: Camera) -> DepthFrame:
    d, _ = render_meshes(meshes, poses, cam)
    return DepthFrame(0.0, np.where(np.isfinite(d), d, 0.0).astype(np.float32), cam)


def robot_edge_x(u: int, z: float, cam: Camera = FINE) -> float:
    """x [m] at depth ``z`` just right of pixel column ``u``'s ray (so column u is inside)."""
    k = cam.intrinsics
    return (u - k.cx) * z / k.fx + 1e-6


def column_x(u: int, z: float, cam: Camera = FINE) -> float:
    """x [m] of pixel column ``u``'s ray at depth ``z``."""
    k = cam.intrinsics
    return (u - k.cx) * z / k.fx
