"""The first-order low-pass ``dr/dt = K (x - r)`` discretised exactly for a sample held constant
over ``dt``: ``r_k = a r_{k-1} + (1 - a) x_k``, ``a = exp(-K dt)``. The momentum observer and the
inertia error bound (per joint) and the controller's force filter (one cut-off) use it alike."""

from __future__ import annotations

import math

import numpy as np

from coexist.errors import InputError


def filter_gains(gains: float | np.ndarray, n: int, name: str) -> np.ndarray:
    """``gains`` [1/s] as a fresh (n,) vector, every one finite and > 0 (``name`` for the
    error)."""
    K = np.broadcast_to(np.asarray(gains, dtype=float), (n,)).copy()
    if not (np.isfinite(K).all() and (K > 0).all()):
        raise InputError(f"{name} must be finite and > 0 [1/s], got {K.tolist()}")
    return K


class ExactLowPass:
    """``r += (1 - exp(-K dt)) (x - r)`` in place, ``exp`` recomputed only when ``dt`` changes.

    Args:
        gains: ``K`` [1/s], shape (n,), or one value for every component.
    """

    def __init__(self, gains: float | np.ndarray) -> None:
        self.gains = gains
        self._dt = -1.0
        self._one_minus_a: float | np.ndarray = 0.0

    def step(self, r: np.ndarray, x: np.ndarray, dt: float) -> None:
        """Advance ``r`` (n,) towards the sample ``x`` (n,, used as scratch) over ``dt`` [s]."""
        if dt != self._dt:
            K = self.gains
            self._one_minus_a = (
                1.0 - math.exp(-K * dt) if isinstance(K, float) else 1.0 - np.exp(-K * dt)
            )
            self._dt = dt
        x -= r
        x *= self._one_minus_a
        r += x
