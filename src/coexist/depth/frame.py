"""DepthFrame: one timestamped depth image of one camera, and the depth-image input check.

Depth images come as float32/float64 metres or uint16 millimetres (the Kinect V2's native
format). In either, 0 and NaN (and inf, and negative values) mean "no data"; every image that
enters coexist is turned into float32 metres with 0 for no data by :func:`as_depth_image`.
Values outside the sensor's ``[near, far]`` are kept (the robot filter labels them
"out of range").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coexist.depth.camera import Camera, Intrinsics
from coexist.errors import InputError

#: Accepted input dtypes and their unit.
DEPTH_DTYPES = {"float32": "m", "float64": "m", "uint16": "mm"}


def as_depth_image(
    depth: np.ndarray, intrinsics: Intrinsics | Camera, name: str = "depth"
) -> np.ndarray:
    """``depth`` as a C-contiguous (H, W) float32 image [m], 0 where there is no data.

    Args:
        depth: (H, W) float32/float64 [m] or uint16 [mm]; 0, NaN, inf and negative values
            mean "no data".
        intrinsics: the camera (or its intrinsics) the image must match.
        name: what to call the image in error messages.

    Raises:
        InputError: wrong type, shape or dtype; the message gives the expected and the actual.
    """
    k = intrinsics.intrinsics if isinstance(intrinsics, Camera) else intrinsics
    if not isinstance(depth, np.ndarray):
        raise InputError(
            f"{name} must be a NumPy array of shape {k.shape} (float32 [m] or uint16 [mm]), "
            f"got {type(depth).__name__}"
        )
    if depth.shape != k.shape:
        raise InputError(
            f"{name} has shape {depth.shape}; expected {k.shape} (height, width) for a "
            f"{k.width}x{k.height} camera"
        )
    if depth.dtype == np.uint16:
        return np.ascontiguousarray(depth, dtype=np.float32) * np.float32(1e-3)
    if depth.dtype not in (np.float32, np.float64):
        raise InputError(
            f"{name} has dtype {depth.dtype}; expected float32/float64 metres or uint16 millimetres"
        )
    out = np.array(depth, dtype=np.float32, order="C", copy=True)
    bad = ~(out > 0) | ~np.isfinite(out)  # NaN > 0 is False
    out[bad] = 0.0
    return out


def to_millimetres(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) uint16 [mm] of a float depth image [m] (0 stays 0, clipped at 65.535 m)."""
    d = np.nan_to_num(np.asarray(depth_m, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    return np.clip(np.rint(d * 1e3), 0, 65535).astype(np.uint16)


@dataclass(frozen=True, eq=False)
class DepthFrame:
    """One depth image with the time it was taken and the camera that took it.

    Attributes:
        t: acquisition time [s] (the clock of the joint history it is synchronised with).
        depth: (H, W) float32 depth along the optical axis [m], 0 = no data. A uint16 [mm] or
            float64 image given here is converted (see :func:`as_depth_image`).
        camera: the camera (intrinsics, pose, name).
    """

    t: float
    depth: np.ndarray  # (H, W) float32 [m]
    camera: Camera

    def __post_init__(self) -> None:
        if not isinstance(self.camera, Camera):
            raise InputError(f"camera must be a coexist Camera, got {type(self.camera).__name__}")
        t = float(self.t)
        if not np.isfinite(t):
            raise InputError(f"frame time must be finite, got {self.t}")
        object.__setattr__(self, "t", t)
        object.__setattr__(
            self, "depth", as_depth_image(self.depth, self.camera, f"frame of {self.camera.name!r}")
        )

    @property
    def valid_fraction(self) -> float:
        """Fraction of pixels with data inside the sensor's range [-]."""
        k = self.camera.intrinsics
        d = self.depth
        return float(np.count_nonzero((d >= k.near) & (d <= k.far)) / d.size)
