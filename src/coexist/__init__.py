"""coexist: human-robot coexistence and contact handling with redundant robots.

An implementation of Magrini & De Luca, "Human-robot coexistence and contact handling with
redundant robots" (IROS 2017), with a MuJoCo simulation of the paper's experiment.
"""

import os as _os

# MuJoCo picks its OpenGL platform when it is first imported: with no display, use EGL
# (offscreen, works on CPU-only machines through Mesa). An explicit MUJOCO_GL is respected
# (an empty one is MuJoCo's default, GLFW, which needs a display: treated as unset).
if not _os.environ.get("MUJOCO_GL", "").strip() and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"
    _os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

# numba's OpenMP threads must not spin-wait: on a small shared machine a spinning worker steals
# the core the other one needs, and a 1 ms kernel takes 30 ms. libgomp reads this when loaded
# (pinocchio/scipy load it early), so it is set here. An explicit value is respected.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from coexist.errors import CoexistError  # noqa: E402

__version__ = "0.1.0"
__all__ = ["CoexistError", "__version__"]
