"""Optional compiled kernels: a module that needs an extra (numba) is imported once, or None."""

from __future__ import annotations

import functools
import importlib
from types import ModuleType


@functools.cache
def optional_module(name: str) -> ModuleType | None:
    """The module ``name``, or None when it cannot be imported (its extra is not installed:
    the caller then takes its NumPy path). Imported once per process."""
    try:
        return importlib.import_module(name)
    except ImportError:
        return None
