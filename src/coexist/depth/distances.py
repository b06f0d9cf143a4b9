"""DistanceImage: depth-space distances from the robot's pixels to the obstacles (SPEC section 3).

For every visible pixel ``P = (u_v, v_v, d_v)`` of a candidate link and every obstacle pixel
``O = (u_f, v_f, d_f)`` in P's surveillance window (the image of a cube of side ``2 rho``
centred at P, half-size ``ceil(rho f / (d_v - rho))`` [px]; the paper's printed width is half
of that, SPEC section 3), with ``d_f := d_v`` when ``d_f < d_v`` (an obstacle in front of the
robot is assumed to reach back to it)::

    v_x = ((u_f - c_x) d_f - (u_v - c_x) d_v) / f_x
    v_y = ((v_f - c_y) d_f - (v_v - c_y) d_v) / f_y
    v_z = d_f - d_v,        d(O, P) = |v|

Each robot pixel keeps its nearest obstacle pixel (Flacco et al., ICRA 2012).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from coexist.depth.backends import Backend, get_backend
from coexist.depth.filter import FilteredFrame
from coexist.depth.virtual import VirtualImage
from coexist.errors import InputError

#: Default half-side of the surveillance cube [m] (the paper's rho).
DEFAULT_RHO = 0.10


@dataclass(frozen=True, eq=False)
class DistanceImage:
    """Per robot pixel, the distance to the nearest obstacle pixel.

    The backend may compute only a window of the image (the rows and columns bounding the
    robot's pixels: nothing outside it has a distance); :attr:`distance` and :attr:`nearest`
    give the whole images, built on first use, and the ``*_at`` and :meth:`window` accessors
    read the window without building them.

    Attributes:
        window_distance: (h, w) float32 [m] of the pixels from ``origin`` on; +inf where the
            pixel is not a candidate robot pixel or no obstacle lies in its window.
        window_nearest: (h, w) int32 flat index ``row * W + col`` (of the whole image) of the
            nearest obstacle pixel, -1 none.
        virtual: the robot image the distances are from.
        filtered: the filtered frame the obstacles are from.
        rho: half-side of the surveillance cube [m].
        seconds: time spent [s].
        box: ``(y0, y1, x0, x1)`` rows and columns (inclusive) bounding the finite distances
            (``y0 > y1``: none), when the backend reports it; None: unknown.
        origin: ``(row, col)`` of the window's first pixel in the image.
    """

    window_distance: np.ndarray  # (h, w) float32 [m]
    window_nearest: np.ndarray  # (h, w) int32
    virtual: VirtualImage
    filtered: FilteredFrame
    rho: float
    seconds: float = 0.0
    box: tuple[int, int, int, int] | None = None
    origin: tuple[int, int] = (0, 0)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the whole image [px]."""
        h, w = self.virtual.depth.shape
        return int(h), int(w)

    def _whole(self, window: np.ndarray, fill: float) -> np.ndarray:
        if window.shape == self.shape:
            return window
        out = np.full(self.shape, fill, window.dtype)
        y, x = self.origin
        out[y : y + window.shape[0], x : x + window.shape[1]] = window
        return out

    @cached_property
    def distance(self) -> np.ndarray:
        """(H, W) float32 [m]: the whole distance image (+inf: no distance)."""
        return self._whole(self.window_distance, np.inf)

    @cached_property
    def nearest(self) -> np.ndarray:
        """(H, W) int32: the whole image of nearest obstacle pixels' flat indices (-1: none)."""
        return self._whole(self.window_nearest, -1)

    def window(self, y0: int, y1: int, x0: int, x1: int) -> tuple[np.ndarray, np.ndarray, int, int]:
        """``(distance, nearest, row, col)``: the image's rows ``y0..y1`` and columns
        ``x0..x1`` (inclusive) cut to the computed window (no distance lies outside it),
        with the image coordinates of the cut's first pixel."""
        oy, ox = self.origin
        h, w = self.window_distance.shape
        a, b = max(y0 - oy, 0), max(min(y1 - oy + 1, h), 0)
        c, d = max(x0 - ox, 0), max(min(x1 - ox + 1, w), 0)
        a, c = min(a, b), min(c, d)
        return self.window_distance[a:b, c:d], self.window_nearest[a:b, c:d], a + oy, c + ox

    def distance_at(self, ys: np.ndarray | int, xs: np.ndarray | int) -> np.ndarray:
        """Distances [m] of the image pixels ``(ys, xs)``, which lie in the window."""
        oy, ox = self.origin
        return self.window_distance[np.subtract(ys, oy), np.subtract(xs, ox)]

    def nearest_at(self, ys: np.ndarray | int, xs: np.ndarray | int) -> np.ndarray:
        """Nearest obstacle pixels' flat indices of the image pixels ``(ys, xs)`` (in the
        window)."""
        oy, ox = self.origin
        return self.window_nearest[np.subtract(ys, oy), np.subtract(xs, ox)]

    @property
    def min_distance(self) -> float:
        """The smallest distance [m] (inf: no obstacle near any candidate pixel)."""
        d = self.window_distance
        return float(d.min()) if d.size else float("inf")

    def obstacle_depth(self, flat_index: int, robot_depth: float) -> float:
        """Depth used for obstacle pixel ``flat_index`` against a robot pixel at
        ``robot_depth`` [m]: its filtered depth, or the robot's when it is in front."""
        return max(float(self.filtered.depth.flat[flat_index]), float(robot_depth))


def depth_distances(
    virtual: VirtualImage,
    filtered: FilteredFrame,
    candidate: np.ndarray,
    rho: float = DEFAULT_RHO,
    backend: str | Backend | None = None,
) -> DistanceImage:
    """Distances from the candidate links' pixels of ``virtual`` to the obstacles of ``filtered``.

    Args:
        virtual: the padded robot at the current configuration.
        filtered: a frame of the same camera with the robot removed (maybe at an older q).
        candidate: (L,) bool over ``virtual.link_names``: links whose pixels count.
        rho: half-side of the surveillance cube [m], > 0.
    """
    t0 = time.perf_counter()
    if not rho > 0:
        raise InputError(f"rho must be a positive length [m], got {rho}")
    if virtual.depth.shape != filtered.depth.shape or virtual.camera.name != filtered.camera.name:
        raise InputError(
            f"virtual image ({virtual.camera.name!r}, {virtual.depth.shape}) and filtered frame "
            f"({filtered.camera.name!r}, {filtered.depth.shape}) are not of the same camera"
        )
    cand = np.ascontiguousarray(candidate, dtype=np.bool_)
    if cand.shape != (len(virtual.link_names),):
        raise InputError(
            f"candidate must be a bool mask over the {len(virtual.link_names)} links "
            f"{virtual.link_names}, got shape {cand.shape}"
        )
    k = virtual.camera.intrinsics
    be = get_backend(backend)
    extra: dict = {}
    found: list[tuple[int, int, int, int]] = []
    origin: list[tuple[int, int]] = []
    if be.name == "numba":  # knows the frame's obstacle box, reports where distances are
        extra = {
            "box": filtered.obstacle_box(),
            "found": found,
            "robot_box": virtual.box,
            "origin": origin,
        }
    dist, arg = be.distances(
        virtual.depth,
        virtual.link_id,
        cand,
        filtered.depth,
        float(filtered.max_depth),
        float(k.fx),
        float(k.fy),
        float(k.cx),
        float(k.cy),
        float(rho),
        **extra,
    )
    return DistanceImage(
        dist,
        arg,
        virtual,
        filtered,
        float(rho),
        time.perf_counter() - t0,
        found[0] if found else None,
        origin[0] if origin else (0, 0),
    )
