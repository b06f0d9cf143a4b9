"""RobotFilter: removes the robot from a real depth image (the paper's d_f) and labels pixels.

The paper's rule (SPEC section 3): ``d_f = d_r`` where ``d_r < d_v``, else ``max_depth``, with
``d_r`` the real and ``d_v`` the padded virtual depth. Each pixel also gets a :class:`Label`:

- ``NO_DATA``: the sensor gave nothing (0 or NaN);
- ``OUT_OF_RANGE``: a value outside the sensor's ``[near, far]``;
- ``ROBOT``: behind the padded surface and no deeper than the real surface (+ a tolerance);
- ``SHADOW``: behind the padded robot and deeper than its surface: what the robot's model
  hides (the padding's rim, or the scene behind the robot);
- ``BACKGROUND``: at or behind a static background model (walls, table) learnt from frames of
  the empty scene (:class:`BackgroundModel`);
- ``SPECKLE``: an obstacle pixel too small to be kept (isolated noise, flying pixels), removed by
  a grey opening of the obstacle depth (our addition: Kinect-like noise leaves single
  pixels in front of the padded surface that would otherwise read as contacts);
- ``OBSTACLE``: everything else: ``d_f = d_r`` there (after the opening).

Only ``OBSTACLE`` pixels keep a depth in ``d_f``; every other pixel gets ``max_depth``.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from coexist._optional import optional_module
from coexist.depth import _numpy_kernels as _K
from coexist.depth.backends import Backend, get_backend
from coexist.depth.camera import Camera
from coexist.depth.frame import DepthFrame, as_depth_image
from coexist.depth.virtual import VirtualImage
from coexist.errors import InputError


class Label(IntEnum):
    """What a pixel of a filtered frame is (values of :attr:`FilteredFrame.labels`)."""

    NO_DATA = _K.NO_DATA
    OUT_OF_RANGE = _K.OUT_OF_RANGE
    OBSTACLE = _K.OBSTACLE
    ROBOT = _K.ROBOT
    SHADOW = _K.SHADOW
    BACKGROUND = _K.BACKGROUND
    SPECKLE = _K.SPECKLE


@dataclass(frozen=True, eq=False)
class BackgroundModel:
    """Per-pixel depth of the static scene (no obstacles), for one camera.

    Attributes:
        depth: (H, W) float32 background depth [m], 0 where unknown (never seen).
        camera: the camera it was learnt for.
    """

    depth: np.ndarray  # (H, W) float32 [m]
    camera: Camera

    @classmethod
    def from_frames(
        cls,
        frames: Sequence[DepthFrame],
        virtual: Sequence[VirtualImage] | None = None,
        min_valid: float = 0.5,
    ) -> BackgroundModel:
        """The per-pixel median of frames of the empty scene.

        Args:
            frames: depth frames of one camera with no obstacle in view (the robot may be).
            virtual: the robot's virtual image for each frame; its pixels are left out, so the
                robot does not become background. Frames at several configurations fill in
                what the robot hides in one.
            min_valid: fraction of the usable frames a pixel needs valid data in [-].
        """
        if not frames:
            raise InputError("BackgroundModel.from_frames needs at least one frame")
        cam = frames[0].camera
        stack = np.stack([f.depth for f in frames]).astype(np.float32)
        if virtual is not None:
            if len(virtual) != len(frames):
                raise InputError(f"{len(frames)} frames but {len(virtual)} virtual images")
            for i, v in enumerate(virtual):
                stack[i][v.mask] = 0.0
        k = cam.intrinsics
        valid = (stack >= k.near) & (stack <= k.far)
        stack = np.where(valid, stack, np.nan)
        count = valid.sum(axis=0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN pixels
            med = np.nanmedian(stack, axis=0)
        need = max(1, int(np.ceil(min_valid * len(frames))))
        med = np.where(count >= need, med, 0.0)
        return cls(np.nan_to_num(med, nan=0.0).astype(np.float32), cam)

    @classmethod
    def from_depth(cls, depth: np.ndarray, camera: Camera) -> BackgroundModel:
        """A background from one depth image (float32 [m] or uint16 [mm])."""
        return cls(as_depth_image(depth, camera, "background"), camera)


@dataclass(frozen=True, eq=False)
class FilteredFrame:
    """A real frame with the robot removed.

    Attributes:
        t: the frame's time [s].
        depth: (H, W) float32 ``d_f`` [m]: the obstacle depth, ``max_depth`` elsewhere.
        labels: (H, W) uint8 :class:`Label` of every pixel.
        camera: the camera.
        q: (n,) configuration the robot was removed at [rad].
        max_depth: the "no obstacle" value of ``depth`` [m].
        seconds: time spent filtering [s] (not counting the virtual render).
        source: the frame it was filtered from (None: not kept), for filtering it again with
            another padding (:class:`~coexist.depth.localizer.ContactLocalizer`'s tie-break).
    """

    t: float
    depth: np.ndarray  # (H, W) float32 [m]
    labels: np.ndarray  # (H, W) uint8
    camera: Camera
    q: np.ndarray  # (n,)
    max_depth: float
    seconds: float = 0.0
    source: DepthFrame | None = None

    @property
    def obstacle(self) -> np.ndarray:
        """(H, W) bool: obstacle pixels."""
        return self.depth < self.max_depth

    def count(self, label: Label) -> int:
        """Number of pixels with ``label``."""
        return int(np.count_nonzero(self.labels == label))

    def valid_count(self) -> int:
        """Pixels with depth data in the sensor's range (labelled neither NO_DATA nor
        OUT_OF_RANGE). Counted once per frame (by the filter where its backend reports it)."""
        n = self.__dict__.get("_valid_count")
        if n is None:
            n = int(np.count_nonzero(self.labels > Label.OUT_OF_RANGE))
            object.__setattr__(self, "_valid_count", n)
        return n

    def obstacle_box(self) -> tuple[int, int, int, int]:
        """``(y0, y1, x0, x1)``: rows and columns (inclusive) bounding the obstacle pixels,
        ``y0 > y1`` when there is none. Computed once per frame (a filtered frame's arrays are
        not to be changed)."""
        box = self.__dict__.get("_obstacle_box")
        if box is None:
            kernels = optional_module("coexist.depth._numba_kernels")
            if kernels is None:
                ys, xs = np.nonzero(self.obstacle)
                h, w = self.depth.shape
                box = (
                    (int(ys.min()), int(ys.max()), int(xs.min()), int(xs.max()))
                    if len(ys)
                    else (h, -1, w, -1)
                )
            else:
                box = tuple(int(v) for v in kernels.obstacle_box(self.depth, float(self.max_depth)))
            object.__setattr__(self, "_obstacle_box", box)
        return box


class RobotFilter:
    """The robot filter of SPEC section 3 for one or more cameras.

    Args:
        backend: kernel backend (None: default).
        max_depth: ``d_f`` where there is no obstacle [m] (None: the camera's far limit).
        surface_tol: a pixel behind the padded surface is robot (not shadow) while
            ``d_r <= d_surface + surface_tol`` [m] (covers sensor noise).
        rim_tol: where only the padding is rendered (its rim, or no unpadded render), robot
            while ``d_r <= d_v + rim_tol`` [m] (default: twice the padding plus noise).
        background_margin: a pixel is background where ``d_r >= background - margin`` [m].
        open_radius: radius of the grey opening against speckle [px]; 0 keeps the paper's
            filter exactly.
        backgrounds: static background per camera name.
    """

    def __init__(
        self,
        backend: str | Backend | None = None,
        max_depth: float | None = None,
        surface_tol: float = 0.03,
        rim_tol: float = 0.09,
        background_margin: float = 0.04,
        open_radius: int = 1,
        backgrounds: Sequence[BackgroundModel] = (),
    ) -> None:
        self.backend = get_backend(backend)
        self.max_depth = max_depth
        self.surface_tol = float(surface_tol)
        self.rim_tol = float(rim_tol)
        self.background_margin = float(background_margin)
        if open_radius < 0:
            raise InputError(f"open_radius must be >= 0 pixels, got {open_radius}")
        self.open_radius = int(open_radius)
        self.backgrounds: dict[str, BackgroundModel] = {}
        for b in backgrounds:
            self.set_background(b)

    def set_background(self, background: BackgroundModel | None, camera: str = "") -> None:
        """Use ``background`` for its camera (None with a camera name: forget that one)."""
        if background is None:
            self.backgrounds.pop(camera, None)
            return
        self.backgrounds[background.camera.name] = background

    def cropped(
        self, camera: Camera, window: tuple[int, int, int, int]
    ) -> tuple[RobotFilter, Camera]:
        """A filter with these settings for the window ``(y0, y1, x0, x1)`` (rows and columns,
        inclusive) of ``camera``'s images, and the camera of that window (the same name; its
        background, if any, cropped alike): filtering a crop of a frame with it gives the crop
        of the whole frame's filtering, up to the grey opening's border pixels."""
        y0, y1, x0, x1 = window
        cam = Camera(camera.intrinsics.cropped(y0, y1, x0, x1), camera.pose, camera.name)
        bg = self.backgrounds.get(camera.name)
        backgrounds = (
            [] if bg is None else [BackgroundModel(bg.depth[y0 : y1 + 1, x0 : x1 + 1], cam)]
        )
        out = RobotFilter(
            self.backend,
            self.max_depth_for(camera),
            self.surface_tol,
            self.rim_tol,
            self.background_margin,
            self.open_radius,
            backgrounds,
        )
        return out, cam

    def max_depth_for(self, camera: Camera) -> float:
        """The "no obstacle" depth used for ``camera`` [m]."""
        return float(camera.intrinsics.far if self.max_depth is None else self.max_depth)

    def apply(self, frame: DepthFrame, virtual: VirtualImage) -> FilteredFrame:
        """Remove the robot of ``virtual`` from ``frame`` (same camera and image size)."""
        t0 = time.perf_counter()
        cam = frame.camera
        if virtual.camera.name != cam.name or virtual.depth.shape != frame.depth.shape:
            raise InputError(
                f"virtual image of camera {virtual.camera.name!r} {virtual.depth.shape} does not "
                f"match the frame of camera {cam.name!r} {frame.depth.shape}"
            )
        k = cam.intrinsics
        md = self.max_depth_for(cam)
        ds = virtual.surface if virtual.surface is not None else _inf_like(virtual.depth)
        bgm = self.backgrounds.get(cam.name)
        if bgm is not None and bgm.depth.shape != frame.depth.shape:
            raise InputError(
                f"background of camera {cam.name!r} has shape {bgm.depth.shape}, frames "
                f"{frame.depth.shape}"
            )
        bg = bgm.depth if bgm is not None else _zeros_like(frame.depth)
        found: list[tuple[int, int, int, int]] = []
        valid: list[int] = []
        extra: dict = {}
        if self.backend.name == "numba":  # reports the obstacles' box, skips the robot's
            extra = {"found": found, "robot_box": virtual.box, "valid": valid}
        df, labels = self.backend.robot_filter(
            frame.depth,
            virtual.depth,
            ds,
            bg,
            float(k.near),
            float(k.far),
            md,
            self.surface_tol,
            self.rim_tol,
            self.background_margin,
            self.open_radius,
            **extra,
        )
        out = FilteredFrame(
            frame.t, df, labels, cam, virtual.q, md, time.perf_counter() - t0, frame
        )
        if found:  # the backend knows the obstacles' bounding box: no scan for it later
            object.__setattr__(out, "_obstacle_box", found[0])
        if valid:
            object.__setattr__(out, "_valid_count", valid[0])
        return out


_CONST: dict[tuple[tuple[int, ...], float], np.ndarray] = {}


def _const(shape: tuple[int, ...], value: float) -> np.ndarray:
    key = (shape, value)
    if key not in _CONST:
        a = np.full(shape, value, dtype=np.float32)
        a.setflags(write=False)
        _CONST[key] = a
    return _CONST[key]


def _inf_like(a: np.ndarray) -> np.ndarray:
    return _const(a.shape, float("inf"))


def _zeros_like(a: np.ndarray) -> np.ndarray:
    return _const(a.shape, 0.0)
