"""Joint sensor noise for the simulated robot (encoders, velocity estimate, torque sensors)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coexist.sim.world import JointState


@dataclass(frozen=True)
class JointNoise:
    """Gaussian noise on what the joint sensors give (seed it with :meth:`sampler`).

    Attributes:
        q_std: encoder noise [rad] (LWR4+: high-resolution encoders, about 2e-5 rad).
        dq_std: velocity noise [rad/s].
        tau_std: joint torque sensor noise [Nm] (LWR4+: about 0.05 Nm).
        tau_bias: constant torque offset per joint [Nm] (drawn once per run, zero mean).
    """

    q_std: float = 2e-5
    dq_std: float = 1e-3
    tau_std: float = 0.05
    tau_bias: float = 0.0

    def sampler(self, n: int, seed: int | None = 0) -> JointNoiseSampler:
        return JointNoiseSampler(self, n, np.random.default_rng(seed))


NO_NOISE = JointNoise(0.0, 0.0, 0.0, 0.0)


class JointNoiseSampler:
    """Applies a :class:`JointNoise` to joint states with its own random stream."""

    def __init__(self, noise: JointNoise, n: int, rng: np.random.Generator) -> None:
        self.noise = noise
        self.rng = rng
        self.bias = rng.normal(0.0, noise.tau_bias, n) if noise.tau_bias > 0 else np.zeros(n)

    def __call__(self, s: JointState) -> JointState:
        nz, rng, n = self.noise, self.rng, s.q.shape[0]
        return JointState(
            s.t,
            s.q + rng.normal(0.0, nz.q_std, n) if nz.q_std else s.q,
            s.dq + rng.normal(0.0, nz.dq_std, n) if nz.dq_std else s.dq,
            s.tau + self.bias + (rng.normal(0.0, nz.tau_std, n) if nz.tau_std else 0.0),
        )
