"""Check a dynamic model against a recorded motion: RMS of (measured - model) torque per joint."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from coexist.logs import JointLog
from coexist.robot.model import RobotModel


class ModelCheck(NamedTuple):
    """Result of :func:`check_model`.

    Attributes:
        rms_nm: RMS of measured - model torque per joint [Nm], (n,).
        rms_measured_nm: RMS of the measured torque per joint [Nm], (n,).
        mean_error_nm: mean of measured - model per joint [Nm], (n,) (a sensor offset shows here).
        max_abs_error_nm: largest |measured - model| per joint [Nm], (n,).
        n_samples: samples used.
        friction: whether the model's friction was included.
        ddq_derived: whether the accelerations were derived from velocities.
    """

    rms_nm: np.ndarray
    rms_measured_nm: np.ndarray
    mean_error_nm: np.ndarray
    max_abs_error_nm: np.ndarray
    n_samples: int
    friction: bool
    ddq_derived: bool

    def as_dict(self) -> dict[str, object]:
        return {
            "rms_nm": self.rms_nm.tolist(),
            "rms_measured_nm": self.rms_measured_nm.tolist(),
            "mean_error_nm": self.mean_error_nm.tolist(),
            "max_abs_error_nm": self.max_abs_error_nm.tolist(),
            "n_samples": self.n_samples,
            "friction": self.friction,
            "ddq_derived": self.ddq_derived,
        }


def model_torques(model: RobotModel, log: JointLog, with_friction: bool = True) -> np.ndarray:
    """(N, n) inverse-dynamics torque of ``model`` along the log's motion [Nm]."""
    out = np.empty_like(log.tau)
    for k in range(log.n_samples):
        model.inverse_dynamics(log.q[k], log.dq[k], log.ddq[k], with_friction, out=out[k])
    return out


def check_model(model: RobotModel, log: JointLog, with_friction: bool = True) -> ModelCheck:
    """Compare the model's inverse dynamics with the log's measured torques.

    Raises:
        LogError: the log cannot be ``model``'s (joint count, positions beyond its limits).
    """
    log.check_for(model)
    err = log.tau - model_torques(model, log, with_friction)
    return ModelCheck(
        rms_nm=np.sqrt(np.mean(err**2, axis=0)),
        rms_measured_nm=np.sqrt(np.mean(log.tau**2, axis=0)),
        mean_error_nm=err.mean(axis=0),
        max_abs_error_nm=np.abs(err).max(axis=0),
        n_samples=log.n_samples,
        friction=with_friction and model.friction is not None,
        ddq_derived=log.ddq_derived,
    )
