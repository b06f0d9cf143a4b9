"""ControllerConfig: every gain, threshold and tolerance of the contact controller (SPEC 4, 5).

Defaults are the paper's values (Sec. V: ``F_relax = 5 N``, ``F_abort = 25 N``, ``K_0 = 5 I``,
``K_f = 0.05 I``, ``K_a = 0.5 I``, ``K_e = 3.5 I``, ``K_n = 0.6 I``, ``N_s = 20``, ``lambda = 0.8``,
``T_c = 5 ms``). What the paper does not give is chosen here and documented field by field.
Gains are diagonal matrices, given as one float (``k I``) or one value per axis / joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from coexist.errors import ConfigError

Gain = float | tuple[float, ...]


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of :class:`coexist.control.ContactController`. SI units.

    Task (eq. 11):
        k_p: ``K_p`` [1/s], end-effector error gain. Not in the paper; 20 /s recovers a task
            error with a 50 ms time constant, well below the 30 Hz joint-servo bandwidth and the
            200 Hz sampling (``K_p T_c = 0.1``), and keeps the hexagon error under 1 mm.
        task_sigma_threshold, task_damping_max: ``eps`` and ``mu_max`` of the damped
            pseudoinverse of the end-effector Jacobian [m/rad]
            (:class:`~coexist.control.pseudoinverse.DampedPseudoinverse`).

    Null space and contact reaction (eqs. 6, 7, 12, 13):
        k_0: ``K_0`` [1/s], posture gain towards ``q_d``.
        k_f: ``K_f`` [m/(N s)], contact-force gain in relax.
        k_a: ``K_a`` [m/(N s)], admittance gain in abort.
        k_e: ``K_e`` [N/m], admittance stiffness towards ``x_c,d``.
        k_n: ``K_n`` [1/s], posture gain towards ``q_c,d`` in abort.
        f_relax, f_abort: thresholds on ``||F_hat||`` [N].
        relax_hysteresis: RELAX is left for IDLE only once ``||F_hat|| <= f_relax -
            relax_hysteresis`` [N] (our addition: the paper switches at ``f_relax`` both ways,
            which chatters while a push hovers around 5 N), and only after it has stayed there
            for ``relax_dwell`` [s] (the link yields and the push returns within that time).
        contact_sigma_threshold, contact_damping_max: damped pseudoinverse of ``J_c`` [m/rad].
        force_filter_hz: cut-off [Hz] of the first-order low-pass the force ``F`` goes through
            before it enters the relax term (``J_c# K_f F``) and the admittance (eq. 6); the
            transitions (eq. 13) use ``F`` unfiltered. Not in the paper; 0 or None: no filter
            (the paper's controller; a scenario writes 0). Why:
            ``F`` answers the command within one period (the residual sees the inertia and the
            damping of the hand the yielding arm pushes back, and, when the dynamic model is
            off, the arm's own acceleration ``(M - M_hat) q_ddot``), so the loop command ->
            ``F`` -> command has a gain over 1 at the 100 Hz Nyquist frequency with ``K_a = 0.5``
            and the command reverses every 5 ms, by up to the velocity limit. 5 Hz (a 32 ms
            time constant, a virtual mass of ``1 / (2 pi 5 K_a) = 64 g`` on the admittance)
            removes that on ``paper`` (359 -> 0 reversing periods, ``control.chatter_ticks``)
            and most of it under a 5 % mass error with an identified model (6862 -> 50; 10 Hz:
            2749); docs/scenarios.md has the measurements.
        max_contact_speed: cap on ``||xc_dot||`` of the admittance [m/s] (not in the paper: with
            ``K_a = 0.5`` a 25 N push asks 12.5 m/s; the cap keeps the retreat smooth, direction
            unchanged). ``math.inf`` disables it.

    Transitions (eqs. 14, 15):
        n_s: ``N_s``, control periods of the blend into abort (eq. 14); also used for the blend
            back into the task when it resumes, and for the smooth stop of the safe reaction.
        forgetting: ``lambda`` of the discrete-time command (eq. 15), ``|lambda| < 1``.
        control_period: ``T_c`` [s]; the time step used when ``step`` is first called and the
            nominal period the benchmarks assume (the controller otherwise uses the time stamps).

    Leaving abort / resuming the task (our choices; the paper says "when the contact ends and the
    admittance error is recovered"):
        f_release: ``||F_hat||`` at or below which the contact counts as ended [N]
            (default: ``f_relax``).
        admittance_tolerance: ``||x_c,d - x_c||`` below which the error counts as recovered [m].
        resume_speed: peak speed of the minimum-jerk re-entry from where the end effector is back
            to where the task was abandoned [m/s].
        resume_min_time: shortest re-entry [s].
        resume_ramp_time: time over which the trajectory clock ramps from 0 back to full speed
            after the re-entry, so the desired velocity is continuous [s].

    Vision failure and safe reaction:
        point_timeout: a contact being handled needs a contact point at most this old [s]; past
            it the controller enters the safe stop (SPEC 4: "no point for more than 100 ms").
        release_dwell: how long the end of the contact must last before the task resumes [s]:
            in ABORT ``||F_hat|| <= f_release`` with the admittance error within tolerance, in
            SAFE_STOP no detection and ``||F_hat|| <= f_relax`` (filters a contact that breaks
            for a few periods while the robot yields).

    Joint limits:
        velocity_margin: commands stay within ``velocity_margin * dq_max``.
        limit_margin: distance from each position limit where the guard stops the joint [rad].
        limit_deceleration: deceleration the guard assumes to stop a joint before its
            ``limit_margin`` [rad/s^2].
        max_acceleration: bound on the command's change per period over ``T_c`` [rad/s^2],
            one value or one per joint (not in the paper; None, the default: no bound). See
            :class:`~coexist.control.joint_limiter.JointLimiter`.
        limit_redistribution: while a joint is held at its position-limit guard, the other
            joints make up the task velocity it loses (the redistribution of Saturation in the
            Null Space; not in the paper, on by default; False: the clipped joint's share of the
            end effector's or the contact point's motion is lost). See
            :class:`~coexist.control.joint_limiter.JointLimiter`.
    """

    k_p: Gain = 20.0
    k_0: Gain = 5.0
    k_f: Gain = 0.05
    k_a: Gain = 0.5
    k_e: Gain = 3.5
    k_n: Gain = 0.6
    f_relax: float = 5.0
    f_abort: float = 25.0
    n_s: int = 20
    forgetting: float = 0.8
    control_period: float = 0.005
    task_sigma_threshold: float = 0.04
    task_damping_max: float = 0.04
    contact_sigma_threshold: float = 0.02
    contact_damping_max: float = 0.02
    max_contact_speed: float = 0.5
    f_release: float | None = None
    relax_hysteresis: float = 2.0
    relax_dwell: float = 0.25
    admittance_tolerance: float = 0.005
    resume_speed: float = 0.1
    resume_min_time: float = 0.2
    resume_ramp_time: float = 0.5
    point_timeout: float = 0.1
    release_dwell: float = 0.1
    velocity_margin: float = 0.95
    limit_margin: float = 0.05
    limit_deceleration: float = 10.0
    max_acceleration: Gain | None = None
    limit_redistribution: bool = True
    force_filter_hz: float | None = 5.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "limit_redistribution":
                if not isinstance(value, bool):
                    raise ConfigError(
                        f"ControllerConfig.limit_redistribution must be true or false, got "
                        f"{value!r}"
                    )
                continue
            if value is None:
                continue
            if isinstance(value, (list, np.ndarray)):  # keep the dataclass hashable
                value = tuple(float(v) for v in np.ravel(value))
                object.__setattr__(self, f.name, value)
            vals = value if isinstance(value, tuple) else (value,)
            for v in vals:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    if f.name == "max_contact_speed" and v == math.inf:
                        continue
                    raise ConfigError(
                        f"ControllerConfig.{f.name} must be finite numbers, got {v!r}"
                    )
        positive: tuple[str, ...] = (
            "k_p", "k_0", "k_f", "k_a", "k_e", "k_n", "control_period", "point_timeout",
        )  # fmt: skip
        if self.max_acceleration is not None:
            positive += ("max_acceleration",)
        if self.force_filter_hz == 0.0:
            object.__setattr__(self, "force_filter_hz", None)  # off, as a scenario writes it
        if self.force_filter_hz is not None:
            positive += ("force_filter_hz",)
        for name in positive:
            if np.any(np.asarray(getattr(self, name), dtype=float) <= 0.0):
                raise ConfigError(f"ControllerConfig.{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 < self.f_relax < self.f_abort:
            raise ConfigError(
                f"ControllerConfig needs 0 < f_relax < f_abort, got {self.f_relax}, {self.f_abort}"
            )
        if self.f_release is not None and not 0.0 <= self.f_release <= self.f_abort:
            raise ConfigError(
                f"ControllerConfig.f_release must be in [0, f_abort], got {self.f_release}"
            )
        if not (isinstance(self.n_s, int) and self.n_s >= 1):
            raise ConfigError(f"ControllerConfig.n_s must be an int >= 1, got {self.n_s!r}")
        if not abs(self.forgetting) < 1.0:
            raise ConfigError(
                f"ControllerConfig.forgetting needs |lambda| < 1, got {self.forgetting}"
            )
        if not 0.0 < self.velocity_margin <= 1.0:
            raise ConfigError(
                f"ControllerConfig.velocity_margin must be in (0, 1], got {self.velocity_margin}"
            )
        for name in (
            "task_sigma_threshold", "task_damping_max", "contact_sigma_threshold",
            "contact_damping_max", "admittance_tolerance", "release_dwell", "limit_margin",
            "resume_min_time",
        ):  # fmt: skip
            if getattr(self, name) < 0.0:
                raise ConfigError(
                    f"ControllerConfig.{name} must be >= 0, got {getattr(self, name)}"
                )
        for name in ("max_contact_speed", "resume_speed", "resume_ramp_time", "limit_deceleration"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"ControllerConfig.{name} must be > 0, got {getattr(self, name)}")

    @property
    def release_force(self) -> float:
        """``f_release`` or, when unset, ``f_relax`` [N]."""
        return self.f_relax if self.f_release is None else self.f_release

    def gain(self, name: str, size: int) -> np.ndarray:
        """The diagonal of gain ``name`` as a (size,) array (a scalar is broadcast)."""
        value = getattr(self, name)
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            return np.full(size, float(arr))
        if arr.shape != (size,):
            raise ConfigError(
                f"ControllerConfig.{name} must be a float or {size} values, got {len(arr)}"
            )
        return arr.copy()
