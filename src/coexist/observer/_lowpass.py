"""The first-order low-pass ``dr/dt = K (x - r)`` discretised exactly for a sample held constant
over ``dt``: ``r_k = a r_{k-1} + (1 - a) x_k``, ``a = exp(-K dt)`` (per joint). The momentum
observer and the inertia error bound filter with it alike."""

from __future__ import annotations

import numpy as np


class ExactLowPass:
    """``r += (1 - exp(-K dt)) (x - r)`` in place, ``exp`` recomputed only when ``dt`` changes.

    Args:
        gains: ``K`` [1/s], shape (n,).
    """

    def __init__(self, gains: np.ndarray) -> None:
        self.gains = gains
        self._dt = -1.0
        self._one_minus_a = np.zeros_like(gains)

    def step(self, r: np.ndarray, x: np.ndarray, dt: float) -> None:
        """Advance ``r`` (n,) towards the sample ``x`` (n,, used as scratch) over ``dt`` [s]."""
        if dt != self._dt:
            self._one_minus_a = 1.0 - np.exp(-self.gains * dt)
            self._dt = dt
        x -= r
        x *= self._one_minus_a
        r += x
