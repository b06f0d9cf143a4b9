"""InertiaErrorBound: how much of the residual an inexact inertia can explain, per joint.

Beyond the paper. The momentum observer's residual (SPEC eq. 3) reads, besides the external
torque, the model's error: with the model's inertia ``M_hat`` off by ``dM``, a sample whose joint
velocities change by ``ddq`` adds ``dM ddq / dt`` to the torque it filters. The calibrated
thresholds (``margin * max |r|`` over a contact-free run of the task) see the accelerations of
that run only; a yielding arm in abort, or a fast return, accelerates at hundreds of
``rad/s^2`` (`paper` with the links' masses 10 % off: joints 1 and 3 at up to 470 rad/s^2,
residuals of 2.4 Nm, false alarms).

With an entrywise relative bound ``|dM_ij| <= eps |M_hat_ij|`` (``eps``: the inertia
uncertainty) and ``dM`` varying slowly against the observer's filter, that part of the residual,
``LPF(dM ddq / dt) = dM LPF(ddq / dt)``, is at most

    b_k = eps sum_j |M_hat_ij(q_k)| |a_j,k|,   a_k = c a_{k-1} + (1 - c) (dq_k - dq_k-1) / dt,

``c = exp(-K_I dt)``: the observer's own first-order filter (``K_I`` its gains) of the joint
accelerations, signed. The absolute value comes after the filter, so the velocity noise
differentiated at the sampling rate averages out instead of adding up (the real Panda's log at
1 kHz: a median of 0.20-0.36 Nm on joints 1-4 at eps 0.1, against 0.68-1.28 Nm with the
accelerations' magnitudes filtered), and a command that reverses every period gives the bound
what it gives the residual: little. The
:class:`~coexist.observer.collision_detector.CollisionDetector` adds ``b`` to its onset
thresholds (``step(r, dt, extra=b)``): a contact is detected where the residual exceeds what
the thresholds and that bound together explain. A contact that itself decelerates the arm
raises the bound by ``eps`` times the torque that decelerates it, so with ``eps < 1`` it stays
detectable. The Coriolis and gravity parts of the model's error are left to the calibration
(they vary slowly with the posture and the speed).
"""

from __future__ import annotations

import math

import numpy as np

from coexist._lowpass import ExactLowPass, filter_gains
from coexist.errors import InputError
from coexist.robot.model import RobotModel


class InertiaErrorBound:
    """Per-joint bound of the residual that an inertia error of relative size ``eps`` explains.

    Args:
        robot: the observer's model (its mass matrix ``M_hat(q)``).
        uncertainty: ``eps``, the entrywise relative bound of the inertia error, in [0, 1).
        gains: the observer's ``K_I`` [1/s], a scalar or shape (n,), all > 0.
    """

    def __init__(
        self, robot: RobotModel, uncertainty: float, gains: float | np.ndarray = 50.0
    ) -> None:
        eps = float(uncertainty)
        if not 0.0 <= eps < 1.0:
            raise InputError(
                f"inertia uncertainty must be a relative size in [0, 1), got {uncertainty} "
                "(0.05: the inertia known to 5 %)"
            )
        n = robot.n
        K = filter_gains(gains, n, "gains K_I")
        self.robot = robot
        self.uncertainty = eps
        self.gains = K
        #: the bound of the last step, (n,) [Nm]
        self.bound = np.zeros(n)
        #: the observer's filter of the joint accelerations, (n,) [rad/s^2]
        self.acceleration = np.zeros(n)
        self._M = np.empty((n, n))
        self._dq_prev = np.zeros(n)
        self._ddq = np.empty(n)
        self._filter = ExactLowPass(K)
        self._started = False

    def reset(self) -> None:
        """Forget the past: the next step starts from ``b = 0``."""
        self.bound[:] = 0.0
        self.acceleration[:] = 0.0
        self._started = False

    def step(self, q: np.ndarray, dq: np.ndarray, dt: float) -> np.ndarray:
        """Advance one sample and return ``b`` (n,) [Nm] (a view; copy to keep).

        Args:
            q: joint positions [rad], (n,).
            dq: joint velocities [rad/s], (n,).
            dt: time since the previous sample [s], > 0 (ignored on the first sample).
        """
        robot = self.robot
        q = robot.check_q(q, "q")
        dq = robot.check_q(dq, "dq")
        if not self._started:
            self._dq_prev[:] = dq
            self.bound[:] = 0.0
            self._started = True
            return self.bound
        if not (dt > 0 and math.isfinite(dt)):
            raise InputError(f"dt must be a finite time step > 0 [s], got {dt}")
        if self.uncertainty == 0.0:
            self._dq_prev[:] = dq
            return self.bound
        ddq = self._ddq
        np.subtract(dq, self._dq_prev, out=ddq)
        ddq /= dt
        self._filter.step(self.acceleration, ddq, dt)  # the observer's own filter, signed
        self._dq_prev[:] = dq
        M = robot.mass_matrix(q, out=self._M)
        np.abs(M, out=M)
        np.abs(self.acceleration, out=ddq)
        np.matmul(M, ddq, out=self.bound)
        self.bound *= self.uncertainty
        return self.bound

    def run(self, t: np.ndarray, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The bound over a whole log (``t`` (N,) [s], ``q``, ``dq`` (N, n)), (N, n) [Nm];
        resets first."""
        t = np.asarray(t, dtype=float)
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        if t.ndim != 1 or q.shape != (len(t), self.robot.n) or dq.shape != q.shape:
            raise InputError(
                f"run() needs t (N,) and q, dq (N, {self.robot.n}), got {t.shape}, {q.shape}, "
                f"{dq.shape}"
            )
        self.reset()
        out = np.empty_like(q)
        for k in range(len(t)):
            out[k] = self.step(q[k], dq[k], float(t[k] - t[k - 1]) if k else 0.0)
        return out
