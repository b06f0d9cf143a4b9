"""CollisionDetector: the residual threshold test of SPEC eq. 4 with anti-chattering.

``CD = max_k |r_k| / r_low,k``; a contact is detected when ``CD > 1``. Against chattering (our
rule, documented): once detected, the contact stays detected until ``CD`` has stayed below
``release_ratio`` (default 0.7) for ``release_time_s`` (default 20 ms). Detection itself is
immediate (no minimum duration), which keeps the detection delay at one sample.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from coexist.errors import InputError


class Detection(NamedTuple):
    """Output of one detector step."""

    detected: bool  # contact present (with hysteresis)
    ratio: float  # CD = max_k |r_k| / r_low,k [-]
    joint: int  # index of the joint with the largest ratio
    onset: bool  # True on the sample the contact is first detected


class CollisionDetector:
    """Per-joint threshold detector.

    Args:
        thresholds: ``r_low`` per joint [Nm], shape (n,), all > 0.
        release_ratio: ``CD`` below which a detected contact may end, in (0, 1].
        release_time_s: how long ``CD`` must stay below ``release_ratio`` [s].
    """

    def __init__(
        self, thresholds: np.ndarray, release_ratio: float = 0.7, release_time_s: float = 0.02
    ) -> None:
        th = np.asarray(thresholds, dtype=float)
        if th.ndim != 1 or not np.isfinite(th).all() or np.any(th <= 0):
            raise InputError(f"thresholds r_low must be a finite vector > 0 [Nm], got {th}")
        if not 0 < release_ratio <= 1:
            raise InputError(f"release_ratio must be in (0, 1], got {release_ratio}")
        self.thresholds = th
        self._inv = 1.0 / th
        self.release_ratio = release_ratio
        self.release_time_s = release_time_s
        self._abs = np.empty_like(th)
        self._den = np.empty_like(th)
        self.reset()

    def reset(self) -> None:
        self.detected = False
        self._below_s = 0.0

    def step(self, r: np.ndarray, dt: float, extra: np.ndarray | None = None) -> Detection:
        """Test residual ``r`` (n,) [Nm] after a sample of ``dt`` [s].

        ``extra``: (n,) [Nm] >= 0 added to the thresholds for this sample while no contact is
        detected (e.g. the :class:`~coexist.observer.inertia_error_bound.InertiaErrorBound`
        of the model's inertia error): ``CD`` is then ``max_k |r_k| / (r_low,k + extra_k)``.
        A detected contact ends against the thresholds alone: the arm yielding to it
        accelerates, which would raise ``extra`` over the contact it yields to.
        """
        r = np.asarray(r)
        if r.shape != self.thresholds.shape:
            raise InputError(f"residual must have shape {self.thresholds.shape}, got {r.shape}")
        if not (dt >= 0 and math.isfinite(dt)):  # the release dwell sums dt
            raise InputError(f"dt must be a finite time step >= 0 [s], got {dt}")
        if extra is not None:
            if not isinstance(extra, np.ndarray) or extra.shape != self.thresholds.shape:
                raise InputError(
                    f"extra must be a numpy array of shape {self.thresholds.shape} [Nm], got "
                    f"{type(extra).__name__} of shape {np.shape(extra)}"
                )
            if not (extra >= 0).all():  # also refuses NaN
                raise InputError(f"extra thresholds must be >= 0 [Nm], got {extra.tolist()}")
        np.abs(r, out=self._abs)
        if extra is None or self.detected:
            self._abs *= self._inv
        else:
            np.add(self.thresholds, extra, out=self._den)
            self._abs /= self._den
        j = int(np.argmax(self._abs))
        ratio = float(self._abs[j])
        if not np.isfinite(ratio):
            raise InputError(f"residual has non-finite values: {r.tolist()}")
        onset = False
        if ratio > 1.0:
            onset = not self.detected
            self.detected = True
            self._below_s = 0.0
        elif self.detected:
            self._below_s = self._below_s + dt if ratio < self.release_ratio else 0.0
            if self._below_s >= self.release_time_s - 1e-9:  # sum of float dt's
                self.detected = False
        return Detection(self.detected, ratio, j, onset)


class Event(NamedTuple):
    """A detected contact interval [s]."""

    start: float
    end: float


def detect_events(
    t: np.ndarray,
    residuals: np.ndarray,
    detector: CollisionDetector,
    extra: np.ndarray | None = None,
) -> list[Event]:
    """Contact intervals of a residual history (N, n) sampled at ``t`` (N,) [s] (``extra``:
    (N, n) thresholds added per sample [Nm], see :meth:`CollisionDetector.step`)."""
    if extra is not None and np.shape(extra) != np.shape(residuals):
        raise InputError(
            f"extra must have the residuals' shape {np.shape(residuals)}, got {np.shape(extra)}"
        )
    detector.reset()
    events: list[Event] = []
    start: float | None = None
    for k in range(len(t)):
        dt = float(t[k] - t[k - 1]) if k else 0.0
        det = detector.step(residuals[k], dt, None if extra is None else extra[k])
        if det.onset:
            start = float(t[k])
        if start is not None and not det.detected:
            events.append(Event(start, float(t[k])))
            start = None
    if start is not None:
        events.append(Event(start, float(t[-1])))
    return events
