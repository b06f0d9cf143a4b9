"""position_ik: a joint configuration that puts the end effector at a point (start postures)."""

from __future__ import annotations

import numpy as np

from coexist.control.damped_pseudoinverse import DampedPseudoinverse
from coexist.errors import InputError
from coexist.robot.model import RobotModel


def position_ik(
    robot: RobotModel,
    x_target: np.ndarray,
    q_guess: np.ndarray,
    tol: float = 1e-6,
    max_iter: int = 500,
    k_null: float = 0.1,
) -> np.ndarray:
    """Joint positions [rad] with ``ee_position(q) = x_target`` [m], near ``q_guess``.

    Damped Newton iterations on the positional task with a null-space pull towards ``q_guess``
    (gain ``k_null`` per iteration), clipped into the joint limits. Raises
    :class:`~coexist.errors.InputError` when the target is not reached within ``tol`` [m].
    """
    x_target = np.asarray(x_target, dtype=float)
    if x_target.shape != (3,) or not np.isfinite(x_target).all():
        raise InputError(f"x_target must be a finite (3,) position, got {x_target}")
    q0 = robot.check_q(q_guess, "q_guess").copy()
    q = q0.copy()
    pinv = DampedPseudoinverse(3, robot.n, 0.04, 0.04)
    J = np.empty((3, robot.n))
    err = np.inf
    for _ in range(max_iter):
        e = x_target - robot.ee_position(q)
        err = float(np.linalg.norm(e))
        if err < tol:
            return q
        robot.ee_jacobian(q, out=J)
        Jp = pinv.compute(J)
        step = Jp @ e + (np.eye(robot.n) - Jp @ J) @ (k_null * (q0 - q))
        q = np.clip(q + step, robot.q_min + 1e-3, robot.q_max - 1e-3)
    raise InputError(f"position_ik: target {x_target.tolist()} not reached (error {err:.2e} m)")
