"""The numba kernel of :meth:`coexist.sim.render.Renderer.depth`'s depth-buffer conversion.

MuJoCo's Python renderer converts the reversed-Z depth buffer to metres in several float64
array passes (cast, add, divide, cast back, flip): 4-5 ms per 512x424 frame on a 2-core VM,
more than rendering it. This kernel does the same arithmetic (float64 per pixel, rounded to
float32 once) in one pass, the vertical flip included.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True, error_model="numpy")
def linearize_depth(zbuf, c_coef, d_coef, out):  # type: ignore[no-untyped-def]
    """``out[H-1-y, x] = float32(d / (float64(zbuf[y, x]) + c))``: a perspective camera's
    reversed-Z buffer ``zbuf`` (H, W) float32 to depth along the optical axis [m]."""
    h, w = zbuf.shape
    for y in range(h):
        row = h - 1 - y
        for x in range(w):
            out[row, x] = np.float32(d_coef / (np.float64(zbuf[y, x]) + c_coef))
