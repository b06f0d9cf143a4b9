"""Compute backends of the depth pipeline: one registry, one signature, three implementations.

- ``"numpy"``: the reference (:mod:`coexist.depth._numpy_kernels`), slow and obviously right;
- ``"numba"``: CPU kernels parallel over all cores (default when numba is importable);
- ``"cuda"``: numba.cuda kernels on an NVIDIA GPU (or numba's simulator when
  ``NUMBA_ENABLE_CUDASIM=1``, which the tests use).

Each backend provides three functions (array conventions in :mod:`._numpy_kernels`):

``render(verts, vtf, tfs, faces, fid, fx, fy, cx, cy, height, width, znear, cull)``
    z-buffer of meshes (``cull``: skip faces seen from behind, for closed outward meshes):
    ``verts`` (V, 3) float64 in their mesh frames [m], ``vtf`` (V,) int64 index into ``tfs``
    (L, 3, 4) camera-from-mesh transforms, ``faces`` (F, 3) int64, ``fid``
    (F,) int16 id drawn into ``ids``. Returns (H, W) float32 depth [m] (inf: none) and (H, W)
    int16 ids (-1: none).
``robot_filter(dr, dv, ds, bg, near, far, max_depth, surface_tol, rim_tol, bg_margin,
open_radius) -> (df, labels)``
    the robot filter with its label image.
``distances(dv, ids, candidate, df, max_depth, fx, fy, cx, cy, rho) -> (dist, arg)``
    depth-space distances of every candidate robot pixel to the nearest obstacle pixel.

Optionally ``render_many`` (``tfs`` stacked (N, L, 3, 4), arrays (N, H, W)): several images
at once, e.g. the robot at a frame's and at the current configuration, each image the one
``render`` gives.

The numba kernels also take keyword extras that only save work (results unchanged, tested
against the reference): ``found`` (a list that gets a bounding box of what was drawn or found),
``near`` (render: draw only what can be near an obstacle box), ``box`` / ``robot_box``
(distances: where obstacles and robot pixels are). The callers pass them to numba only.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from coexist.errors import BackendError, UnknownNameError


class Backend(NamedTuple):
    """The kernels of one backend (see the module docstring for the signatures)."""

    name: str
    render: Callable[..., tuple[np.ndarray, np.ndarray]]
    robot_filter: Callable[..., tuple[np.ndarray, np.ndarray]]
    distances: Callable[..., tuple[np.ndarray, np.ndarray]]
    #: several images of one mesh set at once (``tfs`` (N, L, 3, 4) -> (N, H, W) arrays), where
    #: the backend has a faster way than one ``render`` after the other; None: it has not
    render_many: Callable[..., tuple[np.ndarray, np.ndarray]] | None = None


def _numpy_render(
    verts: np.ndarray,
    vtf: np.ndarray,
    tfs: np.ndarray,
    faces: np.ndarray,
    fid: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    height: int,
    width: int,
    znear: float,
    cull: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    from coexist.depth import _numpy_kernels as K

    proj = K.project(verts, vtf, tfs, fx, fy, cx, cy)
    return K.rasterize(proj, faces, fid, height, width, znear, cull)


def _load_numpy() -> Backend:
    from coexist.depth import _numpy_kernels as K

    return Backend("numpy", _numpy_render, K.robot_filter, K.distances)


def _load_numba() -> Backend:
    try:
        importlib.import_module("numba")
    except ImportError as exc:
        raise BackendError(
            f"backend 'numba' needs numba ({exc}); install it with: pip install 'coexist[fast]'"
            " (or use backend='numpy')"
        ) from exc
    from coexist.depth import _numba_kernels as K

    return Backend("numba", K.render, K.robot_filter, K.distances, K.render_many)


def _load_cuda() -> Backend:
    try:
        from numba import cuda
    except ImportError as exc:
        raise BackendError(
            f"backend 'cuda' needs numba with its CUDA target ({exc}); install it with: "
            "pip install 'coexist[fast]' numba-cuda, plus an NVIDIA driver (or use "
            "backend='numba')"
        ) from exc
    if not cuda.is_available():
        raise BackendError(
            "backend 'cuda' found no usable NVIDIA GPU (numba.cuda.is_available() is False): "
            "install the NVIDIA driver and the CUDA runtime (pip install numba-cuda "
            "'nvidia-cuda-runtime-cu12'), or use backend='numba'"
        )
    from coexist.depth import _cuda_kernels as K

    return Backend("cuda", K.render, K.robot_filter, K.distances)


_LOADERS: dict[str, Callable[[], Backend]] = {
    "numpy": _load_numpy,
    "numba": _load_numba,
    "cuda": _load_cuda,
}
_CACHE: dict[str, Backend] = {}


def backend_names() -> tuple[str, ...]:
    """Names of every registered backend, whether or not it loads here (none is loaded)."""
    return tuple(_LOADERS)


def available_backends() -> tuple[str, ...]:
    """Names of the backends that load on this machine."""
    out = []
    for name in _LOADERS:
        try:
            get_backend(name)
        except BackendError:
            continue
        out.append(name)
    return tuple(out)


def default_backend_name() -> str:
    """``"numba"`` when numba is importable, else ``"numpy"``."""
    try:
        importlib.import_module("numba")
    except ImportError:
        return "numpy"
    return "numba"


def get_backend(name: str | Backend | None = None) -> Backend:
    """The backend called ``name`` (None: :func:`default_backend_name`).

    Raises:
        UnknownNameError: no such backend (the message lists them).
        BackendError: the backend exists but its dependency is missing (the message names the
            extra to install).
    """
    if isinstance(name, Backend):
        return name
    key = default_backend_name() if name is None else name
    if key not in _LOADERS:
        raise UnknownNameError("backend", str(key), _LOADERS)
    if key not in _CACHE:
        _CACHE[key] = _LOADERS[key]()
    return _CACHE[key]
