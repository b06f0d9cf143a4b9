"""The backend registry; fast kernels right single-threaded; the CUDA twin on numba's
simulator (in a subprocess: the simulator must be chosen before numba is imported)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from coexist.depth import backends
from coexist.errors import BackendError, UnknownNameError


def test_registry_names_and_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    assert backends.get_backend("numpy").name == "numpy"
    assert backends.default_backend_name() == "numba"
    assert backends.get_backend(None).name == "numba"
    with pytest.raises(UnknownNameError, match="numpy"):
        backends.get_backend("opencl")

    # a missing dependency names the extra to install
    def missing() -> backends.Backend:
        raise ImportError("No module named 'numba'")

    monkeypatch.setitem(backends._CACHE, "numba", None)  # type: ignore[arg-type]
    backends._CACHE.pop("numba")
    import builtins

    real_import = builtins.__import__

    def fake_import(name: str, *a: object, **k: object) -> object:
        if name == "numba" or name.startswith("numba."):
            raise ImportError("No module named 'numba'")
        return real_import(name, *a, **k)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", fake_import)
    monkeypatch.setattr(backends.importlib, "import_module", lambda n: fake_import(n))
    with pytest.raises(BackendError, match=r"coexist\[fast\]"):
        backends._load_numba()
    with pytest.raises(BackendError, match="numba-cuda"):
        backends._load_cuda()
    assert backends.default_backend_name() == "numpy"
    del missing


def _run(code: str, **env: str) -> str:
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


_COMPARE = """
import sys
sys.path[:0] = {paths!r}
import numpy as np
from coexist.depth import _numpy_kernels as K
from coexist.depth.backends import get_backend
from coexist.depth.camera import Camera, Intrinsics
from coexist.depth.virtual import render_meshes
from coexist.robot.mesh import box, sphere
from scenes import pose

fast = get_backend({backend!r})
cam = Camera(Intrinsics(32, 24, 24.0, 24.0, 15.5, 11.5, 0.3, 5.0))
meshes = [box([0.3, 0.2, 0.2]), sphere(0.1, 10, 5)]
poses = [pose([0.0, 0.0, 1.0]), pose([0.15, 0.05, 0.8])]
a = render_meshes(meshes, poses, cam, "numpy")
b = render_meshes(meshes, poses, cam, fast)
fin = np.isfinite(a[0])
assert np.array_equal(fin, np.isfinite(b[0]))
assert np.abs(a[0][fin] - b[0][fin]).max() < 2e-6, np.abs(a[0][fin] - b[0][fin]).max()
assert np.mean(a[1] != b[1]) < 0.02
dv, ids = a
dr = np.where(fin, dv + 0.01, 2.0).astype(np.float32)
dr[3:8, 3:9] = 0.7
ds = np.where(fin, dv + 0.005, np.inf).astype(np.float32)
bg = np.zeros_like(dr)
args = (dr, dv, ds, bg, 0.5, 4.5, 4.5, 0.03, 0.09, 0.04, 1)
f0, f1 = K.robot_filter(*args), fast.robot_filter(*args)
assert np.array_equal(f0[1], f1[1]) and np.allclose(f0[0], f1[0])
k = cam.intrinsics
cand = np.array([True, True])
d0 = K.distances(dv, ids, cand, f0[0], 4.5, k.fx, k.fy, k.cx, k.cy, 0.1)
d1 = fast.distances(dv, ids, cand, f0[0], 4.5, k.fx, k.fy, k.cx, k.cy, 0.1)
assert np.isfinite(d0[0]).any()
assert np.allclose(d0[0], d1[0], rtol=1e-5, atol=2e-6), np.nanmax(np.abs(d0[0] - d1[0]))
print("ok", fast.name)
"""


def _paths() -> list[str]:
    here = os.path.dirname(__file__)
    return [here, os.path.dirname(here)]


def test_numba_kernels_are_right_single_threaded() -> None:
    out = _run(_COMPARE.format(paths=_paths(), backend="numba"), NUMBA_NUM_THREADS="1")
    assert "ok numba" in out


def test_cuda_kernels_on_the_simulator() -> None:
    out = _run(_COMPARE.format(paths=_paths(), backend="cuda"), NUMBA_ENABLE_CUDASIM="1")
    assert "ok cuda" in out


def test_numba_uses_every_core() -> None:
    import numba

    assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS == os.cpu_count()
