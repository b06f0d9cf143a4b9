"""Identification of a robot's inertial parameters from a contact-free joint log.

The momentum observer (SPEC eq. 2) reads every error of the dynamic model as an external
torque: a link 5 % heavier than its model gives the LWR4+ about 1 Nm of residual on joint 2,
a false contact wherever the arm goes that the threshold calibration did not see. The model is
linear in the inertial parameters, ``tau = Y(q, dq, ddq) pi`` (Pinocchio's joint torque
regressor; 10 parameters per body: ``m, m c, I`` about the joint frame), so a contact-free log
fits them by least squares. A log of one task rarely excites them all, so the fit is a ridge
regression towards the model's own values (a Gaussian prior with a relative spread
``prior_rel``): the data correct the directions they see, the others keep the model's values.

``ExcitationTrajectory`` is a motion that sees them: a sum of sines per joint about a posture,
faded in and out (the periodic excitation of identification practice, Swevers et al. 1997).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from coexist._paths import missing_file
from coexist.errors import ConfigError, InputError
from coexist.robot.friction import FrictionSum, ViscousCoulombFriction
from coexist.robot.model import RobotModel

#: parameters per body in Pinocchio's order: m, m c_x, m c_y, m c_z, Ixx, Ixy, Iyy, Ixz, Iyz, Izz
PARAMS_PER_BODY = 10
#: velocity below which the fitted Coulomb friction is smoothed [rad/s]
COULOMB_EPS = 0.02


def inertial_parameters(model: RobotModel) -> np.ndarray:
    """The model's inertial parameters, (10 nb,) [kg, kg m, kg m^2], body after body."""
    m = model.model
    return np.concatenate([m.inertias[i].toDynamicParameters() for i in range(1, m.njoints)])


def torque_regressor(
    model: RobotModel, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray
) -> np.ndarray:
    """``Y`` with ``rnea(q, dq, ddq) = Y @ inertial_parameters(model)``, (n, 10 nb)."""
    return np.array(
        pin.computeJointTorqueRegressor(model.model, model.data, q, dq, ddq), dtype=float
    )


@dataclass(frozen=True)
class Identification:
    """A fit of the inertial parameters and a torque offset to a contact-free log.

    Attributes:
        parameters: fitted inertial parameters, (10 nb,) (``RobotModel.with_inertial_parameters``).
        torque_offset: fitted constant torque offset per joint [Nm], (n,) (sensor bias; the
            observer's ``torque_offset``).
        rms_before_nm: RMS of (measured - model) torque per joint with the model's parameters
            and no offset [Nm], (n,).
        rms_after_nm: the same with the fitted parameters and offset [Nm], (n,).
        friction: the friction found beyond the model's own (viscous and Coulomb per
            joint), None when not fitted.
        samples: samples used.
        seconds: wall time of the fit [s].
    """

    parameters: np.ndarray
    torque_offset: np.ndarray
    rms_before_nm: np.ndarray
    rms_after_nm: np.ndarray
    friction: ViscousCoulombFriction | None
    samples: int
    seconds: float

    def apply(self, model: RobotModel) -> RobotModel:
        """``model`` with the fitted parameters, and its friction plus the fitted friction
        (use ``torque_offset`` as the observer's torque offset)."""
        friction = model.friction
        if self.friction is not None:
            friction = self.friction if friction is None else FrictionSum(friction, self.friction)
        return model.with_inertial_parameters(self.parameters, friction=friction)

    def as_dict(self) -> dict[str, object]:
        """The fit's figures as plain values (for ``metrics.json``)."""
        return {
            "rms_before_nm": self.rms_before_nm.tolist(),
            "rms_after_nm": self.rms_after_nm.tolist(),
            "torque_offset_nm": self.torque_offset.tolist(),
            "viscous_nms_per_rad": None if self.friction is None else list(self.friction.viscous),
            "coulomb_nm": None if self.friction is None else list(self.friction.coulomb),
            "samples": self.samples,
            "seconds": self.seconds,
        }

    def save(self, path: str | Path, robot: str, source: str = "") -> None:
        """Write the fit to a JSON file (``coexist identify --json``), for the robot named
        ``robot`` and fitted on ``source`` (e.g. the log's path)."""
        d: dict[str, object] = {"robot": robot, "source": source, **self.as_dict()}
        d["parameters"] = self.parameters.tolist()
        if self.friction is not None:
            d["coulomb_eps_rad_s"] = self.friction.dq_eps
        Path(path).write_text(json.dumps(d, indent=2))

    @staticmethod
    def load(path: str | Path, model: RobotModel | None = None) -> Identification:
        """A fit saved by :meth:`save`; with ``model``, checked to be that robot's (its name
        and its number of bodies and joints).

        Raises:
            ConfigError: a missing or malformed file, or a fit of another robot.
        """
        path = Path(path)
        if not path.is_file():
            raise ConfigError(
                f"identification file {path} {missing_file(path)} (make it: coexist identify "
                "LOG --robot NAME --json FILE)"
            )
        try:
            d = json.loads(path.read_text())
            offset = np.asarray(d["torque_offset_nm"], float)
            friction = None
            if d["viscous_nms_per_rad"] is not None:
                friction = ViscousCoulombFriction(
                    tuple(float(v) for v in d["viscous_nms_per_rad"]),
                    tuple(float(v) for v in d["coulomb_nm"]),
                    float(d["coulomb_eps_rad_s"]),
                )
            ident = Identification(
                np.asarray(d["parameters"], float),
                offset,
                np.asarray(d["rms_before_nm"], float),
                np.asarray(d["rms_after_nm"], float),
                friction,
                int(d["samples"]),
                float(d["seconds"]),
            )
            robot = str(d["robot"])
        except (KeyError, ValueError, TypeError) as exc:
            raise ConfigError(f"{path}: not a coexist identification file ({exc!r})") from exc
        if model is not None:
            if robot != model.name:
                raise ConfigError(
                    f"{path}: identified for robot {robot!r}, not {model.name!r}; fit this "
                    f"robot's with coexist identify LOG --robot {model.name} --json FILE"
                )
            size = inertial_parameters(model).size
            if ident.parameters.shape != (size,) or offset.shape != (model.n,):
                raise ConfigError(
                    f"{path}: {ident.parameters.size} parameters and {offset.size} joints, "
                    f"robot {model.name!r} has {size} and {model.n}"
                )
        return ident


def _prior_std(pi0: np.ndarray, prior_rel: float) -> np.ndarray:
    """Prior spread of each parameter: ``prior_rel`` of its value, with floors for the ones a
    model writes as zero (a first moment or a product of inertia of a symmetric link): the
    body's mass times 2 cm, or times (5 cm)^2."""
    std = np.empty_like(pi0)
    for b in range(len(pi0) // PARAMS_PER_BODY):
        p = pi0[b * PARAMS_PER_BODY : (b + 1) * PARAMS_PER_BODY]
        m = max(abs(p[0]), 0.1)  # a massless body (a frame) may still gain a little
        s = std[b * PARAMS_PER_BODY : (b + 1) * PARAMS_PER_BODY]
        s[0] = prior_rel * m
        s[1:4] = prior_rel * (np.abs(p[1:4]) + 0.02 * m)
        s[4:] = prior_rel * (np.abs(p[4:]) + 0.0025 * m)
    return std


def identify_inertial_parameters(
    model: RobotModel,
    q: np.ndarray,
    dq: np.ndarray,
    ddq: np.ndarray,
    tau: np.ndarray,
    prior_rel: float = 0.1,
    torque_std_nm: float | None = None,
    friction_compensation: bool = True,
    fit_friction: bool = True,
    every: int = 1,
) -> Identification:
    """Fit the inertial parameters and a torque offset to a contact-free log (ridge
    regression towards the model's parameters).

    Args:
        model: the robot model whose parameters are the prior mean.
        q, dq, ddq: joint positions [rad], velocities [rad/s] and accelerations [rad/s^2],
            (N, n) each (``ddq``: e.g. ``coexist.logs.differentiate`` of ``dq``).
        tau: measured joint torques [Nm], (N, n).
        prior_rel: the model's expected relative parameter error [-] (0.1: 10 %), > 0.
        torque_std_nm: the torque equations' noise [Nm] (sensor noise and what no parameter
            explains), the same for every joint; None: each joint's, estimated from the fit
            (two passes).
        friction_compensation: subtract the model's friction from ``tau`` first (as the
            observer does; for torque sensors that see friction, e.g. the Panda's).
        fit_friction: also fit a viscous and a Coulomb friction per joint beyond the model's
            own (no prior: a friction is not a small change of a parameter). On the real
            LWR4+ logs it is what keeps the fit from trading one joint for another
            (``docs/scenarios.md``, ``[observer] identify_s``).
        every: use every ``every``-th sample (the regressor costs about 20 us a sample).

    Raises:
        InputError: arrays of the wrong shape, non-finite values, too few samples or a bad
            ``prior_rel``.
    """
    t0 = time.perf_counter()
    n = model.n
    arrays = {"q": q, "dq": dq, "ddq": ddq, "tau": tau}
    a = {k: np.asarray(v, dtype=float) for k, v in arrays.items()}
    N = a["q"].shape[0] if a["q"].ndim == 2 else -1
    for k, v in a.items():
        if v.ndim != 2 or v.shape != (N, n):
            raise InputError(f"{k} must be (N, {n}) like q, got {v.shape}")
        if not np.isfinite(v).all():
            raise InputError(f"{k} has non-finite values; drop those samples first")
    if not (math.isfinite(prior_rel) and prior_rel > 0):
        raise InputError(f"prior_rel must be a finite relative error > 0, got {prior_rel}")
    idx = np.arange(0, N, max(int(every), 1))
    if len(idx) < 20:
        raise InputError(f"{len(idx)} samples are too few to identify a model; give >= 20")
    pi0 = inertial_parameters(model)
    Y = np.empty((len(idx), n, pi0.size))
    y = a["tau"][idx].copy()
    for j, i in enumerate(idx):
        Y[j] = torque_regressor(model, a["q"][i], a["dq"][i], a["ddq"][i])
        if friction_compensation and model.friction is not None:
            y[j] -= model.friction_torque(a["dq"][i])
    e0 = y - Y @ pi0  # what the model does not explain
    # unknowns: the parameter change (with its prior), one offset per joint and, when
    # fitted, a viscous and a Coulomb friction per joint (these without one)
    extra = [np.broadcast_to(np.eye(n), (len(idx), n, n))]
    if fit_friction:
        dqs = a["dq"][idx]
        extra.append(np.einsum("kj,ij->kij", dqs, np.eye(n)))
        extra.append(np.einsum("kj,ij->kij", np.tanh(dqs / COULOMB_EPS), np.eye(n)))
    A = np.concatenate([Y, *extra], axis=2)
    n_free = A.shape[2] - pi0.size
    A = A.reshape(-1, A.shape[2])
    b = e0.reshape(-1)
    s_prior = np.concatenate([_prior_std(pi0, prior_rel), np.full(n_free, np.inf)])
    S = np.where(np.isfinite(s_prior), s_prior, 1.0)
    # no prior on the offsets and friction, but a tiny ridge: a joint that never moves
    # leaves its friction unseen, and the solve must not fail on it
    reg = np.where(np.isfinite(s_prior), 1.0, 1e-9)
    # each joint's equations weighted by its own noise: a joint the model explains well is
    # not traded for a worse one
    sigma = np.full(n, 0.1 if torque_std_nm is None else float(torque_std_nm))
    for _ in range(2 if torque_std_nm is None else 1):
        # scaled unknowns z = x / s_prior: minimise |W (A S z - b)|^2 + |z|^2
        w = np.tile(1.0 / sigma, len(idx))
        As = A * S * w[:, None]
        z = np.linalg.solve(As.T @ As + np.diag(reg), As.T @ (b * w))
        x = z * S
        res = (b - A @ x).reshape(len(idx), n)
        sigma = np.maximum(np.sqrt(np.mean(res**2, axis=0)), 1e-6)
    dpi, offset = x[: pi0.size], x[pi0.size : pi0.size + n]
    friction = None
    if fit_friction:
        fv, fc = x[pi0.size + n : pi0.size + 2 * n], x[pi0.size + 2 * n :]
        friction = ViscousCoulombFriction(tuple(fv.tolist()), tuple(fc.tolist()), COULOMB_EPS)
    return Identification(
        parameters=pi0 + dpi,
        torque_offset=offset,
        rms_before_nm=np.sqrt(np.mean(e0**2, axis=0)),
        rms_after_nm=np.sqrt(np.mean(res**2, axis=0)),
        friction=friction,
        samples=len(idx),
        seconds=time.perf_counter() - t0,
    )


class ExcitationTrajectory:
    """A joint-space excitation about ``q0``: per joint a sum of three sines, faded in and
    out by ``sin^2(pi t / T)``, so it starts and ends at rest at ``q0``.

    Args:
        q0: the posture to excite about [rad], (n,).
        duration: ``T`` [s], > 0.
        amplitude: largest excursion per joint [rad] (a scalar or (n,)); cut where a joint
            limit is nearer than ``amplitude + limit_margin``.
        q_min, q_max: joint limits [rad], (n,).
        base_period: the slowest sine's period [s]; the others have 1/2 and 1/3 of it.
        seed: the phases' random seed.
        limit_margin: kept from the joint limits [rad].
    """

    def __init__(
        self,
        q0: np.ndarray,
        duration: float,
        amplitude: float | np.ndarray,
        q_min: np.ndarray,
        q_max: np.ndarray,
        base_period: float = 6.0,
        seed: int = 0,
        limit_margin: float = 0.1,
    ) -> None:
        q0 = np.asarray(q0, dtype=float)
        if not (math.isfinite(duration) and duration > 0):
            raise InputError(f"duration must be a finite time > 0 [s], got {duration}")
        amp = np.broadcast_to(np.asarray(amplitude, dtype=float), q0.shape).copy()
        if not np.isfinite(amp).all() or np.any(amp < 0):
            raise InputError(f"amplitude must be finite and >= 0 [rad], got {amp.tolist()}")
        room = np.minimum(q0 - np.asarray(q_min), np.asarray(q_max) - q0) - limit_margin
        self.amplitude = np.clip(np.minimum(amp, room), 0.0, None)
        self.q0, self.duration = q0, float(duration)
        rng = np.random.default_rng(seed)
        self._w = 2 * math.pi / base_period * np.array([1.0, 2.0, 3.0])  # [rad/s]
        self._phase = rng.uniform(0, 2 * math.pi, (len(q0), 3))
        self._c = np.array([1.0, 0.5, 1.0 / 3.0])
        # scale so that the largest excursion over the window is the amplitude
        ts = np.linspace(0, self.duration, 2001)
        shape = self._shape(ts)[0]  # (len(ts), n)
        norm = np.max(np.abs(shape), axis=0)
        self._k = np.divide(self.amplitude, norm, out=np.zeros_like(norm), where=norm > 0)

    def _shape(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.atleast_1d(t)[:, None, None]
        arg = self._w * t + self._phase  # (len(t), n, 3)
        s = np.sum(self._c * np.sin(arg), axis=2)
        ds = np.sum(self._c * self._w * np.cos(arg), axis=2)
        x = math.pi / self.duration * t[:, :, 0]
        win, dwin = np.sin(x) ** 2, math.pi / self.duration * np.sin(2 * x)
        return win * s, dwin * s + win * ds

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The posture [rad] and velocity [rad/s] at ``t`` [s] (``q0`` at rest outside
        [0, T]), each (n,)."""
        if not 0 <= t <= self.duration:
            return self.q0.copy(), np.zeros_like(self.q0)
        s, ds = self._shape(np.array([t]))
        return self.q0 + self._k * s[0], self._k * ds[0]
