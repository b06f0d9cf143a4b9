"""Joint friction models (torques a motor spends on friction, added to inverse dynamics)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


class JointFriction(ABC):
    """Base class: a friction torque per joint as a function of joint velocity."""

    @abstractmethod
    def torque(self, dq: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Friction torque [Nm] at joint velocities ``dq`` [rad/s], shape (n,).

        The sign convention is that of inverse dynamics: the measured joint torque is
        ``tau = M ddq + C dq + g + friction.torque(dq)``.
        """


@dataclass(frozen=True)
class SigmoidFriction(JointFriction):
    """Gaz et al. (RA-L 2019) friction for the Franka Panda, per joint j:

    ``tau_f = phi1 / (1 + exp(-phi2 (dq + phi3))) - phi1 / (1 + exp(-phi2 phi3))``,
    zero at rest, saturating at about ``phi1`` for fast motion.

    Attributes:
        phi1: amplitude per joint [Nm], shape (n,).
        phi2: steepness per joint [s/rad], shape (n,).
        phi3: velocity offset per joint [rad/s], shape (n,).
    """

    phi1: tuple[float, ...]
    phi2: tuple[float, ...]
    phi3: tuple[float, ...]

    def torque(self, dq: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        p1 = np.asarray(self.phi1)
        p2 = np.asarray(self.phi2)
        p3 = np.asarray(self.phi3)
        res = p1 / (1.0 + np.exp(-p2 * (np.asarray(dq) + p3))) - p1 / (1.0 + np.exp(-p2 * p3))
        if out is None:
            return res
        out[...] = res
        return out


@dataclass(frozen=True)
class ViscousCoulombFriction(JointFriction):
    """``tau_f = fv dq + fc tanh(dq / dq_eps)`` per joint (a smooth Coulomb term).

    Attributes:
        viscous: [Nm s/rad], shape (n,).
        coulomb: [Nm], shape (n,).
        dq_eps: velocity below which Coulomb friction is smoothed [rad/s].
    """

    viscous: tuple[float, ...]
    coulomb: tuple[float, ...]
    dq_eps: float = 0.01

    def torque(self, dq: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        dq = np.asarray(dq)
        res = np.asarray(self.viscous) * dq + np.asarray(self.coulomb) * np.tanh(dq / self.dq_eps)
        if out is None:
            return res
        out[...] = res
        return out


# Gaz, Cognetti, Oliva, Robuffo Giordano, De Luca, RA-L 4(4) 2019 (shared/real/README.md).
PANDA_FRICTION = SigmoidFriction(
    phi1=(0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489),
    phi2=(5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336),
    phi3=(0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526),
)


@dataclass(frozen=True)
class FrictionSum(JointFriction):
    """Two friction models' torques added (e.g. a model's own friction and what an
    identification found beyond it, :mod:`coexist.robot.identification`)."""

    first: JointFriction
    second: JointFriction

    def torque(self, dq: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        res = self.first.torque(dq) + self.second.torque(dq)
        if out is None:
            return res
        out[...] = res
        return out
