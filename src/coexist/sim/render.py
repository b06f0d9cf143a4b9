"""Offscreen rendering with MuJoCo: picks a GL backend, renders RGB and depth from a camera."""

from __future__ import annotations

import os

import numpy as np

from coexist.errors import RenderError


def ensure_gl_backend() -> str:
    """The ``MUJOCO_GL`` backend in use (``import coexist`` sets EGL when there is no display).

    MuJoCo reads the variable when it is first imported, so set it before importing mujoco
    if you import mujoco before coexist.
    """
    return os.environ.get("MUJOCO_GL", "glfw")


class Renderer:
    """RGB and depth images of a MuJoCo model from a named camera. Close it (or use ``with``).

    Args:
        model: the compiled ``mujoco.MjModel``.
        width, height: image size [px].
    """

    def __init__(self, model: object, width: int, height: int) -> None:
        backend = ensure_gl_backend()
        import mujoco

        # The offscreen buffer must hold the image.
        vis = model.vis.global_  # type: ignore[attr-defined]
        vis.offwidth = max(int(vis.offwidth), width)
        vis.offheight = max(int(vis.offheight), height)
        try:
            self._r = mujoco.Renderer(model, height=height, width=width)
        except Exception as exc:
            raise RenderError(
                f"no OpenGL context for offscreen rendering (MUJOCO_GL={backend}): {exc}. On a "
                "machine without a display install Mesa's EGL (Debian: libegl1 libgl1-mesa-dri) "
                "or OSMesa and set MUJOCO_GL=egl or MUJOCO_GL=osmesa before mujoco is first "
                "imported (import coexist before mujoco does that when there is no display)"
            ) from exc
        self.width, self.height = width, height

    def rgb(self, data: object, camera: str) -> np.ndarray:
        """(H, W, 3) uint8 colour image."""
        self._r.disable_depth_rendering()
        self._r.update_scene(data, camera=camera)
        return self._r.render().copy()

    def depth(self, data: object, camera: str, scene_option: object | None = None) -> np.ndarray:
        """(H, W) float32 depth along the optical axis [m] (MuJoCo's linearised depth).

        ``scene_option``: a ``mujoco.MjvOption`` (e.g. to hide geom groups), None: default.
        """
        self._r.enable_depth_rendering()
        self._r.update_scene(data, camera=camera, scene_option=scene_option)
        out = self._r.render().astype(np.float32)
        self._r.disable_depth_rendering()
        return out

    def close(self) -> None:
        self._r.close()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
