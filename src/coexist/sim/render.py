"""Offscreen rendering with MuJoCo: picks a GL backend, renders RGB and depth from a camera."""

from __future__ import annotations

import copy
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

#: MuJoCo geom group of the static scene (the World's floor and table): a depth camera fixed in
#: the world renders it once and each frame only the rest (:meth:`Renderer.depth`)
STATIC_GROUP = 2


class Renderer:
    """RGB and depth images of a MuJoCo model from a named camera. Close it (or use ``with``).

    Args:
        model: the compiled ``mujoco.MjModel``.
        width, height: image size [px].
        samples: multisampling of the offscreen buffer (None: the model's
            ``vis.quality.offsamples``, MuJoCo's default 4). A depth camera needs none: 0 gives
            the same depth image (tested) about 3x faster on a software GL (Mesa's llvmpipe),
            where the multisampled buffer's fill dominates the render.
        cache_static: in :meth:`depth`, render the static scene (the geoms of
            :data:`STATIC_GROUP`, when all of them are on the world body) once per fixed camera
            and scene option, each frame only the other geoms, and keep the nearer of the two
            depths: the image a whole render gives (tested bit for bit), about 2 ms faster per
            512x424 frame on a software GL. The model's static geoms must not change after
            the first frame (False: render everything each time).
    """

    def __init__(
        self,
        model: object,
        width: int,
        height: int,
        samples: int | None = None,
        cache_static: bool = True,
    ) -> None:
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
        # the static scene's depth per (camera, scene option), for cameras fixed in the world
        self._static: dict[tuple, np.ndarray] = {}
        static = np.asarray(m.geom_group) == STATIC_GROUP
        self._cache_static = (
            bool(cache_static) and bool(static.any()) and bool((m.geom_bodyid[static] == 0).all())
        )

    def rgb(self, data: object, camera: str) -> np.ndarray:
        """(H, W, 3) uint8 colour image."""
        self._r.disable_depth_rendering()
        self._r.update_scene(data, camera=camera)
        return self._r.render().copy()

    def depth(self, data: object, camera: str, scene_option: object | None = None) -> np.ndarray:
        """(H, W) float32 depth along the optical axis [m] (MuJoCo's linearised depth).

        ``scene_option``: a ``mujoco.MjvOption`` (e.g. to hide geom groups), None: default.
        """
        import mujoco

        key = self._static_key(camera, scene_option)
        if key is None:
            return self._depth(data, camera, scene_option)
        static = self._static.get(key)
        if static is None:  # the static geoms only, once
            # nothing but those geoms: no sites, tendons, skins or other decor (on moving
            # bodies they would be cached where they were)
            only: Any = mujoco.MjvOption()
            only.geomgroup[:] = 0
            only.geomgroup[STATIC_GROUP] = 1
            only.sitegroup[:] = 0
            only.flags[:] = 0
            only.flags[mujoco.mjtVisFlag.mjVIS_STATIC] = 1
            only.frame = mujoco.mjtFrame.mjFRAME_NONE
            static = self._static[key] = self._depth(data, camera, only)
        rest: Any = mujoco.MjvOption() if scene_option is None else copy.copy(scene_option)
        rest.geomgroup[STATIC_GROUP] = 0
        out = self._depth(data, camera, rest)
        # the z-buffer keeps the nearest fragment: the nearer of the two renders' depths
        np.minimum(out, static, out=out)
        return out

    def _static_key(self, camera: str, scene_option: object | None) -> tuple | None:
        """The static cache's key for ``camera`` and ``scene_option``, None: no caching (a
        camera that moves, static geoms hidden or not all on the world body)."""
        import mujoco

        if not self._cache_static:
            return None
        m: Any = self._model
        cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam < 0 or m.cam_bodyid[cam] != 0 or m.cam_mode[cam] != 0:
            return None  # unknown (the render says so) or not fixed in the world
        opt: Any = mujoco.MjvOption() if scene_option is None else scene_option
        groups = tuple(int(g) for g in opt.geomgroup)
        if not groups[STATIC_GROUP]:
            return None
        # everything else an option sets that a depth render may show
        return (camera, groups, tuple(opt.flags), tuple(opt.sitegroup), int(opt.frame))

    def _depth(self, data: object, camera: str, scene_option: object | None) -> np.ndarray:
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
