"""Pinhole depth camera: intrinsics, pose in the world, projection (SPEC eqs. 8-9).

Camera frame convention (OpenCV): x right, y down, z forward along the optical axis; a depth
value is the z coordinate of the point in the camera frame [m]. ``pose`` is the camera-to-world
transform ``T_world_camera`` (4, 4).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from coexist.errors import InputError


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics.

    Attributes:
        width, height: image size [px].
        fx, fy: focal lengths [px].
        cx, cy: principal point [px] (pixel centres at integer coordinates).
        near, far: valid depth range of the sensor [m].
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    near: float = 0.5
    far: float = 4.5

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise InputError(f"image size must be positive, got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise InputError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if not 0 < self.near < self.far:
            raise InputError(f"need 0 < near < far, got near={self.near}, far={self.far}")

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape (height, width) as NumPy arrays have it."""
        return (self.height, self.width)

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @cached_property
    def pinhole(self) -> np.ndarray:
        """(4,) read-only ``fx, fy, cx, cy`` [px], as the compiled kernels take them."""
        a = np.array([self.fx, self.fy, self.cx, self.cy], dtype=float)
        a.setflags(write=False)
        return a

    def cropped(self, y0: int, y1: int, x0: int, x1: int) -> Intrinsics:
        """The intrinsics of the window of rows ``y0..y1`` and columns ``x0..x1`` (inclusive)
        of this camera's image: the same rays, the principal point moved by ``(x0, y0)``."""
        if not (0 <= y0 <= y1 < self.height and 0 <= x0 <= x1 < self.width):
            raise InputError(
                f"window rows {y0}..{y1}, columns {x0}..{x1} is not inside the "
                f"{self.width}x{self.height} image"
            )
        return Intrinsics(
            x1 - x0 + 1,
            y1 - y0 + 1,
            self.fx,
            self.fy,
            self.cx - x0,
            self.cy - y0,
            self.near,
            self.far,
        )

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same field of view at another resolution."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            width,
            height,
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            self.near,
            self.far,
        )


#: Kinect V2 depth camera: 512 x 424, about 70.6 x 60 degrees, 0.5-4.5 m.
KINECT_V2 = Intrinsics(512, 424, 365.456, 365.456, 254.878, 205.395, 0.5, 4.5)


def check_rigid(T: np.ndarray, name: str = "pose", tol: float = 1e-6) -> np.ndarray:
    """``T`` as a (4, 4) float array, or :class:`InputError` unless it is a rigid transform."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InputError(f"{name} must be a finite (4, 4) transform, got shape {T.shape}")
    R = T[:3, :3]
    if (
        np.abs(R.T @ R - np.eye(3)).max() > tol
        or abs(np.linalg.det(R) - 1.0) > tol
        or np.abs(T[3] - [0, 0, 0, 1]).max() > tol
    ):
        raise InputError(
            f"{name} is not a rigid transform (rotation not orthonormal with det +1, or last row "
            f"not [0 0 0 1]): {T.tolist()}"
        )
    return T


def look_at(
    eye: np.ndarray | Sequence[float],
    target: np.ndarray | Sequence[float],
    up: tuple[float, float, float] = (0, 0, 1),
) -> np.ndarray:
    """(4, 4) camera-to-world pose of a camera at ``eye`` [m] looking at ``target`` [m], its
    image's "up" (-y, OpenCV axes) towards ``up`` (world).

    Raises:
        InputError: non-finite or wrongly shaped points, ``eye`` at ``target`` (no viewing
            direction), or ``up`` zero or parallel to the viewing direction.
    """
    eye = np.asarray(eye, dtype=float)
    target_ = np.asarray(target, dtype=float)
    up_ = np.asarray(up, dtype=float)
    for name, v in (("eye", eye), ("target", target_), ("up", up_)):
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise InputError(f"look_at: {name} must be 3 finite coordinates, got {v.tolist()}")
    z = target_ - eye
    dist = float(np.linalg.norm(z))
    if dist < 1e-9:
        raise InputError(f"look_at: eye and target are the same point {eye.tolist()} [m]")
    z /= dist
    n_up = float(np.linalg.norm(up_))
    x = np.cross(z, up_ / n_up) if n_up > 0 else np.zeros(3)
    if np.linalg.norm(x) < 1e-9:
        raise InputError(
            f"look_at: the viewing direction {z.round(6).tolist()} is parallel to up "
            f"{up_.tolist()} (or up is zero); choose another up"
        )
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye
    return T


@dataclass(frozen=True)
class Camera:
    """A depth camera: intrinsics and its pose in the world.

    Attributes:
        intrinsics: the pinhole model.
        pose: camera-to-world transform (4, 4), OpenCV axes.
        name: identifier (used for the simulator's camera and in logs).
    """

    intrinsics: Intrinsics
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))
    name: str = "kinect"
    _world_to_camera: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.intrinsics, Intrinsics):
            raise InputError(
                f"camera {self.name!r}: intrinsics must be an Intrinsics (e.g. KINECT_V2), got "
                f"{type(self.intrinsics).__name__}; the order is Camera(intrinsics, pose, name)"
            )
        # a read-only copy: the inverse below is computed once, and a caller's array changed
        # later must not move the camera behind it
        pose = np.array(check_rigid(self.pose, f"camera {self.name!r} pose"))
        pose.setflags(write=False)
        object.__setattr__(self, "pose", pose)
        R, t = pose[:3, :3], pose[:3, 3]
        T = np.eye(4)
        T[:3, :3] = R.T
        T[:3, 3] = -R.T @ t
        T.setflags(write=False)
        object.__setattr__(self, "_world_to_camera", T)

    @property
    def world_to_camera(self) -> np.ndarray:
        """(4, 4) inverse of :attr:`pose` (read-only)."""
        return self._world_to_camera

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """(N, 3) pixel coordinates ``(u, v, depth)`` of world points (N, 3) [m] (eq. 8)."""
        p = np.asarray(points_world, dtype=float).reshape(-1, 3)
        Tcw = self.world_to_camera
        pc = p @ Tcw[:3, :3].T + Tcw[:3, 3]
        k = self.intrinsics
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = k.fx * pc[:, 0] / z + k.cx
            v = k.fy * pc[:, 1] / z + k.cy
        return np.column_stack([u, v, z])

    def back_project(self, u: np.ndarray, v: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """(N, 3) world points of pixels ``(u, v)`` [px] at ``depth`` [m] (eq. 9)."""
        k = self.intrinsics
        d = np.asarray(depth, dtype=float).reshape(-1)
        pc = np.empty((d.shape[0], 3))  # (np.column_stack's overhead dominates small sets)
        np.subtract(np.asarray(u, dtype=float).reshape(-1), k.cx, out=pc[:, 0])
        pc[:, 0] *= d
        pc[:, 0] /= k.fx
        np.subtract(np.asarray(v, dtype=float).reshape(-1), k.cy, out=pc[:, 1])
        pc[:, 1] *= d
        pc[:, 1] /= k.fy
        pc[:, 2] = d
        return pc @ self.pose[:3, :3].T + self.pose[:3, 3]
