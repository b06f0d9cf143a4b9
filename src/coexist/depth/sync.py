"""JointHistory: a ring buffer of joint samples that gives q at a depth frame's timestamp.

The depth camera runs at 30 Hz and the robot at 200 Hz: a frame must be filtered with the robot
where it was when the frame was taken, not where it is now (SPEC section 3, DESIGN data flow).
"""

from __future__ import annotations

import numpy as np

from coexist.errors import InputError, StaleDataError


class JointHistory:
    """The last ``capacity`` joint samples ``(t, q)``; linear interpolation in between.

    Args:
        n: number of joints.
        capacity: samples kept (default 256: 1.28 s at 200 Hz, many frame periods).
        max_lead: how far past the newest sample a query may be [s]; such a query returns the
            newest q (a frame stamped just after the last joint sample).

    Raises (from :meth:`at`):
        StaleDataError: the time is older than the oldest sample kept, or newer than the newest
            by more than ``max_lead``, or the history is empty.
    """

    def __init__(self, n: int, capacity: int = 256, max_lead: float = 0.02) -> None:
        if n <= 0 or capacity < 2:
            raise InputError(f"need n > 0 joints and capacity >= 2, got n={n}, {capacity=}")
        self.n = int(n)
        self.capacity = int(capacity)
        self.max_lead = float(max_lead)
        self._t = np.zeros(self.capacity)
        self._q = np.zeros((self.capacity, self.n))
        self._count = 0
        self._head = 0  # index of the next write

    def __len__(self) -> int:
        return self._count

    def clear(self) -> None:
        """Forget every sample."""
        self._count = 0
        self._head = 0

    @property
    def span(self) -> tuple[float, float]:
        """(oldest, newest) sample times [s]; (nan, nan) when empty."""
        if self._count == 0:
            return (float("nan"), float("nan"))
        newest = self._t[(self._head - 1) % self.capacity]
        oldest = self._t[(self._head - self._count) % self.capacity]
        return (float(oldest), float(newest))

    def append(self, t: float, q: np.ndarray) -> None:
        """Add the sample ``q`` [rad] at time ``t`` [s]; times must increase."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,) or not np.isfinite(q).all():
            raise InputError(f"q must be a finite ({self.n},) vector, got {q!r}")
        t = float(t)
        if self._count and not t > self.span[1]:
            raise InputError(
                f"joint samples must come in increasing time: got t={t} after {self.span[1]}"
            )
        self._t[self._head] = t
        self._q[self._head] = q
        self._head = (self._head + 1) % self.capacity
        self._count = min(self._count + 1, self.capacity)

    def _ordered(self) -> tuple[np.ndarray, np.ndarray]:
        idx = (self._head - self._count + np.arange(self._count)) % self.capacity
        return self._t[idx], self._q[idx]

    def at(self, t: float) -> np.ndarray:
        """(n,) joint configuration at time ``t`` [s], linearly interpolated [rad]."""
        if self._count == 0:
            raise StaleDataError(f"joint history is empty; append joint samples before t={t}")
        oldest, newest = self.span
        if t < oldest:
            raise StaleDataError(
                f"time {t:.6f} s is older than the joint history ({oldest:.6f} .. {newest:.6f} s,"
                f" {self._count} samples): the frame is too old; use a larger capacity or drop "
                "the frame"
            )
        if t >= newest:
            if t - newest > self.max_lead:
                raise StaleDataError(
                    f"time {t:.6f} s is {t - newest:.4f} s past the newest joint sample "
                    f"({newest:.6f} s; max_lead={self.max_lead} s): append joint samples first"
                )
            return self._q[(self._head - 1) % self.capacity].copy()
        ts, qs = self._ordered()
        i = int(np.searchsorted(ts, t, side="right"))  # ts[i-1] <= t < ts[i]
        t0, t1 = ts[i - 1], ts[i]
        a = (t - t0) / (t1 - t0)
        return (1.0 - a) * qs[i - 1] + a * qs[i]
