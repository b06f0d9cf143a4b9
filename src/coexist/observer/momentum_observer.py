"""MomentumObserver: the generalized-momentum residual (SPEC section 2, paper Sec. II-A).

Continuous time: ``r = K_I (p - p(0) - int (tau + C^T(q, dq) dq - g(q) + r) ds)`` with
``p = M(q) dq``, whose dynamics are ``dr/dt = K_I (tau_c - r)``: a first-order low-pass of the
external joint torque, no acceleration needed.

Discretisation (our choice, documented): over one sample the external torque is taken constant,
equal to ``tau_c,k = (p_k - p_{k-1}) / dt - beta_k``, where ``beta_k`` is the trapezoidal mean of
``tau + C^T dq - g`` at both ends of the sample. The filter is then discretised exactly,
``r_k = a r_{k-1} + (1 - a) tau_c,k`` with ``a = exp(-K_I dt)``, so a step of external torque
gives ``r(t) = (1 - exp(-K_I t)) tau_c`` at the samples for any ``dt`` (a forward-Euler integral
of the textbook formula is only right for ``K_I dt << 1``). The trapezoid makes the error on
smooth free motion O(dt^2); a torque step that arrives between two samples is seen half in the
first sample (half a sample of delay, 2.5 ms at 200 Hz).

Torque sampling: with ``torque_sampling="instant"`` (default) the measured torque is a sample of
a smooth signal and enters the trapezoid like the model terms. With ``"mean"`` each torque
sample is the mean torque over the sample period (an integrating sensor, like the simulated
world's), and enters the momentum balance as it is: exact however fast the torque varies
between samples.
"""

from __future__ import annotations

import math

import numpy as np

from coexist._lowpass import ExactLowPass, filter_gains
from coexist.errors import InputError
from coexist.robot.model import RobotModel


class MomentumObserver:
    """Discrete-time momentum observer for any :class:`RobotModel`.

    Args:
        robot: the dynamic model (its friction model is used when ``friction_compensation``).
        gains: ``K_I`` diagonal [1/s], a scalar or shape (n,); all > 0. Default 50 1/s (a 20 ms
            time constant: fast enough to detect a push within 25 ms, slow enough to keep
            joint-torque noise out of the residual).
        friction_compensation: subtract the model's joint friction from the measured torque
            (for torque sensors that see friction, e.g. the Panda's).
        torque_offset: constant offsets subtracted from the measured torque [Nm], shape (n,)
            (e.g. the mean residual of a contact-free log, see :mod:`calibration`).
        torque_sampling: ``"instant"`` or ``"mean"`` (see the module docstring).
    """

    def __init__(
        self,
        robot: RobotModel,
        gains: float | np.ndarray = 50.0,
        friction_compensation: bool = True,
        torque_offset: np.ndarray | None = None,
        torque_sampling: str = "instant",
    ) -> None:
        if torque_sampling not in ("instant", "mean"):
            raise InputError(
                f"torque_sampling must be 'instant' or 'mean', got {torque_sampling!r}"
            )
        self.torque_sampling = torque_sampling
        self.robot = robot
        n = robot.n
        self.gains = filter_gains(gains, n, "observer gains K_I")
        self.friction_compensation = friction_compensation and robot.friction is not None
        off = np.zeros(n) if torque_offset is None else np.asarray(torque_offset, dtype=float)
        if off.shape != (n,) or not np.isfinite(off).all():
            raise InputError(f"torque_offset must be a finite ({n},) vector, got {off}")
        self.torque_offset = off
        self.r = np.zeros(n)
        self._p = np.empty(n)
        self._p_prev = np.empty(n)
        self._beta = np.empty(n)
        self._beta_prev = np.empty(n)
        self._tmp = np.empty(n)
        self._tau_k = np.zeros(n)
        self._tau_prev = np.zeros(n)
        self._started = False
        self._filter = ExactLowPass(self.gains)

    def reset(self) -> None:
        """Forget the past: the next step sets ``p(0)`` and ``r = 0``."""
        self.r[:] = 0.0
        self._started = False

    @property
    def started(self) -> bool:
        return self._started

    def _beta_of(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, out: np.ndarray) -> None:
        """``out = tau_eff + C^T dq - g`` and ``self._p = M dq`` at (q, dq)."""
        robot = self.robot
        robot.observer_terms(q, dq, self._p, out)
        out += tau
        self._tau_prev[:] = self._tau_k
        self._tau_k[:] = tau
        out -= self.torque_offset
        if self.friction_compensation:
            robot.friction_torque(dq, out=self._tmp)
            out -= self._tmp

    def step(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
        """Advance one sample and return the residual ``r`` (n,) [Nm] (a view; copy to keep).

        Args:
            q: joint positions [rad], (n,).
            dq: joint velocities [rad/s], (n,).
            tau: measured joint torques [Nm], (n,).
            dt: time since the previous sample [s], > 0 (ignored on the first sample).
        """
        robot = self.robot
        q = robot.check_q(q, "q")
        dq = robot.check_q(dq, "dq")
        tau = robot.check_q(tau, "tau")
        if not self._started:
            self._beta_of(q, dq, tau, self._beta_prev)
            self._p_prev[:] = self._p
            self.r[:] = 0.0
            self._started = True
            return self.r
        if not (dt > 0 and math.isfinite(dt)):
            raise InputError(f"dt must be a finite time step > 0 [s], got {dt}")
        self._beta_of(q, dq, tau, self._beta)
        # external torque over the sample: momentum change not explained by the model
        tau_c = self._tmp
        np.subtract(self._p, self._p_prev, out=tau_c)
        tau_c /= dt
        tau_c -= 0.5 * (self._beta + self._beta_prev)
        if self.torque_sampling == "mean":
            # the torque part of beta is the interval mean, not a trapezoid of two samples
            tau_c -= 0.5 * (self._tau_k - self._tau_prev)
        self._filter.step(self.r, tau_c, dt)  # r = a r + (1 - a) tau_c
        self._p_prev[:] = self._p
        self._beta_prev[:] = self._beta
        return self.r

    def run(self, t: np.ndarray, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Residuals over a whole log, (N, n) [Nm]; resets the observer first."""
        self.reset()
        out = np.empty_like(np.asarray(q, dtype=float))
        prev = t[0]
        for k in range(len(t)):
            out[k] = self.step(q[k], dq[k], tau[k], t[k] - prev if k else 1.0)
            prev = t[k]
        return out
