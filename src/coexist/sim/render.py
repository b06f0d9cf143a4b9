"""Offscreen rendering with MuJoCo: picks a GL backend, renders RGB and depth from a camera."""

from __future__ import annotations

import os
import threading
from typing import Any

import numpy as np

from coexist._optional import optional_module
from coexist.errors import RenderError


def ensure_gl_backend() -> str:
    """The ``MUJOCO_GL`` backend in use (``import coexist`` sets EGL when there is no display).

    MuJoCo reads the variable when it is first imported, so set it before importing mujoco
    if you import mujoco before coexist.
    """
    return os.environ.get("MUJOCO_GL", "glfw")


_CONTEXT_LOCK = threading.Lock()


class Renderer:
    """RGB and depth images of a MuJoCo model from a named camera. Close it (or use ``with``).

    Args:
        model: the compiled ``mujoco.MjModel``.
        width, height: image size [px].
        samples: multisampling of the offscreen buffer (None: the model's
            ``vis.quality.offsamples``, MuJoCo's default 4). A depth camera needs none: 0 gives
            the same depth image (tested) about 3x faster on a software GL (Mesa's llvmpipe),
            where the multisampled buffer's fill dominates the render.
    """

    def __init__(self, model: object, width: int, height: int, samples: int | None = None) -> None:
        backend = ensure_gl_backend()
        import mujoco

        m: Any = model
        if samples is not None and int(samples) < 0:
            raise RenderError(f"samples must be >= 0 (0: no multisampling), got {samples}")
        # The offscreen buffer must hold the image.
        vis = m.vis.global_
        vis.offwidth = max(int(vis.offwidth), width)
        vis.offheight = max(int(vis.offheight), height)
        try:
            # the context reads offsamples when it is made: set it for this one only (under
            # a lock: the vision thread makes its renderers while the main thread may too)
            with _CONTEXT_LOCK:
                default = int(m.vis.quality.offsamples)
                if samples is not None:
                    m.vis.quality.offsamples = int(samples)
                try:
                    self._r = mujoco.Renderer(model, height=height, width=width)
                finally:
                    m.vis.quality.offsamples = default
        except Exception as exc:
            raise RenderError(
                f"no OpenGL context for offscreen rendering (MUJOCO_GL={backend}): {exc}. On a "
                "machine without a display install Mesa's EGL (Debian: libegl1 libgl1-mesa-dri) "
                "or OSMesa and set MUJOCO_GL=egl or MUJOCO_GL=osmesa before mujoco is first "
                "imported (import coexist before mujoco does that when there is no display)"
            ) from exc
        self.width, self.height = width, height
        self._model = model
        # the depth fast path drives the renderer's own render and read-back (private
        # members of mujoco.Renderer): where a MuJoCo version lacks them, render() is used
        r = self._r
        self._fast_depth = all(hasattr(r, a) for a in ("_rect", "_mjr_context", "_gl_context"))
        self._zbuf = np.empty((height, width), np.float32)

    def rgb(self, data: object, camera: str) -> np.ndarray:
        """(H, W, 3) uint8 colour image."""
        self._r.disable_depth_rendering()
        self._r.update_scene(data, camera=camera)
        return self._r.render().copy()

    def depth(self, data: object, camera: str, scene_option: object | None = None) -> np.ndarray:
        """(H, W) float32 depth along the optical axis [m] (MuJoCo's linearised depth).

        ``scene_option``: a ``mujoco.MjvOption`` (e.g. to hide geom groups), None: default.
        """
        r = self._r
        r.enable_depth_rendering()
        r.update_scene(data, camera=camera, scene_option=scene_option)
        try:
            if not self._fast_depth or r.scene.camera[0].orthographic:
                return r.render().astype(np.float32)
            return self._depth_fast()
        finally:
            r.disable_depth_rendering()

    def _depth_fast(self) -> np.ndarray:
        """mujoco.Renderer.render's depth image for a perspective camera (the same render
        flags, the same float64 arithmetic rounded to float32 once), converted in one pass."""
        import mujoco

        r = self._r
        scene = r.scene
        flags = scene.flags.copy()
        # as render() does: segmented rendering makes far depths more accurate
        scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        try:
            if r._gl_context:
                r._gl_context.make_current()
            mujoco.mjr_render(r._rect, scene, r._mjr_context)
            mujoco.mjr_readPixels(None, self._zbuf, r._rect, r._mjr_context)
        finally:
            scene.flags[:] = flags
        # glFrustum's coefficients in float32 (render()'s values), in reversed-Z form
        m: Any = self._model
        extent = m.stat.extent
        znear = np.float32(m.vis.map.znear * extent)
        zfar = np.float32(m.vis.map.zfar * extent)
        c = -(zfar + znear) / (zfar - znear)
        d = -(np.float32(2) * zfar * znear) / (zfar - znear)
        c = np.float32(-0.5) * c - np.float32(0.5)
        d = np.float32(-0.5) * d
        out = np.empty_like(self._zbuf)
        kernels = optional_module("coexist.sim._render_kernels")
        if kernels is not None:
            kernels.linearize_depth(self._zbuf, float(c), float(d), out)
        else:
            z = self._zbuf.astype(np.float64)
            z += np.float64(c)
            np.divide(np.float64(d), z, out=z)
            out[:] = z[::-1]
        return out

    def close(self) -> None:
        self._r.close()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
