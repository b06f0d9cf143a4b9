"""Small-vector helpers for the real-time loop that keep the GIL.

``np.linalg.norm`` and ``ndarray.dot`` of 1-D arrays call BLAS with the GIL released: beside
another busy Python thread (the runner's vision and contact threads) every such call then waits
to get the GIL back, 1 us becoming about 20 us. ``v @ v`` (the matmul ufunc) computes the same
dot product and keeps it.
"""

from __future__ import annotations

import math

import numpy as np


def norm(v: np.ndarray) -> float:
    """Euclidean norm of a 1-D float array (``np.linalg.norm(v)``'s value)."""
    return math.sqrt(float(v @ v))
